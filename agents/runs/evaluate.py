"""Deterministic evaluation: the one rollout loop (:func:`evaluate_policy`), trained runs as
policies (:func:`load_policy`), and a run scored under a protocol (:func:`evaluate_run`).

Each episode ``i`` starts from ``reset(seed=seed + i)`` on a fresh env built as in training
(:func:`agents.algorithms.envs.make_env`: ``ObservationNoise`` at the level asked for and
``RecordActionFluctuation``, then the run's smoothing methods' ``wrap_env(training=False)``),
so every policy evaluated with the same seed sees the same initial states and the same noise
sequence until their actions differ. Scores: the undiscounted return and the fluctuation ratio
(paper eq. 3, in the env's action units) of each episode; the fluctuation over the setup's
window (the first 500 steps of cartpole and reacher, paper section 4.3) unless
``score_all_steps``.

A **controller** is anything with ``act(obs, info) -> action`` (and optionally ``reset()``,
called when an episode starts): it may read ``info``, so MPC on the true state and the LQR
reference are controllers too. A plain callable ``policy(obs) -> action`` (an
:class:`ActorPolicy`) is one as well.
"""

from __future__ import annotations

import importlib
import json
import math
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from agents.algorithms.envs import apply_methods, describe_scoring, make_env
from agents.methods.registry import build_methods, parse_methods, trained_network
from agents.networks.actors import build_actor
from agents.networks.normalizer import NormalizedActor, ObservationNormalizer
from agents.runs.checkpoint import POLICY_FORMAT, POLICY_NAME, load_file
from agents.runs.config import DEFAULT_EVAL_SEED
from agents.runs.provenance import PolicySource, policy_source
from smoothgym import validation
from smoothgym.noise import NoiseLike, NoiseSpec

__all__ = ["ActorPolicy", "Controller", "EvalProtocol", "EvalResult", "PolicySource",
           "RunEvaluation", "Step",
           "constant_action_note", "evaluate_policy", "evaluate_run", "format_table",
           "load_policy", "noise_label", "video_recorder"]

Policy = Callable[[np.ndarray], np.ndarray]

#: ``EvalProtocol.obs_noise`` level (``--obs-noise train``): the run's own training noise.
TRAIN_NOISE = "train"


@dataclass
class EvalResult:
    """Per-episode returns and fluctuation ratios of one evaluation."""

    returns: list[float] = field(default_factory=list)
    fluctuations: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)

    @property
    def return_mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def return_std(self) -> float:
        return float(np.std(self.returns))

    @property
    def fluctuation_mean(self) -> float:
        return float(np.mean(self.fluctuations))

    @property
    def fluctuation_std(self) -> float:
        return float(np.std(self.fluctuations))

    def to_dict(self) -> dict[str, Any]:
        return {"return_mean": self.return_mean, "return_std": self.return_std,
                "fluctuation_mean": self.fluctuation_mean,
                "fluctuation_std": self.fluctuation_std, "episodes": len(self.returns),
                "returns": self.returns, "fluctuations": self.fluctuations,
                "lengths": self.lengths}


class Controller(Protocol):
    """What :func:`evaluate_policy` drives: an action from the observation and the info."""

    def act(self, obs: np.ndarray, info: Any) -> np.ndarray: ...


@dataclass
class Step:
    """What :func:`evaluate_policy`'s ``on_step`` sees: after a reset (``t = 0``, ``action``
    and ``reward`` None) and after every step of episode ``episode``."""

    episode: int
    t: int
    env: gym.Env
    obs: np.ndarray
    info: Mapping[str, Any]
    action: np.ndarray | None = None
    reward: float | None = None


class _ObservationPolicy:
    """A controller of a plain policy ``policy(obs)`` (batch in, batch out in lockstep)."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def act(self, obs: np.ndarray, info: Any) -> np.ndarray:
        return self.policy(obs)


def as_controller(policy: Controller | Policy) -> Controller:
    """``policy`` if it has ``act(obs, info)``, else the controller of ``policy(obs)``."""
    if callable(getattr(policy, "act", None)):
        return policy  # type: ignore[return-value]
    if not callable(policy):
        raise TypeError(f"policy must be a controller (act(obs, info)) or a callable "
                        f"policy(obs), got {type(policy).__name__}")
    return _ObservationPolicy(policy)


def evaluate_policy(
    policy: Controller | Policy, env_id: str, *, episodes: int, obs_noise: NoiseLike = None,
    seed: int = DEFAULT_EVAL_SEED, make_kwargs: dict[str, Any] | None = None,
    methods: Sequence[Any] = (), score_all_steps: bool = False,
    reset_options: Mapping[str, Any] | None = None, lockstep: bool = False,
    on_step: Callable[[Step], None] | None = None,
    on_episode: Callable[[EvalResult], None] | None = None,
    wrap: Callable[[gym.Env], gym.Env] | None = None,
) -> EvalResult:
    """Roll ``policy`` (a controller, or ``policy(obs) -> action`` in the env's units) for
    ``episodes`` episodes; returns their scores.

    Actions are clipped to the action space before they are sent (a policy's valid output).
    ``methods`` wrap the env as in training (``wrap_env(training=False)``).
    ``reset_options`` go to every ``reset`` (e.g. ``{"state": [x1, x2]}``). With ``lockstep``
    the episodes run side by side, each on its own env, and the controller is called once per
    step with the stacked observations ``(episodes, obs_dim)`` and the list of infos (an
    episode that ended keeps its last observation and info; its actions are not sent): one
    batched forward pass or solve per step. ``on_step(Step)`` sees every reset and step (for
    figures); ``on_episode(result)`` runs after each finished episode (sequential mode).
    ``wrap(env)`` wraps each env before the methods do (inside their wrappers, so it sees the
    env's own observations and the executed actions): gymnasium's ``RecordVideo`` with
    ``make_kwargs={"render_mode": "rgb_array"}``, or a recorder.
    """
    episodes = validation.positive_int(episodes, "episodes")
    seed = validation.nonnegative_int(seed, "seed")
    controller = as_controller(policy)
    n_envs = episodes if lockstep else 1
    envs = []
    for _ in range(n_envs):
        env = make_env(env_id, obs_noise, make_kwargs=make_kwargs,
                       score_all_steps=score_all_steps)
        envs.append(apply_methods(env if wrap is None else wrap(env), methods,
                                  training=False))
    result = EvalResult()
    options = None if reset_options is None else dict(reset_options)
    try:
        if lockstep:
            _lockstep(controller, envs, seed, options, on_step, result)
        else:
            for i in range(episodes):
                _episode(controller, envs[0], i, seed, options, on_step, result)
                if on_episode is not None:
                    on_episode(result)
    finally:
        for env in envs:
            env.close()
    return result


def _send(env: gym.Env, action: Any) -> tuple[np.ndarray, ...]:
    space = env.action_space
    a = np.clip(np.asarray(action, dtype=space.dtype).reshape(space.shape), space.low,
                space.high)
    return (a, *env.step(a))


def _episode(controller: Controller, env: gym.Env, i: int, seed: int,
             options: dict[str, Any] | None, on_step: Callable[[Step], None] | None,
             result: EvalResult) -> None:
    reset = getattr(controller, "reset", None)
    if callable(reset):
        reset()
    obs, info = env.reset(seed=seed + i, options=options)
    if on_step is not None:
        on_step(Step(i, 0, env, obs, info))
    total, length = 0.0, 0
    while True:
        a, obs, reward, terminated, truncated, info = _send(env, controller.act(obs, info))
        total += float(reward)
        length += 1
        if on_step is not None:
            on_step(Step(i, length, env, obs, info, a, float(reward)))
        if terminated or truncated:
            break
    result.returns.append(total)
    result.fluctuations.append(float(info["smoothness"]["fluctuation"]))
    result.lengths.append(length)


def _lockstep(controller: Controller, envs: list[gym.Env], seed: int,
              options: dict[str, Any] | None, on_step: Callable[[Step], None] | None,
              result: EvalResult) -> None:
    reset = getattr(controller, "reset", None)
    if callable(reset):
        reset()
    n = len(envs)
    firsts = [env.reset(seed=seed + i, options=options) for i, env in enumerate(envs)]
    obs = np.stack([o for o, _ in firsts])
    infos = [inf for _, inf in firsts]
    if on_step is not None:
        for i, env in enumerate(envs):
            on_step(Step(i, 0, env, obs[i], infos[i]))
    totals, lengths = np.zeros(n), np.zeros(n, dtype=int)
    flucts = np.full(n, np.nan)
    alive = np.ones(n, dtype=bool)
    while alive.any():
        actions = np.asarray(controller.act(obs, infos))
        for i in np.flatnonzero(alive):
            a, o, reward, terminated, truncated, info = _send(envs[i], actions[i])
            obs[i], infos[i] = o, info
            totals[i] += float(reward)
            lengths[i] += 1
            if on_step is not None:
                on_step(Step(int(i), int(lengths[i]), envs[i], o, info, a, float(reward)))
            if terminated or truncated:
                alive[i] = False
                flucts[i] = float(info["smoothness"]["fluctuation"])
    result.returns += totals.tolist()
    result.fluctuations += flucts.tolist()
    result.lengths += lengths.tolist()


class ActorPolicy:
    """A normalised-action actor as an env-unit policy: ``low + (a + 1) / 2 * (high - low)``.

    Called with one observation ``(obs_dim,)`` it returns one action ``(act_dim,)``; with a
    batch ``(B, obs_dim)`` (one forward pass) it returns ``(B, act_dim)``. ``source`` says
    which run and step the actor comes from (:class:`PolicySource`; None when built by hand).
    """

    def __init__(self, actor: nn.Module, low: np.ndarray, high: np.ndarray,
                 methods: Sequence[Any] = (), source: PolicySource | None = None) -> None:
        self.actor = actor.eval()
        self.source = source
        self.methods = list(methods)  # the run's smoothing methods (their evaluation wrappers)
        self.low = np.asarray(low, dtype=np.float64)
        self.half = (np.asarray(high, dtype=np.float64) - self.low) / 2.0

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        single = x.ndim == 1
        a = self.actor(x.unsqueeze(0) if single else x).numpy().astype(np.float64)
        return self.low + ((a[0] if single else a) + 1.0) * self.half


def import_modules(imports: Sequence[str]) -> None:
    """Import ``imports`` (modules that register a run's custom actor or method)."""
    for module in imports:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ValueError(f"--import {module}: cannot import it ({exc})") from None


def load_policy(
    run_dir: str | Path, imports: Sequence[str] = ()
) -> tuple[ActorPolicy, dict[str, Any]]:
    """The actor saved in ``RUN_DIR/policy.pt`` as an env-unit policy, and the run config.

    The run's smoothing methods are rebuilt too (``policy.methods``: their ``make_actor``
    shaped the network, their ``wrap_env`` wraps the evaluation envs). ``imports`` are modules
    to import first: those that register a custom actor or method the run used.

    Safe on a received run: the file is loaded weights-only (no code in it runs, see
    :mod:`agents.runs.checkpoint`). ValueError when ``policy.pt`` belongs to another run than
    the directory's ``config.json`` (their :func:`~agents.runs.config.config_hash` differ).
    ``policy.source`` records the step the policy comes from (:class:`PolicySource`). With saved
    observation statistics (PPO) the policy is the actor after its ``ObservationNormalizer``.
    """
    import_modules(imports)
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"run directory {run_dir} does not exist")
    path = run_dir / POLICY_NAME
    data = load_file(path, POLICY_FORMAT)
    run = data.get("run")
    if not isinstance(run, Mapping):
        raise ValueError(f"{path} does not record its run configuration")
    run = dict(run)
    try:
        obs_dim, act_dim = (int(d) for d in data["dims"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{path} does not record its observation and action sizes") from None
    hint = ("; if the run used a custom actor or method, import the module that registers it "
            "(python -m agents.evaluate RUN --import MODULE, or load_policy(run, "
            "imports=[MODULE]))")
    try:
        methods = build_methods(parse_methods(run.get("methods")))
        actor = build_actor(run["actor"], obs_dim, act_dim, run["actor_options"], methods)
    except ValueError as exc:
        raise ValueError(f"{run_dir}: {exc}{hint if 'unknown' in str(exc) else ''}") from None
    except KeyError as exc:
        raise ValueError(f"{path}: its run configuration lacks {exc}") from None
    source = policy_source(run_dir, run, data)
    try:
        actor.load_state_dict(data["actor"])
        if "obs_normalizer" in data:  # PPO: the observation statistics are the policy's
            actor = NormalizedActor(ObservationNormalizer.from_state(data["obs_normalizer"]),
                                    actor)
    except (RuntimeError, KeyError) as exc:
        raise ValueError(f"{path} does not match its run config ({exc})") from None
    return ActorPolicy(actor, np.asarray(data["action_low"]), np.asarray(data["action_high"]),
                       methods, source), run


def run_network(run: Mapping[str, Any]) -> str:
    """The actor network a recorded run (its config.json) trained: its ``network``, or for a
    run recorded before that field, the one its actor and methods built."""
    return run.get("network") or trained_network(run["actor"], run.get("methods") or (),
                                                 strict=False)


def noise_label(obs_noise: NoiseLike) -> str:
    """A JSON key / table label for a noise level (:attr:`smoothgym.noise.NoiseSpec.label`)."""
    return NoiseSpec(obs_noise).label


def resolve_eval_noise(level: float | str, run: Mapping[str, Any]) -> tuple[str, Any]:
    """(table label, noise level) of one level; ``train`` becomes the run's training noise."""
    if level == TRAIN_NOISE:
        train = run.get("obs_noise") or 0.0
        return f"train ({noise_label(train)})", train
    spec = NoiseSpec(level, "--obs-noise")
    return spec.label, spec.value


def run_env_kwargs(run: Mapping[str, Any]) -> dict[str, Any]:
    """The gym.make keyword arguments a run (its config.json) is evaluated with by default:
    its ``eval_env_kwargs`` when set, else its training ``env_kwargs``; ``{}`` for a run
    recorded before either existed."""
    chosen = run.get("eval_env_kwargs")
    return dict((run.get("env_kwargs") or {}) if chosen is None else chosen)


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any] | None,
                     flag: str = "--env-kwargs") -> None:
    """ValueError naming ``flag`` unless ``gym.make(env_id, **env_kwargs)`` builds and resets.

    Run before any episode, so that a key the env does not take (a TypeError from its
    constructor) or a value it refuses fails at once with the env's own message.
    """
    if not env_kwargs:
        return
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"{flag} must be a JSON object, got {env_kwargs!r}")
    shown = json.dumps(env_kwargs)
    if env_kwargs.get("max_episode_steps") is not None:  # gym.make takes any integer
        try:
            validation.positive_int(env_kwargs["max_episode_steps"], "max_episode_steps")
        except ValueError as exc:
            raise ValueError(f"{flag} {shown}: {exc}") from None
    try:
        env = make_env(env_id, make_kwargs=env_kwargs, record_fluctuation=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{flag} {shown}: {env_id} rejects it ({exc})") from None
    try:
        env.reset(seed=0)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{flag} {shown}: {env_id} rejects it at reset ({exc})") from None
    finally:
        env.close()


# -- a run under a protocol -------------------------------------------------------------------


@dataclass(frozen=True)
class EvalProtocol:
    """How a trained run is scored: ``python -m agents.evaluate``'s options, a sweep's
    ``[eval]`` table.

    ``obs_noise``: the levels, each a number, ``"paper"`` (the env's paper noise) or
    ``"train"`` (the run's training noise); ``env_kwargs``: the evaluation env's gym.make
    arguments (None: the run's own, :func:`run_env_kwargs`). ``extra_env_kwargs``: further
    scored protocols, name -> gym.make arguments: every level is scored again under each,
    labelled ``LEVEL @NAME`` (e.g. the double integrator from its training square,
    ``{"train_space": {"init_low": -1.0, "init_high": 1.0}}``, beside U[-0.5, 0.5]^2).
    """

    episodes: int = 10
    obs_noise: tuple[float | str, ...] = (TRAIN_NOISE,)
    seed: int = DEFAULT_EVAL_SEED
    env_kwargs: dict[str, Any] | None = None
    score_all_steps: bool = False
    imports: tuple[str, ...] = ()
    extra_env_kwargs: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "episodes", validation.positive_int(self.episodes,
                                                                     "--episodes"))
        object.__setattr__(self, "seed", validation.nonnegative_int(self.seed, "--seed"))
        levels = self.obs_noise
        if isinstance(levels, (str, int, float)):
            levels = (levels,)
        if not levels:
            raise ValueError("--obs-noise needs at least one level")
        for level in levels:
            if isinstance(level, (bool, list, tuple)) or (
                    isinstance(level, str) and level != TRAIN_NOISE and level != "paper"):
                raise ValueError(f"--obs-noise level {level!r}: a number >= 0, 'paper' or "
                                 f"'train'")
            if level != TRAIN_NOISE:
                try:
                    NoiseSpec(level)
                except ValueError:
                    raise ValueError(f"--obs-noise level {level!r} must be finite and >= 0, "
                                     f"'paper' or 'train'") from None
        if len({str(v) for v in levels}) != len(levels):
            raise ValueError(f"--obs-noise repeats a level: {list(levels)}")
        object.__setattr__(self, "obs_noise", tuple(levels))
        if self.env_kwargs is not None and not isinstance(self.env_kwargs, dict):
            raise ValueError(f"--env-kwargs must be a JSON object, got {self.env_kwargs!r}")
        if not isinstance(self.score_all_steps, bool):
            raise ValueError(f"--score-all-steps must be true or false, got "
                             f"{self.score_all_steps!r}")
        object.__setattr__(self, "imports", tuple(self.imports))
        extra = self.extra_env_kwargs
        if not isinstance(extra, Mapping) or not all(
                isinstance(k, str) and re.fullmatch(r"[A-Za-z0-9_.-]+", k) and
                isinstance(v, Mapping) for k, v in extra.items()):
            raise ValueError(f"--extra-env-kwargs must map names (letters, digits, _ . -) to "
                             f"JSON objects of gym.make arguments, got {extra!r}")
        object.__setattr__(self, "extra_env_kwargs", {k: dict(v) for k, v in extra.items()})

    def cells(self, run: Mapping[str, Any]) -> list[tuple[str, Any, dict[str, Any]]]:
        """``(label, noise level, gym.make kwargs)`` of every scored cell of a run (its
        config.json: the training noise of ``train``, its default env kwargs): each level
        under ``env_kwargs``, then each again under every ``extra_env_kwargs`` set."""
        base = run_env_kwargs(run) if self.env_kwargs is None else self.env_kwargs
        sets = [("", base), *((f" @{k}", v) for k, v in self.extra_env_kwargs.items())]
        return [(label + suffix, noise, dict(kwargs)) for suffix, kwargs in sets
                for label, noise in (resolve_eval_noise(v, run) for v in self.obs_noise)]

    #: table key -> field (a sweep's [eval] keys are agents.evaluate's flags)
    KEYS = {"episodes": "episodes", "obs_noise": "obs_noise", "seed": "seed",
            "env_kwargs": "env_kwargs", "score_all_steps": "score_all_steps",
            "import": "imports", "extra_env_kwargs": "extra_env_kwargs"}

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], where: str = "[eval]") -> EvalProtocol:
        """The protocol of a table of ``agents.evaluate`` options; ValueError naming a key."""
        unknown = sorted(set(table) - set(cls.KEYS))
        if unknown:
            raise ValueError(f"unknown key(s) {unknown} in {where}: python -m agents.evaluate "
                             f"has {', '.join('--' + k.replace('_', '-') for k in cls.KEYS)}")
        values = {cls.KEYS[k]: v for k, v in table.items()}
        if "obs_noise" in values and not isinstance(values["obs_noise"], list):
            raise ValueError(f"{where} obs_noise must be a non-empty list of noise levels, got "
                             f"{values['obs_noise']!r}")
        if "env_kwargs" in values:
            from agents.runs.options import json_table

            values["env_kwargs"] = json_table(values["env_kwargs"], f"{where} env_kwargs")
        if "imports" in values and isinstance(values["imports"], str):
            values["imports"] = [values["imports"]]
        try:
            return cls(**values)
        except (TypeError, ValueError) as exc:
            message = str(exc)
            for key in cls.KEYS:  # name the table's keys, not the flags
                message = message.replace("--" + key.replace("_", "-"), key)
            raise ValueError(f"{where} {message}") from None


@dataclass
class RunEvaluation:
    """:func:`evaluate_run`'s result: a row per noise level and the JSON agents.evaluate writes."""

    rows: list[tuple[str, EvalResult]]
    payload: dict[str, Any]
    title: str


def video_recorder(folder: str | Path, prefix: str) -> Callable[[gym.Env], gym.Env]:
    """An :func:`evaluate_policy` ``wrap`` that records every episode with Gymnasium's
    ``RecordVideo`` into ``folder`` (``PREFIX-episode-I.mp4``; the env must be made with
    ``render_mode="rgb_array"``; headless MuJoCo needs ``MUJOCO_GL=egl``)."""
    from gymnasium.wrappers import RecordVideo

    def wrap(env: gym.Env) -> gym.Env:
        with warnings.catch_warnings():  # one folder holds the videos of every noise level
            warnings.filterwarnings("ignore", message=".*Overwriting existing videos")
            return RecordVideo(env, str(folder), episode_trigger=lambda i: True,
                               name_prefix=prefix, disable_logger=True)

    return wrap


def check_video_folder(folder: str | Path) -> None:
    """ValueError unless videos can be written to ``folder`` (moviepy installed, a writable
    directory), before any episode."""
    import importlib.util

    from agents.runs.files import check_output_dir

    if importlib.util.find_spec("moviepy") is None:
        raise ValueError("--record-video needs moviepy: pip install \"smoothgym[video]\"")
    check_output_dir(folder, "--record-video")


def evaluate_run(run_dir: str | Path, protocol: EvalProtocol | None = None, *,
                 record_video: str | Path | None = None) -> RunEvaluation:
    """Score the trained run in ``run_dir`` under ``protocol`` (default: 10 episodes at the
    training noise); checks everything before the first episode.

    The title and the payload say which step the policy comes from (``step``,
    ``total_steps``, ``finished``: a run stopped at step 450 of 600 is "unfinished") and the
    run's ``config_hash``. ``record_video``: a folder for a video of every episode (rgb_array
    rendering, Gymnasium's ``RecordVideo``), ``<env>-noise-<level>-episode-<i>.mp4``; the
    scores are the same as without it (``payload["videos"]`` lists the files).
    """
    protocol = EvalProtocol() if protocol is None else protocol
    policy, run = load_policy(run_dir, protocol.imports)
    cells = protocol.cells(run)
    env_kwargs = run_env_kwargs(run) if protocol.env_kwargs is None else protocol.env_kwargs
    check_env_kwargs(run["env"], env_kwargs)
    for name, kwargs in protocol.extra_env_kwargs.items():
        check_env_kwargs(run["env"], kwargs, f"--extra-env-kwargs {name}")
    slug = run["env"].split("/")[-1]
    if record_video is not None:
        check_video_folder(record_video)
        check_env_kwargs(run["env"], {**env_kwargs, "render_mode": "rgb_array"},
                         "--record-video (render_mode='rgb_array')")
    rows = []
    for label, level, kwargs in cells:
        name = re.sub(r"[^A-Za-z0-9.]+", "-", f"{slug}-noise-{label}").strip("-")
        wrap = None if record_video is None else video_recorder(record_video, name)
        make_kwargs = kwargs if record_video is None else {**kwargs, "render_mode": "rgb_array"}
        rows.append((label, evaluate_policy(
            policy, run["env"], episodes=protocol.episodes, obs_noise=level,
            seed=protocol.seed, make_kwargs=make_kwargs, methods=policy.methods,
            score_all_steps=protocol.score_all_steps, wrap=wrap)))
    scoring = describe_scoring(run["env"], protocol.score_all_steps)
    source: PolicySource | None = getattr(policy, "source", None)
    methods = ", ".join(m["name"] for m in run.get("methods", [])) or "none"
    network = run_network(run)
    actor = run["actor"] if network == run["actor"] else f"{run['actor']} (network {network})"
    title = (f"{run['env']}  actor={actor}  methods={methods}  {protocol.episodes} "
             f"episodes  seeds {protocol.seed}..{protocol.seed + protocol.episodes - 1}"
             + (f"  env kwargs {json.dumps(env_kwargs)}" if env_kwargs else "")
             + "".join(f"  @{k}: env kwargs {json.dumps(v)}"
                       for k, v in protocol.extra_env_kwargs.items())
             + f"\n{source.describe() + '; ' if source else ''}{scoring}")
    payload = {"run_dir": str(run_dir), "env": run["env"], "actor": run["actor"],
               "network": network, "methods": run.get("methods", []), "episodes": protocol.episodes,
               "seed": protocol.seed, "env_kwargs": env_kwargs or {},
               "extra_env_kwargs": protocol.extra_env_kwargs, "scoring": scoring,
               "score_all_steps": protocol.score_all_steps,
               **(source.to_dict() if source else {}),
               "results": {label: r.to_dict() for label, r in rows}}
    if record_video is not None:
        payload["videos"] = sorted(str(p) for p in Path(record_video).glob(f"{slug}-*.mp4"))
    return RunEvaluation(rows, payload, title)


def constant_action_note(results: Sequence[EvalResult]) -> str | None:
    """A warning when every episode's actions were one constant action (fluctuation 0 in
    every episode, e.g. a policy saturated at an action bound), else None."""
    flucts = [f for r in results for f in r.fluctuations]
    if not flucts or any(f != 0.0 for f in flucts):
        return None
    return ("note: every evaluation episode sent one constant action (fluctuation 0): the "
            "policy saturates (at an action bound): train longer")


def format_table(rows: Sequence[tuple[str, EvalResult]], title: str = "") -> str:
    """The paper's table format: ``mean ± std`` of return and fluctuation per row."""
    lines = [title] if title else []
    lines.append(f"{'obs noise':>12}  {'return':>22}  {'fluctuation':>20}")
    for label, r in rows:
        ret = f"{_fmt(r.return_mean)} ± {_fmt(r.return_std)}"
        flu = f"{_fmt(r.fluctuation_mean)} ± {_fmt(r.fluctuation_std)}"
        lines.append(f"{label:>12}  {ret:>22}  {flu:>20}")
    return "\n".join(lines)


def _fmt(x: float) -> str:
    if x == 0 or not math.isfinite(x):
        return f"{x:.3g}"
    return f"{x:.4g}" if abs(x) >= 1e-3 else f"{x:.2e}"
