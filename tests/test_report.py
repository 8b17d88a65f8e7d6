"""agents.report on a hand-made sweep directory: every number against a hand computation."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.analysis import report, stats
from agents.report import main as report_main
from agents.sweep.state import copy_results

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
            {"episodes": 2, "protocol": PROTOCOL, "results": results, "point": name}))
        (run_dir / "status.json").write_text(json.dumps({"state": "done"}))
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
    assert "1 run(s) left out" in md and "RuntimeError: boom" in md


def test_copied_results_report_the_same_numbers_without_the_runs(tmp_path: Path) -> None:
    """--copy-results keeps the small files only (no progress.csv here), of the finished points
    only, and the copy reports every number of the sweep."""
    sweep_dir = make_sweep(tmp_path / "sweep", missing=("mlp", 1))
    for run_dir in sweep_dir.iterdir():
        if run_dir.is_dir():
            (run_dir / "policy.pt").write_bytes(b"weights")
    dest = tmp_path / "committed"
    assert report_main([str(sweep_dir), "--copy-results", str(dest)]) == 0
    copied = sorted(p.name for p in dest.iterdir() if p.is_dir())
    assert len(copied) == len(SCORES) - 1 and not any("__mlp__s1__" in n for n in copied)
    assert {f.name for f in (dest / copied[0]).iterdir()} == {"status.json", "sweep_eval.json"}
    original, copy = report.load_sweep(sweep_dir), report.load_sweep(dest)
    assert copy.rows == original.rows and copy.noise == original.noise
    # the failed point was not copied: the copy lists it as not run
    assert list(copy.missing.values()) == ["not run"]
    assert report.compute(copy, n_resamples=200)["summaries"] == \
        report.compute(original, n_resamples=200)["summaries"]
    with pytest.raises(ValueError, match="holds no sweep"):
        copy_results(tmp_path / "nowhere", tmp_path / "x")
    with pytest.raises(ValueError, match="dest must differ"):
        copy_results(sweep_dir, sweep_dir)


def test_copied_results_keep_the_finished_lipsnet_runs_k_traces(tmp_path: Path) -> None:
    """--copy-results also keeps the K over training of the LipsNet runs it copies (not of a
    run that failed), which the paper scripts' ktrace draws; without LipsNet runs, none."""
    from agents.analysis.k_traces import TRACES_FILE

    sweep_dir = make_sweep(tmp_path / "sweep", missing=("lipsnet-l", 1))
    for run_dir in sweep_dir.glob("*__lipsnet-l__*"):
        seed = int(run_dir.name.split("__s")[1][0])
        rows = ["step,episode,return,k_mean"] + [f"{1000 * k},{k},-1.0,{50 - k - seed}"
                                                 for k in range(1, 6)]
        (run_dir / "progress.csv").write_text("\n".join(rows) + "\n")
    dest = tmp_path / "committed"
    assert report_main([str(sweep_dir), "--copy-results", str(dest)]) == 0
    traces = json.loads((dest / TRACES_FILE).read_text())
    assert [(t["label"], t["seed"]) for t in traces] == [("lipsnet-l", 0), ("lipsnet-l", 2)]
    # every 2000 steps (the first row at or past 0, 2000, 4000) and the last
    assert traces[1]["step"] == [1000, 2000, 4000, 5000]
    assert traces[1]["k"] == [47.0, 46.0, 44.0, 43.0]
    plain = make_sweep(tmp_path / "plain")
    assert report_main([str(plain), "--copy-results", str(tmp_path / "plain_copy")]) == 0
    assert not (tmp_path / "plain_copy" / TRACES_FILE).exists()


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


def _point_dir(sweep_dir: Path, row: str, seed: int) -> Path:
    return next(sweep_dir.glob(f"*__{row}__s{seed}__*"))


def _edit_eval(run_dir: Path, change: Any) -> None:
    path = run_dir / "sweep_eval.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


#: A damage done to point (mlp, 1) and what the report must say about it.
DAMAGES = {
    "empty results": (lambda d: _edit_eval(d, lambda e: e.update(results={})),
                      "malformed: .*has no results"),
    "a noise level missing": (lambda d: _edit_eval(d, lambda e: e["results"].pop("0.1")),
                              r"malformed: .*noise levels \['0'\]"),
    "copied from another point": (
        lambda d: _edit_eval(d, lambda e: e.update(point="DoubleIntegrator-v0__mlp__s0__x")),
        "mismatch: .*results of point 'DoubleIntegrator-v0__mlp__s0__x'"),
    "failed after its evaluation": (
        lambda d: (d / "status.json").write_text('{"state": "failed", "error": "E: x"}'),
        "failed: E: x"),
    "interrupted": (lambda d: (d / "status.json").write_text('{"state": "interrupted"}'),
                    "^interrupted$"),
    "a NaN score": (lambda d: (d / "sweep_eval.json").write_text(
        (d / "sweep_eval.json").read_text().replace("-120.0", "NaN")),
        "malformed: .*sweep_eval.json: not valid JSON .*NaN is not a number"),
    "a missing key": (lambda d: _edit_eval(d, lambda e: e["results"]["0"].pop("return_mean")),
                      r"malformed: .*results\['0'\] has no finite return_mean \(None\)"),
    "a list where a table belongs": (
        lambda d: _edit_eval(d, lambda e: e["results"].update({"0": [1, 2]})),
        r"malformed: .*results\['0'\] is not a table"),
    "invalid JSON": (lambda d: (d / "sweep_eval.json").write_text("{"),
                     "malformed: .*sweep_eval.json: not valid JSON"),
    "unfinished": (lambda d: _edit_eval(d, lambda e: e.update(step=450, total_steps=600,
                                                             finished=False)),
                   "unfinished: .*step 450 of 600"),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_point_counts_only_when_finished_and_its_results_are_its_own(
        tmp_path: Path, damage: str) -> None:
    """Each damage leaves (mlp, 1) out with its reason; the cell has n = 2 and the mean of the
    other two seeds; the report lists it and is written without a traceback."""
    sweep_dir = make_sweep(tmp_path)
    damage_fn, why = DAMAGES[damage]
    damage_fn(_point_dir(sweep_dir, "mlp", 1))
    data = report.load_sweep(sweep_dir)
    assert len(data.missing) == 1
    (name, reason), = data.missing.items()
    assert "__mlp__s1__" in name and re.search(why, reason), reason
    s = next(s for s in report.compute(data, n_resamples=200)["summaries"]
             if (s["method"], s["noise"], s["metric"]) == ("mlp", "0", "return"))
    assert s["n"] == 2 and s["mean"] == pytest.approx(-90.0)
    assert report_main([str(sweep_dir), "--resamples", "200", "--no-figures"]) == 0
    md = (sweep_dir / "report" / "report.md").read_text()
    assert f"- `{name}`: {reason}" in md and "(n=2, range)" in md


def test_results_of_another_configuration_are_left_out(tmp_path: Path) -> None:
    sweep_dir = make_sweep(tmp_path)
    sweep = json.loads((sweep_dir / "sweep.json").read_text())
    for p in sweep["points"]:
        p["config_hash"] = "a" * 16
        _edit_eval(sweep_dir / p["name"], lambda e: e.update(config_hash="a" * 16))
    (sweep_dir / "sweep.json").write_text(json.dumps(sweep))
    assert not report.load_sweep(sweep_dir).missing
    _edit_eval(_point_dir(sweep_dir, "same", 2), lambda e: e.update(config_hash="b" * 16))
    (reason,) = report.load_sweep(sweep_dir).missing.values()
    assert reason.startswith("mismatch:") and "config hash 'bbbbbbbbbbbbbbbb'" in reason


@pytest.mark.parametrize("text, why", [
    ("{", "not valid JSON"), ("[]", "not a JSON object"), ('{"name": "x"}', "no list of points"),
    ('{"points": {}}', "no list of points"), ('{"points": [[1]]}', "point 0 is not a table"),
    ('{"points": [{"name": "a"}]}', "point 0 is not a table"),
])
def test_a_malformed_sweep_json_is_one_line_naming_it(
        tmp_path: Path, text: str, why: str, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "sweep.json").write_text(text)
    with pytest.raises(SystemExit) as exit_:
        report_main([str(tmp_path)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(tmp_path / "sweep.json") in err and why in err
