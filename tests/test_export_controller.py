"""An exported policy is the controller ``agents.evaluate`` scores: the smoothing methods'
wrappers inside the graph, their state as explicit inputs and outputs, the network actually
trained in the metadata, a tolerance that a correct export meets, the checkpoints' file mode."""

from __future__ import annotations

import importlib.util
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents.methods import SmoothingMethod, register_method
from agents.methods.registry import _REGISTRY
from agents.runs import EvalProtocol, evaluate_policy, evaluate_run, make_run_config, train_run
from agents.runs.export import (
    FLOAT32_FACTOR,
    RELATIVE_TOLERANCE,
    EnvUnitPolicy,
    ExportedController,
    export_run,
    read_metadata,
)

ENV = "SmoothGym/DoubleIntegrator-v0"
HAVE_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxruntime", "onnxscript"))
#: Untrained runs (random weights are as good as trained ones for the equivalence); methods
#: with state: the history window, the action filter, both.
METHODS = {
    "history": ["lipsnet++:history=4,hidden_sizes=(16,)"],
    "filter": ["action-filter:beta=0.3"],
    "filter-unobserved": ["action-filter:beta=0.5,observe=False"],
    "filter-then-history": ["action-filter:beta=0.3", "lipsnet++:history=3,hidden_sizes=(16,)"],
}
#: One test worker runs this module (pytest -n, --dist loadgroup): its runs are made once.
pytestmark = pytest.mark.xdist_group("export-controller")


def _run(root: Path, name: str, **options) -> Path:
    config = make_run_config({"env": ENV, "total_steps": 1, "eval_episodes": 0,
                              "critic_hidden": [8], "obs_noise": 0.1, **options})
    train_run(config, root / name, progress=False, tensorboard=False)
    return root / name


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("controller")
    out = {name: _run(root, name, method=specs, actor_hidden=[16])
           for name, specs in METHODS.items()}
    out["plain"] = _run(root, "plain", actor_hidden=[16])
    return out


def _scores(run_dir: Path, exported: Path, fmt: str) -> tuple:
    """(agents.evaluate's scores, the exported file's scores on the bare env)."""
    protocol = EvalProtocol(episodes=2, obs_noise=(0.1,), seed=123)
    want = evaluate_run(run_dir, protocol).rows[0][1]
    got = evaluate_policy(ExportedController(exported, fmt), ENV, episodes=2, obs_noise=0.1,
                          seed=123)
    return want, got


@pytest.mark.parametrize("name", list(METHODS))
def test_the_exported_controller_scores_what_agents_evaluate_scores(runs, tmp_path, name):
    out = tmp_path / "policy.pt2"
    result = export_run(runs[name], out, "torch", check=300)
    assert result.matches, (result.max_error, result.tolerance)
    meta = result.meta
    # the env's own observation in, the state of the methods' wrappers in and out
    assert meta["obs_dim"] == 2 and meta["state_dim"] > 1
    assert meta["inputs"] == ["obs", "state"] and meta["outputs"] == ["action", "next_state"]
    assert [m["name"] for m in meta["methods"]] == [s.split(":")[0] for s in METHODS[name]]
    assert meta["network"] == ("lipsnet++" if "history" in name else "mlp")
    assert read_metadata(out, "torch") == meta
    want, got = _scores(runs[name], out, "torch")
    np.testing.assert_allclose(got.returns, want.returns, rtol=1e-5)
    np.testing.assert_allclose(got.fluctuations, want.fluctuations, rtol=1e-4, atol=1e-7)


def test_state_zeros_start_an_episode_and_rows_are_independent(runs, tmp_path):
    """A batch row of zeros restarts that row only; the next state carries the window."""
    from agents.runs.export import load_exported

    out = tmp_path / "h.pt2"
    export_run(runs["history"], out, "torch", check=0)
    run = load_exported(out, "torch")
    obs = np.array([[1.0, 2.0], [3.0, 4.0]], np.float32)
    a0, s0 = run(obs, np.zeros((2, 7), np.float32))
    # a new episode: the window is 4 copies of the first observation
    np.testing.assert_array_equal(s0, [[1, 1, 2, 1, 2, 1, 2], [1, 3, 4, 3, 4, 3, 4]])
    later = np.array([[5.0, 6.0], [7.0, 8.0]], np.float32)
    restart = s0.copy()
    restart[1] = 0.0
    _, s1 = run(later, restart)
    np.testing.assert_array_equal(s1[0], [1, 1, 2, 1, 2, 5, 6])   # shifted window
    np.testing.assert_array_equal(s1[1], [1, 7, 8, 7, 8, 7, 8])   # row 1 started again
    single, _ = run(obs[:1], np.zeros((1, 7), np.float32))
    np.testing.assert_allclose(single, a0[:1], rtol=0, atol=1e-6)


def test_a_stateless_run_still_exports_obs_to_action(runs, tmp_path):
    result = export_run(runs["plain"], tmp_path / "p.pt2", "torch", check=200)
    assert result.matches and result.meta["state_dim"] == 0
    assert result.meta["inputs"] == ["obs"] and result.meta["outputs"] == ["action"]


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_ONNX, reason="needs the 'onnx' extra")
def test_the_onnx_controller_scores_what_agents_evaluate_scores(runs, tmp_path):
    out = tmp_path / "policy.onnx"
    result = export_run(runs["filter-then-history"], out, "onnx", check=300)
    assert result.matches and read_metadata(out, "onnx")["state_dim"] == result.meta["state_dim"]
    want, got = _scores(runs["filter-then-history"], out, "onnx")
    np.testing.assert_allclose(got.returns, want.returns, rtol=1e-5)


@register_method
@dataclass
class _DoubledObservation(SmoothingMethod):
    """A method with an evaluation wrapper and no export stage."""

    name = "test-doubled-observation"
    paper = "none"

    def wrap_env(self, env: gym.Env, *, training: bool) -> gym.Env:
        return gym.wrappers.TransformObservation(env, lambda o: 2 * o, env.observation_space)


def test_a_method_whose_wrapper_has_no_stage_is_refused(tmp_path):
    try:
        run = _run(tmp_path, "custom", method=["test-doubled-observation"])
        with pytest.raises(ValueError, match="'test-doubled-observation' wraps the evaluation "
                                             "env.*not exported"):
            export_run(run, tmp_path / "x.pt2", "torch")
        assert not (tmp_path / "x.pt2").exists()
    finally:
        _REGISTRY.pop("test-doubled-observation", None)


# -- the tolerance ----------------------------------------------------------------------------


@pytest.mark.parametrize("k_init", [1.0, 50.0, 200.0])
def test_a_correct_lipsnet_export_meets_its_tolerance(tmp_path, k_init):
    """A large initial K (table 13's 50 and more) amplifies float32 rounding inside LipsNet-L
    beyond a fixed 1e-5 of the action range; the tolerance scales with the Python policy's
    own float32 error, so a correct export passes."""
    run = _run(tmp_path, "run", actor="lipsnet-l", k_init=k_init, obs_noise=0.0)
    result = export_run(run, tmp_path / "p.pt2", "torch", check=1000)
    assert result.checked > 100  # steps of evaluation episodes (some end early)
    assert result.matches, (result.max_error, result.tolerance, result.float32_error)
    assert result.tolerance == pytest.approx(max(RELATIVE_TOLERANCE * 5.0,
                                                 FLOAT32_FACTOR * result.float32_error))


def test_the_check_catches_a_wrong_export(runs, tmp_path, monkeypatch):
    """An export off by 2e-4 of the action range fails the check."""
    forward = EnvUnitPolicy.forward
    monkeypatch.setattr(EnvUnitPolicy, "forward", lambda self, obs: forward(self, obs) + 1e-3)
    result = export_run(runs["plain"], tmp_path / "p.pt2", "torch", check=200)
    assert not result.matches and result.max_error == pytest.approx(1e-3, rel=1e-2)


# -- file mode ---------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["torch", pytest.param("onnx", marks=[pytest.mark.slow,
                                 pytest.mark.skipif(not HAVE_ONNX, reason="needs onnx")])])
def test_exported_files_get_the_mode_of_checkpoints(runs, tmp_path, fmt):
    old = os.umask(0o022)
    try:
        out = tmp_path / f"p.{fmt}"
        export_run(runs["plain"], out, fmt, check=0)
    finally:
        os.umask(old)
    mode = stat.S_IMODE(out.stat().st_mode)
    assert mode == 0o644 == stat.S_IMODE((runs["plain"] / "policy.pt").stat().st_mode)
    assert not list(tmp_path.glob(".*.tmp"))  # no temp file left behind

