"""canon.neighbors: exact nearest neighbours against scipy's cKDTree and brute force."""
import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from canon.neighbors import nearest_neighbors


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
