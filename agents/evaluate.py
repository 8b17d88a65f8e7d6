"""Deterministic evaluation of a trained run: return and action fluctuation per noise level.

    python -m agents.evaluate RUN_DIR --episodes 10 --obs-noise 0 0.1 0.2 --json eval.json

For each noise level the saved actor (``RUN_DIR/policy.pt``) acts without exploration noise on
a fresh env (``agents.envs.make_env``: the training env's wrappers, with ``ObservationNoise`` at
that level and ``RecordActionFluctuation``). Episode ``i`` starts from ``reset(seed=seed + i)``,
so every policy evaluated with the same seed sees the same initial states and the same noise
sequence until their actions differ. The table shows mean +- std over episodes (population std)
of the undiscounted return and of the fluctuation ratio (paper eq. 3, in the env's action units).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.actors import make_actor
from agents.checkpoint import POLICY_FORMAT, POLICY_NAME, load_file
from agents.envs import NoiseSpec, check_noise, make_env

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
) -> EvalResult:
    """Roll ``policy`` (observation -> action in the env's units) for ``episodes`` episodes.

    Actions are clipped to the action space before they are sent (a policy's valid output).
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    env = make_env(env_id, obs_noise, make_kwargs=make_kwargs)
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
    """A normalised-action actor as an env-unit policy: ``low + (a + 1) / 2 * (high - low)``."""

    def __init__(self, actor: nn.Module, low: np.ndarray, high: np.ndarray) -> None:
        self.actor = actor.eval()
        self.low = np.asarray(low, dtype=np.float64)
        self.half = (np.asarray(high, dtype=np.float64) - self.low) / 2.0

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
        a = self.actor(x)[0].numpy().astype(np.float64)
        return self.low + (a + 1.0) * self.half


def load_policy(run_dir: str | Path) -> tuple[ActorPolicy, dict[str, Any]]:
    """The actor saved in ``RUN_DIR/policy.pt`` as an env-unit policy, and the run config."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"run directory {run_dir} does not exist")
    data = load_file(run_dir / POLICY_NAME, POLICY_FORMAT)
    run = data["run"]
    obs_dim, act_dim = data["dims"]
    try:
        actor = make_actor(run["actor"], obs_dim, act_dim, run["actor_options"])
        actor.load_state_dict(data["actor"])
    except (RuntimeError, KeyError) as exc:
        raise ValueError(f"{run_dir / POLICY_NAME} does not match its run config ({exc})") \
            from None
    return ActorPolicy(actor, np.asarray(data["action_low"]), np.asarray(data["action_high"])), run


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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.evaluate",
        description="Evaluate a trained TD3 run: return and action fluctuation per noise level.")
    p.add_argument("run_dir", help="a run directory written by agents.train")
    p.add_argument("--episodes", type=int, default=10, help="episodes per noise level (10)")
    p.add_argument("--obs-noise", type=parse_noise, nargs="+", default=None, metavar="S",
                   help="observation noise levels U(-S, S) (number or 'paper'); "
                        "default: the run's training noise")
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED,
                   help=f"episode i starts from reset(seed=SEED + i) ({DEFAULT_EVAL_SEED})")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write results here")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-evaluate``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        policy, run = load_policy(args.run_dir)
        levels = args.obs_noise if args.obs_noise is not None else [run.get("obs_noise") or 0.0]
        rows: list[tuple[str, EvalResult]] = []
        for level in levels:
            check_noise(level)
            rows.append((noise_label(level), evaluate_policy(
                policy, run["env"], episodes=args.episodes, obs_noise=level, seed=args.seed)))
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    title = (f"{run['env']}  actor={run['actor']}  {args.episodes} episodes  "
             f"seeds {args.seed}..{args.seed + args.episodes - 1}")
    print(format_table(rows, title))
    if args.json is not None:
        payload = {"run_dir": str(args.run_dir), "env": run["env"], "actor": run["actor"],
                   "episodes": args.episodes, "seed": args.seed,
                   "results": {label: r.to_dict() for label, r in rows}}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
