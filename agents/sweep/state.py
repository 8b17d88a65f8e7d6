"""The files of a sweep directory and what they say about each point.

``SWEEP_DIR/sweep.json`` lists the points; each point's directory holds agents.train's files
and ``point.json`` (the point), ``status.json`` (``running`` / ``trained`` / ``interrupted`` /
``failed`` / ``done``, attempts, timings), ``sweep_eval.json`` (the evaluation, with its
protocol), ``sweep.log`` (what the run printed) and ``error.txt`` (a failure's traceback).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agents.runs.checkpoint import CHECKPOINT_NAME, atomic_json_save

SWEEP_FILE = "sweep.json"
POINT_FILE = "point.json"
STATUS_FILE = "status.json"
EVAL_FILE = "sweep_eval.json"
ERROR_FILE = "error.txt"
LOG_FILE = "sweep.log"
LOCK_FILE = ".sweep.lock"
POINT_LOCK = ".point.lock"  # held by the one process that trains the point

__all__ = ["EVAL_FILE", "POINT_FILE", "STATUS_FILE", "SWEEP_FILE", "evaluation_matches",
           "last_step", "point_state", "read_status", "set_status"]


def read_status(run_dir: Path) -> dict[str, Any]:
    """The point's ``status.json`` ({} when there is none or it is unreadable)."""
    try:
        data = json.loads((run_dir / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def set_status(run_dir: Path, state: str, **extra: Any) -> dict[str, Any]:
    """Update ``status.json`` (atomically) with ``state`` and ``extra``."""
    status = {**read_status(run_dir), "state": state, "time": time.time(), **extra}
    atomic_json_save(status, run_dir / STATUS_FILE)
    return status


def evaluation_matches(run_dir: Path, protocol: Mapping[str, Any]) -> bool:
    """Whether ``sweep_eval.json`` exists and was made with this evaluation protocol."""
    try:
        data = json.loads((run_dir / EVAL_FILE).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("protocol") == dict(protocol)


def point_state(run_dir: Path, protocol: Mapping[str, Any]) -> str:
    """What a rerun does with a point: done, failed, evaluate, resume or new."""
    status = read_status(run_dir)
    state = status.get("state")
    if state == "done" and evaluation_matches(run_dir, protocol):
        return "done"
    if state == "failed":
        return "failed"
    if state in ("done", "trained"):
        return "evaluate"
    return "resume" if (run_dir / CHECKPOINT_NAME).is_file() else "new"


def last_step(run_dir: Path) -> int:
    """The step of the last row of ``progress.csv`` (0 without one)."""
    path = run_dir / "progress.csv"
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 4096))
            lines = f.read().decode(errors="replace").strip().splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        head = line.split(",", 1)[0]
        if head.isdigit():
            return int(head)
    return 0
