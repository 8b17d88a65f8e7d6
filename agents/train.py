"""Command-line training: ``python -m agents.train`` (console script ``smoothgym-train``).

    python -m agents.train --env SmoothGym/DoubleIntegrator-v0 --actor lipsnet-l \\
        --total-steps 30000 --random-steps 5000 --out runs/di-lipsnet

writes to ``OUT``: ``config.json`` (the resolved configuration), ``progress.csv`` (one row per
finished episode), ``tb/`` (TensorBoard), ``checkpoint.pt`` + ``policy.pt`` (periodic and final,
atomic), ``evaluation.json`` (the final deterministic evaluation), and prints return and
fluctuation side by side at the end. ``--resume OUT`` continues a run exactly where its last
checkpoint left it; SIGINT / SIGTERM finish the current iteration, checkpoint and exit.

Option resolution: TD3 defaults (paper table 13) < the env's paper preset for the actor
(``agents.presets``) < flags given on the command line.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import platform
import re
import signal
import sys
import time
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.actors import actor_names, actor_spec, resolve_actor_options
from agents.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    CONFIG_NAME,
    POLICY_NAME,
    atomic_json_save,
    atomic_write,
    load_file,
    read_json,
    save_checkpoint,
)
from agents.envs import check_noise, make_env
from agents.evaluate import (
    DEFAULT_EVAL_SEED,
    EvalResult,
    evaluate_policy,
    format_table,
    noise_label,
    parse_noise,
)
from agents.presets import preset_options, preset_source
from agents.td3 import TD3, TD3Config, jsonable

PROGRESS_NAME = "progress.csv"
TB_DIR = "tb"
EVAL_NAME = "evaluation.json"
RUN_FILES = (CONFIG_NAME, CHECKPOINT_NAME, POLICY_NAME, PROGRESS_NAME, TB_DIR, EVAL_NAME)

#: progress.csv columns (empty cell = not applicable, e.g. k_* for an MLP actor).
CSV_COLUMNS = ("step", "episode", "return", "length", "terminated", "fluctuation", "sm",
               "critic_loss", "actor_loss", "k_mean", "k_std", "k_min", "k_max",
               "steps_per_s", "time_s")

#: Flags that may differ on --resume (they do not change what is computed).
RESUME_MUTABLE = {"total_steps", "checkpoint_every", "eval_episodes", "eval_seed", "progress",
                  "tensorboard", "log_every", "threads", "resume"}

#: CLI flag -> TD3Config field (same names with dashes).
TD3_FIELDS = tuple(f.name for f in fields(TD3Config))

#: Actor option flags (dest = the option name the actor factory takes).
ACTOR_FLAGS = {"hidden_sizes": "--actor-hidden", "k_hidden_sizes": "--k-hidden",
               "k_init": "--k-init", "penalty": "--penalty", "eps": "--lipsnet-eps",
               "norm": "--norm", "layer_norms": "--layer-norms"}


# -- command line -------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    S = argparse.SUPPRESS  # absent flags stay absent: we know exactly what the user gave
    d = TD3Config()
    p = argparse.ArgumentParser(
        prog="python -m agents.train", argument_default=S,
        description="Train TD3 with a smooth actor and report return and action fluctuation.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    run = p.add_argument_group("run")
    run.add_argument("--env", help="Gymnasium env id with a Box action space (required for "
                                   "a new run), e.g. SmoothGym/DoubleIntegrator-v0")
    run.add_argument("--actor", help=f"actor network: {', '.join(actor_names())} (mlp)")
    run.add_argument("--total-steps", type=int, help="env steps to train for (100000)")
    run.add_argument("--seed", type=int, help="seed of everything random (0)")
    run.add_argument("--obs-noise", type=parse_noise, nargs="+", metavar="S",
                     help="training observation noise U(-S, S): one number, one per "
                          "dimension, or 'paper' (0)")
    run.add_argument("--out", type=Path, help="run directory (runs/<env>__<actor>__s<seed>__"
                                              "<time>); must not hold a run already")
    run.add_argument("--resume", type=Path, metavar="OUT", help="continue the run in OUT")
    run.add_argument("--checkpoint-every", type=int, help="env steps between checkpoints "
                                                          "(10000)")
    run.add_argument("--eval-episodes", type=int, help="final evaluation episodes; 0 = none "
                                                       "(10)")
    run.add_argument("--eval-seed", type=int, help=f"final evaluation seeds start here "
                                                   f"({DEFAULT_EVAL_SEED})")
    run.add_argument("--log-every", type=int, help="env steps between training scalars (1000)")
    run.add_argument("--threads", type=int, help="torch CPU threads (1: fastest for small nets)")
    run.add_argument("--no-progress", dest="progress", action="store_false",
                     help="no progress bar")
    run.add_argument("--no-tensorboard", dest="tensorboard", action="store_false",
                     help="no TensorBoard logs")

    td3 = p.add_argument_group("TD3 (defaults: LipsNet paper, table 13)")
    for f in fields(TD3Config):
        if f.name == "critic_hidden_sizes":
            continue
        default = getattr(d, f.name)
        td3.add_argument("--" + f.name.replace("_", "-"), type=type(default), dest=f.name,
                         help=f"({default})")
    td3.add_argument("--critic-hidden", type=int, nargs="+", dest="critic_hidden_sizes",
                     metavar="N", help=f"critic hidden layer widths {list(d.critic_hidden_sizes)}")

    act = p.add_argument_group("actor options (defaults: the actor's, then the env's preset)")
    act.add_argument("--actor-hidden", type=int, nargs="+", dest="hidden_sizes", metavar="N",
                     help="actor hidden layer widths (64 64)")
    act.add_argument("--k-hidden", type=int, nargs="+", dest="k_hidden_sizes", metavar="N",
                     help="LipsNet-L: K(x) hidden widths (32)")
    act.add_argument("--k-init", type=float, dest="k_init", help="LipsNet: initial K")
    act.add_argument("--penalty", "--lambda", type=float, dest="penalty",
                     help="LipsNet: weight lambda of mean(K(x)^2)")
    act.add_argument("--lipsnet-eps", type=float, dest="eps", help="LipsNet: eps (1e-4)")
    act.add_argument("--norm", choices=("fro", "spectral"), dest="norm",
                     help="LipsNet: norm of the Jacobian (fro)")
    act.add_argument("--layer-norms", type=float, nargs="+", dest="layer_norms", metavar="C",
                     help="MLP-SN: spectral norm of every linear layer (one value) or of each")
    act.add_argument("--actor-option", action="append", dest="actor_option", metavar="KEY=JSON",
                     help="any other actor option, e.g. --actor-option width=128")
    return p


def _noise_from_args(values: list[float | str]) -> float | list[float] | str:
    if len(values) == 1:
        return values[0]
    if any(isinstance(v, str) for v in values):
        raise ValueError("--obs-noise 'paper' cannot be combined with numbers")
    return [float(v) for v in values]


def _flag_value(key: str, value: Any) -> Any:
    """A flag's value as stored in config.json (lists, one --layer-norms value = a number)."""
    if key == "layer_norms" and isinstance(value, (list, tuple)) and len(value) == 1:
        return float(value[0])
    return list(value) if isinstance(value, (list, tuple)) else value


def _actor_overrides(given: Mapping[str, Any]) -> dict[str, Any]:
    opts = {k: _flag_value(k, given[k]) for k in ACTOR_FLAGS if k in given}
    for item in given.get("actor_option", []):
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--actor-option expects KEY=VALUE, got {item!r}")
        try:
            opts[key] = json.loads(raw)
        except json.JSONDecodeError:
            opts[key] = raw
    return opts


def resolve_run_config(given: Mapping[str, Any]) -> dict[str, Any]:
    """The full configuration of a new run from the flags the user gave (ValueError if bad)."""
    if "env" not in given:
        raise ValueError("--env is required for a new run (or --resume OUT to continue one)")
    env_id, actor = given["env"], given.get("actor", "mlp")
    actor_spec(actor)  # unknown actor -> ValueError listing the valid names
    td3 = TD3Config(**{k: given[k] for k in TD3_FIELDS if k in given})
    overrides = _actor_overrides(given)
    spec_opts = set(actor_spec(actor).defaults)
    for key in overrides:
        if key not in spec_opts:
            flag = ACTOR_FLAGS.get(key, f"--actor-option {key}")
            raise ValueError(f"{flag} does not apply to actor {actor!r} "
                             f"(its options: {', '.join(sorted(spec_opts)) or 'none'})")
    options = resolve_actor_options(actor, {**preset_options(env_id, actor), **overrides})
    obs_noise = check_noise(_noise_from_args(given["obs_noise"])) if "obs_noise" in given \
        else 0.0
    seed = given.get("seed", 0)
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    return {
        "env": env_id,
        "actor": actor,
        "actor_options": jsonable(options),
        "preset": preset_source(env_id),
        "seed": seed,
        "obs_noise": obs_noise,
        "total_steps": given.get("total_steps", 100_000),
        "td3": td3.to_dict(),
        "checkpoint_every": given.get("checkpoint_every", 10_000),
        "eval_episodes": given.get("eval_episodes", 10),
        "eval_seed": given.get("eval_seed", DEFAULT_EVAL_SEED),
        "log_every": given.get("log_every", 1000),
        "versions": {"python": platform.python_version(), "torch": torch.__version__,
                     "numpy": np.__version__},
    }


def _check_run_numbers(run: Mapping[str, Any]) -> None:
    for key, low in (("total_steps", 0), ("checkpoint_every", 1), ("eval_episodes", 0),
                     ("log_every", 1)):
        if run[key] < low:
            raise ValueError(f"--{key.replace('_', '-')} must be >= {low}, got {run[key]}")


def _check_resume_flags(given: Mapping[str, Any], run: Mapping[str, Any]) -> None:
    """Flags given with --resume must agree with the saved run (except RESUME_MUTABLE)."""
    saved_td3, saved_opts = run["td3"], run["actor_options"]
    for key, value in given.items():
        if key in RESUME_MUTABLE or key == "out":
            continue
        if key in TD3_FIELDS:
            saved, value = saved_td3[key], _flag_value(key, value)
        elif key in ACTOR_FLAGS:
            saved, value = saved_opts.get(key), _flag_value(key, value)
        elif key == "obs_noise":
            saved, value = run["obs_noise"], check_noise(_noise_from_args(value))
        elif key == "actor_option":
            overrides = _actor_overrides({"actor_option": value})
            for k, v in overrides.items():
                if saved_opts.get(k) != jsonable(v):
                    raise ValueError(f"--resume: actor option {k}={v!r} differs from the run's "
                                     f"{saved_opts.get(k)!r}")
            continue
        else:
            saved = run.get(key)
        if saved != value:
            raise ValueError(f"--resume: --{key.replace('_', '-')} {value!r} differs from the "
                             f"run's {saved!r}; a resumed run keeps its configuration")
    if "out" in given and Path(given["out"]).resolve() != Path(given["resume"]).resolve():
        raise ValueError("--resume OUT continues the run in OUT; do not also give another --out")


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.-]+", "-", text).strip("-")


# -- logging ------------------------------------------------------------------------------------


class RunLogger:
    """progress.csv (one row per episode) and TensorBoard scalars, resumable."""

    def __init__(self, run_dir: Path, *, tensorboard: bool, resume_step: int | None) -> None:
        self.path = run_dir / PROGRESS_NAME
        if resume_step is None or not self.path.exists():
            atomic_write(self.path, lambda f: f.write((",".join(CSV_COLUMNS) + "\n").encode()))
        else:  # drop rows logged after the checkpoint we resume from
            kept = _csv_rows_until(self.path, resume_step)
            atomic_write(self.path, lambda f: f.write(kept.encode()))
        self._file = self.path.open("a", newline="", buffering=1)
        self._csv = csv.DictWriter(self._file, fieldnames=CSV_COLUMNS, extrasaction="ignore")
        self.tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # pragma: no cover - tensorboard is an optional dependency
                print("tensorboard is not installed: no TensorBoard logs", file=sys.stderr)
            else:
                purge = None if resume_step is None else resume_step + 1
                self.tb = SummaryWriter(str(run_dir / TB_DIR), purge_step=purge)

    def episode(self, row: Mapping[str, Any]) -> None:
        self._csv.writerow({k: _cell(v) for k, v in row.items()})
        if self.tb is not None:
            step = int(row["step"])
            for key in ("return", "length", "fluctuation", "sm"):
                if key in row:
                    self.tb.add_scalar(f"episode/{key}", row[key], step)

    def scalars(self, step: int, values: Mapping[str, float]) -> None:
        if self.tb is None:
            return
        for key, value in values.items():
            group = "lipsnet" if key.startswith("k_") else (
                "perf" if key == "steps_per_s" else "train")
            self.tb.add_scalar(f"{group}/{key}", value, step)

    def close(self) -> None:
        self._file.close()
        if self.tb is not None:
            self.tb.close()


def _cell(value: Any) -> Any:
    if isinstance(value, float):
        return f"{value:.6g}"
    return value


def _csv_rows_until(path: Path, step: int) -> str:
    text = path.read_text()
    reader = csv.DictReader(io.StringIO(text))
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in reader:
        try:
            if int(row["step"]) <= step:
                writer.writerow(row)
        except (KeyError, TypeError, ValueError):
            continue
    return out.getvalue()


# -- signals ------------------------------------------------------------------------------------


class StopFlag:
    """SIGINT / SIGTERM request a stop at the next iteration boundary; a second one aborts."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    @contextmanager
    def installed(self) -> Iterator[StopFlag]:
        old: dict[int, Any] = {}
        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, self._handler)
        except ValueError:  # not the main thread: no handlers, no graceful stop
            pass
        try:
            yield self
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)


# -- the run ------------------------------------------------------------------------------------


class Run:
    """A training run in a directory: new (``start``) or continued (``resume``)."""

    def __init__(self, run_dir: Path, run: dict[str, Any], agent: TD3,
                 logger_state: Mapping[str, Any] | None) -> None:
        self.dir, self.run, self.agent = run_dir, run, agent
        state = dict(logger_state or {})
        self.elapsed = float(state.get("elapsed", 0.0))
        self.returns: deque[float] = deque(state.get("returns", []), maxlen=10)
        self.flucts: deque[float] = deque(state.get("flucts", []), maxlen=10)

    @classmethod
    def start(cls, given: Mapping[str, Any]) -> Run:
        run = resolve_run_config(given)
        _check_run_numbers(run)
        run_dir = Path(given["out"]) if "out" in given else Path("runs") / (
            f"{_slug(run['env'])}__{run['actor']}__s{run['seed']}__"
            f"{time.strftime('%Y%m%d-%H%M%S')}")
        existing = [n for n in RUN_FILES if (run_dir / n).exists()]
        if existing:
            raise ValueError(f"{run_dir} already holds a run ({', '.join(existing)}); use "
                             f"--resume {run_dir} to continue it, or choose another --out")
        if run_dir.exists() and not run_dir.is_dir():
            raise ValueError(f"--out {run_dir} exists and is not a directory")
        agent = _make_agent(run)  # validates env and actor before anything is written
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_json_save(run, run_dir / CONFIG_NAME)
        return cls(run_dir, run, agent, None)

    @classmethod
    def resume(cls, given: Mapping[str, Any]) -> tuple[Run, Mapping[str, Any]]:
        run_dir = Path(given["resume"])
        if not run_dir.is_dir():
            raise ValueError(f"--resume {run_dir}: no such run directory")
        run = read_json(run_dir / CONFIG_NAME, f"--resume {run_dir}")
        ckpt = load_file(run_dir / CHECKPOINT_NAME, CHECKPOINT_FORMAT)
        skip = RESUME_MUTABLE | {"versions"}  # library versions may change between sessions
        immutable = {k: v for k, v in run.items() if k not in skip}
        saved = {k: v for k, v in dict(ckpt.get("run") or {}).items() if k not in skip}
        if immutable != saved:
            diff = sorted(k for k in set(immutable) | set(saved)
                          if immutable.get(k) != saved.get(k))
            raise ValueError(f"--resume {run_dir}: {CHECKPOINT_NAME} belongs to a different "
                             f"run than {CONFIG_NAME} (differs in {diff})")
        _check_resume_flags(given, run)
        run = dict(run)
        for key in RESUME_MUTABLE & set(given) & set(run):
            run[key] = given[key]
        _check_run_numbers(run)
        agent = _make_agent(run)
        agent.load_state_dict(ckpt["agent"])  # ValueError on any mismatch
        if run["total_steps"] < agent.global_step:
            raise ValueError(f"--total-steps {run['total_steps']} is below the checkpoint's "
                             f"step {agent.global_step}")
        atomic_json_save(run, run_dir / CONFIG_NAME)
        return cls(run_dir, run, agent, ckpt.get("logger")), ckpt

    def checkpoint(self) -> None:
        a = self.agent
        space = a.action_space
        policy = {"actor": a.actor.state_dict(), "dims": (a.obs_dim, a.act_dim),
                  "action_low": np.asarray(space.low).tolist(),
                  "action_high": np.asarray(space.high).tolist(), "step": a.global_step}
        logger_state = {"elapsed": self.elapsed + time.perf_counter() - self._t0,
                        "returns": list(self.returns), "flucts": list(self.flucts)}
        save_checkpoint(self.dir, self.run, a.state_dict(), logger_state, policy)

    def train(self, *, progress: bool, tensorboard: bool, resumed: bool) -> int | None:
        """Train to total_steps; returns the signal number if stopped by one."""
        from tqdm.auto import tqdm

        a, run = self.agent, self.run
        total = int(run["total_steps"])
        logger = RunLogger(self.dir, tensorboard=tensorboard,
                           resume_step=a.global_step if resumed else None)
        self._t0 = time.perf_counter()
        stop = StopFlag()
        last = {"ckpt": a.global_step, "log": a.global_step, "t": self._t0,
                "step": a.global_step}
        bar = tqdm(total=total, initial=a.global_step, unit="step", disable=not progress,
                   dynamic_ncols=True, desc=f"{run['actor']} on {run['env']}")

        def callback(agent: TD3, finished: list[dict[str, float]]) -> bool:
            now = time.perf_counter()
            sps = (agent.global_step - last["step"]) / max(now - last["t"], 1e-9)
            train_stats = {k: float(v) for k, v in agent.last_losses.items()}
            for rec in finished:
                self.returns.append(rec["return"])
                if "fluctuation" in rec:
                    self.flucts.append(rec["fluctuation"])
                row = {**rec, **{f"{k}_loss": v for k, v in train_stats.items()},
                       **agent.lipschitz_stats(), "steps_per_s": sps,
                       "time_s": self.elapsed + now - self._t0}
                logger.episode(row)
            if agent.global_step - last["log"] >= run["log_every"]:
                logger.scalars(agent.global_step, {**{f"{k}_loss": v for k, v in
                                                      train_stats.items()},
                                                   **agent.lipschitz_stats(),
                                                   "steps_per_s": sps})
                last["log"] = agent.global_step
            bar.update(agent.global_step - last["step"])
            last["step"], last["t"] = agent.global_step, now
            if finished:
                post = {"ret": f"{np.mean(self.returns):.4g}"}
                if self.flucts:
                    post["fluct"] = f"{np.mean(self.flucts):.3g}"
                bar.set_postfix(post, refresh=False)
            if agent.global_step - last["ckpt"] >= run["checkpoint_every"]:
                self.checkpoint()
                last["ckpt"] = agent.global_step
            return stop.signum is None

        try:
            with stop.installed():
                a.learn(total, callback)
                self.checkpoint()
        finally:
            bar.close()
            logger.close()
        return stop.signum


def _make_agent(run: Mapping[str, Any]) -> TD3:
    env = make_env(run["env"], run["obs_noise"])
    return TD3(env, run["actor"], run["actor_options"], TD3Config.from_dict(run["td3"]),
               seed=int(run["seed"]))


def final_evaluation(run_obj: Run) -> EvalResult | None:
    """Deterministic evaluation of the trained actor at the training noise level."""
    run = run_obj.run
    if run["eval_episodes"] <= 0:
        return None
    from agents.evaluate import load_policy

    policy, _ = load_policy(run_obj.dir)
    result = evaluate_policy(policy, run["env"], episodes=int(run["eval_episodes"]),
                             obs_noise=run["obs_noise"], seed=int(run["eval_seed"]))
    atomic_json_save({"env": run["env"], "actor": run["actor"],
                      "step": run_obj.agent.global_step, "episodes": run["eval_episodes"],
                      "seed": run["eval_seed"],
                      "results": {noise_label(run["obs_noise"]): result.to_dict()}},
                     run_obj.dir / EVAL_NAME)
    return result


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-train``); returns the exit code."""
    parser = build_parser()
    given = vars(parser.parse_args(argv))
    torch.set_num_threads(int(given.get("threads", 1)))
    try:
        if "resume" in given:
            run_obj, _ = Run.resume(given)
            resumed = True
        else:
            run_obj = Run.start(given)
            resumed = False
    except (ValueError, TypeError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    except KeyError as exc:  # a run configuration without a required entry
        parser.exit(2, f"{parser.prog}: error: the run configuration lacks {exc}\n")
    run = run_obj.run
    t0 = time.perf_counter()
    signum = run_obj.train(progress=given.get("progress", True),
                           tensorboard=given.get("tensorboard", True), resumed=resumed)
    step = run_obj.agent.global_step
    if signum is not None:
        print(f"\ninterrupted by {signal.Signals(signum).name} at step {step}: checkpoint "
              f"saved; continue with  python -m agents.train --resume {run_obj.dir}",
              file=sys.stderr)
        return 128 + signum
    minutes = (time.perf_counter() - t0) / 60
    print(f"\ntrained {run['actor']} on {run['env']} for {step} steps in {minutes:.1f} min; "
          f"run directory: {run_obj.dir}")
    result = final_evaluation(run_obj)
    if result is not None:
        print(format_table([(noise_label(run["obs_noise"]), result)],
                           f"deterministic evaluation, {len(result.returns)} episodes:"))
        if not math.isfinite(result.return_mean):
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
