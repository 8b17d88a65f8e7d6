"""Command line: ``python -m agents.sweep SPEC.toml [--workers N] [--backend ray]``.

    python -m agents.sweep benchmarks/sweeps/actors_double_integrator.toml --workers 2
    python -m agents.sweep SPEC.toml --dry-run                # the grid and its size
    python -m agents.sweep SPEC.toml --dry-run --estimate     # and its training time
    python -m agents.sweep SPEC.toml --backend ray --address auto
    python -m agents.report runs/sweeps/actors_double_integrator

See docs/sweeps.md and :mod:`agents.sweep.spec` for the spec.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from agents.runs.files import check_output_dir, inside
from agents.runs.options import command_line
from agents.sweep.driver import plan, run_sweep
from agents.sweep.groups import population_groups
from agents.sweep.spec import Point, SpecError, Sweep, load_spec, point_options
from agents.sweep.state import ERROR_FILE, read_status
from agents.sweep.zoo import write_zoo

__all__ = ["build_parser", "format_plan", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.sweep",
        description="Run a grid of training runs (seeds x methods x envs x noise) from a TOML "
                    "spec, resumably, then evaluate each run; see docs/sweeps.md.")
    p.add_argument("spec", type=Path, help="the sweep spec (TOML)")
    p.add_argument("--out", type=Path, default=None,
                   help="sweep directory (runs/sweeps/<spec name>)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine; ray: Ray tasks (local)")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel points (local) or CPUs of a started Ray runtime "
                        "(default: the CPU count)")
    p.add_argument("--address", default=None,
                   help="Ray: connect to this cluster (e.g. auto) instead of starting one")
    p.add_argument("--cpus-per-task", type=float, default=None,
                   help="CPUs per point (spec [resources] cpus, else 1)")
    p.add_argument("--gpus-per-task", type=float, default=None,
                   help="Ray: GPUs per point (spec [resources] gpus, else 0)")
    p.add_argument("--population-size", type=int, default=None,
                   help="train the points of one configuration that differ only in seed (and "
                        "learning rates, noise levels) as populations of up to N in one "
                        "process (spec population_size, else 1: every point alone)")
    p.add_argument("--retry-failed", action="store_true", help="rerun failed points too")
    p.add_argument("--dry-run", action="store_true", help="print the grid, run nothing")
    p.add_argument("--estimate", action="store_true",
                   help="with --dry-run: time a short copy of each kind of task (seconds "
                        "each) and print the estimated training time (agents.sweep.estimate)")
    p.add_argument("--zoo", type=Path, default=None, metavar="DIR",
                   help="write every finished point into the model-zoo directory DIR (its "
                        "policy, config and evaluation: python -m agents.zoo list --zoo DIR)")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar")
    return p


def format_plan(sweep: Sweep, sweep_dir: Path, rows: list[tuple[Point, str]],
                population_size: int = 1) -> str:
    """The ``--dry-run`` listing: the grid, its size, what a run would do with each point
    (and, with populations, which points train together: ``pop 3`` is the population whose
    first point is point 3)."""
    sizes = " x ".join(f"{len(v)} {k}" for k, v in sweep.axes.items())
    counts = {s: sum(1 for _, t in rows if t == s) for s in
              ("new", "resume", "evaluate", "retry", "failed", "done")}
    lines = [f"sweep {sweep.name}: {len(rows)} points ({sizes}) in {sweep_dir}",
             "  " + ", ".join(f"{n} {s}" for s, n in counts.items() if n)]
    lines += [f"  {note}" for note in sweep.merged]
    pop: dict[int, str] = {}
    if population_size > 1:
        training = [(p, s) for p, s in rows if s in ("new", "resume")]
        groups = population_groups(training, population_size)
        pop = {p.index: f"pop {g[0].index}" for g in groups if len(g) > 1 for p in g}
        lines.append(f"  populations of up to {population_size}: {len(training)} points to "
                     f"train as {len(groups)} tasks "
                     f"({sum(len(g) > 1 for g in groups)} of them populations)")
    width = max(len(p.name) for p, _ in rows)
    for p, state in rows:
        lines.append(f"  {p.index:>4}  {state:<8}  {p.name:<{width}}  "
                     f"{p.total_steps} steps  {pop.get(p.index, '')}".rstrip())
    lines.append("each point trains like  python -m agents.train " +
                 command_line(point_options(rows[0][0].options)) + " ...")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-sweep``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        sweep = load_spec(args.spec)
        sweep_dir = args.out or Path("runs") / "sweeps" / re.sub(r"[^\w.-]+", "-", sweep.name)
        if args.out is None:  # the spec's name stays one directory under runs/sweeps
            try:
                inside(sweep_dir.parent, sweep_dir.name, "name")
            except ValueError as exc:
                raise SpecError(str(exc)) from None
        if args.population_size is not None and args.population_size < 1:
            raise SpecError(f"--population-size must be >= 1, got {args.population_size}")
        if args.workers is not None and args.workers < 1:
            raise SpecError(f"--workers must be >= 1, got {args.workers}")
        for name in ("cpus_per_task", "gpus_per_task"):
            value = getattr(args, name)
            if value is not None and (not math.isfinite(value) or value < 0):
                raise SpecError(f"--{name.replace('_', '-')} must be >= 0, got {value}")
        if args.backend == "ray" and not args.dry_run:
            try:
                import ray  # noqa: F401
            except ImportError:
                raise SpecError("--backend ray needs Ray: pip install 'smoothgym[ray]'") \
                    from None
        if args.zoo is not None:
            try:
                check_output_dir(args.zoo, "--zoo")
            except ValueError as exc:
                raise SpecError(str(exc)) from None
        if args.estimate and not args.dry_run:
            raise SpecError("--estimate goes with --dry-run")
        if args.dry_run:
            size = args.population_size or sweep.population_size
            rows = plan(sweep, sweep_dir, retry_failed=args.retry_failed)
            print(format_plan(sweep, sweep_dir, rows, size))
            if args.estimate:
                from agents.sweep.estimate import estimate

                workers = args.workers or os.cpu_count() or 1
                print("  " + estimate(rows, sweep_dir, size, workers).line())
            return 0
        t0 = time.perf_counter()
        outcome = run_sweep(sweep, sweep_dir, backend=args.backend, workers=args.workers,
                            address=args.address, retry_failed=args.retry_failed,
                            progress=args.progress, cpus=args.cpus_per_task,
                            gpus=args.gpus_per_task, population_size=args.population_size)
    except SpecError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    minutes = (time.perf_counter() - t0) / 60
    print(f"sweep {sweep.name} in {sweep_dir}: {len(outcome.done)} finished now, "
          f"{len(outcome.skipped)} already finished, {len(outcome.interrupted)} interrupted, "
          f"{len(outcome.failed) + len(outcome.not_retried)} failed ({minutes:.1f} min)")
    for name, error in outcome.failed.items():
        print(f"  failed: {name}: {error}  ({sweep_dir / name / ERROR_FILE})")
    for name in outcome.not_retried:
        error = read_status(sweep_dir / name).get("error")
        print(f"  failed earlier (not retried; --retry-failed reruns it): {name}: {error}")
    if args.zoo is not None:
        entries = write_zoo(sweep, sweep_dir, args.zoo)
        print(f"{len(entries)} finished point(s) in the zoo {args.zoo}: python -m agents.zoo "
              f"list --zoo {args.zoo}")
    if outcome.interrupted:
        print(f"  interrupted: rerun the same command to resume {len(outcome.interrupted)} "
              f"point(s)")
        return 130
    if outcome.failed or outcome.not_retried:
        return 1
    print(f"report:  python -m agents.report {sweep_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
