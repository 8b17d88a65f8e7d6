"""Runs as a library: configure, train, resume, evaluate and export a run from Python.

The command lines (``python -m agents.train``, ``agents.evaluate``, ``agents.export``) and
the sweep runner are thin shells over these functions, so a run made here and the same run
made from the command line are the same computation, file for file.

    >>> from agents.runs import EvalProtocol, make_run_config
    >>> config = make_run_config({"env": "SmoothGym/DoubleIntegrator-v0", "actor": "mlp",
    ...                           "total_steps": 2000, "random_steps": 500})
    >>> config.algo, config.total_steps, config.algo_config.random_steps
    ('td3', 2000, 500)
    >>> EvalProtocol(episodes=5, obs_noise=(0, "paper")).obs_noise
    (0, 'paper')

See docs/python-api.md for a whole run (train, evaluate, export) in a few lines.
"""

from __future__ import annotations

from agents.runs.config import RunConfig
from agents.runs.evaluate import (
    ActorPolicy,
    EvalProtocol,
    EvalResult,
    PolicySource,
    RunEvaluation,
    evaluate_policy,
    evaluate_run,
    load_policy,
)
from agents.runs.export import ExportResult, export_run
from agents.runs.lifecycle import RunFailed, RunResult, resume_run, train_run
from agents.runs.options import make_run_config, options_from_mapping, read_config_file

__all__ = [
    "ActorPolicy",
    "EvalProtocol",
    "EvalResult",
    "ExportResult",
    "PolicySource",
    "RunConfig",
    "RunEvaluation",
    "RunFailed",
    "RunResult",
    "evaluate_policy",
    "evaluate_run",
    "export_run",
    "load_policy",
    "make_run_config",
    "options_from_mapping",
    "read_config_file",
    "resume_run",
    "train_run",
]
