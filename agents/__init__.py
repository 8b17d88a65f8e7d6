"""Reference agents for SmoothGym: TD3, SAC, PPO, INFADP and SPIL with pluggable smooth actors (MLP,
MLP-SN, LipsNet), smoothing methods by name, and runs, sweeps and reports as a library.

    >>> from agents import TD3, TD3Config, make_env
    >>> agent = TD3(make_env("SmoothGym/DoubleIntegrator-v0"), actor="lipsnet-l",
    ...             config=TD3Config(random_steps=5000))
    >>> agent.learn(30_000)  # doctest: +SKIP

A whole run (config.json, checkpoints, logs, evaluation) as the command line makes it::

    >>> from agents import make_run_config, train_run  # doctest: +SKIP
    >>> result = train_run(make_run_config({"env": "SmoothGym/DoubleIntegrator-v0",
    ...                                     "total_steps": 30_000}), "runs/di")  # doctest: +SKIP

The packages inside, by role: :mod:`agents.algorithms` (the off-policy loop, TD3, SAC, INFADP,
SPIL, the on-policy loop and PPO, MPC, buffer, env stacks), :mod:`agents.networks` (actors,
critics), :mod:`agents.methods` (smoothing methods),
:mod:`agents.runs` (configuration, run lifecycle, checkpoints, logs, evaluation, export),
:mod:`agents.sweep` (grids of runs) and :mod:`agents.analysis` (statistics, reports, the
paper's tables and figures). Command lines: ``python -m agents.train``, ``agents.evaluate``,
``agents.export``, ``agents.sweep``, ``agents.report``, ``agents.plot`` (docs/td3.md,
docs/python-api.md).
"""

from __future__ import annotations

from typing import Any

from agents.algorithms.buffer import ReplayBuffer
from agents.algorithms.envs import make_env, make_vec_env
from agents.algorithms.infadp import INFADP, INFADPConfig
from agents.algorithms.mpc import MPC, MPCConfig
from agents.algorithms.ppo import PPO, PPOConfig
from agents.algorithms.sac import SAC, SACConfig
from agents.algorithms.spil import SPIL, SPILConfig
from agents.algorithms.td3 import TD3, TD3Config, td_target
from agents.networks.actors import (
    ActorFactory,
    actor_names,
    make_actor,
    register_actor,
    resolve_actor_options,
)
from agents.networks.critics import TwinCritic
from agents.runs.presets import PRESETS, preset_options

#: The run API, imported when first used (it imports the evaluation and export code).
_LAZY = {name: "agents.runs" for name in (
    "ActorPolicy", "EvalProtocol", "EvalResult", "ExportResult", "RunConfig", "RunEvaluation",
    "RunResult", "evaluate_policy", "evaluate_run", "export_run", "load_policy",
    "make_run_config", "resume_run", "train_run")}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")


__all__ = [
    "INFADP",
    "MPC",
    "PPO",
    "PRESETS",
    "SAC",
    "SPIL",
    "TD3",
    "ActorFactory",
    "ActorPolicy",
    "EvalProtocol",
    "EvalResult",
    "ExportResult",
    "INFADPConfig",
    "MPCConfig",
    "PPOConfig",
    "ReplayBuffer",
    "RunConfig",
    "RunEvaluation",
    "RunResult",
    "SACConfig",
    "SPILConfig",
    "TD3Config",
    "TwinCritic",
    "actor_names",
    "evaluate_policy",
    "evaluate_run",
    "export_run",
    "load_policy",
    "make_actor",
    "make_env",
    "make_vec_env",
    "make_run_config",
    "preset_options",
    "register_actor",
    "resolve_actor_options",
    "resume_run",
    "td_target",
    "train_run",
]
