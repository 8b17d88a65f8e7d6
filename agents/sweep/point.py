"""One grid point, run in a worker process: train (or resume) it, then evaluate it; or a
group of points trained together as one population (:mod:`agents.sweep.groups`).

A point is trained with :func:`agents.runs.train_run` (or continued with
:func:`agents.runs.resume_run` from its checkpoint) and scored with
:func:`agents.runs.evaluate_run` under the sweep's protocol: the same functions the command
lines call, so a sweep point and ``python -m agents.train`` / ``agents.evaluate`` with the
same options give the same files. A group trains with
:func:`agents.runs.population.train_population` / ``resume_population`` and then evaluates
each member as a point is evaluated. A run with periodic evaluations (``eval_every``) has its
best one's actor in ``best/`` (from ``best_after`` on): it is scored under the same protocol
too, beside the final policy (``sweep_eval.json``'s ``best``).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
import traceback
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from agents.runs.checkpoint import POLICY_FORMAT, POLICY_NAME, atomic_json_save, load_file
from agents.runs.lifecycle import BEST_DIR, RUN_FILES, resume_run, train_run
from agents.runs.population import resumable_together, resume_population, train_population
from agents.sweep.spec import Point, eval_protocol, point_options, run_config
from agents.sweep.state import (
    ERROR_FILE,
    EVAL_FILE,
    LOG_FILE,
    POINT_FILE,
    POINT_LOCK,
    point_state,
    read_status,
    set_status,
)

__all__ = ["group_task", "run_group", "run_point", "run_task", "task_of"]


def task_of(point: Point, sweep_dir: Path, resources: Mapping[str, float]) -> dict[str, Any]:
    """Everything a worker needs for one point, as plain data (picklable, JSON-able)."""
    given = point_options(point.options)
    threads = int(given.get("threads", max(1, int(resources.get("cpus", 1)))))
    return {"dir": str(sweep_dir / point.name), "point": point.to_dict(), "threads": threads,
            "tensorboard": bool(given.get("tensorboard", False)), "track": given.get("track")}


def group_task(points: list[Point], sweep_dir: Path,
               resources: Mapping[str, float]) -> dict[str, Any]:
    """The task of points that train as one population (each member's :func:`task_of`)."""
    return {"members": [task_of(p, sweep_dir, resources) for p in points]}


def run_task(task: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Run a point's or a group's task (what a backend's worker calls): one result per point
    (see :func:`run_point`)."""
    return run_group(task) if "members" in task else [run_point(task)]


def _clear_run_files(run_dir: Path) -> None:
    """Remove a run's files that never reached a checkpoint (so that a new run may start)."""
    for name in (*RUN_FILES, EVAL_FILE, ERROR_FILE):
        path = run_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


@contextlib.contextmanager
def _redirected(path: Path) -> Iterator[None]:
    with path.open("a") as log, contextlib.redirect_stdout(log), \
            contextlib.redirect_stderr(log):
        yield


def _checkpoint_step(run_dir: Path) -> int | None:
    """The env step of the run's last checkpoint (from the small policy.pt written with it)."""
    try:
        return int(load_file(run_dir / POLICY_NAME, POLICY_FORMAT)["step"])
    except (ValueError, KeyError, TypeError):
        return None


def _stop_request(exc: BaseException) -> bool:
    """Whether ``exc`` stops a point from outside rather than failing it.

    Outside training (where ``agents.train`` checkpoints on SIGINT / SIGTERM itself) a stop
    arrives as a ``KeyboardInterrupt`` (Ctrl-C, ``ray.cancel``) or, in a Ray worker, as the
    ``SystemExit`` carrying ``ray_terminate_msg`` that Ray's SIGTERM handler raises when the
    driver died or the node is stopped. Any other ``SystemExit`` is an error of the point.
    """
    return isinstance(exc, KeyboardInterrupt) or (
        isinstance(exc, SystemExit) and hasattr(exc, "ray_terminate_msg"))


def _process(task: Mapping[str, Any]) -> dict[str, Any]:
    """The process options of a point's training (no progress bar: the driver shows one)."""
    return {"progress": False, "tensorboard": task["tensorboard"],
            "threads": int(task["threads"]), "echo": print, "track": task.get("track")}


def _action(run_dir: Path, point: Mapping[str, Any]) -> str:
    """What this attempt does with the point: new, resume, evaluate (a failed point asked
    to retry resumes from its checkpoint, if it has one)."""
    action = point_state(run_dir, point["eval"])
    if action == "failed":
        action = "resume" if (run_dir / "checkpoint.pt").is_file() else "new"
    return action


def _train(task: Mapping[str, Any], run_dir: Path, action: str) -> int | None:
    """Train or resume the point; returns the signal that stopped it, if one did."""
    point = task["point"]
    process = _process(task)
    if action == "new":
        _clear_run_files(run_dir)
        result = train_run(run_config(point["options"]), run_dir, **process)
    else:
        set_status(run_dir, "running", resumed_from=_checkpoint_step(run_dir))
        result = resume_run(run_dir, **process)
    return result.stopped_by


@contextlib.contextmanager
def point_lock(run_dir: Path) -> Iterator[int | None]:
    """Hold the point's lock (``.point.lock``, an exclusive ``flock``): yields None, or the
    pid of the process that holds it already (then nothing of the point may be touched).

    The lock dies with its holder, so a killed worker never leaves a point locked, and a
    worker that outlived its driver keeps a rerun's worker off the point it trains.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield None
        return
    with (run_dir / POINT_LOCK).open("a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            holder = f.read().strip()
            yield int(holder) if holder.isdigit() else -1
            return
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        try:
            yield None
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def run_point(task: Mapping[str, Any]) -> dict[str, Any]:
    """Train (or resume) and evaluate one point, holding its lock; the outcome is in
    status.json.

    Returns ``{"name", "state", "error"}``: state ``done``, ``interrupted``, ``failed``, or
    ``busy`` when another process holds the point (it is left alone). Raises only Ray's own
    exit request, after recording the point as ``interrupted``.
    """
    run_dir = Path(task["dir"])
    run_dir.mkdir(parents=True, exist_ok=True)
    with point_lock(run_dir) as holder:
        if holder is not None:
            return {"name": task["point"]["name"], "state": "busy",
                    "error": f"another process (pid {holder}) is training it"}
        return _run_locked(task, run_dir)


def _start(task: Mapping[str, Any], run_dir: Path, started: float,
           **extra: Any) -> str:
    """Record the attempt (point.json, status running) and return its action."""
    point = task["point"]
    attempts = int(read_status(run_dir).get("attempts", 0)) + 1
    atomic_json_save(point, run_dir / POINT_FILE)
    action = _action(run_dir, point)
    # status.json describes this attempt: only the attempt count carries over
    set_status(run_dir, "running", replace=True, attempts=attempts, action=action,
               started=started, pid=os.getpid(), host=os.uname().nodename, error=None, **extra)
    (run_dir / ERROR_FILE).unlink(missing_ok=True)
    who = f" of {point['name']}" if extra.get("population") else ""
    print(f"\n== {time.strftime('%Y-%m-%d %H:%M:%S')} attempt {attempts}{who}: {action}",
          flush=True)
    return action


def _evaluate(point: Mapping[str, Any], run_dir: Path) -> dict[str, Any]:
    """Score a trained point under the sweep's protocol (sweep_eval.json; status done)."""
    from agents.runs.evaluate import evaluate_run, format_table

    t0 = time.time()
    protocol = eval_protocol(point["eval"])
    evaluation = evaluate_run(run_dir, protocol)
    print(format_table(evaluation.rows, evaluation.title))
    result = dict(evaluation.payload)
    if (run_dir / BEST_DIR / POLICY_NAME).is_file():  # the periodic evaluations' best
        best = evaluate_run(run_dir / BEST_DIR, protocol)
        print(format_table(best.rows, best.title))
        result["best"] = {"step": best.payload.get("step"), "results": best.payload["results"]}
    result.update(protocol=point["eval"], point=point["name"], label=point["label"],
                  train_seed=point["seed"])
    result["run_dir"] = run_dir.name
    atomic_json_save(result, run_dir / EVAL_FILE)
    set_status(run_dir, "done", eval_s=time.time() - t0, finished=time.time())
    return {"name": point["name"], "state": "done", "error": None}


def _stopped(point: Mapping[str, Any], run_dir: Path, signum: int) -> dict[str, Any]:
    """Record a point stopped by a signal (checkpointed: a rerun resumes it)."""
    set_status(run_dir, "interrupted", exit_code=128 + signum)
    return {"name": point["name"], "state": "interrupted", "error": None}


def _failed(point: Mapping[str, Any], run_dir: Path, exc: BaseException) -> dict[str, Any]:
    """Record an error of the point (error.txt, status failed)."""
    message = f"{type(exc).__name__}: {exc}"
    with contextlib.suppress(OSError):
        (run_dir / ERROR_FILE).write_text(traceback.format_exc())
        set_status(run_dir, "failed", error=message)
    return {"name": point["name"], "state": "failed", "error": message}


def _threads(task: Mapping[str, Any]) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", str(task["threads"]))
    import torch

    torch.set_num_threads(int(task["threads"]))


def _run_locked(task: Mapping[str, Any], run_dir: Path) -> dict[str, Any]:
    point = task["point"]
    started = time.time()
    try:
        _threads(task)
        with _redirected(run_dir / LOG_FILE):
            action = _start(task, run_dir, started)
            if action in ("new", "resume"):
                signum = _train(task, run_dir, action)
                if signum is not None:  # stopped by a signal: checkpointed
                    return _stopped(point, run_dir, signum)
                set_status(run_dir, "trained", train_s=time.time() - started)
            return _evaluate(point, run_dir)
    except BaseException as exc:  # noqa: BLE001 - a point's failure must not stop the sweep
        if _stop_request(exc):  # resumable, not failed
            with contextlib.suppress(OSError):
                set_status(run_dir, "interrupted", error=None)
            if isinstance(exc, SystemExit):
                raise  # Ray asked its worker to exit: let it
            return {"name": point["name"], "state": "interrupted", "error": None}
        return _failed(point, run_dir, exc)


def run_group(task: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Train the points of a group as one population, then evaluate each; one result per
    point, as :func:`run_point` gives. All points' locks are held; if another process holds
    one, every point of the group is left alone (``busy``)."""
    members = list(task["members"])
    dirs = [Path(m["dir"]) for m in members]
    with contextlib.ExitStack() as stack:
        holders = []
        for run_dir in dirs:
            run_dir.mkdir(parents=True, exist_ok=True)
            holders.append(stack.enter_context(point_lock(run_dir)))
        busy = [h for h in holders if h is not None]
        if busy:
            return [{"name": m["point"]["name"], "state": "busy",
                     "error": f"another process (pid {busy[0]}) trains a member of its "
                              f"population"} for m in members]
        return _run_group_locked(members, dirs)


def _run_group_locked(members: list[Mapping[str, Any]],
                      dirs: list[Path]) -> list[dict[str, Any]]:
    started = time.time()
    points = [m["point"] for m in members]
    log = dirs[0] / LOG_FILE  # the population's one log (the others point to it)
    try:
        _threads(members[0])
        with _redirected(log):
            names = [p["name"] for p in points]
            actions = [_start(m, d, started, population=names)
                       for m, d in zip(members, dirs, strict=True)]
            for d in dirs[1:]:
                with (d / LOG_FILE).open("a") as f:
                    f.write(f"\n== {time.strftime('%Y-%m-%d %H:%M:%S')} trains in a "
                            f"population of {len(dirs)}: its log is ../{dirs[0].name}/"
                            f"{LOG_FILE}\n")
            print(f"a population of {len(dirs)}: {', '.join(names)}", flush=True)
            signum = _train_group(members, dirs, actions)
            if signum is not None:
                return [_stopped(p, d, signum) for p, d in zip(points, dirs, strict=True)]
            for d, action in zip(dirs, actions, strict=True):
                if action in ("new", "resume"):
                    set_status(d, "trained", train_s=time.time() - started)
            return [_evaluate(p, d) for p, d in zip(points, dirs, strict=True)]
    except BaseException as exc:  # noqa: BLE001 - a population's failure must not stop the sweep
        if _stop_request(exc):
            for d in dirs:
                with contextlib.suppress(OSError):
                    set_status(d, "interrupted", error=None)
            if isinstance(exc, SystemExit):
                raise
            return [{"name": p["name"], "state": "interrupted", "error": None} for p in points]
        with log.open("a") as f:
            f.write(traceback.format_exc())
        return [_failed(p, d, exc) for p, d in zip(points, dirs, strict=True)]


def _train_group(members: list[Mapping[str, Any]], dirs: list[Path],
                 actions: list[str]) -> int | None:
    """Train the group's new members as one population and continue its resumed ones as one
    (each alone if their checkpoints are not of one step: they were trained apart); the
    signal that stopped training, if one did."""
    process = _process(members[0])
    new = [i for i, a in enumerate(actions) if a == "new"]
    resumed = [i for i, a in enumerate(actions) if a == "resume"]
    results = []
    if new:
        for i in new:
            _clear_run_files(dirs[i])
        configs = [run_config(members[i]["point"]["options"]) for i in new]
        results += train_population(configs, [dirs[i] for i in new], **process)
    if resumed and not any(r.stopped_by for r in results):
        outs = [dirs[i] for i in resumed]
        for d in outs:
            set_status(d, "running", resumed_from=_checkpoint_step(d))
        if len(outs) > 1 and resumable_together(outs):
            results += resume_population(outs, **process)
        else:
            for d in outs:
                results.append(resume_run(d, **process))
                if results[-1].stopped_by is not None:
                    break
    return next((r.stopped_by for r in results if r.stopped_by is not None), None)
