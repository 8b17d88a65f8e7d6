"""The files of a sweep directory and what they say about each point.

``SWEEP_DIR/sweep.json`` lists the points; each point's directory holds agents.train's files
and ``point.json`` (the point), ``status.json`` (``running`` / ``trained`` / ``interrupted`` /
``failed`` / ``done``, attempts, timings), ``sweep_eval.json`` (the evaluation, with its
protocol), ``sweep.log`` (what the run printed) and ``error.txt`` (a failure's traceback).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agents.runs.checkpoint import CHECKPOINT_NAME, atomic_json_save
from agents.runs.files import check_name, inside

SWEEP_FILE = "sweep.json"
POINT_FILE = "point.json"
STATUS_FILE = "status.json"
EVAL_FILE = "sweep_eval.json"
ERROR_FILE = "error.txt"
LOG_FILE = "sweep.log"
LOCK_FILE = ".sweep.lock"
POINT_LOCK = ".point.lock"  # held by the one process that trains the point

__all__ = ["EVAL_FILE", "POINT_FILE", "RESULT_FILES", "STATUS_FILE", "SWEEP_FILE",
           "copy_results", "evaluation_matches", "json_object", "last_step", "point_results",
           "point_state", "read_status", "read_sweep", "set_status"]

#: the small files of a finished point that its numbers and evaluation curves are made of
RESULT_FILES = (STATUS_FILE, EVAL_FILE, POINT_FILE, "config.json", "eval.csv")


def read_status(run_dir: Path) -> dict[str, Any]:
    """The point's ``status.json`` ({} when there is none or it is unreadable)."""
    try:
        data = json.loads((run_dir / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def set_status(run_dir: Path, state: str, *, replace: bool = False,
               **extra: Any) -> dict[str, Any]:
    """Update ``status.json`` (atomically) with ``state`` and ``extra``; ``replace``: start a
    fresh record instead (an attempt's first write, so that no key of the last attempt, such
    as its exit code, stays beside this one's state)."""
    status = {**({} if replace else read_status(run_dir)), "state": state, "time": time.time(),
              **extra}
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


# -- which results count ------------------------------------------------------------------


#: What every point of a sweep.json has, and its type.
POINT_KEYS = (("name", str), ("env", str), ("label", str), ("seed", int), ("eval", dict))


def json_object(path: Path) -> dict[str, Any] | str:
    """The JSON object in ``path``, or why there is none (one line naming the file)."""
    try:
        data = json.loads(path.read_text(), parse_constant=_no_constant)
    except OSError as exc:
        return f"{path}: cannot be read ({exc.strerror or exc})"
    except (UnicodeDecodeError, ValueError) as exc:
        return f"{path}: not valid JSON ({exc})"
    return data if isinstance(data, dict) else f"{path}: not a JSON object"


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number")


def expected_noise_labels(point: dict[str, Any]) -> list[str] | None:
    """The result labels a point's protocol gives (``"0"``, ``"train (0.1)"``...), or None if
    they cannot be worked out here (then only their number is checked)."""
    from agents.runs.evaluate import EvalProtocol

    try:
        return [c[0] for c in EvalProtocol.from_mapping(point["eval"]).cells(_options(point))]
    except (ValueError, TypeError, AttributeError):
        return None


def _options(point: Mapping[str, Any]) -> dict[str, Any]:
    options = point.get("options")
    return options if isinstance(options, dict) else {}


def point_results(run_dir: Path, point: dict[str, Any]) -> dict[str, Any] | str:
    """The point's ``sweep_eval.json`` if it counts, else why it does not.

    It counts when ``status.json`` says ``done``, and ``sweep_eval.json`` names this point,
    has its config hash (when the sweep records one), was made with the sweep's protocol
    from a finished run, and holds a finite return and fluctuation for every noise level of
    the protocol and nothing else.
    """
    name = point["name"]
    status_path, eval_path = run_dir / STATUS_FILE, run_dir / EVAL_FILE
    status = json_object(status_path) if status_path.exists() else {}
    if isinstance(status, str):
        return f"malformed: {status}"
    state = status.get("state", "not run")
    if state != "done":
        error = status.get("error")
        return f"{state}: {error}" if error else str(state)
    result = json_object(eval_path)
    if isinstance(result, str):
        return f"malformed: {result}"
    if result.get("point", name) != name:
        return f"mismatch: {eval_path} holds the results of point {result.get('point')!r}"
    want = point.get("config_hash")
    if want is not None and result.get("config_hash") != want:
        return (f"mismatch: {eval_path} holds results of config hash "
                f"{result.get('config_hash')!r}, the point's is {want!r}")
    if result.get("protocol") != point["eval"]:
        return "mismatch: evaluated with another protocol (rerun the sweep)"
    step = result.get("step")
    total = _options(point).get("total_steps", result.get("total_steps"))
    if result.get("finished") is False or (
            isinstance(step, int) and isinstance(total, int) and step < total):
        return f"unfinished: {eval_path} scores the policy of step {step} of {total}"
    results = result.get("results")
    if not isinstance(results, dict) or not results:
        return f"malformed: {eval_path} has no results"
    labels = expected_noise_labels(point)
    extra = point["eval"].get("extra_env_kwargs")
    levels = len(point["eval"].get("obs_noise", ["train"])) * (
        1 + (len(extra) if isinstance(extra, dict) else 0))
    if (labels is not None and sorted(results) != sorted(labels)) or len(results) != levels:
        return (f"malformed: {eval_path} has noise levels {sorted(results)}, the protocol "
                f"{labels if labels is not None else levels}")
    episodes = result.get("episodes")
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        return f"malformed: {eval_path} does not say how many episodes it scored"
    for noise, r in results.items():
        if not isinstance(r, dict):
            return f"malformed: {eval_path} results[{noise!r}] is not a table"
        for metric in ("return", "fluctuation"):
            value = r.get(f"{metric}_mean")
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                return (f"malformed: {eval_path} results[{noise!r}] has no finite "
                        f"{metric}_mean ({value!r})")
    return result


def read_sweep(sweep_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """``SWEEP_DIR/sweep.json``, checked: ValueError (one line naming the file) if there is
    none, it cannot be read, or a point is not a table with :data:`POINT_KEYS` whose name is a
    plain name of a directory inside ``sweep_dir``."""
    sweep_dir = Path(sweep_dir)
    path = sweep_dir / SWEEP_FILE
    if not path.is_file():
        raise ValueError(f"{sweep_dir} holds no sweep ({SWEEP_FILE} missing); run "
                         f"python -m agents.sweep SPEC --out {sweep_dir} first")
    sweep = json_object(path)
    if isinstance(sweep, str):
        raise ValueError(sweep)
    points = sweep.get("points")
    if not isinstance(points, list) or not points:
        raise ValueError(f"{path}: no list of points (not a sweep.json written by agents.sweep)")
    for i, p in enumerate(points):
        if not isinstance(p, dict) or not all(isinstance(p.get(k), t) for k, t in POINT_KEYS):
            raise ValueError(f"{path}: point {i} is not a table with "
                             f"{', '.join(k for k, _ in POINT_KEYS)}")
        check_name(p["name"], f"{path}: point {i} name")
        inside(sweep_dir, p["name"], f"{path}: point {i} name")
    return sweep


def copy_results(sweep_dir: str | os.PathLike[str], dest: str | os.PathLike[str]) -> list[str]:
    """Copy what a sweep's numbers are made of into ``dest``, laid out as a sweep directory:
    ``sweep.json`` and, for each point that counts (:func:`point_results`), its
    :data:`RESULT_FILES` (a few KiB: no weights, no checkpoints). ``agents.report`` and the
    paper scripts read ``dest`` as they read the sweep, so the tables can be rebuilt from a
    clone of a repository that commits ``dest``. Returns the names of the points copied.

    A point copied earlier is replaced; a point that no longer counts is left as it is.
    """
    sweep_dir, dest = Path(sweep_dir), Path(dest)
    sweep = read_sweep(sweep_dir)
    if dest.resolve() == sweep_dir.resolve():
        raise ValueError(f"dest must differ from the sweep directory {sweep_dir}")
    dest.mkdir(parents=True, exist_ok=True)
    copied = []
    for point in sweep["points"]:
        run_dir = sweep_dir / point["name"]
        if isinstance(point_results(run_dir, point), str):
            continue
        out = dest / point["name"]
        out.mkdir(exist_ok=True)
        for name in RESULT_FILES:
            if (run_dir / name).is_file():
                shutil.copyfile(run_dir / name, out / name)
        copied.append(point["name"])
    shutil.copyfile(sweep_dir / SWEEP_FILE, dest / SWEEP_FILE)
    return copied
