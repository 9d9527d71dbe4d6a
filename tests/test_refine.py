"""ZoomOut refinement (canon.refine): fixes local errors, keeps a correct map, checks input."""
import numpy as np
import pytest

from canon.refine import ZoomOutRefiner, parse_schedule, spectral_basis, zoomout


def _blob(deform: float = 0.0):
    """A lumpy ellipsoid with no symmetry (642 vertices); ``deform`` bends it a little."""
    from data_tools.sources.toy import icosphere

    V, F = icosphere(3)
    V = V * np.array([1.0, 0.7, 0.5])
    V = V + 0.25 * np.exp(-8 * np.sum((V - [0.6, 0.3, 0.2]) ** 2, axis=1))[:, None] * V
    V[:, 2] += deform * np.sin(2.0 * V[:, 0])
    return V, F


def _noisy_map(V, rng, k=6):
    """Each vertex sent to a random one of its k nearest vertices (itself included)."""
    d = np.linalg.norm(V[:, None] - V[None], axis=2)
    near = np.argsort(d, axis=1)[:, :k]
    return near[np.arange(len(V)), rng.integers(0, k, len(V))]


def test_identity_is_kept():
    V, F = _blob()
    b = spectral_basis(V, F, 40)
    ident = np.arange(len(V))
    out = zoomout(ident, b, b, (10, 40, 5))
    assert out.dtype == np.int64 and out.shape == ident.shape
    assert np.mean(out == ident) > 0.99


@pytest.mark.parametrize("deform", [0.0, 0.1])
def test_local_errors_are_fixed(deform):
    VX, F = _blob()
    VY, _ = _blob(deform)
    rng = np.random.default_rng(0)
    init = _noisy_map(VY, rng)                     # ground truth is the identity
    bx, by = spectral_basis(VX, F, 40), spectral_basis(VY, F, 40)
    out = zoomout(init, bx, by, (10, 40, 2))
    err0 = np.linalg.norm(VY[init] - VY, axis=1).mean()
    err1 = np.linalg.norm(VY[out] - VY, axis=1).mean()
    assert err1 < 0.5 * err0, (err0, err1)


def test_refiner_caches_bases_and_names_shapes(shape_pair):
    x, y = shape_pair
    ref = ZoomOutRefiner((10, 30, 10))
    out = ref(x, y, np.arange(x.n))
    assert out.shape == (x.n,) and out.min() >= 0 and out.max() < y.n
    assert set(ref._bases) == {x.name, y.name}
    assert "ZoomOut" in ref.describe()


def test_bad_input():
    V, F = _blob()
    b = spectral_basis(V, F, 20)
    with pytest.raises(ValueError, match="outside"):
        zoomout(np.full(len(V), len(V)), b, b, (10, 20, 5))
    with pytest.raises(ValueError, match="integers"):
        zoomout(np.zeros(len(V) - 1, np.int64), b, b, (10, 20, 5))
    with pytest.raises(ValueError, match="at least 30"):
        zoomout(np.arange(len(V)), b, b, (10, 30, 5))
    with pytest.raises(ValueError, match="no faces"):
        spectral_basis(V, np.zeros((0, 3), np.int64), 20)
    with pytest.raises(ValueError, match="too few vertices"):
        spectral_basis(V[:4], F[:2], 20)
    with pytest.raises(ValueError, match="K0:K1:STEP"):
        parse_schedule("20-100")
    with pytest.raises(ValueError, match="K0 <= K1"):
        parse_schedule("50:20:5")
    assert parse_schedule("20:100:5") == (20, 100, 5)


def test_match_with_zoomout_needs_faces(shape_pair):
    import torch

    from canon.api import match
    from canon.model import PointNetSeg

    torch.manual_seed(0)
    model = PointNetSeg(k=8, width=0.25).eval()
    x, y = shape_pair
    plain = match(x.points, y.points, model)
    refined = match(x.points, y.points, model, refine="zoomout", faces_x=x.faces,
                    faces_y=y.faces, schedule=(5, 15, 5))
    assert plain.shape == refined.shape == (x.n,)
    assert refined.min() >= 0 and refined.max() < y.n
    with pytest.raises(ValueError, match="faces_x and faces_y"):
        match(x.points, y.points, model, refine="zoomout")
    with pytest.raises(ValueError, match="'none' or 'zoomout'"):
        match(x.points, y.points, model, refine="icp")
