"""Files a user may receive (a run directory, its policy, an export, a sweep) are loaded without
running any code in them, and are refused, with one line naming the file, when they belong to
another run or lead outside their directory (docs/reliability.md, "Shared files").

Each malicious file here is a valid archive with a matching integrity record, so it passes
every damage check: only the weights-only load stands between it and ``open(MARKER, "w")``.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import pytest
import torch

from agents.evaluate import main as evaluate_main
from agents.export import main as export_main
from agents.runs import make_run_config, resume_run
from agents.runs.checkpoint import (
    CHECKPOINT_NAME,
    POLICY_FORMAT,
    POLICY_NAME,
    UnsafeFileError,
    atomic_torch_save,
    load_checkpoint,
    load_file,
)
from agents.runs.evaluate import EvalProtocol, evaluate_run, load_policy
from agents.runs.export import check_torch_export, export_run, load_exported, temp_path
from agents.runs.lifecycle import Run
from agents.train import main as train_main

DI = "SmoothGym/DoubleIntegrator-v0"
TINY = ["--total-steps", "200", "--random-steps", "100", "--learning-starts", "100",
        "--buffer-size", "1000", "--actor-hidden", "8", "--critic-hidden", "8",
        "--no-progress", "--no-tensorboard", "--eval-episodes", "0",
        "--checkpoint-every", "100"]


class Opens:
    """Unpickling this calls ``open(path, "w")``: a marker file appears if any code ran."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self) -> tuple[Any, ...]:
        return (open, (self.path, "w"))


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("hostile") / "run"
    assert train_main(["--env", DI, "--out", str(out), *TINY]) == 0
    return out


@pytest.fixture
def run_copy(trained: Path, tmp_path: Path) -> Path:
    """A fresh copy of the trained run directory (each test may damage its own)."""
    import shutil

    return Path(shutil.copytree(trained, tmp_path / "received"))


def _poison(path: Path, marker: Path) -> None:
    """Rewrite the .pt file at ``path`` with a code-running object beside its records."""
    data = torch.load(path, weights_only=False)
    data["extra"] = Opens(marker)
    atomic_torch_save(data, path)  # with a matching integrity record


# -- malicious pickles ---------------------------------------------------------------------------


def test_a_malicious_policy_is_refused_by_evaluate_and_export(
        run_copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    marker = tmp_path / "MARKER"
    _poison(run_copy / POLICY_NAME, marker)
    with pytest.raises(UnsafeFileError, match="could run code"):
        load_policy(run_copy)
    with pytest.raises(SystemExit) as exit_:
        evaluate_main([str(run_copy), "--episodes", "1"])
    assert exit_.value.code == 2
    with pytest.raises(SystemExit) as exit_:
        export_main([str(run_copy), "--format", "torch", "--out", str(tmp_path / "p.pt2")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"refusing {run_copy / POLICY_NAME}" in err and "Traceback" not in err
    assert not marker.exists()


def test_a_malicious_best_policy_and_checkpoint_are_refused(run_copy: Path,
                                                            tmp_path: Path) -> None:
    marker = tmp_path / "MARKER"
    best = run_copy / "best"
    best.mkdir(exist_ok=True)
    atomic_torch_save({"format": POLICY_FORMAT, "version": 1, "x": Opens(marker)},
                      best / POLICY_NAME)
    with pytest.raises(UnsafeFileError):
        load_file(best / POLICY_NAME, POLICY_FORMAT)
    for name in (CHECKPOINT_NAME, "checkpoint.prev.pt"):
        _poison(run_copy / name, marker)
    with pytest.raises(ValueError, match="could run code"):
        load_checkpoint(run_copy)
    with pytest.raises(ValueError, match="could run code"):
        resume_run(run_copy, {"total_steps": 300}, progress=False, tensorboard=False)
    assert not marker.exists()


def test_a_malicious_torch_export_is_refused(run_copy: Path, tmp_path: Path) -> None:
    """torch.export.load unpickles sample inputs that are not plain tensors: checked first."""
    good = tmp_path / "policy.pt2"
    export_run(run_copy, good, "torch", check=0)
    check_torch_export(good)  # what we write passes
    marker = tmp_path / "MARKER"
    evil = tmp_path / "evil.pt2"
    buf = io.BytesIO()
    torch.save((Opens(marker), {}), buf)
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(evil, "w") as dst:
        for info in src.infolist():
            body = buf.getvalue() if info.filename.endswith("sample_inputs/model.pt") \
                else src.read(info)
            dst.writestr(info.filename, body)
    with pytest.raises(ValueError, match="could run code"):
        load_exported(evil, "torch")
    assert not marker.exists()


def test_an_old_policy_file_still_evaluates(run_copy: Path) -> None:
    """Files of earlier versions: torch's version object in the run record, no config hash,
    step or total: loaded weights-only (the version type is allow-listed), step from the file."""
    from torch.torch_version import TorchVersion

    path = run_copy / POLICY_NAME
    data = load_file(path, POLICY_FORMAT)
    data["run"]["versions"]["torch"] = TorchVersion(torch.__version__)
    for key in ("config_hash", "total_steps"):
        data.pop(key)
    atomic_torch_save(data, path)
    with zipfile.ZipFile(path) as z:  # the file really holds the object, as old ones did
        assert any(b"TorchVersion" in z.read(n) for n in z.namelist() if n.endswith(".pkl"))
    policy, run = load_policy(run_copy)
    assert policy.source is not None and policy.source.step == data["step"] == 200
    assert policy.source.finished is True  # total_steps from the run record
    assert evaluate_run(run_copy, EvalProtocol(episodes=1)).payload["step"] == 200


# -- files that belong to another run ------------------------------------------------------------


def test_a_policy_of_another_run_is_refused(trained: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "other"
    assert train_main(["--env", DI, "--out", str(other), *TINY, "--seed", "1"]) == 0
    import shutil

    here = Path(shutil.copytree(trained, tmp_path / "here"))
    shutil.copy2(other / POLICY_NAME, here / POLICY_NAME)
    with pytest.raises(ValueError, match=r"belongs to another run .*differ in \['seed'\]"):
        load_policy(here)
    with pytest.raises(SystemExit) as exit_:
        export_main([str(here), "--format", "torch", "--out", str(tmp_path / "p.pt2")])
    assert exit_.value.code == 2
    assert "belongs to another run" in capsys.readouterr().err
    policy, _ = load_policy(other)  # the policy is fine in its own run
    assert policy.source is not None and len(policy.source.config_hash) == 16


def test_an_unfinished_run_says_so_in_the_table_json_and_export(tmp_path: Path) -> None:
    config = make_run_config({"env": DI, "total_steps": 400, "random_steps": 100,
                              "learning_starts": 100, "buffer_size": 1000,
                              "actor_hidden": [8], "critic_hidden": [8],
                              "eval_episodes": 0})
    run = Run.start(config, tmp_path / "run")
    run.agent.learn(200)
    run.checkpoint()  # what a run stopped at step 200 of 400 leaves
    evaluation = evaluate_run(run.dir, EvalProtocol(episodes=1))
    assert "policy from step 200 of 400 (unfinished)" in evaluation.title
    assert evaluation.payload["step"] == 200 and evaluation.payload["finished"] is False
    meta = export_run(run.dir, tmp_path / "p.pt2", "torch", check=0).meta
    assert (meta["step"], meta["total_steps"], meta["finished"]) == (200, 400, False)
    assert meta["config_hash"] == evaluation.payload["config_hash"]


# -- what a killed export leaves -------------------------------------------------------------------


@pytest.mark.slow
def test_a_killed_export_leaves_one_temp_file_that_the_next_export_removes(
        run_copy: Path, tmp_path: Path) -> None:
    out = tmp_path / "policy.pt2"
    legacy = tmp_path / ".policy.pt2.k3j4h5.tmp"  # an earlier version's random name
    legacy.write_bytes(b"partial")
    script = ("import os, signal, sys\n"
              "import agents.runs.export as e\n"
              "e.os.replace = lambda *a: os.kill(os.getpid(), signal.SIGKILL)\n"
              "e.export_run(sys.argv[1], sys.argv[2], 'torch', check=0)\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    for _ in range(2):  # killed twice in the same place: still one temp file
        proc = subprocess.run([sys.executable, "-c", script, str(run_copy), str(out)], env=env,
                              capture_output=True, timeout=300)
        assert proc.returncode == -9
        assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".policy")) \
            == [temp_path(out).name]
    export_run(run_copy, out, "torch", check=0)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    assert json.loads(zipfile.ZipFile(out).read("archive/extra/smoothgym.json"))["step"] == 200


# -- names that lead outside their directory ----------------------------------------------------


def _hostile_sweep(root: Path, name: str) -> Path:
    """A sweep directory whose one point is called ``name``; beside it, a complete point's
    files that the report must never read."""
    outside = root / "outside"
    outside.mkdir()
    (outside / "status.json").write_text('{"state": "done"}')
    protocol = {"episodes": 1, "obs_noise": [0]}
    (outside / "sweep_eval.json").write_text(json.dumps(
        {"protocol": protocol, "episodes": 1, "point": name,
         "results": {"0": {"return_mean": 1.0, "fluctuation_mean": 0.0}}}))
    sweep_dir = root / "sweep"
    sweep_dir.mkdir()
    (sweep_dir / "sweep.json").write_text(json.dumps({"name": "s", "points": [
        {"index": 0, "name": name, "env": DI, "label": "mlp", "seed": 0, "options": {},
         "eval": protocol}]}))
    return sweep_dir


@pytest.mark.parametrize("name", ["../outside", "..", "a/../../outside", "/abs", "x\\..\\y"])
def test_report_refuses_point_names_that_leave_the_sweep(
        tmp_path: Path, name: str, capsys: pytest.CaptureFixture[str]) -> None:
    from agents.report import main as report_main

    sweep_dir = _hostile_sweep(tmp_path, name)
    with pytest.raises(SystemExit) as exit_:
        report_main([str(sweep_dir), "--no-figures"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "is not a plain name" in err and str(sweep_dir / "sweep.json") in err
    assert not (sweep_dir / "report").exists()


def test_report_refuses_a_point_directory_that_links_outside(tmp_path: Path) -> None:
    from agents.analysis.report import load_sweep

    sweep_dir = _hostile_sweep(tmp_path, "p")
    (sweep_dir / "p").symlink_to(tmp_path / "outside")
    with pytest.raises(ValueError, match="leads outside"):
        load_sweep(sweep_dir)


@pytest.mark.parametrize("name", ["..", ".", "../up", "a/b", ""])
def test_a_sweep_name_stays_one_directory(tmp_path: Path, name: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    from agents.sweep.cli import main as sweep_main

    spec = tmp_path / "spec.toml"
    spec.write_text(f'name = {json.dumps(name)}\n[grid]\nseed = [0]\n[train]\nenv = "{DI}"\n')
    with pytest.raises(SystemExit) as exit_:
        sweep_main([str(spec), "--dry-run"])
    assert exit_.value.code == 2
    assert "name" in capsys.readouterr().err
