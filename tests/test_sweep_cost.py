"""benchmarks/sweep_cost.py: the tasks it reads from a sweep's files and the rate it computes."""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
DI = "SmoothGym/DoubleIntegrator-v0"


@pytest.fixture
def cost(monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    return importlib.import_module("sweep_cost")


def point(sweep: Path, name: str, seed: int, status: dict[str, Any]) -> None:
    """A point directory as the sweep leaves it: ``point.json`` and ``status.json``."""
    d = sweep / name
    d.mkdir(parents=True)
    options = {"env": DI, "total_steps": 5000, "seed": seed, "actor_hidden": [8],
               "critic_hidden": [8]}
    (d / "point.json").write_text(json.dumps({"name": name, "label": "mlp", "options": options}))
    (d / "status.json").write_text(json.dumps(status))


def test_tasks_and_wall_rate_from_the_status_files(tmp_path: Path, cost: Any) -> None:
    """A resumed population of 2 counts its last attempt's steps over its seconds; a point
    trained alone is its own task; a running point and a population with a member gone are
    left out."""
    pop = ["p0", "p1"]
    done = {"state": "done", "population": pop, "resumed_from": 1000, "train_s": 10.0}
    point(tmp_path, "p0", 0, done)
    point(tmp_path, "p1", 1, done)
    point(tmp_path, "single", 2, {"state": "done", "train_s": 4.0})
    point(tmp_path, "running", 3, {"state": "running"})
    point(tmp_path, "q0", 4, {"state": "done", "population": ["q0", "q-gone"], "train_s": 1.0})

    tasks = cost.populations(tmp_path)
    assert [[d.name for d in t] for t in tasks] == [["p0", "p1"], ["single"]]
    assert cost.wall_rate(tasks[0]) == (2 * 4000 / 10.0, 10.0 / 3600, 4000)
    assert cost.wall_rate(tasks[1]) == (5000 / 4.0, 4.0 / 3600, 5000)


def test_the_table_measures_each_task(tmp_path: Path, cost: Any,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """End to end on a tiny run: one row per task, its ratio the estimate's rate over the run's."""
    point(tmp_path, "single", 0, {"state": "done", "train_s": 5000.0})  # 1 step per second
    assert cost.main([str(tmp_path), "--steps", "20"]) == 0
    row = [line for line in capsys.readouterr().out.splitlines()
           if line.startswith(f"| {tmp_path.name} |")]
    assert len(row) == 1
    cells = [c.strip() for c in row[0].strip("|").split("|")]
    assert cells[1:5] == ["mlp", "1", "5000", "1.39"] and cells[5] == "1"
    assert float(cells[7]) == pytest.approx(float(cells[6]), rel=0.01)


def test_bad_arguments_fail_early(tmp_path: Path, cost: Any) -> None:
    with pytest.raises(SystemExit):
        cost.main([str(tmp_path / "missing")])
    with pytest.raises(SystemExit):
        cost.main([str(tmp_path), "--steps", "0"])


def test_the_pages_cost_rows_are_the_committed_runs(cost: Any) -> None:
    """The run side of results-paper-4.3.md's cost table (steps, wall hours, wall rate) is what
    the committed status files give; the estimate's side is a measurement of its day."""
    page = (REPO / "docs" / "results-paper-4.3.md").read_text()
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in page.splitlines()
            if line.startswith("| dmc_") and line.count("|") == 9]
    assert len(rows) >= 14
    for sweep, label, members, steps, hours, rate, _, _ in rows:
        tasks = {cost.point(t[0])["label"]: t
                 for t in cost.populations(REPO / "docs" / "results" / "dmc_4_3" / sweep)}
        run, wall_h, timed = cost.wall_rate(tasks[label])
        assert (members, steps, hours, rate) == \
            (str(len(tasks[label])), str(timed), f"{wall_h:.2f}", f"{run:.0f}")
