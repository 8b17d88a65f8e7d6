"""Export a trained run's policy as a standalone model: observation -> action in env units.

    python -m agents.export RUN_DIR --format torch --out policy.pt2
    python -m agents.export RUN_DIR --format onnx --out policy.onnx  # the "onnx" extra

The exported model maps a float32 observation batch ``(B, obs_dim)`` to the action batch
``(B, act_dim)`` **in the env's units**: the actor's ``[-1, 1]`` output is rescaled to the
action bounds inside the graph (``low + (a + 1) / 2 * (high - low)``, then clipped to the bounds,
as ``agents.evaluate`` sends actions), so nothing else is needed to deploy it. It loads without
this package:

* torch: ``torch.export.load(FILE).module()(obs)`` (a ``torch.export`` program of aten ops);
* ONNX: ``onnxruntime.InferenceSession(FILE).run(None, {"obs": obs})`` (exported with
  ``torch.onnx.export(..., dynamo=True)``; input ``obs``, output ``action``).

Both carry the run's metadata (env id, actor, dims, bounds, step): the torch file as the extra
file ``smoothgym.json``, the ONNX file in its ``metadata_props``. After writing, the file is
loaded back and compared with the Python policy (``agents.runs.evaluate.load_policy``) on
``--check`` observations; the largest difference is printed, and a difference above the
tolerance is an error (exit 1).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.runs.checkpoint import POLICY_FORMAT, POLICY_NAME, load_file
from smoothgym import validation

FORMATS = ("torch", "onnx")
METADATA_FILE = "smoothgym.json"
ONNX_PACKAGES = ("onnx", "onnxruntime", "onnxscript")
#: Largest |exported - Python| allowed, relative to the action half-range (float32 arithmetic
#: in the graph vs float64 rescaling in ``ActorPolicy``).
RELATIVE_TOLERANCE = 1e-5


class EnvUnitPolicy(nn.Module):
    """``actor`` (observations -> [-1, 1]) followed by the rescale to ``[low, high]``."""

    def __init__(self, actor: nn.Module, low: np.ndarray, high: np.ndarray) -> None:
        super().__init__()
        self.actor = actor
        low64, high64 = np.asarray(low, np.float64), np.asarray(high, np.float64)
        self.register_buffer("low", torch.as_tensor(low64, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high64, dtype=torch.float32))
        self.register_buffer("scale", torch.as_tensor((high64 - low64) / 2, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = self.actor(obs)
        return torch.clamp(self.low + (a + 1.0) * self.scale, self.low, self.high)


def env_unit_module(run_dir: str | Path) -> tuple[EnvUnitPolicy, dict[str, Any]]:
    """The run's actor with the rescale as one eval-mode module, and the export metadata."""
    from agents.runs.evaluate import load_policy

    policy, run = load_policy(run_dir)
    module = EnvUnitPolicy(policy.actor, policy.low, policy.low + 2 * policy.half).eval()
    obs_dim, _ = load_file(Path(run_dir) / POLICY_NAME, POLICY_FORMAT)["dims"]
    meta = {"format": "smoothgym-policy-export", "version": 1, "env": run.get("env"),
            "actor": run.get("actor"), "obs_dim": int(obs_dim),
            "act_dim": int(module.low.shape[0]), "action_low": module.low.tolist(),
            "action_high": module.high.tolist(), "input": "obs", "output": "action",
            "action_units": "env"}
    return module, meta


def export_torch(module: nn.Module, obs_dim: int, path: Path, meta: dict[str, Any]) -> None:
    """``torch.export`` with a dynamic batch dimension, saved with the metadata."""
    example = torch.zeros(2, obs_dim)
    batch = torch.export.Dim("batch")
    with torch.no_grad():
        program = torch.export.export(module, (example,), dynamic_shapes={"obs": {0: batch}})
    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:  # a buffer: any file name, not only *.pt2
            torch.export.save(program, f, extra_files={METADATA_FILE: json.dumps(meta)})

    _atomic(path, write)


def export_onnx(module: nn.Module, obs_dim: int, path: Path, meta: dict[str, Any]) -> None:
    """``torch.onnx.export(dynamo=True)``, input ``obs`` / output ``action``, with metadata."""
    import onnx

    example = torch.zeros(2, obs_dim)
    batch = torch.export.Dim("batch")
    with torch.no_grad():
        program = torch.onnx.export(module, (example,), dynamo=True, input_names=["obs"],
                                    output_names=["action"],
                                    dynamic_shapes={"obs": {0: batch}}, verbose=False)
    model = program.model_proto
    onnx.helper.set_model_props(model, {"smoothgym": json.dumps(meta)})
    onnx.checker.check_model(model)
    _atomic(path, lambda tmp: onnx.save(model, tmp))


def _atomic(path: Path, write: Any) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_exported(path: str | Path, fmt: str) -> Any:
    """A callable ``obs (B, obs_dim) float32 ndarray -> actions ndarray`` from an exported file."""
    if fmt == "torch":
        with open(path, "rb") as f:
            program = torch.export.load(f)
        module = program.module()

        def run_torch(obs: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return module(torch.as_tensor(obs, dtype=torch.float32)).numpy()

        return run_torch
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])

    def run_onnx(obs: np.ndarray) -> np.ndarray:
        return session.run(None, {"obs": np.asarray(obs, dtype=np.float32)})[0]

    return run_onnx


def check_observations(meta: dict[str, Any], n: int, seed: int = 0) -> np.ndarray:
    """``n`` observations to compare on: from the run's env (random actions), else N(0, 1)."""
    rng = np.random.default_rng(seed)
    obs_dim = int(meta["obs_dim"])
    try:
        import gymnasium as gym

        import smoothgym  # noqa: F401 - registers the SmoothGym envs

        env = gym.make(meta["env"])
    except Exception:  # noqa: BLE001 - any env problem: fall back to synthetic observations
        return rng.standard_normal((n, obs_dim)).astype(np.float32)
    rows: list[np.ndarray] = []
    try:
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        env.action_space.seed(int(rng.integers(2**31)))
        while len(rows) < n:
            rows.append(np.asarray(obs, dtype=np.float32).reshape(-1))
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                obs, _ = env.reset(seed=int(rng.integers(2**31)))
    finally:
        env.close()
    out = np.stack(rows)
    if out.shape[1] != obs_dim:
        return rng.standard_normal((n, obs_dim)).astype(np.float32)
    return out


def python_actions(run_dir: str | Path, obs: np.ndarray) -> np.ndarray:
    """Actions of ``agents.runs.evaluate.load_policy`` (float64, env units), one observation
    each."""
    from agents.runs.evaluate import load_policy

    policy, _ = load_policy(run_dir)
    return np.stack([policy(o) for o in obs])


def max_error(run_dir: str | Path, path: str | Path, fmt: str, meta: dict[str, Any],
              n: int) -> tuple[float, float]:
    """(largest |exported - Python| over ``n`` observations, the tolerance for it)."""
    obs = check_observations(meta, n)
    want = python_actions(run_dir, obs)
    got = load_exported(path, fmt)(obs).astype(np.float64)
    half = (np.asarray(meta["action_high"]) - np.asarray(meta["action_low"])) / 2
    tol = RELATIVE_TOLERANCE * float(np.max(half))
    return float(np.max(np.abs(got - want))), tol


def check_export_args(run_dir: str | Path, out: str | Path, fmt: str, check: int) -> None:
    """ValueError naming the first bad argument of :func:`export_run` (before any work)."""
    run_dir, out = Path(run_dir), Path(out)
    if not run_dir.is_dir():
        raise ValueError(f"run directory {run_dir} does not exist")
    if not (run_dir / POLICY_NAME).is_file():
        raise ValueError(f"{run_dir} holds no {POLICY_NAME} (not a finished or checkpointed run)")
    if out.is_dir():
        raise ValueError(f"--out {out} is a directory; give a file name")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"--out {out}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"--out {out}: directory {parent} is not writable")
    validation.nonnegative_int(check, "--check")
    if fmt not in FORMATS:
        raise ValueError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if fmt == "onnx":
        missing = [m for m in ONNX_PACKAGES if importlib.util.find_spec(m) is None]
        if missing:
            raise ValueError(f"--format onnx needs {', '.join(missing)}: pip install "
                             "\"smoothgym[onnx]\"")


@dataclass
class ExportResult:
    """What :func:`export_run` wrote: the file, its metadata and the check against Python
    (``max_error`` and ``tolerance`` in env action units; None without a check)."""

    path: Path
    format: str
    meta: dict[str, Any]
    max_error: float | None = None
    tolerance: float | None = None

    @property
    def matches(self) -> bool:
        """Whether the exported model matches the Python policy (True without a check)."""
        return self.max_error is None or (math.isfinite(self.max_error)
                                          and self.max_error <= float(self.tolerance or 0.0))


def export_run(run_dir: str | Path, out: str | Path, fmt: str = "torch", *,
               check: int = 1000) -> ExportResult:
    """Export the run's policy to ``out`` (``fmt``: ``"torch"`` or ``"onnx"``), then compare
    the written file with the Python policy on ``check`` observations (0: no check)."""
    check_export_args(run_dir, out, fmt, check)
    module, meta = env_unit_module(run_dir)
    out = Path(out)
    export = export_torch if fmt == "torch" else export_onnx
    export(module, int(meta["obs_dim"]), out, meta)
    result = ExportResult(out, fmt, meta)
    if check:
        result.max_error, result.tolerance = max_error(run_dir, out, fmt, meta, check)
    return result
