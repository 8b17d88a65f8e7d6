"""MLP-SN: per-layer spectral norms, product bound, bad input."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from lipsnet import MLPSN, pair_ratios


def converge(net: MLPSN, n_in: int, steps: int = 30) -> None:
    net.train()
    with torch.no_grad():
        for _ in range(steps):
            net(torch.randn(2, n_in))


@pytest.mark.parametrize(
    ("hidden", "norms"), [((64, 64), (1.0, 2.0, 0.5)), ((32,), (3.0, 0.25)), ((), (0.7,))]
)
def test_layer_norms_after_power_iteration(hidden: tuple, norms: tuple) -> None:
    torch.manual_seed(0)
    net = MLPSN(5, 3, hidden, norms, n_power_iterations=5)
    converge(net, 5)
    got = net.layer_spectral_norms()  # exact SVD of the effective weights
    for g, want in zip(got, norms, strict=True):
        assert g == pytest.approx(want, rel=1e-3)
    assert net.lipschitz_bound == pytest.approx(math.prod(norms))


def test_scalar_norm_and_bound_holds_on_pairs() -> None:
    torch.manual_seed(1)
    net = MLPSN(4, 2, (32, 32), 1.5, n_power_iterations=5)
    converge(net, 4)
    net.eval()
    assert net.layer_norms == (1.5, 1.5, 1.5)
    x1, x2 = 3 * torch.randn(500, 4), 3 * torch.randn(500, 4)
    r = pair_ratios(net, x1, x2)
    assert (r <= net.lipschitz_bound * (1 + 1e-3)).all()


def test_activation_lipschitz_enters_bound() -> None:
    net = MLPSN(2, 1, (8, 8), (1.0, 1.0, 1.0), activation=lambda: nn.LeakyReLU(2.0))
    assert net.lipschitz_bound == pytest.approx(4.0)
    assert MLPSN(2, 1, (8,), (2.0, 2.0), activation=nn.Tanh).lipschitz_bound == 4.0


def test_eval_mode_freezes_weights() -> None:
    torch.manual_seed(2)
    net = MLPSN(3, 1, (16,), (1.0, 1.0)).eval()
    x = torch.randn(5, 3)
    torch.testing.assert_close(net(x), net(x))
    assert net(torch.randn(3)).shape == (1,)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"layer_norms": (1.0, 1.0)}, ValueError, "3 entries"),
        ({"layer_norms": (1.0, 0.0, 1.0)}, ValueError, "positive finite"),
        ({"layer_norms": (1.0, math.inf, 1.0)}, ValueError, "finite"),
        ({"activation": nn.SiLU}, ValueError, "Lipschitz"),
        ({"activation": nn.Dropout}, ValueError, "random"),
        ({"n_power_iterations": 0}, ValueError, "n_power_iterations"),
    ],
)
def test_bad_construction(kwargs: dict, exc: type, match: str) -> None:
    args = {"in_features": 3, "out_features": 1, "hidden_sizes": (8, 8), "layer_norms": 1.0}
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        MLPSN(**args)


def test_bad_input() -> None:
    net = MLPSN(3, 1, (8,), 1.0)
    with pytest.raises(ValueError, match="shape"):
        net(torch.randn(4, 2))
    with pytest.raises(ValueError, match="NaN"):
        net(torch.tensor([[0.0, math.inf, 1.0]]))


def test_empty_batch() -> None:
    net = MLPSN(3, 2, (8,), 1.0)
    for training in (True, False):
        net.train(training)
        assert net(torch.zeros(0, 3)).shape == (0, 2)


def test_saved_through_its_state_dict_not_whole(tmp_path) -> None:  # noqa: ANN001
    """What the docstring promises: the state_dict round trip is exact (power-iteration
    vectors included); the module itself does not pickle (torch's parametrize refuses)."""
    import io
    import pickle

    from lipsnet import MLPSN

    torch.manual_seed(0)
    net = MLPSN(3, 2, (8, 8), [1.0, 2.0, 0.5])
    x = torch.randn(5, 3)
    for _ in range(3):
        net.train()(x)  # move the power iteration's vectors
    buf = io.BytesIO()
    torch.save(net.state_dict(), buf)
    buf.seek(0)
    again = MLPSN(3, 2, (8, 8), [1.0, 2.0, 0.5])
    again.load_state_dict(torch.load(buf, weights_only=True))
    for mode in ("eval", "train"):
        assert torch.equal(getattr(net, mode)()(x), getattr(again, mode)()(x))
    with pytest.raises(RuntimeError, match="state_dict"):
        pickle.dumps(net)
    assert "state_dict()" in MLPSN.__doc__ and "cannot be pickled" in MLPSN.__doc__
