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
``zoo:NAME`` evaluates an entry of the model zoo (:mod:`agents.runs.zoo`), by default under
the protocol its recorded numbers come from (the flags given replace its parts).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.runs.eval_flags import add_protocol_flags, parse_eval_noise, protocol_from_args
from agents.runs.evaluate import constant_action_note, evaluate_run, format_table
from agents.runs.files import check_output_file, write_json_safely
from agents.runs.zoo import resolve_run

__all__ = ["build_parser", "main", "parse_eval_noise"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.evaluate",
        description="Evaluate a trained run: return and action fluctuation per noise level.")
    p.add_argument("run_dir", help="a run directory written by agents.train, or zoo:NAME (an "
                                   "entry of the model zoo: python -m agents.zoo list)")
    add_protocol_flags(p, zoo_note=True)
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
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed is not None and args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    try:
        if args.json is not None:
            check_output_file(args.json, "--json")
        run_dir, entry = resolve_run(args.run_dir)
        protocol = protocol_from_args(args, None if entry is None else entry.protocol)
        evaluation = evaluate_run(run_dir, protocol, record_video=args.record_video)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    print(format_table(evaluation.rows, evaluation.title))
    if entry is not None:
        label, recorded = entry.headline
        print(f"zoo entry {entry.name} records at noise {label}: return "
              f"{recorded.return_mean:.4g}, fluctuation {recorded.fluctuation_mean:.4g} "
              f"({entry.meta.get('page') or 'no page'})")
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
