"""What a run records is what happened: the env's true return beside a reward penalty, the
actor network actually trained."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from agents.methods import MethodSpec, trained_network
from agents.runs import EvalProtocol, evaluate_run, export_run, make_run_config, train_run

ENV = "SmoothGym/DoubleIntegrator-v0"


def _progress(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "progress.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(("algo", "method"), [
    ("td3", "action-penalty"), ("td3", "jerk-penalty"), ("ppo", "action-penalty"),
    ("ppo", "jerk-penalty"),
])
def test_reward_penalties_log_the_true_return_and_the_penalty_apart(tmp_path: Path, algo: str,
                                                                     method: str) -> None:
    """No update before the episodes end (TD3: random actions only; PPO: one rollout), so the
    same seed takes the same actions with and without the penalty: the env's returns are
    equal and the penalty is logged on its own."""
    options = {"env": ENV, "total_steps": 600, "eval_episodes": 0, "algo": algo}
    if algo == "td3":
        options.update({"random_steps": 600, "learning_starts": 600, "buffer_size": 1000,
                        "critic_hidden": [8]})
    else:
        options.update({"num_envs": 2, "num_steps": 300})
    plain, penalised = tmp_path / "plain", tmp_path / "penalised"
    train_run(make_run_config(options), plain, progress=False, tensorboard=False)
    train_run(make_run_config({**options, "method": [f"{method}:alpha=0.5"]}), penalised,
              progress=False, tensorboard=False)
    a, b = _progress(plain), _progress(penalised)
    assert len(a) == len(b) == (3 if algo == "td3" else 2)  # 200-step episodes, 300 per env
    for x, y in zip(a, b, strict=True):
        assert float(y["return"]) == pytest.approx(float(x["return"]), rel=1e-5)
        assert x["penalty"] == "" and float(y["penalty"]) > 0
        if (algo, method) == ("td3", "action-penalty"):
            # alpha * sum |a_t - a_{t-1}| of uniform actions in [-5, 5]: about 0.5 * 199 * 10/3
            assert 0.7 < float(y["penalty"]) / (0.5 * 199 * 10 / 3) < 1.3


def test_the_checkpoint_keeps_the_episode_penalty_for_resume(tmp_path: Path) -> None:
    options = {"env": ENV, "total_steps": 300, "random_steps": 300, "learning_starts": 300,
               "buffer_size": 1000, "critic_hidden": [8], "eval_episodes": 0,
               "checkpoint_every": 100, "method": ["action-penalty:alpha=0.5"]}
    whole, halves = tmp_path / "whole", tmp_path / "halves"
    train_run(make_run_config(options), whole, progress=False, tensorboard=False)
    from agents.runs import resume_run

    train_run(make_run_config({**options, "total_steps": 250}), halves, progress=False,
              tensorboard=False)  # stops mid-episode (episodes are 200 steps)
    resume_run(halves, {"total_steps": 300}, progress=False, tensorboard=False)
    assert _progress(whole) == [{**r, "steps_per_s": w["steps_per_s"], "time_s": w["time_s"]}
                                for r, w in zip(_progress(halves), _progress(whole),
                                                strict=True)]


@pytest.mark.parametrize(("actor", "methods", "message"), [
    ("lipsnet-l", ["lipsnet++:history=5"], "--actor lipsnet-l and --method lipsnet\\+\\+ both"),
    ("mlp-sn", ["lipsnet-g"], "--actor mlp-sn and --method lipsnet-g both"),
    ("mlp", ["lipsnet++", "lipsnet-l"], "each build the actor network"),
])
def test_two_choices_of_the_network_are_refused(actor: str, methods: list[str],
                                                message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_run_config({"env": ENV, "actor": actor, "method": methods})


def test_the_network_trained_is_recorded_everywhere(tmp_path: Path) -> None:
    config = make_run_config({"env": ENV, "total_steps": 1, "eval_episodes": 1,
                              "critic_hidden": [8], "method": ["lipsnet++:history=3"]})
    assert (config.actor, config.network) == ("mlp", "lipsnet++")
    result = train_run(config, tmp_path / "run", progress=False, tensorboard=False)
    run_dir = result.run_dir
    assert json.loads((run_dir / "config.json").read_text())["network"] == "lipsnet++"
    assert json.loads((run_dir / "evaluation.json").read_text())["network"] == "lipsnet++"
    evaluation = evaluate_run(run_dir, EvalProtocol(episodes=1))
    assert evaluation.payload["network"] == "lipsnet++"
    assert "actor=mlp (network lipsnet++)" in evaluation.title
    exported = export_run(run_dir, tmp_path / "p.pt2", "torch", check=0)
    assert exported.meta["network"] == "lipsnet++"


def test_a_run_recorded_before_the_network_field_reads_its_network_from_its_methods() -> None:
    specs = [MethodSpec.parse("caps").record(), MethodSpec.parse("lipsnet++").record()]
    assert trained_network("lipsnet-l", specs, strict=False) == "lipsnet++"
    assert trained_network("lipsnet-l", specs[:1]) == "lipsnet-l"
    with pytest.raises(ValueError):
        trained_network("lipsnet-l", specs)


def test_an_evaluation_of_one_constant_action_says_the_policy_saturates(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from agents.evaluate import main as evaluate_main
    from agents.runs.checkpoint import POLICY_FORMAT, atomic_torch_save, load_file

    run = train_run(make_run_config({"env": ENV, "total_steps": 1, "eval_episodes": 0,
                                     "critic_hidden": [8], "actor_hidden": [8]}),
                    tmp_path / "run", progress=False, tensorboard=False).run_dir
    assert evaluate_main([str(run), "--episodes", "2"]) == 0
    assert "saturates" not in capsys.readouterr().out  # a random network's actions vary
    policy = load_file(run / "policy.pt", POLICY_FORMAT)
    last = [k for k in policy["actor"] if k.endswith("bias")][-1]
    policy["actor"][last] += 100.0  # tanh(100 + ...) = 1: the upper bound, always
    atomic_torch_save(policy, run / "policy.pt")
    assert evaluate_main([str(run), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "0 ± 0" in out and "the policy saturates (at an action bound): train longer" in out
