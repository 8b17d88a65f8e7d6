"""--track wandb: the run's config and the same scalars as TensorBoard, in wandb's offline mode
(nothing leaves the machine)."""

from __future__ import annotations

import importlib.util
from collections import defaultdict
from pathlib import Path

import pytest

from agents.runs import make_run_config, train_run

HAVE_WANDB = importlib.util.find_spec("wandb") is not None
ENV = "SmoothGym/DoubleIntegrator-v0"
OPTIONS = {"env": ENV, "total_steps": 600, "random_steps": 200, "learning_starts": 200,
           "buffer_size": 1000, "critic_hidden": [8], "actor_hidden": [8], "eval_every": 300,
           "eval_episodes": 1, "log_every": 100, "checkpoint_every": 300}


def _tensorboard(run_dir: Path) -> dict[str, dict[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tb"))
    events.Reload()
    return {tag: {e.step: e.value for e in events.Scalars(tag)}
            for tag in events.Tags()["scalars"]}


@pytest.fixture
def spied(monkeypatch: pytest.MonkeyPatch) -> dict:
    """wandb offline, with what the run gave wandb.init and wandb's Run.log recorded."""
    import wandb

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    seen: dict = {"init": [], "log": defaultdict(dict)}
    init, log = wandb.init, wandb.sdk.wandb_run.Run.log

    def spy_init(*args, **kwargs):
        seen["init"].append(kwargs)
        return init(*args, **kwargs)

    def spy_log(self, data, step=None, **kwargs):
        for tag, value in data.items():
            seen["log"][tag][step] = float(value)
        return log(self, data, step=step, **kwargs)

    monkeypatch.setattr(wandb, "init", spy_init)
    monkeypatch.setattr(wandb.sdk.wandb_run.Run, "log", spy_log)
    return seen


@pytest.mark.skipif(not HAVE_WANDB, reason="wandb is not installed (the 'wandb' extra)")
def test_wandb_gets_the_config_and_the_tensorboard_scalars(tmp_path: Path, spied: dict) -> None:
    config = make_run_config(OPTIONS)
    result = train_run(config, tmp_path / "run", progress=False, track="wandb")
    run_dir = result.run_dir
    (init,) = spied["init"]
    assert init["config"] == config.to_dict() and init["name"] == "run"
    assert init["dir"] == str(run_dir) and init["resume"] == "allow"
    tb = _tensorboard(run_dir)
    assert {"episode/return", "train/critic_loss", "eval/return"} <= set(tb)
    logged = spied["log"]
    assert set(logged) == set(tb)  # the same tags ...
    for tag, values in tb.items():  # ... steps and values (TensorBoard stores float32)
        assert logged[tag] == pytest.approx(values, rel=1e-6), tag
    offline = list((run_dir / "wandb").glob("offline-run-*"))
    assert len(offline) == 1 and offline[0].name.endswith(init["id"])


@pytest.mark.skipif(not HAVE_WANDB, reason="wandb is not installed (the 'wandb' extra)")
def test_a_resumed_run_continues_its_wandb_run(tmp_path: Path, spied: dict) -> None:
    from agents.runs import resume_run

    train_run(make_run_config({**OPTIONS, "total_steps": 300}), tmp_path / "run",
              progress=False, track="wandb")
    resume_run(tmp_path / "run", {"total_steps": 600}, progress=False, track="wandb")
    first, second = spied["init"]
    assert first["id"] == second["id"]


def test_track_is_checked_before_any_work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                          ) -> None:
    from agents.runs.logger import check_track

    with pytest.raises(ValueError, match="--track must be one of wandb"):
        train_run(make_run_config(OPTIONS), tmp_path / "run", track="mlflow")
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ValueError, match='needs wandb: pip install "smoothgym\\[wandb\\]"'):
        check_track("wandb")
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match="track: how to run"):
        make_run_config({**OPTIONS, "track": "wandb"})
