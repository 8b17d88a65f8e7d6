"""Populations in a sweep: the points that may train as one population, grouped.

A seed grid is N runs that differ only in their seed. With ``population_size`` N > 1 in the
spec (or ``--population-size N``), the points of one configuration that differ only in the
seed and the population's member fields (learning rates, noise levels:
:func:`agents.runs.population.member_fields` of the algorithm) train together as one population
(:func:`agents.runs.population.train_population`), up to N at a time; every point keeps its
own run directory, status and evaluation, so a report reads a sweep run either way.

Groups are made in the order of the grid, so a rerun with the same size makes the same groups
and an interrupted population resumes as one. A point that cannot join a population (another
algorithm, an actor that cannot be batched, a point that only needs its evaluation) runs alone.

    >>> from agents.sweep.spec import expand
    >>> sweep = expand({"grid": {"seed": [0, 1, 2], "actor": ["mlp", "lipsnet-l"]},
    ...                 "train": {"env": "SmoothGym/DoubleIntegrator-v0", "total_steps": 100}})
    >>> [[p.name.split("__")[1:3] for p in g]
    ...  for g in population_groups([(p, "new") for p in sweep.points], 2)]
    ... # doctest: +NORMALIZE_WHITESPACE
    [[['mlp', 's0'], ['mlp', 's1']], [['lipsnet-l', 's0'], ['lipsnet-l', 's1']],
     [['mlp', 's2']], [['lipsnet-l', 's2']]]
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from agents.algorithms.population import PopulationError
from agents.runs.population import check_population, member_fields
from agents.sweep.spec import Point, run_config

__all__ = ["population_groups", "population_key"]

#: Plan states whose points train (the others are skipped or only evaluated).
TRAINING_STATES = ("new", "resume")


def population_key(point: Point) -> str | None:
    """What the points of one population share (None: the point cannot join one)."""
    config = run_config(point.options)
    try:
        check_population([config])
    except PopulationError:
        return None
    data = config.to_dict()
    for key in ("seed", "versions", "training_path"):
        data.pop(key, None)
    algo = data.get(config.algo)
    if isinstance(algo, dict):
        fields = member_fields(config.algo)
        data[config.algo] = {k: v for k, v in algo.items() if k not in fields}
    return json.dumps(data, sort_keys=True, default=str)


def population_groups(rows: Sequence[tuple[Point, str]], size: int) -> list[list[Point]]:
    """The points of ``rows`` (each with what the run does with it: new, resume, ...) in groups
    of at most ``size`` that train together, in grid order; a point that trains alone is a
    group of one. Only points with the same plan state group (new ones with new ones, resumed
    with resumed), so that a population starts or continues from one step."""
    if size < 1:
        raise ValueError(f"population_size must be >= 1, got {size}")
    groups: list[list[Point]] = []
    open_groups: dict[tuple[str, str], list[Point]] = {}
    for point, state in rows:
        key = population_key(point) if size > 1 and state in TRAINING_STATES else None
        if key is None:
            groups.append([point])
            continue
        group = open_groups.get((key, state))
        if group is None or len(group) >= size:
            group = open_groups[(key, state)] = []
            groups.append(group)
        group.append(point)
    return groups
