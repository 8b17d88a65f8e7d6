"""Draw the results pages' figures again from the data committed beside them.

Run: ``python docs/make_result_figures.py`` (needs the ``report`` extra). No training: each
figure comes from numbers in ``docs/results/``, the arrays its script kept (``.npz``) or the
model zoo's saved actors, with the colours of ``agents.analysis.colors``:

- ``actors_noise.png``, ``actors_pareto.png`` (results-actors.md): ``agents.report``'s noise
  and Pareto figures from its JSON, ``docs/results/actors_double_integrator.json``;
- ``dmc_budget_pilot.png`` (results-paper-4.3.md): ``agents.plot --eval`` of the MLP pilot's
  evaluation curves, ``docs/results/dmc_budget_pilot/*.eval.csv``;
- ``infadp_lqr_ratio.png`` (model_based.md): ``benchmarks/infadp_lqr.py --summary ... --plot``
  of ``docs/results/infadp_lqr_{linear60k,n10_v256}_s*.json``;
- ``paper42_full/*.png`` (results-paper-4.2.md, the paper-budget grid): ``benchmarks/
  paper_figures.py redraw`` of their ``.npz``;
- ``paper42_lipsnet_g_k.png`` (results-paper-4.2.md, LipsNet-G's K over training):
  ``benchmarks/paper_4_2.py ktrace --from-json docs/results/paper_4_2_lipsnet_g/k_traces.json``.
- ``paper43_fig11_reacher.png`` and ``paper43_fig10_reacher.png`` (results-paper-4.3.md):
  ``benchmarks/paper_4_3.py figure`` of ``docs/results/dmc_4_3/dmc_reacher_noise`` and
  ``landscape`` of the page's seed-0 zoo entries of reacher with noise (the MLP and
  LipsNet-L at K_init 50, 5 and 1: their saved actors);
- ``paper43_reacher_k_init.png`` (results-paper-4.3.md): ``agents.plot --eval`` of the
  reacher-with-noise runs' evaluation curves, the MLP and LipsNet-L at K_init 50, 5 and 1,
  ``docs/results/dmc_4_3/dmc_reacher_noise{,_k_init}/*/eval.csv``.

The other figures need the runs or policies they were drawn from (their pages name the
commands): ``learning_sanity.png``, ``actors_rollouts.png``, ``paper41_fig2.png`` and the
section 4.2 pilot's ``paper42_fig14_*.png`` and ``paper42_trajectory_*.png``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

DOCS = Path(__file__).resolve().parent
REPO = DOCS.parent
FIGURES = DOCS / "figures"
RESULTS = DOCS / "results"
#: The paper-budget section 4.2 grid: SPIL with table 10's settings for 25 000 iterations.
PAPER42_SETTING = "paper figure 14's setting (SPIL, table 10, 25 000 iterations)"


def actors() -> None:
    """The report figures of the actor sweep, from the report's numbers."""
    from agents.analysis.report import SweepData, draw_figures

    numbers = json.loads((RESULTS / "actors_double_integrator.json").read_text())
    data = SweepData(numbers["name"], numbers["baseline"], numbers["envs"], numbers["methods"],
                     numbers["noise"])
    with tempfile.TemporaryDirectory() as tmp:
        paths = draw_figures(data, numbers, Path(tmp))
        for kind in ("noise", "pareto"):
            (path,) = paths[kind]
            shutil.copy(path, FIGURES / f"actors_{kind}.png")


def dmc_budget_pilot() -> None:
    """The MLP pilot's evaluation curves: each committed ``eval.csv`` as a run of its env."""
    from agents.analysis.curves import RunGroup, plot_runs

    labels = {"0": "mlp, no noise", "paper": "mlp, table 15 noise"}
    groups: dict[tuple[str, str], RunGroup] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for csv in sorted((RESULTS / "dmc_budget_pilot").glob("*.eval.csv")):
            env, noise = csv.name.split("__")[:2]  # TASK-v0__obs-noise=N__s0__KEY.eval.csv
            run_dir = Path(tmp) / csv.name.removesuffix(".eval.csv")
            run_dir.mkdir()
            shutil.copy(csv, run_dir / "eval.csv")
            label = labels[noise.removeprefix("obs-noise=")]
            group = groups.setdefault((env, label), RunGroup(f"SmoothGym/{env}", label))
            group.run_dirs.append(run_dir)
        plot_runs(list(groups.values()), FIGURES / "dmc_budget_pilot.png", source="eval")


def reacher_k_init() -> None:
    """Section 4.3's reacher with noise: the evaluation curves of the MLP, LipsNet-L at table
    13's K_init 50 and at K_init 5 and 1, from the committed copies of the two grids' runs."""
    from agents.analysis.curves import RunGroup, plot_runs

    grids = RESULTS / "dmc_4_3"
    rows = {"mlp": ("dmc_reacher_noise", "*__mlp__s*"),
            "lipsnet-l K_init 50": ("dmc_reacher_noise", "*__lipsnet-l__s*"),
            "lipsnet-l K_init 5": ("dmc_reacher_noise_k_init", "*__lipsnet-l-k-init-5__s*"),
            "lipsnet-l K_init 1": ("dmc_reacher_noise_k_init", "*__lipsnet-l-k-init-1__s*")}
    groups = [RunGroup("SmoothGym/ReacherEasy-v0", label,
                       sorted((grids / grid).glob(pattern)))
              for label, (grid, pattern) in rows.items()]
    plot_runs(groups, FIGURES / "paper43_reacher_k_init.png", source="eval")


def run(*argv: str) -> None:
    subprocess.run([sys.executable, *argv], cwd=REPO, check=True)


def main() -> None:
    actors()
    dmc_budget_pilot()
    reacher_k_init()
    run("benchmarks/infadp_lqr.py", "--summary",
        *sorted(str(p.relative_to(REPO)) for p in RESULTS.glob("infadp_lqr_linear60k_s*.json")),
        *sorted(str(p.relative_to(REPO)) for p in RESULTS.glob("infadp_lqr_n10_v256_s*.json")),
        "--plot", str(FIGURES / "infadp_lqr_ratio.png"))
    full = FIGURES / "paper42_full"
    run("benchmarks/paper_figures.py", "redraw", *map(str, sorted(full.glob("*.npz"))),
        "--setting", PAPER42_SETTING, "--out", str(full))
    run("benchmarks/paper_4_2.py", "ktrace", "--from-json",
        str(RESULTS / "paper_4_2_lipsnet_g" / "k_traces.json"),
        "--out", str(FIGURES / "paper42_lipsnet_g_k.png"))
    run("benchmarks/paper_4_3.py", "figure", str(RESULTS / "dmc_4_3" / "dmc_reacher_noise"),
        "--out", str(FIGURES / "paper43_fig11_reacher.png"))
    zoo = REPO / "agents" / "model_zoo"
    landscapes = ("mlp", "lipsnet-l", "lipsnet-l-k-init-5", "lipsnet-l-k-init-1")
    run("benchmarks/paper_4_3.py", "landscape",
        *(str(zoo / f"dmc-reacher-noise-td3-250k-{name}-s0") for name in landscapes),
        "--out", str(FIGURES / "paper43_fig10_reacher.png"))
    print(f"wrote the figures under {FIGURES}")


if __name__ == "__main__":
    main()
