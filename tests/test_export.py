"""``python -m agents.export``: standalone torch / ONNX policies equal the Python policy."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.export import main as export_main
from agents.runs.evaluate import load_policy
from agents.runs.export import RELATIVE_TOLERANCE

REPO = Path(__file__).resolve().parents[1]
ENV = "SmoothGym/DoubleIntegrator-v0"
ACTORS = ["mlp", "lipsnet-l"]
TINY = ["--random-steps", "100", "--learning-starts", "100", "--buffer-size", "1000",
        "--actor-hidden", "16", "16", "--critic-hidden", "16", "--no-progress",
        "--no-tensorboard", "--eval-episodes", "0"]
HAVE_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxruntime", "onnxscript"))
FORMATS = ["torch", pytest.param("onnx", marks=[pytest.mark.slow, pytest.mark.skipif(
    not HAVE_ONNX, reason="onnx, onnxruntime or onnxscript not installed (the 'onnx' extra)")])]
N_OBS = 1000
# One test worker runs this module (pytest -n with --dist loadgroup): its runs and exports
# (module fixtures) are made once.
pytestmark = pytest.mark.xdist_group("export")

#: Loads every exported file with agents, lipsnet and smoothgym made unimportable.
STANDALONE = r"""
import json, sys
for name in ("agents", "lipsnet", "smoothgym"):
    sys.modules[name] = None  # any import of them now raises ImportError
import numpy as np
jobs = json.loads(sys.argv[1])
for path, fmt, obs_path, out_path in jobs:
    obs = np.load(obs_path)
    if fmt == "torch":
        import torch
        with open(path, "rb") as f:
            module = torch.export.load(f).module()
        with torch.no_grad():
            act = module(torch.as_tensor(obs)).numpy()
    else:
        import onnxruntime as ort
        act = ort.InferenceSession(path, providers=["CPUExecutionProvider"]).run(
            None, {"obs": obs})[0]
    np.save(out_path, act)
"""


def check_observations(n: int, seed: int) -> np.ndarray:
    """``n`` observations of the double integrator visited by random actions."""
    import gymnasium as gym

    rng = np.random.default_rng(seed)
    env = gym.make(ENV)
    env.action_space.seed(seed)
    rows, (obs, _) = [], env.reset(seed=seed)
    while len(rows) < n:
        rows.append(np.asarray(obs, np.float32))
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
    env.close()
    return np.stack(rows)


def python_actions(run_dir: Path, obs: np.ndarray) -> np.ndarray:
    """The actions of agents.evaluate's policy (float64, env units), one observation each."""
    policy, _ = load_policy(run_dir)
    return np.stack([policy(o) for o in obs])


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from agents.train import main as train_main

    root = tmp_path_factory.mktemp("export")
    out = {}
    for actor in ACTORS:
        extra = ["--k-hidden", "8"] if actor == "lipsnet-l" else []
        run = root / actor
        assert train_main(["--env", ENV, "--actor", actor, "--total-steps", "300", "--out",
                           str(run), *TINY, *extra]) == 0
        out[actor] = run
    return out


def _export_all(runs: dict[str, Path], root: Path, formats: list[str]) -> dict:
    """Every (actor, format) exported, then run by a process that cannot import the package."""
    jobs, result = [], {}
    for actor, run in runs.items():
        obs = check_observations(N_OBS, seed=1)
        obs[: N_OBS // 10] *= 50.0  # also far outside the visited states (saturated tanh)
        np.save(root / f"{actor}.obs.npy", obs)
        for fmt in formats:
            path = root / f"{actor}.{fmt}"
            assert export_main([str(run), "--format", fmt, "--out", str(path),
                                "--check", "0"]) == 0
            jobs.append([str(path), fmt, str(root / f"{actor}.obs.npy"),
                         str(root / f"{actor}.{fmt}.act.npy")])
            result[actor, fmt] = (path, root / f"{actor}.{fmt}.act.npy", obs)
    env = {**os.environ, "PYTHONPATH": ""}  # nothing of the repository on the path
    subprocess.run([sys.executable, "-c", STANDALONE, json.dumps(jobs)], check=True,
                   cwd=root, env=env, timeout=600)
    return result


@pytest.fixture(scope="module")
def exported_torch(runs, tmp_path_factory) -> dict:
    return _export_all(runs, tmp_path_factory.mktemp("torch"), ["torch"])


@pytest.fixture(scope="module")
def exported_onnx(runs, tmp_path_factory) -> dict:
    return _export_all(runs, tmp_path_factory.mktemp("onnx"), ["onnx"])


@pytest.fixture
def exported(request, fmt):
    """The files of format ``fmt`` (ONNX export takes ~20 s per model: marked slow)."""
    return request.getfixturevalue(f"exported_{fmt}")


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("actor", ACTORS)
def test_exported_policy_equals_python_policy_in_env_units(runs, exported, actor, fmt):
    path, act_path, obs = exported[actor, fmt]
    got = np.load(act_path).astype(np.float64)
    want = python_actions(runs[actor], obs)  # agents.evaluate.load_policy, env units
    assert got.shape == want.shape == (N_OBS, 1)
    # DoubleIntegrator's action bounds are [-5, 5]: the rescale happened inside the graph
    assert np.max(np.abs(want)) > 1.0 + 1e-3
    half = 5.0
    # float32 graph vs float64 rescale in ActorPolicy: within 1e-5 of the half-range (5e-5)
    np.testing.assert_allclose(got, want, rtol=0, atol=RELATIVE_TOLERANCE * half)
    assert np.all(got >= -5.0) and np.all(got <= 5.0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_exported_file_carries_the_metadata(runs, exported, fmt):
    path = exported["lipsnet-l", fmt][0]
    if fmt == "torch":
        import torch

        extra = {"smoothgym.json": ""}
        with open(path, "rb") as f:
            torch.export.load(f, extra_files=extra)
        meta = json.loads(extra["smoothgym.json"])
    else:
        import onnx

        props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
        meta = json.loads(props["smoothgym"])
    assert meta["env"] == ENV and meta["actor"] == "lipsnet-l"
    assert (meta["obs_dim"], meta["act_dim"]) == (2, 1)
    assert (meta["action_low"], meta["action_high"]) == ([-5.0], [5.0])
    assert meta["action_units"] == "env"


def test_cli_checks_its_own_export(runs, tmp_path, capsys):
    out = tmp_path / "p.pt2"
    assert export_main([str(runs["mlp"]), "--format", "torch", "--out", str(out),
                        "--check", "200"]) == 0
    printed = capsys.readouterr().out
    assert "max |exported - Python controller| over 200 steps of evaluation episodes" in printed
    err = float(printed.split("episodes: ")[1].split()[0])
    assert err <= RELATIVE_TOLERANCE * 5.0


@pytest.mark.parametrize("args, message", [
    (["{nowhere}", "--format", "torch", "--out", "{tmp}/x"], "does not exist"),
    (["{empty}", "--format", "torch", "--out", "{tmp}/x"], "holds no policy.pt"),
    (["{run}", "--format", "torch", "--out", "{tmp}"], "is a directory"),
    (["{run}", "--format", "torch", "--out", "{tmp}/no/such/x"], "does not exist"),
    (["{run}", "--format", "torch", "--out", "{tmp}/x", "--check", "-1"], "--check"),
    (["{run}", "--format", "tflite", "--out", "{tmp}/x"], "invalid choice"),
    (["{run}", "--out", "{tmp}/x"], "--format"),
])
def test_bad_arguments_exit_2_before_any_work(runs, tmp_path, capsys, args, message):
    (tmp_path / "empty").mkdir()
    subs = {"nowhere": str(tmp_path / "nowhere"), "empty": str(tmp_path / "empty"),
            "run": str(runs["mlp"]), "tmp": str(tmp_path)}
    with pytest.raises(SystemExit) as exc:
        export_main([a.format(**subs) for a in args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
