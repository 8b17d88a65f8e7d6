"""Per-environment actor options from the LipsNet paper (tables 9, 10, 13, 14; appendix J).

The TD3 hyperparameters themselves are the same everywhere (table 13: "the hyperparameters of
TD3 are the same in all environments, while only the weight lambda in loss varies"); what varies
per env is the actor's: LipsNet's penalty weight lambda (``penalty``) and initial Lipschitz
constant (``k_init``), and MLP-SN's per-layer spectral norms (``layer_norms``).

One exception to "the same everywhere", supported by this project's own results: on the double
integrator, table 13's 25,000 random steps and 1e6-transition buffer stall TD3
(``docs/results-learning-sanity.md``), so its preset also sets ``random_steps`` 1000,
``buffer_size`` 20,000 and ``actor_lr`` 1e-4; ``--paper-defaults`` restores table 13.

Resolution order for an actor's options: the actor's own defaults, then the preset for the env
(if any), then what the user passes. Presets only cover the built-in actors.

The paper trained the double integrator with INFADP (table 9) and the vehicles with SPIL
(table 10); we take those tables' *actor* settings and use them with TD3. Where the paper gives
no value we say so in ``source``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Preset:
    """Actor options (and TD3 overrides) for one env, with where each number comes from."""

    options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    source: str = ""
    td3: Mapping[str, Any] = field(default_factory=dict)
    td3_source: str = ""


def _lipsnet(k_init: float, penalty: float, *, env_units: bool = False, **sn: Any
             ) -> dict[str, dict[str, Any]]:
    """LipsNet-G / -L options (and MLP-SN's ``sn``). ``env_units``: also the env-unit LipsNets
    ``lipsnet-g-env`` / ``lipsnet-l-env`` with the same numbers: on the envs the paper trained
    with its model-based algorithms (tables 9, 10), where its K_init was in the env's units."""
    names = ("lipsnet-g", "lipsnet-l") + (("lipsnet-g-env", "lipsnet-l-env") if env_units else ())
    opts: dict[str, dict[str, Any]] = {name: {"k_init": k_init, "penalty": penalty}
                                       for name in names}
    if sn:
        opts["mlp-sn"] = dict(sn)
    return opts


_DOUBLE_INTEGRATOR = Preset(
    _lipsnet(1.0, 0.1, env_units=True, layer_norms=1.0),
    "table 9 (K_init 1, lambda 0.1; the authors' later example used lambda 1e-3) and "
    "appendix J (MLP-SN with Lipschitz constant 1)",
    td3={"random_steps": 1000, "buffer_size": 20_000, "actor_lr": 1e-4},
    td3_source="docs/results-learning-sanity.md (table 13's 25000 random steps and 1e6 buffer "
               "stall TD3 on this env; actor lr 1e-4 oscillates less); --paper-defaults for "
               "table 13",
)
_VEHICLE = Preset(_lipsnet(5.0, 1e-3, env_units=True), "table 10 (K_init 5, lambda 1e-3)")
_CARTPOLE = Preset(_lipsnet(50.0, 1e-3), "tables 13 and 14 (K_init 50, lambda 1e-3)")
_REACHER = Preset(
    _lipsnet(50.0, 1e-5, layer_norms=5.8),
    "tables 13 and 14 (K_init 50, lambda 1e-5); MLP-SN from table 18 (5.8 per layer: the "
    "setting between the smooth-but-weak 5.5 and the strong-but-rough 6.0)",
)
_CHEETAH = Preset(_lipsnet(50.0, 1e-7), "tables 13 and 14 (K_init 50, lambda 1e-7)")
_WALKER = Preset(_lipsnet(50.0, 1e-5), "tables 13 and 14 (K_init 50, lambda 1e-5)")
_HUMANOID = Preset(
    _lipsnet(50.0, 1e-5),
    "table 13 (K_init 50); the paper gives no lambda for Humanoid: we use 1e-5 (the median of "
    "table 14, also walker's)",
)

#: env id -> preset. The SmoothGym ids and the plain Shimmy / Gymnasium ids of the same tasks.
PRESETS: dict[str, Preset] = {
    "SmoothGym/DoubleIntegrator-v0": _DOUBLE_INTEGRATOR,
    "SmoothGym/VehicleSine-v0": _VEHICLE,
    "SmoothGym/VehicleDoubleLine-v0": _VEHICLE,
    "SmoothGym/CartpoleSwingup-v0": _CARTPOLE,
    "dm_control/cartpole-swingup-v0": _CARTPOLE,
    "SmoothGym/ReacherEasy-v0": _REACHER,
    "dm_control/reacher-easy-v0": _REACHER,
    "SmoothGym/CheetahRun-v0": _CHEETAH,
    "dm_control/cheetah-run-v0": _CHEETAH,
    "SmoothGym/WalkerWalk-v0": _WALKER,
    "dm_control/walker-walk-v0": _WALKER,
    "SmoothGym/Humanoid-v0": _HUMANOID,
}


def preset_options(env_id: str, actor: str) -> dict[str, Any]:
    """The paper's options for ``actor`` on ``env_id`` (empty when the paper has none)."""
    preset = PRESETS.get(env_id)
    if preset is None:
        return {}
    return dict(preset.options.get(actor, {}))


def preset_td3_options(env_id: str) -> dict[str, Any]:
    """The env's TD3 overrides of table 13 (empty for most envs; see ``--paper-defaults``)."""
    preset = PRESETS.get(env_id)
    return {} if preset is None else dict(preset.td3)


def preset_td3_source(env_id: str) -> str | None:
    """Where the env's TD3 overrides come from, or None without any."""
    preset = PRESETS.get(env_id)
    return None if preset is None or not preset.td3 else preset.td3_source


def preset_source(env_id: str) -> str | None:
    """Where the preset for ``env_id`` comes from, or None without a preset."""
    preset = PRESETS.get(env_id)
    return None if preset is None else preset.source
