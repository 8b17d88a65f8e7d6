"""agents.report on a hand-made sweep directory: every number against a hand computation."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from agents.analysis import report, stats
from agents.report import main as report_main

ENV = "SmoothGym/DoubleIntegrator-v0"
#: (row, seed) -> {noise: (return, fluctuation)}: per-run means over episodes.
SCORES = {
    ("mlp", 0): {"0": (-100.0, 0.30), "0.1": (-110.0, 0.40)},
    ("mlp", 1): {"0": (-120.0, 0.20), "0.1": (-130.0, 0.50)},
    ("mlp", 2): {"0": (-80.0, 0.25), "0.1": (-90.0, 0.45)},
    ("lipsnet-l", 0): {"0": (-90.0, 0.10), "0.1": (-95.0, 0.15)},
    ("lipsnet-l", 1): {"0": (-95.0, 0.12), "0.1": (-99.0, 0.16)},
    ("lipsnet-l", 2): {"0": (-85.0, 0.11), "0.1": (-91.0, 0.17)},
    ("same", 0): {"0": (-100.0, 0.30), "0.1": (-110.0, 0.40)},
    ("same", 1): {"0": (-120.0, 0.20), "0.1": (-130.0, 0.50)},
    ("same", 2): {"0": (-80.0, 0.25), "0.1": (-90.0, 0.45)},
}
PROTOCOL = {"episodes": 2, "obs_noise": [0, 0.1]}


def make_sweep(root: Path, *, missing: tuple[str, int] | None = None) -> Path:
    points = []
    for i, ((row, seed), per_noise) in enumerate(SCORES.items()):
        name = f"DoubleIntegrator-v0__{row}__s{seed}__{i:010d}"
        points.append({"index": i, "name": name, "key": f"{i:010d}", "env": ENV, "label": row,
                       "seed": seed, "axes": {}, "options": {}, "eval": PROTOCOL})
        run_dir = root / name
        run_dir.mkdir(parents=True)
        if (row, seed) == missing:
            (run_dir / "status.json").write_text(json.dumps({"state": "failed",
                                                             "error": "RuntimeError: boom"}))
            continue
        results = {n: {"return_mean": r, "fluctuation_mean": f, "returns": [r, r],
                       "fluctuations": [f, f]} for n, (r, f) in per_noise.items()}
        (run_dir / "sweep_eval.json").write_text(json.dumps(
            {"episodes": 2, "protocol": PROTOCOL, "results": results}))
        steps = np.arange(200, 2001, 200)
        lines = ["step,episode,return,length,terminated,fluctuation"]
        lines += [f"{s},{k + 1},{-200 + 10 * k + seed},200,0,{0.5 - 0.01 * k}"
                  for k, s in enumerate(steps)]
        (run_dir / "progress.csv").write_text("\n".join(lines) + "\n")
    (root / "sweep.json").write_text(json.dumps({"name": "hand", "baseline": "mlp",
                                                 "points": points}))
    return root


def values(row: str, noise: str, k: int) -> list[float]:
    return [SCORES[(row, s)][noise][k] for s in range(3)]


def test_numbers_match_hand_computations(tmp_path: Path) -> None:
    data = report.load_sweep(make_sweep(tmp_path))
    assert data.rows == ["mlp", "lipsnet-l", "same"] and data.noise[ENV] == ["0", "0.1"]
    numbers = report.compute(data, n_resamples=500)
    by = {(s["noise"], s["method"], s["metric"]): s for s in numbers["summaries"]}
    s = by[("0", "mlp", "return")]
    assert s["n"] == 3
    assert s["iqm"] == pytest.approx(-100.0)  # three seeds: IQM = mean
    assert s["mean"] == pytest.approx(-100.0)
    assert s["std"] == pytest.approx(np.sqrt((0 + 400 + 400) / 3))
    assert -120.0 <= s["ci_low"] <= s["iqm"] <= s["ci_high"] <= -80.0
    poi = {(p["noise"], p["method"], p["metric"]): p for p in
           numbers["probability_of_improvement"]}
    # identical to the baseline: exactly one half in both metrics, per cell and overall
    for noise in ("0", "0.1", "all"):
        for metric in ("return", "fluctuation"):
            assert poi[(noise, "same", metric)]["poi"] == 0.5
    # lipsnet-l's fluctuation is below every mlp seed's: P(lower) = 1; return by hand
    assert poi[("0.1", "lipsnet-l", "fluctuation")]["poi"] == 1.0
    x, y = values("lipsnet-l", "0", 0), values("mlp", "0", 0)
    hand = np.mean([[1.0 if a > b else 0.5 if a == b else 0.0 for b in y] for a in x])
    assert poi[("0", "lipsnet-l", "return")]["poi"] == pytest.approx(hand)
    assert ("0", "mlp", "return") not in poi  # no row against itself


def test_markdown_csv_and_json_hold_the_same_numbers(tmp_path: Path) -> None:
    sweep_dir = make_sweep(tmp_path)
    assert report_main([str(sweep_dir), "--resamples", "200", "--no-figures"]) == 0
    md = (sweep_dir / "report" / "report.md").read_text()
    for row in ("| mlp |", "| lipsnet-l |", "| same |"):
        assert row in md
    assert "Interquartile mean over seeds" in md and "Mean ± standard deviation" in md
    assert "Probability of improvement over mlp: fluctuation" in md
    assert "| noise 0 | noise 0.1 |" in md
    assert report_main([str(sweep_dir), "--format", "csv", "--resamples", "200"]) == 0
    assert report_main([str(sweep_dir), "--format", "json", "--resamples", "200"]) == 0
    rows = list(csv.DictReader(io.StringIO((sweep_dir / "report" / "report.csv").read_text())))
    data = json.loads((sweep_dir / "report" / "report.json").read_text())
    assert len([r for r in rows if r["table"] == "summary"]) == len(data["summaries"]) == \
        3 * 2 * 2
    for s in data["summaries"]:  # every IQM shown in the Markdown, at its precision
        assert report._num(s["iqm"]) in md
    r = next(r for r in rows if (r["method"], r["noise"], r["metric"]) ==
             ("lipsnet-l", "0", "fluctuation"))
    assert float(r["iqm"]) == pytest.approx(stats.iqm(values("lipsnet-l", "0", 1)))


def test_missing_runs_are_listed_and_left_out(tmp_path: Path) -> None:
    sweep_dir = make_sweep(tmp_path, missing=("mlp", 1))
    data = report.load_sweep(sweep_dir)
    assert list(data.missing.values()) == ["failed: RuntimeError: boom"]
    numbers = report.compute(data, n_resamples=200)
    s = next(s for s in numbers["summaries"] if (s["method"], s["noise"], s["metric"]) ==
             ("mlp", "0", "return"))
    assert s["n"] == 2 and s["mean"] == pytest.approx(-90.0)
    md = report.markdown(data, numbers, {})
    assert "1 run(s) without results" in md and "RuntimeError: boom" in md


def test_figures_are_written(tmp_path: Path) -> None:
    sweep_dir = make_sweep(tmp_path)
    data = report.load_sweep(sweep_dir)
    numbers = report.compute(data, n_resamples=200)
    paths = report.draw_figures(data, numbers, tmp_path / "figs")
    assert [len(paths[k]) for k in ("pareto", "noise", "learning")] == [1, 1, 1]
    assert all(p.stat().st_size > 1000 for v in paths.values() for p in v)


def test_learning_curves_interpolate_the_moving_mean(tmp_path: Path) -> None:
    make_sweep(tmp_path)
    dirs = sorted(tmp_path.glob("*__mlp__*"))
    grid, curves = report.learning_curves(dirs, points=10, window=1)
    assert grid[0] == 0 and grid[-1] == 2000
    ret = curves["return"]
    assert np.isnan(ret[:, 0]).all()  # before the first episode
    # window 1: the episode returns themselves, linear in step: -200 + 10 k + seed
    k = (grid[-1] - 200) / 200
    assert ret[:, -1] == pytest.approx([-200 + 10 * k + s for s in range(3)])


def test_pareto_front() -> None:
    pts = [(0.1, -10.0), (0.2, -5.0), (0.3, -8.0), (0.1, -12.0), (0.05, -20.0)]
    assert report.pareto_front(pts) == [4, 0, 1]


def test_report_of_a_directory_without_a_sweep(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        report_main([str(tmp_path)])
    assert exc.value.code == 2 and "holds no sweep" in capsys.readouterr().err
