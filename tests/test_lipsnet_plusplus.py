"""LipsNet++: the Fourier filter against NumPy's FFT, the Jacobian against autograd, and the
penalties' gradient reaching the parameters whatever the call order."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lipsnet import LipsNetPlusPlus


def make(seed: int = 0, **kw) -> LipsNetPlusPlus:
    torch.manual_seed(seed)
    kw = {"obs_dim": 3, "act_dim": 2, "history": 5, "hidden_sizes": (8,), **kw}
    return LipsNetPlusPlus(**kw)


@pytest.mark.parametrize("fft", ["1d", "2d"])
def test_filter_matches_numpy(fft: str) -> None:
    net = make(fft=fft, kernel_scale=0.5)
    with torch.no_grad():
        net.filter_kernel.normal_()
    x = torch.randn(4, 5, 3)
    w = net.filter_kernel.detach().double().numpy()
    w = w[..., 0] + 1j * w[..., 1]
    xn = x.double().numpy()
    if fft == "2d":
        ref = np.fft.irfft2(np.fft.rfft2(xn, axes=(1, 2), norm="ortho") * w, s=(5, 3),
                            axes=(1, 2), norm="ortho")
    else:
        ref = np.fft.irfft(np.fft.rfft(xn, axis=1, norm="ortho") * w, n=5, axis=1, norm="ortho")
    np.testing.assert_allclose(net.filtered(x).detach().numpy(), ref[:, -1, :], atol=1e-5)
    # the flattened window (oldest first, as FrameStackObservation + FlattenObservation give)
    np.testing.assert_allclose(net.filtered(x.reshape(4, 15)).detach().numpy(), ref[:, -1, :],
                               atol=1e-5)


@pytest.mark.parametrize("fft", ["1d", "2d"])
def test_initial_kernel_is_all_pass_on_the_newest_observation(fft: str) -> None:
    net = make(fft=fft, kernel_scale=0.0)
    x = torch.randn(6, 5, 3)
    torch.testing.assert_close(net.filtered(x), x[:, -1, :], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(net.eval()(x), net.mlp(x[:, -1, :]), atol=1e-5, rtol=1e-5)


def test_jacobian_matches_autograd() -> None:
    net = make(activation="tanh")
    z = torch.randn(3, 3)
    jac = net.jacobian(z)
    for b in range(3):
        ref = torch.autograd.functional.jacobian(net.mlp, z[b])
        torch.testing.assert_close(jac[b], ref)


def _grads(net: LipsNetPlusPlus) -> list[torch.Tensor]:
    return [p.grad.clone() for p in net.parameters()]


@pytest.mark.parametrize("fft", ["1d", "2d"])
def test_penalty_reaches_the_gradient_whatever_the_order(fft: str) -> None:
    x = torch.randn(7, 15)
    kw = {"fft": fft, "activation": "tanh", "filter_penalty": 0.3, "jacobian_penalty": 0.7}
    auto, manual = make(**kw), make(auto_penalty=False, **kw)
    manual.load_state_dict(auto.state_dict())
    opt = torch.optim.SGD(auto.parameters(), lr=0.1)
    out = auto(x)
    opt.zero_grad()  # after the forward pass: the CleanRL / SB3 order
    (out ** 2).sum().backward()
    y = manual(x)
    ((y ** 2).sum() + manual.penalty_loss(x)).backward()
    for g_auto, g_ref in zip(_grads(auto), _grads(manual), strict=True):
        torch.testing.assert_close(g_auto, g_ref)
    # the penalty term is not nothing: without it the gradient differs
    plain = make(auto_penalty=False, **kw)
    plain.load_state_dict(auto.state_dict())
    (plain(x) ** 2).sum().backward()
    assert not torch.allclose(plain.filter_kernel.grad, auto.filter_kernel.grad)
    assert not torch.allclose(plain.mlp[0].weight.grad, auto.mlp[0].weight.grad)


def test_filter_penalty_gradient_by_hand() -> None:
    net = make(filter_penalty=0.25, jacobian_penalty=0.0)
    x = torch.randn(2, 15)
    (net(x) * 0).sum().backward()  # the loss ignores the output: only the penalty is left
    torch.testing.assert_close(net.filter_kernel.grad, 2 * 0.25 * net.filter_kernel.detach())
    assert all(float(p.grad.abs().max()) == 0.0 for p in net.mlp.parameters())


def test_no_penalty_in_eval_or_no_grad() -> None:
    net = make(filter_penalty=1.0, jacobian_penalty=1.0)
    x = torch.randn(2, 15)
    net.eval()
    net(x).sum().backward()
    ref = make(filter_penalty=0.0, jacobian_penalty=0.0)
    ref.load_state_dict(net.state_dict())
    ref(x).sum().backward()
    torch.testing.assert_close(net.filter_kernel.grad, ref.filter_kernel.grad)
    with torch.no_grad():
        assert not net.train()(x).requires_grad


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="history"):
        LipsNetPlusPlus(2, 1, history=0)
    with pytest.raises(ValueError, match="fft"):
        LipsNetPlusPlus(2, 1, fft="3d")
    with pytest.raises(ValueError, match="filter_penalty"):
        LipsNetPlusPlus(2, 1, filter_penalty=-1.0)
    with pytest.raises(ValueError, match="activation"):
        LipsNetPlusPlus(2, 1, activation="swish")
    with pytest.raises(ValueError, match=r"\(B, 40\)"):
        LipsNetPlusPlus(2, 1)(torch.zeros(3, 7))


def test_arguments_checked_as_every_lipsnet_class_checks_them() -> None:
    """The lipsnet.validation rules: numpy integers are sizes, strings and bools are not."""
    net = LipsNetPlusPlus(np.int64(2), np.int32(1), history=np.int64(4), hidden_sizes=[8])
    assert (net.obs_dim, net.act_dim, net.history) == (2, 1, 4)
    assert type(net.history) is int
    for bad in ((8, 0), (8, 2.5), (True,)):
        with pytest.raises(ValueError, match="hidden_sizes must contain positive ints"):
            LipsNetPlusPlus(2, 1, history=4, hidden_sizes=bad)
    with pytest.raises(TypeError, match="hidden_sizes must be a sequence"):
        LipsNetPlusPlus(2, 1, history=4, hidden_sizes=64)
    for name in ("filter_penalty", "jacobian_penalty", "kernel_scale"):
        with pytest.raises(TypeError, match=f"{name} must be a finite number >= 0"):
            LipsNetPlusPlus(2, 1, history=4, **{name: "0.1"})
        with pytest.raises(ValueError, match=f"{name} must be a finite number >= 0"):
            LipsNetPlusPlus(2, 1, history=4, **{name: float("nan")})
    with pytest.raises(ValueError, match="obs_dim must be a positive int"):
        LipsNetPlusPlus(True, 1)


def test_jacobian_of_the_network_in_train_mode() -> None:
    """torch.func transforms of the whole network work in train mode (no penalty there)."""
    net = make(activation="tanh", jacobian_penalty=0.5)
    x = torch.randn(15)
    jac_train = torch.func.jacrev(lambda v: net(v[None])[0])(x)
    jac_eval = torch.func.jacrev(lambda v: net.eval()(v[None])[0])(x)
    torch.testing.assert_close(jac_train, jac_eval)


@pytest.mark.parametrize("fft", ["1d", "2d"])
def test_inputs_checked_as_lipsnet_checks_them(fft: str) -> None:
    """The same errors as LipsNet's for NaN/inf in training, integer tensors and NumPy input,
    and an empty batch is an empty action (forward, backward, penalty) instead of an FFT
    error."""
    from lipsnet import LipsNet

    net = LipsNetPlusPlus(obs_dim=2, act_dim=1, history=4, fft=fft, jacobian_penalty=0.1)
    ref = LipsNet(8, 1)
    bad = [torch.full((3, 8), float("nan")), torch.full((3, 8), float("inf")),
           torch.zeros(3, 8, dtype=torch.int64), np.zeros((3, 8), np.float32)]
    for x in bad:
        with pytest.raises((TypeError, ValueError)) as got:
            net.train()(x)
        with pytest.raises(type(got.value)) as want:
            ref.train()(x)
        assert str(got.value) == str(want.value)
    net.eval()(torch.full((3, 8), float("nan")))  # eval mode skips the finiteness check
    net.train()
    empty = torch.zeros(0, 8, requires_grad=True)
    out = net(empty)
    assert out.shape == (0, 1)
    out.sum().backward()
    assert empty.grad is not None and empty.grad.shape == (0, 8)
    penalty = net.penalty_loss(empty)
    assert penalty.item() == 0.0 and penalty.requires_grad


def test_an_eps_that_is_zero_in_float32_is_refused() -> None:
    from lipsnet import LipsNet

    assert np.float32(1e-50) == 0
    with pytest.raises(ValueError, match="eps must be at least 1.18e-38"):
        LipsNet(2, 1, eps=1e-50)
    assert LipsNet(2, 1, eps=1e-30).eps == 1e-30
