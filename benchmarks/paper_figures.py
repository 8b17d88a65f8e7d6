"""The LipsNet paper's figures 2 and 14, and a vehicle trajectory plot, from trained run dirs.

    python benchmarks/paper_figures.py fig2 --mlp runs/di-mlp --lipsnet runs/di-lipsnet-l
    python benchmarks/paper_figures.py fig14 runs/sweeps/vehicle --mpc runs/paper42/sine__mpc.json
    python benchmarks/paper_figures.py trajectory --run runs/sine-mlp --run runs/sine-l --mpc

Each subcommand writes PNGs (and the arrays drawn, as ``.npz`` beside them) under ``--out``
(default ``docs/figures/``):

* ``fig2`` (paper section 4.1, figure 2; the double integrator): from one start state,
  ``--rollouts`` episodes under observation noise U(-s, s) per policy (episode ``i`` starts from
  ``reset(seed=SEED + i)``, so both policies see the same noise); (a) the MLP's and (b)
  LipsNet-L's executed action over time, the mean over rollouts and a band of +- one standard
  deviation (population, ddof 0; the paper's caption: "the solid line and shadow are the mean
  and standard deviation"), on the same axes; (c) LipsNet-L's K(x) over the state square
  ``[-h, h]^2`` (``actor.lipschitz(x)``, converted to the env's action units: the ``-env``
  actors report it so already, the tanh actors' K is multiplied by the half-range of the
  bounds); (d) the particle position x1, mean +- std, of both (the paper's panel (b)).
* ``fig14`` (paper appendix F, figure 14; the vehicle tasks): per env of a sweep written by
  ``agents.sweep``, return and action
  fluctuation against the evaluation noise level (log x), one line per row (``--rows``
  picks them): the
  interquartile mean over seeds with its 95 % percentile bootstrap CI band (``agents.stats``,
  as ``agents.report``; the paper's shadow was the standard deviation), at the noise levels
  of tables 11/12; MPC (noise-free) as a dashed reference line.
* ``trajectory`` (paper figures 6/7): one episode per policy from the same evaluation start on
  the reference (zero start errors, ``t0`` from ``reset(seed=SEED)``), under observation noise
  ``--noise`` (0.002, figures 6/7); MPC (``--mpc``) from the true state, noise-free. Panels:
  the reference path and each path (x = u t against y), the steering command, and the
  constraint ``|delta_rho| - 0.1`` (feasible where <= 0) over time.

Every number comes from a small function returning arrays (:func:`noisy_rollouts`,
:func:`action_band`, :func:`k_map`, :func:`trends`, :func:`run_trajectory`); the drawing
functions only plot them. Everything is seeded: the same command gives the same arrays.
matplotlib (the ``report`` extra) is imported only when drawing.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "docs" / "figures"
DOUBLE_INTEGRATOR = "SmoothGym/DoubleIntegrator-v0"
VEHICLE_IDS = ("SmoothGym/VehicleSine-v0", "SmoothGym/VehicleDoubleLine-v0")
#: Evaluation seeds of the section 4.1 / 4.2 scripts (benchmarks/paper_4_1.py, paper_4_2.py).
EVAL_SEED = 10_000
#: Observation-noise levels of paper tables 11 and 12 (figure 14's x axis).
TABLE_11_LEVELS = (1e-4, 5e-4, 1e-3, 5e-3, 1e-2)
#: Observation noise of paper figures 6 and 7, U(-0.002, 0.002).
FIG67_NOISE = 0.002

Policy = Callable[[np.ndarray], np.ndarray]


# -- loading ------------------------------------------------------------------------------------


def load_run(run_dir: str | Path, env_id: str | None = None, flag: str = "run") -> tuple[Any,
                                                                                        dict]:
    """``agents.evaluate.load_policy`` with a check that the run trained on ``env_id``."""
    from agents.evaluate import load_policy

    policy, run = load_policy(run_dir)
    if env_id is not None and run["env"] != env_id:
        raise ValueError(f"--{flag} {run_dir}: the run trained on {run['env']}, expected "
                         f"{env_id}")
    return policy, run


# -- figure 2: noisy rollouts from one start, and the K(x) map ----------------------------------


@dataclass
class Rollouts:
    """``n`` episodes of one policy from one start state.

    ``actions[i, k]``: the action executed at step ``k`` of episode ``i`` (env units, clipped
    to the bounds as ``agents.evaluate`` does); ``states[i, k]``: the clean state before it
    (``states[i, steps]`` after the last). Steps after an episode ended are NaN.
    """

    times: np.ndarray  # (steps,) time of each action, k * dt (s)
    actions: np.ndarray  # (n, steps)
    states: np.ndarray  # (n, steps + 1, 2)


def noisy_rollouts(policy: Any, start: Sequence[float], *, noise: float, rollouts: int,
                   seed: int = EVAL_SEED, steps: int | None = None,
                   env_id: str = DOUBLE_INTEGRATOR) -> Rollouts:
    """``rollouts`` episodes of ``policy`` (an ``ActorPolicy``) from the clean state ``start``
    under observation noise U(-noise, noise); episode ``i`` is ``reset(seed=seed + i)``.

    The episodes run in lockstep (one batched actor call per step); ``steps`` defaults to the
    env's episode length. The run's smoothing methods wrap the envs as in ``agents.evaluate``.
    """
    from agents.envs import apply_methods, make_env

    start = np.asarray(start, dtype=np.float64)
    if start.shape != (2,) or not np.all(np.isfinite(start)):
        raise ValueError(f"start must be two finite numbers [x1, x2], got {start.tolist()}")
    if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a finite number >= 0, got {noise!r}")
    if isinstance(rollouts, bool) or not isinstance(rollouts, int) or rollouts < 1:
        raise ValueError(f"rollouts must be a positive integer, got {rollouts!r}")
    envs = [apply_methods(make_env(env_id, noise or None), policy.methods, training=False)
            for _ in range(rollouts)]
    try:
        if steps is None:
            steps = int(envs[0].spec.max_episode_steps)
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        low, high = envs[0].action_space.low, envs[0].action_space.high
        actions = np.full((rollouts, steps), np.nan)
        states = np.full((rollouts, steps + 1, 2), np.nan)
        obs = np.stack([env.reset(seed=seed + i, options={"state": start})[0]
                        for i, env in enumerate(envs)])
        alive = np.ones(rollouts, dtype=bool)
        for i, env in enumerate(envs):
            states[i, 0] = env.unwrapped.state
        for k in range(steps):
            if not alive.any():
                break
            act = np.clip(policy(obs), low, high).astype(envs[0].action_space
                                                                           .dtype)
            for i in np.flatnonzero(alive):
                actions[i, k] = act[i, 0]
                obs[i], _, terminated, truncated, _ = envs[i].step(act[i])
                states[i, k + 1] = envs[i].unwrapped.state
                if terminated or truncated:
                    alive[i] = False
        dt = float(envs[0].unwrapped.dt)
    finally:
        for env in envs:
            env.close()
    return Rollouts(dt * np.arange(steps), actions, states)


def action_band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and population standard deviation over rollouts (axis 0), ignoring NaN (steps
    after an episode ended): the paper's solid line and shadow."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim < 2 or values.shape[0] < 1:
        raise ValueError(f"values must be (rollouts, steps, ...), got shape {values.shape}")
    with warnings.catch_warnings():  # all-NaN columns (every episode ended) stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(values, axis=0), np.nanstd(values, axis=0)


@dataclass
class KMap:
    """K(x) on a grid of the state square: ``k[j, i] = K([x1[i], x2[j]]) * scale``."""

    x1: np.ndarray  # (n,)
    x2: np.ndarray  # (n,)
    k: np.ndarray  # (n, n), rows x2, columns x1
    scale: float  # factor from the actor's K to the env's action units
    units: str


def k_scale(policy: Any) -> tuple[float, str]:
    """Factor taking the actor's ``lipschitz(x)`` to env action units, and what K means.

    The ``-env`` LipsNet actors (``agents.model_based.EnvUnitLipsNet``) report K in the env's
    action units already; the tanh-squashed actors (``lipsnet-g`` / ``lipsnet-l``) report it
    in normalised units, which the bound's half-range ``(high - low) / 2`` scales (tanh is
    1-Lipschitz).
    """
    from agents.model_based import EnvUnitLipsNet

    if isinstance(policy.actor, EnvUnitLipsNet):
        return 1.0, "env action units"
    half = np.asarray(policy.half, dtype=np.float64)
    return float(half.max()), f"env action units (normalised K x {float(half.max()):g})"


def k_map(policy: Any, *, half_width: float = 1.0, n: int = 101) -> KMap:
    """``policy.actor.lipschitz`` over an ``n`` x ``n`` grid of ``[-half_width, half_width]^2``
    (the paper's figure 2(c) square is the training square ``[-1, 1]^2``), in env units."""
    if not callable(getattr(policy.actor, "lipschitz", None)):
        raise ValueError(f"the actor {type(policy.actor).__name__} has no lipschitz(x): "
                         f"figure 2(c) needs a LipsNet-L run")
    if not (math.isfinite(half_width) and half_width > 0):
        raise ValueError(f"half_width must be a finite number > 0, got {half_width!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise ValueError(f"n must be an integer >= 2, got {n!r}")
    x1 = np.linspace(-half_width, half_width, n)
    x2 = np.linspace(-half_width, half_width, n)
    g1, g2 = np.meshgrid(x1, x2)  # (n, n): rows x2, columns x1
    grid = torch.as_tensor(np.stack([g1.ravel(), g2.ravel()], axis=1), dtype=torch.float32)
    with torch.no_grad():
        k = policy.actor.lipschitz(grid).numpy().astype(np.float64)
    scale, units = k_scale(policy)
    return KMap(x1, x2, k.reshape(n, n) * scale, scale, units)


def fig2_data(mlp: Any, lipsnet: Any, *, start: Sequence[float], noise: float, rollouts: int,
              seed: int = EVAL_SEED, steps: int | None = None, half_width: float = 1.0,
              grid: int = 101) -> dict[str, np.ndarray]:
    """Every array figure 2 draws (the ``.npz`` written beside it)."""
    km = k_map(lipsnet, half_width=half_width, n=grid)
    out: dict[str, np.ndarray] = {"start": np.asarray(start, dtype=np.float64),
                                  "noise": np.float64(noise), "k_x1": km.x1, "k_x2": km.x2,
                                  "k": km.k, "k_scale": np.float64(km.scale)}
    for name, policy in (("mlp", mlp), ("lipsnet", lipsnet)):
        r = noisy_rollouts(policy, start, noise=noise, rollouts=rollouts, seed=seed,
                           steps=steps)
        mean, std = action_band(r.actions)
        x1_mean, x1_std = action_band(r.states[:, :, 0])
        out.update({"times": r.times, f"{name}_actions": r.actions,
                    f"{name}_states": r.states, f"{name}_action_mean": mean,
                    f"{name}_action_std": std, f"{name}_x1_mean": x1_mean,
                    f"{name}_x1_std": x1_std})
    return out


# -- figure 14: trends over the noise level -----------------------------------------------------


@dataclass
class Trend:
    """One actor's line: IQM over seeds and its bootstrap CI at each noise level ``x``."""

    x: np.ndarray
    iqm: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: np.ndarray  # seeds per level


def _level_labels(data: Any, env: str, levels: Sequence[float]) -> list[tuple[float, str]]:
    """The sweep's noise labels of ``env`` that are one of ``levels``, as (value, label)."""
    found = []
    for label in data.noise.get(env, []):
        try:
            value = float(label)
        except ValueError:
            continue
        if any(math.isclose(value, lv, rel_tol=1e-9) for lv in levels):
            found.append((value, label))
    return sorted(found)


def trends(data: Any, env: str, metric: str, *, levels: Sequence[float] = TABLE_11_LEVELS,
           confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0
           ) -> dict[str, Trend]:
    """Per row (actor) of a loaded sweep (``agents.report.load_sweep``), the IQM over seeds and
    its percentile bootstrap CI (``agents.stats.summarize``, as ``agents.report.compute``) of
    ``metric`` at each of ``levels`` the sweep evaluated on ``env``."""
    from agents import stats
    from agents.report import METRICS

    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    found = _level_labels(data, env, levels)
    out = {}
    for row in data.rows:
        cols: list[tuple[float, float, float, float, int]] = []
        for value, label in found:
            sample = data.sample(env, label, row, metric)
            if not sample:
                continue
            s = stats.summarize(sample, confidence=confidence, n_resamples=n_resamples,
                                seed=seed)
            cols.append((value, s.iqm, s.ci_low, s.ci_high, s.n))
        if cols:
            a = np.array(cols, dtype=np.float64)
            out[row] = Trend(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4].astype(int))
    return out


def load_mpc_reference(path: str | Path) -> tuple[str, dict[str, float]]:
    """(env id, {"return", "fluctuation"}) of an MPC result file: per-episode ``returns`` and
    ``fluctuations`` beside the reference's name, as ``benchmarks/paper_4_2.py mpc`` writes
    them (``SWEEP_DIR/references/mpc__<env>.json``) and ``benchmarks/mpc_vehicle.py --json``.
    """
    ids = {"sine": VEHICLE_IDS[0], "double_line": VEHICLE_IDS[1]}
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"--mpc {path}: cannot read it as JSON ({exc})") from None
    if isinstance(d, dict) and d.get("reference") in ids and d.get("returns") \
            and d.get("fluctuations"):
        return ids[d["reference"]], {"return": float(np.mean(d["returns"])),
                                     "fluctuation": float(np.mean(d["fluctuations"]))}
    raise ValueError(f"--mpc {path}: not an MPC result (expected benchmarks/paper_4_2.py "
                     f"mpc's references/mpc__<env>.json or benchmarks/mpc_vehicle.py --json "
                     f"output)")


def load_results(path: str | Path) -> tuple[Any, dict[str, dict[str, float]]]:
    """A sweep directory (``agents.report.load_sweep``) and the MPC references that
    ``benchmarks/paper_4_2.py mpc`` wrote into it (``references/mpc__*.json``), by env id."""
    from agents.report import load_sweep

    path = Path(path)
    data = load_sweep(path)
    mpc = dict(load_mpc_reference(p) for p in sorted((path / "references").glob("mpc__*.json")))
    return data, mpc


# -- trajectory ---------------------------------------------------------------------------------


@dataclass
class Trajectory:
    """One episode on a vehicle task: ``t[k]``, the ground position ``(x[k], y[k]) = (u t,
    y)`` and the reference ``y_ref[k]`` of state ``k`` (``k = 0`` the reset state),
    ``steer[k]`` the steering executed from state ``k`` (rad), ``constraint[k] = |y - y_ref|
    - 0.1`` (m)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    steer: np.ndarray
    constraint: np.ndarray


Controller = Callable[[np.ndarray, dict[str, Any]], np.ndarray]


def policy_controller(policy: Policy) -> Controller:
    """A controller of (observation, info) from a policy of the observation."""
    return lambda obs, info: policy(obs)


def mpc_controller(env_id: str, iterations: int | None = None) -> Controller:
    """``agents.MPC`` (horizon 10) acting on the true state (``model.state_from_env``)."""
    from agents.envs import make_env
    from agents.mpc import MPC, MPCConfig
    from smoothgym.dynamics.models import model_for_env

    model = model_for_env(make_env(env_id))
    mpc = MPC(model, MPCConfig() if iterations is None else MPCConfig(iterations=iterations))
    return lambda obs, info: mpc.act(model.state_from_env(obs, info))


def run_trajectory(controller: Controller, env_id: str, *, seed: int = EVAL_SEED,
                   noise: float = 0.0, steps: int | None = None,
                   methods: Sequence[Any] = ()) -> Trajectory:
    """One episode from ``reset(seed=seed)`` on the reference (zero start errors) under
    observation noise U(-noise, noise); the controller's actions are clipped to the bounds."""
    from agents.envs import apply_methods, make_env

    if env_id not in VEHICLE_IDS:
        raise ValueError(f"env must be one of {VEHICLE_IDS}, got {env_id!r}")
    env = apply_methods(make_env(env_id, noise or None,
                                 make_kwargs={"init_errors": (0.0, 0.0, 0.0, 0.0)}),
                        methods, training=False)
    try:
        steps = int(env.spec.max_episode_steps) if steps is None else steps
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        u = _speed()
        low, high = env.action_space.low, env.action_space.high
        obs, info = env.reset(seed=seed)
        t, y, y_ref, steer = [info["t"]], [info["ground_state"][0]], [info["y_ref"]], []
        for _ in range(steps):
            a = np.clip(np.asarray(controller(obs, info), dtype=env.action_space.dtype)
                        .reshape(env.action_space.shape), low, high)
            obs, _, terminated, truncated, info = env.step(a)
            steer.append(float(a[0]))
            t.append(info["t"])
            y.append(info["ground_state"][0])
            y_ref.append(info["y_ref"])
            if terminated or truncated:
                break
    finally:
        env.close()
    t_a, y_a, ref_a = (np.asarray(v, dtype=np.float64) for v in (t, y, y_ref))
    return Trajectory(t_a, u * t_a, y_a, ref_a, np.asarray(steer),
                      np.abs(y_a - ref_a) - 0.1)


def _speed() -> float:
    from smoothgym.dynamics.vehicle import PARAMS

    return float(PARAMS.u)


def reference_path(env_id: str, t0: float, t1: float, n: int = 400) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """The reference ``(x_ref, y_ref) = (u t, y_ref(t))`` for ``t`` in ``[t0, t1]``."""
    from smoothgym.dynamics.vehicle import reference_y

    reference = "sine" if env_id == VEHICLE_IDS[0] else "double_line"
    t = np.linspace(t0, t1, n)
    return _speed() * t, np.asarray(reference_y(t, reference), dtype=np.float64)


# -- drawing ------------------------------------------------------------------------------------


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _slug(env_id: str) -> str:
    short = env_id.split("/")[-1]
    return "".join(c if c.isalnum() or c in "-." else "-" for c in short)


def _save(fig: Any, path: Path, arrays: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    np.savez(path.with_suffix(".npz"), **arrays)
    return path


def draw_fig2(d: dict[str, np.ndarray], out: Path, *, labels: tuple[str, str],
              k_units: str) -> Path:
    """Figure 2's panels from :func:`fig2_data`'s arrays."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.6))
    (ax_a, ax_b), (ax_c, ax_d) = axes
    n = d["mlp_actions"].shape[0]
    t = d["times"]
    for ax, name, label, color, tag in ((ax_a, "mlp", labels[0], "C0", "(a)"),
                                        (ax_b, "lipsnet", labels[1], "C1", "(b)")):
        mean, std = d[f"{name}_action_mean"], d[f"{name}_action_std"]
        ax.plot(t, mean, color=color, label=f"{label}: mean")
        ax.fill_between(t, mean - std, mean + std, color=color, alpha=0.25,
                        label="± 1 std over rollouts")
        ax.set_title(f"{tag} {label}: executed action, {n} noisy rollouts")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("action (force)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    lo = min(np.nanmin(d[f"{k}_action_mean"] - d[f"{k}_action_std"]) for k in ("mlp",
                                                                                 "lipsnet"))
    hi = max(np.nanmax(d[f"{k}_action_mean"] + d[f"{k}_action_std"]) for k in ("mlp",
                                                                                 "lipsnet"))
    pad = 0.05 * max(hi - lo, 1e-6)
    for ax in (ax_a, ax_b):
        ax.set_ylim(lo - pad, hi + pad)
    mesh = ax_c.pcolormesh(d["k_x1"], d["k_x2"], d["k"], shading="auto", cmap="viridis")
    ax_c.plot(*d["start"], "w*", ms=10, mec="k", label="start")
    bar = fig.colorbar(mesh, ax=ax_c)
    bar.set_label(f"K(x): {k_units} per unit of observation")
    ax_c.set_title(f"(c) {labels[1]}: K(x) over the state square")
    ax_c.set_xlabel("x1 (position)")
    ax_c.set_ylabel("x2 (velocity)")
    ax_c.legend(fontsize=7, loc="lower right")
    tx = np.concatenate([t, [t[-1] + (t[1] - t[0] if len(t) > 1 else 0.0)]])
    for name, label, color in (("mlp", labels[0], "C0"), ("lipsnet", labels[1], "C1")):
        mean, std = d[f"{name}_x1_mean"], d[f"{name}_x1_std"]
        ax_d.plot(tx, mean, color=color, label=label)
        ax_d.fill_between(tx, mean - std, mean + std, color=color, alpha=0.25)
    ax_d.axhline(0.0, color="k", lw=0.8, alpha=0.5)
    ax_d.set_title("(d) particle position x1 (paper's panel b)")
    ax_d.set_xlabel("time (s)")
    ax_d.set_ylabel("x1")
    ax_d.grid(alpha=0.3)
    ax_d.legend(fontsize=7)
    fig.suptitle(f"Double integrator (paper figure 2): start {d['start'].tolist()}, "
                 f"observation noise U(-{float(d['noise']):g}, {float(d['noise']):g}); "
                 f"mean ± std over {n} rollouts")
    fig.tight_layout()
    path = _save(fig, out / "fig2_double_integrator.png", d)
    plt.close(fig)
    return path


def draw_fig14(env: str, lines: dict[str, dict[str, Trend]], out: Path, *,
               mpc: dict[str, float] | None = None, confidence: float = 0.95) -> Path:
    """Figure 14's two trend plots of one env (``lines[metric][row]`` from :func:`trends`)."""
    from agents.report import METRIC_TITLES, METRICS

    plt = _plt()
    rows = list(dict.fromkeys(r for m in METRICS for r in lines[m]))
    colors = {r: f"C{i % 10}" for i, r in enumerate(rows)}
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    arrays: dict[str, Any] = {}
    for ax, metric, tag in zip(axes, METRICS, ("(a)", "(b)"), strict=True):
        for row, tr in lines[metric].items():
            ax.plot(tr.x, tr.iqm, "o-", color=colors[row], label=row)
            if np.all(np.isfinite(tr.low)):
                ax.fill_between(tr.x, tr.low, tr.high, color=colors[row], alpha=0.2)
            for k, v in asdict(tr).items():
                arrays[f"{metric}__{row}__{k}"] = v
        if mpc is not None:
            ax.axhline(mpc[metric], color="k", ls="--", lw=1, label="MPC (noise-free)")
            arrays[f"{metric}__mpc"] = np.float64(mpc[metric])
        ax.set_xscale("log")
        ax.set_xlabel("observation noise s, U(-s, s) per dimension")
        ax.set_ylabel(f"{metric} (IQM over seeds)")
        ax.set_title(f"{tag} {METRIC_TITLES[metric]}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[1].legend(fontsize=7)
    fig.suptitle(f"{_slug(env)} (paper figure 14): IQM over seeds, "
                 f"{confidence * 100:g} % bootstrap CI bands")
    fig.tight_layout()
    path = _save(fig, out / f"fig14_{_slug(env)}.png", arrays)
    plt.close(fig)
    return path


def draw_trajectory(env_id: str, trajs: dict[str, Trajectory], out: Path, *,
                    noise: float, seed: int) -> Path:
    """The path, steering and constraint panels of one episode per controller."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(9, 9))
    t0 = min(float(tr.t[0]) for tr in trajs.values())
    t1 = max(float(tr.t[-1]) for tr in trajs.values())
    xr, yr = reference_path(env_id, t0, t1)
    axes[0].plot(xr, yr, "k--", lw=1.2, label="reference")
    arrays: dict[str, Any] = {"reference_x": xr, "reference_y": yr}
    for i, (label, tr) in enumerate(trajs.items()):
        c = f"C{i % 10}"
        axes[0].plot(tr.x, tr.y, color=c, label=label)
        if len(tr.steer):  # each command held for one step: draw its last step too
            axes[1].step(tr.t[: len(tr.steer) + 1], np.append(tr.steer, tr.steer[-1]),
                         where="post", color=c, label=label)
        axes[2].plot(tr.t, tr.constraint, color=c, label=label)
        for k, v in asdict(tr).items():
            arrays[f"{label}__{k}"] = v
    axes[0].set_xlabel("x = u t (m)")
    axes[0].set_ylabel("y (m)")
    axes[0].set_title("(a) reference and vehicle paths")
    axes[1].set_ylabel("steering angle (rad)")
    axes[1].set_title("(b) steering command")
    axes[2].axhline(0.0, color="k", lw=0.8, alpha=0.6)
    axes[2].set_ylabel("|delta_rho| - 0.1 (m)")
    axes[2].set_title("(c) constraint (violated where > 0)")
    for ax in axes[1:]:
        ax.set_xlabel("reference time t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{_slug(env_id)}: one episode from the reference (reset seed {seed})\n"
                 f"policies under observation noise U(-{noise:g}, {noise:g}); MPC noise-free")
    fig.tight_layout()
    path = _save(fig, out / f"trajectory_{_slug(env_id)}.png", arrays)
    plt.close(fig)
    return path


# -- command line -------------------------------------------------------------------------------


def _real(low: float | None = None) -> Callable[[str], float]:
    """An argparse type: a finite number, ``>= low`` when ``low`` is given."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v) or (low is not None and v < low):
            bound = "" if low is None else f" >= {low:g}"
            raise argparse.ArgumentTypeError(f"expected a finite number{bound}, got {text}")
        return v
    return parse


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python benchmarks/paper_figures.py",
                                description="The paper's figures 2 and 14 and a vehicle "
                                            "trajectory plot from trained run directories.")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output directory of the PNGs (default {DEFAULT_OUT})")

    f2 = sub.add_parser("fig2", help="figure 2 on the double integrator (section 4.1)")
    f2.add_argument("--mlp", required=True, type=Path, help="run directory of the MLP policy")
    f2.add_argument("--lipsnet", required=True, type=Path,
                    help="run directory of the LipsNet-L policy (lipsnet-l or lipsnet-l-env)")
    f2.add_argument("--start", type=_real(), nargs=2, default=[0.5, 0.5], metavar=("X1", "X2"),
                    help="start state of every rollout (0.5 0.5: a corner of the evaluation "
                         "square U[-0.5, 0.5]^2)")
    f2.add_argument("--noise", type=_real(0.0), default=0.2,
                    help="observation noise U(-S, S) (0.2, section 4.1)")
    f2.add_argument("--rollouts", type=_positive_int, default=30, help="rollouts per policy")
    f2.add_argument("--steps", type=_positive_int, default=None,
                    help="steps per rollout (default: the episode, 200)")
    f2.add_argument("--seed", type=int, default=EVAL_SEED,
                    help=f"rollout i is reset(seed=SEED + i) ({EVAL_SEED})")
    f2.add_argument("--half-width", type=_real(), default=1.0,
                    help="K map over [-H, H]^2 (1: the training square)")
    f2.add_argument("--grid", type=_positive_int, default=101, help="K map points per axis")
    common(f2)

    f14 = sub.add_parser("fig14", help="figure 14's trends on the vehicle tasks (section 4.2)")
    f14.add_argument("sweep_dir", type=Path,
                     help="a sweep directory (agents.sweep; the MPC references that "
                          "benchmarks/paper_4_2.py mpc wrote into it are used)")
    f14.add_argument("--mpc", type=Path, nargs="+", default=[], metavar="MPC_JSON",
                     help="more MPC results (references/mpc__<env>.json of benchmarks/"
                          "paper_4_2.py mpc, or benchmarks/mpc_vehicle.py --json), one per task")
    f14.add_argument("--env", nargs="+", default=None,
                     help="envs to draw (default: every env of the sweep with a table-11 level)")
    f14.add_argument("--levels", type=_real(0.0), nargs="+", default=list(TABLE_11_LEVELS),
                     help="noise levels on the x axis (tables 11/12's)")
    f14.add_argument("--rows", nargs="+", default=None, metavar="ROW",
                     help="the sweep's rows to draw, in this order (default: all)")
    f14.add_argument("--confidence", type=float, default=0.95)
    f14.add_argument("--resamples", type=int, default=2000)
    f14.add_argument("--bootstrap-seed", type=int, default=0)
    common(f14)

    tr = sub.add_parser("trajectory", help="one episode's path and steering (figures 6/7)")
    tr.add_argument("--run", type=Path, action="append", default=[],
                    help="a run directory (repeat for several policies)")
    tr.add_argument("--mpc", action="store_true", help="add MPC (horizon 10, noise-free)")
    tr.add_argument("--mpc-iterations", type=_positive_int, default=None,
                    help="L-BFGS iterations per MPC step (default: agents.MPCConfig's, 30)")
    tr.add_argument("--env", choices=VEHICLE_IDS, default=None,
                    help="the vehicle task (default: the runs' env)")
    tr.add_argument("--noise", type=_real(0.0), default=FIG67_NOISE,
                    help=f"the policies' observation noise U(-S, S) ({FIG67_NOISE}, figures "
                         f"6/7)")
    tr.add_argument("--seed", type=int, default=EVAL_SEED,
                    help=f"the episode is reset(seed=SEED) ({EVAL_SEED})")
    tr.add_argument("--steps", type=_positive_int, default=None,
                    help="steps (default: the episode, 200)")
    common(tr)
    return p


def _labels(runs: Sequence[tuple[Path, dict]]) -> list[str]:
    """Legend labels: a sweep point's row (its ``point.json``), else the run's actor; the run
    directory's name is added where two would read the same."""
    names = [_row_label(d) or run["actor"] for d, run in runs]
    return [f"{n} ({d.name})" if names.count(n) > 1 else n
            for n, (d, _) in zip(names, runs, strict=True)]


def _row_label(run_dir: Path) -> str | None:
    from agents.sweep import POINT_FILE

    try:
        return str(json.loads((Path(run_dir) / POINT_FILE).read_text())["label"])
    except (OSError, ValueError, KeyError):
        return None


def cmd_fig2(args: argparse.Namespace) -> list[Path]:
    mlp, mlp_run = load_run(args.mlp, DOUBLE_INTEGRATOR, "mlp")
    lips, lips_run = load_run(args.lipsnet, DOUBLE_INTEGRATOR, "lipsnet")
    if not callable(getattr(lips.actor, "lipschitz", None)):
        raise ValueError(f"--lipsnet {args.lipsnet}: actor {lips_run['actor']!r} has no "
                         f"lipschitz(x) (train lipsnet-l or lipsnet-l-env)")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    d = fig2_data(mlp, lips, start=args.start, noise=args.noise, rollouts=args.rollouts,
                  seed=args.seed, steps=args.steps, half_width=args.half_width,
                  grid=args.grid)
    return [draw_fig2(d, args.out, labels=(mlp_run["actor"], lips_run["actor"]),
                      k_units=k_scale(lips)[1])]


def cmd_fig14(args: argparse.Namespace) -> list[Path]:
    from agents.report import METRICS

    if not 0 < args.confidence < 1:
        raise ValueError(f"--confidence must be in (0, 1), got {args.confidence}")
    if args.resamples < 100:
        raise ValueError(f"--resamples must be >= 100, got {args.resamples}")
    data, mpc = load_results(args.sweep_dir)
    mpc.update(load_mpc_reference(p) for p in args.mpc)
    envs = args.env or [e for e in data.envs if _level_labels(data, e, args.levels)]
    for e in envs:
        if e not in data.envs:
            raise ValueError(f"--env {e}: not in the sweep (envs: {data.envs})")
        if not _level_labels(data, e, args.levels):
            raise ValueError(f"{args.sweep_dir}: no evaluation of {e} at the levels "
                             f"{args.levels} (evaluated: {data.noise[e]})")
    if not envs:
        raise ValueError(f"{args.sweep_dir}: no env evaluated at the levels {args.levels}")
    unknown = [r for r in args.rows or () if r not in data.rows]
    if unknown:
        raise ValueError(f"--rows {unknown}: not rows of the sweep (rows: {data.rows})")
    paths = []
    for env in envs:
        lines = {m: trends(data, env, m, levels=args.levels, confidence=args.confidence,
                           n_resamples=args.resamples, seed=args.bootstrap_seed)
                 for m in METRICS}
        if args.rows:
            lines = {m: {r: by_row[r] for r in args.rows if r in by_row}
                     for m, by_row in lines.items()}
        paths.append(draw_fig14(env, lines, args.out, mpc=mpc.get(env),
                                confidence=args.confidence))
    return paths


def cmd_trajectory(args: argparse.Namespace) -> list[Path]:
    if not args.run and not args.mpc:
        raise ValueError("give at least one --run or --mpc")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    loaded = [load_run(d, args.env, "run") for d in args.run]
    env_id = args.env or (loaded[0][1]["env"] if loaded else None)
    if env_id is None:
        raise ValueError("--env is needed without --run")
    if env_id not in VEHICLE_IDS:
        raise ValueError(f"the runs trained on {env_id}; the trajectory plot is for "
                         f"{VEHICLE_IDS}")
    for d, (_, run) in zip(args.run, loaded, strict=True):
        if run["env"] != env_id:
            raise ValueError(f"--run {d}: the run trained on {run['env']}, expected {env_id}")
    trajs = {}
    for label, (policy, _) in zip(_labels([(d, r) for d, (_, r) in zip(args.run, loaded,
                                                                         strict=True)]),
                                  loaded, strict=True):
        trajs[label] = run_trajectory(policy_controller(policy), env_id, seed=args.seed,
                                      noise=args.noise, steps=args.steps,
                                      methods=policy.methods)
    if args.mpc:
        trajs["MPC"] = run_trajectory(mpc_controller(env_id, args.mpc_iterations), env_id,
                                      seed=args.seed, noise=0.0, steps=args.steps)
    return [draw_trajectory(env_id, trajs, args.out, noise=args.noise, seed=args.seed)]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    from agents.evaluate import check_output_dir

    commands = {"fig2": cmd_fig2, "fig14": cmd_fig14, "trajectory": cmd_trajectory}
    try:
        check_output_dir(args.out, "--out")
        paths = commands[args.command](args)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    for path in paths:
        print(f"wrote {path} (arrays: {path.with_suffix('.npz').name})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
