"""Per-environment presets: a view of the shipped hyperparameter files, which are their source.

The numbers live in ``agents/hyperparams/<algo>.toml`` (:mod:`agents.runs.hyperparams`), one
table per env id with where each comes from: the actor's options on the env (LipsNet's penalty
weight lambda ``penalty`` and initial Lipschitz constant ``k_init``, MLP-SN's per-layer
spectral norms ``layer_norms``; the paper's tables 9, 10, 13, 14, 18 and appendix J) and the
algorithm's values that differ there. TD3's hyperparameters are the same everywhere (table 13:
"the hyperparameters of TD3 are the same in all environments, while only the weight lambda in
loss varies") with one exception, supported by this project's own results: on the double
integrator, table 13's 25,000 random steps and 1e6-transition buffer stall TD3
(``docs/results-learning-sanity.md``), so its table also sets ``random_steps`` 1000,
``buffer_size`` 20,000 and ``actor_lr`` 1e-4; ``--paper-defaults`` restores table 13.

Resolution order for an actor's options: the actor's own defaults, then the env's table (if
any), then what the user passes. The tables only cover the built-in actors.

    >>> preset_options("SmoothGym/ReacherEasy-v0", "lipsnet-l")
    {'k_init': 50.0, 'penalty': 1e-05}
    >>> preset_td3_options("SmoothGym/DoubleIntegrator-v0")
    {'random_steps': 1000, 'buffer_size': 20000, 'actor_lr': 0.0001}
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from agents.runs.hyperparams import EnvHyperparams, read_tables
from agents.runs.options import env_hyperparams

__all__ = ["PRESETS", "preset", "preset_options", "preset_source", "preset_td3_options"]


def preset(env_id: str, algo: str = "td3") -> EnvHyperparams | None:
    """The env's table in the shipped file of ``algo`` (None without one)."""
    return env_hyperparams(env_id, algo)


def preset_options(env_id: str, actor: str, algo: str = "td3") -> dict[str, Any]:
    """The options of ``actor`` on ``env_id`` (empty when the table has none)."""
    table = preset(env_id, algo)
    return {} if table is None else dict(table.actors.get(actor, {}))


def preset_td3_options(env_id: str) -> dict[str, Any]:
    """The env's TD3 values that differ from table 13 (empty for most envs)."""
    table = preset(env_id, "td3")
    return {} if table is None else dict(table.options)


def preset_source(env_id: str, algo: str = "td3") -> str | None:
    """Where the env's table comes from, or None without one."""
    table = preset(env_id, algo)
    return None if table is None else table.source


class _Presets(Mapping[str, EnvHyperparams]):
    """env id -> its table in the shipped ``td3.toml``, read when first used."""

    def _tables(self) -> dict[str, Any]:
        return read_tables(None, "td3")[1]

    def __getitem__(self, env_id: str) -> EnvHyperparams:
        table = preset(env_id) if env_id in self._tables() else None
        if table is None:
            raise KeyError(env_id)
        return table

    def __iter__(self) -> Any:
        return iter(self._tables())

    def __len__(self) -> int:
        return len(self._tables())


#: env id -> :class:`~agents.runs.hyperparams.EnvHyperparams` of the shipped ``td3.toml``.
PRESETS: Mapping[str, EnvHyperparams] = _Presets()
