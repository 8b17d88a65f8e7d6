"""Export a trained run as a standalone model: the controller ``agents.evaluate`` scores.

    python -m agents.export RUN_DIR --format torch --out policy.pt2
    python -m agents.export RUN_DIR --format onnx --out policy.onnx  # the "onnx" extra

The exported model takes the env's float32 observation batch ``(B, obs_dim)`` (what
``agents.algorithms.envs.make_env`` gives: flattened, float32, before any smoothing method)
and returns the action batch ``(B, act_dim)`` **in the env's units**, the action the env
executes. Inside the graph: each smoothing method's evaluation wrappers (LipsNet++'s history
window, the action filter; :mod:`agents.methods.stages`), the actor, its ``[-1, 1]`` output
rescaled to the action bounds (``low + (a + 1) / 2 * (high - low)``) and clipped to them as
``agents.evaluate`` sends actions, then the wrappers' action transforms.

A run whose methods keep state across steps (a window, a filter) exports a **stateful** model:
``(obs, state) -> (action, next_state)``, ``state`` of shape ``(B, state_dim)``; a row of
zeros starts an episode, and the ``next_state`` of one step is the ``state`` of the next.
Without such methods the model is ``obs -> action``. It loads without this package:

* torch: ``torch.export.load(FILE).module()(obs[, state])`` (a ``torch.export`` program);
* ONNX: ``onnxruntime.InferenceSession(FILE).run(None, {"obs": obs[, "state": state]})``
  (``torch.onnx.export(..., dynamo=True)``; outputs ``action`` [and ``next_state``]).

Both carry the metadata (env id, actor, the network trained, the methods, dims, bounds, state
size, step): the torch file as the extra file ``smoothgym.json``, the ONNX file in its
``metadata_props``. After writing, the file is loaded back and compared, step by step, with
the controller ``agents.evaluate`` runs, along ``check`` steps of evaluation episodes at the
run's training noise; a difference above the tolerance (:func:`tolerance`) is an error.
"""

from __future__ import annotations

import contextlib
import glob
import importlib.util
import json
import logging
import math
import os
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from agents.algorithms.envs import apply_methods, make_env
from agents.methods.stages import ControllerStage
from agents.runs.checkpoint import POLICY_FORMAT, POLICY_NAME, atomic_write, load_file
from smoothgym import validation

__all__ = ["ExportResult", "ExportedController", "check_export_args", "controller_module",
           "env_unit_module", "export_onnx", "export_run", "export_torch", "load_exported",
           "quiet_export_warnings", "read_metadata", "tolerance"]

FORMATS = ("torch", "onnx")
METADATA_FILE = "smoothgym.json"
ONNX_PACKAGES = ("onnx", "onnxruntime", "onnxscript")
#: The smallest tolerance, relative to the action half-range (float32 in the graph).
RELATIVE_TOLERANCE = 1e-5
#: The tolerance is at least this many times the Python policy's own float32 rounding error.
FLOAT32_FACTOR = 10.0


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


class StatefulPolicy(nn.Module):
    """The controller with its methods' stages: ``(obs, state) -> (action, next_state)``.

    ``state[:, 0]`` is 1 after an episode's first step (0: a new episode), then each stage's
    state in method order (:mod:`agents.methods.stages`).
    """

    def __init__(self, policy: EnvUnitPolicy, stages: Sequence[ControllerStage]) -> None:
        super().__init__()
        self.policy, self.stages = policy, nn.ModuleList(stages)
        self.sizes = [int(s.state_dim) for s in stages]
        self.state_dim = 1 + sum(self.sizes)

    def forward(self, obs: torch.Tensor, state: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        first = state[:, :1] < 0.5
        parts = torch.split(state[:, 1:], self.sizes, dim=1)
        memories = []
        for stage, part in zip(self.stages, parts, strict=True):
            obs, memory = stage.observe(obs, part, first)
            memories.append(memory)
        action = self.policy(obs)
        states = []
        for stage, memory in zip(reversed(self.stages), reversed(memories), strict=True):
            action, next_state = stage.act(action, memory)
            states.append(next_state)
        started = torch.ones_like(state[:, :1])
        return action, torch.cat([started, *reversed(states)], dim=1)


def _stages(run: dict[str, Any], methods: Sequence[Any]) -> tuple[list[ControllerStage], int]:
    """The methods' stages on the run's evaluation env, and the env's own observation size;
    ValueError for a method that wraps the evaluation env and has no stage."""
    from agents.runs.evaluate import run_env_kwargs

    env = make_env(run["env"], make_kwargs=run_env_kwargs(run), record_fluctuation=False)
    try:
        obs_dim = gym.spaces.flatdim(env.observation_space)
        stages = []
        for method in methods:
            wrapped = apply_methods(env, [method], training=False)
            if wrapped is env:
                continue
            stage = method.export_stage(wrapped)
            if stage is None:
                raise ValueError(f"method {method.name!r} wraps the evaluation env "
                                 f"({type(wrapped).__name__}) and has no export_stage: the "
                                 f"exported model would not be the controller agents.evaluate "
                                 f"scores, so it is not exported")
            stages.append(stage)
            env = wrapped
    finally:
        env.close()
    return stages, obs_dim


def controller_module(run_dir: str | Path, imports: Sequence[str] = ()
                      ) -> tuple[nn.Module, dict[str, Any]]:
    """The controller of the run as one eval-mode module (what is exported) and its metadata.

    ``EnvUnitPolicy`` (``obs -> action``) without stateful methods, else ``StatefulPolicy``
    (``(obs, state) -> (action, next_state)``).
    """
    from agents.runs.evaluate import load_policy, run_network

    policy, run = load_policy(run_dir, imports)
    module: nn.Module = EnvUnitPolicy(policy.actor, policy.low, policy.low + 2 * policy.half)
    stages, obs_dim = _stages(run, policy.methods)
    if stages:
        module = StatefulPolicy(module, stages)
    record = load_file(Path(run_dir) / POLICY_NAME, POLICY_FORMAT)
    low = np.asarray(record["action_low"], np.float32)
    state_dim = int(getattr(module, "state_dim", 0))
    meta = {"format": "smoothgym-policy-export", "version": 2, "env": run.get("env"),
            "actor": run.get("actor"), "network": run_network(run),
            "methods": list(run.get("methods") or []), "step": record.get("step"),
            "obs_dim": int(obs_dim), "actor_obs_dim": int(record["dims"][0]),
            "act_dim": int(low.shape[0]), "action_low": low.tolist(),
            "action_high": np.asarray(record["action_high"], np.float32).tolist(),
            "inputs": ["obs", "state"] if state_dim else ["obs"],
            "outputs": ["action", "next_state"] if state_dim else ["action"],
            "state_dim": state_dim, "action_units": "env",
            **(policy.source.to_dict() if policy.source else {}),
            "torch": str(torch.__version__)}
    if state_dim:
        meta["state"] = ("zeros start an episode; pass each step's next_state as the next "
                         "step's state")
    return module.eval(), meta


def env_unit_module(run_dir: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """:func:`controller_module` (the name of earlier releases)."""
    return controller_module(run_dir)


def _examples(meta: dict[str, Any]) -> tuple[tuple[torch.Tensor, ...], dict[str, Any]]:
    batch = torch.export.Dim("batch")
    obs = torch.zeros(2, int(meta["obs_dim"]))
    if not meta["state_dim"]:
        return (obs,), {"obs": {0: batch}}
    return (obs, torch.zeros(2, int(meta["state_dim"]))), {"obs": {0: batch},
                                                             "state": {0: batch}}


def export_torch(module: nn.Module, path: Path, meta: dict[str, Any]) -> None:
    """``torch.export`` with a dynamic batch dimension, saved with the metadata."""
    args, shapes = _examples(meta)
    with torch.no_grad():
        program = torch.export.export(module, args, dynamic_shapes=shapes)
    _write_export(path, lambda f: torch.export.save(
        program, f, extra_files={METADATA_FILE: json.dumps(meta)}))


def export_onnx(module: nn.Module, path: Path, meta: dict[str, Any]) -> None:
    """``torch.onnx.export(dynamo=True)`` with the metadata's input / output names."""
    import onnx

    args, shapes = _examples(meta)
    with torch.no_grad():
        program = torch.onnx.export(module, args, dynamo=True, input_names=meta["inputs"],
                                    output_names=meta["outputs"], dynamic_shapes=shapes,
                                    verbose=False)
    model = program.model_proto
    onnx.helper.set_model_props(model, {"smoothgym": json.dumps(meta)})
    onnx.checker.check_model(model)
    _write_export(path, lambda f: f.write(model.SerializeToString()))


def temp_path(path: Path) -> Path:
    """The one temporary file an export to ``path`` writes before renaming it into place: a
    killed export leaves only this name, which the next export of the same target removes."""
    return path.parent / f".{path.name}.export.tmp"


def _write_export(path: Path, write: Any) -> None:
    """:func:`~agents.runs.checkpoint.atomic_write` through :func:`temp_path`, after removing
    what a killed export left (that name, and the random names of earlier versions)."""
    for stale in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        stale.unlink(missing_ok=True)
    atomic_write(path, write, temp=temp_path(path))


def read_metadata(path: str | Path, fmt: str) -> dict[str, Any]:
    """The metadata written into an exported file."""
    if fmt == "torch":
        check_torch_export(path)  # torch.export.load can unpickle: check the archive first
        extra = {METADATA_FILE: ""}
        with open(path, "rb") as f:
            torch.export.load(f, extra_files=extra)
        return json.loads(extra[METADATA_FILE])
    import onnx

    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    return json.loads(props["smoothgym"])


#: Records of a ``torch.export`` archive that torch unpickles when it loads one (its legacy
#: weights, custom and opaque objects); :func:`check_torch_export` refuses an archive with them.
_PICKLED_EXPORT_RECORDS = ("data/weights/model.pt", "data/constants/model.pt",
                           "data/constants/custom_obj_", "data/constants/opaque_obj_")


def check_torch_export(path: str | Path) -> None:
    """ValueError unless ``torch.export.load`` would read ``path`` without unpickling objects.

    ``torch.export.load`` unpickles (``weights_only=False``) the weights and constants an
    archive marks ``use_pickle``, its custom and opaque objects, and its sample inputs when
    they are not plain tensors: a received file could run code. This reads the archive's
    records first and refuses all of those; the files :func:`export_torch` writes have none.
    """
    import io
    import zipfile

    path = Path(path)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(f"{path} is not a torch.export archive ({exc})") from None
    with archive:
        for name in archive.namelist():
            inner = name.split("/", 1)[-1]
            refused = any(inner.startswith(r) for r in _PICKLED_EXPORT_RECORDS) or (
                inner.endswith("_config.json") and b'"use_pickle": true' in archive.read(name))
            if inner.startswith("data/sample_inputs/") and not refused:
                try:
                    torch.load(io.BytesIO(archive.read(name)), weights_only=True)
                except Exception:  # noqa: BLE001 - anything but plain tensors and containers
                    refused = True
            if refused:
                raise ValueError(f"refusing {path}: its record {name!r} would be unpickled by "
                                 f"torch.export.load, which could run code")


def load_exported(path: str | Path, fmt: str) -> Any:
    """A NumPy callable of an exported file: ``obs -> action`` (a stateless model) or
    ``(obs, state) -> (action, next_state)`` (float32 arrays, a batch dimension first).

    A torch file is checked first (:func:`check_torch_export`): loading it runs no code.
    """
    if fmt == "torch":
        check_torch_export(path)
        with open(path, "rb") as f:
            module = torch.export.load(f).module()

        def run_torch(*arrays: np.ndarray) -> Any:
            with torch.no_grad():
                out = module(*(torch.as_tensor(a, dtype=torch.float32) for a in arrays))
            return tuple(o.numpy() for o in out) if isinstance(out, tuple) else out.numpy()

        return run_torch
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]

    def run_onnx(*arrays: np.ndarray) -> Any:
        out = session.run(None, {n: np.asarray(a, np.float32) for n, a in zip(names, arrays,
                                                                               strict=True)})
        return out[0] if len(out) == 1 else tuple(out)

    return run_onnx


class ExportedController:
    """An exported file as a controller of :func:`agents.runs.evaluate.evaluate_policy`.

    Evaluate it on the bare env (no ``methods``: the file holds their wrappers); it keeps
    the state of a stateful model between steps and starts it at zeros on ``reset``. The
    runtime loop a deployment writes, in a few lines.
    """

    def __init__(self, path: str | Path, fmt: str) -> None:
        self.run = load_exported(path, fmt)
        self.state_dim = int(read_metadata(path, fmt)["state_dim"])
        self.state: np.ndarray | None = None

    def reset(self) -> None:
        self.state = None

    def act(self, obs: np.ndarray, info: Any) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if not self.state_dim:
            action = self.run(batch)
        else:
            if self.state is None:
                self.state = np.zeros((batch.shape[0], self.state_dim), np.float32)
            action, self.state = self.run(batch, self.state)
        return action[0] if single else action


@dataclass
class Decisions:
    """What the evaluation's controller saw and did at each step of some episodes: the env's
    observations, the state inputs that reproduce the methods' wrappers, the actor's
    observations and the executed actions."""

    obs: np.ndarray
    state: np.ndarray
    actor_obs: np.ndarray
    executed: np.ndarray
    episodes: int


class _Recorder(gym.Wrapper):
    """Records the observations the env gives and the actions it receives."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []

    def reset(self, **kwargs: Any) -> Any:
        obs, info = self.env.reset(**kwargs)
        self.obs.append(np.asarray(obs, np.float32).reshape(-1))
        return obs, info

    def step(self, action: Any) -> Any:
        self.actions.append(np.asarray(action, np.float64).reshape(-1))
        out = self.env.step(action)
        self.obs.append(np.asarray(out[0], np.float32).reshape(-1))
        return out


def evaluation_decisions(run_dir: str | Path, module: nn.Module, n: int, seed: int = 0,
                         imports: Sequence[str] = ()) -> Decisions:
    """``n`` steps (fewer if the episodes end early) of evaluation episodes of the run at its
    training noise, through :func:`~agents.runs.evaluate.evaluate_policy`; ``module`` is the
    :func:`controller_module` whose stages read the wrappers' states."""
    from agents.runs.evaluate import evaluate_policy, load_policy, run_env_kwargs

    policy, run = load_policy(run_dir, imports)
    stages = list(getattr(module, "stages", ()))
    recorders: list[_Recorder] = []
    rows: dict[str, list[np.ndarray]] = {"obs": [], "state": [], "actor_obs": [],
                                         "executed": []}
    pending: list[Any] = []

    def wrap(env: gym.Env) -> gym.Env:
        recorders.append(_Recorder(env))
        return recorders[-1]

    def on_step(step: Any) -> None:
        recorder = recorders[-1]
        if pending and step.t > 0:  # the action that answered the previous decision
            for key, value in zip(("obs", "state", "actor_obs"), pending, strict=True):
                rows[key].append(value)
            rows["executed"].append(recorder.actions[-1])
        pending.clear()
        started = np.ones(1, np.float32) if step.t > 0 else np.zeros(1, np.float32)
        parts = [s.state_of(step.env) if step.t > 0 else np.zeros(s.state_dim, np.float32)
                 for s in stages]
        pending.extend([recorder.obs[-1], np.concatenate([started, *parts]),
                        np.asarray(step.obs, np.float32).reshape(-1)])

    env = make_env(run["env"], make_kwargs=run_env_kwargs(run), record_fluctuation=False)
    limit = getattr(env.spec, "max_episode_steps", None) or n
    env.close()
    episodes = max(1, math.ceil(n / limit))
    evaluate_policy(policy, run["env"], episodes=episodes, obs_noise=run.get("obs_noise"),
                    seed=seed, make_kwargs=run_env_kwargs(run), methods=policy.methods,
                    on_step=on_step, wrap=wrap)
    out = {k: np.stack(v)[:n] for k, v in rows.items()}
    if not stages:
        out["state"] = np.zeros((len(out["obs"]), 0), np.float32)
    return Decisions(out["obs"], out["state"], out["actor_obs"], out["executed"], episodes)


def tolerance(module: nn.Module, actor_obs: np.ndarray, half: np.ndarray) -> tuple[float,
                                                                                   float]:
    """(the tolerance on |exported - Python|, the Python policy's own float32 error), in env
    action units.

    The actor runs in float32 in both; their results differ by rounding, by as much as the
    network amplifies it (LipsNet's division by the Jacobian norm amplifies it). That error is
    measured as the largest ``|actor_float32 - actor_float64|`` on the actor's observations;
    the tolerance is :data:`FLOAT32_FACTOR` times it, and at least
    :data:`RELATIVE_TOLERANCE` of the action half-range.
    """
    import copy

    policy = module.policy if isinstance(module, StatefulPolicy) else module
    x = torch.as_tensor(actor_obs, dtype=torch.float32)
    with torch.no_grad():
        a32 = policy.actor(x).double()
        a64 = copy.deepcopy(policy.actor).double()(x.double())
    own = float((a32 - a64).abs().mul(torch.as_tensor(half)).max()) if len(x) else 0.0
    return max(RELATIVE_TOLERANCE * float(np.max(half)), FLOAT32_FACTOR * own), own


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
    """What :func:`export_run` wrote: the file, its metadata and the check against the
    evaluation's controller (in env action units; None without a check): ``max_error`` over
    ``checked`` steps, ``tolerance``, and ``float32_error``, the Python policy's own rounding
    error the tolerance is scaled from."""

    path: Path
    format: str
    meta: dict[str, Any]
    max_error: float | None = None
    tolerance: float | None = None
    float32_error: float | None = None
    checked: int = 0

    @property
    def matches(self) -> bool:
        """Whether the exported model matches the Python controller (True without a check)."""
        return self.max_error is None or (math.isfinite(self.max_error)
                                          and self.max_error <= float(self.tolerance or 0.0))


def export_run(run_dir: str | Path, out: str | Path, fmt: str = "torch", *,
               check: int = 1000, imports: Sequence[str] = ()) -> ExportResult:
    """Export the run's controller to ``out`` (``fmt``: ``"torch"`` or ``"onnx"``), then
    compare the written file with the controller ``agents.evaluate`` runs on ``check`` steps
    of evaluation episodes (0: no check). ``imports``: modules registering a custom actor or
    method of the run."""
    check_export_args(run_dir, out, fmt, check)
    module, meta = controller_module(run_dir, imports)
    out = Path(out)
    with quiet_export_warnings():
        (export_torch if fmt == "torch" else export_onnx)(module, out, meta)
    result = ExportResult(out, fmt, meta)
    if check:
        seen = evaluation_decisions(run_dir, module, check, imports=imports)
        run = load_exported(out, fmt)
        got = run(seen.obs, seen.state)[0] if meta["state_dim"] else run(seen.obs)
        half = (np.asarray(meta["action_high"], np.float64)
                - np.asarray(meta["action_low"], np.float64)) / 2
        result.tolerance, result.float32_error = tolerance(module, seen.actor_obs, half)
        result.max_error = float(np.max(np.abs(got.astype(np.float64) - seen.executed)))
        result.checked = len(seen.obs)
    return result


#: Known, harmless messages of the exporters (torch.onnx's registry without torchvision, a
#: pytree deprecation inside torch.export's serialisation, the ONNX exporter's note that the
#: inputs share one batch dimension): kept out of the output.
QUIET_LOGGERS = ("torch.onnx._internal.exporter._registration",)
QUIET_WARNINGS = ((r".*isinstance\(treespec, LeafSpec\)` is deprecated", FutureWarning),
                  (r"# The axis name: batch will not be used", UserWarning))


@contextlib.contextmanager
def quiet_export_warnings() -> Iterator[None]:
    """Silence :data:`QUIET_LOGGERS` and :data:`QUIET_WARNINGS` (known third-party noise of
    ``torch.export`` / ``torch.onnx.export``) for the duration; everything else still shows."""
    loggers = [logging.getLogger(name) for name in QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    with warnings.catch_warnings():
        for message, category in QUIET_WARNINGS:
            warnings.filterwarnings("ignore", message=message, category=category)
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        try:
            yield
        finally:
            for lg, level in zip(loggers, levels, strict=True):
                lg.setLevel(level)
