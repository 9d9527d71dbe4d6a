"""canon.matching.neighbors: exact nearest neighbours against scipy's cKDTree and brute force."""
import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from canon.matching.neighbors import nearest_neighbors


def _brute_lowest(A, B):
    """Lowest index among the rows of B at the smallest float64 squared distance."""
    A = np.asarray(A, np.float64)
    B = np.asarray(B, np.float64)
    D = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
    return np.argmin(D, axis=1)  # argmin returns the first minimum


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n,m,k", [(1, 1, 1), (1, 50, 3), (40, 1, 2), (100, 7, 3),
                                   (500, 400, 3), (300, 1000, 50), (1500, 2000, 16),
                                   (64, 3000, 128)])
def test_matches_ckdtree(n, m, k, dtype):
    rng = np.random.default_rng(n + 7 * m + k)
    A = rng.standard_normal((n, k)).astype(dtype)
    B = rng.standard_normal((m, k)).astype(dtype)
    got = nearest_neighbors(A, B)
    assert got.dtype == np.int64 and got.shape == (n,)
    np.testing.assert_array_equal(got, cKDTree(B).query(A)[1])


@pytest.mark.parametrize("offset,spread", [(1e4, 1.0), (0.0, 1e-20), (0.0, 1e20), (3.0, 1e-6)])
def test_offsets_and_scales(offset, spread):
    """Far from the origin, tiny and huge coordinates: still the float64 argmin."""
    rng = np.random.default_rng(1)
    B = offset + spread * rng.standard_normal((800, 5))
    A = offset + spread * rng.standard_normal((300, 5))
    np.testing.assert_array_equal(nearest_neighbors(A, B), cKDTree(B).query(A)[1])


def test_near_ties_resolved_in_float64():
    """Pairs of B rows that differ by ~1 float32 ulp at distance ~1: float32 cannot rank them."""
    rng = np.random.default_rng(2)
    B0 = rng.standard_normal((200, 8))
    B = np.concatenate([B0, B0 + 1e-9 * rng.standard_normal((200, 8))])
    A = B0 + 0.3 * rng.standard_normal((200, 8))
    got = nearest_neighbors(A, B)
    np.testing.assert_array_equal(got, _brute_lowest(A, B))
    np.testing.assert_array_equal(got, cKDTree(B).query(A)[1])


def test_duplicate_points_lowest_index():
    """Exact ties (duplicate rows of B) go to the lowest index; cKDTree picks any of them."""
    rng = np.random.default_rng(3)
    B0 = rng.standard_normal((150, 3))
    B = np.concatenate([B0, B0, B0])[rng.permutation(450)]
    A = np.concatenate([rng.standard_normal((200, 3)), B[:50]])
    got = nearest_neighbors(A, B)
    np.testing.assert_array_equal(got, _brute_lowest(A, B))
    dist, _ = cKDTree(B).query(A)
    np.testing.assert_array_equal(np.sqrt(((A - B[got]) ** 2).sum(1)), dist)
    # Integer grid queried at cell centres: up to eight exactly equidistant neighbours.
    g = np.stack(np.meshgrid(*[np.arange(6.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    q = g[:60] + 0.5
    np.testing.assert_array_equal(nearest_neighbors(q, g), _brute_lowest(q, g))


def test_torch_and_integer_input():
    rng = np.random.default_rng(4)
    A = rng.standard_normal((120, 6)).astype(np.float32)
    B = rng.standard_normal((90, 6)).astype(np.float32)
    ref = cKDTree(B).query(A)[1]
    At = torch.from_numpy(A).requires_grad_(True)
    np.testing.assert_array_equal(nearest_neighbors(At, torch.from_numpy(B)), ref)
    np.testing.assert_array_equal(nearest_neighbors(A.tolist(), B), ref)
    Ai = rng.integers(-50, 50, (40, 3))
    Bi = rng.integers(-50, 50, (70, 3))
    np.testing.assert_array_equal(nearest_neighbors(Ai, Bi), _brute_lowest(Ai, Bi))


@pytest.mark.parametrize("A,B,match", [
    (np.zeros((0, 3)), np.zeros((4, 3)), "empty"),
    (np.zeros((4, 3)), np.zeros((0, 3)), "empty"),
    (np.zeros((4, 0)), np.zeros((4, 0)), "empty"),
    (np.zeros((4, 3)), np.zeros((4, 2)), "differ in dimension"),
    (np.zeros(3), np.zeros((4, 3)), "2-D"),
    (np.full((4, 3), np.nan), np.zeros((4, 3)), "NaN"),
    (np.zeros((4, 3)), np.full((4, 3), np.inf), "NaN"),
    (np.zeros((4, 3), dtype=complex), np.zeros((4, 3)), "real"),
])
def test_bad_inputs_raise(A, B, match):
    with pytest.raises(ValueError, match=match):
        nearest_neighbors(A, B)


# ----------------------------------------------------------------------------- CSLS

def _dense_csls(A, B, k):
    """argmin_j 2 |a_i - b_j|^2 - r_j with r_j the mean of b_j's k smallest squared distances
    to the rows of A: the definition, densely in float64 (first minimum on ties)."""
    A = np.asarray(A, np.float64)
    B = np.asarray(B, np.float64)
    D = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
    r = np.sort(D, axis=0)[:min(k, len(A))].mean(axis=0)
    return np.argmin(2 * D - r[None], axis=1), r


@pytest.mark.parametrize("n,m,d,k", [(300, 400, 50, 30), (500, 200, 8, 10), (40, 900, 3, 100),
                                     (1, 5, 2, 3)])
def test_csls_matches_the_dense_definition(n, m, d, k):
    from canon.matching.neighbors import csls_neighbors, hub_scores

    rng = np.random.default_rng(n + m + d)
    A = rng.standard_normal((n, d))
    B = 0.8 * rng.standard_normal((m, d)) + 0.3
    want, r = _dense_csls(A, B, k)
    np.testing.assert_allclose(hub_scores(A, B, k), r, rtol=1e-5)
    got = csls_neighbors(A, B, k)
    assert got.dtype == np.int64 and got.shape == (n,)
    np.testing.assert_array_equal(got, want)
    if n > 1:     # the penalty changes the map: the test could tell CSLS from plain NN
        assert (got != nearest_neighbors(A, B)).any()


def test_csls_turns_points_away_from_a_hub():
    """A closed form on a line: sources at 0, 1, 2; targets at 1 (a hub: the nearest of all
    three sources) and 3.2. Squared distances of source 2: 1 to the hub, 1.44 to 3.2. Hub
    scores, k = 1: r = (0, 1.44); k = 2: r = (0.5, (1.44 + 4.84) / 2 = 3.14). For source 2,
    2 d^2 - r is 2 against 1.44 (k = 1) and 1.5 against -0.26 (k = 2): it moves to 3.2.
    Source 0 keeps the hub (2 / 1.5 against 19.04 / 17.34), and so does source 1 (0 / -0.5
    against 8.24 / 6.54)."""
    from canon.matching.neighbors import csls_neighbors, hub_scores

    A = np.array([[0.0], [1.0], [2.0]])
    B = np.array([[1.0], [3.2]])
    np.testing.assert_allclose(hub_scores(A, B, 1), [0.0, 1.44], atol=1e-6)
    np.testing.assert_allclose(hub_scores(A, B, 2), [0.5, 3.14], rtol=1e-6)
    np.testing.assert_array_equal(nearest_neighbors(A, B), [0, 0, 0])
    for k in (1, 2):
        np.testing.assert_array_equal(csls_neighbors(A, B, k), [0, 0, 1])


@pytest.mark.parametrize("offset,spread", [(1e4, 1.0), (0.0, 1e-20), (0.0, 1e20),
                                           (0.0, 1e-160), (0.0, 1e160)])
def test_csls_offsets_and_scales(offset, spread):
    """Far from the origin, tiny and huge coordinates (float32 hub scores would over- or
    underflow unscaled, and squared distances of 1e160 overflow float64): the same map as at
    unit scale (CSLS is invariant to translating and scaling both sets)."""
    from canon.matching.neighbors import csls_neighbors

    rng = np.random.default_rng(2)
    A = rng.standard_normal((300, 6))
    B = rng.standard_normal((500, 6))
    want = _dense_csls(A, B, 30)[0]
    np.testing.assert_array_equal(csls_neighbors(offset + spread * A, offset + spread * B), want)


def test_csls_in_blocks_and_with_the_numpy_search(monkeypatch):
    """Distance blocks of a few rows, and the torch- and numba-free inner search of the
    match command: the same map."""
    import canon.matching.neighbors as nb
    from canon.matching.neighbors import nearest_neighbors_numpy

    rng = np.random.default_rng(3)
    A = rng.standard_normal((700, 20)).astype(np.float32)
    B = rng.standard_normal((650, 20)).astype(np.float32)
    want = nb.csls_neighbors(A, B)
    np.testing.assert_array_equal(want, _dense_csls(A, B, nb.CSLS_K)[0])
    np.testing.assert_array_equal(nb.csls_neighbors(A, B, nearest=nearest_neighbors_numpy), want)
    monkeypatch.setattr(nb, "_CSLS_BLOCK", 1500)      # 2-3 rows a block
    np.testing.assert_array_equal(nb.csls_neighbors(A, B), want)


def test_search_by_name_and_bad_inputs():
    from canon.matching.neighbors import csls_neighbors, search

    rng = np.random.default_rng(4)
    A, B = rng.standard_normal((50, 4)), rng.standard_normal((60, 4))
    np.testing.assert_array_equal(search(A, B, "nn"), nearest_neighbors(A, B))
    np.testing.assert_array_equal(search(A, B, "csls", 5), csls_neighbors(A, B, 5))
    with pytest.raises(ValueError, match="search: method must be one of nn, csls"):
        search(A, B, "hungarian")
    for k in (0, 2.5, True):
        with pytest.raises(ValueError, match="csls_neighbors: k must be an integer >= 1"):
            csls_neighbors(A, B, k)
    np.testing.assert_array_equal(csls_neighbors(A, B, np.int64(5)), csls_neighbors(A, B, 5))
    with pytest.raises(ValueError, match="csls_neighbors: A has NaN"):
        csls_neighbors(np.full((3, 4), np.nan), B)
    with pytest.raises(ValueError, match="csls_neighbors: A .* differ in dimension"):
        csls_neighbors(A[:, :3], B)
    with pytest.raises(ValueError, match="csls_neighbors: B is empty"):
        csls_neighbors(A, B[:0])
