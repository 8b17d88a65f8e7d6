"""The run configuration and the training command's options beyond the basics."""

from __future__ import annotations

import csv
import json
from dataclasses import fields
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents import TD3, TD3Config
from agents.algorithms import ALGORITHMS
from agents.evaluate import main as evaluate_main
from agents.runs.checkpoint import CHECKPOINT_FORMAT, POLICY_FORMAT, load_file
from agents.runs.config import RunConfig
from agents.runs.evaluate import load_policy
from agents.train import build_parser
from agents.train import main as train_main

ENV = "SmoothGym/DoubleIntegrator-v0"
TINY = ["--env", ENV, "--random-steps", "100", "--learning-starts", "100", "--buffer-size",
        "1000", "--actor-hidden", "8", "--critic-hidden", "8", "--no-progress"]


def test_every_config_field_is_a_flag_and_round_trips() -> None:
    parser = build_parser()
    flags = {opt for action in parser._actions for opt in action.option_strings}
    for f in fields(RunConfig):
        if "cli" in f.metadata:
            assert "--" + f.name.replace("_", "-") in flags
    for f in fields(TD3Config):
        flag = "--critic-hidden" if f.name == "critic_hidden_sizes" else \
            "--" + f.name.replace("_", "-")
        assert flag in flags
    for action in parser._actions:
        assert action.help, action.option_strings  # every flag says what it does
    run = RunConfig(env=ENV, seed=3, obs_noise=[0.1, 0.2], algo_config=TD3Config(gamma=0.9))
    again = RunConfig.from_dict(json.loads(json.dumps(run.to_dict())))
    assert again == run
    with pytest.raises(ValueError, match="wrong_key"):
        RunConfig.from_dict({**run.to_dict(), "wrong_key": 1})
    assert set(ALGORITHMS) >= {"td3"} and ALGORITHMS["td3"].classes() == (TD3, TD3Config)


def test_double_integrator_preset_and_paper_defaults(tmp_path: Path) -> None:
    base = ["--env", ENV, "--total-steps", "1", "--no-progress", "--eval-episodes", "0",
            "--no-tensorboard"]
    assert train_main([*base, "--out", str(tmp_path / "a")]) == 0
    td3 = json.loads((tmp_path / "a" / "config.json").read_text())["td3"]
    assert (td3["random_steps"], td3["buffer_size"], td3["actor_lr"]) == (1000, 20_000, 1e-4)
    assert train_main([*base, "--out", str(tmp_path / "b"), "--paper-defaults"]) == 0
    td3 = json.loads((tmp_path / "b" / "config.json").read_text())["td3"]
    assert td3 == TD3Config().to_dict()  # table 13
    assert train_main([*base, "--out", str(tmp_path / "c"), "--random-steps", "7"]) == 0
    assert json.loads((tmp_path / "c" / "config.json").read_text())["td3"]["random_steps"] == 7


def test_config_file_then_flags(tmp_path: Path) -> None:
    first = tmp_path / "first"
    assert train_main([*TINY, "--total-steps", "1", "--seed", "4", "--eval-episodes", "0",
                       "--no-tensorboard", "--out", str(first)]) == 0
    second = tmp_path / "second"
    assert train_main(["--config", str(first / "config.json"), "--out", str(second),
                       "--seed", "5", "--no-progress", "--no-tensorboard"]) == 0
    a = json.loads((first / "config.json").read_text())
    b = json.loads((second / "config.json").read_text())
    assert b["seed"] == 5 and a["seed"] == 4
    assert {k: v for k, v in a.items() if k not in ("seed", "versions")} == \
        {k: v for k, v in b.items() if k not in ("seed", "versions")}
    toml = tmp_path / "run.toml"
    toml.write_text(f'env = "{ENV}"\nactor = "lipsnet-g"\ntotal_steps = 1\neval_episodes = 0\n'
                    '[td3]\ngamma = 0.95\nbatch_size = 32\n[actor_options]\nk_init = 2.5\n')
    third = tmp_path / "third"
    assert train_main(["--config", str(toml), "--out", str(third), "--batch-size", "16",
                       "--no-progress", "--no-tensorboard"]) == 0
    c = json.loads((third / "config.json").read_text())
    assert (c["actor"], c["td3"]["gamma"], c["td3"]["batch_size"]) == ("lipsnet-g", 0.95, 16)
    assert c["actor_options"]["k_init"] == 2.5
    toml.write_text('env = "x"\nnot_a_key = 1\n')
    with pytest.raises(SystemExit) as info:
        train_main(["--config", str(toml), "--out", str(tmp_path / "bad")])
    assert info.value.code == 2


def test_config_json_records_provenance(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert train_main([*TINY, "--total-steps", "1", "--eval-episodes", "0",
                       "--no-tensorboard", "--out", str(out)]) == 0
    versions = json.loads((out / "config.json").read_text())["versions"]
    assert versions["gymnasium"] == gym.__version__ and versions["torch"] == torch.__version__
    assert {"smoothgym", "git_commit", "numpy", "python"} <= set(versions)
    config = json.loads((out / "config.json").read_text())
    assert config["device"] == "cpu" and config["algo"] == "td3"
    assert "training_path" in config


def test_device_choice() -> None:
    from agents.algorithms.td3 import resolve_device

    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            resolve_device("cuda")
    with pytest.raises(ValueError, match="device"):
        resolve_device("tpu")


def test_vector_env_gets_a_clear_error() -> None:
    envs = gym.make_vec(ENV, num_envs=2, vectorization_mode="sync")
    with pytest.raises(TypeError, match="single gymnasium.Env.*num_envs=2"):
        TD3(envs)
    envs.close()


def test_periodic_evaluation_logs_and_keeps_the_best(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert train_main([*TINY, "--total-steps", "300", "--eval-every", "100",
                       "--eval-episodes", "2", "--out", str(out)]) == 0
    with (out / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [100, 200, 300]
    returns = [float(r["return_mean"]) for r in rows]
    best_rows = [r for r in rows if r["best"] == "1"]
    assert best_rows[0] is rows[0]
    best = max(range(3), key=lambda i: returns[i])
    assert rows[best]["best"] == "1"
    saved = load_file(out / "best" / "policy.pt", POLICY_FORMAT)
    assert saved["step"] == int(rows[best]["step"])
    assert saved["evaluation"]["return_mean"] == pytest.approx(returns[best], rel=1e-5)
    policy, _ = load_policy(out / "best")  # evaluable like a run directory
    assert evaluate_main([str(out / "best"), "--episodes", "2", "--json",
                          str(tmp_path / "b.json")]) == 0
    again = json.loads((tmp_path / "b.json").read_text())["results"]
    assert next(iter(again.values()))["return_mean"] == pytest.approx(returns[best], rel=1e-5)
    assert np.isfinite(policy(np.zeros(2, np.float32))).all()


def test_periodic_evaluation_does_not_change_training(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    common = [*TINY, "--total-steps", "300", "--eval-episodes", "0", "--no-tensorboard"]
    assert train_main([*common, "--out", str(a)]) == 0
    assert train_main([*common, "--out", str(b), "--eval-every", "100",
                       "--eval-episodes", "1"]) == 0
    x = load_file(a / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    y = load_file(b / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    assert all(torch.equal(x["actor"][k], y["actor"][k]) for k in x["actor"])


def test_custom_actor_needs_its_module(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from agents.networks import actors

    module = tmp_path / "wide_actor_mod.py"
    module.write_text(
        "from torch import nn\nfrom agents import register_actor\n"
        "def wide(obs_dim, act_dim, *, width=16):\n"
        "    return nn.Sequential(nn.Linear(obs_dim, width), nn.ReLU(),\n"
        "                         nn.Linear(width, act_dim), nn.Tanh())\n"
        "register_actor('test-wide', wide, overwrite=True)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import wide_actor_mod  # noqa: F401

    out = tmp_path / "run"
    args = ["--env", ENV, "--critic-hidden", "8", "--no-progress"]
    assert train_main([*args, "--actor", "test-wide", "--total-steps", "1",
                       "--eval-episodes", "0", "--no-tensorboard", "--out", str(out)]) == 0
    actors._REGISTRY.pop("test-wide")
    sys.modules.pop("wide_actor_mod")
    with pytest.raises(SystemExit) as info:
        evaluate_main([str(out), "--episodes", "1"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and "unknown actor 'test-wide'" in err and "--import" in err
    assert evaluate_main([str(out), "--episodes", "1", "--import", "wide_actor_mod"]) == 0


def test_the_setup_fluctuation_window_is_applied_and_said(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from agents.algorithms.envs import describe_scoring, scoring_window

    assert scoring_window("SmoothGym/CartpoleSwingup-v0") == 500
    assert scoring_window("SmoothGym/ReacherEasy-v0") == 500
    assert scoring_window("SmoothGym/CheetahRun-v0") is None
    assert scoring_window(ENV) is None
    text = describe_scoring("SmoothGym/ReacherEasy-v0")
    assert "first 500 steps" in text and "section 4.3" in text
    assert "every step" in describe_scoring("SmoothGym/ReacherEasy-v0", score_all_steps=True)
    out = tmp_path / "run"
    assert train_main([*TINY, "--total-steps", "100", "--eval-episodes", "1",
                       "--no-tensorboard", "--out", str(out)]) == 0
    assert "fluctuation over every step" in capsys.readouterr().out
    assert evaluate_main([str(out), "--episodes", "1", "--score-all-steps"]) == 0
    assert "--score-all-steps" in capsys.readouterr().out


def test_make_env_passes_the_window_to_the_recorder() -> None:
    from agents.algorithms.envs import record_smoothness

    assert record_smoothness(gym.make("Pendulum-v1"), window=3).window == 3
    assert record_smoothness(gym.make("Pendulum-v1")).window is None


def test_lipsnet_training_path_is_recorded_and_a_change_warns_on_resume(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import lipsnet

    out = tmp_path / "run"
    monkeypatch.setattr(lipsnet, "training_path", lambda net: "cpp", raising=False)
    args = [*TINY, "--actor", "lipsnet-g", "--total-steps", "100", "--eval-episodes", "0",
            "--no-tensorboard", "--out", str(out)]
    assert train_main(args) == 0
    assert json.loads((out / "config.json").read_text())["training_path"] == "cpp"
    monkeypatch.setattr(lipsnet, "training_path", lambda net: "autograd", raising=False)
    with pytest.warns(UserWarning, match="'cpp' path and continues on 'autograd'"):
        assert train_main(["--resume", str(out), "--total-steps", "150", "--no-progress",
                           "--no-tensorboard"]) == 0


def test_resume_reads_a_config_written_before_the_newer_fields(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert train_main([*TINY, "--total-steps", "100", "--eval-episodes", "0",
                       "--no-tensorboard", "--out", str(out)]) == 0
    config = json.loads((out / "config.json").read_text())
    newer = ("algo", "methods", "device", "training_path", "score_all_steps", "eval_every",
             "eval_obs_noise", "best_criterion")
    (out / "config.json").write_text(json.dumps({k: v for k, v in config.items()
                                                 if k not in newer}))
    assert train_main(["--resume", str(out), "--total-steps", "150", "--no-progress",
                       "--no-tensorboard"]) == 0
    again = json.loads((out / "config.json").read_text())
    assert {k: again[k] for k in newer} == {k: config[k] for k in newer}  # the defaults


@pytest.mark.skipif(torch.cuda.is_available(),
                    reason="CUDA is available here; this checks the error without it")
def test_device_cuda_without_cuda_fails_before_writing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as info:
        train_main([*TINY, "--total-steps", "10", "--device", "cuda", "--out", str(out)])
    assert info.value.code == 2 and "CUDA is not available" in capsys.readouterr().err
    assert not out.exists()
    assert train_main([*TINY, "--total-steps", "100", "--device", "auto", "--eval-episodes",
                       "0", "--no-tensorboard", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["device"] == "auto"
