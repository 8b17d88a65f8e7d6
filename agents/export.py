"""Command line: ``python -m agents.export RUN_DIR --format torch|onnx --out FILE``.

Exports a trained run's policy as a standalone model (observation -> action in the env's
units) with :func:`agents.runs.export.export_run`, which documents the files; then loads the
file back and compares it with the Python policy on ``--check`` observations (a difference
above the tolerance is an error, exit 1).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.runs.export import FORMATS, check_export_args, export_run

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.export",
        description="Export a trained run's policy as a standalone model that maps an "
                    "observation batch to actions in the env's units.")
    p.add_argument("run_dir", type=Path, help="a run directory written by agents.train")
    p.add_argument("--format", required=True, choices=FORMATS,
                   help="torch: a torch.export program (torch.export.load); onnx: an ONNX "
                        "model for onnxruntime (needs the 'onnx' extra)")
    p.add_argument("--out", required=True, type=Path, metavar="FILE",
                   help="the file to write (replaced atomically if it exists)")
    p.add_argument("--check", type=int, default=1000, metavar="N",
                   help="compare the written file with the Python policy on N observations "
                        "(0: no check) (default: 1000)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-export``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_export_args(args.run_dir, args.out, args.format, args.check)
        result = export_run(args.run_dir, args.out, args.format, check=args.check)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    meta = result.meta
    print(f"wrote {args.out} ({args.format}): {meta['actor']} on {meta['env']}, obs "
          f"({meta['obs_dim']},) -> action ({meta['act_dim']},) in env units")
    if result.max_error is not None:
        print(f"max |exported - Python policy| over {args.check} observations: "
              f"{result.max_error:.3g} (tolerance {result.tolerance:.3g})")
        if not result.matches:
            print(f"{parser.prog}: error: the exported model differs from the Python policy",
                  file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
