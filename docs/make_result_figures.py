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
- ``paper43_fig11.png`` and ``paper43_fig10_reacher.png`` (results-paper-4.3.md):
  ``benchmarks/paper_4_3.py figure`` of ``docs/results/dmc_4_3/dmc_{cartpole,reacher}_noise`` and
  ``landscape`` of the page's seed-0 zoo entries of reacher with noise (the MLP and
  LipsNet-L at K_init 50, 5 and 1: their saved actors);
- ``paper43_reacher_{k_init,learning_starts,clean}.png`` (results-paper-4.3.md):
  ``agents.plot --eval`` of the reacher runs' evaluation curves (with noise: the MLP and
  LipsNet-L at K_init 50, 5 and 1; both with updates from transition 1000 and from 25 000;
  without noise), ``docs/results/dmc_4_3/dmc_reacher_*/*/eval.csv``, and
  ``paper43_cartpole_{noise,clean}.png``, the same of ``dmc_cartpole_{noise,clean}``;
- ``paper43_k_traces.png`` (results-paper-4.3.md, the LipsNet runs' K over training):
  ``benchmarks/paper_4_3.py ktrace --from-json`` of ``docs/results/dmc_4_3/*/k_traces.json``.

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
#: Section 4.3's actors (tables 3-6), in the paper's order.
ACTORS = ("mlp", "lipsnet-g", "lipsnet-l")
#: The section 4.3 grids whose LipsNet runs' K traces are kept, in the page's order.
K_TRACES = [str(RESULTS / "dmc_4_3" / grid / "k_traces.json") for grid in (
    "dmc_reacher_noise", "dmc_reacher_noise_k_init", "dmc_reacher_noise_lipsnet_g_k_init",
    "dmc_reacher_noise_learning_starts",
    "dmc_reacher_clean", "dmc_cartpole_noise", "dmc_cartpole_clean")]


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


def eval_curves(rows: dict[str, tuple[str, str]], out: str,
                env: str = "SmoothGym/ReacherEasy-v0") -> None:
    """``agents.plot --eval`` of committed runs of ``env``: the IQM of their periodic
    evaluations over seeds with its 95 % band, one curve per ``label -> (grid, glob)``, the
    grid's runs under ``docs/results/dmc_4_3/``."""
    from agents.analysis.curves import RunGroup, plot_runs

    groups = [RunGroup(env, label,
                       sorted((RESULTS / "dmc_4_3" / grid).glob(pattern)))
              for label, (grid, pattern) in rows.items()]
    plot_runs(groups, FIGURES / out, source="eval")


def reacher_curves() -> None:
    """Section 4.3's reacher curves: with noise, the MLP and LipsNet-L at table 13's K_init 50
    and at K_init 5 and 1; the same with updates from the end of the random steps; and
    without noise."""
    mlp, lipsnet_l = ("dmc_reacher_noise", "*__mlp__s*"), ("dmc_reacher_noise", "*__lipsnet-l__s*")
    eval_curves({"mlp": mlp, "lipsnet-l K_init 50": lipsnet_l,
                 "lipsnet-l K_init 5": ("dmc_reacher_noise_k_init", "*__lipsnet-l-k-init-5__s*"),
                 "lipsnet-l K_init 1": ("dmc_reacher_noise_k_init", "*__lipsnet-l-k-init-1__s*")},
                "paper43_reacher_k_init.png")
    later = "dmc_reacher_noise_learning_starts"
    eval_curves({"mlp": mlp, "mlp learning_starts=25000": (later, "*__mlp-learning-starts*"),
                 "lipsnet-l": lipsnet_l,
                 "lipsnet-l learning_starts=25000": (later, "*__lipsnet-l-learning-starts*")},
                "paper43_reacher_learning_starts.png")
    eval_curves({actor: ("dmc_reacher_clean", f"*__{actor}__s*") for actor in ACTORS},
                "paper43_reacher_clean.png")


def cartpole_curves() -> None:
    """Section 4.3's cartpole curves: each actor trained with noise, and without."""
    for noise in ("noise", "clean"):
        eval_curves({actor: (f"dmc_cartpole_{noise}", f"*__{actor}__s*") for actor in ACTORS},
                    f"paper43_cartpole_{noise}.png", env="SmoothGym/CartpoleSwingup-v0")


def run(*argv: str) -> None:
    subprocess.run([sys.executable, *argv], cwd=REPO, check=True)


def main() -> None:
    actors()
    dmc_budget_pilot()
    reacher_curves()
    cartpole_curves()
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
    run("benchmarks/paper_4_3.py", "figure",
        *(str(RESULTS / "dmc_4_3" / grid) for grid in ("dmc_cartpole_noise", "dmc_reacher_noise")),
        "--out", str(FIGURES / "paper43_fig11.png"))
    zoo = REPO / "agents" / "model_zoo"
    landscapes = ("mlp", "lipsnet-l", "lipsnet-l-k-init-5", "lipsnet-l-k-init-1")
    run("benchmarks/paper_4_3.py", "landscape",
        *(str(zoo / f"dmc-reacher-noise-td3-250k-{name}-s0") for name in landscapes),
        "--out", str(FIGURES / "paper43_fig10_reacher.png"))
    run("benchmarks/paper_4_3.py", "ktrace", "--from-json", *K_TRACES,
        "--out", str(FIGURES / "paper43_k_traces.png"))
    print(f"wrote the figures under {FIGURES}")


if __name__ == "__main__":
    main()
