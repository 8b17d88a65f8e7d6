"""Where a sweep's points run: a pool of local worker processes, or Ray tasks."""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from agents.sweep.point import run_task
from agents.sweep.spec import SpecError

__all__ = ["LocalBackend", "RayBackend"]


@dataclass
class _Worker:
    process: Any
    conn: Any
    task: int | None = None


#: How often a local worker checks that its driver is alive, and how long it gives its point
#: to checkpoint and stop once the driver is gone.
PARENT_POLL_S = 1.0
ORPHAN_GRACE_S = 120.0


def _stop_when_orphaned(parent: int) -> None:
    """In a worker: once the driver ``parent`` is gone (even SIGKILLed), stop the point as a
    SIGTERM would (it checkpoints and records itself interrupted), then exit."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(ORPHAN_GRACE_S)
        os._exit(1)  # the point did not stop in time: its last checkpoint is kept

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _worker_loop(conn: Any, parent: int | None = None) -> None:
    """A local worker process: run the tasks it is sent until it gets None, or until its
    driver dies (no orphan keeps training)."""
    # agents.train turns SIGINT / SIGTERM into a checkpoint and a clean stop while it trains;
    # elsewhere (evaluation, between points) they stop the point with KeyboardInterrupt.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    _stop_when_orphaned(os.getppid() if parent is None else parent)
    while True:
        try:
            task = conn.recv()
        except (EOFError, KeyboardInterrupt):  # the driver is gone, or a stop while idle
            return
        if task is None:
            return
        result = run_task(task)
        try:
            conn.send(result)
        except (BrokenPipeError, EOFError, OSError):  # the driver is gone
            return


class LocalBackend:
    """A pool of spawned worker processes, one task (a point or a population) at a time each.

    A worker that dies (a crash, the OOM killer) fails its point only: a new one replaces it.
    """

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp

        self.ctx = mp.get_context("spawn")
        self.size = workers
        self.workers: list[_Worker] = []

    def free(self) -> int:
        return self.size - sum(w.task is not None for w in self.workers)

    def submit(self, index: int, task: Mapping[str, Any]) -> None:
        worker = next((w for w in self.workers if w.task is None), None)
        if worker is None:
            parent, child = self.ctx.Pipe()
            process = self.ctx.Process(target=_worker_loop, args=(child, os.getpid()),
                                       daemon=True)
            process.start()
            child.close()
            worker = _Worker(process, parent)
            self.workers.append(worker)
        worker.conn.send(dict(task))
        worker.task = index

    def wait(self, timeout: float) -> list[tuple[int, Any]]:
        from multiprocessing.connection import wait

        busy = [w for w in self.workers if w.task is not None]
        if not busy:
            time.sleep(timeout)
            return []
        ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout))
        out = []
        for w in busy:
            if w.conn in ready or w.process.sentinel in ready:
                try:
                    result = w.conn.recv() if w.conn.poll() else None
                except (EOFError, OSError):
                    result = None
                if result is None:  # the process died without an answer
                    w.process.join(1)
                    self.workers.remove(w)
                    result = {"state": "failed",
                              "error": f"worker process died (exit code {w.process.exitcode})"}
                out.append((w.task, result))
                w.task = None
        return out

    def interrupt(self) -> None:
        for w in self.workers:
            if w.task is not None and w.process.is_alive():
                os.kill(w.process.pid, signal.SIGTERM)  # agents.train checkpoints and returns

    def close(self, *, force: bool = False) -> None:
        for w in self.workers:
            if force and w.process.is_alive():
                w.process.terminate()
            else:
                with contextlib.suppress(OSError):
                    w.conn.send(None)
        for w in self.workers:
            w.process.join(5)
            if w.process.is_alive():
                w.process.terminate()
                w.process.join(5)
        self.workers = []


def _ray_run_task(task: Mapping[str, Any]) -> list[dict[str, Any]]:
    return run_task(task)


def start_local_ray(num_cpus: int) -> None:
    """Start a local Ray runtime of ``num_cpus`` CPUs whose workers run at this process's
    priority.

    Ray raises its workers' niceness by 15 by default, to keep its own daemons responsive. A
    sweep's workers are the sweep's work: at +15 every other busy process of the machine takes
    their CPU first (on this project's shared 2-core machine a tiny sweep's points trained 8x
    slower than under the local backend). So the runtime started here leaves their niceness
    as it is, as Ray's job manager does for jobs (``RAY_worker_niceness=0``; a value the user
    set wins).
    """
    import ray

    os.environ.setdefault("RAY_worker_niceness", "0")
    ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)


class RayBackend:
    """Ray core tasks: one task per point with its CPU / GPU request.

    Connects to ``address`` (e.g. ``auto`` or ``ray://host:10001``) or starts a local runtime
    with ``workers`` CPUs. Workers write to the run directories themselves: on a cluster the
    sweep directory must be on storage every node mounts at the same path.
    """

    def __init__(self, address: str | None, workers: int, cpus: float, gpus: float) -> None:
        try:
            import ray
        except ImportError:
            raise SpecError("--backend ray needs Ray: pip install 'smoothgym[ray]'") from None
        self.ray = ray
        self.own = False
        if not ray.is_initialized():
            if address:
                ray.init(address=address, include_dashboard=False, log_to_driver=False)
            else:
                start_local_ray(workers)
            self.own = True
        self.remote = ray.remote(_ray_run_task).options(num_cpus=cpus, num_gpus=gpus,
                                                          max_retries=0)
        self.refs: dict[Any, int] = {}

    def free(self) -> int:
        return 1 << 30  # Ray queues tasks by their resource requests

    def submit(self, index: int, task: Mapping[str, Any]) -> None:
        self.refs[self.remote.remote(dict(task))] = index

    def wait(self, timeout: float) -> list[tuple[int, Any]]:
        if not self.refs:
            time.sleep(timeout)
            return []
        ready, _ = self.ray.wait(list(self.refs), num_returns=len(self.refs), timeout=timeout)
        out = []
        for ref in ready:
            index = self.refs.pop(ref)
            try:
                result = self.ray.get(ref)
            except Exception as exc:  # noqa: BLE001 - a crashed worker, a lost node
                result = {"state": "failed", "error": f"Ray task failed: {type(exc).__name__}: "
                                                      f"{str(exc).splitlines()[0]}"}
            out.append((index, result))
        return out

    def interrupt(self) -> None:
        for ref in self.refs:
            self.ray.cancel(ref)  # a KeyboardInterrupt in the task: agents.train checkpoints

    def close(self, *, force: bool = False) -> None:
        if force:
            for ref in self.refs:
                self.ray.cancel(ref, force=True)
        if self.own:
            self.ray.shutdown()


