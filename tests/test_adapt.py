"""Test-time adaptation (canon.matching.adapt): the functional map of a soft map against a
dense product, the unlabelled losses against the closed cases (the identity map: all
zero; a shuffled map: far from it), the adapted network against the shipped one (no steps:
exactly its embeddings, whichever layers are trained; the shipped weights unchanged), its
losses falling, and the evaluation command line."""
import json

import numpy as np
import pytest
import torch

from canon.losses.softmap import softmap_dense
from canon.matching.adapt import (AdaptConfig, _unit_area, adapt_pair, fmap_losses,
                                  fmap_of_softmap)
from canon.matching.api import embed, load_model
from canon.matching.refine import spectral_basis
from data_tools.sources.toy import build_shape


@pytest.fixture(scope="module")
def pair():
    """Two toy bodies in different poses, with their true map X -> Y."""
    x, y = build_shape(0, 0, 3, "test"), build_shape(1, 0, 3, "test")
    inv_y = np.empty(y.n, np.int64)
    inv_y[y.ref_map] = np.arange(y.n)
    return x, y, inv_y[x.ref_map]


def test_fmap_of_a_softmap_is_the_dense_product():
    """C = Φ_X^T diag(m_X) S(A, B) Φ_Y, with S formed densely."""
    g = torch.Generator().manual_seed(0)
    A, B = torch.randn(40, 6, generator=g), torch.randn(55, 6, generator=g)
    ex, ey = torch.randn(40, 5, generator=g), torch.randn(55, 5, generator=g)
    mx = torch.rand(40, generator=g)
    want = ex.T @ torch.diag(mx) @ softmap_dense(A, B, ey)
    torch.testing.assert_close(fmap_of_softmap(A, B, ex, mx, ey), want, rtol=1e-4, atol=1e-5)


def test_losses_vanish_for_the_identity_and_not_for_a_shuffle(pair):
    """A shape onto itself through a sharp soft map (embedding = 200 x coordinates): C = I,
    every loss ~0; the same through a random shuffle of the points: far from it."""
    x, _, _ = pair
    ev, m, lam = _unit_area(spectral_basis(x.points, x.faces, 20), 20)
    phi = torch.from_numpy(200.0 * x.points.astype(np.float32))
    C = fmap_of_softmap(phi, phi, ev, m, ev)
    torch.testing.assert_close(C, torch.eye(20), atol=2e-3, rtol=0)
    same = fmap_losses(C, C, lam, lam)
    assert all(v < 1e-5 for v in same.values()), same
    perm = torch.from_numpy(np.random.default_rng(0).permutation(x.n))
    C_xy = fmap_of_softmap(phi, phi[perm], ev, m, ev)       # x_i -> the point perm^-1(i)
    C_yx = fmap_of_softmap(phi[perm], phi, ev, m, ev)
    shuffled = fmap_losses(C_xy, C_yx, lam, lam)
    assert shuffled["bij"] > 0.02 and shuffled["orth"] > 0.02, shuffled
    assert shuffled["lap"] > 100 * same["lap"] + 1e-4, (shuffled, same)


@pytest.mark.parametrize("blocks", [0, 2, 4])
def test_no_steps_gives_the_networks_own_embeddings(pair, blocks):
    """The split into a frozen prefix and a trained head recomposes the network exactly."""
    x, y, _ = pair
    model = load_model("faust_r_dn")
    got_x, got_y = adapt_pair(model, x.points, y.points, x.faces, y.faces,
                              AdaptConfig(steps=0, blocks=blocks))
    np.testing.assert_allclose(got_x, embed(model, x.points, faces=x.faces), atol=1e-4)
    np.testing.assert_allclose(got_y, embed(model, y.points, faces=y.faces), atol=1e-4)


def test_adaptation_lowers_its_losses_and_leaves_the_model_alone(pair):
    x, y, truth = pair
    model = load_model("faust_r_dn")
    before = {k: v.clone() for k, v in model.state_dict().items()}
    history = []
    phi_x, phi_y = adapt_pair(model, x.points, y.points, x.faces, y.faces,
                              AdaptConfig(steps=12, lr=1e-3, blocks=1, points=None), history)
    assert len(history) == 12
    first, last = history[0], history[-1]
    assert last["bij"] + last["orth"] < 0.8 * (first["bij"] + first["orth"]), (first, last)
    assert phi_x.shape == (x.n, 50) and phi_y.shape == (y.n, 50)
    for k, v in model.state_dict().items():
        assert torch.equal(v, before[k]), k
    with pytest.raises(TypeError, match="DiffusionNet"):
        adapt_pair(load_model("faust_r"), x.points, y.points, x.faces, y.faces)
    with pytest.raises(ValueError, match="steps >= 0"):
        AdaptConfig(steps=-1)


def test_evaluate_adapt_writes_the_method_and_refuses_rotation(tmp_path):
    from canon.evaluation.evaluate import main
    from data_tools.prepare import main as prepare

    data = tmp_path / "toy"
    assert prepare(["toy", "--out", str(data), "--count", "2", "--val-count", "0",
                    "--test-count", "2", "--geodesics", "exact", "--no-progress"]) in (0, None)
    out = tmp_path / "r"
    assert main(["--checkpoint", "faust_r_dn", "--data", str(data), "--max-pairs", "2",
                 "--adapt", "3", "--adapt-blocks", "0", "--out", str(out),
                 "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "3 Adam steps" in summary["map"]
    assert "the output layer on" in summary["map"]
    with pytest.raises(SystemExit, match="--rotate"):
        main(["--checkpoint", "faust_r_dn", "--data", str(data), "--max-pairs", "2",
              "--adapt", "3", "--rotate", "so3", "--out", str(tmp_path / "s"),
              "--no-progress"])


def test_canon_match_adapt_equals_the_function_and_refuses_a_pointnet(tmp_path, pair, capsys):
    """``canon match --adapt STEPS``: the map of :func:`adapted_map` at those steps; a
    PointNet model is refused by name."""
    from canon.cli.match import main
    from canon.matching.adapt import adapted_map
    from data_tools.io import write_mesh

    x, y, _ = pair
    write_mesh(tmp_path / "x.off", x.points, x.faces)
    write_mesh(tmp_path / "y.off", y.points, y.faces)
    argv = [str(tmp_path / "x.off"), str(tmp_path / "y.off"), "--model", "faust_r_dn",
            "--no-picture", "--out", str(tmp_path / "m"), "--adapt", "4"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "after test-time adaptation of each pair: 4 Adam steps" in out and "adapt " in out
    from data_tools.io import read_mesh

    PX, FX = read_mesh(tmp_path / "x.off")[:2]
    PY, FY = read_mesh(tmp_path / "y.off")[:2]
    want = adapted_map(load_model("faust_r_dn"), PX, PY, FX, FY, AdaptConfig(steps=4))
    np.testing.assert_array_equal(np.load(tmp_path / "m" / "map.npy"), want)
    assert main(argv[:2] + ["--model", "faust_r", "--no-picture", "--out",
                            str(tmp_path / "p"), "--adapt", "4"]) == 2
    assert "not a DiffusionNet model" in capsys.readouterr().err
