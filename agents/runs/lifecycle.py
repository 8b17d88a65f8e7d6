"""A training run in a directory, from Python: :func:`train_run` starts one, :func:`resume_run`
continues one exactly where its last checkpoint left it.

    >>> from agents.runs import make_run_config, train_run
    >>> config = make_run_config({"env": "SmoothGym/DoubleIntegrator-v0", "total_steps": 300,
    ...                           "random_steps": 100, "eval_episodes": 1})
    >>> result = train_run(config, "runs/doctest-di", overwrite=True, progress=False,
    ...                    tensorboard=False)  # doctest: +SKIP
    >>> result.step, result.evaluation.episodes  # doctest: +SKIP
    (300, 1)

A run directory holds ``config.json`` (the resolved :class:`~agents.runs.config.RunConfig`),
``progress.csv`` (one row per finished episode), ``tb/`` (TensorBoard), ``checkpoint.pt`` +
``policy.pt`` (periodic and final, atomic), ``eval.csv`` and ``best/`` (periodic evaluations)
and ``evaluation.json`` (the final deterministic evaluation). SIGINT / SIGTERM finish the
current iteration, checkpoint and return (``RunResult.stopped_by``); a second one aborts.
"""

from __future__ import annotations

import contextlib
import errno
import math
import re
import secrets
import shutil
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.algorithms.envs import describe_scoring
from agents.algorithms.off_policy import Diverged
from agents.runs.agent import check_run_env_kwargs, make_agent, training_path
from agents.runs.checkpoint import (
    CHECKPOINT_NAME,
    CONFIG_NAME,
    FORMAT_VERSION,
    POLICY_FORMAT,
    POLICY_NAME,
    PREVIOUS_CHECKPOINT_NAME,
    atomic_json_save,
    atomic_torch_save,
    load_checkpoint,
    load_checkpoint_at,
    read_json,
    save_checkpoint,
)
from agents.runs.config import (
    BEST_CRITERIA,
    RESUME_MUTABLE,
    RunConfig,
    check_resume_options,
    config_hash,
    identity,
    versions,
)
from agents.runs.evaluate import (
    EvalResult,
    evaluate_policy,
    load_policy,
    noise_label,
)
from agents.runs.files import check_output_dir, write_json_safely
from agents.runs.logger import (
    EVAL_CSV_NAME,
    PROGRESS_NAME,
    TB_DIR,
    WANDB_DIR,
    RunLogger,
    check_logs,
    check_track,
)
from agents.runs.signals import Aborted, StopFlag

__all__ = ["RunFailed", "RunResult", "resume_run", "train_run"]

EVAL_NAME = "evaluation.json"
BEST_DIR = "best"  # the best periodic evaluation's actor: OUT/best/policy.pt
FAILED_NAME = "failed.json"  # a run that diverged: the step, the error, its last checkpoint
RUN_FILES = (CONFIG_NAME, CHECKPOINT_NAME, PREVIOUS_CHECKPOINT_NAME, POLICY_NAME, PROGRESS_NAME,
             EVAL_CSV_NAME, TB_DIR, EVAL_NAME, BEST_DIR, WANDB_DIR, FAILED_NAME)


class RunFailed(RuntimeError):
    """Training could not go on: it diverged (the run is marked failed in ``failed.json``) or
    a checkpoint could not be written (a full disk). The message is one line saying where
    and which checkpoint is kept; the command line prints it and exits 1."""


Echo = Callable[[str], None]


@dataclass
class RunResult:
    """What :func:`train_run` / :func:`resume_run` did.

    ``stopped_by``: the signal that stopped training early (a checkpoint was written; resume
    continues), else None; ``aborted``: a second signal stopped it before that checkpoint
    (the last one written is kept, ``checkpoint_step``). ``evaluation``: the final
    deterministic evaluation at the training noise (None when the run has no evaluation
    episodes or was stopped), written to ``evaluation_path``.
    """

    run_dir: Path
    config: RunConfig
    step: int
    stopped_by: int | None
    evaluation: EvalResult | None = None
    evaluation_path: Path | None = None
    minutes: float = 0.0
    aborted: bool = False
    checkpoint_step: int | None = None


def has_checkpoint(run_dir: Path) -> bool:
    """Whether the run saved a checkpoint (the current one or the previous good one)."""
    return any((run_dir / n).exists() for n in (CHECKPOINT_NAME, PREVIOUS_CHECKPOINT_NAME))


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.-]+", "-", text).strip("-")


def _create_run_dir(run_dir: Path, run: RunConfig) -> None:
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_json_save(run.to_dict(), run_dir / CONFIG_NAME)
    except OSError as exc:
        raise ValueError(f"--out {run_dir}: cannot write the run directory ({exc})") from None


class Run:
    """A training run in a directory: new (:meth:`start`) or continued (:meth:`resume`)."""

    def __init__(self, run_dir: Path, run: RunConfig, agent: Any,
                 logger_state: Mapping[str, Any] | None, resumed: bool = False) -> None:
        self.dir, self.run, self.agent, self.resumed = run_dir, run, agent, resumed
        self.aborted = False  # a second signal stopped training before its checkpoint
        state = dict(logger_state or {})
        self.elapsed = float(state.get("elapsed", 0.0))
        self.returns: deque[float] = deque(state.get("returns", []), maxlen=10)
        self.flucts: deque[float] = deque(state.get("flucts", []), maxlen=10)
        self.best: dict[str, Any] | None = state.get("best")  # the best periodic evaluation
        #: the step of the last checkpoint written (None before the first one)
        self.saved_step: int | None = agent.global_step if resumed else None
        #: the evaluation clock: the step of the last periodic evaluation and their number
        self.last_eval = int(state.get("last_eval", agent.global_step))
        self.evaluations = int(state.get("evaluations", 0))
        # the wandb run id (--track wandb), kept so that a resumed run continues the same one
        self.track_id: str | None = state.get("track_id")
        self._t0 = time.perf_counter()

    @classmethod
    def start(cls, run: RunConfig, out: str | Path | None, *, overwrite: bool = False) -> Run:
        """Check everything, then create the run directory (nothing is written before)."""
        run_dir, existing = cls.check_new(run, out, overwrite=overwrite)
        agent = make_agent(run)  # validates env and actor before anything is written
        run.training_path = training_path(agent.actor)
        if existing:  # overwrite: only this package's run files, nothing else in the dir
            for name in existing:
                path = run_dir / name
                shutil.rmtree(path) if path.is_dir() else path.unlink()
        _create_run_dir(run_dir, run)
        return cls(run_dir, run, agent, None)

    @staticmethod
    def check_new(run: RunConfig, out: str | Path | None, *, overwrite: bool = False
                  ) -> tuple[Path, list[str]]:
        """The new run's directory and the run files already in it (only with ``overwrite``);
        ValueError naming the problem, before anything is written."""
        run_dir = Path(out) if out is not None else Path("runs") / (
            f"{_slug(run.env)}__{run.actor}__s{run.seed}__{time.strftime('%Y%m%d-%H%M%S')}")
        check_output_dir(run_dir, "--out")
        existing = [n for n in RUN_FILES if (run_dir / n).exists()]
        if existing and not overwrite:
            hint = ("--resume continues it" if has_checkpoint(run_dir) else
                    "it stopped before its first checkpoint: --resume starts it again from "
                    "step 0")
            raise ValueError(f"{run_dir} already holds a run ({', '.join(existing)}); "
                             f"--resume {run_dir} ({hint}), --overwrite replaces it, or choose "
                             f"another --out")
        check_run_env_kwargs(run)
        return run_dir, existing

    @classmethod
    def resume(cls, out: str | Path, overrides: Mapping[str, Any] | None = None, *,
               at_step: int | None = None) -> Run:
        """The run in ``out``; ``overrides`` (canonical options) must agree with the saved
        configuration except the :data:`RESUME_MUTABLE` ones, which they change. ``at_step``
        continues from the checkpoint (current or previous) of that step."""
        run_dir = Path(out)
        if not run_dir.is_dir():
            raise ValueError(f"--resume {run_dir}: no such run directory")
        saved = read_json(run_dir / CONFIG_NAME, f"--resume {run_dir}")
        if (run_dir / FAILED_NAME).is_file():
            failure = read_json(run_dir / FAILED_NAME, f"--resume {run_dir}")
            raise ValueError(f"--resume {run_dir}: the run failed ({failure.get('error')}); "
                             f"resuming it would compute the same again: start a new run "
                             f"with other options (--overwrite replaces this one)")
        run = RunConfig.from_dict(saved)
        given = dict(overrides or {})
        check_resume_options(given, run)
        for key in RESUME_MUTABLE & set(given):
            setattr(run, key, given[key])
        run.validate()
        check_output_dir(run_dir, "--resume")
        check_run_env_kwargs(run)
        agent = make_agent(run)
        if not has_checkpoint(run_dir) or at_step == 0:
            # Stopped before its first checkpoint (or asked for step 0): nothing to continue,
            # so start it again (seeded: the same run it would have been).
            print(f"{run_dir} has no checkpoint yet: starting the run again from step 0 "
                  f"with its saved configuration", file=sys.stderr)
            run.training_path = training_path(agent.actor)
            _create_run_dir(run_dir, run)
            return cls(run_dir, run, agent, None)
        # the given step's checkpoint, or the newest good one (with a warning if it falls back)
        ckpt, _ = load_checkpoint(run_dir) if at_step is None else \
            load_checkpoint_at(run_dir, at_step)
        mine = identity(RunConfig.from_dict(saved))
        try:  # normalised, so that files written before a new field existed compare equal
            theirs = identity(RunConfig.from_dict(dict(ckpt.get("run") or {})))
        except (ValueError, TypeError, KeyError):
            theirs = dict(ckpt.get("run") or {})
        if mine != theirs:
            diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            raise ValueError(f"--resume {run_dir}: {CHECKPOINT_NAME} belongs to a different "
                             f"run than {CONFIG_NAME} (differs in {diff})")
        agent.load_state_dict(ckpt["agent"])  # ValueError on any mismatch
        logger_state = dict(ckpt.get("logger") or {})
        check_logs(run_dir, agent.global_step, agent.episodes, logger_state)
        if run.total_steps < agent.global_step:
            raise ValueError(f"--total-steps {run.total_steps} is below the checkpoint's "
                             f"step {agent.global_step}")
        old_total = int(saved.get("total_steps", run.total_steps))
        if run.total_steps > old_total:  # an extension: record whether it is exact
            changes = agent.extension_changes(old_total, int(run.total_steps))
            run.extensions = [*run.extensions, {
                "step": agent.global_step, "from_total_steps": old_total,
                "to_total_steps": int(run.total_steps), "exact": not changes,
                "changes": changes}]
            if changes:
                warnings.warn(f"--resume {run_dir} --total-steps {run.total_steps}: the "
                              f"extension is not the run trained {run.total_steps} steps in one "
                              f"go: {'; '.join(changes)} (recorded in config.json)",
                              stacklevel=2)
        path_now = training_path(agent.actor)
        if path_now != run.training_path:
            warnings.warn(f"--resume {run_dir}: the run trained on LipsNet's "
                          f"{run.training_path!r} path and continues on {path_now!r}: the two "
                          f"paths round differently, so the continuation is not bit-identical "
                          f"to an uninterrupted run", stacklevel=2)
            run.training_path = path_now  # what the next resume compares against
        run.versions = versions()
        atomic_json_save(run.to_dict(), run_dir / CONFIG_NAME)
        return cls(run_dir, run, agent, logger_state, resumed=True)

    def checkpoint(self) -> None:
        """Save the run's state (only a finite one: :class:`Diverged` otherwise); a write that
        fails (a full disk) is a :class:`RunFailed` saying that the previous one is intact."""
        self.agent.check_finite()
        logger_state = {"elapsed": self.elapsed + time.perf_counter() - self._t0,
                        "returns": list(self.returns), "flucts": list(self.flucts),
                        "best": self.best, "last_eval": self.last_eval,
                        "evaluations": self.evaluations,
                        **({"track_id": self.track_id} if self.track_id else {})}
        step = self.agent.global_step
        try:
            save_checkpoint(self.dir, self.run.to_dict(), self.agent.state_dict(),
                            logger_state, self._policy_record())
        except (OSError, RuntimeError) as exc:  # torch's zip writer raises RuntimeError
            raise RunFailed(f"{_write_error(exc, self.dir)} while writing checkpoint {step} "
                            f"in {self.dir}; {self._kept('the previous checkpoint', 'intact')}"
                            ) from None
        self.saved_step = step

    def _kept(self, which: str = "the last good checkpoint", state: str = "kept") -> str:
        if self.saved_step is None:
            return "no checkpoint was written before"
        return f"{which} (step {self.saved_step}) is {state}"

    def fail(self, exc: Diverged) -> RunFailed:
        """Mark the run failed (``failed.json``) after ``exc``; the error to raise."""
        message = f"{exc}; {self._kept()}"
        with contextlib.suppress(OSError):
            atomic_json_save({"error": str(exc), "step": exc.step,
                              "checkpoint_step": self.saved_step}, self.dir / FAILED_NAME)
        return RunFailed(f"{message}; the run is marked failed in {self.dir / FAILED_NAME}")

    def _policy_record(self) -> dict[str, Any]:
        a = self.agent
        extra = a.policy_record() if hasattr(a, "policy_record") else {}  # PPO: obs statistics
        return {"actor": a.actor.state_dict(), "dims": (a.obs_dim, a.act_dim),
                "action_low": np.asarray(a.action_space.low).tolist(),
                "action_high": np.asarray(a.action_space.high).tolist(), "step": a.global_step,
                "total_steps": int(self.run.total_steps), "config_hash": config_hash(self.run),
                **extra}

    def periodic_evaluation(self, logger: RunLogger) -> None:
        """Evaluate the current actor deterministically; keep it in OUT/best/ if it is best.

        Its own env and seeds (episode i from ``reset(seed=eval_seed + i)``, every time): the
        training env and the agent's random streams are untouched, so resume stays exact.
        """
        a, run = self.agent, self.run
        a.check_finite()
        noise = run.obs_noise if run.eval_obs_noise is None else run.eval_obs_noise
        result = evaluate_policy(a.predict, run.env, episodes=int(run.eval_episodes),
                                 obs_noise=noise, seed=int(run.eval_seed), methods=a.methods,
                                 score_all_steps=run.score_all_steps,
                                 make_kwargs=run.evaluation_env_kwargs)
        scores = {"return_mean": result.return_mean, "return_std": result.return_std,
                  "fluctuation_mean": result.fluctuation_mean,
                  "fluctuation_std": result.fluctuation_std, "episodes": len(result.returns)}
        value = BEST_CRITERIA[run.best_criterion](result.return_mean, result.fluctuation_mean)
        is_best = a.global_step >= run.best_after * run.total_steps and math.isfinite(value) \
            and (self.best is None or value > self.best["value"])  # after --best-after only
        if is_best:
            self.best = {"step": a.global_step, "value": value,
                         "criterion": run.best_criterion}
            best_dir = self.dir / BEST_DIR
            best_dir.mkdir(exist_ok=True)
            atomic_torch_save({"format": POLICY_FORMAT, "version": FORMAT_VERSION,
                               "run": run.to_dict(), **self._policy_record(),
                               "evaluation": scores}, best_dir / POLICY_NAME)
        logger.evaluation(a.global_step, scores, best=is_best)
        self.last_eval, self.evaluations = a.global_step, self.evaluations + 1

    def open_books(self, tensorboard: bool, track: str | None = None) -> None:
        """Start the logs (progress.csv, eval.csv, TensorBoard, the tracker: truncated to the
        checkpoint's step on resume) and the clocks of logging, evaluation and checkpoints."""
        a = self.agent
        if track is not None and self.track_id is None:
            self.track_id = secrets.token_hex(8)
        self.logger = RunLogger(self.dir, tensorboard=tensorboard,
                                resume_step=a.global_step if self.resumed else None,
                                track=track, config=self.run.to_dict(),
                                track_id=self.track_id or "")
        self._t0 = time.perf_counter()
        self._last = {"ckpt": a.global_step, "log": a.global_step, "t": self._t0,
                      "step": a.global_step}

    def close_books(self) -> None:
        self.logger.close()

    @property
    def checkpoint_due(self) -> bool:
        """Whether :meth:`after_iteration` will write a checkpoint now."""
        return self.agent.global_step - self._last["ckpt"] >= self.run.checkpoint_every

    def after_iteration(self, finished: list[dict[str, float]]) -> int:
        """The books of one iteration: episode rows and training scalars, the periodic
        evaluation and the checkpoint when they are due; returns the steps it advanced."""
        agent, run, last, logger = self.agent, self.run, self._last, self.logger
        now = time.perf_counter()
        sps = (agent.global_step - last["step"]) / max(now - last["t"], 1e-9)
        losses = {k: float(v) for k, v in agent.last_losses.items()}  # read for the log
        for name, value in losses.items():  # anyway: checking them costs nothing more
            if not math.isfinite(value):
                raise Diverged(agent.global_step, f"the {name} loss is {value}")
        train_stats = {**{f"{k}_loss": v for k, v in losses.items()},
                       **agent.training_scalars()}
        for rec in finished:
            self.returns.append(rec["return"])
            if "fluctuation" in rec:
                self.flucts.append(rec["fluctuation"])
            logger.episode({**rec, **train_stats, **agent.lipschitz_stats(),
                            "steps_per_s": sps, "time_s": self.elapsed + now - self._t0})
        if agent.global_step - last["log"] >= run.log_every:
            logger.scalars(agent.global_step, {**train_stats, **agent.lipschitz_stats(),
                                               "steps_per_s": sps})
            last["log"] = agent.global_step
        advanced = agent.global_step - last["step"]
        last["step"], last["t"] = agent.global_step, now
        if run.eval_every > 0 and agent.global_step - self.last_eval >= run.eval_every:
            self.periodic_evaluation(logger)  # on the clock of the uninterrupted run
        if self.checkpoint_due:
            self.checkpoint()
            last["ckpt"] = agent.global_step
        return advanced

    def postfix(self) -> dict[str, str]:
        """The progress bar's mean return (and fluctuation) of the last episodes."""
        post = {"ret": f"{np.mean(self.returns):.4g}"} if self.returns else {}
        if self.flucts:
            post["fluct"] = f"{np.mean(self.flucts):.3g}"
        return post

    def train(self, *, progress: bool, tensorboard: bool, track: str | None = None
              ) -> int | None:
        """Train to total_steps; returns the signal number if stopped by one."""
        from tqdm.auto import tqdm

        a, run = self.agent, self.run
        self.open_books(tensorboard, track)
        stop = StopFlag()
        bar = tqdm(total=int(run.total_steps), initial=a.global_step, unit="step",
                   disable=not progress, dynamic_ncols=True, desc=f"{run.network} on {run.env}")

        def callback(agent: Any, finished: list[dict[str, float]]) -> bool:
            bar.update(self.after_iteration(finished))
            if finished:
                bar.set_postfix(self.postfix(), refresh=False)
            return stop.signum is None

        try:
            with stop.installed():
                a.learn(int(run.total_steps), callback)
                self.checkpoint()
        except Aborted as exc:
            self.aborted = True
            return exc.signum
        except Diverged as exc:
            raise self.fail(exc) from None
        finally:
            bar.close()
            self.close_books()
        return stop.signum

    def final_evaluation(self) -> tuple[EvalResult, Path | None] | None:
        """Deterministic evaluation of the trained actor at the training noise level, written
        to ``evaluation.json`` (or wherever it could be written: the path, None if nowhere);
        None without evaluation episodes."""
        run = self.run
        if run.eval_episodes <= 0:
            return None
        policy, _ = load_policy(self.dir)
        result = evaluate_policy(policy, run.env, episodes=int(run.eval_episodes),
                                 obs_noise=run.obs_noise, seed=int(run.eval_seed),
                                 methods=policy.methods, score_all_steps=run.score_all_steps,
                                 make_kwargs=run.evaluation_env_kwargs)
        payload = {"env": run.env, "actor": run.actor, "network": run.network,
                   "methods": [m.record() for m in run.methods],
                   "env_kwargs": run.evaluation_env_kwargs,
                   "step": self.agent.global_step, "config_hash": config_hash(run),
                   "episodes": run.eval_episodes,
                   "seed": run.eval_seed,
                   "scoring": describe_scoring(run.env, run.score_all_steps),
                   "results": {noise_label(run.obs_noise): result.to_dict()}}
        return result, write_json_safely(payload, self.dir / EVAL_NAME)


def _write_error(exc: BaseException, directory: Path) -> str:
    """"no space left on device" when that is why a write failed, else the error itself."""
    chain: list[BaseException] = []
    while exc is not None and exc not in chain:
        chain.append(exc)
        exc = exc.__cause__ or exc.__context__  # type: ignore[assignment]
    full = any(isinstance(e, OSError) and e.errno == errno.ENOSPC for e in chain)
    with contextlib.suppress(OSError):
        full = full or shutil.disk_usage(directory).free == 0
    if full:
        return "no space left on device"
    first = str(chain[0]).strip().splitlines()
    return f"cannot write ({type(chain[0]).__name__}: {first[0] if first else ''})"


def _finish(run_obj: Run, *, progress: bool, tensorboard: bool, threads: int | None,
            echo: Echo | None, track: str | None) -> RunResult:
    if threads is not None:
        torch.set_num_threads(int(threads))
    t0 = time.perf_counter()
    signum = run_obj.train(progress=progress, tensorboard=tensorboard, track=track)
    run, step = run_obj.run, run_obj.agent.global_step
    minutes = (time.perf_counter() - t0) / 60
    result = RunResult(run_obj.dir, run, step, signum, minutes=minutes,
                       aborted=run_obj.aborted, checkpoint_step=run_obj.saved_step)
    if signum is not None:
        return result
    if echo is not None:
        echo(f"\ntrained {run.network} on {run.env} for {step} steps in {minutes:.1f} min; "
             f"run directory: {run_obj.dir}")
    evaluated = run_obj.final_evaluation()
    if evaluated is not None:
        result.evaluation, result.evaluation_path = evaluated
    return result


def train_run(config: RunConfig, out: str | Path | None = None, *, overwrite: bool = False,
              progress: bool = True, tensorboard: bool = True, threads: int | None = None,
              echo: Echo | None = None, track: str | None = None) -> RunResult:
    """Train a new run of ``config`` in ``out`` (default ``runs/<env>__<actor>__s<seed>__
    <time>``), then evaluate it (``config.eval_episodes`` episodes at the training noise).

    Everything is checked before anything is written (ValueError naming the option).
    ``overwrite`` replaces the run files already in ``out``; ``threads`` sets torch's CPU
    threads; ``echo`` receives the one-line summary printed by the command line; ``track``
    (``"wandb"``) also sends the run's config and the TensorBoard scalars to that tracker
    (:class:`agents.runs.logger.WandbTracker`).
    """
    if threads is not None and int(threads) < 1:
        raise ValueError(f"--threads must be >= 1, got {threads}")
    check_track(track)
    run_obj = Run.start(config, out, overwrite=overwrite)
    return _finish(run_obj, progress=progress, tensorboard=tensorboard, threads=threads,
                   echo=echo, track=track)


def resume_run(out: str | Path, overrides: Mapping[str, Any] | None = None, *,
               progress: bool = True, tensorboard: bool = True, threads: int | None = None,
               echo: Echo | None = None, track: str | None = None) -> RunResult:
    """Continue the run in ``out`` from its last checkpoint (exactly: the same result as an
    uninterrupted run), from step 0 if it stopped before its first one.

    ``overrides`` are canonical run options; only those that do not change what is computed
    may differ from the saved ones (:data:`~agents.runs.config.RESUME_MUTABLE`, e.g.
    ``total_steps`` to extend a run). An extension equals training the new total in one go
    unless the last iteration was cut at the old total (``train_freq`` does not divide it) or
    a linear learning-rate schedule decayed toward the old total: then it warns, and
    config.json's ``extensions`` records exactly what changed
    (:meth:`~agents.algorithms.off_policy.OffPolicyAgent.extension_changes`).
    """
    if threads is not None and int(threads) < 1:
        raise ValueError(f"--threads must be >= 1, got {threads}")
    check_track(track)
    run_obj = Run.resume(out, overrides)
    return _finish(run_obj, progress=progress, tensorboard=tensorboard, threads=threads,
                   echo=echo, track=track)
