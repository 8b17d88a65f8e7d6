"""Registration, the module-qualified id, and ``python -m smoothgym list``."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym

import smoothgym

CONTROL_IDS = {"SmoothGym/DoubleIntegrator-v0", "SmoothGym/VehicleSine-v0",
               "SmoothGym/VehicleDoubleLine-v0"}


def fresh_python(code: str) -> str:
    """Run ``code`` in a new interpreter (nothing imported yet); its stripped stdout."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_import_registers_the_control_envs() -> None:
    assert set(smoothgym.registered_ids()) >= CONTROL_IDS
    for env_id in CONTROL_IDS:
        spec = gym.spec(env_id)
        assert spec.vector_entry_point is not None and spec.max_episode_steps == 200


def test_register_envs_is_idempotent() -> None:
    before = smoothgym.registered_ids()
    smoothgym.register_envs()
    assert smoothgym.registered_ids() == before


def test_module_qualified_id_imports_the_package() -> None:
    code = (
        "import gymnasium as gym, sys\n"
        "assert 'smoothgym' not in sys.modules\n"
        "env = gym.make('smoothgym:SmoothGym/VehicleSine-v0')\n"
        "print(env.observation_space.shape)\n"
    )
    assert fresh_python(code) == "(15,)"


def test_import_does_not_pull_heavy_dependencies() -> None:
    code = (
        "import sys, smoothgym, gymnasium as gym\n"
        "gym.make('SmoothGym/DoubleIntegrator-v0')\n"
        "heavy = [m for m in ('torch', 'shimmy', 'dm_control', 'mujoco') if m in sys.modules]\n"
        "print(heavy)\n"
    )
    assert fresh_python(code) == "[]"


def test_cli_list_prints_ids_and_spaces() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "smoothgym", "list"], capture_output=True, text=True, check=True
    )
    out = done.stdout
    for env_id in CONTROL_IDS:
        assert env_id in out
    assert "Box(-0.4, 0.4, (1,), float32)" in out and "Box(-5.0, 5.0, (1,), float32)" in out
    assert "WARNING" not in done.stderr  # dm_control's known notices are kept quiet
