"""The learning algorithms and their parts: the off-policy loop, TD3, SAC, INFADP, SPIL, the
on-policy loop and PPO, the MPC and LQR references, the replay buffer and the env stack.

:data:`ALGORITHMS` maps an ``--algo`` name to its agent and config classes. An agent takes
``(env, actor, actor_options, config, seed, methods=..., device=...)`` and has ``learn``,
``iteration``, ``policy``, ``predict``, ``state_dict`` / ``load_state_dict``, ``global_step``
and what is logged: ``last_losses``, ``lipschitz_stats()``, ``training_scalars()`` (e.g.
SPIL's p_hat and multiplier); its config is a dataclass with ``to_dict`` / ``from_dict``.
An agent class that trains on something else than :func:`agents.algorithms.envs.make_env`'s
single env has a ``training_env(env_id, obs_noise, config, methods, *, score_all_steps,
make_kwargs)`` (PPO: a vector env), and one whose deployed policy needs more than the actor's
weights a ``policy_record()`` (PPO: the observation statistics). Adding an algorithm is one
entry here.

    >>> from agents.algorithms import ALGORITHMS
    >>> sorted(ALGORITHMS)
    ['infadp', 'ppo', 'sac', 'spil', 'td3']
    >>> ALGORITHMS["td3"].classes()[1].__name__
    'TD3Config'
"""

from __future__ import annotations

import importlib
from dataclasses import fields
from typing import Any, NamedTuple

__all__ = ["ALGORITHMS", "Algorithm", "config_fields", "config_help"]


class Algorithm(NamedTuple):
    """Where an algorithm's agent and config classes live (imported when used)."""

    module: str
    agent: str
    config: str

    def classes(self) -> tuple[type, type]:
        """``(agent class, config class)``."""
        mod = importlib.import_module(self.module)
        return getattr(mod, self.agent), getattr(mod, self.config)


#: ``--algo`` name -> its agent and config classes.
ALGORITHMS: dict[str, Algorithm] = {
    "td3": Algorithm("agents.algorithms.td3", "TD3", "TD3Config"),
    "sac": Algorithm("agents.algorithms.sac", "SAC", "SACConfig"),
    "ppo": Algorithm("agents.algorithms.ppo", "PPO", "PPOConfig"),
    "infadp": Algorithm("agents.algorithms.infadp", "INFADP", "INFADPConfig"),
    "spil": Algorithm("agents.algorithms.spil", "SPIL", "SPILConfig"),
}


def config_fields() -> dict[str, dict[str, Any]]:
    """Every algorithm-config field -> {algorithm whose config has it: its default there}
    (a name several configs share is one field: one flag of ``python -m agents.train``)."""
    out: dict[str, dict[str, Any]] = {}
    for algo, spec in ALGORITHMS.items():
        defaults = spec.classes()[1]()
        for f in fields(defaults):
            out.setdefault(f.name, {})[algo] = getattr(defaults, f.name)
    return out


def config_help() -> dict[str, str]:
    """Algorithm-config field -> the help its config class gives in ``FIELD_HELP``."""
    out: dict[str, str] = {}
    for spec in ALGORITHMS.values():
        out.update(getattr(spec.classes()[1], "FIELD_HELP", {}))
    return out
