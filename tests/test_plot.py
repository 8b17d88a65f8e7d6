"""Learning curves of any runs (agents.analysis.curves, python -m agents.plot) and the sweep
report's evaluation curves, on hand-made run directories."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.analysis import curves, report
from agents.plot import main as plot_main

ENV = "SmoothGym/DoubleIntegrator-v0"


def make_run(root: Path, name: str, *, seed: int, actor: str = "mlp",
             methods: tuple[str, ...] = (), evals: bool = True) -> Path:
    """A run directory: config.json, progress.csv (return -200 + 10 k + seed at step
    200 (k + 1)) and eval.csv (return -100 + 5 j + seed at step 500 (j + 1))."""
    run = root / name
    run.mkdir(parents=True)
    config = {"env": ENV, "actor": actor, "seed": seed,
              "methods": [{"name": m, "options": {}} for m in methods]}
    (run / "config.json").write_text(json.dumps(config))
    lines = ["step,episode,return,length,terminated,fluctuation"]
    lines += [f"{200 * (k + 1)},{k + 1},{-200 + 10 * k + seed},200,0,{0.5 - 0.01 * k}"
              for k in range(10)]
    (run / "progress.csv").write_text("\n".join(lines) + "\n")
    if evals:
        lines = ["step,return_mean,return_std,fluctuation_mean,fluctuation_std,episodes,best"]
        lines += [f"{500 * (j + 1)},{-100 + 5 * j + seed},1,{0.3 - 0.01 * j},0.01,5,0"
                  for j in range(4)]
        (run / "eval.csv").write_text("\n".join(lines) + "\n")
    return run


@pytest.fixture
def runs(tmp_path: Path) -> Path:
    for seed in range(3):
        make_run(tmp_path / "mlp", f"s{seed}", seed=seed)
        make_run(tmp_path / "caps", f"s{seed}", seed=seed, actor="lipsnet-l",
                 methods=("caps",))
    return tmp_path


def test_runs_are_found_and_grouped_by_network_and_methods(runs: Path) -> None:
    groups = curves.group_runs([runs / "mlp", runs / "caps"])
    assert [(g.env, g.label, len(g.run_dirs)) for g in groups] == \
        [(ENV, "mlp", 3), (ENV, "lipsnet-l+caps", 3)]
    assert curves.run_label({"actor": "mlp", "methods": [{"name": "lipsnet++"}]}) == "lipsnet++"
    relabelled = curves.group_runs([runs / "mlp", runs / "caps"], ["a", "a"])
    assert [(g.label, len(g.run_dirs)) for g in relabelled] == [("a", 6)]


def test_eval_curves_are_the_eval_rows_interpolated(runs: Path) -> None:
    dirs = curves.find_runs(runs / "mlp")
    grid, per_seed = curves.learning_curves(dirs, points=7, source="eval")
    assert (grid[0], grid[-1]) == (500, 2000)  # from the first evaluation to the last
    # linear in the step: -100 + 5 (step / 500 - 1) + seed
    want = np.array([[-100 + 5 * (g / 500 - 1) + s for g in grid] for s in range(3)])
    np.testing.assert_allclose(per_seed["return"], want)
    mid, lo, hi = curves.band(per_seed["return"], confidence=0.95)
    np.testing.assert_allclose(mid, want.mean(axis=0))  # three seeds: IQM = mean
    assert np.all(lo <= mid) and np.all(mid <= hi)


def test_the_command_line_writes_the_figure(runs: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "figs" / "curves.png"
    assert plot_main([str(runs / "mlp"), str(runs / "caps"), "--out", str(out)]) == 0
    assert out.stat().st_size > 5000
    printed = capsys.readouterr().out
    assert "2 curve(s) of 6 run(s)" in printed and "lipsnet-l+caps: 3 run(s)" in printed
    assert plot_main([str(runs), "--eval", "--out", str(tmp_path / "e.svg")]) == 0
    assert (tmp_path / "e.svg").read_text().startswith("<?xml")


@pytest.mark.parametrize(("args", "message"), [
    (["{nowhere}"], "no such directory"),
    (["{empty}"], "holds no run"),
    (["{runs}/mlp", "--labels", "a", "b"], "2 label(s) for 1 run"),
    (["{noeval}", "--eval"], "no run has rows in eval.csv (runs write it with --eval-every"),
    (["{runs}/mlp", "--window", "0"], "--window must be >= 1"),
    (["{runs}/mlp", "--out", "{runs}"], "is a directory"),
])
def test_bad_arguments_exit_2(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                              args: list[str], message: str) -> None:
    (tmp_path / "empty").mkdir()
    make_run(tmp_path / "noeval", "s0", seed=0, evals=False)
    subs = {"nowhere": str(tmp_path / "nowhere"), "empty": str(tmp_path / "empty"),
            "runs": str(runs), "noeval": str(tmp_path / "noeval")}
    out = ["--out", str(tmp_path / "x.png")] if "--out" not in args else []
    with pytest.raises(SystemExit) as info:
        plot_main([a.format(**subs) for a in args] + out)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def _sweep(root: Path) -> Path:
    """A sweep of the hand-made runs (sweep.json and each point's sweep_eval.json)."""
    points = []
    for i, run in enumerate(sorted(root.glob("*/s*"))):
        label = run.parent.name
        name = f"{label}-{run.name}"
        run.rename(root / name)
        protocol = {"episodes": 2, "obs_noise": [0]}
        points.append({"index": i, "name": name, "env": ENV, "label": label,
                       "seed": int(run.name[1:]), "eval": protocol})
        result = {"0": {"return_mean": -1.0 - i, "fluctuation_mean": 0.1 * i}}
        (root / name / "sweep_eval.json").write_text(json.dumps(
            {"episodes": 2, "protocol": protocol, "results": result, "point": name}))
        (root / name / "status.json").write_text(json.dumps({"state": "done"}))
    (root / "sweep.json").write_text(json.dumps({"name": "hand", "baseline": "mlp",
                                                 "points": points}))
    return root


def test_the_report_draws_eval_curves_and_counts_seeds(runs: Path) -> None:
    sweep = _sweep(runs)
    data = report.load_sweep(sweep)
    numbers = report.compute(data, n_resamples=200)
    paths = report.draw_figures(data, numbers, sweep / "figs")
    assert [p.name for p in paths["eval"]] == ["eval_DoubleIntegrator-v0.png"]
    md = report.markdown(data, numbers, {"eval": ["figs/eval_DoubleIntegrator-v0.png"]})
    assert "6 runs: 2 methods x 1 env(s) x 3 seeds; baseline: mlp." in md
    assert "## Evaluation curves (eval.csv)" in md
