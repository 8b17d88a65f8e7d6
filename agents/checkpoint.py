"""Atomic, validated checkpoint files of a training run.

A run directory holds::

    config.json      the resolved configuration (written once, at the start)
    checkpoint.pt    everything needed to continue: TD3 state (networks, optimizers, replay
                     buffer, RNG states, counters, the pickled env), logger state, run config
    policy.pt        the actor alone (small; what ``agents.evaluate`` loads)
    progress.csv     one row per finished episode
    tb/              TensorBoard event files

Files are replaced atomically: written to a temporary file in the same directory, flushed and
fsync'ed, then ``os.replace``-d over the old one (and the directory fsync'ed), so a crash at any
moment leaves either the old or the new file, never a torn one.

Checkpoints are loaded with ``torch.load(weights_only=False)`` because they hold the pickled
env: only resume runs you trust (your own).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import torch

CHECKPOINT_NAME = "checkpoint.pt"
POLICY_NAME = "policy.pt"
CONFIG_NAME = "config.json"
CHECKPOINT_FORMAT = "smoothgym-td3-checkpoint"
POLICY_FORMAT = "smoothgym-td3-policy"
FORMAT_VERSION = 1


def atomic_write(path: str | os.PathLike[str], write: Callable[[IO[bytes]], None]) -> None:
    """Call ``write(file)`` on a temp file beside ``path``, fsync it, then rename over ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; use the usual mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:  # make the rename itself durable
        dir_fd = os.open(path.parent, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_torch_save(obj: Any, path: str | os.PathLike[str]) -> None:
    atomic_write(path, lambda f: torch.save(obj, f))


def atomic_json_save(obj: Any, path: str | os.PathLike[str]) -> None:
    atomic_write(path, lambda f: f.write((json.dumps(obj, indent=2) + "\n").encode()))


def read_json(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """A JSON object from ``path``; ValueError naming ``what`` if missing or unreadable."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what}: {path} does not exist")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{what}: {path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{what}: {path} does not hold a JSON object")
    return data


def load_file(path: str | os.PathLike[str], expected_format: str) -> dict[str, Any]:
    """Load a checkpoint or policy file and check its format tag and version."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - torch raises many types on a torn/corrupt file
        raise ValueError(f"cannot read {path}: corrupt or not a checkpoint ({exc})") from None
    if not isinstance(data, Mapping) or data.get("format") != expected_format:
        raise ValueError(f"{path} is not a {expected_format} file")
    if data.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} has format version {data.get('version')!r}; this code reads {FORMAT_VERSION}"
        )
    return dict(data)


def save_checkpoint(
    run_dir: str | os.PathLike[str], run: Mapping[str, Any], agent_state: Mapping[str, Any],
    logger_state: Mapping[str, Any], policy: Mapping[str, Any],
) -> None:
    """Write policy.pt then checkpoint.pt atomically."""
    run_dir = Path(run_dir)
    atomic_torch_save({"format": POLICY_FORMAT, "version": FORMAT_VERSION, "run": dict(run),
                       **policy}, run_dir / POLICY_NAME)
    atomic_torch_save({"format": CHECKPOINT_FORMAT, "version": FORMAT_VERSION, "run": dict(run),
                       "agent": dict(agent_state), "logger": dict(logger_state)},
                      run_dir / CHECKPOINT_NAME)
