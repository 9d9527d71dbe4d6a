"""The flip, symmetric-closed subsampling, C_XXf and the three losses on hand-made cases."""
import numpy as np
import pytest
import torch

from canon.training.data import restrict_sym, symmetric_subsample
from canon.losses.terms import (flip, loss_comm, loss_euc, loss_lin, pair_losses, symmetry_fmap,
                          transform_embedding)

SHARP = 60.0  # embedding scale at which soft maps are one-hot to ~exp(-60)


def dense_softmap(A, B):
    """S(A, B) as a dense matrix, straight from the definition (float64)."""
    D = torch.sqrt(((A[..., :, None, :] - B[..., None, :, :]) ** 2).sum(-1))
    E = torch.exp(-D)
    return E / E.sum(-1, keepdim=True)


def onehot(index, k, scale=SHARP):
    """(b, n) indices -> (b, n, k) scaled one-hot rows."""
    return scale * torch.nn.functional.one_hot(torch.as_tensor(index), k).double()


def random_involution(n, rng, n_fixed=2, n_missing=0):
    """An involution on n points with some fixed points and some -1 (missing) entries."""
    perm = rng.permutation(n)
    sym = np.arange(n)
    body = perm[n_fixed + n_missing:]
    a, b = body[: len(body) // 2], body[len(body) // 2: 2 * (len(body) // 2)]
    sym[a], sym[b] = b, a
    sym[perm[n_fixed:n_fixed + n_missing]] = -1
    return sym.astype(np.int64)


# ----------------------------------------------------------------------------- flip

def test_flip_reflects_through_centroid():
    rng = np.random.default_rng(0)
    P = torch.from_numpy(rng.normal(size=(2, 10, 3)) + 5.0)
    Pf = flip(P, axis=0)
    c = P.mean(1, keepdim=True)
    assert torch.allclose(Pf[..., 0], -(P - c)[..., 0])
    assert torch.allclose(Pf[..., 1:], (P - c)[..., 1:])
    assert torch.allclose(flip(Pf, axis=0), P - c)          # an involution (up to centring)
    Pf2 = flip(P, axis=2, centroid=torch.zeros(2, 1, 3, dtype=P.dtype))
    assert torch.allclose(Pf2, P * torch.tensor([1.0, 1.0, -1.0], dtype=P.dtype))


# ----------------------------------------------------------------------------- subsampling

@pytest.mark.parametrize("m", [10, 11, 40, 64])
@pytest.mark.parametrize("n_missing", [0, 5])
def test_symmetric_subsample_is_closed(m, n_missing):
    rng = np.random.default_rng(m)
    n = 64
    sym = random_involution(n, rng, n_fixed=3, n_missing=n_missing)
    idx = symmetric_subsample(sym, m, rng)
    assert idx.shape == (m,) and idx.dtype == np.int64
    assert len(np.unique(idx)) == m                         # no repeats while m <= n
    chosen = set(idx.tolist())
    lonely = [i for i in idx if sym[i] >= 0 and sym[i] not in chosen]
    assert len(lonely) <= 1                                 # only the last orbit may be cut
    sub = restrict_sym(idx, sym)
    ok = sub >= 0
    assert np.array_equal(idx[sub[ok]], sym[idx[ok]])
    assert np.sum(~ok & (sym[idx] >= 0)) == len(lonely)     # -1 only for missing / cut ones
    assert np.array_equal(sub[sub[ok]], np.flatnonzero(ok))  # still an involution


def test_symmetric_subsample_more_points_than_shape():
    rng = np.random.default_rng(1)
    sym = random_involution(20, rng)
    idx = symmetric_subsample(sym, 50, rng)
    assert idx.shape == (50,) and set(idx.tolist()) == set(range(20))
    idx = symmetric_subsample(None, 7, rng, n=20)
    assert len(np.unique(idx)) == 7
    assert np.all(restrict_sym(idx, None) == -1)


# ----------------------------------------------------------------------------- C_XXf

@pytest.mark.parametrize("n_missing", [0, 6])
def test_symmetry_fmap_recovers_known_map(n_missing):
    rng = np.random.default_rng(2)
    b, n, k = 2, 40, 6
    sym = np.stack([random_involution(n, rng, n_missing=n_missing) for _ in range(b)])
    phi_x = torch.from_numpy(rng.normal(size=(b, n, k)))
    C = torch.from_numpy(rng.normal(size=(b, k, k)))
    image = phi_x @ C.transpose(1, 2)                       # Φ_Xf[sym] should equal Φ_X Cᵀ
    phi_xf = torch.from_numpy(rng.normal(size=(b, n, k)))   # garbage where sym = -1
    for i in range(b):
        ok = sym[i] >= 0
        phi_xf[i, sym[i][ok]] = image[i, ok]
    C_hat = symmetry_fmap(phi_x, phi_xf, torch.from_numpy(sym), ridge=0.0)
    assert torch.allclose(C_hat, C, atol=1e-8)
    assert torch.allclose(transform_embedding(phi_x, C_hat), image, atol=1e-8)


def test_symmetry_fmap_is_differentiable_and_stable():
    rng = np.random.default_rng(3)
    n, k = 12, 3
    sym = torch.from_numpy(random_involution(n, rng, n_missing=2))[None]
    phi_x = torch.from_numpy(rng.normal(size=(1, n, k))).requires_grad_()
    phi_xf = torch.from_numpy(rng.normal(size=(1, n, k))).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: symmetry_fmap(a, b, sym, ridge=1e-3),
                                    (phi_x, phi_xf))
    # rank-deficient Φ (all rows equal) must not give NaN or inf
    flat = torch.ones(1, n, k, requires_grad=True)
    C = symmetry_fmap(flat, flat, sym)
    C.sum().backward()
    assert torch.isfinite(C).all() and torch.isfinite(flat.grad).all()


# ----------------------------------------------------------------------------- L_euc

def test_loss_euc_zero_for_exact_map():
    rng = np.random.default_rng(4)
    n = 8
    map_xy = rng.permutation(n)
    p_y = torch.from_numpy(rng.normal(size=(1, n, 3)))
    phi_y = onehot(np.arange(n)[None], n)
    phi_x = onehot(map_xy[None], n)
    target = p_y[:, map_xy]
    assert loss_euc(phi_x, phi_y, p_y, target).item() < 1e-20


def test_loss_euc_matches_dense_and_mask():
    rng = np.random.default_rng(5)
    b, n, m, k = 2, 9, 7, 4
    phi_x = torch.from_numpy(rng.normal(size=(b, n, k)))
    phi_y = torch.from_numpy(rng.normal(size=(b, m, k)))
    p_y = torch.from_numpy(rng.normal(size=(b, m, 3)))
    target = torch.from_numpy(rng.normal(size=(b, n, 3)))
    mask = torch.from_numpy(rng.random((b, n)) > 0.3)
    S = dense_softmap(phi_x, phi_y)
    err = ((S @ p_y - target) ** 2).sum(-1) * mask
    expected = (err.sum(1) / n).mean()                      # paper's sum / n, mean over pairs
    assert torch.allclose(loss_euc(phi_x, phi_y, p_y, target, mask), expected)


# ----------------------------------------------------------------------------- L_lin

def test_loss_lin_zero_for_linear_symmetric_embedding():
    """Φ_Xf[sym] = Φ_X Cᵀ exactly, with well separated rows: C is found and L_lin ~ 0."""
    rng = np.random.default_rng(6)
    n, k = 10, 10
    sym = random_involution(n, rng, n_fixed=2)
    phi_x = onehot(rng.permutation(n)[None], k)             # distinct, far-apart rows
    C = torch.from_numpy(np.linalg.qr(rng.normal(size=(k, k)))[0])[None]
    phi_xf = torch.empty_like(phi_x)
    phi_xf[0, sym] = phi_x[0] @ C[0].T
    p_x = torch.from_numpy(rng.normal(size=(1, n, 3)))
    p_xf = flip(p_x)
    sym_t = torch.from_numpy(sym)[None]
    phi_hat = transform_embedding(phi_x, symmetry_fmap(phi_x, phi_xf, sym_t))
    target = p_xf[:, sym]
    assert loss_lin(phi_hat, phi_xf, p_xf, target).item() < 1e-12
    # and a wrong symmetry is penalised
    assert loss_lin(phi_hat, phi_xf, p_xf, p_xf).item() > 1e-2


def test_loss_lin_matches_dense():
    rng = np.random.default_rng(7)
    b, n, k = 2, 8, 3
    phi_hat, phi_xf = (torch.from_numpy(rng.normal(size=(b, n, k))) for _ in range(2))
    p_xf, target = (torch.from_numpy(rng.normal(size=(b, n, 3))) for _ in range(2))
    mask = torch.ones(b, n, dtype=torch.bool)
    mask[0, :3] = False
    err = ((dense_softmap(phi_hat, phi_xf) @ p_xf - target) ** 2).sum(-1) * mask
    assert torch.allclose(loss_lin(phi_hat, phi_xf, p_xf, target, mask), (err.sum(1) / n).mean())


# ----------------------------------------------------------------------------- L_comm

def _commuting_case(rng, n=10):
    """X, Y with symmetries and a map X -> Y such that sym_y ∘ T = T ∘ sym_x."""
    sym_x = random_involution(n, rng)
    map_xy = rng.permutation(n)                             # x_i -> y_{map_xy[i]}
    sym_y = np.empty(n, np.int64)
    sym_y[map_xy] = map_xy[sym_x]                           # sym_y(T(i)) = T(sym_x(i))
    phi_y = onehot(np.arange(n)[None], n)
    phi_x = onehot(map_xy[None], n)                         # S_XY ≈ Π_XY
    phi_xf = onehot(np.arange(n)[None], n)
    phi_x_hat = onehot(sym_x[None], n)                      # Σ_X ≈ Π_sym_x
    phi_yf = onehot(np.arange(n)[None], n)
    phi_y_hat = onehot(sym_y[None], n)                      # Σ_Y ≈ Π_sym_y
    p_y = torch.from_numpy(rng.normal(size=(1, n, 3)))
    return phi_x, phi_x_hat, phi_xf, phi_y, phi_y_hat, phi_yf, p_y


def test_loss_comm_zero_for_commuting_maps():
    rng = np.random.default_rng(8)
    args = _commuting_case(rng)
    assert loss_comm(*args).item() < 1e-9                   # the sqrt floor: 1e-10 / n
    # finite gradients at the exact zero (sqrt guarded)
    leaves = [a.clone().requires_grad_() for a in args]
    loss_comm(*leaves).backward()
    assert all(torch.isfinite(a.grad).all() for a in leaves)


def test_loss_comm_matches_dense():
    rng = np.random.default_rng(9)
    b, n, m, k = 2, 7, 6, 3
    phi_x, phi_x_hat, phi_xf = (torch.from_numpy(rng.normal(size=(b, n, k))) for _ in range(3))
    phi_y, phi_y_hat, phi_yf = (torch.from_numpy(rng.normal(size=(b, m, k))) for _ in range(3))
    p_y = torch.from_numpy(rng.normal(size=(b, m, 3)))
    S_xy = dense_softmap(phi_x, phi_y)
    Sig_x = dense_softmap(phi_x_hat, phi_xf)
    Sig_y = dense_softmap(phi_y_hat, phi_yf)
    diff = (S_xy @ Sig_y - Sig_x @ S_xy) @ p_y              # the paper's ‖·‖ on P_Y
    expected = (torch.linalg.matrix_norm(diff) / n).mean()
    got = loss_comm(phi_x, phi_x_hat, phi_xf, phi_y, phi_y_hat, phi_yf, p_y)
    assert torch.allclose(got, expected)
    # breaking the commutation of a commuting case makes the loss positive
    args = list(_commuting_case(rng))
    args[4] = onehot(np.arange(args[4].shape[1])[None], args[4].shape[2])  # Σ_Y = identity
    assert loss_comm(*args).item() > 1e-2


# ----------------------------------------------------------------------------- the total

def test_pair_losses_weights_and_ablation():
    rng = np.random.default_rng(10)
    b, n, k = 2, 12, 4
    t = lambda *s: torch.from_numpy(rng.normal(size=s))  # noqa: E731
    phi = [t(b, n, k) for _ in range(4)]
    sym = torch.from_numpy(np.stack([random_involution(n, rng) for _ in range(b)]))
    batch = {"p_y": t(b, n, 3), "euc_target": t(b, n, 3), "euc_mask": torch.ones(b, n, dtype=bool),
             "p_xf": t(b, n, 3), "p_yf": t(b, n, 3), "sym_x": sym, "sym_y": sym,
             "lin_target_x": t(b, n, 3), "lin_target_y": t(b, n, 3),
             "lin_mask_x": torch.ones(b, n, dtype=bool), "lin_mask_y": torch.ones(b, n, dtype=bool)}
    full = pair_losses(*phi, batch, lam=5.0, gam=2.0, ridge=0.0)
    assert torch.allclose(full["loss"], full["euc"] + 5.0 * full["lin"] + 2.0 * full["comm"])
    # each term against the paper's formulas with dense soft maps and numpy least squares
    phi_x, phi_xf, phi_y, phi_yf = phi
    S_xy = dense_softmap(phi_x, phi_y)
    euc = (((S_xy @ batch["p_y"] - batch["euc_target"]) ** 2).sum(-1).sum(1) / n).mean()
    lin, hats = 0.0, {}
    for key, ph, phf in (("x", phi_x, phi_xf), ("y", phi_y, phi_yf)):
        hat = torch.empty_like(ph)
        for i in range(b):                                  # Φ C^T ≈ Φ_f[sym], least squares
            Ct = np.linalg.lstsq(ph[i].numpy(), phf[i].numpy()[sym[i].numpy()], rcond=None)[0]
            hat[i] = ph[i] @ torch.from_numpy(Ct)
        hats[key] = hat
        err = ((dense_softmap(hat, phf) @ batch[f"p_{key}f"] - batch[f"lin_target_{key}"]) ** 2)
        lin = lin + (err.sum(-1).sum(1) / n).mean()
    Sig_x, Sig_y = dense_softmap(hats["x"], phi_xf), dense_softmap(hats["y"], phi_yf)
    comm = (torch.linalg.matrix_norm((S_xy @ Sig_y - Sig_x @ S_xy) @ batch["p_y"]) / n).mean()
    for term, want in (("euc", euc), ("lin", lin), ("comm", comm)):
        assert torch.allclose(full[term], want, rtol=1e-7), term
    euc = pair_losses(phi[0], None, phi[2], None, batch, lam=0.0, gam=0.0)
    assert euc["lin"] == 0 and euc["comm"] == 0 and torch.allclose(euc["loss"], full["euc"])
    ec = pair_losses(*phi, batch, lam=0.0, gam=2.0)
    assert ec["lin"] == 0 and torch.allclose(ec["comm"], full["comm"])


@pytest.mark.parametrize("lam,gam", [(5.0, 2.0), (1.0, 0.0), (0.0, 3.0)])
def test_pair_losses_shares_soft_maps_exactly(lam, gam):
    """The one-pass-per-soft-map total equals the separate term functions, value and gradient.

    The reference makes 6 soft-map passes (one per product in the three terms); pair_losses
    makes 3. Float64, with a partial symmetry and masks, so every code path is exercised.
    """
    rng = np.random.default_rng(11)
    b, n, k = 2, 40, 6
    t = lambda *s: torch.from_numpy(rng.normal(size=s))  # noqa: E731
    sym = np.stack([random_involution(n, rng) for _ in range(b)])
    sym[:, :5] = -1                                           # a counterpart cut away
    mask = torch.from_numpy(rng.random((b, n)) > 0.2)
    batch = {"p_y": t(b, n, 3), "euc_target": t(b, n, 3), "euc_mask": mask,
             "p_xf": t(b, n, 3), "p_yf": t(b, n, 3), "sym_x": torch.from_numpy(sym),
             "sym_y": torch.from_numpy(sym[::-1].copy()),
             "lin_target_x": t(b, n, 3), "lin_target_y": t(b, n, 3),
             "lin_mask_x": torch.from_numpy(sym >= 0), "lin_mask_y": ~mask}

    def leaves():
        return [t(b, n, k).requires_grad_() for _ in range(4)]

    phi = leaves()
    torch.manual_seed(0)
    got = pair_losses(*phi, batch, lam=lam, gam=gam)
    got["loss"].backward()
    phi_ref = [p.detach().clone().requires_grad_() for p in phi]
    px, pxf, py, pyf = phi_ref
    hx = transform_embedding(px, symmetry_fmap(px, pxf, batch["sym_x"]))
    hy = transform_embedding(py, symmetry_fmap(py, pyf, batch["sym_y"]))
    ref = loss_euc(px, py, batch["p_y"], batch["euc_target"], mask)
    if lam:
        ref = ref + lam * (loss_lin(hx, pxf, batch["p_xf"], batch["lin_target_x"],
                                    batch["lin_mask_x"])
                           + loss_lin(hy, pyf, batch["p_yf"], batch["lin_target_y"],
                                      batch["lin_mask_y"]))
    if gam:
        ref = ref + gam * loss_comm(px, hx, pxf, py, hy, pyf, batch["p_y"])
    ref.backward()
    assert torch.allclose(got["loss"], ref, rtol=1e-12)
    for p, q in zip(phi, phi_ref):
        assert torch.allclose(p.grad, q.grad, rtol=1e-9, atol=1e-12)
