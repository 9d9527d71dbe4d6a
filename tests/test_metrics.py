"""canon.evaluation.metrics on hand-made cases whose answers can be worked out on paper."""
import numpy as np
import pytest

from canon.evaluation.metrics import (flip_rate, flip_score, geodesic_errors, largest_finite,
                           pck_curve)

# Y: five vertices on a line at -2..2 (a mirror-symmetric "shape"); geodesics = |p_a - p_b|.
POS = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
D = np.abs(POS[:, None] - POS[None, :])
AREA = 4.0                       # sqrt = 2: errors are distances * 50
SYM = np.array([4, 3, 2, 1, 0])  # x -> -x
IDX = np.arange(5)


def test_perfect_map_has_zero_error():
    err = geodesic_errors(D, IDX, IDX, IDX, AREA)
    assert err.shape == (5,) and err.dtype == np.float64
    assert np.all(err == 0)


def test_constant_map_gives_mean_distance_to_that_point():
    for j in range(5):
        err = geodesic_errors(D, np.full(5, j), IDX, IDX, AREA)
        np.testing.assert_allclose(err, D[j] * 50)
        assert err.mean() == pytest.approx(D[j].mean() * 50)


def test_error_follows_source_samples_and_target_area():
    # X has 3 vertices, samples src -> dst; map_xy is over X's vertices, read at src.
    map_xy = np.array([4, 0, 2])
    src, dst = np.array([2, 0]), np.array([0, 3])
    err = geodesic_errors(D, map_xy, src, dst, area_y=16.0)     # sqrt = 4
    np.testing.assert_allclose(err, [D[2, 0] * 25, D[4, 3] * 25])


def test_unreachable_counts_as_largest_finite_distance():
    Dinf = D.copy()
    Dinf[0, 4] = Dinf[4, 0] = np.inf
    assert largest_finite(Dinf, block=2) == 3.0
    err, n_bad = geodesic_errors(Dinf, np.array([0]), [0], [4], 1.0, return_unreachable=True)
    assert n_bad == 1 and err[0] == pytest.approx(300.0)
    calls = []
    err = geodesic_errors(Dinf, np.array([0, 1]), [0, 1], [4, 1], 1.0,
                          inf_value=lambda: calls.append(1) or 7.0)
    assert calls == [1] and err.tolist() == [700.0, 0.0]
    geodesic_errors(Dinf, IDX, IDX, IDX, 1.0, inf_value=lambda: calls.append(1) or 7.0)
    assert calls == [1]          # no inf met: the scan is never asked for


@pytest.mark.parametrize("bad", [
    dict(map_xy=np.array([0, 1, 5, 3, 4])),             # image outside Y
    dict(map_xy=np.array([0.0, 1, 2, 3, 4])),           # not integers
    dict(src=np.array([0, 9])),                         # sample outside X
    dict(area_y=0.0),
])
def test_invalid_input_is_rejected(bad):
    args = dict(map_xy=IDX, src=IDX, dst=IDX, area_y=AREA)
    args.update(bad)
    if "src" in bad:
        args["dst"] = IDX[:2]
    with pytest.raises(ValueError):
        geodesic_errors(D, args["map_xy"], args["src"], args["dst"], args["area_y"])


def test_pck_exact_monotone_and_reaches_one():
    e = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(pck_curve(e, [0.0, 1.5, 3.0, 10.0]), [0.25, 0.5, 1.0, 1.0])
    rng = np.random.default_rng(0)
    e = rng.exponential(0.05, 1000)
    t = np.linspace(0, 0.25, 51)
    f = pck_curve(e, t)
    np.testing.assert_array_equal(f, (e[:, None] <= t[None, :]).mean(0))   # counted directly
    np.testing.assert_allclose(f, 1 - np.exp(-t / 0.05), atol=0.05)       # the exponential's CDF
    assert pck_curve(e, [e.max()])[0] == 1.0 and pck_curve(e, [1e9])[0] == 1.0
    assert np.isnan(pck_curve([], t)).all()


def test_flip_score_symmetry_identity_and_missing():
    flipped = flip_score(D, SYM, IDX, IDX, SYM, AREA)     # the map *is* the symmetry
    assert flipped.flipped is True and flipped.sym_mean == 0.0
    assert flipped.direct_mean == pytest.approx(np.abs(2 * POS).mean() * 50)   # 240
    ident = flip_score(D, IDX, IDX, IDX, SYM, AREA)
    assert ident.flipped is False and ident.direct_mean == 0.0
    assert ident.sym_mean == pytest.approx(np.abs(2 * POS).mean() * 50)
    none = flip_score(D, IDX, IDX, IDX, None, AREA)
    assert none.flipped is None and np.isnan(none.sym_mean) and np.isnan(none.direct_mean)
    assert flip_score(D, IDX, IDX, IDX, np.full(5, -1), AREA).flipped is None


def test_flip_score_skips_samples_without_counterpart():
    sym = SYM.copy()
    sym[[0, 4]] = -1                                     # ends have no counterpart
    map_xy = np.array([0, 3, 2, 1, 0])                   # ends wrong, middle mirrored
    s = flip_score(D, map_xy, IDX, IDX, sym, 1.0)
    # kept samples 1, 2, 3: predictions 3, 2, 1; truth 1, 2, 3; mirror 3, 2, 1
    assert s.sym_mean == 0.0
    assert s.direct_mean == pytest.approx((2 + 0 + 2) / 3 * 100)
    assert s.flipped is True
    # passing precomputed errors gives the same answer
    err = geodesic_errors(D, map_xy, IDX, IDX, 1.0)
    assert flip_score(D, map_xy, IDX, IDX, sym, 1.0, errors=err) == s


def test_flip_score_reads_map_at_src_and_mirrors_dst():
    """X has 3 vertices, evaluation points src -> dst of Y not the identity: the map is read
    at src, the mirror taken of dst (on the target), the means worked out by hand."""
    src, dst = np.array([2, 0, 1]), np.array([0, 3, 4])
    mirror = np.array([1, 0, 4])                         # map[src] = SYM[dst] = [4, 1, 0]
    s = flip_score(D, mirror, src, dst, SYM, AREA)
    assert s.sym_mean == 0.0 and s.flipped is True
    assert s.direct_mean == pytest.approx((4 + 2 + 4) / 3 * 50)   # D[[4,1,0], [0,3,4]]
    truth = np.array([3, 4, 0])                          # map[src] = dst
    t = flip_score(D, truth, src, dst, SYM, AREA)
    assert t.direct_mean == 0.0 and t.flipped is False
    assert t.sym_mean == pytest.approx((4 + 2 + 4) / 3 * 50)      # D[[0,3,4], [4,1,0]]
    with pytest.raises(ValueError, match="src"):        # src and dst swapped: out of X
        flip_score(D, truth, dst, src, SYM, AREA)


def test_flip_rate():
    assert flip_rate([True, False, None, True]) == pytest.approx(2 / 3)
    assert np.isnan(flip_rate([None, None])) and np.isnan(flip_rate([]))
