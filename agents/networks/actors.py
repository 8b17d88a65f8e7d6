"""Actor networks by name, and the hook for plugging your own.

The contract every actor meets (built-in or custom): an ``nn.Module`` that maps a float32
observation batch ``(B, obs_dim)`` to a *normalised* action batch ``(B, act_dim)`` in
``[-1, 1]``. TD3 trains entirely in that normalised space; the environment is wrapped with
Gymnasium's ``RescaleAction`` so ``[-1, 1]`` maps affinely onto the env's own bounds. The
built-in actors end with ``tanh`` (for LipsNet, ``LipsNet(squash=True)`` without bounds: by the
paper's theorem 3.2 tanh keeps the network K-Lipschitz, so the bound holds in normalised units;
in the env's units it is ``K * (high - low) / 2``: the paper's "tanh, then scale to the action
bound").

Optional extras that TD3 uses when present:

* ``lipschitz(obs) -> (B, 1)``: the network's Lipschitz estimate K(x); logged as statistics.
* ``param_groups(lr, k_lr) -> list[dict]``: optimizer groups, e.g. a smaller rate for K(x)
  (``lipsnet.LipsNet.param_groups(lr_f, lr_k)`` is one).

Plug a custom actor with :func:`register_actor` (then use its name anywhere, including the CLI
after importing your module) or pass the factory itself to :class:`agents.TD3`::

    def my_actor(obs_dim: int, act_dim: int, *, width: int = 128) -> nn.Module:
        return nn.Sequential(nn.Linear(obs_dim, width), nn.ReLU(), nn.Linear(width, act_dim),
                             nn.Tanh())

    register_actor("my-actor", my_actor, defaults={"width": 128})
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

#: ``factory(obs_dim, act_dim, **options) -> nn.Module`` mapping (B, obs_dim) -> (B, act_dim).
ActorFactory = Callable[..., nn.Module]


@dataclass(frozen=True)
class ActorSpec:
    """A registered actor: its factory and the options it accepts, with their defaults."""

    factory: ActorFactory
    defaults: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""


_REGISTRY: dict[str, ActorSpec] = {}


def register_actor(
    name: str, factory: ActorFactory, defaults: Mapping[str, Any] | None = None,
    description: str = "", *, overwrite: bool = False,
) -> None:
    """Make ``factory`` available as actor ``name``.

    ``defaults`` lists every option the factory accepts (unknown options are rejected early);
    when omitted it is read from the factory's keyword-only parameters with defaults.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"actor name must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise TypeError(f"factory must be callable, got {type(factory).__name__}")
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"actor {name!r} is already registered (pass overwrite=True)")
    if defaults is None:
        defaults = _keyword_defaults(factory)
    _REGISTRY[name] = ActorSpec(factory, dict(defaults), description)


def actor_names() -> list[str]:
    """The registered actor names, sorted."""
    return sorted(_REGISTRY)


def actor_spec(name: str) -> ActorSpec:
    """The registered spec for ``name``; a clear ValueError listing valid names otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown actor {name!r}; valid actors are: {', '.join(actor_names())}"
        ) from None


def resolve_actor_options(name: str, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Registered defaults updated with ``options``; unknown keys raise a ValueError."""
    spec = actor_spec(name)
    options = dict(options or {})
    unknown = sorted(set(options) - set(spec.defaults))
    if unknown:
        raise ValueError(
            f"actor {name!r} does not accept option(s) {unknown}; "
            f"valid options: {sorted(spec.defaults)}"
        )
    return {**spec.defaults, **options}


def make_actor(
    actor: str | ActorFactory, obs_dim: int, act_dim: int,
    options: Mapping[str, Any] | None = None,
) -> nn.Module:
    """Build an actor from a registered name or a factory, and check it meets the contract."""
    if isinstance(actor, str):
        opts = resolve_actor_options(actor, options)
        module = actor_spec(actor).factory(obs_dim, act_dim, **opts)
        label = actor
    elif callable(actor):
        module = actor(obs_dim, act_dim, **dict(options or {}))
        label = getattr(actor, "__name__", repr(actor))
    else:
        raise TypeError(f"actor must be a registered name or a factory, got {actor!r}")
    if not isinstance(module, nn.Module):
        raise TypeError(f"actor factory {label!r} returned {type(module).__name__}, not nn.Module")
    with torch.no_grad():
        out = module(torch.zeros(2, obs_dim))
    if tuple(out.shape) != (2, act_dim):
        raise ValueError(
            f"actor {label!r} maps (2, {obs_dim}) to {tuple(out.shape)}, expected (2, {act_dim})"
        )
    return module


def build_actor(
    actor: str | ActorFactory, obs_dim: int, act_dim: int,
    options: Mapping[str, Any] | None = None, methods: Sequence[Any] = (),
) -> nn.Module:
    """:func:`make_actor`, then each smoothing method's ``make_actor`` hook in order.

    A method may return a replacement actor (e.g. one on an observation history) or None to
    keep the current one; the result must still meet the actor contract. Used by training and
    by ``agents.runs.evaluate.load_policy`` so that both build the same network.
    """
    module = make_actor(actor, obs_dim, act_dim, options)
    for method in methods:
        replacement = method.make_actor(obs_dim, act_dim, module)
        if replacement is not None:
            if not isinstance(replacement, nn.Module):
                raise TypeError(f"method {method.name!r}: make_actor returned "
                                f"{type(replacement).__name__}, not nn.Module")
            module = replacement
    return module


def _keyword_defaults(factory: ActorFactory) -> dict[str, Any]:
    params = inspect.signature(factory).parameters.values()
    return {
        p.name: p.default for p in params
        if p.kind is inspect.Parameter.KEYWORD_ONLY and p.default is not inspect.Parameter.empty
    }


# -- built-in actors ---------------------------------------------------------------------------


def _mlp(sizes: Sequence[int]) -> list[nn.Module]:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return layers


def _check_sizes(name: str, sizes: Sequence[int]) -> tuple[int, ...]:
    sizes = tuple(int(s) for s in sizes)
    if any(s <= 0 for s in sizes):
        raise ValueError(f"{name} must be positive integers, got {sizes}")
    return sizes


def mlp_actor(
    obs_dim: int, act_dim: int, *, hidden_sizes: Sequence[int] = (64, 64)
) -> nn.Module:
    """Plain MLP with ReLU hidden layers and a tanh output (the paper's baseline)."""
    sizes = (obs_dim, *_check_sizes("hidden_sizes", hidden_sizes), act_dim)
    return nn.Sequential(*_mlp(sizes), nn.Tanh())


def mlp_sn_actor(
    obs_dim: int, act_dim: int, *, hidden_sizes: Sequence[int] = (64, 64),
    layer_norms: float | Sequence[float] = 1.0,
) -> nn.Module:
    """MLP with spectral normalisation on every layer (paper appendix J), then tanh.

    ``layer_norms`` is each linear layer's spectral norm: one number for all layers or one per
    layer (their product bounds the Lipschitz constant); default 1.0, the paper's
    double-integrator setting.
    """
    from lipsnet import MLPSN

    hidden = _check_sizes("hidden_sizes", hidden_sizes)
    norms: float | tuple[float, ...] = (
        float(layer_norms) if isinstance(layer_norms, (int, float))
        else tuple(float(v) for v in layer_norms))
    return nn.Sequential(MLPSN(obs_dim, act_dim, hidden, norms), nn.Tanh())


def _lipsnet(obs_dim: int, act_dim: int, **kwargs: Any) -> nn.Module:
    from lipsnet import LipsNet

    # squash=True without bounds: tanh after the MGN output, i.e. actions in [-1, 1].
    return LipsNet(obs_dim, act_dim, squash=True, **kwargs)


def lipsnet_g_actor(
    obs_dim: int, act_dim: int, *, hidden_sizes: Sequence[int] = (64, 64), k_init: float = 1.0,
    penalty: float = 1e-3, eps: float = 1e-4, norm: str = "fro",
) -> nn.Module:
    """LipsNet-G: one learnable global K; tanh output (``LipsNet(local=False, squash=True)``)."""
    return _lipsnet(obs_dim, act_dim, local=False, hidden_sizes=tuple(hidden_sizes),
                    k_init=k_init, penalty=penalty, eps=eps, norm=norm)


def lipsnet_l_actor(
    obs_dim: int, act_dim: int, *, hidden_sizes: Sequence[int] = (64, 64),
    k_hidden_sizes: Sequence[int] = (32,), k_init: float = 1.0, penalty: float = 1e-3,
    eps: float = 1e-4, norm: str = "fro",
) -> nn.Module:
    """LipsNet-L: K(x) is a tanh MLP with a Softplus output; tanh output."""
    return _lipsnet(obs_dim, act_dim, local=True, hidden_sizes=tuple(hidden_sizes),
                    k_hidden_sizes=tuple(k_hidden_sizes), k_init=k_init, penalty=penalty,
                    eps=eps, norm=norm)


register_actor("mlp", mlp_actor, description="MLP, ReLU hidden layers, tanh output")
register_actor("mlp-sn", mlp_sn_actor, description="spectrally normalised MLP (appendix J)")
register_actor("lipsnet-g", lipsnet_g_actor, description="LipsNet with a global K")
register_actor("lipsnet-l", lipsnet_l_actor, description="LipsNet with a local K(x)")
