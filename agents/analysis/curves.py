"""Learning curves of runs: return and fluctuation against env steps, IQM and CI over seeds.

Two sources per run directory: ``progress.csv`` (every training episode, smoothed by a moving
mean over ``window`` episodes) and ``eval.csv`` (the periodic deterministic evaluations of
``--eval-every``, each already a mean over its episodes). Runs are grouped by label (seeds of
one configuration); at each step of a common grid a group's curve is the interquartile mean
over its runs with a percentile bootstrap confidence band (:mod:`agents.analysis.stats`), as
the sweep reports draw them. ``python -m agents.plot`` draws any runs; ``agents.report`` a
sweep's.

    >>> moving_mean(np.array([1.0, 3.0, 5.0, 7.0]), 2).tolist()
    [1.0, 2.0, 4.0, 6.0]
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.analysis import stats
from agents.analysis.colors import Style, styles

__all__ = ["AXIS_LABELS", "SOURCES", "RunGroup", "band", "draw_curves", "find_runs",
           "group_runs", "learning_curves", "moving_mean", "plot_runs", "run_label"]

METRICS = ("return", "fluctuation")
#: Axis labels of the metrics (a return is a sum of rewards; the fluctuation ratio, paper eq.
#: 3, has no unit).
AXIS_LABELS = {"return": "return", "fluctuation": "action fluctuation ratio"}
#: source -> (file, {metric: column}, what its points are)
SOURCES = {
    "train": ("progress.csv", {"return": "return", "fluctuation": "fluctuation"},
              "training episodes"),
    "eval": ("eval.csv", {"return": "return_mean", "fluctuation": "fluctuation_mean"},
             "periodic deterministic evaluations"),
}
#: (grid, {metric: array (runs, points)}): runs' curves on one step grid (NaN: not reached).
Curves = tuple[np.ndarray, dict[str, np.ndarray]]


def moving_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each index (fewer at the start)."""
    c = np.concatenate([[0.0], np.cumsum(values)])
    idx = np.arange(1, len(values) + 1)
    start = np.maximum(0, idx - window)
    return (c[idx] - c[start]) / (idx - start)


def _read(run_dir: Path, source: str, window: int) -> tuple[np.ndarray, dict] | None:
    name, columns, _ = SOURCES[source]
    try:
        with (run_dir / name).open() as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return None
    rows = [r for r in rows if r.get("step") and r.get(columns["return"])]
    if not rows:
        return None
    step = np.array([float(r["step"]) for r in rows])
    vals = {}
    for metric, column in columns.items():
        v = np.array([float(r[column]) if r.get(column) else np.nan for r in rows])
        vals[metric] = moving_mean(v, window) if source == "train" else v
    return step, vals


def learning_curves(run_dirs: Sequence[Path], points: int = 50, window: int = 10,
                    source: str = "train") -> Curves | None:
    """Per run, ``source``'s return and fluctuation interpolated on a common step grid.

    ``train``: the moving mean over ``window`` training episodes (progress.csv); ``eval``: the
    periodic evaluations' means (eval.csv). Returns ``(grid, {metric: array (runs,
    points)})`` with NaN where a run has not reached that step, or None without any rows.
    """
    if source not in SOURCES:
        raise ValueError(f"source must be one of {', '.join(SOURCES)}, got {source!r}")
    runs = [r for r in (_read(Path(d), source, window) for d in run_dirs) if r is not None]
    if not runs:
        return None
    grid = np.linspace(0 if source == "train" else min(s[0] for s, _ in runs),
                       max(s[-1] for s, _ in runs), points)
    out = {}
    for metric in METRICS:
        arr = np.full((len(runs), points), np.nan)
        for k, (step, vals) in enumerate(runs):
            inside = (grid >= step[0]) & (grid <= step[-1])
            arr[k, inside] = np.interp(grid[inside], step, vals[metric])
        out[metric] = arr
    return grid, out


def band(per_seed: np.ndarray, *, confidence: float) -> tuple[np.ndarray, ...]:
    """IQM and bootstrap CI across seeds at every grid step (NaN where no seed has a value)."""
    mid, lo, hi = (np.full(per_seed.shape[1], np.nan) for _ in range(3))
    finite = np.isfinite(per_seed)
    for pattern in {tuple(col) for col in finite.T if col.any()}:  # columns with the same seeds
        seeds = np.array(pattern)
        cols = (finite.transpose() == seeds[None, :]).all(axis=1)
        m, low, high = stats.iqm_ci_columns(per_seed[seeds][:, cols], confidence=confidence)
        mid[cols], lo[cols], hi[cols] = m, low, high
    return mid, lo, hi


def draw_curves(axes: Sequence[Any], curves: Mapping[str, Curves | None],
                style: Mapping[str, Style] | None = None, *, confidence: float,
                source: str = "train") -> bool:
    """Draw each label's IQM curve and CI band on ``axes`` (return, fluctuation); False if
    there was nothing to draw. ``style``: each label's :class:`~agents.analysis.colors.Style`
    (default: :func:`~agents.analysis.colors.styles` of the labels)."""
    style = styles(curves) if style is None else style
    drawn = False
    for label, c in curves.items():
        if c is None:
            continue
        grid, per_seed = c
        n = per_seed["return"].shape[0]
        s = style[label]
        for ax, metric in zip(axes, METRICS, strict=True):
            mid, lo, hi = band(per_seed[metric], confidence=confidence)
            ax.plot(grid, mid, color=s.color, ls=s.linestyle, label=f"{label} (n={n})")
            ax.fill_between(grid, lo, hi, color=s.color, alpha=0.2)
        drawn = True
    what = "training episode" if source == "train" else "evaluation"
    for ax, metric in zip(axes, METRICS, strict=True):
        ax.set_xlabel("env steps")
        ax.set_ylabel(f"{what} {AXIS_LABELS[metric]}")
        ax.grid(alpha=0.3)
    if drawn:
        axes[0].legend(fontsize=7)
    return drawn


# -- runs on disk -------------------------------------------------------------------------------


@dataclass
class RunGroup:
    """Runs of one configuration (their seeds) on one env, drawn as one curve."""

    env: str
    label: str
    run_dirs: list[Path] = field(default_factory=list)


def find_runs(path: str | Path) -> list[Path]:
    """The run directories at ``path``: itself if it holds a ``config.json``, else those below
    it (a sweep, a folder of seeds), sorted; ValueError if there are none."""
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f"{path}: no such directory")
    if (path / "config.json").is_file():
        return [path]
    found = sorted(p.parent for p in path.rglob("config.json"))
    if not found:
        raise ValueError(f"{path} holds no run (no config.json in it or below it)")
    return found


def run_label(config: Mapping[str, Any]) -> str:
    """A run's default label: the network trained and its other methods (``lipsnet-l+caps``)."""
    from agents.runs.evaluate import run_network

    network = run_network(config)
    methods = [m["name"] for m in config.get("methods") or () if m["name"] != network]
    return "+".join([network, *methods])


def group_runs(paths: Sequence[str | Path], labels: Sequence[str] | None = None
               ) -> list[RunGroup]:
    """The runs at ``paths`` grouped by (env, label); ``labels``: one per path (all the runs
    found at it get that label), else :func:`run_label`. In the order first seen."""
    if labels is not None and len(labels) != len(paths):
        raise ValueError(f"--labels: {len(labels)} label(s) for {len(paths)} run "
                         f"director(ies); give one per RUN_DIR")
    groups: dict[tuple[str, str], RunGroup] = {}
    for i, path in enumerate(paths):
        for run_dir in find_runs(path):
            try:
                config = json.loads((run_dir / "config.json").read_text())
            except (OSError, ValueError) as exc:
                raise ValueError(f"{run_dir / 'config.json'}: cannot read it ({exc})") from None
            label = labels[i] if labels is not None else run_label(config)
            env = str(config.get("env", "?"))
            groups.setdefault((env, label), RunGroup(env, label)).run_dirs.append(run_dir)
    return list(groups.values())


def plot_runs(groups: Sequence[RunGroup], out: str | Path, *, source: str = "train",
              window: int = 10, points: int = 50, confidence: float = stats.CONFIDENCE
              ) -> Path:
    """One figure: a row per env, return and fluctuation side by side, a curve per group
    (IQM over its runs, ``confidence`` bootstrap band); written to ``out`` (PNG, SVG, PDF by
    its suffix). ValueError if no run has rows of ``source``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(g.env for g in groups))
    curves = {(g.env, g.label): learning_curves(g.run_dirs, points, window, source)
              for g in groups}
    if all(c is None for c in curves.values()):
        name = SOURCES[source][0]
        hint = " (runs write it with --eval-every N)" if source == "eval" else ""
        raise ValueError(f"no run has rows in {name}{hint}")
    style = styles(g.label for g in groups)  # the same style per label in every env's row
    fig, axes = plt.subplots(len(envs), 2, figsize=(10, 3.8 * len(envs)), squeeze=False,
                             layout="constrained")
    for row, env in zip(axes, envs, strict=True):
        draw_curves(row, {g.label: curves[(g.env, g.label)] for g in groups if g.env == env},
                    style, confidence=confidence, source=source)
        row[0].set_title(env.split("/")[-1], loc="left", fontsize=9)
    smoothing = f", moving mean of {window} episodes" if source == "train" else ""
    fig.suptitle(f"{SOURCES[source][2]}{smoothing}: IQM over runs, "
                 f"{confidence * 100:g} % bootstrap band")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out
