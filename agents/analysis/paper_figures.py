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
  interquartile mean over seeds with its 95 % percentile bootstrap CI band
  (``agents.analysis.stats``,
  as ``agents.report``; the paper's shadow was the standard deviation), at the noise levels
  of tables 11/12; MPC (noise-free) as a dashed reference line.
* ``trajectory`` (paper figures 6/7): one episode per policy from the same evaluation start on
  the reference (zero start errors, ``t0`` from ``reset(seed=SEED)``), under observation noise
  ``--noise`` (0.002, figures 6/7); MPC (``--mpc``) from the true state, noise-free. Panels:
  the reference path and each path (x = u t against y), the steering command, and the
  constraint ``|delta_rho| - 0.1`` (feasible where <= 0) over time.

:func:`redraw` draws a figure again from its ``.npz`` alone. The figures are in the paper's
layouts; their titles claim the paper's setting only where ``--setting`` says so (figure 14),
and every actor has its one colour (``agents.analysis.colors``).

Every number comes from a small function returning arrays (:func:`noisy_rollouts`,
:func:`action_band`, :func:`k_map`, :func:`trends`, :func:`run_trajectory`); the drawing
functions only plot them. Everything is seeded: the same command gives the same arrays.
matplotlib (the ``report`` extra) is imported only when drawing.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from smoothgym import validation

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
    """``agents.runs.evaluate.load_policy`` with a check that the run trained on ``env_id``."""
    from agents.runs.evaluate import load_policy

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
    import gymnasium as gym

    from agents.runs.evaluate import Step, evaluate_policy

    start = np.asarray(start, dtype=np.float64)
    if start.shape != (2,) or not np.all(np.isfinite(start)):
        raise ValueError(f"start must be two finite numbers [x1, x2], got {start.tolist()}")
    if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a finite number >= 0, got {noise!r}")
    rollouts = validation.positive_int(rollouts, "rollouts")
    spec = gym.spec(env_id)
    limit = int(spec.max_episode_steps)
    steps = limit if steps is None else steps
    steps = validation.positive_int(steps, "steps")
    actions = np.full((rollouts, steps), np.nan)
    states = np.full((rollouts, steps + 1, 2), np.nan)
    dt = [float("nan")]

    def record(step: Step) -> None:
        states[step.episode, step.t] = step.env.unwrapped.state
        if step.action is not None:
            actions[step.episode, step.t - 1] = step.action[0]
        dt[0] = float(step.env.unwrapped.dt)

    evaluate_policy(policy, env_id, episodes=rollouts, obs_noise=noise or None, seed=seed,
                    make_kwargs={"max_episode_steps": min(steps, limit)},
                    methods=policy.methods, reset_options={"state": start}, lockstep=True,
                    on_step=record)
    return Rollouts(dt[0] * np.arange(steps), actions, states)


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

    The ``-env`` LipsNet actors (``agents.algorithms.model_based.EnvUnitLipsNet``) report K in the
    env's
    action units already; the tanh-squashed actors (``lipsnet-g`` / ``lipsnet-l``) report it
    in normalised units, which the bound's half-range ``(high - low) / 2`` scales (tanh is
    1-Lipschitz).
    """
    from agents.algorithms.model_based import EnvUnitLipsNet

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


def level_labels(data: Any, env: str, levels: Sequence[float]) -> list[tuple[float, str]]:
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
    its percentile bootstrap CI (``agents.analysis.stats.summarize``, as ``agents.report.compute``)
    of
    ``metric`` at each of ``levels`` the sweep evaluated on ``env``."""
    from agents.analysis import stats
    from agents.analysis.report import METRICS

    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    found = level_labels(data, env, levels)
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
    from agents.analysis.report import load_sweep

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


def policy_controller(policy: Policy) -> Any:
    """A controller of (observation, info) from a policy of the observation."""
    from agents.runs.evaluate import as_controller

    return as_controller(policy)


def mpc_controller(env_id: str, iterations: int | None = None) -> Any:
    """``agents.MPC`` (horizon 10) acting on the true state (``model.state_from_env``)."""
    from agents.algorithms.envs import make_env
    from agents.algorithms.mpc import MPCConfig, MPCController
    from smoothgym.dynamics.models import model_for_env

    return MPCController(model_for_env(make_env(env_id)),
                         MPCConfig() if iterations is None else MPCConfig(iterations=iterations))


def run_trajectory(controller: Any, env_id: str, *, seed: int = EVAL_SEED,
                   noise: float = 0.0, steps: int | None = None,
                   methods: Sequence[Any] = ()) -> Trajectory:
    """One episode from ``reset(seed=seed)`` on the reference (zero start errors) under
    observation noise U(-noise, noise); the controller's actions are clipped to the bounds."""
    import gymnasium as gym

    from agents.runs.evaluate import Step, evaluate_policy

    if env_id not in VEHICLE_IDS:
        raise ValueError(f"env must be one of {VEHICLE_IDS}, got {env_id!r}")
    limit = int(gym.spec(env_id).max_episode_steps)
    steps = limit if steps is None else steps
    steps = validation.positive_int(steps, "steps")
    t: list[float] = []
    y: list[float] = []
    y_ref: list[float] = []
    steer: list[float] = []

    def record(step: Step) -> None:
        if step.action is not None:
            steer.append(float(step.action[0]))
        t.append(step.info["t"])
        y.append(step.info["ground_state"][0])
        y_ref.append(step.info["y_ref"])

    evaluate_policy(controller, env_id, episodes=1, obs_noise=noise or None, seed=seed,
                    make_kwargs={"init_errors": (0.0, 0.0, 0.0, 0.0),
                                 "max_episode_steps": min(steps, limit)},
                    methods=methods, on_step=record)
    u = _speed()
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
# Colours and line styles: agents.analysis.colors (one colour per actor in every figure); the
# figures are in the paper's layouts, their titles say so and claim the paper's setting only
# when told (``setting``).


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
    fig.savefig(path, dpi=110, bbox_inches="tight")
    np.savez(path.with_suffix(".npz"), **arrays)
    return path


def draw_fig2(d: dict[str, np.ndarray], out: Path, *, labels: tuple[str, str]) -> Path:
    """Figure 2's panels, in the paper's layout, from :func:`fig2_data`'s arrays; ``labels``:
    the MLP's and the LipsNet's legend names (kept in the ``.npz`` as ``labels``)."""
    from agents.analysis.colors import styles

    plt = _plt()
    style = styles(labels)
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.6), layout="constrained")
    (ax_a, ax_b), (ax_c, ax_d) = axes
    n = d["mlp_actions"].shape[0]
    t = d["times"]
    for ax, name, label, tag in ((ax_a, "mlp", labels[0], "(a)"),
                                 (ax_b, "lipsnet", labels[1], "(b)")):
        mean, std, color = d[f"{name}_action_mean"], d[f"{name}_action_std"], style[label].color
        ax.plot(t, mean, color=color, label=f"{label}: mean")
        ax.fill_between(t, mean - std, mean + std, color=color, alpha=0.25,
                        label="± 1 std over rollouts")
        ax.set_title(f"{tag} {label}: executed action, {n} noisy rollouts")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("action: force (N)")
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
    scale = float(d["k_scale"])
    bar = fig.colorbar(mesh, ax=ax_c)
    bar.set_label("K(x): N per unit of observation"
                  + ("" if scale == 1 else f"\n(the actor's normalised K x {scale:g})"))
    ax_c.set_title(f"(c) {labels[1]}: K(x) over the state square")
    ax_c.set_xlabel("x1: position (m)")
    ax_c.set_ylabel("x2: velocity (m/s)")
    ax_c.legend(fontsize=7, loc="lower right")
    tx = np.concatenate([t, [t[-1] + (t[1] - t[0] if len(t) > 1 else 0.0)]])
    for name, label in (("mlp", labels[0]), ("lipsnet", labels[1])):
        mean, std, color = d[f"{name}_x1_mean"], d[f"{name}_x1_std"], style[label].color
        ax_d.plot(tx, mean, color=color, label=label)
        ax_d.fill_between(tx, mean - std, mean + std, color=color, alpha=0.25)
    ax_d.axhline(0.0, color="k", lw=0.8, alpha=0.5)
    ax_d.set_title("(d) particle position x1 (paper's panel b)")
    ax_d.set_xlabel("time (s)")
    ax_d.set_ylabel("x1: position (m)")
    ax_d.grid(alpha=0.3)
    ax_d.legend(fontsize=7)
    fig.suptitle(f"Double integrator in the layout of the paper's figure 2: start "
                 f"{d['start'].tolist()}, observation noise U(-{float(d['noise']):g}, "
                 f"{float(d['noise']):g}); mean ± std over {n} rollouts")
    path = _save(fig, out / "fig2_double_integrator.png", {**d, "labels": np.array(labels)})
    plt.close(fig)
    return path


def draw_fig14(env: str, lines: dict[str, dict[str, Trend]], out: Path, *,
               mpc: dict[str, float] | None = None, confidence: float = 0.95,
               setting: str | None = None) -> Path:
    """Figure 14's two trend plots of one env (``lines[metric][row]`` from :func:`trends`);
    ``setting`` (what the runs are, e.g. ``"pilot, 6 000 iterations"``) goes in the title,
    which without it claims only the paper's layout."""
    from agents.analysis import stats
    from agents.analysis.colors import REFERENCE_COLOR, styles
    from agents.analysis.report import AXIS_LABELS, METRIC_TITLES, METRICS

    plt = _plt()
    style = styles(r for m in METRICS for r in lines[m])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
    arrays: dict[str, Any] = {"env": np.array(env), "confidence": np.float64(confidence),
                              "setting": np.array(setting or "")}
    for ax, metric, tag in zip(axes, METRICS, ("(a)", "(b)"), strict=True):
        for row, tr in lines[metric].items():
            s = style[row]
            ax.plot(tr.x, tr.iqm, color=s.color, ls=s.linestyle, marker=s.marker, label=row)
            if np.all(np.isfinite(tr.low)):
                ax.fill_between(tr.x, tr.low, tr.high, color=s.color, alpha=0.2)
            for k, v in asdict(tr).items():
                arrays[f"{metric}__{row}__{k}"] = v
        if mpc is not None:
            ax.axhline(mpc[metric], color=REFERENCE_COLOR, ls="--", lw=1,
                       label="MPC (noise-free)")
            arrays[f"{metric}__mpc"] = np.float64(mpc[metric])
        ax.set_xscale("log")
        ax.set_xlabel("observation noise a: U(-a, a) per dimension (in its units)")
        ax.set_ylabel(f"{AXIS_LABELS[metric]} (IQM over seeds)")
        ax.set_title(f"{tag} {METRIC_TITLES[metric]}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[1].legend(fontsize=7)
    layout = "in the layout of the paper's figure 14"
    fig.suptitle(f"{_slug(env)}: {setting or layout}\nIQM "
                 f"over seeds, {confidence * 100:g} % bootstrap CI bands (the range below "
                 f"{stats.MIN_CI_N} seeds)")
    path = _save(fig, out / f"fig14_{_slug(env)}.png", arrays)
    plt.close(fig)
    return path


def draw_trajectory(env_id: str, trajs: dict[str, Trajectory], out: Path, *,
                    noise: float, seed: int) -> Path:
    """The path, steering and constraint panels of one episode per controller (MPC, a
    reference controller, black dashed)."""
    from agents.analysis.colors import styles

    plt = _plt()
    style = styles(trajs)
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), layout="constrained")
    t0 = min(float(tr.t[0]) for tr in trajs.values())
    t1 = max(float(tr.t[-1]) for tr in trajs.values())
    xr, yr = reference_path(env_id, t0, t1)
    axes[0].plot(xr, yr, color="0.7", lw=3, label="reference path")
    arrays: dict[str, Any] = {"reference_x": xr, "reference_y": yr,
                              "noise": np.float64(noise), "seed": np.int64(seed)}
    for label, tr in trajs.items():
        kw = {"color": style[label].color, "ls": style[label].linestyle, "label": label}
        axes[0].plot(tr.x, tr.y, **kw)
        if len(tr.steer):  # each command held for one step: draw its last step too
            axes[1].step(tr.t[: len(tr.steer) + 1], np.append(tr.steer, tr.steer[-1]),
                         where="post", **kw)
        axes[2].plot(tr.t, tr.constraint, **kw)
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
    path = _save(fig, out / f"trajectory_{_slug(env_id)}.png", arrays)
    plt.close(fig)
    return path


def redraw(npz: str | Path, out: Path, *, setting: str | None = None,
           noise: float = FIG67_NOISE, seed: int = EVAL_SEED) -> Path:
    """Draw a figure again into ``out`` from the ``.npz`` of its arrays (``fig2_*``,
    ``fig14_*``, ``trajectory_*``: the name says which), without the runs; ``setting``,
    ``noise`` and ``seed`` stand in for what files written before they were kept lack."""
    npz = Path(npz)
    kind, _, slug = npz.stem.partition("_")
    with np.load(npz) as f:
        d = {k: f[k] for k in f.files}
    if kind == "fig2":
        labels = [str(x) for x in d.pop("labels", ("mlp", "lipsnet-l"))]
        return draw_fig2(d, out, labels=(labels[0], labels[1]))
    if kind not in ("fig14", "trajectory"):
        raise ValueError(f"{npz}: not the arrays of a figure (fig2_, fig14_, trajectory_*.npz)")
    cls = Trend if kind == "fig14" else Trajectory
    rows: dict[tuple[str, ...], dict[str, np.ndarray]] = {}
    for key, v in d.items():  # "metric__row__field" (fig14), "label__field" (trajectory)
        *head, name = key.split("__")
        if head and name in cls.__dataclass_fields__:
            rows.setdefault(tuple(head), {})[name] = v
    env = str(d.get("env", f"SmoothGym/{slug}"))
    if kind == "trajectory":
        return draw_trajectory(env, {h[0]: Trajectory(**a) for h, a in rows.items()}, out,
                               noise=float(d.get("noise", noise)), seed=int(d.get("seed", seed)))
    lines = {m: {h[1]: Trend(**a) for h, a in rows.items() if h[0] == m}
             for m in ("return", "fluctuation")}
    mpc = {m: float(d[f"{m}__mpc"]) for m in lines if f"{m}__mpc" in d} or None
    return draw_fig14(env, lines, out, mpc=mpc, confidence=float(d.get("confidence", 0.95)),
                      setting=setting or str(d.get("setting", "")) or None)
