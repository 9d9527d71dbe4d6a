"""canon.losses.softmap: the numba soft map against the dense torch reference."""
import numpy as np
import pytest
import torch

from canon.losses.softmap import DIST_EPS, softmap_apply, softmap_dense

DTYPES = [torch.float32, torch.float64]
# (n, m, k, d): n != m both ways, single rows, single columns, one dimension.
SIZES = [(1, 1, 1, 1), (1, 9, 3, 2), (8, 1, 4, 3), (13, 29, 1, 3), (40, 25, 8, 1),
         (64, 100, 50, 3), (300, 250, 16, 4)]


def _inputs(n, m, k, d, dtype, seed=0, batch=None, grad=True):
    g = torch.Generator().manual_seed(seed)
    lead = () if batch is None else (batch,)
    A = torch.randn(*lead, n, k, generator=g, dtype=torch.float64)
    B = torch.randn(*lead, m, k, generator=g, dtype=torch.float64)
    F = torch.randn(*lead, m, d, generator=g, dtype=torch.float64)
    return [X.to(dtype).requires_grad_(grad) for X in (A, B, F)]


def _exact_dense(A, B, F):
    """Reference on float64 copies, distances from coordinate differences (no cancellation)."""
    A, B, F = (X.detach().double().requires_grad_(True) for X in (A, B, F))
    D = torch.cdist(A, B, compute_mode="donot_use_mm_for_euclid_dist")
    D = torch.where(D.detach() < DIST_EPS, D.detach(), D)
    return (A, B, F), torch.softmax(-D, dim=-1) @ F


def _grads(out, inputs, G):
    return torch.autograd.grad(out, inputs, G)


def _close(x, ref, rtol):
    """max |x - ref| <= rtol * max(max |ref|, 1e-3): a scale-aware tolerance for whole arrays
    (the floor covers arrays that vanish exactly, e.g. dA when m = 1)."""
    err = (x.double() - ref.double()).abs().max().item()
    scale = ref.double().abs().max().item()
    assert err <= rtol * max(scale, 1e-3), f"max error {err:.3g} vs scale {scale:.3g}"


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("n,m,k,d", SIZES)
def test_matches_dense(n, m, k, d, dtype):
    A, B, F = _inputs(n, m, k, d, dtype)
    out = softmap_apply(A, B, F)
    assert out.shape == (n, d) and out.dtype == dtype
    refs, ref = _exact_dense(A, B, F)
    G = torch.randn(n, d, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    rtol = 2e-5 if dtype == torch.float32 else 1e-12
    _close(out, ref, rtol)
    for gx, gr in zip(_grads(out, (A, B, F), G.to(dtype)), _grads(ref, refs, G)):
        _close(gx, gr, 10 * rtol)
    # The public dense path agrees too.
    _close(softmap_dense(A, B, F), ref, 10 * rtol)


@pytest.mark.parametrize("n,m,k,d", [(5, 7, 3, 2), (1, 4, 2, 1), (6, 1, 3, 2), (4, 6, 1, 3)])
def test_gradcheck(n, m, k, d):
    A, B, F = _inputs(n, m, k, d, torch.float64, seed=3)
    assert torch.autograd.gradcheck(lambda a, b, f: softmap_apply(a, b, f), (A, B, F),
                                    eps=1e-6, atol=1e-7, rtol=1e-5)


def test_float32_large_matches_dense():
    """2000 x 2000, k = 50: values and all three gradients against a float64 reference."""
    n = m = 2000
    A, B, F = _inputs(n, m, 50, 3, torch.float32, seed=5)
    A.data *= 0.1  # distances of a few units, so that S is far from uniform
    B.data *= 0.1
    out = softmap_apply(A, B, F)
    G = torch.randn(n, 3, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    grads = _grads(out, (A, B, F), G.float())
    A64, B64, F64 = (X.detach().double().requires_grad_(True) for X in (A, B, F))
    ref = softmap_dense(A64, B64, F64)
    refg = _grads(ref, (A64, B64, F64), G)
    _close(out, ref, 1e-5)
    for gx, gr in zip(grads, refg):
        _close(gx, gr, 1e-4)


@pytest.mark.parametrize("dtype", DTYPES)
def test_batched(dtype):
    A, B, F = _inputs(20, 30, 5, 3, dtype, batch=3)
    out = softmap_apply(A, B, F)
    assert out.shape == (3, 20, 3)
    G = torch.randn(3, 20, 3, dtype=torch.float64)
    refs, ref = _exact_dense(A, B, F)
    rtol = 2e-5 if dtype == torch.float32 else 1e-12
    _close(out, ref, rtol)
    for gx, gr in zip(_grads(out, (A, B, F), G.to(dtype)), _grads(ref, refs, G)):
        _close(gx, gr, 10 * rtol)
    for b in range(3):  # each batch element is an independent soft map
        _close(out[b], softmap_apply(A[b], B[b], F[b]), rtol)


@pytest.mark.parametrize("dtype", DTYPES)
def test_coincident_points_finite_gradients(dtype):
    """A_i == B_j exactly: d_ij = 0 takes the zero subgradient, everything stays finite."""
    A, B, F = _inputs(30, 40, 6, 3, dtype, seed=7, grad=False)
    A[:20] = B[5:25]
    A[25] = B[0]
    A, B, F = (X.requires_grad_(True) for X in (A, B, F))
    out = softmap_apply(A, B, F)
    grads = _grads(out, (A, B, F), torch.ones_like(out))
    assert torch.isfinite(out).all() and all(torch.isfinite(g).all() for g in grads)
    refs, ref = _exact_dense(A, B, F)
    rtol = 2e-5 if dtype == torch.float32 else 1e-12
    _close(out, ref, rtol)
    for gx, gr in zip(grads, _grads(ref, refs, torch.ones_like(ref))):
        _close(gx, gr, 10 * rtol)


def test_near_pairs_far_from_origin_float32():
    """Close pairs on a large offset: the near-pair path keeps float32 accurate."""
    g = torch.Generator().manual_seed(8)
    B = 100.0 + torch.randn(500, 8, generator=g, dtype=torch.float64)
    A = B[torch.randperm(500, generator=g)[:300]] + 1e-3 * torch.randn(300, 8, generator=g,
                                                                      dtype=torch.float64)
    F = torch.randn(500, 3, generator=g, dtype=torch.float64)
    A32, B32, F32 = (X.float().requires_grad_(True) for X in (A, B, F))
    out = softmap_apply(A32, B32, F32)
    grads = _grads(out, (A32, B32, F32), torch.ones_like(out))
    refs, ref = _exact_dense(A32, B32, F32)
    _close(out, ref, 1e-5)
    for gx, gr in zip(grads, _grads(ref, refs, torch.ones_like(ref))):
        _close(gx, gr, 1e-4)


@pytest.mark.parametrize("which", [(True, False, False), (False, True, False),
                                   (False, False, True), (True, True, False)])
def test_partial_requires_grad(which):
    A, B, F = _inputs(17, 23, 4, 2, torch.float64, seed=9, grad=False)
    for X, w in zip((A, B, F), which):
        X.requires_grad_(w)
    wanted = [X for X in (A, B, F) if X.requires_grad]
    got = _grads(softmap_apply(A, B, F).sum(), wanted, None)
    ref = _grads(softmap_dense(A, B, F).sum(), wanted, None)
    for gx, gr in zip(got, ref):
        _close(gx, gr, 1e-11)


def test_no_grad_and_backend_choice():
    A, B, F = _inputs(10, 12, 3, 2, torch.float64, grad=False)
    with torch.no_grad():
        out = softmap_apply(A, B, F, backend="numba")
    _close(out, softmap_apply(A, B, F, backend="dense"), 1e-12)
    # Non-contiguous inputs are made contiguous.
    At = torch.randn(3, 10, dtype=torch.float64).t()
    _close(softmap_apply(At, B, F), softmap_dense(At, B, F), 1e-12)


def test_exp_kernel_accuracy():
    from canon._kernels.softmap import exp_nonpos_array

    x = np.concatenate([-np.logspace(-12, np.log10(700.0), 20001), [0.0, -1e-30, -86.0]])
    ref = np.exp(x)
    out64 = np.empty_like(x)
    exp_nonpos_array(x, out64)
    live = ref > 1e-300
    assert np.max(np.abs(out64[live] - ref[live]) / ref[live]) < 4e-16
    x32 = x.astype(np.float32)
    out32 = np.empty_like(x32)
    exp_nonpos_array(x32, out32)
    ref32 = np.exp(x32.astype(np.float64))
    live = x32 >= -86.0
    assert np.max(np.abs(out32[live] - ref32[live]) / ref32[live]) < 1.5e-7
    assert np.all(out32[~live] == 0)


def _bad(**kw):
    A, B, F = _inputs(4, 5, 3, 2, torch.float64, grad=False)
    args = {"A": A, "B": B, "F": F}
    args.update(kw)
    return args


@pytest.mark.parametrize("args,err,match", [
    (_bad(A=torch.zeros(4, 2, dtype=torch.float64)), ValueError, "differ in k"),
    (_bad(F=torch.zeros(6, 2, dtype=torch.float64)), ValueError, "B's m rows"),
    (_bad(A=torch.zeros(4, 3)), ValueError, "share a dtype"),
    (_bad(A=torch.zeros(4, 3, dtype=torch.int64)), ValueError, "float32 or float64"),
    (_bad(A=torch.zeros(3, dtype=torch.float64)), ValueError, "2-D or batched"),
    (_bad(A=torch.zeros(1, 4, 3, dtype=torch.float64)), ValueError, "2-D or all 3-D"),
    (_bad(A=torch.zeros(0, 3, dtype=torch.float64)), ValueError, "empty"),
    (_bad(A=torch.full((4, 3), float("nan"), dtype=torch.float64)), ValueError, "NaN"),
    (_bad(F=torch.full((5, 2), float("inf"), dtype=torch.float64)), ValueError, "NaN"),
    (_bad(A=np.zeros((4, 3))), TypeError, "torch.Tensor"),
])
def test_bad_inputs_raise(args, err, match):
    with pytest.raises(err, match=match):
        softmap_apply(args["A"], args["B"], args["F"])


def test_bad_batch_and_backend_raise():
    A, B, F = _inputs(4, 5, 3, 2, torch.float64, batch=2, grad=False)
    with pytest.raises(ValueError, match="batch sizes"):
        softmap_apply(A, B[:1], F[:1])
    with pytest.raises(ValueError, match="backend"):
        softmap_apply(A, B, F, backend="gpu")
