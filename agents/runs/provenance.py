"""Which run, and which moment of it, a policy file is: :class:`PolicySource`, read from
``policy.pt`` and checked against its run directory's ``config.json`` (the config hash), so
that a policy swapped in from another run is refused and an unfinished one says so."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.runs.checkpoint import CONFIG_NAME, POLICY_NAME, read_json
from agents.runs.config import config_hash, recorded_identity

__all__ = ["PolicySource", "policy_source"]


@dataclass(frozen=True)
class PolicySource:
    """Which run and which moment of it a loaded policy is: the file, the env step it was saved
    at, the run's ``total_steps`` then, and the run's :func:`~agents.runs.config.config_hash`.
    ``step`` and ``total_steps`` are None for a file written before they were recorded."""

    path: Path
    config_hash: str
    step: int | None = None
    total_steps: int | None = None

    @property
    def finished(self) -> bool | None:
        """Whether the policy is the end of its training (None when the file does not say)."""
        if self.step is None or self.total_steps is None:
            return None
        return self.step >= self.total_steps

    def describe(self) -> str:
        """``policy from step 450 of 600 (unfinished)``, as the tables and exports say it."""
        if self.step is None:
            return "policy from an unrecorded step"
        of = f" of {self.total_steps}" if self.total_steps is not None else ""
        return f"policy from step {self.step}{of}" + (
            " (unfinished)" if self.finished is False else "")

    def to_dict(self) -> dict[str, Any]:
        return {"config_hash": self.config_hash, "step": self.step,
                "total_steps": self.total_steps, "finished": self.finished}


def _optional_int(value: Any) -> int | None:
    return None if value is None or isinstance(value, bool) else int(value)


def policy_source(run_dir: Path, run: Mapping[str, Any], data: Mapping[str, Any]
                  ) -> PolicySource:
    """Where the policy record ``data`` (of ``RUN_DIR/policy.pt``, with its ``run``) comes
    from; ValueError unless its config hash is the one of the directory's ``config.json``."""
    return PolicySource(run_dir / POLICY_NAME, _check_run_identity(run_dir, run, data),
                        _optional_int(data.get("step")),
                        _optional_int(data.get("total_steps", run.get("total_steps"))))


def _check_run_identity(run_dir: Path, run: Mapping[str, Any], data: Mapping[str, Any]) -> str:
    """The policy's config hash; ValueError unless it is the one of the directory's run."""
    path = run_dir / POLICY_NAME
    mine = config_hash(run)
    recorded = data.get("config_hash")
    if recorded is not None and recorded != mine:
        raise ValueError(f"{path} is inconsistent: it records config hash {recorded} for a "
                         f"run whose hash is {mine}")
    config_path = run_dir / CONFIG_NAME
    if config_path.is_file():
        saved = read_json(config_path, f"run directory {run_dir}")
        theirs = config_hash(saved)
        if theirs != mine:
            a, b = recorded_identity(run), recorded_identity(saved)
            keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            raise ValueError(f"{path} belongs to another run than {config_path} (config hash "
                             f"{mine}, the directory's {theirs}; they differ in {keys}): "
                             f"refusing to evaluate it as this run")
    return mine

