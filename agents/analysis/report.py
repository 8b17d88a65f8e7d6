"""Reports of a sweep: tables with confidence intervals, Pareto plots, noise and learning curves.

    python -m agents.report runs/sweeps/actors_double_integrator            # report.md + figures
    python -m agents.report runs/sweeps/actors_double_integrator --format csv

or from Python, :func:`write_report` (the command line's work) or :func:`load_sweep` +
:func:`compute` (the numbers).

Reads ``SWEEP_DIR/sweep.json`` (written by ``agents.sweep``) and each point's
``sweep_eval.json`` and ``progress.csv``; a row's best periodic-evaluation policies (``best/``,
when the runs have them) are a row of their own, ``ROW (best)``. A point's score at a noise
level is its mean over the evaluation episodes (return, and action fluctuation ratio: paper
eq. 3); the statistics are over seeds (:mod:`agents.analysis.stats`):

- tables in the paper's layout, rows = methods (the grid's rows), columns = noise levels of an
  env (or envs, when every env has one level): the interquartile mean with its 95 % percentile
  bootstrap CI (with fewer than 5 seeds: the range of the scores, so labelled), then mean ± std
  for comparison with papers;
- the probability of improvement of every row over the baseline row (``baseline`` in the spec,
  else ``mlp``), in return (higher is better) and in fluctuation (lower is better), per cell and
  averaged over cells (stratified bootstrap), with a one-sided permutation p-value per cell;
- figures: return vs fluctuation per env and noise level with CI whiskers and the Pareto front,
  return and fluctuation vs noise level per method, learning curves with bands (training
  episodes, and the periodic evaluations of ``eval.csv`` when the runs have them;
  :mod:`agents.analysis.curves`).

``--format csv`` and ``--format json`` write every number the Markdown shows.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.analysis import stats
from agents.analysis.colors import styles
from agents.analysis.curves import (  # noqa: F401  (band, moving_mean: their former home)
    AXIS_LABELS,
    band,
    draw_curves,
    learning_curves,
    moving_mean,
)
from agents.sweep.state import point_results, read_sweep

METRICS = ("return", "fluctuation")
HIGHER_IS_BETTER = {"return": True, "fluctuation": False}
METRIC_TITLES = {"return": "Return (higher is better)",
                 "fluctuation": "Action fluctuation ratio (lower is smoother)"}
#: The x axis of a noise sweep: a level ``a`` is U(-a, a) on every observation dimension.
NOISE_LABEL = "evaluation observation noise a: U(-a, a) per dimension (in its units)"


@dataclass
class SweepData:
    """The scores of a sweep: ``scores[(env, noise, row, metric)] = {seed: score}``."""

    name: str
    baseline: str | None
    envs: list[str]
    rows: list[str]
    noise: dict[str, list[str]]  # env -> noise labels, in protocol order
    scores: dict[tuple[str, str, str, str], dict[int, float]] = field(default_factory=dict)
    episodes: dict[str, int] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)  # point name -> why
    run_dirs: dict[tuple[str, str], list[Path]] = field(default_factory=dict)  # (env, row)

    def sample(self, env: str, noise: str, row: str, metric: str) -> list[float]:
        d = self.scores.get((env, noise, row, metric), {})
        return [d[s] for s in sorted(d)]


def load_sweep(sweep_dir: str | Path) -> SweepData:
    """Read a sweep directory; ValueError (one line naming the file) if it holds no sweep or
    its ``sweep.json`` cannot be read.

    A point counts only if its ``status.json`` says ``done`` and its ``sweep_eval.json`` is
    its own and complete (:func:`point_results`); every other point is left out of every
    number, and ``SweepData.missing`` says why (``"<why>: <detail>"``, naming the file for a
    malformed one).
    """
    sweep_dir = Path(sweep_dir)
    sweep = read_sweep(sweep_dir)
    points = sweep["points"]
    envs = list(dict.fromkeys(p["env"] for p in points))
    rows = list(dict.fromkeys(p["label"] for p in points))
    data = SweepData(str(sweep.get("name", sweep_dir.name)), sweep.get("baseline"), envs, rows,
                     {e: [] for e in envs})
    for p in points:
        run_dir = sweep_dir / p["name"]
        data.run_dirs.setdefault((p["env"], p["label"]), []).append(run_dir)
        result = point_results(run_dir, p)
        if isinstance(result, str):
            data.missing[p["name"]] = result
            continue
        data.episodes[p["env"]] = int(result["episodes"])
        best = result.get("best")
        scored = [(p["label"], result["results"])]
        if isinstance(best, dict) and _finite_results(best.get("results")):
            scored.append((best_row(p["label"]), best["results"]))
        for row, results in scored:
            if row not in data.rows:
                data.rows.append(row)
            for noise, r in results.items():
                if noise not in data.noise[p["env"]]:
                    data.noise[p["env"]].append(noise)
                for metric in METRICS:
                    data.scores.setdefault((p["env"], noise, row, metric), {})[
                        int(p["seed"])] = float(r[f"{metric}_mean"])
    return data


def _finite_results(results: Any) -> bool:
    """Whether ``results`` is a non-empty table of finite return and fluctuation means."""
    return isinstance(results, dict) and bool(results) and all(
        isinstance(r, dict) and all(isinstance(r.get(f"{m}_mean"), (int, float)) and
                                    math.isfinite(r[f"{m}_mean"]) for m in METRICS)
        for r in results.values())


def best_row(label: str) -> str:
    """The row of a grid row's best periodic evaluations' policies (``best/``)."""
    return f"{label} (best)"


# -- numbers ------------------------------------------------------------------------------------


def cells(data: SweepData) -> list[tuple[str, str]]:
    """Every (env, noise level) with a result, in grid order."""
    return [(e, n) for e in data.envs for n in data.noise[e]]


def compute(data: SweepData, *, confidence: float = stats.CONFIDENCE,
            n_resamples: int = stats.N_RESAMPLES, seed: int = 0) -> dict[str, Any]:
    """Every number of the report: summaries per cell, probabilities of improvement."""
    summaries = []
    for env, noise in cells(data):
        for row in data.rows:
            for metric in METRICS:
                sample = data.sample(env, noise, row, metric)
                if not sample:
                    continue
                s = stats.summarize(sample, confidence=confidence, n_resamples=n_resamples,
                                    seed=seed)
                summaries.append({"env": env, "noise": noise, "method": row, "metric": metric,
                                  **s.to_dict()})
    poi = []
    base = data.baseline
    if base is not None and base in data.rows:
        for row in data.rows:
            if row == base:
                continue
            for metric in METRICS:
                pairs = []
                for env, noise in cells(data):
                    x, y = (data.sample(env, noise, row, metric),
                            data.sample(env, noise, base, metric))
                    if not x or not y:
                        continue
                    pairs.append((x, y))
                    p, lo, hi = stats.poi_ci([(x, y)], higher_is_better=HIGHER_IS_BETTER[
                        metric], confidence=confidence, n_resamples=n_resamples, seed=seed)
                    pv = stats.permutation_p_value(x, y, higher_is_better=HIGHER_IS_BETTER[
                        metric], seed=seed)
                    poi.append({"env": env, "noise": noise, "method": row, "baseline": base,
                                "metric": metric, "poi": p, "ci_low": lo, "ci_high": hi,
                                "p_value": pv, "n": len(x), "n_baseline": len(y)})
                if len(pairs) > 1:
                    p, lo, hi = stats.poi_ci(pairs, higher_is_better=HIGHER_IS_BETTER[metric],
                                             confidence=confidence, n_resamples=n_resamples,
                                             seed=seed)
                    poi.append({"env": "all", "noise": "all", "method": row, "baseline": base,
                                "metric": metric, "poi": p, "ci_low": lo, "ci_high": hi,
                                "n": sum(len(x) for x, _ in pairs),
                                "n_baseline": sum(len(y) for _, y in pairs)})
    return {"name": data.name, "baseline": base, "confidence": confidence,
            "n_resamples": n_resamples, "bootstrap_seed": seed, "envs": data.envs,
            "methods": data.rows, "noise": data.noise, "episodes": data.episodes,
            "summaries": summaries, "probability_of_improvement": poi,
            "missing": data.missing}


# -- Markdown -----------------------------------------------------------------------------------


def _num(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    a = abs(x)
    if a >= 100:
        return f"{x:.1f}"
    if a >= 1:
        return f"{x:.2f}"
    if a >= 1e-3:
        return f"{x:.3g}" if a >= 0.01 else f"{x:.2g}"
    return f"{x:.2e}"


def _layout(data: SweepData) -> list[tuple[str, list[tuple[str, str, str]]]]:
    """Tables as (title suffix, columns [(column label, env, noise)])."""
    if len(data.envs) > 1 and all(len(data.noise[e]) == 1 for e in data.envs):
        return [("", [(e, e, data.noise[e][0]) for e in data.envs])]
    return [(f" on {e}", [(f"noise {n}", e, n) for n in data.noise[e]])
            for e in data.envs if data.noise[e]]


def markdown(data: SweepData, numbers: dict[str, Any], figures: dict[str, list[str]]) -> str:
    """The report as Markdown (figures given as paths relative to the report)."""
    by = {(s["env"], s["noise"], s["method"], s["metric"]): s for s in numbers["summaries"]}
    conf = f"{numbers['confidence'] * 100:g} %"
    lines = [f"# Sweep report: {data.name}", ""]
    n_points = sum(len(v) for v in data.run_dirs.values())
    seeds = sorted({len(v) for v in data.run_dirs.values()})
    per = str(seeds[0]) if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
    methods = [r for r in data.rows if r not in {best_row(q) for q in data.rows}]
    lines.append(f"{n_points} runs: {len(methods)} methods x {len(data.envs)} env(s) x {per} "
                 f"seed{'s' if seeds != [1] else ''}; baseline: "
                 f"{numbers['baseline'] or 'none'}.")
    if data.missing:
        lines += ["", f"**{len(data.missing)} run(s) left out** of every number below (not "
                      f"finished, or results that are not the point's own and complete):", ""]
        lines += [f"- `{name}`: {why}" for name, why in sorted(data.missing.items())]
    for metric in METRICS:
        for suffix, cols in _layout(data):
            header = "| method | " + " | ".join(c[0] for c in cols) + " |"
            rule = "|---" * (len(cols) + 1) + "|"
            best = {}
            for _, env, noise in cols:
                vals = [(by[(env, noise, r, metric)]["iqm"], r) for r in data.rows
                        if (env, noise, r, metric) in by]
                if vals:
                    pick = max if HIGHER_IS_BETTER[metric] else min
                    best[(env, noise)] = pick(vals)[1]
            iqm_rows, mean_rows = [], []
            for r in data.rows:
                a, b = [], []
                for _, env, noise in cols:
                    s = by.get((env, noise, r, metric))
                    if s is None:
                        a.append("-")
                        b.append("-")
                        continue
                    v = _num(s["iqm"])
                    if best.get((env, noise)) == r:
                        v = f"**{v}**"
                    ci = f" [{_num(s['ci_low'])}, {_num(s['ci_high'])}]" \
                        if math.isfinite(s["ci_low"]) else ""
                    rng = ", range" if s.get("interval") == "range" else ""
                    a.append(f"{v}{ci} (n={s['n']}{rng})")
                    b.append(f"{_num(s['mean'])} ± {_num(s['std'])}")
                iqm_rows.append(f"| {r} | " + " | ".join(a) + " |")
                mean_rows.append(f"| {r} | " + " | ".join(b) + " |")
            lines += ["", f"## {METRIC_TITLES[metric]}{suffix}", "", header, rule, *iqm_rows,
                      "", f"*Interquartile mean over seeds (n) of each run's mean over its "
                          f"evaluation episodes, with its {conf} percentile bootstrap "
                          f"confidence interval ({numbers['n_resamples']} resamples, seed "
                          f"{numbers['bootstrap_seed']}) from {stats.MIN_CI_N} seeds on; "
                          f"below (cells marked 'range') the bracket is the range [min, max] "
                          f"of the n scores, which is what that bootstrap gives there, not a "
                          f"confidence interval; bold: the best IQM.*",
                      "", header, rule, *mean_rows, "",
                      "*Mean ± standard deviation (population, ddof 0) over seeds of the same "
                      "per-run scores, for comparison with papers' tables.*"]
    poi = numbers["probability_of_improvement"]
    if poi:
        keys = list(dict.fromkeys((p["env"], p["noise"]) for p in poi))
        for metric in METRICS:
            sign = ">" if HIGHER_IS_BETTER[metric] else "<"
            lines += ["", f"## Probability of improvement over {numbers['baseline']}: {metric}",
                      "", "| method | " + " | ".join(
                          "all cells" if e == "all" else
                          (f"{_short(e)} {n}" if len(data.envs) > 1 else f"noise {n}")
                          for e, n in keys) + " |", "|---" * (len(keys) + 1) + "|"]
            for r in data.rows:
                if r == numbers["baseline"]:
                    continue
                got = {(p["env"], p["noise"]): p for p in poi
                       if p["method"] == r and p["metric"] == metric}
                cells_ = []
                for k in keys:
                    p = got.get(k)
                    if p is None:
                        cells_.append("-")
                        continue
                    ci = f" [{p['ci_low']:.2f}, {p['ci_high']:.2f}]" \
                        if math.isfinite(p["ci_low"]) else ""
                    pv = f", p {p['p_value']:.3g}" if math.isfinite(p.get("p_value", math.nan)) \
                        else ""
                    cells_.append(f"{p['poi']:.2f}{ci}{pv}")
                lines.append(f"| {r} | " + " | ".join(cells_) + " |")
            lines += ["", f"*P(X {sign} Y): the probability that a run X of the method has a "
                          f"{'higher' if sign == '>' else 'lower'} {metric} than a run Y of "
                          f"{numbers['baseline']} (ties count 1/2; 0.5 = no difference), with "
                          f"its {conf} bootstrap CI; 'all cells' averages over every env and "
                          f"noise level, resampling each cell's seeds separately (stratified "
                          f"bootstrap; Agarwal et al. 2021). p: the one-sided permutation "
                          f"p-value of the method's mean {metric} being "
                          f"{'higher' if sign == '>' else 'lower'} than {numbers['baseline']}'s "
                          f"(exact over every split of the seeds; 3 against 3 seeds cannot go "
                          f"below 0.05).*"]
    for title, key in (("Return vs fluctuation (Pareto front)", "pareto"),
                       ("Return and fluctuation vs noise level", "noise"),
                       ("Learning curves", "learning"),
                       ("Evaluation curves (eval.csv)", "eval")):
        if figures.get(key):
            lines += ["", f"## {title}", ""]
            lines += [f"![{key} {i}]({f})" for i, f in enumerate(figures[key])]
    return "\n".join(lines) + "\n"


def _short(env: str) -> str:
    return env.split("/")[-1]


# -- CSV / JSON ---------------------------------------------------------------------------------


CSV_COLUMNS = ("table", "env", "noise", "method", "metric", "n", "iqm", "ci_low", "ci_high",
               "interval", "mean", "std", "baseline", "poi", "p_value", "n_baseline")


def to_csv(numbers: dict[str, Any]) -> str:
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for s in numbers["summaries"]:
        w.writerow({"table": "summary", **s})
    for p in numbers["probability_of_improvement"]:
        w.writerow({"table": "probability_of_improvement", **p})
    return out.getvalue()


def to_json(numbers: dict[str, Any]) -> str:
    def clean(o: Any) -> Any:
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, list):
            return [clean(v) for v in o]
        return o

    return json.dumps(clean(numbers), indent=1) + "\n"


# -- figures ------------------------------------------------------------------------------------


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the (fluctuation, return) points no other point beats in both (lower
    fluctuation, higher return), sorted by fluctuation.

    >>> pareto_front([(0.1, -10.0), (0.2, -5.0), (0.3, -8.0)])
    [0, 1]
    """
    front = []
    for i, (f, r) in enumerate(points):
        dominated = any((f2 <= f and r2 >= r) and (f2 < f or r2 > r)
                        for j, (f2, r2) in enumerate(points) if j != i)
        if not dominated:
            front.append(i)
    return sorted(front, key=lambda i: points[i][0])


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _err(s: dict[str, Any]) -> tuple[float, float]:
    if not math.isfinite(s["ci_low"]):
        return 0.0, 0.0
    return s["iqm"] - s["ci_low"], s["ci_high"] - s["iqm"]


def _noise_x(labels: Sequence[str]) -> tuple[list[float], bool]:
    try:
        return [float(n) for n in labels], True
    except ValueError:
        return list(range(len(labels))), False


def draw_figures(data: SweepData, numbers: dict[str, Any], fig_dir: Path) -> dict[str, list[Path]]:
    """Write the PNGs; returns their paths by kind (pareto, noise, learning, eval)."""
    plt = _plt()
    fig_dir.mkdir(parents=True, exist_ok=True)
    by = {(s["env"], s["noise"], s["method"], s["metric"]): s for s in numbers["summaries"]}
    style = styles(data.rows)  # one colour per actor / method in every figure (colors.py)
    out: dict[str, list[Path]] = {"pareto": [], "noise": [], "learning": [], "eval": []}
    conf = f"{numbers['confidence'] * 100:g} %"
    for env in data.envs:
        levels = data.noise[env]
        if not levels:
            continue
        slug = "".join(c if c.isalnum() or c in "-." else "-" for c in _short(env))
        fig, axes = plt.subplots(1, len(levels), figsize=(4.2 * len(levels), 3.8), squeeze=False,
                                 layout="constrained")
        for ax, noise in zip(axes[0], levels, strict=True):
            pts, names = [], []
            for r in data.rows:
                ret, flu = by.get((env, noise, r, "return")), by.get((env, noise, r,
                                                                       "fluctuation"))
                if ret is None or flu is None:
                    continue
                ax.errorbar(flu["iqm"], ret["iqm"], xerr=np.array(_err(flu))[:, None],
                            yerr=np.array(_err(ret))[:, None], fmt=style[r].marker, capsize=3,
                            color=style[r].color, label=r)
                pts.append((flu["iqm"], ret["iqm"]))
                names.append(r)
            front = pareto_front(pts)
            if len(front) > 1:
                ax.plot([pts[i][0] for i in front], [pts[i][1] for i in front], ":",
                        color="0.4", lw=1.2, label="Pareto front")
            ax.set_title(f"noise {noise}")
            ax.set_xlabel(AXIS_LABELS["fluctuation"] + " (IQM)")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(AXIS_LABELS["return"] + " (IQM)")
        axes[0][-1].legend(fontsize=7)
        fig.suptitle(f"{_short(env)}: IQM over seeds, {conf} bootstrap CI whiskers "
                     f"(the range below {stats.MIN_CI_N} seeds)")
        path = fig_dir / f"pareto_{slug}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        out["pareto"].append(path)

        if len(levels) > 1:
            x, numeric = _noise_x(levels)
            fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
            for ax, metric in zip(axes, METRICS, strict=True):
                for r in data.rows:
                    ss = [by.get((env, n, r, metric)) for n in levels]
                    xs = [xv for xv, s in zip(x, ss, strict=True) if s is not None]
                    ss = [s for s in ss if s is not None]
                    if not ss:
                        continue
                    y = np.array([s["iqm"] for s in ss])
                    ax.plot(xs, y, color=style[r].color, ls=style[r].linestyle,
                            marker=style[r].marker, label=r)
                    lo = np.array([s["ci_low"] for s in ss])
                    hi = np.array([s["ci_high"] for s in ss])
                    if np.all(np.isfinite(lo)):
                        ax.fill_between(xs, lo, hi, color=style[r].color, alpha=0.2)
                ax.set_ylabel(AXIS_LABELS[metric] + " (IQM)")
                ax.set_xlabel(NOISE_LABEL)
                if not numeric:
                    ax.set_xticks(x, levels)
                ax.grid(alpha=0.3)
            axes[1].legend(fontsize=7)
            fig.suptitle(f"{_short(env)}: IQM over seeds, {conf} bootstrap CI bands (the "
                         f"range below {stats.MIN_CI_N} seeds)")
            path = fig_dir / f"noise_{slug}.png"
            fig.savefig(path, dpi=110, bbox_inches="tight")
            plt.close(fig)
            out["noise"].append(path)

        for source, key in (("train", "learning"), ("eval", "eval")):
            curves = {r: learning_curves(data.run_dirs.get((env, r), []), source=source)
                      for r in data.rows}
            if all(c is None for c in curves.values()):
                continue
            fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
            draw_curves(axes, curves, style, confidence=numbers["confidence"], source=source)
            what = "training episodes (moving mean of 10)" if source == "train" else \
                "periodic evaluations (eval.csv)"
            fig.suptitle(f"{_short(env)}: {what}, IQM over seeds, {conf} bootstrap band "
                         f"(about the range below {stats.MIN_CI_N} seeds)")
            path = fig_dir / f"{key}_{slug}.png"
            fig.savefig(path, dpi=110, bbox_inches="tight")
            plt.close(fig)
            out[key].append(path)
    return out


def write_report(sweep_dir: str | Path, *, fmt: str = "md", out: str | Path | None = None,
                 baseline: str | None = None, confidence: float = stats.CONFIDENCE,
                 n_resamples: int = stats.N_RESAMPLES, seed: int = 0,
                 figures: bool = True) -> Path:
    """Write the report of ``sweep_dir`` (``fmt``: ``md`` with its figures, ``csv`` or
    ``json``) to ``out`` (default ``SWEEP_DIR/report/report.<fmt>``); returns the path.

    ValueError when nothing can be reported (no evaluated point, an unknown baseline row).
    """
    sweep_dir = Path(sweep_dir)
    if fmt not in ("md", "csv", "json"):
        raise ValueError(f"format must be md, csv or json, got {fmt!r}")
    data = load_sweep(sweep_dir)
    if baseline is not None:
        if baseline not in data.rows:
            raise ValueError(f"--baseline {baseline!r} is not a row; rows: {data.rows}")
        data.baseline = baseline
    if not data.scores:
        raise ValueError(f"no point of {sweep_dir} has an evaluation yet")
    numbers = compute(data, confidence=confidence, n_resamples=n_resamples, seed=seed)
    path = Path(out) if out is not None else sweep_dir / "report" / f"report.{fmt}"
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "csv":
        text = to_csv(numbers)
    elif fmt == "json":
        text = to_json(numbers)
    else:
        figs: dict[str, list[str]] = {}
        if figures:
            paths = draw_figures(data, numbers, path.parent / "figures")
            figs = {k: [str(p.relative_to(path.parent)) for p in v] for k, v in paths.items()}
        text = markdown(data, numbers, figs)
    path.write_text(text)
    return path
