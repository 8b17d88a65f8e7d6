"""Atomic, integrity-checked checkpoint files of a training run.

A run directory holds::

    config.json          the resolved configuration (written once, at the start)
    checkpoint.pt        everything needed to continue: TD3 state (networks, optimizers, replay
                         buffer, RNG states, counters, the pickled env), logger state, run config
    checkpoint.prev.pt   the previous checkpoint that passed its integrity check (the fallback)
    policy.pt            the actor alone (small; what ``agents.evaluate`` loads)
    progress.csv         one row per finished episode
    tb/                  TensorBoard event files

**Atomic.** Files are replaced atomically: written to a temporary file in the same directory,
flushed and fsync'ed, then ``os.replace``-d over the old one (and the directory fsync'ed), so a
crash at any moment leaves either the old or the new file, never a torn one.

**Integrity-checked.** ``.pt`` files are PyTorch zip archives. Before the rename, one more
record, ``.data/smoothgym_sha256``, is added to the archive: the SHA-256 of every other record
(names, lengths and bytes). :func:`load_file` reads every record back (which also checks each
record's zip CRC-32), recomputes the digest and raises :class:`IntegrityError` (a ValueError
naming the file and the record) on any difference, before ``torch.load`` runs. The checksum
travels with the file (copying a checkpoint copies its checksum) and ``torch.load`` still reads
the file as usual. Files written before this record existed are checked by CRC only.

**Fallback.** :func:`save_checkpoint` keeps the checkpoint it is about to replace as
``checkpoint.prev.pt`` (a hard link, no copy) once that file passes its check, so
:func:`load_checkpoint` can resume from it when ``checkpoint.pt`` is damaged.

**Loading runs no code.** Every file is read with ``torch.load(weights_only=True)``: tensors,
plain containers, numbers, strings and bytes, nothing else (:data:`SAFE_GLOBALS` adds the one
other type files of earlier versions hold: torch's version string). A file holding any other
object, such as a crafted pickle that would run code, is refused with :class:`UnsafeFileError`
before anything in it is built. ``policy.pt`` (and ``best/policy.pt``) hold only the actor's
tensors and JSON-able metadata, so a received run is safe to evaluate and export. One thing is
different: a checkpoint's ``agent`` record holds the training env as cloudpickle bytes, which
only :meth:`agents.algorithms.off_policy.OffPolicyAgent.load_state_dict` unpickles, on resume:
resume only runs you trust (your own). The integrity check detects damage, not tampering
(anyone who can write the file can write a matching checksum).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import shutil
import tempfile
import warnings
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import torch

CHECKPOINT_NAME = "checkpoint.pt"
PREVIOUS_CHECKPOINT_NAME = "checkpoint.prev.pt"
POLICY_NAME = "policy.pt"
CONFIG_NAME = "config.json"
CHECKPOINT_FORMAT = "smoothgym-td3-checkpoint"
POLICY_FORMAT = "smoothgym-td3-policy"
FORMAT_VERSION = 1

#: The archive record (under the archive's top folder) that holds the SHA-256 of the others.
INTEGRITY_RECORD = ".data/smoothgym_sha256"
_CHUNK = 1 << 20


#: The types beside tensors and plain data that :func:`load_file` accepts: files written before
#: versions were recorded as strings hold torch's version object (a ``str`` subclass).
SAFE_GLOBALS: tuple[type, ...] = (torch.torch_version.TorchVersion,)


class IntegrityError(ValueError):
    """A file failed its integrity check (corrupt, truncated, or not a checkpoint)."""


class UnsafeFileError(ValueError):
    """A file holds objects other than tensors and plain data: loading it could run code."""


# -- atomic files ---------------------------------------------------------------------------------


def atomic_write(path: str | os.PathLike[str], write: Callable[[IO[bytes]], None], *,
                 temp: str | os.PathLike[str] | None = None) -> None:
    """Call ``write(file)`` on a temp file beside ``path``, fsync it, then rename over ``path``.

    ``temp``: a fixed name for the temp file instead of a fresh random one, so that a writer
    killed mid-way leaves that one file, which the next write of the same target replaces.
    """
    _atomic_replace(Path(path), write, None, None if temp is None else Path(temp))


def _atomic_replace(path: Path, write: Callable[[IO[bytes]], None],
                    finish: Callable[[Path], None] | None, temp: Path | None = None) -> None:
    """atomic_write, with ``finish(temp_path)`` run on the complete temp file before the rename."""
    if temp is None:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    else:
        tmp = str(temp)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            if finish is None:
                os.fsync(f.fileno())
        if finish is not None:
            finish(Path(tmp))
            fd2 = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd2)
            finally:
                os.close(fd2)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; use the usual mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def _fsync_dir(directory: Path) -> None:
    """Make renames in ``directory`` durable."""
    try:
        dir_fd = os.open(directory, os.O_RDONLY)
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
    """``torch.save(obj)`` to ``path`` atomically, with the integrity record added."""
    _atomic_replace(Path(path), lambda f: torch.save(obj, f), add_integrity_record)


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


# -- integrity ------------------------------------------------------------------------------------


def _is_integrity_record(name: str) -> bool:
    return name.split("/", 1)[-1] == INTEGRITY_RECORD


def _records_digest(archive: zipfile.ZipFile, path: Path) -> tuple[str, int]:
    """SHA-256 over every record but the integrity record; reading checks each CRC-32."""
    h = hashlib.sha256()
    count = 0
    for info in archive.infolist():
        if _is_integrity_record(info.filename):
            continue
        h.update(info.filename.encode() + b"\0" + info.file_size.to_bytes(8, "little"))
        try:
            with archive.open(info) as rec:
                while chunk := rec.read(_CHUNK):
                    h.update(chunk)
        except (zipfile.BadZipFile, OSError, EOFError, zipfile.LargeZipFile) as exc:
            raise IntegrityError(f"{path} is corrupt: record {info.filename!r} cannot be read "
                                 f"back intact ({exc})") from None
        count += 1
    return h.hexdigest(), count


def add_integrity_record(path: str | os.PathLike[str]) -> str:
    """Add the SHA-256 record to the PyTorch archive at ``path``; returns the digest."""
    path = Path(path)
    with zipfile.ZipFile(path, "a") as archive:
        names = archive.namelist()
        if not names:
            raise ValueError(f"{path} is an empty archive")
        digest, count = _records_digest(archive, path)
        top = names[0].split("/", 1)[0]
        record = json.dumps({"algorithm": "sha256", "digest": digest, "records": count})
        archive.writestr(f"{top}/{INTEGRITY_RECORD}", record)
    return digest


def verify_file(path: str | os.PathLike[str]) -> str | None:
    """Check the file at ``path``; its digest, or None for a file without integrity record.

    Raises :class:`IntegrityError` naming the file when it is not a readable PyTorch archive, a
    record fails its CRC-32, or the records' SHA-256 differs from the one written with them.
    """
    path = Path(path)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise IntegrityError(f"cannot read {path}: corrupt or not a checkpoint ({exc})") from None
    with archive:
        stored = [i for i in archive.infolist() if _is_integrity_record(i.filename)]
        digest, count = _records_digest(archive, path)
        if not stored:
            return None  # written before integrity records existed: CRC-checked only
        try:
            meta = json.loads(archive.read(stored[-1]))
            expected, expected_count = str(meta["digest"]), int(meta["records"])
        except (zipfile.BadZipFile, ValueError, KeyError, TypeError) as exc:
            raise IntegrityError(f"{path} is corrupt: its integrity record cannot be read "
                                 f"({exc})") from None
    if digest != expected or count != expected_count:
        raise IntegrityError(
            f"{path} is corrupt: the SHA-256 of its records ({digest[:16]}..., {count} records) "
            f"differs from the one written with them ({expected[:16]}..., {expected_count})")
    return digest


# -- checkpoint files -----------------------------------------------------------------------------


def load_file(path: str | os.PathLike[str], expected_format: str) -> dict[str, Any]:
    """Verify, load a checkpoint or policy file and check its format tag and version.

    Loaded with ``weights_only=True`` (module doc): no code in the file runs. ValueError naming
    the file on any problem: :class:`IntegrityError` for damage, :class:`UnsafeFileError` for
    a file that holds anything but tensors and plain data.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    verify_file(path)
    try:
        with torch.serialization.safe_globals(list(SAFE_GLOBALS)):
            data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"Unsupported global: GLOBAL [\w.]+|Unsupported operand \d+", str(exc))
        reason = found.group(0) if found else str(exc).strip().splitlines()[-1]
        raise UnsafeFileError(
            f"refusing {path}: it holds objects other than tensors and plain data, and loading "
            f"it could run code ({reason}); files written by agents.train hold none") from None
    except Exception as exc:  # noqa: BLE001 - torch raises many types on a torn/corrupt file
        raise IntegrityError(f"cannot read {path}: corrupt or not a checkpoint ({exc})") \
            from None
    if not isinstance(data, Mapping) or data.get("format") != expected_format:
        raise ValueError(f"{path} is not a {expected_format} file")
    if data.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} has format version {data.get('version')!r}; this code reads {FORMAT_VERSION}"
        )
    return dict(data)


def load_checkpoint(run_dir: str | os.PathLike[str]) -> tuple[dict[str, Any], Path]:
    """The run's checkpoint and the file it came from, falling back to the previous one.

    Loads ``checkpoint.pt`` as :func:`load_file` does (no code runs; the env it holds stays
    cloudpickle bytes until the agent's ``load_state_dict`` unpickles it, so resume only runs
    you trust); when it is missing or fails its integrity or format check and
    ``checkpoint.prev.pt`` passes, warns (naming both files and the reason) and returns that
    one. ValueError naming the files when neither can be used.
    """
    run_dir = Path(run_dir)
    current, previous = run_dir / CHECKPOINT_NAME, run_dir / PREVIOUS_CHECKPOINT_NAME
    try:
        return load_file(current, CHECKPOINT_FORMAT), current
    except ValueError as exc:
        if not previous.is_file():
            raise
        error = exc
    try:
        data = load_file(previous, CHECKPOINT_FORMAT)
    except ValueError as exc:
        raise ValueError(f"{error}; the previous checkpoint cannot be used either: {exc}") \
            from None
    step = _step_of(data)
    warnings.warn(f"{error}; using the previous checkpoint {previous} (step {step})",
                  stacklevel=2)
    return data, previous


def load_checkpoint_at(run_dir: str | os.PathLike[str], step: int) -> tuple[dict[str, Any], Path]:
    """The run's checkpoint of env step ``step`` (the current or the previous one) and its
    file; ValueError naming the steps there are otherwise."""
    run_dir = Path(run_dir)
    found = []
    for path in (run_dir / CHECKPOINT_NAME, run_dir / PREVIOUS_CHECKPOINT_NAME):
        try:
            data = load_file(path, CHECKPOINT_FORMAT)
        except ValueError:
            continue
        if _step_of(data) == step:
            return data, path
        found.append(_step_of(data))
    raise ValueError(f"{run_dir} has no checkpoint of step {step} (its checkpoints: "
                     f"{found or 'none'})")


def _step_of(data: Mapping[str, Any]) -> Any:
    """The env step a checkpoint was taken at (``"?"`` if it does not say)."""
    agent = data.get("agent")
    counters = agent.get("counters") if isinstance(agent, Mapping) else None
    return counters.get("global_step", "?") if isinstance(counters, Mapping) else "?"


def _keep_previous(current: Path, previous: Path) -> None:
    """Make ``previous`` the file ``current`` now is, if it passes its check (else keep it)."""
    if not current.is_file():
        return
    try:
        verify_file(current)
    except IntegrityError as exc:
        warnings.warn(f"{exc}; not keeping it as {previous.name}", stacklevel=3)
        return
    fd, tmp = tempfile.mkstemp(dir=previous.parent, prefix=f".{previous.name}.", suffix=".tmp")
    os.close(fd)
    try:
        os.unlink(tmp)
        try:
            os.link(current, tmp)  # same inode: no copy; current is replaced, never rewritten
        except OSError:  # pragma: no cover - file systems without hard links
            shutil.copy2(current, tmp)
        os.replace(tmp, previous)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(previous.parent)


def _remove_stale_temp_files(run_dir: Path) -> None:
    """Temp files of writes a killed process never finished (one writer per run directory)."""
    for name in (CHECKPOINT_NAME, PREVIOUS_CHECKPOINT_NAME, POLICY_NAME):
        for stale in run_dir.glob(f".{name}.*.tmp"):
            stale.unlink(missing_ok=True)


def save_checkpoint(
    run_dir: str | os.PathLike[str], run: Mapping[str, Any], agent_state: Mapping[str, Any],
    logger_state: Mapping[str, Any], policy: Mapping[str, Any],
) -> None:
    """Write policy.pt, keep the current checkpoint as checkpoint.prev.pt, write checkpoint.pt.

    Each file is atomic and integrity-checked; at every moment the directory holds at least one
    checkpoint that passes its check (once one was written).
    """
    run_dir = Path(run_dir)
    _remove_stale_temp_files(run_dir)
    atomic_torch_save({"format": POLICY_FORMAT, "version": FORMAT_VERSION, "run": dict(run),
                       **policy}, run_dir / POLICY_NAME)
    _keep_previous(run_dir / CHECKPOINT_NAME, run_dir / PREVIOUS_CHECKPOINT_NAME)
    atomic_torch_save({"format": CHECKPOINT_FORMAT, "version": FORMAT_VERSION, "run": dict(run),
                       "agent": dict(agent_state), "logger": dict(logger_state)},
                      run_dir / CHECKPOINT_NAME)
