"""The PointNet backbone: shapes, widths, the un-formed concatenation, equivariance."""
import pytest
import torch

from canon.nets.pointnet import PointNetSeg, build_model, max_pool, widen


@pytest.fixture(scope="module")
def small():
    torch.manual_seed(0)
    return build_model(k=7, width=0.25)


def test_output_shapes(small):
    P = torch.randn(3, 50, 3)
    assert small(P).shape == (3, 50, 7)
    assert small(P[0]).shape == (50, 7)                     # unbatched (n, 3) -> (n, k)
    with pytest.raises(ValueError, match=r"\(b, n, 3\)"):
        small(torch.randn(2, 50, 2))


def test_width_and_k_change_the_network():
    full = PointNetSeg()
    half = PointNetSeg(width=0.5, k=40)
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert full.arch() == {"k": 50, "width": 1.0, "norm": "layer"}
    assert full.out.out_features == 50 and half.out.out_features == 40
    assert full.glob[-1].linear.out_features == 1024 and half.glob[-1].linear.out_features == 512
    assert 3.5 < count(full) / count(half) < 4.5            # widths halve -> ~1/4 weights
    with pytest.raises(ValueError, match="unknown norm"):
        PointNetSeg(norm="group")


def test_head_equals_linear_on_concatenation(small):
    """local W_l + global W_g is the PointNet head Linear([local | global])."""
    P = torch.randn(2, 30, 3)
    local = small.local(P)
    glob = small.glob(local).amax(1, keepdim=True)
    cat = torch.cat([local, glob.expand(-1, P.shape[1], -1)], dim=-1)
    W = torch.cat([small.head_local.weight, small.head_global.weight], dim=1)
    ref = cat @ W.T + small.head_local.bias
    got = small.head_local(local) + small.head_global(glob)
    assert torch.allclose(got, ref, atol=1e-5)


@pytest.mark.parametrize("norm", ["none", "layer", "batch"])
def test_permutation_equivariant_and_batch_independent(norm):
    torch.manual_seed(1)
    model = PointNetSeg(k=5, width=0.25, norm=norm).eval()
    P = torch.randn(2, 40, 3)
    perm = torch.randperm(40)
    with torch.no_grad():
        out = model(P)
        assert torch.allclose(model(P[:, perm]), out[:, perm], atol=1e-5)
        # Siamese use: a cloud's embedding does not depend on the others of the batch
        assert torch.allclose(model(P[1:]), out[1:], atol=1e-5)


def test_gradients_reach_every_parameter(small):
    P = torch.randn(2, 20, 3)
    small.zero_grad()
    small(P).square().sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in small.parameters())


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32, torch.bfloat16, torch.float16])
def test_max_pool_matches_amax_values_and_gradient(dtype):
    """Values equal torch's amax; without ties the gradient is amax's (each channel's upstream
    gradient at its arg-max point, zero elsewhere), negative values and -0 included."""
    g = torch.Generator().manual_seed(3)
    shift = torch.where(torch.arange(70) % 2 == 0, -5.0, 0.0)   # even channels all < 0
    h = (torch.randn(3, 257, 70, generator=g) + shift).to(dtype)
    h[0, 5, 0] = -0.0
    h = h.requires_grad_()
    w = torch.randn(3, 1, 70, generator=g).to(dtype)
    (max_pool(h) * w).sum().backward()
    ref = h.detach().clone().requires_grad_()
    (ref.amax(dim=1, keepdim=True) * w).sum().backward()
    assert torch.equal(max_pool(h.detach()), ref.detach().amax(dim=1, keepdim=True))
    ties = (ref.detach() == ref.detach().amax(dim=1, keepdim=True)).sum(1, keepdim=True) > 1
    assert torch.equal(h.grad * ~ties, ref.grad * ~ties)
    assert h.grad.dtype == dtype and ((h.grad != 0).sum(1) == 1).all()   # one point each


def test_max_pool_ties_give_the_weights_amax_gradient():
    """Duplicated points tie in every channel: the gradient goes to the first of them, and
    every parameter's gradient equals the one through torch's amax (float64, exact)."""
    torch.manual_seed(4)
    net = build_model(k=5, width=0.25).double()
    P = torch.randn(2, 40, 3, dtype=torch.float64)
    P[:, 20:] = P[:, :20]                                      # every point twice
    net(P).square().sum().backward()
    got = [p.grad.clone() for p in net.parameters()]
    net.zero_grad()
    h = net.glob(net.local(P))
    assert (h.detach() == h.detach().amax(1, keepdim=True)).sum(1).min() >= 2   # all tie
    local = net.local(P)
    glob = net.glob(local).amax(dim=1, keepdim=True)
    out = net.out(net.head(torch.relu(net.head_norm(net.head_local(local)
                                                    + net.head_global(glob)))))
    out.square().sum().backward()
    for a, p in zip(got, net.parameters()):
        assert torch.allclose(a, p.grad, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("norm", ["layer", "none"])
@pytest.mark.parametrize("factor", [2, 3])
def test_widen_computes_the_same_function(norm, factor):
    torch.manual_seed(1)
    net = build_model(k=9, width=0.25, norm=norm).double()
    with torch.no_grad():                     # LayerNorm's affine away from (1, 0)
        for p in net.parameters():
            p.add_(0.1 * torch.randn_like(p))
    wide = widen(net, factor, seed=4)
    assert wide.arch() == {"k": 9, "width": 0.25 * factor, "norm": norm}
    assert wide.local[0].linear.weight.shape == (16 * factor, 3)
    P = torch.randn(2, 300, 3, dtype=torch.float64)
    torch.testing.assert_close(wide(P), net(P), rtol=1e-12, atol=1e-12)


def test_widen_copies_separate_under_training():
    """Equal shares keep a channel's copies equal for ever; the random shares do not."""
    torch.manual_seed(2)
    net = build_model(k=5, width=0.25).double()
    P = torch.randn(2, 100, 3, dtype=torch.float64)
    gaps = {}
    for jitter in (0.0, 0.5):
        wide = widen(net, 2, jitter=jitter)
        wide(P).square().sum().backward()
        g = wide.local[0].linear.weight.grad            # (32, 3): rows j and j + 16 copy j
        gaps[jitter] = (g[:16] - g[16:]).abs().max().item()
    assert gaps[0.0] < 1e-12 and gaps[0.5] > 1e-6


def test_widen_refuses_what_it_cannot_tile():
    net = build_model(k=5, width=0.25, norm="batch")
    with pytest.raises(ValueError, match="norm"):
        widen(net, 2)
    with pytest.raises(ValueError, match="integer"):
        widen(build_model(k=5, width=0.25), 1.5)
