"""Deterministic evaluation of a trained run: return and action fluctuation per noise level.

    python -m agents.evaluate RUN_DIR --episodes 10 --obs-noise 0 0.1 0.2 --json eval.json

For each noise level the saved actor (``RUN_DIR/policy.pt``) acts without exploration noise on
a fresh env (``agents.envs.make_env``: the training env's wrappers, with ``ObservationNoise`` at
that level and ``RecordActionFluctuation``, then the run's smoothing methods'
``wrap_env(training=False)``). Noise levels are numbers, ``paper`` (the env's paper noise,
e.g. table 15's for DeepMind Control) or ``train`` (the run's own training noise, the
default). The fluctuation is scored over the setup's window (the first 500 steps of cartpole
and reacher, paper section 4.3) unless ``--score-all-steps``. ``--env-kwargs JSON`` passes
keyword arguments to the evaluation env's ``gym.make`` (e.g. ``'{"init_low": -0.5,
"init_high": 0.5}'``: the double integrator's starts U[-0.5, 0.5]^2, the original's work space;
``'{"init_errors": [0, 0, 0, 0]}'``: the vehicles start on the reference).

Episode ``i`` starts from ``reset(seed=seed + i)``, so every policy evaluated with the same
seed sees the same initial states and the same noise sequence until their actions differ. The
table shows mean +- std over episodes (population std) of the undiscounted return and of the
fluctuation ratio (paper eq. 3, in the env's action units).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

import agents.methods  # noqa: F401  (registers the built-in smoothing methods)
from agents.actors import build_actor
from agents.checkpoint import POLICY_FORMAT, POLICY_NAME, atomic_json_save, load_file
from agents.envs import NoiseSpec, apply_methods, check_noise, describe_scoring, make_env

#: Evaluation episodes start from reset(seed=DEFAULT_EVAL_SEED + i), away from training seeds.
DEFAULT_EVAL_SEED = 1_000_000

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class EvalResult:
    """Per-episode returns and fluctuation ratios of one evaluation."""

    returns: list[float] = field(default_factory=list)
    fluctuations: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)

    @property
    def return_mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def return_std(self) -> float:
        return float(np.std(self.returns))

    @property
    def fluctuation_mean(self) -> float:
        return float(np.mean(self.fluctuations))

    @property
    def fluctuation_std(self) -> float:
        return float(np.std(self.fluctuations))

    def to_dict(self) -> dict[str, Any]:
        return {"return_mean": self.return_mean, "return_std": self.return_std,
                "fluctuation_mean": self.fluctuation_mean,
                "fluctuation_std": self.fluctuation_std, "episodes": len(self.returns),
                "returns": self.returns, "fluctuations": self.fluctuations,
                "lengths": self.lengths}


def evaluate_policy(
    policy: Policy, env_id: str, *, episodes: int, obs_noise: NoiseSpec = None,
    seed: int = DEFAULT_EVAL_SEED, make_kwargs: dict[str, Any] | None = None,
    methods: Sequence[Any] = (), score_all_steps: bool = False,
) -> EvalResult:
    """Roll ``policy`` (observation -> action in the env's units) for ``episodes`` episodes.

    Actions are clipped to the action space before they are sent (a policy's valid output).
    ``methods`` wrap the env as in training (``wrap_env(training=False)``); the fluctuation
    is scored over the setup's window unless ``score_all_steps``.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    env = make_env(env_id, obs_noise, make_kwargs=make_kwargs, score_all_steps=score_all_steps)
    env = apply_methods(env, methods, training=False)
    low, high = env.action_space.low, env.action_space.high
    result = EvalResult()
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            total, length = 0.0, 0
            while True:
                action = np.clip(np.asarray(policy(obs), dtype=env.action_space.dtype),
                                 low, high)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                length += 1
                if terminated or truncated:
                    break
            result.returns.append(total)
            result.fluctuations.append(float(info["smoothness"]["fluctuation"]))
            result.lengths.append(length)
    finally:
        env.close()
    return result


class ActorPolicy:
    """A normalised-action actor as an env-unit policy: ``low + (a + 1) / 2 * (high - low)``.

    Called with one observation ``(obs_dim,)`` it returns one action ``(act_dim,)``; with a
    batch ``(B, obs_dim)`` (one forward pass) it returns ``(B, act_dim)``.
    """

    def __init__(self, actor: nn.Module, low: np.ndarray, high: np.ndarray,
                 methods: Sequence[Any] = ()) -> None:
        self.actor = actor.eval()
        self.methods = list(methods)  # the run's smoothing methods (their evaluation wrappers)
        self.low = np.asarray(low, dtype=np.float64)
        self.half = (np.asarray(high, dtype=np.float64) - self.low) / 2.0

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        single = x.ndim == 1
        a = self.actor(x.unsqueeze(0) if single else x).numpy().astype(np.float64)
        return self.low + ((a[0] if single else a) + 1.0) * self.half


def load_policy(
    run_dir: str | Path, imports: Sequence[str] = ()
) -> tuple[ActorPolicy, dict[str, Any]]:
    """The actor saved in ``RUN_DIR/policy.pt`` as an env-unit policy, and the run config.

    The run's smoothing methods are rebuilt too (``policy.methods``: their ``make_actor``
    shaped the network, their ``wrap_env`` wraps the evaluation envs). ``imports`` are modules
    to import first: those that register a custom actor or method the run used.
    """
    from agents.td3 import methods_from_records

    for module in imports:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ValueError(f"--import {module}: cannot import it ({exc})") from None
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"run directory {run_dir} does not exist")
    data = load_file(run_dir / POLICY_NAME, POLICY_FORMAT)
    run = data["run"]
    obs_dim, act_dim = data["dims"]
    hint = ("; if the run used a custom actor or method, import the module that registers it "
            "(python -m agents.evaluate RUN --import MODULE, or load_policy(run, "
            "imports=[MODULE]))")
    try:
        methods = methods_from_records(run.get("methods"))
        actor = build_actor(run["actor"], obs_dim, act_dim, run["actor_options"], methods)
    except ValueError as exc:
        raise ValueError(f"{run_dir}: {exc}{hint if 'unknown' in str(exc) else ''}") from None
    try:
        actor.load_state_dict(data["actor"])
    except (RuntimeError, KeyError) as exc:
        raise ValueError(f"{run_dir / POLICY_NAME} does not match its run config ({exc})") \
            from None
    return ActorPolicy(actor, np.asarray(data["action_low"]), np.asarray(data["action_high"]),
                       methods), run


def format_table(rows: Sequence[tuple[str, EvalResult]], title: str = "") -> str:
    """The paper's table format: ``mean ± std`` of return and fluctuation per row."""
    lines = [title] if title else []
    lines.append(f"{'obs noise':>12}  {'return':>22}  {'fluctuation':>20}")
    for label, r in rows:
        ret = f"{_fmt(r.return_mean)} ± {_fmt(r.return_std)}"
        flu = f"{_fmt(r.fluctuation_mean)} ± {_fmt(r.fluctuation_std)}"
        lines.append(f"{label:>12}  {ret:>22}  {flu:>20}")
    return "\n".join(lines)


def _fmt(x: float) -> str:
    if x == 0 or not math.isfinite(x):
        return f"{x:.3g}"
    return f"{x:.4g}" if abs(x) >= 1e-3 else f"{x:.2e}"


def noise_label(obs_noise: NoiseSpec) -> str:
    """A JSON key / table label for a noise level."""
    if obs_noise is None:
        return "0"
    if isinstance(obs_noise, str):
        return obs_noise
    if isinstance(obs_noise, (list, tuple)):
        return "[" + ", ".join(f"{v:g}" for v in obs_noise) + "]"
    return f"{float(obs_noise):g}"


#: ``agents.evaluate --obs-noise train``: the run's own training noise level.
TRAIN_NOISE = "train"


def parse_noise(text: str) -> float | str:
    """One ``--obs-noise`` value: a non-negative number or 'paper'."""
    if text == "paper":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid noise level {text!r}: expected a number >= 0 or 'paper'") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"noise level must be finite and >= 0, got {text}")
    return value


def parse_eval_noise(text: str) -> float | str:
    """One evaluation noise level: a number >= 0, 'paper' (the env's) or 'train' (the run's)."""
    if text == TRAIN_NOISE:
        return text
    try:
        return parse_noise(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"invalid noise level {text!r}: expected a number >= 0, 'paper' (the env's paper "
            f"noise) or 'train' (the run's training noise)") from None


def resolve_eval_noise(level: float | str, run: dict[str, Any]) -> tuple[str, NoiseSpec]:
    """(table label, noise spec) of one level; ``train`` becomes the run's training noise."""
    if level == TRAIN_NOISE:
        train = run.get("obs_noise") or 0.0
        return f"train ({noise_label(train)})", train
    return noise_label(level), check_noise(level)


def parse_env_kwargs(text: str) -> dict[str, Any]:
    """``--env-kwargs``: a JSON object of keyword arguments for the env's ``gym.make``."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not valid JSON ({exc.msg}); expected an object such as "
            f"'{{\"init_low\": -0.5, \"init_high\": 0.5}}'") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(
            f"expected a JSON object of gym.make keyword arguments, got {text!r}")
    return value


def run_env_kwargs(run: Mapping[str, Any]) -> dict[str, Any]:
    """The gym.make keyword arguments a run's evaluations use by default.

    Its ``eval_env_kwargs`` when set, else its training ``env_kwargs`` (so a run trained on a
    changed env is scored on that env unless it says otherwise); ``{}`` for a run recorded
    before either existed.
    """
    chosen = run.get("eval_env_kwargs")
    return dict((run.get("env_kwargs") or {}) if chosen is None else chosen)


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any] | None,
                     flag: str = "--env-kwargs") -> None:
    """ValueError naming ``flag`` unless ``gym.make(env_id, **env_kwargs)`` builds and resets.

    Run before any episode, so that a key the env does not take (a TypeError from its
    constructor) or a value it refuses fails at once with the env's own message.
    """
    if not env_kwargs:
        return
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"{flag} must be a JSON object, got {env_kwargs!r}")
    shown = json.dumps(env_kwargs)
    try:
        env = make_env(env_id, make_kwargs=env_kwargs, record_fluctuation=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{flag} {shown}: {env_id} rejects it ({exc})") from None
    try:
        env.reset(seed=0)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{flag} {shown}: {env_id} rejects it at reset ({exc})") from None
    finally:
        env.close()


def check_output_dir(path: str | Path, flag: str, shown: str | Path | None = None) -> None:
    """ValueError unless ``path`` is, or can be created as, a writable directory.

    Checked by creating and removing a probe file, so the answer is the file system's (also
    for root, read-only mounts and full ACLs), before any work starts.
    """
    path = Path(path)
    shown = path if shown is None else shown
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        where = "exists and is not a directory" if existing == Path(shown) else \
            f"cannot be created: {existing} is a file"
        raise ValueError(f"{flag} {shown}: {where}")
    try:
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"{flag} {shown}: {existing} is not writable ({exc.strerror})") \
            from None


def check_output_file(path: str | Path, flag: str) -> None:
    """ValueError unless a file can be written at ``path`` (checked before any work)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {path}: is a directory, expected a file path")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{flag} {path}: the file is not writable")
    check_output_dir(path.parent, flag, shown=path)


def write_json_safely(payload: Any, path: Path) -> Path | None:
    """Write ``payload`` to ``path``; if that fails, to a temp file, saying where on stderr.

    Returns where the results are (None only if no file could be written at all, after
    printing them to stderr): results are never lost to a bad output path.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_json_save(payload, path)
        return path
    except OSError as exc:
        reason = f"cannot write {path} ({exc.strerror or exc})"
    fallback = Path(tempfile.gettempdir()) / f"smoothgym-eval-{time.strftime('%Y%m%d-%H%M%S')}" \
        f"-{os.getpid()}.json"
    try:
        atomic_json_save(payload, fallback)
    except OSError:
        print(f"{reason}; results:\n{json.dumps(payload, indent=2)}", file=sys.stderr)
        return None
    print(f"{reason}; the results are in {fallback}", file=sys.stderr)
    return fallback


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.evaluate",
        description="Evaluate a trained TD3 run: return and action fluctuation per noise level.")
    p.add_argument("run_dir", help="a run directory written by agents.train")
    p.add_argument("--episodes", type=int, default=10, help="episodes per noise level (10)")
    p.add_argument("--obs-noise", type=parse_eval_noise, nargs="+", default=None, metavar="S",
                   help="observation noise levels U(-S, S): numbers, 'paper' (the env's paper "
                        "noise level) or 'train' (the run's training noise; the default)")
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED,
                   help=f"episode i starts from reset(seed=SEED + i), SEED >= 0 "
                        f"({DEFAULT_EVAL_SEED})")
    p.add_argument("--env-kwargs", type=parse_env_kwargs, default=None, metavar="JSON",
                   help="keyword arguments of the evaluation env's gym.make, a JSON object "
                        "(default: the run's --eval-env-kwargs, else its --env-kwargs; '{}' = "
                        "the env's own), e.g. '{\"init_low\": -0.5, \"init_high\": 0.5}' "
                        "(the double integrator's starts U[-0.5, 0.5]^2) or "
                        "'{\"init_errors\": [0, 0, 0, 0]}' (the vehicles start on the reference)")
    p.add_argument("--score-all-steps", action="store_true",
                   help="score the fluctuation over every step, not the setup's window (the "
                        "paper scored the first 500 steps of cartpole and reacher)")
    p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                   help="import MODULE first (one that registers the run's custom actor or "
                        "method); may be repeated")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write results here")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-evaluate``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    try:
        if args.json is not None:
            check_output_file(args.json, "--json")
        policy, run = load_policy(args.run_dir, args.imports)
        levels = [resolve_eval_noise(level, run)
                  for level in (args.obs_noise or [TRAIN_NOISE])]
        if args.env_kwargs is None:
            args.env_kwargs = run_env_kwargs(run)
        check_env_kwargs(run["env"], args.env_kwargs)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    rows: list[tuple[str, EvalResult]] = []
    for label, level in levels:
        rows.append((label, evaluate_policy(
            policy, run["env"], episodes=args.episodes, obs_noise=level, seed=args.seed,
            make_kwargs=args.env_kwargs, methods=policy.methods,
            score_all_steps=args.score_all_steps)))
    scoring = describe_scoring(run["env"], args.score_all_steps)
    methods = ", ".join(m["name"] for m in run.get("methods", [])) or "none"
    title = (f"{run['env']}  actor={run['actor']}  methods={methods}  {args.episodes} episodes"
             f"  seeds {args.seed}..{args.seed + args.episodes - 1}"
             + (f"  env kwargs {json.dumps(args.env_kwargs)}" if args.env_kwargs else "")
             + f"\n{scoring}")
    print(format_table(rows, title))
    if args.json is not None:
        payload = {"run_dir": str(args.run_dir), "env": run["env"], "actor": run["actor"],
                   "methods": run.get("methods", []), "episodes": args.episodes,
                   "seed": args.seed, "env_kwargs": args.env_kwargs or {},
                   "scoring": scoring,
                   "score_all_steps": args.score_all_steps,
                   "results": {label: r.to_dict() for label, r in rows}}
        if write_json_safely(payload, args.json) != args.json:
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
