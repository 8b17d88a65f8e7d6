"""Output paths checked before any work starts, and results that are never lost to a bad one."""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from agents.runs.checkpoint import atomic_json_save

__all__ = ["check_name", "check_output_dir", "check_output_file", "inside", "write_json_safely"]


def check_name(name: object, what: str) -> str:
    """``name`` if it is one plain path component; ValueError naming ``what`` otherwise.

    A name read from a file or a spec (a sweep's, a point's) becomes a directory: it must not
    climb out of its root or point elsewhere, so it has no separator, is not ``.`` or ``..``,
    and holds no NUL or control character.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"{what} must be a non-empty string, got {name!r}")
    if name in (".", "..") or "/" in name or "\\" in name or os.sep in name or \
            any(ord(c) < 32 for c in name):
        raise ValueError(f"{what} {name!r} is not a plain name (no path separators, '.', '..' "
                         f"or control characters)")
    return name


def inside(root: str | Path, name: str, what: str) -> Path:
    """``root / name`` once it is resolved (symbolic links followed) to a path under ``root``;
    ValueError naming ``what`` otherwise."""
    root = Path(root)
    path = root / check_name(name, what)
    resolved, base = path.resolve(), root.resolve()
    if base not in resolved.parents:
        raise ValueError(f"{what} {name!r} leads outside {root} (to {resolved})")
    return path


def check_output_dir(path: str | Path, flag: str, shown: str | Path | None = None) -> None:
    """ValueError unless ``path`` is, or can be created as, a writable directory.

    Checked by creating and removing a probe file, so the answer is the file system's (also
    for root, read-only mounts and full ACLs), before any work starts.
    """
    path = Path(path)
    shown = path if shown is None else shown
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        where = "exists and is not a directory" if existing == Path(shown) else \
            f"cannot be created: {existing} is a file"
        raise ValueError(f"{flag} {shown}: {where}")
    try:
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"{flag} {shown}: {existing} is not writable ({exc.strerror})") \
            from None


def check_output_file(path: str | Path, flag: str) -> None:
    """ValueError unless a file can be written at ``path`` (checked before any work)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {path}: is a directory, expected a file path")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{flag} {path}: the file is not writable")
    check_output_dir(path.parent, flag, shown=path)


def write_json_safely(payload: Any, path: Path) -> Path | None:
    """Write ``payload`` to ``path``; if that fails, to a temp file, saying where on stderr.

    Returns where the results are (None only if no file could be written at all, after
    printing them to stderr): results are never lost to a bad output path.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_json_save(payload, path)
        return path
    except OSError as exc:
        reason = f"cannot write {path} ({exc.strerror or exc})"
    fallback = Path(tempfile.gettempdir()) / f"smoothgym-eval-{time.strftime('%Y%m%d-%H%M%S')}" \
        f"-{os.getpid()}.json"
    try:
        atomic_json_save(payload, fallback)
    except OSError:
        print(f"{reason}; results:\n{json.dumps(payload, indent=2)}", file=sys.stderr)
        return None
    print(f"{reason}; the results are in {fallback}", file=sys.stderr)
    return fallback
