"""Many runs in one process: :func:`train_population` trains N runs as one population
(TD3: :class:`agents.algorithms.population.TD3Population`; INFADP and SPIL:
:mod:`agents.algorithms.model_based_population`), each in the run directory a single run
writes.

    >>> from agents.runs import make_run_config
    >>> from agents.runs.population import train_population
    >>> configs = [make_run_config({"env": "SmoothGym/DoubleIntegrator-v0", "seed": s,
    ...                             "total_steps": 2000}) for s in range(5)]
    >>> results = train_population(configs, [f"runs/pop/s{s}" for s in range(5)]
    ...                            )  # doctest: +SKIP

Every member's directory holds what ``python -m agents.train`` writes (config.json with its
seed and hyperparameters, checkpoints, progress.csv, eval.csv, TensorBoard, the final
evaluation), so ``agents.evaluate``, ``agents.export``, ``agents.report`` and every results
script read a member as they read a single run; a member's checkpoint is a single run's and
resumes as one too. The members checkpoint together; a kill between two members' checkpoint
writes leaves some one checkpoint ahead: :func:`resume_population` continues every member from
the last step all of them reached (the newer members from their previous checkpoint), so that
the population continues exactly as if uninterrupted.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from agents.algorithms.model_based_population import INFADPPopulation, SPILPopulation
from agents.algorithms.population import MEMBER_FIELDS, PopulationError, TD3Population
from agents.runs.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    PREVIOUS_CHECKPOINT_NAME,
    load_file,
)
from agents.runs.config import RunConfig, identity
from agents.runs.lifecycle import Echo, Run, RunResult
from agents.runs.logger import check_track
from agents.runs.signals import StopFlag

__all__ = ["POPULATIONS", "check_population", "member_fields", "resumable_together",
           "resume_population", "train_population"]

#: ``--algo`` -> the population class that trains its runs together, and the fields of the
#: algorithm's config in which the members of one population may differ.
POPULATIONS: dict[str, tuple[type, frozenset[str]]] = {
    "td3": (TD3Population, MEMBER_FIELDS),
    "infadp": (INFADPPopulation, INFADPPopulation.member_fields),
    "spil": (SPILPopulation, SPILPopulation.member_fields),
}


def member_fields(algo: str) -> frozenset[str]:
    """The config fields in which the members of an ``algo`` population may differ (none for
    an algorithm that trains one run per process)."""
    return POPULATIONS[algo][1] if algo in POPULATIONS else frozenset()


def check_population(configs: Sequence[RunConfig]) -> None:
    """PopulationError naming the first setting the runs do not share (only the seed and the
    algorithm's :func:`member_fields` may differ)."""
    if not configs:
        raise PopulationError("a population needs at least one run")
    first = configs[0]
    if first.algo not in POPULATIONS:
        raise PopulationError(f"populations train {', '.join(sorted(POPULATIONS))} runs; "
                              f"--algo {first.algo} trains one run per process")
    fields = member_fields(first.algo)
    skip = {"seed", "algo_config", first.algo}
    mine = {k: v for k, v in identity(first).items() if k not in skip}
    for other in configs[1:]:
        theirs = {k: v for k, v in identity(other).items() if k not in skip}
        diff = sorted(k for k in mine if mine[k] != theirs.get(k))
        if diff:
            raise PopulationError(f"the runs differ in {diff}: only the seed and "
                                  f"{sorted(fields)} may differ within a population")
        a, b = first.algo_config.to_dict(), other.algo_config.to_dict()
        diff = sorted(k for k in a if k not in fields and a[k] != b[k])
        if diff:
            raise PopulationError(f"the runs differ in {diff}: only the seed and "
                                  f"{sorted(fields)} may differ within a population")
    for key in ("total_steps", "checkpoint_every", "eval_every", "log_every"):
        values = {getattr(c, key) for c in configs}
        if len(values) > 1:
            raise PopulationError(f"the runs differ in {key} {sorted(values)}")


def train_population(configs: Sequence[RunConfig], outs: Sequence[str | Path], *,
                     overwrite: bool = False, progress: bool = True, tensorboard: bool = True,
                     threads: int | None = None, echo: Echo | None = None,
                     track: str | None = None) -> list[RunResult]:
    """Train the runs of ``configs`` together, run ``i`` in ``outs[i]``; each run's result.

    Everything is checked for every run before anything is written (ValueError naming the
    run and the problem); see :func:`agents.runs.lifecycle.train_run` for the arguments.
    """
    configs = list(configs)
    if len(outs) != len(configs):
        raise ValueError(f"{len(configs)} runs need {len(configs)} run directories, got "
                         f"{len(outs)}")
    if len({Path(o).resolve() for o in outs}) != len(outs):
        raise ValueError("every run of a population needs its own run directory")
    check_population(configs)
    check_track(track)
    if threads is not None and int(threads) < 1:
        raise ValueError(f"--threads must be >= 1, got {threads}")
    for config, out in zip(configs, outs, strict=True):  # every run checked before any starts
        Run.check_new(config, out, overwrite=overwrite)
    runs = [Run.start(c, o, overwrite=overwrite) for c, o in zip(configs, outs, strict=True)]
    return _train(runs, progress=progress, tensorboard=tensorboard, threads=threads,
                  echo=echo, track=track)


def resume_population(outs: Sequence[str | Path], overrides: Mapping[str, Any] | None = None,
                      *, progress: bool = True, tensorboard: bool = True,
                      threads: int | None = None, echo: Echo | None = None,
                      track: str | None = None) -> list[RunResult]:
    """Continue the runs in ``outs`` as one population from the last step all of them
    reached (``overrides``: as for :func:`agents.runs.lifecycle.resume_run`, to every run)."""
    newest = [_checkpoint_steps(Path(o))[0] for o in outs]
    step = min(newest)
    runs = [Run.resume(o, overrides, at_step=step) for o in outs]
    check_population([r.run for r in runs])
    return _train(runs, progress=progress, tensorboard=tensorboard, threads=threads,
                  echo=echo, track=track)


def resumable_together(outs: Sequence[str | Path]) -> bool:
    """Whether the runs in ``outs`` can continue as one population: each holds a checkpoint
    of the last step all of them reached (true for runs that trained as one population; runs
    trained apart may be at steps no checkpoint of the others has)."""
    steps = [_checkpoint_steps(Path(o)) for o in outs]
    common = min(s[0] for s in steps)
    return common > 0 and all(common in s for s in steps)


def _checkpoint_steps(run_dir: Path) -> list[int]:
    """The steps of the run's current and previous checkpoints (0 without one), newest first."""
    steps = []
    for name in (CHECKPOINT_NAME, PREVIOUS_CHECKPOINT_NAME):
        try:
            data = load_file(run_dir / name, CHECKPOINT_FORMAT)
        except ValueError:
            continue
        steps.append(int(data["agent"]["counters"]["global_step"]))
    return steps or [0]


def _train(runs: list[Run], *, progress: bool, tensorboard: bool, threads: int | None,
           echo: Echo | None, track: str | None) -> list[RunResult]:
    from tqdm.auto import tqdm

    if threads is not None:
        torch.set_num_threads(int(threads))
    population = POPULATIONS[runs[0].run.algo][0]([r.agent for r in runs])
    total = int(runs[0].run.total_steps)
    for r in runs:
        r.open_books(tensorboard, track)
    stop = StopFlag()
    first = runs[0].run
    bar = tqdm(total=total * len(runs), initial=population.global_step * len(runs),
               unit="step", disable=not progress, dynamic_ncols=True,
               desc=f"{len(runs)} x {first.network} on {first.env}")
    t0 = time.perf_counter()

    def callback(pop: Any, finished: list[list[dict[str, float]]]) -> bool:
        if any(r.checkpoint_due for r in runs):
            pop.sync_members()
        bar.update(sum(r.after_iteration(f) for r, f in zip(runs, finished, strict=True)))
        if any(finished):
            returns = [x for r in runs for x in r.returns]
            bar.set_postfix({"ret": f"{sum(returns) / max(len(returns), 1):.4g}"},
                            refresh=False)
        return stop.signum is None

    try:
        with stop.installed():
            population.learn(total, callback)
            population.sync_members()
            for r in runs:
                r.checkpoint()
    finally:
        bar.close()
        for r in runs:
            r.close_books()
    minutes = (time.perf_counter() - t0) / 60
    results = []
    for r in runs:
        result = RunResult(r.dir, r.run, r.agent.global_step, stop.signum, minutes=minutes)
        if stop.signum is None:
            evaluated = r.final_evaluation()
            if evaluated is not None:
                result.evaluation, result.evaluation_path = evaluated
        results.append(result)
    if echo is not None and stop.signum is None:
        echo(f"\ntrained {len(runs)} x {first.network} on {first.env} for "
             f"{population.global_step} steps in {minutes:.1f} min (one population); run "
             f"directories: {', '.join(str(r.dir) for r in runs)}")
    return results
