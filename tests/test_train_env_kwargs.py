"""``agents.train --env-kwargs / --eval-env-kwargs``: the training env's and the evaluation
envs' ``gym.make`` keyword arguments, checked before anything is written, recorded in
config.json, the default of ``agents.evaluate RUN_DIR``, and a sweep's ``[train]`` key."""

from __future__ import annotations

import csv
import json
import shlex
from pathlib import Path
from typing import Any

import pytest
import tomllib

import agents.runs.evaluate as evaluate
import agents.sweep as sweep
from agents.evaluate import main as evaluate_main
from agents.runs import make_run_config
from agents.runs.config import RunConfig
from agents.train import main as train_main

DI = "SmoothGym/DoubleIntegrator-v0"
TINY = ["--env", DI, "--total-steps", "200", "--random-steps", "100", "--learning-starts",
        "100", "--buffer-size", "1000", "--actor-hidden", "8", "--critic-hidden", "8",
        "--no-progress", "--no-tensorboard", "--eval-episodes", "3"]
HALF = {"init_low": -0.5, "init_high": 0.5}


def _lengths(run_dir: Path) -> list[int]:
    with open(run_dir / "progress.csv") as f:
        return [int(row["length"]) for row in csv.DictReader(f)]


@pytest.fixture(scope="module")
def short_episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Trained on 20-step episodes, evaluated (by default) on the env's own 200 steps."""
    out = tmp_path_factory.mktemp("runs") / "short"
    assert train_main([*TINY, "--out", str(out), "--env-kwargs", '{"max_episode_steps": 20}',
                       "--eval-env-kwargs", "{}"]) == 0
    return out


def test_the_training_env_takes_the_kwargs(short_episodes: Path) -> None:
    assert _lengths(short_episodes) == [20] * 10  # 200 steps / 20; the env's own is 200
    config = json.loads((short_episodes / "config.json").read_text())
    assert config["env_kwargs"] == {"max_episode_steps": 20}
    assert config["eval_env_kwargs"] == {}


def test_eval_env_kwargs_replace_the_training_ones(short_episodes: Path) -> None:
    """The final evaluation and agents.evaluate's default both run past the 20 steps."""
    final = json.loads((short_episodes / "evaluation.json").read_text())
    assert final["env_kwargs"] == {}
    (result,) = final["results"].values()
    assert min(result["lengths"]) > 20  # the env's own limit (200) or its termination
    out = short_episodes / "default.json"
    assert evaluate_main([str(short_episodes), "--episodes", "2", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["env_kwargs"] == {}
    (result,) = data["results"].values()
    assert min(result["lengths"]) > 20


def test_evaluation_defaults_to_the_training_kwargs(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """Without --eval-env-kwargs the run is scored on the env it trained on: here starts
    U[-0.5, 0.5]^2, the same draws an explicit ``agents.evaluate --env-kwargs`` gives."""
    out = tmp_path / "half"
    assert train_main([*TINY, "--out", str(out), "--env-kwargs", json.dumps(HALF)]) == 0
    assert json.loads((out / "evaluation.json").read_text())["env_kwargs"] == HALF
    used: list[dict[str, Any]] = []
    real = evaluate.evaluate_policy

    def recording(policy: Any, env_id: str, **kwargs: Any) -> Any:
        used.append(kwargs["make_kwargs"])
        return real(policy, env_id, **kwargs)

    monkeypatch.setattr(evaluate, "evaluate_policy", recording)
    default, explicit = tmp_path / "default.json", tmp_path / "explicit.json"
    assert evaluate_main([str(out), "--episodes", "2", "--json", str(default)]) == 0
    assert evaluate_main([str(out), "--episodes", "2", "--env-kwargs", json.dumps(HALF),
                          "--json", str(explicit)]) == 0
    assert used == [HALF, HALF]
    assert json.loads(default.read_text())["results"] == \
        json.loads(explicit.read_text())["results"]
    assert json.loads(default.read_text())["env_kwargs"] == HALF


@pytest.mark.parametrize(("flag", "text", "needle"), [
    ("--env-kwargs", '{"init_lo": -0.5}', "unexpected keyword argument 'init_lo'"),
    ("--env-kwargs", '{"init_low": 1.0, "init_high": -1.0}', "low must be <= high"),
    ("--eval-env-kwargs", '{"max_episode_step": 5}', "max_episode_step"),
    ("--env-kwargs", "[1, 2]", "expected a JSON object"),
    ("--eval-env-kwargs", "{init_low: 1}", "not valid JSON"),
])
def test_bad_kwargs_exit_2_before_anything_is_written(
        flag: str, text: str, needle: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bad"
    with pytest.raises(SystemExit) as info:
        train_main([*TINY, "--out", str(out), flag, text])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert flag in err and needle in err and "Traceback" not in err
    assert not (out / "config.json").exists()


def test_a_config_json_from_before_the_fields_reads_back() -> None:
    """Runs recorded before these flags existed: the env's own kwargs, for both."""
    config = make_run_config({"env": DI}).to_dict()
    del config["env_kwargs"], config["eval_env_kwargs"]
    run = RunConfig.from_dict(config)
    assert run.env_kwargs == {} and run.eval_env_kwargs is None
    assert run.evaluation_env_kwargs == {}
    assert evaluate.run_env_kwargs(config) == {}


@pytest.mark.parametrize(("env_kwargs", "eval_env_kwargs", "expected"), [
    ({}, None, {}), (HALF, None, HALF), (HALF, {}, {}),
    ({"max_episode_steps": 50}, HALF, HALF),
])
def test_which_kwargs_the_evaluations_use(env_kwargs: dict[str, Any],
                                          eval_env_kwargs: dict[str, Any] | None,
                                          expected: dict[str, Any]) -> None:
    run = RunConfig(env=DI, env_kwargs=env_kwargs, eval_env_kwargs=eval_env_kwargs)
    assert run.evaluation_env_kwargs == expected
    assert evaluate.run_env_kwargs(run.to_dict()) == expected


def test_resume_may_change_the_evaluation_kwargs_only(short_episodes: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    with pytest.raises(SystemExit) as info:
        train_main(["--resume", str(short_episodes), "--env-kwargs", '{"max_episode_steps": 30}',
                    "--no-progress", "--no-tensorboard"])
    assert info.value.code == 2
    assert "--env-kwargs" in capsys.readouterr().err
    assert train_main(["--resume", str(short_episodes), "--total-steps", "220",
                       "--eval-env-kwargs", json.dumps(HALF), "--no-progress",
                       "--no-tensorboard"]) == 0
    config = json.loads((short_episodes / "config.json").read_text())
    assert config["env_kwargs"] == {"max_episode_steps": 20}
    assert config["eval_env_kwargs"] == HALF
    assert _lengths(short_episodes)[-1] == 20


SPEC = f"""
name = "short"
[grid]
seed = [0, 1]
[train]
env = "{DI}"
total_steps = 200
env_kwargs = {{ max_episode_steps = 50 }}
eval_env_kwargs = {{}}
[eval]
episodes = 2
"""


def test_a_sweep_passes_the_kwargs_to_the_run() -> None:
    from agents.runs.options import command_line

    s = sweep.expand(tomllib.loads(SPEC))
    run = sweep.spec.run_config(s.points[0].options)
    assert run.env_kwargs == {"max_episode_steps": 50} and run.eval_env_kwargs == {}
    argv = shlex.split(command_line(sweep.spec.point_options(s.points[0].options)))
    assert json.loads(argv[argv.index("--env-kwargs") + 1]) == {"max_episode_steps": 50}
    assert json.loads(argv[argv.index("--eval-env-kwargs") + 1]) == {}


def test_bad_train_kwargs_in_a_spec_fail_before_anything_runs() -> None:
    text = SPEC.replace("max_episode_steps = 50", "max_episode_step = 50")
    with pytest.raises(sweep.SpecError, match=r"\[train\]/\[grid\] env_kwargs") as info:
        sweep.expand(tomllib.loads(text))
    assert "max_episode_step" in str(info.value)
