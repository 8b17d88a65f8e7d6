"""Command line: ``python -m agents.evaluate RUN_DIR --episodes 10 --obs-noise 0 0.1 0.2``.

Scores a trained run (its ``policy.pt``) deterministically at each noise level with
:func:`agents.runs.evaluate.evaluate_run` (which documents the protocol), prints the paper's
table format (mean ± std over episodes of the undiscounted return and of the fluctuation
ratio) and writes the numbers to ``--json``. Noise levels are numbers, ``paper`` (the env's
paper noise, e.g. table 15's for DeepMind Control) or ``train`` (the run's own training noise,
the default). ``--env-kwargs JSON`` passes keyword arguments to the evaluation env's
``gym.make`` (e.g. ``'{"init_low": -0.5, "init_high": 0.5}'``: the double integrator's starts
U[-0.5, 0.5]^2; ``'{"init_errors": [0, 0, 0, 0]}'``: the vehicles start on the reference).
``--record-video DIR`` writes a video of every episode (the same episodes, the same scores).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.runs.config import DEFAULT_EVAL_SEED
from agents.runs.evaluate import (
    TRAIN_NOISE,
    EvalProtocol,
    constant_action_note,
    evaluate_run,
    format_table,
)
from agents.runs.files import check_output_file, write_json_safely
from agents.runs.options import parse_env_kwargs, parse_noise_word

__all__ = ["build_parser", "main"]


def parse_eval_noise(text: str) -> float | str:
    """One evaluation noise level: a number >= 0, 'paper' (the env's) or 'train' (the run's)."""
    if text == TRAIN_NOISE:
        return text
    try:
        return parse_noise_word(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"invalid noise level {text!r}: expected a number >= 0, 'paper' (the env's paper "
            f"noise) or 'train' (the run's training noise)") from None


def named_env_kwargs(text: str) -> tuple[str, dict]:
    """One ``--extra-env-kwargs NAME=JSON`` word."""
    name, sep, raw = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=JSON, got {text!r}")
    return name, parse_env_kwargs(raw)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.evaluate",
        description="Evaluate a trained run: return and action fluctuation per noise level.")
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
    p.add_argument("--extra-env-kwargs", type=named_env_kwargs, action="append", default=[],
                   metavar="NAME=JSON",
                   help="score every level again with these gym.make arguments, rows labelled "
                        "'LEVEL @NAME' (may be repeated), e.g. train_space='{\"init_low\": -1, "
                        "\"init_high\": 1}' beside --env-kwargs' U[-0.5, 0.5]^2")
    p.add_argument("--score-all-steps", action="store_true",
                   help="score the fluctuation over every step, not the setup's window (the "
                        "paper scored the first 500 steps of cartpole and reacher)")
    p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                   help="import MODULE first (one that registers the run's custom actor or "
                        "method); may be repeated")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write results here")
    p.add_argument("--record-video", type=Path, default=None, metavar="DIR",
                   help="write a video of every episode to DIR (rgb_array rendering, "
                        "gymnasium's RecordVideo; needs the 'video' extra; headless MuJoCo: "
                        "MUJOCO_GL=egl)")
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
        protocol = EvalProtocol(episodes=args.episodes,
                                obs_noise=tuple(args.obs_noise or [TRAIN_NOISE]),
                                seed=args.seed, env_kwargs=args.env_kwargs,
                                score_all_steps=args.score_all_steps,
                                imports=tuple(args.imports),
                                extra_env_kwargs=dict(args.extra_env_kwargs))
        evaluation = evaluate_run(args.run_dir, protocol, record_video=args.record_video)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    print(format_table(evaluation.rows, evaluation.title))
    note = constant_action_note([r for _, r in evaluation.rows])
    if note:
        print(note)
    if args.record_video is not None:
        print(f"{len(evaluation.payload['videos'])} video(s) in {args.record_video}")
    if args.json is not None and write_json_safely(evaluation.payload, args.json) != args.json:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
