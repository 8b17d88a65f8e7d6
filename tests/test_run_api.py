"""The run API (``agents.runs``): a run trained, evaluated and exported from Python is the run
the command lines make with the same options, file for file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from agents.evaluate import main as evaluate_main
from agents.export import main as export_main
from agents.runs import (
    EvalProtocol,
    RunConfig,
    evaluate_run,
    export_run,
    make_run_config,
    resume_run,
    train_run,
)
from agents.runs.checkpoint import CHECKPOINT_FORMAT, POLICY_FORMAT, load_file
from agents.runs.export import load_exported
from agents.train import main as train_main

DI = "SmoothGym/DoubleIntegrator-v0"
OPTIONS = {"env": DI, "actor": "lipsnet-l", "total_steps": 300, "random_steps": 100,
           "learning_starts": 100, "buffer_size": 1000, "checkpoint_every": 100,
           "actor_hidden": [8, 8], "critic_hidden": [8, 8], "seed": 3, "eval_episodes": 2,
           "method": ["caps:sigma=0.1"], "obs_noise": 0.05}
FLAGS = ["--env", DI, "--actor", "lipsnet-l", "--total-steps", "300", "--random-steps", "100",
         "--learning-starts", "100", "--buffer-size", "1000", "--checkpoint-every", "100",
         "--actor-hidden", "8", "8", "--critic-hidden", "8", "8", "--seed", "3",
         "--eval-episodes", "2", "--method", "caps:sigma=0.1", "--obs-noise", "0.05",
         "--no-progress", "--no-tensorboard"]
PROTOCOL = EvalProtocol(episodes=2, obs_noise=(0, 0.1), seed=123)


def equal(a: Any, b: Any) -> bool:
    """Recursive equality with tensors and arrays compared bit for bit."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and \
            a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b


@pytest.fixture(scope="module")
def both(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp("api")
    api, cli = root / "api", root / "cli"
    result = train_run(make_run_config(OPTIONS), api, progress=False, tensorboard=False)
    assert result.step == 300 and result.stopped_by is None
    assert result.evaluation is not None and len(result.evaluation.returns) == 2
    assert train_main([*FLAGS, "--out", str(cli)]) == 0
    return root, api, cli


def test_the_api_run_is_the_command_line_run(both: tuple[Path, Path, Path]) -> None:
    _, api, cli = both
    assert json.loads((api / "config.json").read_text()) == \
        json.loads((cli / "config.json").read_text())
    a, b = (load_file(d / "checkpoint.pt", CHECKPOINT_FORMAT) for d in (api, cli))
    assert equal(a["agent"], b["agent"])  # networks, optimizers, buffer, RNG states, env
    assert equal(a["run"], b["run"])
    p, q = (load_file(d / "policy.pt", POLICY_FORMAT) for d in (api, cli))
    assert equal(p, q)
    assert (api / "evaluation.json").read_text() == (cli / "evaluation.json").read_text()
    assert (api / "progress.csv").read_text().splitlines()[0] == \
        (cli / "progress.csv").read_text().splitlines()[0]


def test_evaluate_and_export_through_the_api_equal_the_command_lines(
        both: tuple[Path, Path, Path]) -> None:
    root, api, cli = both
    evaluation = evaluate_run(api, PROTOCOL)
    assert [label for label, _ in evaluation.rows] == ["0", "0.1"]
    assert all(len(r.returns) == 2 for _, r in evaluation.rows)
    out = root / "cli-eval.json"
    assert evaluate_main([str(cli), "--episodes", "2", "--obs-noise", "0", "0.1", "--seed",
                          "123", "--json", str(out)]) == 0
    from_cli = json.loads(out.read_text())
    assert {k: v for k, v in from_cli.items() if k != "run_dir"} == \
        {k: v for k, v in json.loads(json.dumps(evaluation.payload)).items() if k != "run_dir"}
    exported = export_run(api, root / "api.pt2", "torch", check=64)
    assert exported.matches and exported.max_error is not None
    assert export_main([str(cli), "--format", "torch", "--out", str(root / "cli.pt2"),
                        "--check", "0"]) == 0
    obs = np.random.default_rng(0).standard_normal((16, 2)).astype(np.float32)
    np.testing.assert_array_equal(load_exported(root / "api.pt2", "torch")(obs),
                                  load_exported(root / "cli.pt2", "torch")(obs))


def test_a_config_round_trips_and_extends_by_resuming(tmp_path: Path) -> None:
    config = make_run_config({**OPTIONS, "total_steps": 200})
    assert RunConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    train_run(config, tmp_path / "r", progress=False, tensorboard=False)
    more = resume_run(tmp_path / "r", {"total_steps": 300}, progress=False, tensorboard=False)
    assert more.step == 300 and more.config.total_steps == 300
    with pytest.raises(ValueError, match="--seed 4 differs"):
        resume_run(tmp_path / "r", {"seed": 4})


def test_bad_options_are_named_before_anything_is_written(tmp_path: Path) -> None:
    for options, message in (({**OPTIONS, "total_steps": -1}, "--total-steps"),
                             ({**OPTIONS, "batch_size": 0}, "batch_size"),
                             ({**OPTIONS, "k_init": -1.0}, "k_init"),
                             ({**OPTIONS, "method": ["nope"]}, "unknown method 'nope'")):
        with pytest.raises(ValueError, match=message):
            train_run(make_run_config(options), tmp_path / "never", progress=False)
    assert not (tmp_path / "never").exists()
