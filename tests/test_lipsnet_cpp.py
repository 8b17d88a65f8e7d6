"""The opt-in C++ training node (lipsnet.cpp, mgn.cpp) against autograd through the same forward.

Every comparison builds two nets with identical weights, one with ``fused_backward=True`` and
one with ``fused_backward=False`` (the default path), and checks in float64 that the outputs and
all parameter gradients agree; a guard checks that the node really computed the first one, so
no test compares autograd with itself. The node is built (once, cached) when the first test
here runs, never at collection; without a C++ compiler or ninja, or with ``LIPSNET_CPP=0``,
these tests are skipped with that reason.
"""

from __future__ import annotations

import copy
import functools
import importlib

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from lipsnet import LipsNet, cpp, training_path
from lipsnet.activations import REGISTRY
from lipsnet.jacobian import dims_of, plan, read_mlp

_BLOCKER = cpp.not_buildable_reason()
pytestmark = [
    pytest.mark.skipif(_BLOCKER is not None, reason=f"the C++ node cannot be built: {_BLOCKER}"),
    pytest.mark.usefixtures("node"),
    # one test worker (pytest -n with --dist loadgroup) builds the node while the others run
    # other tests, instead of waiting for its build lock
    pytest.mark.xdist_group("lipsnet-cpp"),
    # building the node takes 30-60 s of a core on a fresh machine: the slow set (-m slow)
    pytest.mark.slow,
]


@pytest.fixture(scope="module")
def node():
    """The extension, built here on first use (a toolchain is present: a failure is a bug)."""
    ext = cpp.load()
    assert ext is not None, cpp.unavailable_reason()
    return ext


def applies(net: LipsNet, batch: int) -> bool:
    """Whether the node's plan condition holds (output-first rows, no Gram shortcut)."""
    p = plan(dims_of(read_mlp(net.f).weights), batch)
    return p.output_first and not p.gram

F_ACTS = {
    "relu": nn.ReLU,
    "leaky": functools.partial(nn.LeakyReLU, 0.1),
    "hardtanh": nn.Hardtanh,
    "relu6": nn.ReLU6,
    "identity": nn.Identity,
}
K_ACTS = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "sigmoid": nn.Sigmoid,
    "leaky": functools.partial(nn.LeakyReLU, 0.2),
    "identity": nn.Identity,
    "hardtanh": nn.Hardtanh,
    "softplus2": functools.partial(nn.Softplus, 2.0, 5.0),
}


def is_fused(out: torch.Tensor) -> bool:
    """Whether the C++ node computed ``out`` (squash / bounds add tanh and addcmul after it)."""
    frontier = [out.grad_fn]
    for _ in range(3):
        if any(fn is not None and "LipsNetMGN" in fn.name() for fn in frontier):
            return True
        frontier = [nxt for fn in frontier if fn is not None for nxt, _ in fn.next_functions]
    return False


def pair(n_in: int, n_out: int, **kw) -> tuple[LipsNet, LipsNet]:
    torch.manual_seed(0)
    kw.setdefault("fused_backward", True)
    fused = LipsNet(n_in, n_out, **kw).double()
    ref = copy.deepcopy(fused)
    ref.fused_backward = False
    return fused, ref


def check_same_gradients(
    fused: LipsNet, ref: LipsNet, x: torch.Tensor, expect_fused: bool | None = True
) -> None:
    """``expect_fused`` None: whatever the plan says (random shapes)."""
    w = torch.randn(x.shape[0], fused.out_features, dtype=x.dtype)
    out_f, out_r = fused(x), ref(x)
    if expect_fused is None:
        expect_fused = applies(fused, x.shape[0])
    assert is_fused(out_f) == expect_fused
    assert not is_fused(out_r)
    torch.testing.assert_close(out_f, out_r, rtol=1e-12, atol=1e-12)
    (out_f * w).sum().backward()
    (out_r * w).sum().backward()
    named_r = dict(ref.named_parameters())
    for name, p in fused.named_parameters():
        q = named_r[name]
        assert (p.grad is None) == (q.grad is None), name
        if p.grad is not None:
            torch.testing.assert_close(p.grad, q.grad, rtol=1e-10, atol=1e-12, msg=name)


@pytest.mark.parametrize("local", [True, False], ids=["L", "G"])
@pytest.mark.parametrize("act", list(F_ACTS))
@pytest.mark.parametrize(
    "n_in,n_out,hidden",
    [(24, 6, (64, 64)), (5, 3, (16,)), (9, 4, (8, 12, 6)), (2, 1, (4, 4)), (15, 1, (64, 64))],
)
def test_gradients_equal_autograd(local, act, n_in, n_out, hidden) -> None:
    fused, ref = pair(
        n_in, n_out, local=local, hidden_sizes=hidden, activation=F_ACTS[act], penalty=0.1
    )
    for batch in (9, 1):
        fused.zero_grad()
        ref.zero_grad()
        check_same_gradients(fused, ref, torch.randn(batch, n_in, dtype=torch.float64))


@pytest.mark.parametrize("k_act", list(K_ACTS))
@pytest.mark.parametrize("k_hidden", [(32,), (), (8, 5)])
def test_k_network_gradients_equal_autograd(k_act, k_hidden) -> None:
    fused, ref = pair(
        6, 3, k_activation=K_ACTS[k_act], k_hidden_sizes=k_hidden, penalty=0.3, k_init=0.5
    )
    check_same_gradients(fused, ref, torch.randn(5, 6, dtype=torch.float64))


@pytest.mark.parametrize("bounds", [False, True])
def test_squash_and_bounds(bounds: bool) -> None:
    kw = {"action_low": [-2.0, 0.0, 1.0], "action_high": [2.0, 1.0, 5.0]} if bounds else {}
    fused, ref = pair(8, 3, squash=True, **kw)
    check_same_gradients(fused, ref, torch.randn(11, 8, dtype=torch.float64))


@settings(max_examples=30, deadline=None)
@given(
    n_in=st.integers(1, 12),
    n_out=st.integers(1, 6),
    hidden=st.lists(st.integers(1, 10), min_size=1, max_size=3),
    batch=st.integers(1, 17),
    local=st.booleans(),
    penalty=st.sampled_from([0.0, 1e-3, 0.5]),
    seed=st.integers(0, 2**16),
)
def test_random_shapes(n_in, n_out, hidden, batch, local, penalty, seed) -> None:
    fused, ref = pair(n_in, n_out, local=local, hidden_sizes=hidden, penalty=penalty)
    torch.manual_seed(seed)
    x = torch.randn(batch, n_in, dtype=torch.float64) * 3
    check_same_gradients(fused, ref, x, expect_fused=None)


@pytest.mark.parametrize(
    "case",
    ["spectral norm", "input requires grad", "out > in", "wide input (Gram)", "prelu",
     "switched off", "elu in K", "no bias", "no hidden layer", "tanh f"],
)
def test_autograd_path_where_the_node_does_not_apply(case: str) -> None:
    kw: dict = {}
    n_in, n_out, batch = 6, 3, 5
    if case == "wide input (Gram)":
        n_in, n_out, batch = 376, 17, 100
    elif case == "spectral norm":
        kw["norm"] = "spectral"
    elif case == "out > in":
        n_in, n_out = 3, 6
    elif case == "prelu":
        kw["activation"] = nn.PReLU
    elif case == "switched off":
        kw["fused_backward"] = False
    elif case == "elu in K":
        kw["k_activation"] = nn.ELU
    elif case == "no hidden layer":
        kw["hidden_sizes"] = ()
    elif case == "tanh f":
        kw["activation"] = nn.Tanh
    fused, ref = pair(n_in, n_out, **kw)
    if case == "no bias":
        for net in (fused, ref):
            torch.manual_seed(1)
            net.f[0] = nn.Linear(n_in, 64, bias=False).double()
    x = torch.randn(batch, n_in, dtype=torch.float64)
    if case == "input requires grad":
        x.requires_grad_(True)
    check_same_gradients(fused, ref, x, expect_fused=False)


def test_input_gradient_through_the_autograd_path() -> None:
    """An input that requires grad (e.g. an audit of d action / d state) gets exact gradients."""
    fused, _ = pair(6, 3)
    fused.eval()  # (in train mode the penalty's gradient would reach x through K(x) as well)
    x = torch.randn(4, 6, dtype=torch.float64, requires_grad=True)
    gx = torch.autograd.grad(fused(x).sum(), x)[0]
    want = torch.func.vmap(torch.func.jacrev(lambda v: fused(v.unsqueeze(0)).squeeze(0)))(
        x.detach()
    ).sum(1)
    torch.testing.assert_close(gx, want, rtol=1e-10, atol=1e-12)


def test_double_backward_is_refused_with_the_way_out() -> None:
    fused, ref = pair(6, 3)
    x = torch.randn(4, 6, dtype=torch.float64)
    with pytest.raises(RuntimeError, match="fused_backward=False"):
        torch.autograd.grad(fused(x).square().sum(), list(fused.f.parameters()), create_graph=True)
    # the autograd path supports it
    grads = torch.autograd.grad(
        ref(x).square().sum(), list(ref.f.parameters()), create_graph=True
    )
    sum(g.square().sum() for g in grads).backward()
    assert ref.f[0].weight.grad is not None


def test_weights_changed_between_forward_and_backward_are_caught() -> None:
    fused, _ = pair(6, 3)
    out = fused(torch.randn(4, 6, dtype=torch.float64))
    with torch.no_grad():
        fused.f[0].weight.add_(1.0)
    with pytest.raises(RuntimeError, match="modified by an inplace operation"):
        out.sum().backward()


def test_eval_mode_with_grad_has_no_penalty_and_matches() -> None:
    fused, ref = pair(6, 3, penalty=0.5)
    fused.eval()
    ref.eval()
    check_same_gradients(fused, ref, torch.randn(7, 6, dtype=torch.float64))


def test_frozen_k_still_trains_f() -> None:
    fused, ref = pair(6, 3, penalty=0.5)
    for net in (fused, ref):
        for p in net.k_parameters():
            p.requires_grad_(False)
    check_same_gradients(fused, ref, torch.randn(7, 6, dtype=torch.float64))
    assert all(p.grad is None for p in fused.k_parameters())


def test_replaced_parameter_is_used() -> None:
    """The node reads the current parameters, so a replaced Parameter is never stale."""
    fused, ref = pair(6, 3)
    new = nn.Parameter(torch.randn_like(fused.f[0].weight))
    fused.f[0].weight = new
    ref.f[0].weight = nn.Parameter(new.detach().clone())
    check_same_gradients(fused, ref, torch.randn(5, 6, dtype=torch.float64))
    assert new.grad is not None


@pytest.mark.parametrize("layout", ["transposed", "expanded", "sliced"])
def test_strided_inputs(layout: str) -> None:
    fused_net, ref = pair(24, 6)
    if layout == "transposed":
        x = torch.randn(24, 8, dtype=torch.float64).t()
    elif layout == "expanded":
        x = torch.randn(1, 24, dtype=torch.float64).expand(5, 24)
    else:
        x = torch.randn(7, 48, dtype=torch.float64)[:, ::2]
    assert not x.is_contiguous()
    check_same_gradients(fused_net, ref, x)


def test_float32() -> None:
    """The default dtype: the same numbers up to float32 rounding."""
    torch.manual_seed(0)
    fused_net = LipsNet(24, 6, penalty=0.1, fused_backward=True)
    ref = copy.deepcopy(fused_net)
    ref.fused_backward = False
    x = torch.randn(32, 24)
    out_f, out_r = fused_net(x), ref(x)
    assert is_fused(out_f)
    torch.testing.assert_close(out_f, out_r, rtol=1e-5, atol=1e-6)
    out_f.square().mean().backward()
    out_r.square().mean().backward()
    for p, q in zip(fused_net.parameters(), ref.parameters(), strict=True):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-4, atol=1e-6)


def test_activation_codes_come_from_the_extension(node) -> None:
    """Every registered activation the node can compute has a code in the extension's own
    table, and every code there is a registered kind: the two lists cannot drift apart."""
    node_kinds = {spec.kind for spec in REGISTRY.values() if spec.node_args is not None}
    assert node_kinds == set(node.ACTIVATIONS)
    assert len(set(node.ACTIVATIONS.values())) == len(node.ACTIVATIONS)
    pl = {spec.kind for spec in REGISTRY.values() if spec.piecewise_linear}
    assert set(node.PIECEWISE_LINEAR) <= pl & node_kinds


def test_training_path_names_the_node() -> None:
    net = LipsNet(6, 3, fused_backward=True)
    assert training_path(net) == "cpp"
    assert training_path(nn.Sequential(nn.Linear(4, 6), net)) == "cpp"
    assert training_path(LipsNet(6, 3, fused_backward=False)) == "autograd"
    assert training_path(LipsNet(6, 3, norm="spectral", fused_backward=True)) == "autograd"
    assert training_path(nn.Linear(3, 3)) == "autograd"


def test_replica_computes_with_its_own_parameters(monkeypatch: pytest.MonkeyPatch) -> None:
    """``torch.nn.parallel.replicate`` on CPU (its device broadcast replaced by clones, as in
    test_lipsnet_network.py): the node reads the replica's tensors."""
    rep = importlib.import_module("torch.nn.parallel.replicate")
    monkeypatch.setattr(rep, "_broadcast_coalesced_reshape",
                        lambda ts, devices, detach=False: [[t.clone() for t in ts]
                                                           for _ in devices])
    monkeypatch.setattr(rep, "_get_device_index", lambda device, optional=False: 0)
    fused_net, _ = pair(6, 3)
    x = torch.randn(5, 6, dtype=torch.float64)
    replica = torch.nn.parallel.replicate(fused_net, [torch.device("cpu")])[0]
    out_r = replica(x)
    assert is_fused(out_r)
    torch.testing.assert_close(out_r, fused_net(x), rtol=1e-12, atol=1e-12)
    with torch.no_grad():
        for m in replica.f:
            if isinstance(m, nn.Linear):
                m.weight.zero_()
                m.bias.zero_()
    torch.testing.assert_close(replica(x), torch.zeros(5, 3, dtype=torch.float64))


def test_replaced_layer_is_used_by_the_node() -> None:
    fused_net, ref = pair(6, 3)
    for net in (fused_net, ref):
        torch.manual_seed(3)
        net.f[0] = nn.Linear(6, 64).double()
    check_same_gradients(fused_net, ref, torch.randn(5, 6, dtype=torch.float64))


def test_empty_batch_with_the_node_enabled() -> None:
    fused_net, _ = pair(6, 3)
    out = fused_net(torch.zeros(0, 6, dtype=torch.float64))
    assert out.shape == (0, 3)
    out.sum().backward()
    assert all(torch.count_nonzero(p.grad) == 0 for p in fused_net.parameters())


def test_torch_func_transforms_run_the_autograd_path() -> None:
    """vmap refuses C++ autograd nodes: an opted-in train-mode net still works under it."""
    fused_net, ref = pair(6, 3)
    x = torch.randn(4, 6, dtype=torch.float64)
    torch.testing.assert_close(torch.func.vmap(fused_net)(x), ref(x), rtol=1e-12, atol=1e-12)
