"""The Lipschitz-constrained actors of :mod:`agents.networks.actors`, selectable as methods too.

``--method lipsnet-l:k_init=5`` builds the same network as ``--actor lipsnet-l`` with that
option: the method's fields are the actor's registered options, with the same defaults.
"""

from __future__ import annotations

from dataclasses import field, make_dataclass
from typing import Any

from torch import nn

from agents.methods.base import SmoothingMethod
from agents.methods.registry import register_method

#: method name -> (actor registered in agents.networks.actors, citation)
ACTOR_METHODS = {
    "mlp-sn": ("mlp-sn", "Miyato et al. 2018, spectral normalisation; LipsNet paper appendix J"),
    "lipsnet-g": ("lipsnet-g", "Song et al., LipsNet, ICML 2023 (global Lipschitz constant)"),
    "lipsnet-l": ("lipsnet-l", "Song et al., LipsNet, ICML 2023 (local Lipschitz constant K(x))"),
}


def _validate(self: Any) -> None:
    from agents.networks.actors import actor_spec

    try:
        actor_spec(self.actor_name).factory(1, 1, **self.options())
    except (TypeError, ValueError) as e:
        raise ValueError(f"method {self.name!r}: {e}") from None


def _make_actor(self: Any, obs_dim: int, act_dim: int, actor: nn.Module) -> nn.Module:
    from agents.networks.actors import make_actor

    return make_actor(self.actor_name, obs_dim, act_dim, self.options())


def _actor_method(name: str, actor: str, paper: str) -> type[SmoothingMethod]:
    from agents.networks.actors import actor_spec

    spec = actor_spec(actor)
    fields = [
        (key, type(value), field(default=tuple(value) if isinstance(value, list) else value))
        for key, value in spec.defaults.items()
    ]
    cls_name = "".join(part.capitalize() for part in name.split("-")) + "Method"
    doc = (
        f"The ``{actor}`` actor of :mod:`agents.networks.actors` ({spec.description}) as a "
        f"method: "
        f"``make_actor`` builds it with these options (defaults as registered)."
    )
    namespace = {
        "name": name,
        "network": actor,
        "paper": paper,
        "actor_name": actor,
        "__doc__": doc,
        "validate": _validate,
        "make_actor": _make_actor,
        "__module__": __name__,
    }
    return make_dataclass(cls_name, fields, bases=(SmoothingMethod,), namespace=namespace)


for _name, (_actor, _paper) in ACTOR_METHODS.items():
    _cls = register_method(_actor_method(_name, _actor, _paper))
    globals()[_cls.__name__] = _cls  # a module attribute, so instances pickle
