"""``python -m agents.train --algo {infadp,spil}``: the model-based agents through the TD3 CLI.

The same run directory as TD3 (config.json, progress.csv, checkpoints, ``--resume``) and the
same ``agents.evaluate``; flags of the other algorithms and smoothing methods are refused.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.algorithms import config_fields
from agents.algorithms.envs import make_env
from agents.algorithms.infadp import INFADP, INFADPConfig
from agents.algorithms.spil import SPIL, SPILConfig
from agents.evaluate import main as evaluate_main
from agents.runs.checkpoint import CHECKPOINT_FORMAT, load_file
from agents.runs.config import RunConfig
from agents.runs.evaluate import load_policy
from agents.train import build_parser
from agents.train import main as train_main

DI, VEHICLE = "SmoothGym/DoubleIntegrator-v0", "SmoothGym/VehicleSine-v0"
#: tiny networks and a short warm-up: a few hundred steps train end to end in seconds
TINY = ["--learning-starts", "64", "--batch-size", "16", "--buffer-size", "2000",
        "--actor-hidden", "8", "--critic-hidden", "8", "--no-progress", "--no-tensorboard"]


def algo_args(algo: str, env: str, actor: str, out: Path, steps: int, *extra: str) -> list[str]:
    args = ["--algo", algo, "--env", env, "--actor", actor, "--total-steps", str(steps),
            "--out", str(out), *TINY, *extra]
    if actor in ("lipsnet-l", "lipsnet-l-env"):
        args += ["--k-hidden", "8"]
    if algo == "spil":
        args += ["--prediction-steps", "3"]
    return args


def _exit2(argv: list[str], capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    with pytest.raises(SystemExit) as info:
        train_main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err
    return err


@pytest.mark.parametrize(("algo", "env", "actor", "agent_cls", "preset"), [
    ("infadp", DI, "lipsnet-l-env", INFADP, (1.0, 0.1)),
    ("spil", VEHICLE, "lipsnet-g-env", SPIL, (5.0, 1e-3)),
])
def test_model_based_run_trains_and_evaluates(algo: str, env: str, actor: str, agent_cls: type,
                                              preset: tuple[float, float], tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert train_main(algo_args(algo, env, actor, out, 200, "--eval-episodes", "1",
                                "--checkpoint-every", "100")) == 0
    config = json.loads((out / "config.json").read_text())
    assert (config["algo"], config["env"], config["actor"]) == (algo, env, actor)
    # the env-unit LipsNets get the paper's per-env options (tables 9 and 10)
    assert (config["actor_options"]["k_init"], config["actor_options"]["penalty"]) == preset
    assert config[algo]["batch_size"] == 16 and config[algo]["critic_hidden_sizes"] == [8]
    run = RunConfig.from_dict(config)  # config.json reads back, with the algorithm's config
    assert type(run.algo_config) is (INFADPConfig if algo == "infadp" else SPILConfig)
    assert run.to_dict() == config
    assert (out / "progress.csv").read_text().startswith("step,")
    ckpt = load_file(out / "checkpoint.pt", CHECKPOINT_FORMAT)
    assert ckpt["agent"]["algo"] == algo and ckpt["agent"]["counters"]["global_step"] == 200
    capsys.readouterr()

    assert evaluate_main([str(out), "--episodes", "1"]) == 0
    assert "fluctuation" in capsys.readouterr().out
    # what evaluate loads acts as the trained agent does, in the env's units and bounds
    policy, _ = load_policy(out)
    agent = agent_cls(make_env(env), actor, config["actor_options"], run.algo_config, seed=0)
    agent.load_state_dict(ckpt["agent"])
    obs = np.random.default_rng(0).uniform(-1, 1, (20, agent.obs_dim)).astype(np.float32)
    for o in obs:  # float32 networks: 1e-6 in the env's units (5 N bound, 0.4 rad)
        np.testing.assert_allclose(policy(o), agent.predict(o), rtol=1e-6, atol=1e-6)
    space = agent.action_space
    assert all(np.all((space.low <= policy(o)) & (policy(o) <= space.high)) for o in obs)


def test_infadp_resume_equals_the_uninterrupted_run(tmp_path: Path) -> None:
    full, half = tmp_path / "full", tmp_path / "half"
    extra = ("--eval-episodes", "0", "--checkpoint-every", "1000")
    assert train_main(algo_args("infadp", DI, "lipsnet-l-env", full, 400, *extra)) == 0
    assert train_main(algo_args("infadp", DI, "lipsnet-l-env", half, 200, *extra)) == 0
    assert train_main(["--resume", str(half), "--total-steps", "400", "--no-progress",
                       "--no-tensorboard"]) == 0
    a = load_file(full / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    b = load_file(half / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    assert a["counters"] == b["counters"] and a["counters"]["global_step"] == 400
    assert a["counters"]["n_updates"] > 0  # the resumed half trained too
    for key in ("actor", "value", "value_target"):
        assert a[key].keys() == b[key].keys()
        for name in a[key]:
            assert torch.equal(a[key][name], b[key][name]), (key, name)
    assert torch.equal(a["buffer"]["data"], b["buffer"]["data"])


def test_resume_refuses_another_algo(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert train_main(algo_args("infadp", DI, "mlp", out, 100, "--eval-episodes", "0")) == 0
    _exit2(["--resume", str(out), "--algo", "td3"], capsys, "--algo", "differs")
    _exit2(["--resume", str(out), "--policy-delay", "3"], capsys, "--policy-delay",
           "does not apply", "infadp")


@pytest.mark.parametrize(("argv", "needles"), [
    (["--policy-delay", "3"], ("--policy-delay does not apply to --algo infadp", "td3")),
    (["--chance-threshold", "0.9"], ("--chance-threshold does not apply to --algo infadp",)),
    (["--method", "caps"], ("--method caps", "not supported by --algo infadp")),
    (["--device", "cuda"], ("--device", "CPU")),
    (["--rollout-obs", "noisy"], ("--rollout-obs", "invalid choice")),
])
def test_flags_foreign_to_the_algo_fail_before_any_work(
        argv: list[str], needles: tuple[str, ...], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    _exit2(algo_args("infadp", DI, "mlp", out, 100, *argv), capsys, *needles)
    assert not out.exists() or not any(out.iterdir())


def test_model_based_flags_do_not_apply_to_td3(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    _exit2(["--env", DI, "--prediction-steps", "2", "--out", str(tmp_path / "r")], capsys,
           "--prediction-steps does not apply to --algo td3", "infadp, spil")


def test_bool_flags_parse_both_ways() -> None:
    parser = build_parser()
    assert vars(parser.parse_args(["--alternate-updates"]))["alternate_updates"] is True
    assert vars(parser.parse_args(["--no-alternate-updates"]))["alternate_updates"] is False
    assert vars(parser.parse_args(["--policy-bootstrap"]))["policy_bootstrap"] is True
    assert "alternate_updates" not in vars(parser.parse_args([]))  # absent stays absent
    with pytest.raises(SystemExit):
        parser.parse_args(["--alternate-updates", "False"])  # no string-to-bool guessing


def test_bool_flag_reaches_the_config(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert train_main(algo_args("infadp", DI, "mlp", out, 80, "--eval-episodes", "0",
                                "--alternate-updates")) == 0
    assert json.loads((out / "config.json").read_text())["infadp"]["alternate_updates"] is True


def test_every_config_field_is_one_flag_with_its_defaults() -> None:
    parser = build_parser()
    by_dest = {a.dest: a for a in parser._actions}
    for cls, algo in ((INFADPConfig, "infadp"), (SPILConfig, "spil")):
        d = cls()
        for name in (f.name for f in fields(cls)):
            assert name in by_dest, name
            assert config_fields()[name][algo] == getattr(d, name)
    assert by_dest["rollout_obs"].choices == ("stored", "clean")
    helps = {a.dest: a.help for a in parser._actions}
    assert "env's action units for infadp and spil" in helps["exploration_noise"]
    assert "normalised action units for td3" in helps["exploration_noise"]
    assert "spil 10" in helps["prediction_steps"] and "infadp 1" in helps["prediction_steps"]
