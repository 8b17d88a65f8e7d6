"""``agents.evaluate --env-kwargs``: validated before any episode, passed to ``gym.make``,
recorded in the evaluation JSON."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import agents.runs.evaluate as evaluate
from agents.evaluate import main as evaluate_main
from agents.train import main as train_main

DI = "SmoothGym/DoubleIntegrator-v0"
TINY = ["--total-steps", "200", "--random-steps", "100", "--learning-starts", "100",
        "--buffer-size", "1000", "--actor-hidden", "8", "--critic-hidden", "8",
        "--no-progress", "--no-tensorboard", "--eval-episodes", "0"]


@pytest.fixture(scope="module")
def di_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "di"
    assert train_main(["--env", DI, "--out", str(out), *TINY]) == 0
    return out


@pytest.fixture
def recorded(monkeypatch: pytest.MonkeyPatch) -> list[np.ndarray]:
    """Every observation the evaluated policy sees (the CLI's policy, wrapped)."""
    seen: list[np.ndarray] = []
    real = evaluate.load_policy

    def load(run_dir: Any, imports: Any = ()) -> Any:
        policy, run = real(run_dir, imports)

        class Recording:
            methods = policy.methods

            def __call__(self, obs: np.ndarray) -> np.ndarray:
                seen.append(np.array(obs, dtype=np.float64))
                return policy(obs)

        return Recording(), run

    monkeypatch.setattr(evaluate, "load_policy", load)
    return seen


def _starts(seen: list[np.ndarray], lengths: list[int]) -> np.ndarray:
    """The first observation of each episode (episodes are consecutive in ``seen``)."""
    assert sum(lengths) == len(seen)
    return np.array([seen[i] for i in np.cumsum([0, *lengths[:-1]])])


def test_env_kwargs_set_the_evaluation_starts(di_run: Path, tmp_path: Path,
                                               recorded: list[np.ndarray]) -> None:
    """Starts U[-0.5, 0.5]^2 instead of the env's U[-1, 1]^2, from the same uniform draws."""
    episodes = 12
    default_json, half_json = tmp_path / "default.json", tmp_path / "half.json"
    assert evaluate_main([str(di_run), "--episodes", str(episodes), "--obs-noise", "0",
                          "--seed", "10000", "--json", str(default_json)]) == 0
    full = _starts(recorded, json.loads(default_json.read_text())["results"]["0"]["lengths"])
    recorded.clear()
    kwargs = {"init_low": -0.5, "init_high": 0.5}
    assert evaluate_main([str(di_run), "--episodes", str(episodes), "--obs-noise", "0",
                          "--seed", "10000", "--env-kwargs", json.dumps(kwargs),
                          "--json", str(half_json)]) == 0
    data = json.loads(half_json.read_text())
    half = _starts(recorded, data["results"]["0"]["lengths"])
    assert data["env_kwargs"] == kwargs
    assert json.loads(default_json.read_text())["env_kwargs"] == {}
    # start = low + (high - low) * u with the same u per seed: -0.5 + u = (-1 + 2u) / 2
    np.testing.assert_allclose(half, full / 2, rtol=0, atol=1e-7)
    assert np.all(np.abs(half) <= 0.5)
    assert np.any(np.abs(full) > 0.5)  # the default square really is wider


def test_cli_env_kwargs_equal_the_python_api(di_run: Path, tmp_path: Path) -> None:
    """The CLI's numbers equal evaluate_policy(make_kwargs=...) on the same seeds."""
    policy, run = evaluate.load_policy(di_run)
    kwargs = {"init_low": [-0.5, 0.0], "init_high": [0.5, 0.0]}
    out = tmp_path / "e.json"
    assert evaluate_main([str(di_run), "--episodes", "3", "--obs-noise", "0.1", "--seed", "7",
                          "--env-kwargs", json.dumps(kwargs), "--json", str(out)]) == 0
    direct = evaluate.evaluate_policy(policy, run["env"], episodes=3, obs_noise=0.1, seed=7,
                                      make_kwargs=kwargs)
    got = json.loads(out.read_text())["results"]["0.1"]
    assert got["returns"] == direct.returns and got["fluctuations"] == direct.fluctuations


@pytest.mark.parametrize(("text", "needle"), [
    ("[1, 2]", "expected a JSON object"),
    ('"init_low"', "expected a JSON object"),
    ("{init_low: 1}", "not valid JSON"),
    ('{"init_lo": -0.5}', "unexpected keyword argument 'init_lo'"),
    ('{"init_low": 1, "init_high": -1}', "low must be <= high"),
])
def test_bad_env_kwargs_exit_2_before_any_episode(
        text: str, needle: str, di_run: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    ran: list[Any] = []
    monkeypatch.setattr(evaluate, "evaluate_policy", lambda *a, **k: ran.append(a))
    out = tmp_path / "e.json"
    with pytest.raises(SystemExit) as info:
        evaluate_main([str(di_run), "--episodes", "2", "--env-kwargs", text,
                       "--json", str(out)])
    err = capsys.readouterr().err
    assert info.value.code == 2, err
    assert "--env-kwargs" in err and needle in err and "Traceback" not in err
    assert not ran and not out.exists()


def test_check_env_kwargs_accepts_the_vehicle_reference_start() -> None:
    evaluate.check_env_kwargs("SmoothGym/VehicleSine-v0", {"init_errors": [0, 0, 0, 0]})
    with pytest.raises(ValueError, match="--env-kwargs .*init_errors"):
        evaluate.check_env_kwargs("SmoothGym/VehicleSine-v0", {"init_errors": [0, 0]})


def test_actor_policy_on_a_batch_equals_one_call_per_observation() -> None:
    import torch

    torch.manual_seed(0)
    actor = torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.Tanh())
    policy = evaluate.ActorPolicy(actor, np.array([-5.0, 0.0]), np.array([5.0, 2.0]))
    obs = np.random.default_rng(1).normal(size=(6, 3))
    batch = policy(obs)
    assert batch.shape == (6, 2)
    np.testing.assert_allclose(batch, np.stack([policy(o) for o in obs]), rtol=1e-6)
    with torch.no_grad():  # the affine map low + (a + 1) * half, by hand
        a = actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(batch[:, 0], 5.0 * a[:, 0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(batch[:, 1], a[:, 1] + 1.0, rtol=1e-5, atol=1e-6)
