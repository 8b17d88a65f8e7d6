"""What every test gets, so that a test's outcome does not depend on which tests ran before it in
the same process (the suite runs in parallel, ``python -m pytest -q -n auto``, and each worker
process runs whichever tests it is given)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

# MuJoCo renders headless through EGL (the video tests); set before any test imports MuJoCo,
# so that the README's test command needs no environment variable.
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def _one_torch_thread() -> None:
    """One torch thread, the count ``agents.train`` (``--threads``, default 1) and
    ``agents.sweep`` set for the whole process: without this, the tests that ran before such a
    call in the same process would run with torch's default (one thread per core, two busy
    workers on two cores) and the ones after with one."""
    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _sb3_logs_in_tmp_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Stable-Baselines3 makes a log directory for every model that learns without a logger of
    its own (``$SB3_LOGDIR``, else a new ``SB3-<date>`` directory in the system's temporary
    directory, never removed): keep it in the test's own directory."""
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3-logs"))
