"""What a training run logs: ``progress.csv``, ``eval.csv`` and TensorBoard scalars, resumable,
and optionally the same scalars and the run's config to Weights & Biases (``--track wandb``).

``progress.csv`` has one row per finished training episode (:data:`CSV_COLUMNS`; an empty cell
means "not applicable", e.g. ``k_*`` for an MLP actor), ``eval.csv`` one row per periodic
evaluation (:data:`EVAL_COLUMNS`). Both use ``\\n`` line endings. On resume, rows logged after
the checkpoint the run continues from are dropped, and so is a torn last row (a run killed
while writing it), so that the files read as if the run had never stopped.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.runs.checkpoint import atomic_write

PROGRESS_NAME = "progress.csv"
EVAL_CSV_NAME = "eval.csv"
TB_DIR = "tb"

#: progress.csv columns (empty cell = not applicable, e.g. k_* for an MLP actor; p_hat to
#: constraint_weight are SPIL's chance-constraint scalars, agents.algorithms.spil).
#: ``return`` is the env's own return; ``penalty`` the reward penalty subtracted in the
#: episode (``--method action-penalty``: the agent learned from ``return - penalty``).
CSV_COLUMNS = ("step", "episode", "return", "penalty", "length", "terminated", "fluctuation",
               "sm",
               "critic_loss", "actor_loss", "k_mean", "k_std", "k_min", "k_max",
               "p_hat", "multiplier", "multiplier_integral", "reward_weight",
               "constraint_weight", "steps_per_s", "time_s")

#: eval.csv columns: one periodic deterministic evaluation per row.
EVAL_COLUMNS = ("step", "return_mean", "return_std", "fluctuation_mean", "fluctuation_std",
                "episodes", "best")

#: ``--track``: where else the scalars go (None: TensorBoard and the CSV files only).
TRACKERS = ("wandb",)
#: The wandb project of a run that names none (WANDB_PROJECT overrides it).
WANDB_PROJECT = "smoothgym"
WANDB_DIR = "wandb"


def check_track(track: str | None) -> None:
    """ValueError unless ``--track`` names a tracker whose package is installed."""
    if track is None:
        return
    if track not in TRACKERS:
        raise ValueError(f"--track must be one of {', '.join(TRACKERS)}, got {track!r}")
    if importlib.util.find_spec(track) is None:
        raise ValueError(f"--track {track} needs {track}: pip install \"smoothgym[{track}]\"")


class WandbTracker:
    """A Weights & Biases run of a training run: its config, then the scalars TensorBoard gets.

    Its files are in ``RUN_DIR/wandb/``; the project is ``WANDB_PROJECT`` (default
    ``smoothgym``), the name the run directory's, and ``WANDB_MODE=offline`` keeps it on disk
    (``wandb sync`` uploads it later). A resumed run continues the same wandb run (``run_id``,
    kept in the checkpoint); scalars logged after the last checkpoint of an interrupted run are
    not rewritten (wandb keeps what it received).
    """

    def __init__(self, run_dir: Path, config: Mapping[str, Any], run_id: str) -> None:
        import wandb

        (run_dir / WANDB_DIR).mkdir(exist_ok=True)
        self.run = wandb.init(project=os.environ.get("WANDB_PROJECT", WANDB_PROJECT),
                              name=run_dir.name, id=run_id, resume="allow", dir=str(run_dir),
                              config=dict(config))

    def log(self, step: int, values: Mapping[str, float]) -> None:
        self.run.log(dict(values), step=int(step))

    def close(self) -> None:
        self.run.finish()


class CsvLog:
    """An append-only CSV file with a fixed header; ``resume_step`` truncates it on resume."""

    def __init__(self, path: Path, columns: Sequence[str], resume_step: int | None) -> None:
        self.path, self.columns = path, tuple(columns)
        if resume_step is None or not path.exists():
            kept = ",".join(self.columns) + "\n"
        else:
            kept = rows_until(path, resume_step, self.columns)
        atomic_write(path, lambda f: f.write(kept.encode()))
        self._file = path.open("a", newline="", buffering=1)
        self._csv = csv.DictWriter(self._file, fieldnames=self.columns, extrasaction="ignore",
                                   lineterminator="\n")

    def write(self, row: Mapping[str, Any]) -> None:
        self._csv.writerow({k: _cell(v) for k, v in row.items()})

    def close(self) -> None:
        self._file.close()


class RunLogger:
    """progress.csv (one row per episode), eval.csv and TensorBoard scalars, resumable; with
    ``track="wandb"`` the same scalars and ``config`` to a :class:`WandbTracker` too."""

    def __init__(self, run_dir: Path, *, tensorboard: bool, resume_step: int | None,
                 track: str | None = None, config: Mapping[str, Any] | None = None,
                 track_id: str = "") -> None:
        self.progress = CsvLog(run_dir / PROGRESS_NAME, CSV_COLUMNS, resume_step)
        self.path = self.progress.path
        self._eval_path, self._resume_step = run_dir / EVAL_CSV_NAME, resume_step
        self._eval: CsvLog | None = None
        if resume_step is not None and self._eval_path.exists():  # truncate it now, too
            self._eval = CsvLog(self._eval_path, EVAL_COLUMNS, resume_step)
        self.tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # pragma: no cover - tensorboard is an optional dependency
                print("tensorboard is not installed: no TensorBoard logs", file=sys.stderr)
            else:
                purge = None if resume_step is None else resume_step + 1
                self.tb = SummaryWriter(str(run_dir / TB_DIR), purge_step=purge)
        check_track(track)
        self.tracker = None if track is None else WandbTracker(run_dir, config or {}, track_id)

    def _scalars(self, step: int, values: Mapping[str, float]) -> None:
        """``values`` (tag -> number) at ``step``, to TensorBoard and the tracker."""
        if self.tb is not None:
            for tag, value in values.items():
                self.tb.add_scalar(tag, value, step)
        if self.tracker is not None and values:
            self.tracker.log(step, values)

    def episode(self, row: Mapping[str, Any]) -> None:
        self.progress.write(row)
        self._scalars(int(row["step"]), {f"episode/{key}": row[key] for key in
                                         ("return", "penalty", "length", "fluctuation", "sm")
                                         if key in row})

    def scalars(self, step: int, values: Mapping[str, float]) -> None:
        def group(key: str) -> str:
            return "lipsnet" if key.startswith("k_") else (
                "perf" if key == "steps_per_s" else "train")

        self._scalars(step, {f"{group(key)}/{key}": value for key, value in values.items()})

    def evaluation(self, step: int, scores: Mapping[str, float], *, best: bool) -> None:
        """One periodic evaluation: a row of eval.csv and ``eval/*`` TensorBoard scalars."""
        if self._eval is None:  # created on first use: runs without --eval-every have none
            self._eval = CsvLog(self._eval_path, EVAL_COLUMNS, self._resume_step)
        self._eval.write({"step": step, **scores, "best": int(best)})
        self._scalars(step, {f"eval/{key.removesuffix('_mean')}": scores[key]
                             for key in ("return_mean", "fluctuation_mean") if key in scores})

    def close(self) -> None:
        self.progress.close()
        if self._eval is not None:
            self._eval.close()
        if self.tb is not None:
            self.tb.close()
        if self.tracker is not None:
            self.tracker.close()


def _cell(value: Any) -> Any:
    if isinstance(value, float):
        return f"{value:.6g}"
    return value


def rows_until(path: Path, step: int, columns: Sequence[str]) -> str:
    """The header and the complete rows of ``path`` with ``step <= step``, ``\\n``-terminated.

    A row is dropped when it is torn: the file's last line without its line ending, a row
    with a different number of cells than the header, or a non-integer step.
    """
    text = path.read_text(errors="replace")
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith(("\n", "\r")):
        lines = lines[:-1]  # the write of the last row was cut off
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    if not lines:
        return out.getvalue()
    reader = csv.reader(line.rstrip("\r\n") for line in lines)
    header = next(reader)
    for cells in reader:
        if len(cells) != len(header):
            continue
        row = dict(zip(header, cells, strict=True))
        try:
            if int(row["step"]) > step:
                continue
        except (KeyError, ValueError):
            continue
        if all(row.get(c, "") == "" for c in columns if c != "step"):
            continue  # only a step: a torn row padded with empty cells
        writer.writerow([row.get(c, "") for c in columns])
    return out.getvalue()


def check_logs(run_dir: Path, step: int, episodes: int, logger_state: dict[str, Any]) -> None:
    """ValueError unless ``progress.csv`` and ``eval.csv`` hold every row up to the checkpoint's
    ``step`` (one per finished episode, ``episodes``; one per periodic evaluation, as
    ``logger_state`` counts them), so that resume continues them exactly instead of silently
    restarting a deleted or damaged log. A checkpoint written before the evaluation clock was
    recorded gets it (into ``logger_state``) from ``eval.csv``."""
    kept = {}
    for name, columns in ((PROGRESS_NAME, CSV_COLUMNS), (EVAL_CSV_NAME, EVAL_COLUMNS)):
        path = run_dir / name
        text = rows_until(path, step, columns) if path.is_file() else ""
        kept[name] = [line.split(",", 1)[0] for line in text.splitlines()[1:]]
    wanted = {PROGRESS_NAME: episodes}
    if "evaluations" in logger_state:
        wanted[EVAL_CSV_NAME] = int(logger_state["evaluations"])
    else:  # an earlier version's checkpoint: the clock from the evaluations logged
        logger_state["evaluations"] = len(kept[EVAL_CSV_NAME])
        logger_state["last_eval"] = int(kept[EVAL_CSV_NAME][-1]) if kept[EVAL_CSV_NAME] else 0
    for name, n in wanted.items():
        if len(kept[name]) != n:
            raise ValueError(
                f"--resume {run_dir}: {name} holds {len(kept[name])} complete rows up to the "
                f"checkpoint's step {step}, the checkpoint {n} (the file was deleted, "
                f"replaced or damaged): restore it, or start the run again with --overwrite; "
                f"resuming would lose its rows silently")
