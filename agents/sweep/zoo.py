"""A sweep's finished points as model-zoo entries (``python -m agents.sweep SPEC --zoo DIR``).

Each finished point becomes the entry ``<sweep>__<point>`` of the zoo directory
(:mod:`agents.runs.zoo`): its policy, its configuration and the numbers the sweep's own
evaluation gave (``sweep_eval.json``, under the spec's ``[eval]`` protocol), so the entry
records what the sweep's report is computed from and ``python -m agents.zoo check`` can
evaluate it again.
"""

from __future__ import annotations

import re
from pathlib import Path

from agents.runs.checkpoint import read_json
from agents.runs.zoo import ZooEntry, add_entry
from agents.sweep.spec import Sweep, eval_protocol
from agents.sweep.state import EVAL_FILE, point_state

__all__ = ["entry_name", "write_zoo"]


def entry_name(sweep: Sweep, point_name: str) -> str:
    """The zoo entry of a point: ``<sweep name>__<point name>`` (one plain name)."""
    return re.sub(r"[^\w.-]+", "-", f"{sweep.name}__{point_name}")


def write_zoo(sweep: Sweep, sweep_dir: str | Path, zoo: str | Path) -> list[ZooEntry]:
    """Write every finished point of ``sweep`` in ``sweep_dir`` into the zoo directory
    ``zoo`` (an entry of an earlier call is replaced: a re-evaluated point updates it);
    points not finished are left out. Returns the entries written."""
    sweep_dir = Path(sweep_dir)
    written = []
    for point in sweep.points:
        run_dir = sweep_dir / point.name
        if point_state(run_dir, point.eval) != "done":
            continue
        evaluation = read_json(run_dir / EVAL_FILE, f"point {point.name}")
        written.append(add_entry(
            run_dir, entry_name(sweep, point.name), zoo=zoo,
            protocol=eval_protocol(point.eval), evaluation=evaluation,
            source=f"sweep {sweep.name}, point {point.name} (seed {point.seed})",
            overwrite=True))
    return written
