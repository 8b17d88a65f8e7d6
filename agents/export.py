"""Command line: ``python -m agents.export RUN_DIR --format torch|onnx --out FILE``.

Exports a trained run's controller as a standalone model (the env's observation -> the action
it executes, in the env's units; the smoothing methods' wrappers inside, their state as an
input and an output) with :func:`agents.runs.export.export_run`, which documents the files;
then loads the file back and compares it with the controller ``agents.evaluate`` runs along
``--check`` steps of evaluation episodes (a difference above the tolerance is an error, exit 1).
``zoo:NAME`` exports an entry of the model zoo (:mod:`agents.runs.zoo`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.runs.export import (
    FLOAT32_FACTOR,
    FORMATS,
    RELATIVE_TOLERANCE,
    check_export_args,
    export_run,
)
from agents.runs.zoo import resolve_run

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.export",
        description="Export a trained run's policy as a standalone model that maps an "
                    "observation batch to actions in the env's units.")
    p.add_argument("run_dir", help="a run directory written by agents.train, or zoo:NAME (an "
                                   "entry of the model zoo: python -m agents.zoo list)")
    p.add_argument("--format", required=True, choices=FORMATS,
                   help="torch: a torch.export program (torch.export.load); onnx: an ONNX "
                        "model for onnxruntime (needs the 'onnx' extra)")
    p.add_argument("--out", required=True, type=Path, metavar="FILE",
                   help="the file to write (replaced atomically if it exists)")
    p.add_argument("--check", type=int, default=1000, metavar="N",
                   help="compare the written file with the controller agents.evaluate runs, "
                        "along N steps of evaluation episodes (0: no check) (default: 1000)")
    p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                   help="import MODULE first (one that registers the run's custom actor or "
                        "method); may be repeated")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-export``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        run_dir, _ = resolve_run(args.run_dir)
        check_export_args(run_dir, args.out, args.format, args.check)
        result = export_run(run_dir, args.out, args.format, check=args.check,
                            imports=tuple(args.imports))
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    meta = result.meta
    methods = ", ".join(m["name"] for m in meta["methods"]) or "none"
    state = (f", state ({meta['state_dim']},) -> next_state ({meta['state_dim']},)"
             if meta["state_dim"] else "")
    print(f"wrote {args.out} ({args.format}): {meta['network']} on {meta['env']} (methods: "
          f"{methods}), obs ({meta['obs_dim']},) -> action ({meta['act_dim']},) in env "
          f"units{state}")
    if result.max_error is not None:
        print(f"max |exported - Python controller| over {result.checked} steps of evaluation "
              f"episodes: {result.max_error:.3g} (tolerance {result.tolerance:.3g}: "
              f"{FLOAT32_FACTOR:g} x the Python policy's own float32 error "
              f"{result.float32_error:.2g}, at least {RELATIVE_TOLERANCE:g} of the action "
              f"half-range)")
        if not result.matches:
            print(f"{parser.prog}: error: the exported model differs from the Python "
                  f"controller", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
