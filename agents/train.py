"""Command-line training: ``python -m agents.train`` (console script ``smoothgym-train``).

    python -m agents.train --env SmoothGym/DoubleIntegrator-v0 --actor lipsnet-l \\
        --total-steps 30000 --random-steps 5000 --out runs/di-lipsnet

writes to ``OUT``: ``config.json`` (the resolved :class:`RunConfig`), ``progress.csv`` (one row
per finished episode), ``tb/`` (TensorBoard), ``checkpoint.pt`` + ``policy.pt`` (periodic and
final, atomic), ``evaluation.json`` (the final deterministic evaluation), and prints return and
fluctuation side by side at the end. ``--resume OUT`` continues a run exactly where its last
checkpoint left it (from step 0 when it was stopped before its first checkpoint); SIGINT /
SIGTERM finish the current iteration, checkpoint and exit.

Option resolution: the defaults of :class:`RunConfig` and :class:`agents.td3.TD3Config` (paper
table 13) < the env's paper preset for the actor (``agents.presets``) < ``--config FILE`` <
flags given on the command line. Every flag, its type and its help come from the fields of
those two dataclasses (see :func:`build_parser`), except the few that say what to do with the
run (``--out``, ``--resume``, ``--overwrite``, ``--config``, ``--threads``, ...).

Every argument and output path is checked before any work starts: a bad one exits with status
2 and one line naming it.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import math
import platform
import re
import shutil
import signal
import subprocess
import sys
import time
import warnings
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

import agents.methods  # noqa: F401  (registers the built-in smoothing methods)
from agents.actors import actor_names, actor_spec, resolve_actor_options
from agents.checkpoint import (
    CHECKPOINT_NAME,
    CONFIG_NAME,
    FORMAT_VERSION,
    POLICY_FORMAT,
    POLICY_NAME,
    PREVIOUS_CHECKPOINT_NAME,
    atomic_json_save,
    atomic_torch_save,
    jsonable,
    load_checkpoint,
    read_json,
    save_checkpoint,
)
from agents.envs import check_noise, describe_scoring, make_env
from agents.evaluate import (
    DEFAULT_EVAL_SEED,
    EvalResult,
    check_env_kwargs,
    check_output_dir,
    evaluate_policy,
    format_table,
    noise_label,
    parse_env_kwargs,
    parse_noise,
    run_env_kwargs,
    write_json_safely,
)
from agents.logger import CSV_COLUMNS, EVAL_CSV_NAME, PROGRESS_NAME, TB_DIR, RunLogger
from agents.methods import make_methods, method_class, method_names
from agents.model_based import ROLLOUT_OBS
from agents.presets import preset_options, preset_source, preset_td3_options, preset_td3_source
from agents.td3 import TD3Config, method_records

EVAL_NAME = "evaluation.json"
BEST_DIR = "best"  # the best periodic evaluation's actor: OUT/best/policy.pt
RUN_FILES = (CONFIG_NAME, CHECKPOINT_NAME, PREVIOUS_CHECKPOINT_NAME, POLICY_NAME, PROGRESS_NAME,
             EVAL_CSV_NAME, TB_DIR, EVAL_NAME, BEST_DIR)

__all__ = ["ALGORITHMS", "CSV_COLUMNS", "RunConfig", "build_parser", "main"]


# -- algorithms -----------------------------------------------------------------------------


def _has_checkpoint(run_dir: Path) -> bool:
    """Whether the run saved a checkpoint (the current one or the previous good one)."""
    return any((run_dir / n).exists() for n in (CHECKPOINT_NAME, PREVIOUS_CHECKPOINT_NAME))


class Algorithm(NamedTuple):
    """Where an algorithm's agent and config classes live (imported when used)."""

    module: str
    agent: str
    config: str

    def classes(self) -> tuple[type, type]:
        mod = importlib.import_module(self.module)
        return getattr(mod, self.agent), getattr(mod, self.config)


#: ``--algo`` name -> its agent and config classes. An agent takes ``(env, actor,
#: actor_options, config, seed, methods=..., device=...)`` and has ``learn``, ``iteration``,
#: ``policy``, ``predict``, ``state_dict`` / ``load_state_dict``, ``global_step`` and what is
#: logged: ``last_losses``, ``lipschitz_stats()``, ``training_scalars()`` (e.g. SPIL's p_hat
#: and multiplier); its config is a dataclass with ``to_dict`` / ``from_dict``. Adding one is
#: one entry here.
ALGORITHMS: dict[str, Algorithm] = {
    "td3": Algorithm("agents.td3", "TD3", "TD3Config"),
    "infadp": Algorithm("agents.infadp", "INFADP", "INFADPConfig"),
    "spil": Algorithm("agents.spil", "SPIL", "SPILConfig"),
}


# -- the run configuration ------------------------------------------------------------------


def _cli(help: str, **kwargs: Any) -> dict[str, Any]:
    """Field metadata: the field is the flag ``--<name-with-dashes>`` with these argparse args."""
    return {"cli": {"help": help, **kwargs}}


def _noise_arg(values: list[float | str]) -> float | list[float] | str:
    if len(values) == 1:
        return values[0]
    if any(isinstance(v, str) for v in values):
        raise ValueError("--obs-noise 'paper' cannot be combined with numbers")
    return [float(v) for v in values]


#: --best-criterion -> a score to maximise from an evaluation's mean return and fluctuation.
BEST_CRITERIA = {
    "return": lambda ret, fluct: ret,
    "fluctuation": lambda ret, fluct: -fluct,
    "return-per-fluctuation": lambda ret, fluct: ret / (1.0 + fluct) if ret >= 0
    else ret * (1.0 + fluct),
}


@dataclass
class RunConfig:
    """Everything that defines a training run, as ``config.json`` records it.

    The fields with ``cli`` metadata are the command line's flags (``--total-steps`` for
    ``total_steps``...); ``td3`` nests the algorithm's hyperparameters (one flag per field of
    :class:`~agents.td3.TD3Config`; for another ``algo``, that algorithm's config dataclass
    from :data:`ALGORITHMS`, under the same key so that every config.json reads back the same
    way). ``actor_options`` and ``methods`` are the resolved actor
    options and smoothing methods (``[{"name": ..., "options": {...}}]``).
    """

    env: str = field(default="", metadata=_cli(
        "Gymnasium env id with a Box action space (required for a new run), e.g. "
        "SmoothGym/DoubleIntegrator-v0"))
    env_kwargs: dict[str, Any] = field(default_factory=dict, metadata=_cli(
        "keyword arguments of the training env's gym.make, a JSON object, e.g. "
        "'{\"max_episode_steps\": 50}' (shorter training episodes: more starts) or "
        "'{\"init_low\": -0.5, \"init_high\": 0.5}'", type=parse_env_kwargs,
        metavar="JSON"))
    eval_env_kwargs: dict[str, Any] | None = field(default=None, metadata=_cli(
        "gym.make keyword arguments of the evaluation envs (periodic, final, and "
        "agents.evaluate's default for this run), a JSON object; '{}' = the env's own "
        "(default: those of --env-kwargs)", type=parse_env_kwargs, metavar="JSON"))
    algo: str = field(default="td3", metadata=_cli(
        "training algorithm", choices=tuple(ALGORITHMS)))
    actor: str = field(default="mlp", metadata=_cli(
        f"actor network: {', '.join(actor_names())}"))
    actor_options: dict[str, Any] = field(default_factory=dict)
    methods: list[dict[str, Any]] = field(default_factory=list)
    preset: str | None = None
    seed: int = field(default=0, metadata=_cli("seed of everything random (>= 0)"))
    obs_noise: float | list[float] | str = field(default=0.0, metadata=_cli(
        "training observation noise U(-S, S): one number, one per dimension, or 'paper' "
        "(the env's paper noise level)", type=parse_noise, nargs="+", metavar="S"))
    total_steps: int = field(default=100_000, metadata=_cli("env steps to train for"))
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
        "'paper' (default: the training noise)", type=parse_noise, nargs="+", metavar="S"))
    best_criterion: str = field(default="return", metadata=_cli(
        "which periodic evaluation keeps its actor in OUT/best/: highest mean return, lowest "
        "mean fluctuation, or the highest return / (1 + fluctuation)",
        choices=("return", "fluctuation", "return-per-fluctuation")))
    score_all_steps: bool = field(default=False, metadata=_cli(
        "score the fluctuation over every step, not the setup's window (the paper scored "
        "the first 500 steps of cartpole and reacher)", action="store_true"))
    device: str = field(default="cpu", metadata=_cli(
        "where the networks train: cpu (tested; fastest for small networks), cuda, or auto "
        "(cuda when available)", choices=("auto", "cpu", "cuda")))
    td3: Any = field(default_factory=TD3Config)
    training_path: str | None = None
    versions: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ValueError naming the flag of the first bad value."""
        for key, low in (("seed", 0), ("total_steps", 0), ("checkpoint_every", 1),
                         ("eval_episodes", 0), ("eval_seed", 0), ("log_every", 1)):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"--{key.replace('_', '-')} must be an integer, got {value!r}")
            if value < low:
                raise ValueError(f"--{key.replace('_', '-')} must be >= {low}, got {value}")
        if self.algo not in ALGORITHMS:
            raise ValueError(f"--algo must be one of {', '.join(ALGORITHMS)}, got {self.algo!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"--device must be auto, cpu or cuda, got {self.device!r}")
        self.obs_noise = check_noise(self.obs_noise)
        if self.eval_obs_noise is not None:
            self.eval_obs_noise = check_noise(self.eval_obs_noise)
        if not isinstance(self.eval_every, int) or self.eval_every < 0:
            raise ValueError(f"--eval-every must be >= 0, got {self.eval_every!r}")
        if self.eval_every > 0 and self.eval_episodes < 1:
            raise ValueError("--eval-every needs --eval-episodes >= 1")
        for key in ("env_kwargs", "eval_env_kwargs"):
            value = getattr(self, key)
            if not (isinstance(value, dict) and all(isinstance(k, str) for k in value)) \
                    and not (value is None and key == "eval_env_kwargs"):
                raise ValueError(f"--{key.replace('_', '-')} must be a JSON object of gym.make "
                                 f"keyword arguments, got {value!r}")
        if self.best_criterion not in BEST_CRITERIA:
            raise ValueError(f"--best-criterion must be one of {', '.join(BEST_CRITERIA)}, "
                             f"got {self.best_criterion!r}")

    @property
    def evaluation_env_kwargs(self) -> dict[str, Any]:
        """The gym.make keyword arguments the run is evaluated with (see :func:`run_env_kwargs`)."""
        return run_env_kwargs(vars(self))

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["td3"] = self.td3.to_dict()
        return jsonable(d)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunConfig:
        """From a ``to_dict`` (config.json); ValueError naming unknown keys."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown run configuration key(s) {unknown}; valid: "
                             f"{sorted(names)}")
        d = dict(d)
        algo = d.get("algo", "td3")
        if algo not in ALGORITHMS:
            raise ValueError(f"algo must be one of {', '.join(ALGORITHMS)}, got {algo!r}")
        _, config_cls = ALGORITHMS[algo].classes()
        d["td3"] = config_cls.from_dict(d.get("td3", {}))
        return cls(**d)


#: Flags that may differ on --resume (they do not change what is computed).
RESUME_MUTABLE = {"total_steps", "checkpoint_every", "eval_episodes", "eval_seed", "log_every",
                  "score_all_steps", "eval_every", "eval_obs_noise", "eval_env_kwargs",
                  "best_criterion"}
#: Fields that are not the run's identity (recorded for information).
_INFORMATIONAL = {"versions", "training_path"}

#: TD3Config fields that are flags (same names with dashes).
TD3_FIELDS = tuple(f.name for f in fields(TD3Config))


def _algo_fields() -> dict[str, dict[str, Any]]:
    """Field name -> {algo: its default} over every algorithm's config, in first-seen order."""
    out: dict[str, dict[str, Any]] = {}
    for algo, spec in ALGORITHMS.items():
        _, config_cls = spec.classes()
        defaults = config_cls()
        for f in fields(config_cls):
            out.setdefault(f.name, {})[algo] = getattr(defaults, f.name)
    return out


#: Every algorithm config field (the union: a name shared by several configs is one flag) ->
#: its default per algorithm that has it.
ALGO_FIELDS: dict[str, dict[str, Any]] = _algo_fields()

#: Actor option flags (dest = the option name the actor factory takes).
ACTOR_FLAGS = {"hidden_sizes": "--actor-hidden", "k_hidden_sizes": "--k-hidden",
               "k_init": "--k-init", "penalty": "--penalty", "eps": "--lipsnet-eps",
               "norm": "--norm", "layer_norms": "--layer-norms"}


# -- command line ---------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The flags: one per :class:`RunConfig` / :class:`TD3Config` field, plus run handling."""
    S = argparse.SUPPRESS  # absent flags stay absent: we know exactly what the user gave
    p = argparse.ArgumentParser(
        prog="python -m agents.train", argument_default=S,
        description="Train TD3 (or the model-based INFADP / SPIL, --algo) with a smooth actor "
                    "and report return and action fluctuation.")
    run = p.add_argument_group("run")
    defaults = {f.name: f.default for f in fields(RunConfig)}
    for f in fields(RunConfig):
        if "cli" not in f.metadata:
            continue
        kwargs = dict(f.metadata["cli"])
        if kwargs.get("action") != "store_true":
            kwargs.setdefault("type", type(f.default))
        if defaults[f.name] not in ("", None, dataclasses.MISSING):
            kwargs["help"] += f" (default: {defaults[f.name]})"
        run.add_argument("--" + f.name.replace("_", "-"), dest=f.name, **kwargs)
    run.add_argument("--method", nargs="+", action="extend", dest="method", metavar="SPEC",
                     help="smoothing method(s) NAME or NAME:key=value,... (see --list-methods);"
                          " several combine, their loss terms add up")
    run.add_argument("--list-methods", action="store_true", dest="list_methods",
                     help="list the smoothing methods, their papers and options, and exit")
    run.add_argument("--out", type=Path, help="run directory (default: runs/<env>__<actor>"
                                              "__s<seed>__<time>); must not hold a run already")
    run.add_argument("--overwrite", action="store_true", dest="overwrite",
                     help="replace the run files already in --out (a stopped or unwanted run)")
    run.add_argument("--resume", type=Path, metavar="OUT",
                     help="continue the run in OUT from its last checkpoint (from step 0 if it "
                          "stopped before the first one)")
    run.add_argument("--config", type=Path, metavar="FILE", dest="config_file",
                     help="read the run configuration from FILE (a config.json or a TOML file "
                          "with the same keys); flags given here override it")
    run.add_argument("--paper-defaults", action="store_true", dest="paper_defaults",
                     help="TD3 hyperparameters of the paper's table 13 everywhere, without the "
                          "env's preset overrides (actor presets still apply)")
    run.add_argument("--threads", type=int, help="torch CPU threads (default: 1, fastest for "
                                                 "small networks)")
    run.add_argument("--no-progress", dest="progress", action="store_false",
                     help="no progress bar")
    run.add_argument("--no-tensorboard", dest="tensorboard", action="store_false",
                     help="no TensorBoard logs")

    algo = p.add_argument_group(
        "algorithm hyperparameters (defaults: td3 paper table 13, infadp table 9, spil table "
        "10; a flag applies only to the algorithms its help names)")
    for name, per_algo in ALGO_FIELDS.items():
        default = next(iter(per_algo.values()))
        kwargs: dict[str, Any] = {}
        if isinstance(default, bool):
            kwargs["action"] = argparse.BooleanOptionalAction
        elif isinstance(default, tuple):
            kwargs.update(type=int, nargs="+", metavar="N")
        else:
            kwargs["type"] = type(default)
        if name == "rollout_obs":
            kwargs["choices"] = ROLLOUT_OBS
        flag = "--critic-hidden" if name == "critic_hidden_sizes" else \
            "--" + name.replace("_", "-")
        algo.add_argument(flag, dest=name, help=_field_help(name, per_algo), **kwargs)

    act = p.add_argument_group("actor options (defaults: the actor's, then the env's preset)")
    act.add_argument("--actor-hidden", type=int, nargs="+", dest="hidden_sizes", metavar="N",
                     help="actor hidden layer widths (64 64)")
    act.add_argument("--k-hidden", type=int, nargs="+", dest="k_hidden_sizes", metavar="N",
                     help="LipsNet-L: K(x) hidden widths (32)")
    act.add_argument("--k-init", type=float, dest="k_init", help="LipsNet: initial K")
    act.add_argument("--penalty", "--lambda", type=float, dest="penalty",
                     help="LipsNet: weight lambda of mean(K(x)^2)")
    act.add_argument("--lipsnet-eps", type=float, dest="eps", help="LipsNet: eps (1e-4)")
    act.add_argument("--norm", choices=("fro", "spectral"), dest="norm",
                     help="LipsNet: norm of the Jacobian (fro)")
    act.add_argument("--layer-norms", type=float, nargs="+", dest="layer_norms", metavar="C",
                     help="MLP-SN: spectral norm of every linear layer (one value) or of each")
    act.add_argument("--actor-option", action="append", dest="actor_option", metavar="KEY=JSON",
                     help="any other actor option, e.g. --actor-option width=128")
    return p


_TD3_HELP = {
    "buffer_size": "replay buffer capacity", "learning_starts": "transitions before updates",
    "batch_size": "minibatch size", "gamma": "discount", "tau": "target soft-update rate",
    "target_noise": "target policy smoothing std (normalised action units)",
    "target_noise_clip": "clip of the target smoothing noise",
    "exploration_noise": "Gaussian exploration std (normalised action units)",
    "policy_delay": "critic updates per actor and target update",
    "random_steps": "initial uniformly random steps", "train_freq": "env steps per iteration",
    "gradient_steps": "updates per iteration", "actor_lr": "actor learning rate (eta_f)",
    "k_lr": "LipsNet K(x) learning rate (eta_k)", "critic_lr": "critic learning rate",
}
_MODEL_BASED_HELP = {
    "exploration_noise": "Gaussian exploration std: normalised action units for td3, the "
                         "env's action units for infadp and spil",
    "tau": "target soft-update rate", "train_freq": "env steps per iteration",
    "critic_hidden_sizes": "critic (td3) / value network (infadp, spil) hidden layer widths",
    "prediction_steps": "model rollout length n",
    "rollout_obs": "what the policy sees at the first model step: the stored (noisy) "
                   "observation or the clean one",
    "rollout_clip": "clip the action inside model rollouts (--no-rollout-clip: the actor's "
                    "unclipped output drives the model, as in the original's vehicle model)",
    "alternate_updates": "value and policy steps on alternate updates (the original code)",
    "chance_threshold": "required probability p* of a fully safe rollout",
    "kp": "PI multiplier: proportional gain", "ki": "PI multiplier: integral gain",
    "kd": "PI multiplier: derivative gain",
    "separation_low": "|delta p| above which the integral takes separation_scale * delta p",
    "separation_scale": "integral scale between separation_low and separation_high",
    "separation_high": "|delta p| above which the integral takes nothing",
    "integral_max": "upper clip of the PI integral", "multiplier_max": "upper clip of lambda",
    "indicator_m1": "smooth safety indicator: m1", "indicator_m2_factor":
        "smooth safety indicator: m2 = factor * m1 / (1 + m1)",
    "indicator_tau": "smooth safety indicator: temperature",
    "policy_bootstrap": "add w_r gamma^n V'(x_n) to the policy objective",
    "lr_schedule": "learning rates: constant, or linear from each configured rate down to "
                   "lr_final_fraction of it over --total-steps",
    "lr_final_fraction": "with --lr-schedule linear: the last update's rate over the first",
}


def _field_comment(name: str) -> str:
    return _MODEL_BASED_HELP.get(name) or _TD3_HELP.get(name, "")


def _show(value: Any) -> str:
    return " ".join(map(str, value)) if isinstance(value, tuple) else str(value)


def _field_help(name: str, per_algo: Mapping[str, Any]) -> str:
    """``comment [algos] (default: ...)``, one default when all algorithms share it."""
    comment = _field_comment(name)
    values = {_show(v) for v in per_algo.values()}
    if len(values) == 1:
        defaults = f"default: {values.pop()}"
    else:
        defaults = "defaults: " + ", ".join(f"{a} {_show(v)}" for a, v in per_algo.items())
    text = f"[{', '.join(per_algo)}] ({defaults})"
    return f"{comment} {text}" if comment else text


def list_methods() -> str:
    """The registered smoothing methods: name, paper, options with their defaults."""
    lines = []
    for name in method_names():
        cls = method_class(name)
        opts = ", ".join(f"{f.name}={f.default!r}" for f in fields(cls)
                         if f.default is not dataclasses.MISSING) or "no options"
        lines.append(f"{name:<16} {cls.paper}\n{'':<16} options: {opts}")
    return "\n".join(lines) if lines else "no smoothing methods registered"


def _flag_value(key: str, value: Any) -> Any:
    """A flag's value as stored in config.json (lists, one --layer-norms value = a number)."""
    if key == "layer_norms" and isinstance(value, (list, tuple)) and len(value) == 1:
        return float(value[0])
    return list(value) if isinstance(value, (list, tuple)) else value


def _actor_overrides(given: Mapping[str, Any]) -> dict[str, Any]:
    opts = {k: _flag_value(k, given[k]) for k in ACTOR_FLAGS if k in given}
    for item in given.get("actor_option", []):
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--actor-option expects KEY=VALUE, got {item!r}")
        try:
            opts[key] = json.loads(raw)
        except json.JSONDecodeError:
            opts[key] = raw
    return opts


def read_config_file(path: Path) -> dict[str, Any]:
    """Flags from a config.json (a run's) or a TOML file with the same keys (``[td3]`` table)."""
    if not path.is_file():
        raise ValueError(f"--config {path}: no such file")
    if path.suffix == ".toml":
        import tomllib

        try:
            data = tomllib.loads(path.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"--config {path}: not valid TOML ({exc})") from None
    else:
        data = read_json(path, f"--config {path}")
    data = dict(data)
    flat: dict[str, Any] = {}
    td3 = data.pop("td3", {}) or {}
    if not isinstance(td3, Mapping):
        raise ValueError(f"--config {path}: 'td3' must be a table of TD3 hyperparameters")
    unknown = sorted(set(td3) - set(ALGO_FIELDS))
    if unknown:
        raise ValueError(f"--config {path}: unknown algorithm (td3) key(s) {unknown}")
    flat.update(td3)
    file_opts = data.pop("actor_options", {}) or {}
    if not isinstance(file_opts, Mapping):
        raise ValueError(f"--config {path}: 'actor_options' must be a table")
    flat["file_actor_options"] = dict(file_opts)
    methods = data.pop("methods", None)
    if methods:
        flat["method_records"] = list(methods)
    for key in ("versions", "training_path", "preset"):
        data.pop(key, None)
    run_flags = {f.name for f in fields(RunConfig) if "cli" in f.metadata}
    unknown = sorted(set(data) - run_flags)
    if unknown:
        raise ValueError(f"--config {path}: unknown key(s) {unknown}")
    flat.update({k: v for k, v in data.items() if v is not None})  # None = the default
    for key in ("obs_noise", "eval_obs_noise"):  # as the flag gives them: a list of levels
        if key in flat:
            value = flat[key]
            flat[key] = list(value) if isinstance(value, (list, tuple)) else [value]
    return flat


def resolve_run_config(given: Mapping[str, Any]) -> RunConfig:
    """The full configuration of a new run from the flags the user gave (ValueError if bad)."""
    if "env" not in given:
        raise ValueError("--env is required for a new run (or --resume OUT to continue one)")
    env_id, actor = given["env"], given.get("actor", "mlp")
    actor_spec(actor)  # unknown actor -> ValueError listing the valid names
    td3_preset = {} if given.get("paper_defaults") else preset_td3_options(env_id)
    algo = given.get("algo", "td3")
    if algo not in ALGORITHMS:
        raise ValueError(f"--algo must be one of {', '.join(ALGORITHMS)}, got {algo!r}")
    _, config_cls = ALGORITHMS[algo].classes()
    own = {f.name for f in fields(config_cls)}
    foreign = sorted(k for k in ALGO_FIELDS if k in given and k not in own)
    if foreign:
        raise ValueError(f"{_flag_name(foreign[0])} does not apply to --algo {algo} (it is "
                         f"a flag of {', '.join(ALGO_FIELDS[foreign[0]])})")
    if algo != "td3":
        td3_preset = {}  # the presets are TD3's
    td3 = config_cls(**{**td3_preset, **{k: given[k] for k in own if k in given}})
    spec_opts = set(actor_spec(actor).defaults)
    file_opts = {k: v for k, v in given.get("file_actor_options", {}).items()}
    overrides = {**file_opts, **_actor_overrides(given)}
    for key in overrides:
        if key not in spec_opts:
            flag = ACTOR_FLAGS.get(key, f"--actor-option {key}")
            raise ValueError(f"{flag} does not apply to actor {actor!r} "
                             f"(its options: {', '.join(sorted(spec_opts)) or 'none'})")
    options = resolve_actor_options(actor, {**preset_options(env_id, actor), **overrides})
    if "method" in given:
        methods = method_records(make_methods(given["method"]))
    else:
        methods = list(given.get("method_records", []))
        method_records(_rebuild_methods(methods))  # validates names and options
    run_keys = {f.name for f in fields(RunConfig) if "cli" in f.metadata}
    values = {k: given[k] for k in run_keys if k in given}
    for key in ("obs_noise", "eval_obs_noise"):
        if key in values:
            values[key] = _noise_arg(values[key])
    source = preset_source(env_id)
    if td3_preset:
        source = f"{source}; TD3: {preset_td3_source(env_id)}" if source else \
            f"TD3: {preset_td3_source(env_id)}"
    return RunConfig(**values, actor_options=jsonable(options), methods=methods,
                     preset=source, td3=td3, versions=versions())


def _rebuild_methods(records: Sequence[Mapping[str, Any]]) -> list[Any]:
    from agents.td3 import methods_from_records

    return methods_from_records(records)


def versions() -> dict[str, Any]:
    """Library versions and the git commit of this checkout (None outside a git checkout)."""
    import gymnasium

    import smoothgym

    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], check=True,
                                capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"python": platform.python_version(), "torch": torch.__version__,
            "numpy": np.__version__, "gymnasium": gymnasium.__version__,
            "smoothgym": getattr(smoothgym, "__version__", None), "git_commit": commit}


def _check_resume_flags(given: Mapping[str, Any], run: RunConfig) -> None:
    """Flags given with --resume must agree with the saved run (except RESUME_MUTABLE)."""
    saved_td3, saved_opts = run.td3.to_dict(), run.actor_options
    process = {"out", "resume", "threads", "progress", "tensorboard", "overwrite"}
    for key, value in given.items():
        if key in RESUME_MUTABLE or key in process:
            continue
        if key in ALGO_FIELDS:
            if key not in saved_td3:
                raise ValueError(f"--resume: {_flag_name(key)} does not apply to the run's "
                                 f"--algo {run.algo}")
            saved, value = saved_td3[key], _flag_value(key, value)
        elif key in ACTOR_FLAGS:
            saved, value = saved_opts.get(key), _flag_value(key, value)
        elif key == "obs_noise":
            saved, value = run.obs_noise, check_noise(_noise_arg(value))
        elif key == "method":
            saved, value = run.methods, method_records(make_methods(value))
        elif key == "actor_option":
            overrides = _actor_overrides({"actor_option": value})
            for k, v in overrides.items():
                if saved_opts.get(k) != jsonable(v):
                    raise ValueError(f"--resume: actor option {k}={v!r} differs from the run's "
                                     f"{saved_opts.get(k)!r}")
            continue
        elif key in ("config_file", "paper_defaults"):
            raise ValueError(f"--resume continues a run with its own configuration; do not "
                             f"give --{key.replace('_file', '').replace('_', '-')}")
        else:
            saved = getattr(run, key, None)
        if saved != value:
            raise ValueError(f"--resume: --{key.replace('_', '-')} {value!r} differs from the "
                             f"run's {saved!r}; a resumed run keeps its configuration")
    if "out" in given and Path(given["out"]).resolve() != Path(given["resume"]).resolve():
        raise ValueError("--resume OUT continues the run in OUT; do not also give another --out")


def _flag_name(key: str) -> str:
    """The flag of an algorithm config field."""
    return "--critic-hidden" if key == "critic_hidden_sizes" else "--" + key.replace("_", "-")


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.-]+", "-", text).strip("-")


def training_path(actor: torch.nn.Module) -> str:
    """The path LipsNet trains through in ``actor``: ``"cpp"`` or ``"autograd"`` (see lipsnet).

    Runs are bit-identical within one path, not across the two: config.json records it and
    ``--resume`` warns when it changes.
    """
    import lipsnet

    return str(lipsnet.training_path(actor))



# -- signals ------------------------------------------------------------------------------------


class StopFlag:
    """SIGINT / SIGTERM request a stop at the next iteration boundary; a second one aborts."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    @contextmanager
    def installed(self) -> Iterator[StopFlag]:
        old: dict[int, Any] = {}
        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, self._handler)
        except ValueError:  # not the main thread: no handlers, no graceful stop
            pass
        try:
            yield self
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)




# -- the run ------------------------------------------------------------------------------------


class Run:
    """A training run in a directory: new (``start``) or continued (``resume``)."""

    def __init__(self, run_dir: Path, run: RunConfig, agent: Any,
                 logger_state: Mapping[str, Any] | None) -> None:
        self.dir, self.run, self.agent = run_dir, run, agent
        state = dict(logger_state or {})
        self.elapsed = float(state.get("elapsed", 0.0))
        self.returns: deque[float] = deque(state.get("returns", []), maxlen=10)
        self.flucts: deque[float] = deque(state.get("flucts", []), maxlen=10)
        self.best: dict[str, Any] | None = state.get("best")  # the best periodic evaluation
        self._t0 = time.perf_counter()

    @classmethod
    def start(cls, given: Mapping[str, Any]) -> Run:
        run = resolve_run_config(given)
        run_dir = Path(given["out"]) if "out" in given else Path("runs") / (
            f"{_slug(run.env)}__{run.actor}__s{run.seed}__{time.strftime('%Y%m%d-%H%M%S')}")
        check_output_dir(run_dir, "--out")
        existing = [n for n in RUN_FILES if (run_dir / n).exists()]
        if existing and not given.get("overwrite"):
            hint = ("--resume continues it" if _has_checkpoint(run_dir) else
                    "it stopped before its first checkpoint: --resume starts it again from "
                    "step 0")
            raise ValueError(f"{run_dir} already holds a run ({', '.join(existing)}); "
                             f"--resume {run_dir} ({hint}), --overwrite replaces it, or choose "
                             f"another --out")
        check_run_env_kwargs(run)
        agent = make_agent(run)  # validates env and actor before anything is written
        run.training_path = training_path(agent.actor)
        if existing:  # --overwrite: only this package's run files, nothing else in the dir
            for name in existing:
                path = run_dir / name
                shutil.rmtree(path) if path.is_dir() else path.unlink()
        _create_run_dir(run_dir, run)
        return cls(run_dir, run, agent, None)

    @classmethod
    def resume(cls, given: Mapping[str, Any]) -> tuple[Run, bool]:
        """The run in ``--resume OUT`` and whether it continues from a checkpoint."""
        run_dir = Path(given["resume"])
        if not run_dir.is_dir():
            raise ValueError(f"--resume {run_dir}: no such run directory")
        saved = read_json(run_dir / CONFIG_NAME, f"--resume {run_dir}")
        run = RunConfig.from_dict(saved)
        _check_resume_flags(given, run)
        for key in RESUME_MUTABLE & set(given):
            value = given[key]
            setattr(run, key, _noise_arg(value) if key == "eval_obs_noise" else value)
        run.validate()
        check_output_dir(run_dir, "--resume")
        check_run_env_kwargs(run)
        agent = make_agent(run)
        if not _has_checkpoint(run_dir):
            # Stopped before its first checkpoint: nothing to continue, so start it again
            # (seeded: the same run it would have been).
            print(f"{run_dir} has no checkpoint yet: starting the run again from step 0 "
                  f"with its saved configuration", file=sys.stderr)
            run.training_path = training_path(agent.actor)
            _create_run_dir(run_dir, run)
            return cls(run_dir, run, agent, None), False
        ckpt, _ = load_checkpoint(run_dir)  # falls back to the last good one, with a warning
        skip = RESUME_MUTABLE | _INFORMATIONAL
        mine = {k: v for k, v in RunConfig.from_dict(saved).to_dict().items() if k not in skip}
        try:  # normalised, so that files written before a new field existed compare equal
            theirs = RunConfig.from_dict(dict(ckpt.get("run") or {})).to_dict()
        except (ValueError, TypeError, KeyError):
            theirs = dict(ckpt.get("run") or {})
        theirs = {k: v for k, v in theirs.items() if k not in skip}
        if mine != theirs:
            diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            raise ValueError(f"--resume {run_dir}: {CHECKPOINT_NAME} belongs to a different "
                             f"run than {CONFIG_NAME} (differs in {diff})")
        agent.load_state_dict(ckpt["agent"])  # ValueError on any mismatch
        if run.total_steps < agent.global_step:
            raise ValueError(f"--total-steps {run.total_steps} is below the checkpoint's "
                             f"step {agent.global_step}")
        path_now = training_path(agent.actor)
        if path_now != run.training_path:
            warnings.warn(f"--resume {run_dir}: the run trained on LipsNet's "
                          f"{run.training_path!r} path and continues on {path_now!r}: the two "
                          f"paths round differently, so the continuation is not bit-identical "
                          f"to an uninterrupted run", stacklevel=2)
            run.training_path = path_now  # what the next resume compares against
        run.versions = versions()
        atomic_json_save(run.to_dict(), run_dir / CONFIG_NAME)
        return cls(run_dir, run, agent, ckpt.get("logger")), True

    def checkpoint(self) -> None:
        a = self.agent
        policy = self._policy_record()
        logger_state = {"elapsed": self.elapsed + time.perf_counter() - self._t0,
                        "returns": list(self.returns), "flucts": list(self.flucts),
                        "best": self.best}
        save_checkpoint(self.dir, self.run.to_dict(), a.state_dict(), logger_state, policy)

    def _policy_record(self) -> dict[str, Any]:
        a = self.agent
        return {"actor": a.actor.state_dict(), "dims": (a.obs_dim, a.act_dim),
                "action_low": np.asarray(a.action_space.low).tolist(),
                "action_high": np.asarray(a.action_space.high).tolist(), "step": a.global_step}

    def periodic_evaluation(self, logger: RunLogger) -> None:
        """Evaluate the current actor deterministically; keep it in OUT/best/ if it is best.

        Its own env and seeds (episode i from ``reset(seed=eval_seed + i)``, every time): the
        training env and the agent's random streams are untouched, so resume stays exact.
        """
        a, run = self.agent, self.run
        noise = run.obs_noise if run.eval_obs_noise is None else run.eval_obs_noise
        result = evaluate_policy(a.predict, run.env, episodes=int(run.eval_episodes),
                                 obs_noise=noise, seed=int(run.eval_seed), methods=a.methods,
                                 score_all_steps=run.score_all_steps,
                                 make_kwargs=run.evaluation_env_kwargs)
        scores = {"return_mean": result.return_mean, "return_std": result.return_std,
                  "fluctuation_mean": result.fluctuation_mean,
                  "fluctuation_std": result.fluctuation_std, "episodes": len(result.returns)}
        value = BEST_CRITERIA[run.best_criterion](result.return_mean, result.fluctuation_mean)
        is_best = math.isfinite(value) and (self.best is None or value > self.best["value"])
        if is_best:
            self.best = {"step": a.global_step, "value": value,
                         "criterion": run.best_criterion}
            best_dir = self.dir / BEST_DIR
            best_dir.mkdir(exist_ok=True)
            atomic_torch_save({"format": POLICY_FORMAT, "version": FORMAT_VERSION,
                               "run": run.to_dict(), **self._policy_record(),
                               "evaluation": scores}, best_dir / POLICY_NAME)
        logger.evaluation(a.global_step, scores, best=is_best)

    def train(self, *, progress: bool, tensorboard: bool, resumed: bool) -> int | None:
        """Train to total_steps; returns the signal number if stopped by one."""
        from tqdm.auto import tqdm

        a, run = self.agent, self.run
        total = int(run.total_steps)
        logger = RunLogger(self.dir, tensorboard=tensorboard,
                           resume_step=a.global_step if resumed else None)
        self._t0 = time.perf_counter()
        stop = StopFlag()
        last = {"ckpt": a.global_step, "log": a.global_step, "t": self._t0,
                "step": a.global_step, "eval": a.global_step}
        bar = tqdm(total=total, initial=a.global_step, unit="step", disable=not progress,
                   dynamic_ncols=True, desc=f"{run.actor} on {run.env}")

        def callback(agent: Any, finished: list[dict[str, float]]) -> bool:
            now = time.perf_counter()
            sps = (agent.global_step - last["step"]) / max(now - last["t"], 1e-9)
            train_stats = {**{f"{k}_loss": float(v) for k, v in agent.last_losses.items()},
                           **agent.training_scalars()}
            for rec in finished:
                self.returns.append(rec["return"])
                if "fluctuation" in rec:
                    self.flucts.append(rec["fluctuation"])
                logger.episode({**rec, **train_stats, **agent.lipschitz_stats(),
                                "steps_per_s": sps, "time_s": self.elapsed + now - self._t0})
            if agent.global_step - last["log"] >= run.log_every:
                logger.scalars(agent.global_step, {**train_stats, **agent.lipschitz_stats(),
                                                   "steps_per_s": sps})
                last["log"] = agent.global_step
            bar.update(agent.global_step - last["step"])
            last["step"], last["t"] = agent.global_step, now
            if finished:
                post = {"ret": f"{np.mean(self.returns):.4g}"}
                if self.flucts:
                    post["fluct"] = f"{np.mean(self.flucts):.3g}"
                bar.set_postfix(post, refresh=False)
            if run.eval_every > 0 and agent.global_step - last["eval"] >= run.eval_every:
                self.periodic_evaluation(logger)
                last["eval"] = agent.global_step
            if agent.global_step - last["ckpt"] >= run.checkpoint_every:
                self.checkpoint()
                last["ckpt"] = agent.global_step
            return stop.signum is None

        try:
            with stop.installed():
                a.learn(total, callback)
                self.checkpoint()
        finally:
            bar.close()
            logger.close()
        return stop.signum


def _create_run_dir(run_dir: Path, run: RunConfig) -> None:
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_json_save(run.to_dict(), run_dir / CONFIG_NAME)
    except OSError as exc:
        raise ValueError(f"--out {run_dir}: cannot write the run directory ({exc})") from None


def check_run_env_kwargs(run: RunConfig) -> None:
    """ValueError naming the flag unless the run's env takes its training and evaluation kwargs."""
    check_env_kwargs(run.env, run.env_kwargs, "--env-kwargs")
    if run.eval_env_kwargs is not None:
        check_env_kwargs(run.env, run.eval_env_kwargs, "--eval-env-kwargs")


def make_agent(run: RunConfig) -> Any:
    """The run's agent on a fresh training env (its methods rebuilt from their records)."""
    from agents.td3 import methods_from_records

    agent_cls, _ = ALGORITHMS[run.algo].classes()
    env = make_env(run.env, run.obs_noise, score_all_steps=run.score_all_steps,
                   make_kwargs=run.env_kwargs)
    return agent_cls(env, run.actor, run.actor_options, run.td3, seed=int(run.seed),
                     methods=methods_from_records(run.methods), device=run.device)


def final_evaluation(run_obj: Run) -> tuple[EvalResult, str | None] | None:
    """Deterministic evaluation of the trained actor at the training noise level.

    Returns the result and where ``evaluation.json`` went (None when it could not be written
    anywhere); None without evaluation episodes.
    """
    run = run_obj.run
    if run.eval_episodes <= 0:
        return None
    from agents.evaluate import load_policy

    policy, _ = load_policy(run_obj.dir)
    result = evaluate_policy(policy, run.env, episodes=int(run.eval_episodes),
                             obs_noise=run.obs_noise, seed=int(run.eval_seed),
                             methods=policy.methods, score_all_steps=run.score_all_steps,
                             make_kwargs=run.evaluation_env_kwargs)
    payload = {"env": run.env, "actor": run.actor, "methods": run.methods,
               "env_kwargs": run.evaluation_env_kwargs,
               "step": run_obj.agent.global_step, "episodes": run.eval_episodes,
               "seed": run.eval_seed, "scoring": describe_scoring(run.env, run.score_all_steps),
               "results": {noise_label(run.obs_noise): result.to_dict()}}
    where = write_json_safely(payload, run_obj.dir / EVAL_NAME)
    return result, None if where is None else str(where)


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-train``); returns the exit code."""
    parser = build_parser()
    given = vars(parser.parse_args(argv))
    if given.pop("list_methods", False):
        print(list_methods())
        return 0
    try:
        threads = int(given.get("threads", 1))
        if threads < 1:
            raise ValueError(f"--threads must be >= 1, got {threads}")
        if "config_file" in given and "resume" not in given:
            given = {**read_config_file(Path(given["config_file"])),
                     **{k: v for k, v in given.items() if k != "config_file"}}
        torch.set_num_threads(threads)
        if "resume" in given:
            run_obj, resumed = Run.resume(given)
        else:
            run_obj, resumed = Run.start(given), False
    except (ValueError, TypeError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    except KeyError as exc:  # a run configuration without a required entry
        parser.exit(2, f"{parser.prog}: error: the run configuration lacks {exc}\n")
    run = run_obj.run
    t0 = time.perf_counter()
    signum = run_obj.train(progress=given.get("progress", True),
                           tensorboard=given.get("tensorboard", True), resumed=resumed)
    step = run_obj.agent.global_step
    if signum is not None:
        print(f"\ninterrupted by {signal.Signals(signum).name} at step {step}: checkpoint "
              f"saved; continue with  python -m agents.train --resume {run_obj.dir}",
              file=sys.stderr)
        return 128 + signum
    minutes = (time.perf_counter() - t0) / 60
    print(f"\ntrained {run.actor} on {run.env} for {step} steps in {minutes:.1f} min; "
          f"run directory: {run_obj.dir}")
    evaluated = final_evaluation(run_obj)
    if evaluated is not None:
        result, _ = evaluated
        print(format_table([(noise_label(run.obs_noise), result)],
                           f"deterministic evaluation, {len(result.returns)} episodes, "
                           f"{describe_scoring(run.env, run.score_all_steps)}"
                           + (f", env kwargs {json.dumps(run.evaluation_env_kwargs)}"
                              if run.evaluation_env_kwargs else "") + ":"))
        if not math.isfinite(result.return_mean):
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
