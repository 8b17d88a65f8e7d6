"""The sweep driver: runs every point of a sweep that is not finished, on a backend, with one
progress bar over all points' env steps; with a population size above 1, the points that may
train together go to a worker as one population (:mod:`agents.sweep.groups`).

Rerunning the same sweep skips finished points, resumes interrupted ones from their last
checkpoint, re-evaluates finished points whose evaluation protocol changed, and reruns failed
points only with ``retry_failed``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.runs.checkpoint import atomic_json_save
from agents.sweep.backends import LocalBackend, RayBackend
from agents.sweep.groups import population_groups
from agents.sweep.point import group_task, task_of
from agents.sweep.spec import Point, SpecError, Sweep
from agents.sweep.state import (
    ERROR_FILE,
    LOCK_FILE,
    SWEEP_FILE,
    last_step,
    point_state,
    read_status,
    set_status,
)

__all__ = ["Outcome", "plan", "run_sweep"]


@dataclass
class Outcome:
    """What a sweep run did, per point name."""

    skipped: list[str] = field(default_factory=list)
    done: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    interrupted: list[str] = field(default_factory=list)
    not_retried: list[str] = field(default_factory=list)


@contextlib.contextmanager
def _lock(sweep_dir: Path) -> Iterator[None]:
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    with (sweep_dir / LOCK_FILE).open("w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise SpecError(f"another sweep is running in {sweep_dir}") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class _Stop:
    """Counts SIGINT / SIGTERM received by the driver."""

    def __init__(self) -> None:
        self.count = 0
        self.signum: int | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        self.count += 1
        self.signum = signum


def plan(sweep: Sweep, sweep_dir: Path, *, retry_failed: bool) -> list[tuple[Point, str]]:
    """Each point with what this run does: done (skip), failed (skip), evaluate, resume, new."""
    out = []
    for p in sweep.points:
        state = point_state(sweep_dir / p.name, p.eval)
        if state == "failed" and retry_failed:
            state = "retry"
        out.append((p, state))
    return out


def run_sweep(sweep: Sweep, sweep_dir: str | os.PathLike[str], *, backend: str = "local",
              workers: int | None = None, address: str | None = None,
              retry_failed: bool = False, progress: bool = True, poll: float = 0.5,
              cpus: float | None = None, gpus: float | None = None,
              population_size: int | None = None,
              echo: Callable[[str], None] | None = None) -> Outcome:
    """Run every point of ``sweep`` that is not finished, in ``sweep_dir``
    (``population_size``: the spec's ``population_size`` unless given)."""
    from tqdm.auto import tqdm

    sweep_dir = Path(sweep_dir)
    sweep_dir.mkdir(parents=True, exist_ok=True)
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise SpecError(f"--workers must be >= 1, got {workers}")
    size = sweep.population_size if population_size is None else population_size
    if size < 1:
        raise SpecError(f"--population-size must be >= 1, got {size}")
    resources = {"cpus": sweep.resources["cpus"] if cpus is None else cpus,
                 "gpus": sweep.resources["gpus"] if gpus is None else gpus}
    outcome = Outcome()
    with _lock(sweep_dir):
        atomic_json_save(sweep.to_dict(), sweep_dir / SWEEP_FILE)
        if sweep.spec_text:
            (sweep_dir / "spec.toml").write_text(sweep.spec_text)
        todo: list[tuple[Point, str]] = []
        for p, state in plan(sweep, sweep_dir, retry_failed=retry_failed):
            if state == "done":
                outcome.skipped.append(p.name)
            elif state == "failed":
                outcome.not_retried.append(p.name)
            else:
                if state == "retry":
                    state = "resume" if (sweep_dir / p.name / "checkpoint.pt").is_file() \
                        else "new"
                todo.append((p, state))
        if not todo:
            return outcome
        points = {p.index: p for p in sweep.points}
        # a task is a point or a population of points, named by its first point's index
        groups = {g[0].index: [p.index for p in g] for g in population_groups(todo, size)}
        tasks = {i: task_of(points[i], sweep_dir, resources) if len(members) == 1 else
                 group_task([points[j] for j in members], sweep_dir, resources)
                 for i, members in groups.items()}
        os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = \
            str(max(1, int(resources["cpus"])))
        if backend == "local":
            pool: Any = LocalBackend(min(workers, len(tasks)))
        elif backend == "ray":
            pool = RayBackend(address, workers, resources["cpus"], resources["gpus"])
        else:
            raise SpecError(f"unknown backend {backend!r}; use local or ray")
        totals = {i: p.total_steps for i, p in points.items()}
        in_tasks = [j for members in groups.values() for j in members]
        done_steps = sum(totals[i] for i in totals if i not in in_tasks)
        seen = {i: 0 for i in in_tasks}
        bar = tqdm(total=sum(totals.values()), initial=done_steps, unit="step",
                   disable=not progress, dynamic_ncols=True, desc=sweep.name, smoothing=0.05)
        write = echo or (lambda s: tqdm.write(s, file=sys.stderr))
        queue = list(tasks)
        running: set[int] = set()  # tasks
        stop = _Stop()
        old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)} \
            if _main_thread() else {}
        interrupted_sent = False
        shown = ""
        try:
            while queue or running:
                if stop.count and not interrupted_sent:
                    write("stopping: running points checkpoint and stop; rerun to resume")
                    outcome.interrupted += [points[j].name for i in queue for j in groups[i]]
                    queue.clear()
                    # Ctrl-C reached the local workers too (one process group); a SIGTERM
                    # to the driver alone, or any signal with Ray, is passed on.
                    if backend == "ray" or stop.signum != signal.SIGINT:
                        pool.interrupt()
                    interrupted_sent = True
                if stop.count > 1:
                    pool.close(force=True)
                    outcome.interrupted += [points[j].name for i in running for j in groups[i]]
                    running.clear()
                    break
                while queue and pool.free() > 0:
                    i = queue.pop(0)
                    pool.submit(i, tasks[i])
                    running.add(i)
                for i, results in pool.wait(poll):
                    running.discard(i)
                    if isinstance(results, dict):  # the backend's: the task's worker died
                        results = [results] * len(groups[i])
                    for j, result in zip(groups[i], results, strict=True):
                        _record(outcome, points[j].name, result, sweep_dir, write)
                        _advance(bar, seen, j, totals[j], sweep_dir / points[j].name,
                                 final=True)
                        if result.get("state") != "done":  # its steps leave the estimate
                            bar.total -= totals[j] - seen[j]
                for i in running:
                    for j in groups[i]:
                        _advance(bar, seen, j, totals[j], sweep_dir / points[j].name)
                active = sum(read_status(sweep_dir / points[j].name).get("state") == "running"
                             for i in running for j in groups[i])
                counts = (f"done {len(outcome.done) + len(outcome.skipped)}/{len(points)} "
                          f"running {active} failed "
                          f"{len(outcome.failed) + len(outcome.not_retried)}")
                if counts != shown:
                    bar.set_postfix_str(counts)
                    shown = counts
        finally:
            bar.close()
            for s, handler in old.items():
                signal.signal(s, handler)
            pool.close()
    return outcome


def _record(outcome: Outcome, name: str, result: dict[str, Any], sweep_dir: Path,
            write: Callable[[str], None]) -> None:
    """Count a point's result in ``outcome`` (a point whose worker died is marked failed)."""
    state = result.get("state")
    if state == "done":
        outcome.done.append(name)
    elif state == "interrupted":
        outcome.interrupted.append(name)
    elif state == "busy":  # an earlier driver's worker still trains it
        outcome.interrupted.append(name)
        write(f"busy: {name}: {result.get('error')}; rerun when it ends")
    else:
        error = result.get("error") or "unknown error"
        outcome.failed[name] = error
        run_dir = sweep_dir / name
        if read_status(run_dir).get("state") != "failed":  # died silently
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / ERROR_FILE).write_text(error + "\n")
            set_status(run_dir, "failed", error=error)
        write(f"failed: {name}: {error}")


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _advance(bar: Any, seen: dict[int, int], i: int, total: int, run_dir: Path,
             *, final: bool = False) -> None:
    step = total if final and read_status(run_dir).get("state") == "done" else \
        min(last_step(run_dir), total)
    if step > seen[i]:
        bar.update(step - seen[i])
        seen[i] = step


