"""Runs that cannot go on stop cleanly (docs/reliability.md, "Divergence and failures"): a
non-finite loss, action or weight stops training with one line naming the step and the
quantity, keeps the last good checkpoint and marks the run failed; a second SIGTERM ends as
cleanly as the first; a full disk at a checkpoint says so and keeps the previous one."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

import agents.runs.checkpoint as checkpoint
from agents.algorithms.off_policy import Diverged
from agents.runs import make_run_config
from agents.runs.checkpoint import CHECKPOINT_FORMAT, load_file
from agents.runs.lifecycle import make_agent
from agents.train import main as train_main

REPO = Path(__file__).resolve().parents[1]
DI = "SmoothGym/DoubleIntegrator-v0"
#: TD3 on the double integrator with critic_lr 1e6: the first update (step 300) makes NaN.
DIVERGES = ["--env", DI, "--total-steps", "600", "--random-steps", "300", "--learning-starts",
            "300", "--buffer-size", "1000", "--checkpoint-every", "100", "--critic-lr", "1e6",
            "--eval-episodes", "1", "--no-progress", "--no-tensorboard"]
TINY = ["--env", DI, "--random-steps", "100", "--learning-starts", "100", "--buffer-size",
        "1000", "--actor-hidden", "8", "--critic-hidden", "8", "--checkpoint-every", "100",
        "--eval-episodes", "0", "--no-progress", "--no-tensorboard"]


def _step(path: Path) -> int:
    return int(load_file(path, CHECKPOINT_FORMAT)["agent"]["counters"]["global_step"])


def test_a_diverging_run_stops_with_one_line_and_keeps_its_last_good_checkpoint(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert train_main([*DIVERGES, "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "training diverged at step 300: the actor loss is nan" in err
    assert "the last good checkpoint (step 200) is kept" in err
    assert _step(out / "checkpoint.pt") == 200  # nothing non-finite was saved
    failed = json.loads((out / "failed.json").read_text())
    assert (failed["step"], failed["checkpoint_step"]) == (300, 200)
    assert not (out / "evaluation.json").exists()
    with pytest.raises(SystemExit) as exit_:
        train_main(["--resume", str(out), "--no-progress"])
    assert exit_.value.code == 2 and "the run failed" in capsys.readouterr().err


def test_a_diverging_sweep_point_is_failed_with_the_reason(tmp_path: Path) -> None:
    from agents.sweep.cli import main as sweep_main

    spec = tmp_path / "spec.toml"
    spec.write_text(f'name = "d"\n[grid]\nseed = [0]\n[train]\nenv = "{DI}"\n'
                    'total_steps = 600\nrandom_steps = 300\nlearning_starts = 300\n'
                    'buffer_size = 1000\ncheckpoint_every = 100\ncritic_lr = 1e6\n'
                    '[eval]\nepisodes = 1\n')
    assert sweep_main([str(spec), "--out", str(tmp_path / "s"), "--workers", "1",
                       "--no-progress"]) == 1
    (point,) = [d for d in (tmp_path / "s").iterdir() if d.is_dir()]
    status = json.loads((point / "status.json").read_text())
    assert status["state"] == "failed"
    assert "training diverged at step 300: the actor loss is nan" in status["error"]


def test_a_non_finite_action_stops_the_collection() -> None:
    config = make_run_config({"env": DI, "total_steps": 200, "random_steps": 0,
                              "learning_starts": 100, "buffer_size": 1000})
    agent = make_agent(config)
    agent.collect(3)
    agent._act = lambda obs: np.array([np.nan], dtype=np.float32)
    with pytest.raises(Diverged, match=r"diverged at step 3: the actor's action is \[nan\]"):
        agent.collect(1)
    agent.critic1 = torch.nn.Linear(1, 1)  # a weight that went non-finite
    with torch.no_grad():
        agent.critic1.weight.fill_(float("inf"))
    with pytest.raises(Diverged, match=r"critic1.weight holds non-finite values"):
        agent.check_finite()


#: A second SIGTERM arrives while the first one's checkpoint is being written.
SECOND_SIGNAL = """
import os, signal, sys
import agents.runs.lifecycle as lifecycle
real, calls = lifecycle.save_checkpoint, []
def save(*args, **kwargs):
    calls.append(1)
    if len(calls) == 2:  # after the checkpoint of step 100: both signals, one after the other
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGTERM)
    return real(*args, **kwargs)
lifecycle.save_checkpoint = save
from agents.train import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_second_sigterm_ends_as_cleanly_as_the_first(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-c", SECOND_SIGNAL, *TINY, "--total-steps",
                           "10000", "--out", str(out)], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    assert proc.returncode == 128 + 15, proc.stderr
    assert "Traceback" not in proc.stderr and "KeyboardInterrupt" not in proc.stderr
    assert "aborted by a second SIGTERM at step 200, before its checkpoint: the last " \
           "checkpoint (step 100) is kept" in proc.stderr
    assert _step(out / "checkpoint.pt") == 100
    assert [p.name for p in out.iterdir() if p.name.endswith(".tmp")] == []
    assert train_main(["--resume", str(out), "--total-steps", "300", "--no-progress",
                       "--no-tensorboard"]) == 0


class _FullDisk:
    """A file that takes ``room`` bytes, then fails as a full disk does."""

    def __init__(self, f: Any, room: int) -> None:
        self.f, self.room = f, room

    def write(self, data: bytes) -> int:
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.f.write(data)

    def flush(self) -> None:
        self.f.flush()


def test_a_full_disk_at_a_checkpoint_says_so_and_keeps_the_previous_one(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    real, calls = torch.save, []

    def save(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
        calls.append(1)
        if len(calls) == 4:  # checkpoint.pt of the second checkpoint (step 200)
            f = _FullDisk(f, 2000)
        real(obj, f, *args, **kwargs)

    monkeypatch.setattr(checkpoint.torch, "save", save)
    out = tmp_path / "run"
    assert train_main([*TINY, "--total-steps", "400", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"no space left on device while writing checkpoint 200 in {out}; the previous " \
           "checkpoint (step 100) is intact" in err
    assert _step(out / "checkpoint.pt") == 100
    assert [p.name for p in out.iterdir() if p.name.endswith(".tmp")] == []
