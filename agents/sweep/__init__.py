"""Sweeps: a grid of training runs from one TOML spec, resumable, on local processes or on Ray.

    python -m agents.sweep benchmarks/sweeps/actors_double_integrator.toml --workers 2
    python -m agents.report runs/sweeps/actors_double_integrator

From Python::

    from agents.sweep import load_spec, run_sweep
    outcome = run_sweep(load_spec("benchmarks/sweeps/actors_double_integrator.toml"),
                        "runs/sweeps/actors_double_integrator", workers=2)

:mod:`~agents.sweep.spec` reads and checks a spec and expands it into points,
:mod:`~agents.sweep.point` runs one point (:func:`agents.runs.train_run`, then
:func:`agents.runs.evaluate_run`), :mod:`~agents.sweep.backends` runs points on local worker
processes or Ray tasks, :mod:`~agents.sweep.driver` drives a whole sweep, and
:mod:`~agents.sweep.state` says what each point's files record.
"""

from agents.sweep.cli import main
from agents.sweep.driver import Outcome, plan, run_sweep
from agents.sweep.point import run_point, task_of
from agents.sweep.spec import Point, SpecError, Sweep, expand, load_spec, point_key
from agents.sweep.state import (
    ERROR_FILE,
    EVAL_FILE,
    LOG_FILE,
    POINT_FILE,
    STATUS_FILE,
    SWEEP_FILE,
    last_step,
    point_state,
    read_status,
)

__all__ = [
    "ERROR_FILE",
    "EVAL_FILE",
    "LOG_FILE",
    "POINT_FILE",
    "STATUS_FILE",
    "SWEEP_FILE",
    "Outcome",
    "Point",
    "SpecError",
    "Sweep",
    "expand",
    "last_step",
    "load_spec",
    "main",
    "plan",
    "point_key",
    "point_state",
    "read_status",
    "run_point",
    "run_sweep",
    "task_of",
]
