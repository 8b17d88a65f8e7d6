"""The configuration of a training run: :class:`RunConfig`, and :func:`resolve_options`, which
resolves one from the options a user gives (the command line, a sweep point, a config file;
:func:`agents.runs.options.make_run_config` from a table of the options' names).

Resolution order: the defaults of :class:`RunConfig` and of the algorithm's config (TD3: the
paper's table 13, INFADP: table 9, SPIL: table 10) < the env's table in the algorithm's
hyperparameter file (``agents/hyperparams/<algo>.toml``, :mod:`agents.runs.hyperparams`: the
actor's options on the env and the algorithm's values that differ there; ``paper_defaults``
drops the latter) < the options given. ``config.json`` is :meth:`RunConfig.to_dict`; a run read back
with :meth:`RunConfig.from_dict` equals the one written.

    >>> from agents.runs import make_run_config
    >>> run = make_run_config({"env": "SmoothGym/DoubleIntegrator-v0", "actor": "lipsnet-l",
    ...                        "total_steps": 2000, "method": ["caps:sigma=0.05"]})
    >>> run.algo, run.algo_config.batch_size, run.actor_options["penalty"]
    ('td3', 100, 0.1)
    >>> [m.name for m in run.methods], run.methods[0].record()["options"]["sigma"]
    (['caps'], 0.05)
    >>> RunConfig.from_dict(run.to_dict()) == run
    True
"""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.algorithms import ALGORITHMS, config_fields
from agents.methods.registry import MethodSpec, check_algorithm, parse_methods, trained_network
from agents.networks.actors import actor_spec, resolve_actor_options
from agents.utils import jsonable
from smoothgym import validation
from smoothgym.noise import NoiseSpec

if TYPE_CHECKING:
    from agents.runs.hyperparams import EnvHyperparams

__all__ = ["BEST_CRITERIA", "DEFAULT_EVAL_SEED", "RESUME_MUTABLE", "RunConfig", "config_hash",
           "resolve_options", "versions"]

#: The largest run seed: NumPy's legacy RandomState, which some envs seed, takes 32 bits.
MAX_SEED = 2**32 - 1
#: Evaluation episodes start from reset(seed=DEFAULT_EVAL_SEED + i), away from training seeds.
DEFAULT_EVAL_SEED = 1_000_000

#: ``best_criterion`` -> a score to maximise from an evaluation's mean return and fluctuation.
BEST_CRITERIA = {
    "return": lambda ret, fluct: ret,
    "fluctuation": lambda ret, fluct: -fluct,
    "return-per-fluctuation": lambda ret, fluct: ret / (1.0 + fluct) if ret >= 0
    else ret * (1.0 + fluct),
}


def _cli(help: str, **kwargs: Any) -> dict[str, Any]:
    """Field metadata: the field is a run option (:mod:`agents.runs.options`)."""
    return {"cli": {"help": help, **kwargs}}


def _default_algo_config() -> Any:
    from agents.algorithms.td3 import TD3Config

    return TD3Config()


@dataclass
class RunConfig:
    """Everything that defines a training run, as ``config.json`` records it.

    The fields with ``cli`` metadata are run options (flags of ``python -m agents.train``,
    keys of a sweep's ``[train]``: ``total_steps`` is ``--total-steps``). ``algo_config`` is
    the algorithm's own config dataclass (:data:`agents.algorithms.ALGORITHMS`; config.json
    stores it under the algorithm's name, ``"td3"``, ``"infadp"`` or ``"spil"``).
    ``actor_options`` are the resolved actor options, ``methods`` the smoothing methods,
    ``network`` the actor network trained (derived: ``actor``, or the network a method builds
    in its place, e.g. ``lipsnet++``; :func:`agents.methods.trained_network`).
    """

    env: str = field(default="", metadata=_cli(
        "Gymnasium env id with a Box action space (required for a new run), e.g. "
        "SmoothGym/DoubleIntegrator-v0"))
    env_kwargs: dict[str, Any] = field(default_factory=dict, metadata=_cli(
        "keyword arguments of the training env's gym.make, a JSON object, e.g. "
        "'{\"max_episode_steps\": 50}' (shorter training episodes: more starts) or "
        "'{\"init_low\": -0.5, \"init_high\": 0.5}'", kind="json"))
    eval_env_kwargs: dict[str, Any] | None = field(default=None, metadata=_cli(
        "gym.make keyword arguments of the evaluation envs (periodic, final, and "
        "agents.evaluate's default for this run), a JSON object; '{}' = the env's own "
        "(default: those of --env-kwargs)", kind="json"))
    algo: str = field(default="td3", metadata=_cli(
        "training algorithm", choices=tuple(ALGORITHMS)))
    actor: str = field(default="mlp", metadata=_cli(
        "actor network: lipsnet-g, lipsnet-g-env, lipsnet-l, lipsnet-l-env, mlp, mlp-sn"))
    actor_options: dict[str, Any] = field(default_factory=dict)
    methods: tuple[MethodSpec, ...] = ()
    network: str = ""
    preset: str | None = None
    seed: int = field(default=0, metadata=_cli("seed of everything random (0 to 2**32 - 1)"))
    obs_noise: float | list[float] | str = field(default=0.0, metadata=_cli(
        "training observation noise U(-S, S): one number, one per dimension, or 'paper' "
        "(the env's paper noise level)", kind="noise"))
    total_steps: int = field(default=100_000, metadata=_cli("env steps to train for (>= 1)"))
    checkpoint_every: int = field(default=10_000, metadata=_cli(
        "env steps between checkpoints (>= 1)"))
    eval_episodes: int = field(default=10, metadata=_cli(
        "episodes of each deterministic evaluation (the final one and those of "
        "--eval-every); 0 = no final evaluation"))
    eval_seed: int = field(default=DEFAULT_EVAL_SEED, metadata=_cli(
        "evaluation episode i starts from reset(seed=EVAL_SEED + i) (>= 0)"))
    log_every: int = field(default=1000, metadata=_cli(
        "env steps between TensorBoard training scalars (>= 1)"))
    eval_every: int = field(default=0, metadata=_cli(
        "env steps between periodic deterministic evaluations (eval/return, eval/fluctuation "
        "in TensorBoard and eval.csv, best actor in OUT/best/); 0 = none"))
    eval_obs_noise: float | list[float] | str | None = field(default=None, metadata=_cli(
        "observation noise of the periodic evaluations: a number, one per dimension, or "
        "'paper' (default: the training noise)", kind="noise"))
    best_criterion: str = field(default="return", metadata=_cli(
        "which periodic evaluation keeps its actor in OUT/best/: highest mean return, lowest "
        "mean fluctuation, or the highest return / (1 + fluctuation)",
        choices=tuple(BEST_CRITERIA)))
    best_after: float = field(default=0.0, metadata=_cli(
        "fraction of --total-steps before which no periodic evaluation enters OUT/best/ (the "
        "original code kept the best after a fifth of its iterations: 0.2)"))
    score_all_steps: bool = field(default=False, metadata=_cli(
        "score the fluctuation over every step, not the setup's window (the paper scored "
        "the first 500 steps of cartpole and reacher)"))
    device: str = field(default="cpu", metadata=_cli(
        "where the networks train: cpu (tested; fastest for small networks), cuda, or auto "
        "(cuda when available)", choices=("auto", "cpu", "cuda")))
    algo_config: Any = field(default_factory=_default_algo_config)
    training_path: str | None = None
    versions: dict[str, Any] = field(default_factory=dict)
    #: each --resume that raised total_steps: the step, the old and new totals, and what it
    #: changed against training the new total in one go (empty when exact)
    extensions: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.methods = parse_methods(self.methods)
        self.validate()

    def validate(self) -> None:
        """ValueError naming the flag of the first bad value."""
        for key, check in (("seed", validation.nonnegative_int),
                           ("total_steps", validation.positive_int),
                           ("checkpoint_every", validation.positive_int),
                           ("eval_episodes", validation.nonnegative_int),
                           ("eval_seed", validation.nonnegative_int),
                           ("log_every", validation.positive_int),
                           ("eval_every", validation.nonnegative_int)):
            setattr(self, key, check(getattr(self, key), "--" + key.replace("_", "-")))
        for key in ("seed", "eval_seed"):
            if getattr(self, key) > MAX_SEED:
                raise ValueError(f"--{key.replace('_', '-')} must be at most 2**32 - 1 (the "
                                 f"largest seed every env's random generator takes), got "
                                 f"{getattr(self, key)}")
        if self.algo not in ALGORITHMS:
            raise ValueError(f"--algo must be one of {', '.join(ALGORITHMS)}, got {self.algo!r}")
        self.network = trained_network(self.actor, self.methods)
        config_cls = ALGORITHMS[self.algo].classes()[1]
        if not isinstance(self.algo_config, config_cls):
            raise ValueError(f"algo_config of --algo {self.algo} must be a "
                             f"{config_cls.__name__}, got {type(self.algo_config).__name__}")
        check_algorithm(self.methods, self.algo)  # e.g. no smoothing method on INFADP
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"--device must be auto, cpu or cuda, got {self.device!r}")
        self.obs_noise = NoiseSpec(self.obs_noise, "--obs-noise").value
        if self.eval_obs_noise is not None:
            self.eval_obs_noise = NoiseSpec(self.eval_obs_noise, "--eval-obs-noise").value
        if self.eval_every > 0 and self.eval_episodes < 1:
            raise ValueError("--eval-every needs --eval-episodes >= 1")
        for key in ("env_kwargs", "eval_env_kwargs"):
            value = getattr(self, key)
            if not (isinstance(value, dict) and all(isinstance(k, str) for k in value)) \
                    and not (value is None and key == "eval_env_kwargs"):
                raise ValueError(f"--{key.replace('_', '-')} must be a JSON object of gym.make "
                                 f"keyword arguments, got {value!r}")
        self.best_after = validation.real_in_closed_interval(self.best_after, "--best-after",
                                                             0.0, 1.0)
        if self.best_criterion not in BEST_CRITERIA:
            raise ValueError(f"--best-criterion must be one of {', '.join(BEST_CRITERIA)}, "
                             f"got {self.best_criterion!r}")

    @property
    def evaluation_env_kwargs(self) -> dict[str, Any]:
        """The gym.make keyword arguments of the run's evaluations: ``eval_env_kwargs`` when
        set, else the training ``env_kwargs`` (a run trained on a changed env is scored on it
        unless it says otherwise)."""
        return dict(self.env_kwargs if self.eval_env_kwargs is None else self.eval_env_kwargs)

    def to_dict(self) -> dict[str, Any]:
        """config.json: every field, the algorithm's config under the algorithm's name."""
        d: dict[str, Any] = {}
        for f in fields(self):
            if f.name == "algo_config":
                d[self.algo] = self.algo_config.to_dict()
            elif f.name == "methods":
                d["methods"] = [m.record() for m in self.methods]
            else:
                d[f.name] = getattr(self, f.name)
        return jsonable(d)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunConfig:
        """From a :meth:`to_dict` (config.json); ValueError naming unknown keys.

        A config.json written before each algorithm had its own key holds the algorithm's
        config under ``"td3"`` whatever the algorithm: it reads back the same.
        """
        d = dict(d)
        algo = d.get("algo", "td3")
        if algo not in ALGORITHMS:
            raise ValueError(f"algo must be one of {', '.join(ALGORITHMS)}, got {algo!r}")
        names = {f.name for f in fields(cls)} - {"algo_config"}
        tables = [a for a in ALGORITHMS if a in d]
        unknown = sorted(set(d) - names - set(tables))
        if unknown or (tables and tables != [algo] and tables != ["td3"]):
            raise ValueError(f"unknown run configuration key(s) {unknown or tables}; valid: "
                             f"{sorted(names | {algo})}")
        config_cls = ALGORITHMS[algo].classes()[1]
        table = d.pop(algo, None) if algo in d else d.pop("td3", None)
        return cls(**d, algo_config=config_cls.from_dict(table or {}))


#: Options that may differ on resume: they do not change what is computed, except that raising
#: ``total_steps`` (extending a run) can, when a cut last iteration or a linear learning-rate
#: schedule is involved; config.json's ``extensions`` records exactly what it changed.
RESUME_MUTABLE = frozenset({"total_steps", "checkpoint_every", "eval_episodes", "eval_seed",
                            "log_every", "score_all_steps", "eval_every", "eval_obs_noise",
                            "eval_env_kwargs", "best_criterion", "best_after"})
#: Fields that are not the run's identity (recorded for information).
INFORMATIONAL = frozenset({"versions", "training_path", "network", "extensions"})


def identity(run: RunConfig) -> dict[str, Any]:
    """What makes two runs the same computation: config.json without the resumable and
    informational fields (a checkpoint continues a run only if these agree)."""
    skip = RESUME_MUTABLE | INFORMATIONAL
    return {k: v for k, v in run.to_dict().items() if k not in skip}


def recorded_identity(run: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`identity` of a recorded run (config.json, a policy's ``run``), normalised through
    :class:`RunConfig` so that files written before a field existed compare equal; the raw
    record without the resumable fields when it does not read back."""
    try:
        return identity(RunConfig.from_dict(run))
    except (ValueError, TypeError, KeyError):
        skip = RESUME_MUTABLE | INFORMATIONAL
        return {k: v for k, v in jsonable(dict(run)).items() if k not in skip}


def config_hash(run: RunConfig | Mapping[str, Any]) -> str:
    """16 hex digits of the SHA-256 of a run's :func:`identity` (canonical JSON).

    Policy files, evaluations and sweep results carry it, so that a file that belongs to
    another run (a swapped ``policy.pt``, a copied evaluation) is recognised and refused. An
    extended run (``total_steps`` raised) keeps its hash.
    """
    ident = identity(run) if isinstance(run, RunConfig) else recorded_identity(run)
    text = json.dumps(ident, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# -- resolution -------------------------------------------------------------------------------

#: Algorithm-config fields whose flag is not the field's name: field -> the flag's key.
ALGO_KEYS = {"critic_hidden_sizes": "critic_hidden"}


def _flag(field_name: str) -> str:
    """The flag of an algorithm-config field (``critic_hidden_sizes``: ``--critic-hidden``)."""
    return "--" + ALGO_KEYS.get(field_name, field_name).replace("_", "-")


#: The actor options that have their own flag: dest -> flag.
ACTOR_FLAGS = {"hidden_sizes": "--actor-hidden", "k_hidden_sizes": "--k-hidden",
               "k_init": "--k-init", "penalty": "--penalty", "eps": "--lipsnet-eps",
               "norm": "--norm", "layer_norms": "--layer-norms", "init": "--actor-init",
               "k_init_softplus": "--k-init-softplus"}
#: Options that are not part of the run's configuration (how to run it).
PROCESS_KEYS = frozenset({"out", "resume", "overwrite", "threads", "progress", "tensorboard",
                          "track"})


def _option_value(key: str, value: Any) -> Any:
    """An actor option as config.json stores it (lists; one ``layer_norms`` value = a number)."""
    if key == "layer_norms" and isinstance(value, (list, tuple)) and len(value) == 1:
        return float(value[0])
    return list(value) if isinstance(value, (list, tuple)) else value


def actor_overrides(given: Mapping[str, Any]) -> dict[str, Any]:
    """The actor options the user gave: a config file's table, the flags, ``actor_option``."""
    return {**dict(given.get("actor_options") or {}),
            **{k: _option_value(k, given[k]) for k in ACTOR_FLAGS if k in given},
            **dict(given.get("actor_option") or {})}


def resolve_options(given: Mapping[str, Any],
                    hyperparams: EnvHyperparams | None = None) -> RunConfig:
    """The full configuration of a new run from canonical options (dest -> value, as
    :func:`agents.runs.options.options_from_mapping` and the command line give them);
    ValueError naming the first bad option, before anything is built.

    ``hyperparams`` is the env's table (:mod:`agents.runs.hyperparams`): its options for the
    run's actor come under the given ones, and config.json's ``preset`` names it. Its other
    options are merged into ``given`` by :func:`agents.runs.options.resolve_run`, which is
    what the command line, the sweeps and :func:`~agents.runs.options.make_run_config` call.
    """
    if not given.get("env"):
        raise ValueError("--env is required for a new run (or --resume OUT to continue one)")
    actor = given.get("actor", "mlp")
    actor_spec(actor)  # unknown actor -> ValueError listing the valid names
    algo = given.get("algo", "td3")
    if algo not in ALGORITHMS:
        raise ValueError(f"--algo must be one of {', '.join(ALGORITHMS)}, got {algo!r}")
    config_cls = ALGORITHMS[algo].classes()[1]
    own = {f.name for f in fields(config_cls)}
    shared = config_fields()
    foreign = sorted(k for k in shared if k in given and k not in own)
    if foreign:
        raise ValueError(f"{_flag(foreign[0])} does not apply to --algo {algo} (it is a "
                         f"flag of {', '.join(shared[foreign[0]])})")
    algo_config = config_cls(**{k: given[k] for k in own if k in given})
    allowed = set(actor_spec(actor).defaults)
    preset = {} if hyperparams is None else dict(hyperparams.actors.get(actor, {}))
    where = "" if hyperparams is None else f" ({hyperparams.file} [{hyperparams.env}])"
    for key in preset:
        if key not in allowed:
            raise ValueError(f"actor option {key}{where} does not apply to actor {actor!r} "
                             f"(its options: {', '.join(sorted(allowed)) or 'none'})")
    overrides = actor_overrides(given)
    for key in overrides:
        if key not in allowed:
            flag = ACTOR_FLAGS.get(key, f"--actor-option {key}")
            raise ValueError(f"{flag} does not apply to actor {actor!r} "
                             f"(its options: {', '.join(sorted(allowed)) or 'none'})")
    preset = {k: _option_value(k, v) for k, v in preset.items()}
    options = resolve_actor_options(actor, {**preset, **overrides})
    run_keys = {f.name for f in fields(RunConfig) if "cli" in f.metadata}
    values = {k: given[k] for k in run_keys if k in given and given[k] is not None
              or k == "eval_obs_noise" and k in given}
    return RunConfig(**values, actor_options=jsonable(options),
                     methods=parse_methods(given.get("method")),
                     preset=None if hyperparams is None else hyperparams.describe(),
                     algo_config=algo_config, versions=versions())


def check_resume_options(given: Mapping[str, Any], run: RunConfig) -> None:
    """Options given when resuming must agree with the saved run (except RESUME_MUTABLE)."""
    saved_algo, saved_opts = run.algo_config.to_dict(), run.actor_options
    shared = config_fields()
    for key, value in given.items():
        if key in RESUME_MUTABLE or key in PROCESS_KEYS:
            continue
        if key in shared:
            if key not in saved_algo:
                raise ValueError(f"--resume: {_flag(key)} does not apply to the run's "
                                 f"--algo {run.algo}")
            saved, value = saved_algo[key], jsonable(_option_value(key, value))
        elif key in ACTOR_FLAGS:
            saved, value = saved_opts.get(key), _option_value(key, value)
        elif key == "actor_option":
            for k, v in value.items():
                if saved_opts.get(k) != jsonable(v):
                    raise ValueError(f"--resume: actor option {k}={v!r} differs from the "
                                     f"run's {saved_opts.get(k)!r}")
            continue
        elif key == "obs_noise":
            saved, value = run.obs_noise, NoiseSpec(value, "--obs-noise").value
        elif key == "method":
            saved, value = run.methods, parse_methods(value)
        elif key in ("paper_defaults", "config_file", "hyperparams"):
            flag = {"config_file": "--config", "paper_defaults": "--paper-defaults",
                    "hyperparams": "--hyperparams"}[key]
            raise ValueError(f"--resume continues a run with its own configuration; do not "
                             f"give {flag}")
        else:
            saved = getattr(run, key, None)
        if saved != value:
            raise ValueError(f"--resume: --{key.replace('_', '-')} {value!r} differs from the "
                             f"run's {saved!r}; a resumed run keeps its configuration")


def versions() -> dict[str, Any]:
    """Library versions and the git commit of this checkout (None outside a git checkout)."""
    import gymnasium
    import torch

    import smoothgym

    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], check=True,
                                capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"python": platform.python_version(), "torch": str(torch.__version__),
            "numpy": np.__version__, "gymnasium": gymnasium.__version__,
            "smoothgym": getattr(smoothgym, "__version__", None), "git_commit": commit}
