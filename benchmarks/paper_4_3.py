"""Paper section 4.3 (tables 3-6, figure 11): TD3 on DeepMind Control, in the paper's layout.

The grids run through the sweep runner, one spec per task and noise setting
(``benchmarks/sweeps/dmc_{reacher,cartpole}_{noise,clean}.toml``: TD3, table 13, trained and
evaluated with table 15's noise or without noise); this script prints what is specific to the
paper::

    python benchmarks/paper_4_3.py table runs/sweeps/dmc_reacher_noise runs/sweeps/dmc_reacher_clean
    python benchmarks/paper_4_3.py seeds runs/sweeps/dmc_reacher_noise --above 800
    python benchmarks/paper_4_3.py figure runs/sweeps/dmc_*_noise --out fig11.png
    python benchmarks/paper_4_3.py landscape MLP_RUN LIPSNET_L_RUN --out fig10.png
    python benchmarks/paper_4_3.py ktrace runs/sweeps/dmc_reacher_clean --json k.json --out k.png

``table`` prints one table per task and training setting: rows = (evaluation noise, actor),
the final and the best (``best/``) policies, our IQM [95 % CI] and mean ± std over seeds
(``agents.analysis.stats``, as ``agents.report``) beside the paper's mean ± std where the
setting is the paper's (trained and evaluated with table 15's noise: tables 5 and 6; trained
and evaluated without noise: tables 3 and 4; and for the rows of appendix I's and J's grids,
``dmc_cartpole_reward_penalty.toml`` and ``dmc_reacher_mlp_sn.toml``, tables 16 and 18).
``seeds`` prints the same runs seed by seed (at the evaluation noise of the training setting,
final or ``--best`` policies; ``--above R`` adds how many episodes returned more than R), which
an IQM over five seeds can hide: four stuck seeds and one that learned.
``figure`` draws figure 11's layout from the
grids trained with noise (evaluated with it): per task, each actor's IQM return and
fluctuation ratio with its interval, beside the paper's means (tables 5 and 6). Scores per
run: means over its evaluation episodes of the episode return (sum of the 1000 rewards) and
of the fluctuation ratio (eq. 3, over the first 500 steps on cartpole and reacher, as the
paper scored them: table 4's note). ``landscape`` draws figure 10 for trained reacher runs:
the first action component ``a_1`` over the first two observations ``x_1, x_2`` (the joint
angles, over [-pi, pi]: the paper does not give its range) with the others fixed at
``[0.1, 0.1, 0, 0]``, the paper's probe, and prints the 90th and 99th percentiles of each
surface's slope ``|grad a_1|`` per radian (finite differences on the 101 x 101 grid).
``ktrace`` draws the LipsNet runs' K over training from their ``progress.csv``, a panel per
grid, prints each run's first and last K, and with ``--json`` keeps the traces, which
``ktrace --from-json`` draws again without the runs (:mod:`agents.analysis.k_traces`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.analysis.colors import color_of
from agents.analysis.k_traces import add_ktrace_parser, ktrace_command
from agents.analysis.paper_tables import (
    FOOTNOTE,
    describe,
    emit,
    load,
    missing_lines,
    paper_actor,
    seed_table,
    table,
    task_sweeps,
)

IDS = {"cartpole": "SmoothGym/CartpoleSwingup-v0", "reacher": "SmoothGym/ReacherEasy-v0",
       "cheetah": "SmoothGym/CheetahRun-v0", "walker": "SmoothGym/WalkerWalk-v0"}
TASKS = {v: k for k, v in IDS.items()}
ACTORS = ("mlp", "lipsnet-l", "lipsnet-g")
DIGITS = {"return": 1, "fluctuation": 3}
#: Paper tables 3-6 (TD3, mean ± std over 5 rounds of the best policies): setting -> task ->
#: actor -> (return, fluctuation ratio); "clean": tables 3 / 4, "noise": tables 5 / 6.
PAPER = {
    "clean": {
        "cartpole": {"mlp": ("805 ± 0.8", "0.04 ± 0.00"), "lipsnet-l": ("831 ± 0.9", "0.01 ± 0.00"),
                     "lipsnet-g": ("691 ± 1.0", "0.08 ± 0.00")},
        "reacher": {"mlp": ("981 ± 10", "2.07 ± 0.60"), "lipsnet-l": ("983 ± 10", "0.01 ± 0.00"),
                    "lipsnet-g": ("979 ± 11", "0.13 ± 0.24")},
        "cheetah": {"mlp": ("816 ± 30", "1.08 ± 0.02"), "lipsnet-l": ("822 ± 4", "0.94 ± 0.01"),
                    "lipsnet-g": ("702 ± 10", "0.92 ± 0.01")},
        "walker": {"mlp": ("926 ± 12", "1.89 ± 0.02"), "lipsnet-l": ("945 ± 13", "0.93 ± 0.01"),
                   "lipsnet-g": ("956 ± 20", "1.25 ± 0.02")},
    },
    "noise": {
        "cartpole": {"mlp": ("763 ± 9", "0.58 ± 0.03"), "lipsnet-l": ("823 ± 6", "0.17 ± 0.01"),
                     "lipsnet-g": ("517 ± 41", "0.75 ± 0.09")},
        "reacher": {"mlp": ("972 ± 25", "2.41 ± 0.28"), "lipsnet-l": ("978 ± 17", "0.04 ± 0.03"),
                    "lipsnet-g": ("973 ± 18", "0.04 ± 0.00")},
        "cheetah": {"mlp": ("813 ± 29", "1.13 ± 0.02"), "lipsnet-l": ("818 ± 11", "1.08 ± 0.01"),
                    "lipsnet-g": ("680 ± 7", "1.00 ± 0.01")},
        "walker": {"mlp": ("911 ± 26", "2.02 ± 0.03"), "lipsnet-l": ("929 ± 11", "1.21 ± 0.01"),
                   "lipsnet-g": ("942 ± 15", "1.68 ± 0.01")},
    },
}


#: Appendix I's table 16 (cartpole, no noise: the action-rate reward penalty) and appendix J's
#: table 18 (reacher, no noise: MLP-SN's per-layer norms), by the rows of
#: ``benchmarks/sweeps/dmc_cartpole_reward_penalty.toml`` and ``dmc_reacher_mlp_sn.toml``;
#: their MLP and LipsNet rows are tables 3 and 4's.
APPENDIX = {
    "cartpole": {"action-penalty alpha=0.01": ("825 ± 0.5", "0.27 ± 0.01"),
                 "action-penalty alpha=0.1": ("819 ± 0.8", "0.21 ± 0.01"),
                 "action-penalty alpha=1": ("13 ± 0.5", "0.02 ± 0.00")},
    "reacher": {"mlp-sn 5.0": ("760 ± 381", "0.01 ± 0.00"),
                "mlp-sn 5.5": ("831 ± 102", "0.01 ± 0.00"),
                "mlp-sn 5.8": ("954 ± 10", "0.08 ± 0.05"),
                "mlp-sn 6.0": ("967 ± 28", "0.13 ± 0.08")},
}
APPENDIX_TABLES = {"cartpole": "16", "reacher": "18"}


def setting(train_noise: object) -> str:
    """``"noise"`` for the grids trained with table 15's noise, ``"clean"`` without noise."""
    return "clean" if train_noise in (0, 0.0, None) else "noise"


def trained_how(train_noise: object) -> str:
    """How a grid was trained, in words: ``"with table 15's noise"`` or ``"without noise"``."""
    return "with table 15's noise" if setting(train_noise) == "noise" else "without noise"


def paper_for(env: str, train_noise: object
              ) -> Callable[[str, float | None], tuple[str, str] | None]:
    """The paper's cell for (actor, evaluation noise) where the setting is the paper's: trained
    and evaluated with table 15's noise (``"paper"``, whose :func:`noise_value` is None), or
    trained and evaluated without noise; None elsewhere."""
    trained = setting(train_noise)
    task = TASKS.get(env, "")
    cells = {**PAPER[trained].get(task, {}),
             **(APPENDIX.get(task, {}) if trained == "clean" else {})}

    def cell(actor: str, noise: float | None) -> tuple[str, str] | None:
        evaluated = "noise" if noise is None else "clean" if noise == 0 else "other"
        return cells.get(actor) if evaluated == trained else None

    return cell


def report(sweep_dirs: list[Path]) -> str:
    """The section 4.3 tables of every sweep directory, as Markdown."""
    lines: list[str] = []
    for sweep, groups in task_sweeps(sweep_dirs, list(IDS.values())):
        lines += missing_lines(sweep)
        for group in groups:
            trained = trained_how(group.train_noise)
            tables = "5 and 6" if setting(group.train_noise) == "noise" else "3 and 4"
            task = TASKS[group.env]
            if tables == "3 and 4" and set(group.actors) & set(APPENDIX.get(task, {})):
                tables += f"; table {APPENDIX_TABLES[task]}"
            lines += [f"### TD3 on {group.env} ({TASKS[group.env]}), trained {trained} "
                      f"(paper tables {tables})", "", describe(sweep, group), "",
                      *table(sweep, group, actors=ACTORS,
                             paper=paper_for(group.env, group.train_noise), digits=DIGITS),
                      ""]
    lines += [FOOTNOTE, "", "*Paper: tables 3-6 (TD3, mean ± std over 5 rounds of the best "
                            "policies), and tables 16 and 18 (appendices I and J) for their "
                            "rows; its cells stand beside ours where the setting is the "
                            "paper's (evaluation noise 'paper' for the grids trained with it, "
                            "0 for those trained without).*"]
    return "\n".join(lines) + "\n"


def seeds(sweep_dirs: list[Path], best: bool = False, above: float | None = None) -> str:
    """Every sweep directory's runs seed by seed, at the evaluation noise of their training
    setting (table 15's noise, ``"paper"``, for the grids trained with it; 0 for the others), as
    Markdown (:func:`agents.analysis.paper_tables.seed_table`)."""
    lines: list[str] = []
    for sweep, groups in task_sweeps(sweep_dirs, list(IDS.values())):
        lines += missing_lines(sweep)
        for group in groups:
            noise = "paper" if setting(group.train_noise) == "noise" else "0"
            if noise not in sweep.data.noise.get(group.env, []):
                raise ValueError(f"{sweep.path}: no evaluation at noise {noise} on {group.env}")
            lines += [f"### {group.env} ({TASKS[group.env]}), trained and evaluated "
                      f"{trained_how(group.train_noise)}: "
                      f"the {'best/' if best else 'final'} policies seed by seed", "",
                      *seed_table(sweep, group, noise, digits=DIGITS, best=best, above=above),
                      ""]
    return "\n".join(lines)


def figure(sweep_dirs: list[Path], out: Path, best: bool = False) -> None:
    """Figure 11's layout: per task, each actor's IQM (bars, with the interval) of return and
    fluctuation ratio under table 15's noise, and the paper's means (black marks)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells: dict[tuple[str, str], dict[str, object]] = {}  # (task, actor) -> metric -> summary
    for sweep_dir in sweep_dirs:
        sweep = load(sweep_dir)
        for group in sweep.groups:
            if group.env not in TASKS or setting(group.train_noise) != "noise":
                continue
            for actor in ACTORS:
                if actor in group.actors:
                    cells[(TASKS[group.env], actor)] = {
                        m: sweep.summary(group, actor, "paper", m, best)
                        for m in ("return", "fluctuation")}
    tasks = [t for t in IDS if any((t, a) in cells for a in ACTORS)]
    if not tasks:
        raise ValueError("no grid trained with table 15's noise among the sweep directories")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
    width = 0.8 / len(ACTORS)
    for ax, (metric, label) in zip(axes, (("return", "total average return"),
                                          ("fluctuation", "action fluctuation ratio")),
                                   strict=True):
        for j, actor in enumerate(ACTORS):
            xs = np.arange(len(tasks)) + (j - (len(ACTORS) - 1) / 2) * width
            labelled = False  # an actor's first bar names it (a task may lack the actor)
            for x, task in zip(xs, tasks, strict=True):
                s = cells.get((task, actor), {}).get(metric)
                if s is not None:
                    err = [[s.iqm - s.ci_low], [s.ci_high - s.iqm]] \
                        if np.isfinite(s.ci_low) else None
                    ax.bar(x, s.iqm, width, yerr=err, capsize=3, color=color_of(actor),
                           label=None if labelled else actor)
                    labelled = True
                paper = PAPER["noise"][task][paper_actor(actor)][metric == "fluctuation"]
                ax.plot(x, float(paper.split(" ±")[0]), "k_", ms=14, mew=2,
                        label="paper (mean)" if (j, task) == (0, tasks[0]) else None)
        ax.set_xticks(np.arange(len(tasks)), tasks)
        ax.set_ylabel(label)
        ax.set_title(f"{label}, with noise ({'best' if best else 'final'} policies)")
    axes[0].legend(fontsize=8)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


#: Figure 10's probe: the reacher observation [x_1, x_2, 0.1, 0.1, 0, 0].
LANDSCAPE_REST = (0.1, 0.1, 0.0, 0.0)


def landscape_grid(policy: Callable[..., object], n: int = 101, span: float = np.pi
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x_1, x_2, a_1)`` on an ``n`` x ``n`` grid over [-span, span]^2 (one batched call of
    the env-unit ``policy``), the other observations at :data:`LANDSCAPE_REST`."""
    axis = np.linspace(-span, span, n)
    x1, x2 = np.meshgrid(axis, axis, indexing="ij")
    obs = np.column_stack([x1.ravel(), x2.ravel(),
                           np.tile(np.asarray(LANDSCAPE_REST), (x1.size, 1))])
    actions = np.asarray(policy(obs.astype(np.float32)))
    return x1, x2, actions[:, 0].reshape(x1.shape)


def landscape_slopes(x1: np.ndarray, x2: np.ndarray, a1: np.ndarray,
                     quantiles: tuple[float, ...] = (0.9, 0.99)) -> list[float]:
    """Quantiles over a :func:`landscape_grid` slice of ``|grad a_1|`` per radian (central
    differences inside, one-sided at the edges: ``np.gradient``): how sharply the action turns
    on the steepest tenth and hundredth of the probe's plane, the number figure 10 shows as a
    picture. Quantiles, not the maximum: a step's largest difference grows with the grid's
    resolution, its 99th percentile hardly (at 101, 401 and 1601 points per axis)."""
    d1, d2 = np.gradient(a1, x1[:, 0], x2[0, :])
    return [float(q) for q in np.quantile(np.hypot(d1, d2), quantiles)]


def landscape_title(run: Mapping[str, Any]) -> str:
    """A panel's title: the network, its K_init when it has one (figure 10 is compared across
    K_init on the 4.3 page), and the seed."""
    k_init = (run.get("actor_options") or {}).get("k_init")
    k = f" (K_init {k_init:g})" if k_init is not None else ""
    return f"{run.get('network') or run.get('actor')}{k}, seed {run.get('seed')}"


def landscape(run_dirs: list[Path], out: Path, n: int = 101) -> str:
    """Figure 10's layout: one surface of ``a_1(x_1, x_2)`` per reacher run (its actor named);
    returns a Markdown table of each surface's :func:`landscape_slopes`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.runs.evaluate import load_policy

    loaded = []
    for run_dir in run_dirs:
        policy, run = load_policy(run_dir)
        if run.get("env") != IDS["reacher"]:
            raise ValueError(f"{run_dir} trained on {run.get('env')}, not {IDS['reacher']}")
        loaded.append((policy, run))
    rows = ["| run | slope of a_1, 90th percentile (1/rad) | 99th percentile (1/rad) |",
            "|---|---|---|"]
    cols = min(len(loaded), 2)  # two per row: four panels in one row are too small to read
    rows_of_panels = -(-len(loaded) // cols)
    fig = plt.figure(figsize=(5.5 * cols, 4.4 * rows_of_panels), layout="constrained")
    for i, (policy, run) in enumerate(loaded):
        x1, x2, a1 = landscape_grid(policy, n)
        ax = fig.add_subplot(rows_of_panels, cols, i + 1, projection="3d")
        ax.plot_surface(x1, x2, a1, cmap="viridis", linewidth=0)
        ax.set_xlabel("x_1 (rad)")
        ax.set_ylabel("x_2 (rad)")
        ax.set_zlabel("a_1: shoulder command (no unit, [-1, 1])")
        title = landscape_title(run)
        ax.set_title(title)
        p90, p99 = landscape_slopes(x1, x2, a1)
        rows.append(f"| {title} | {p90:.2f} | {p99:.2f} |")
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return "\n".join(rows) + "\n"


def k_title(sweep: str, env: str) -> str:
    """A ``ktrace`` panel's title from the grid's name, ``dmc_TASK_{noise,clean}[_VARIANT]``:
    the task, its training noise (:func:`trained_how`) and the variant."""
    task = TASKS.get(env, env)
    for part, train_noise in (("_noise", "paper"), ("_clean", 0)):
        if part in sweep:
            variant = sweep.split(part, 1)[1].strip("_").replace("_", " ")
            return f"{task} {trained_how(train_noise)}" + (f": {variant}" if variant else "")
    return f"{task}: {sweep}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("table", help="print the paper-format tables of sweep directories")
    t.add_argument("sweep_dirs", type=Path, nargs="+", metavar="SWEEP_DIR")
    t.add_argument("--out", type=Path, help="write the Markdown here (default: stdout)")
    d = sub.add_parser("seeds", help="the runs' scores seed by seed")
    d.add_argument("sweep_dirs", type=Path, nargs="+", metavar="SWEEP_DIR")
    d.add_argument("--best", action="store_true", help="the best/ policies, not the final")
    d.add_argument("--above", type=float, metavar="R",
                   help="also count each run's episodes with a return above R")
    d.add_argument("--out", type=Path, help="write the Markdown here (default: stdout)")
    f = sub.add_parser("figure", help="figure 11's layout from the grids trained with noise")
    f.add_argument("sweep_dirs", type=Path, nargs="+", metavar="SWEEP_DIR")
    f.add_argument("--out", type=Path, required=True, help="the PNG to write")
    f.add_argument("--best", action="store_true", help="the best/ policies, not the final")
    g = sub.add_parser("landscape", help="figure 10's layout from trained reacher runs")
    g.add_argument("run_dirs", type=Path, nargs="+", metavar="RUN_DIR")
    g.add_argument("--out", type=Path, required=True, help="the PNG to write")
    add_ktrace_parser(sub)
    args = ap.parse_args(argv)
    try:
        if args.command == "ktrace":
            print(ktrace_command(args, k_title), end="")
            return 0
        if args.command == "landscape":
            print(landscape(args.run_dirs, args.out), end="")
            return 0
        if args.command == "figure":
            figure(args.sweep_dirs, args.out, args.best)
            return 0
        text = seeds(args.sweep_dirs, args.best, args.above) if args.command == "seeds" \
            else report(args.sweep_dirs)
    except ValueError as exc:
        ap.exit(2, f"{ap.prog}: error: {exc}\n")
    emit(text, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
