"""The LipsNet actors' Lipschitz constant over training, from a sweep's training logs.

Every training run of a LipsNet actor logs its K in ``progress.csv`` (``k_mean``: LipsNet-G's
one global K, LipsNet-L's mean of K(x) over the update's batch); an MLP logs none. Whether a
LipsNet started saturated and never left, or grew its bound to act sharply enough, is read off
that column (paper section 3: K bounds the actor's slope). The training logs stay in ``runs/``;
:func:`k_traces` keeps each run's K every few thousand steps, small enough to commit beside a
results page as JSON (``agents.report --copy-results`` keeps them beside the copied results:
:func:`keep_k_traces`), and :func:`draw_k_traces` draws them again from it. The paper scripts'
``ktrace`` subcommand (:func:`add_ktrace_parser`, :func:`ktrace_command`) does both::

    python benchmarks/paper_4_3.py ktrace runs/sweeps/dmc_reacher_clean --json k.json --out k.png
    python benchmarks/paper_4_3.py ktrace --from-json k.json --out k.png
"""

from __future__ import annotations

import argparse
import csv
import json
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any

from agents.sweep.state import read_sweep

__all__ = ["TRACES_FILE", "add_ktrace_parser", "draw_k_traces", "k_table", "k_traces",
           "keep_k_traces", "ktrace_command"]

#: The traces kept beside a sweep's copied results.
TRACES_FILE = "k_traces.json"
#: The y axis: what ``k_mean`` is for each actor.
K_LABEL = "K (LipsNet-G: its global K; LipsNet-L: batch mean of K(x))"


def k_traces(sweep_dir: str | Path, every: int = 2000,
             names: Collection[str] | None = None) -> list[dict[str, Any]]:
    """``k_mean`` over env steps of every point of a sweep whose ``progress.csv`` logs it
    (finished or not; with ``names``, of those points only): ``{"sweep", "env", "label",
    "seed", "step", "k"}`` per run, the first logged row at or past each multiple of ``every``
    steps and the last row. ValueError if no point has one."""
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    sweep_dir = Path(sweep_dir)
    sweep = read_sweep(sweep_dir)
    traces = []
    for p in sweep["points"]:
        progress = sweep_dir / p["name"] / "progress.csv"
        if (names is not None and p["name"] not in names) or not progress.is_file():
            continue
        steps: list[int] = []
        ks: list[float] = []
        mark, last = 0, None
        with progress.open() as f:
            for row in csv.DictReader(f):
                if not row.get("k_mean"):
                    continue
                last = (int(row["step"]), float(row["k_mean"]))
                if last[0] >= mark:
                    steps.append(last[0])
                    ks.append(last[1])
                    mark = (last[0] // every + 1) * every
        if last is not None and steps[-1] != last[0]:
            steps.append(last[0])
            ks.append(last[1])
        if steps:
            traces.append({"sweep": str(sweep.get("name", sweep_dir.name)), "env": p["env"],
                           "label": p["label"], "seed": p["seed"], "step": steps, "k": ks})
    if not traces:
        raise ValueError(f"{sweep_dir}: no run with a k_mean column in its progress.csv "
                         f"(only the LipsNet actors log one)")
    return traces


def keep_k_traces(sweep_dir: str | Path, dest: str | Path,
                  names: Collection[str] | None = None) -> Path | None:
    """Write :func:`k_traces` of ``sweep_dir`` (its points ``names``) to
    ``dest/k_traces.json``, beside a copy of its results (``agents.report --copy-results``);
    None, and nothing written, if none of those runs logs a K."""
    try:
        traces = k_traces(sweep_dir, names=names)
    except ValueError:
        return None
    path = Path(dest) / TRACES_FILE
    path.write_text(json.dumps(traces) + "\n")
    return path


def k_table(traces: Sequence[dict[str, Any]]) -> str:
    """Each run's K at its first and its last logged step, a Markdown table (a row per
    sweep, env and label; a column per seed): the numbers the figure shows at its ends.

    >>> trace = {"sweep": "grid", "env": "SmoothGym/ReacherEasy-v0", "label": "lipsnet-l",
    ...          "seed": 0, "step": [1000, 250000], "k": [50.21, 9.66]}
    >>> print(k_table([trace]), end="")
    | sweep | env | label | K | seed 0 |
    |---|---|---|---|---|
    | grid | ReacherEasy-v0 | lipsnet-l | first (step) | 50.21 (1,000) |
    | grid | ReacherEasy-v0 | lipsnet-l | last (step) | 9.66 (250,000) |
    """
    seeds = sorted({t["seed"] for t in traces})
    lines = ["| sweep | env | label | K | " + " | ".join(f"seed {s}" for s in seeds) + " |",
             "|---" * (4 + len(seeds)) + "|"]
    rows: dict[tuple[str, str, str], dict[int, dict[str, Any]]] = {}
    for t in traces:
        rows.setdefault((t.get("sweep", ""), t["env"], t["label"]), {})[t["seed"]] = t
    for (sweep, env, label), runs in rows.items():
        for end, i in (("first", 0), ("last", -1)):
            cells = [f"{runs[s]['k'][i]:.2f} ({runs[s]['step'][i]:,})" if s in runs else "-"
                     for s in seeds]
            lines.append(f"| {sweep or '-'} | {env.split('/')[-1]} | {label} | {end} (step) | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def draw_k_traces(traces: Sequence[dict[str, Any]], out: str | Path,
                  title: Callable[[str, str], str] | None = None) -> Path:
    """One panel per (sweep, env): each run's K over env steps, a colour per label and the
    line style of :func:`agents.analysis.colors.styles` where labels share a colour.
    ``title(sweep, env)`` names a panel (default: both). Writes ``out`` (PNG, SVG, PDF)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.analysis.colors import styles

    if not traces:
        raise ValueError("no K traces to draw")
    panels = list(dict.fromkeys((t.get("sweep", ""), t["env"]) for t in traces))
    style = styles(t["label"] for t in traces)
    cols = min(len(panels), 2)
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.6 * cols, 3.9 * rows), squeeze=False,
                             layout="constrained")
    for ax, (sweep, env) in zip(axes.flat, panels, strict=False):  # spare axes hidden below
        seen = set()
        for t in (t for t in traces if (t.get("sweep", ""), t["env"]) == (sweep, env)):
            s = style[t["label"]]
            ax.plot([step / 1e3 for step in t["step"]], t["k"], color=s.color,
                    linestyle=s.linestyle, linewidth=1.2,
                    label=None if t["label"] in seen else t["label"])
            seen.add(t["label"])
        ax.set_title(title(sweep, env) if title else f"{sweep}: {env.split('/')[-1]}",
                     fontsize=10)
        ax.set_xlabel("env steps (thousands)")  # full numbers overlap at 800 000 steps
        ax.set_ylabel(K_LABEL, fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    out = Path(out)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def add_ktrace_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``ktrace`` subcommand of a paper script: ``sub`` is its ``add_subparsers()``."""
    k = sub.add_parser("ktrace", help="the LipsNet actors' K over training (progress.csv): a "
                                      "figure and each run's first and last K")
    k.add_argument("sweep_dirs", type=Path, nargs="*", metavar="SWEEP_DIR")
    k.add_argument("--from-json", type=Path, nargs="+", metavar="JSON",
                   help="draw the traces that --json runs kept, instead of reading sweeps")
    k.add_argument("--json", type=Path, help="also keep the traces here")
    k.add_argument("--every", type=int, default=2000, help="env steps between kept points")
    k.add_argument("--out", type=Path, required=True, help="the figure (png, svg, pdf)")
    return k


def ktrace_command(args: argparse.Namespace,
                   title: Callable[[str, str], str] | None = None) -> str:
    """Run a parsed ``ktrace``: read the sweeps (or ``--from-json``), keep the traces with
    ``--json``, draw ``--out`` and return :func:`k_table` of the traces."""
    if bool(args.sweep_dirs) == bool(args.from_json):
        raise ValueError("give SWEEP_DIR... or --from-json JSON..., not both")
    if args.from_json:
        traces = [t for path in args.from_json for t in json.loads(Path(path).read_text())]
    else:
        traces = [t for d in args.sweep_dirs for t in k_traces(d, args.every)]
    if args.json:
        Path(args.json).write_text(json.dumps(traces) + "\n")
    draw_k_traces(traces, args.out, title)
    return k_table(traces)
