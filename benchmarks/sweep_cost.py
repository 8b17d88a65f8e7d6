"""How a sweep's training really ran against ``--estimate``: wall rate over estimated rate.

    python benchmarks/sweep_cost.py docs/results/dmc_4_3/* [--steps 300]

``python -m agents.sweep SPEC --dry-run --estimate`` plans a grid from member env steps per CPU
second measured on a short copy of each kind of task (:mod:`agents.sweep.estimate`: one free
core, no evaluations, no checkpoints). This script checks that plan against grids that have
run. For every population (or single run) of the given sweep directories, finished points
only, it reads how the point's last training attempt went from its committed files (the
sweep's ``status.json``: ``train_s``, the wall seconds of that attempt, from ``resumed_from``
or step 0 to the point's ``total_steps``; ``point.json``: its options) and measures the
estimator's rate for the same task now (:func:`agents.sweep.estimate.measure_rate`, the same
configurations and population size). The table gives both rates in member env steps per second
(wall for the run, CPU for the estimate) and their ratio, the factor to apply to an estimate:
it holds the periodic evaluations, the checkpoints and whatever else the machine ran, so it
depends on the load the run met, which this script cannot know (the page that quotes it says).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

from agents.sweep.estimate import measure_rate
from agents.sweep.spec import run_config
from agents.sweep.state import POINT_FILE, STATUS_FILE, read_status


def populations(sweep_dir: Path) -> list[list[Path]]:
    """The finished tasks of a sweep directory: each a list of its point dirs (a population's
    members in their order, or one point trained alone), in name order of the first."""
    tasks: dict[str, list[Path]] = {}
    for status_file in sorted(sweep_dir.glob(f"*/{STATUS_FILE}")):
        status = read_status(status_file.parent)
        if status.get("state") != "done" or "train_s" not in status:
            continue
        members = status.get("population") or [status_file.parent.name]
        if all((sweep_dir / m / STATUS_FILE).is_file() for m in members):
            tasks.setdefault(members[0], [sweep_dir / m for m in members])
    return list(tasks.values())


def point(run_dir: Path) -> dict[str, Any]:
    """The point's ``point.json``: its name, label and options."""
    return json.loads((run_dir / POINT_FILE).read_text())


def wall_rate(members: list[Path]) -> tuple[float, float, int]:
    """Member env steps per wall second of a task's last attempt, its hours and its steps."""
    status = read_status(members[0])
    steps = int(point(members[0])["options"]["total_steps"]) - int(status.get("resumed_from", 0))
    return len(members) * steps / status["train_s"], status["train_s"] / 3600, steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep_dirs", nargs="+", type=Path,
                        help="sweep directories, or their committed copies (agents.report "
                             "--copy-results)")
    parser.add_argument("--steps", type=int, default=300,
                        help="env steps per member that the estimate times (its default)")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be at least 1, got {args.steps}")
    for d in args.sweep_dirs:
        if not d.is_dir():
            parser.error(f"sweep_dirs: {d} is not a directory")

    print("| sweep | task | members | steps timed | wall h | run: member steps / wall s "
          "| estimate: member steps / CPU s | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    ratios = []
    for sweep_dir in args.sweep_dirs:
        for members in populations(sweep_dir):
            points = [point(m) for m in members]
            run, hours, steps = wall_rate(members)
            planned = measure_rate([run_config(p["options"]) for p in points], args.steps)
            ratios.append(planned / run)
            print(f"| {sweep_dir.name} | {points[0]['label']} | {len(members)} | {steps} "
                  f"| {hours:.2f} | {run:.0f} | {planned:.0f} | {planned / run:.2f} |")
    if ratios:
        print(f"\nratio (estimated rate / run's rate) over {len(ratios)} tasks: median "
              f"{statistics.median(ratios):.2f}, range {min(ratios):.2f}-{max(ratios):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
