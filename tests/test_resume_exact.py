"""Resume is exact for every file a run writes, the evaluation curve and ``best/`` included:
the evaluation clock continues where the checkpoint left it, and a deleted or damaged
``progress.csv`` / ``eval.csv`` is refused rather than silently restarted."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest
import torch

from agents.runs.checkpoint import POLICY_FORMAT, load_file
from agents.train import main as train_main

DI = "SmoothGym/DoubleIntegrator-v0"
TINY = ["--env", DI, "--random-steps", "100", "--learning-starts", "100", "--buffer-size",
        "1000", "--actor-hidden", "8", "--critic-hidden", "8", "--checkpoint-every", "100",
        "--eval-every", "200", "--eval-episodes", "1", "--no-progress", "--no-tensorboard"]
TIMING = ("steps_per_s", "time_s")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("exact") / "whole"
    assert train_main([*TINY, "--total-steps", "600", "--out", str(out)]) == 0
    return out


def test_an_extended_run_evaluates_on_the_uninterrupted_clock(uninterrupted: Path,
                                                              tmp_path: Path) -> None:
    out = tmp_path / "extended"
    assert train_main([*TINY, "--total-steps", "300", "--out", str(out)]) == 0
    assert train_main(["--resume", str(out), "--total-steps", "600", "--no-progress",
                       "--no-tensorboard"]) == 0
    assert [r["step"] for r in _rows(out / "eval.csv")] == ["200", "400", "600"]
    assert _rows(out / "eval.csv") == _rows(uninterrupted / "eval.csv")
    assert _rows(out / "progress.csv") == _rows(uninterrupted / "progress.csv")
    mine, theirs = (load_file(d / "best" / "policy.pt", POLICY_FORMAT)
                    for d in (out, uninterrupted))
    assert mine["step"] == theirs["step"]
    assert all(torch.equal(mine["actor"][k], theirs["actor"][k]) for k in theirs["actor"])


@pytest.mark.parametrize("damage", ["deleted", "garbage", "cut"])
@pytest.mark.parametrize("name", ["progress.csv", "eval.csv"])
def test_a_lost_log_is_refused_not_restarted(uninterrupted: Path, tmp_path: Path, name: str,
                                             damage: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = Path(shutil.copytree(uninterrupted, tmp_path / "run"))
    path = out / name
    if damage == "deleted":
        path.unlink()
    elif damage == "garbage":
        path.write_bytes(b"\x00\xffnot,a,log\n1,2\n")
    else:  # the first data rows gone: fewer rows than the checkpoint's records
        lines = path.read_text().splitlines(keepends=True)
        path.write_text(lines[0] + "".join(lines[3:]))
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(SystemExit) as exit_:
        train_main(["--resume", str(out), "--total-steps", "800", "--no-progress",
                    "--no-tensorboard"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"{name} holds" in err and "complete rows up to the checkpoint's step 600" in err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def _actor(run_dir: Path) -> dict[str, torch.Tensor]:
    return load_file(run_dir / "policy.pt", POLICY_FORMAT)["actor"]


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a)


MODEL_BASED = ["--env", DI, "--algo", "infadp", "--learning-starts", "8", "--buffer-size",
               "1000", "--actor-hidden", "8", "--critic-hidden", "8", "--checkpoint-every",
               "1000", "--eval-episodes", "0", "--no-progress", "--no-tensorboard"]


@pytest.mark.parametrize("first, schedule, changes", [
    (448, "constant", []),  # train_freq 8 divides 448: exact
    (450, "constant", ["cut to 2 env steps (train_freq 8) and 1 update(s)"]),
    (448, "linear", ["linear learning-rate schedule decayed toward step 448 until step 448"]),
])
def test_a_model_based_extension_records_exactly_what_it_changes(
        tmp_path: Path, first: int, schedule: str, changes: list[str]) -> None:
    import json
    import warnings

    args = [*MODEL_BASED, "--lr-schedule", schedule]
    whole, part = tmp_path / "whole", tmp_path / "part"
    total = 2 * first
    assert train_main([*args, "--total-steps", str(total), "--out", str(whole)]) == 0
    assert train_main([*args, "--total-steps", str(first), "--out", str(part)]) == 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert train_main(["--resume", str(part), "--total-steps", str(total),
                           "--no-progress", "--no-tensorboard"]) == 0
    (ext,) = json.loads((part / "config.json").read_text())["extensions"]
    assert (ext["step"], ext["from_total_steps"], ext["to_total_steps"]) == (first, first,
                                                                              total)
    assert ext["exact"] is (not changes) and len(ext["changes"]) == len(changes)
    for want, got in zip(changes, ext["changes"], strict=True):
        assert want in got
    assert any("not the run trained" in str(w.message) for w in caught) is bool(changes)
    assert _same(_actor(part), _actor(whole)) is (not changes)  # the record tells the truth
