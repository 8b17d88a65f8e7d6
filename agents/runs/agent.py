"""The agent of a run: built from its :class:`~agents.runs.config.RunConfig` on a fresh
training env (:func:`make_agent`), and checked buildable before any work
(:func:`check_buildable`, for every point of a sweep)."""

from __future__ import annotations

from typing import Any

import torch

from agents.algorithms import ALGORITHMS
from agents.algorithms.envs import make_env
from agents.methods.registry import build_methods
from agents.runs.config import RunConfig
from agents.runs.evaluate import check_env_kwargs

__all__ = ["check_buildable", "check_run_env_kwargs", "make_agent", "training_path"]


def check_run_env_kwargs(run: RunConfig) -> None:
    """ValueError naming the flag unless the run's env takes its training and evaluation kwargs."""
    check_env_kwargs(run.env, run.env_kwargs, "--env-kwargs")
    if run.eval_env_kwargs is not None:
        check_env_kwargs(run.env, run.eval_env_kwargs, "--eval-env-kwargs")


def check_buildable(run: RunConfig) -> None:
    """ValueError naming the problem unless the run's agent can be built: what
    :func:`make_agent` checks (the env and eval env kwargs, the training env with its noise,
    the device, the env's model for a model-based algorithm, the actor with its options and
    methods), on an agent with a one-entry replay buffer, so that every point of a sweep can be
    checked before the first one trains."""
    import dataclasses

    check_run_env_kwargs(run)
    small = {k: v for k, v in (("buffer_size", 1), ("learning_starts", 0))
             if hasattr(run.algo_config, k)}  # (PPO has no replay buffer)
    cfg = dataclasses.replace(run.algo_config, **small)
    agent = make_agent(dataclasses.replace(run, algo_config=cfg))
    agent.env.close()


def make_agent(run: RunConfig) -> Any:
    """The run's agent on a fresh training env (its methods built from their specs): the
    agent class's own ``training_env`` when it has one (PPO: a vector env), else
    :func:`agents.algorithms.envs.make_env`'s single env."""
    agent_cls, _ = ALGORITHMS[run.algo].classes()
    methods = build_methods(run.methods)
    kwargs = {"score_all_steps": run.score_all_steps, "make_kwargs": run.env_kwargs}
    maker = getattr(agent_cls, "training_env", None)
    env = (maker(run.env, run.obs_noise, run.algo_config, methods, **kwargs) if maker
           else make_env(run.env, run.obs_noise, **kwargs))
    return agent_cls(env, run.actor, run.actor_options, run.algo_config, seed=int(run.seed),
                     methods=methods, device=run.device)


def training_path(actor: torch.nn.Module) -> str:
    """The path LipsNet trains through in ``actor``: ``"cpp"`` or ``"autograd"`` (see lipsnet).

    Runs are bit-identical within one path, not across the two: config.json records it and a
    resume warns when it changes.
    """
    import lipsnet

    return str(lipsnet.training_path(actor))
