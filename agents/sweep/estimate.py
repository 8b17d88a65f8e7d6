"""A sweep's training time, estimated from short measured rates
(``python -m agents.sweep SPEC --dry-run --estimate``).

The tasks are those the sweep would run now: its points that train (new or resumed), grouped
into populations as the driver groups them (:func:`agents.sweep.groups.population_groups`).
Each kind of task (a configuration up to its seeds and member fields, and a population size)
is measured once, on a short copy of itself built as the run builds it (one torch thread, as
a sweep worker): no random steps, updates from the first batch on, then ``steps`` env steps
per member with their updates, timed in CPU seconds of this process. A task's CPU time is its
members' remaining steps at that rate; the wall time deals the tasks in grid order to
``workers`` workers, each taking the next task when it is free (the local backend's order),
one free core each. Checkpoints, evaluations and a run's first ``random_steps`` (cheaper than
the rest) are not counted: an estimate for planning, not a promise.
"""

from __future__ import annotations

import dataclasses
import heapq
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from agents.runs.agent import make_agent
from agents.runs.config import RunConfig
from agents.runs.population import POPULATIONS
from agents.sweep.groups import population_groups, population_key
from agents.sweep.spec import Point, run_config
from agents.sweep.state import last_step

__all__ = ["Estimate", "estimate", "measure_rate", "wall_time"]


@dataclass(frozen=True)
class Estimate:
    """The training time of a sweep's remaining tasks (seconds) and how it was measured."""

    cpu_seconds: float
    wall_seconds: float
    workers: int
    tasks: int
    kinds: int  # the kinds of task measured
    measure_seconds: float  # what the measurements took

    def line(self) -> str:
        return (f"estimated training time: {_hours(self.cpu_seconds)} of CPU, about "
                f"{_hours(self.wall_seconds)} with {self.workers} worker(s) on free cores "
                f"({self.tasks} tasks; {self.kinds} kinds measured in "
                f"{self.measure_seconds:.0f} s; evaluations and checkpoints not counted)")


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"


def _short(config: RunConfig) -> RunConfig:
    """``config`` with updates from the first batch on and no random steps (the steady state
    a long run spends its time in) and a small buffer (its capacity costs nothing per step)."""
    cfg = config.algo_config
    if not hasattr(cfg, "learning_starts"):  # on-policy: its iterations as they are
        return config
    starts = min(cfg.learning_starts, cfg.batch_size)
    changes = {"learning_starts": starts, "buffer_size": min(cfg.buffer_size, 10_000)}
    if hasattr(cfg, "random_steps"):
        changes["random_steps"] = 0
    return dataclasses.replace(config, algo_config=dataclasses.replace(cfg, **changes))


def measure_rate(configs: Sequence[RunConfig], steps: int = 300) -> float:
    """Member env steps per CPU second of training ``configs`` as one task: a single run, or
    a population of them (:data:`agents.runs.population.POPULATIONS`), past a warm-up."""
    short = [_short(c) for c in configs]
    agents = [make_agent(c) for c in short]
    learner = agents[0] if len(agents) == 1 else POPULATIONS[short[0].algo][0](agents)
    cfg = short[0].algo_config
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        learner.learn(getattr(cfg, "learning_starts", 0) + getattr(cfg, "train_freq", 1))
        start, t0 = learner.global_step, time.process_time()
        learner.learn(start + int(steps))
        seconds = time.process_time() - t0
    finally:
        torch.set_num_threads(threads)
        for a in agents:
            a.env.close()
    return len(agents) * (learner.global_step - start) / max(seconds, 1e-9)


def wall_time(task_seconds: Sequence[float], workers: int) -> float:
    """The time ``workers`` workers take for tasks dealt in order, each worker taking the next
    task when it is free.

        >>> wall_time([3, 1, 1, 1], 2), wall_time([2, 2, 2], 2)
        (3.0, 4.0)
    """
    free = [0.0] * max(1, min(workers, len(task_seconds)))
    for seconds in task_seconds:
        heapq.heappush(free, heapq.heappop(free) + seconds)
    return max(free, default=0.0)


def _kind(point: Point) -> str:
    """What tasks of the same cost share: the population key, else the options but the seed."""
    key = population_key(point)
    if key is None:
        key = json.dumps({k: v for k, v in point.options.items() if k != "seed"},
                         sort_keys=True, default=str)
    return key


def estimate(rows: Sequence[tuple[Point, str]], sweep_dir: Path, population_size: int,
             workers: int, steps: int = 300) -> Estimate:
    """The estimated training time of the points of ``rows`` (each with its plan state, as
    :func:`agents.sweep.driver.plan` gives it) that train, in ``sweep_dir``."""
    t0 = time.perf_counter()
    training = [(p, s) for p, s in rows if s in ("new", "resume")]
    groups = population_groups(training, population_size)
    rates: dict[tuple[str, int], float] = {}
    seconds = []
    for group in groups:
        kind = (_kind(group[0]), len(group))
        if kind not in rates:
            rates[kind] = measure_rate([run_config(p.options) for p in group], steps)
        remaining = sum(max(p.total_steps - last_step(sweep_dir / p.name), 0) for p in group)
        seconds.append(remaining / rates[kind])
    return Estimate(sum(seconds), wall_time(seconds, workers), workers, len(groups),
                    len(rates), time.perf_counter() - t0)
