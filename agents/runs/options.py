"""The options of a training run, once: the command line's flags, a sweep's ``[train]`` keys and
a ``--config`` file's keys are the same names with the same types.

Every option has a **key** (the flag without ``--``, ``_`` for ``-``: ``actor_hidden`` is
``--actor-hidden``) and a **dest**, the name :func:`agents.runs.config.resolve_options` reads
(the RunConfig field, the algorithm config field, or the actor option). :func:`option_table`
is built from the fields of RunConfig (those with ``cli`` metadata), of every algorithm config
in :data:`agents.algorithms.ALGORITHMS`, and from the actor options below.

Two readers use it, with the same canonical values: :func:`add_run_arguments` (argparse, for
``python -m agents.train``) and :func:`options_from_mapping` (a TOML table or a JSON object: a
sweep's ``[train]``, a ``--config`` file, a config.json; each value's type checked, the key
named on error), so a table copied from a config.json works in a sweep spec and back.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from agents.algorithms import ALGORITHMS, config_fields, config_help
from agents.runs.config import ALGO_KEYS, PROCESS_KEYS, RunConfig, resolve_options
from agents.runs.hyperparams import NOT_IN_TABLES, EnvHyperparams, read_tables
from smoothgym.noise import PAPER, NoiseSpec

__all__ = ["Option", "add_run_arguments", "env_hyperparams", "make_run_config",
           "option_table", "options_from_mapping", "parse_env_kwargs", "read_config_file",
           "resolve_run"]


@dataclass(frozen=True)
class Option:
    """One run option.

    ``kind`` is one of ``int``, ``float``, ``str``, ``bool`` (on/off; ``switch``: a flag
    without a value), ``sizes`` (positive ints), ``floats``, ``noise`` (a number, one per
    dimension, or ``"paper"``), ``json`` (a table of keyword arguments), ``methods`` (method
    specs) and ``pairs`` (``KEY=JSON`` words, or a table).
    """

    key: str
    dest: str
    kind: str
    help: str = ""
    group: str = "run"
    choices: tuple[Any, ...] | None = None
    aliases: tuple[str, ...] = ()
    optional_value: bool = False  # an option whose default is None (no value given)

    @property
    def flag(self) -> str:
        return "--" + self.key.replace("_", "-")


def parse_env_kwargs(text: str) -> dict[str, Any]:
    """``--env-kwargs``: a JSON object of keyword arguments for the env's ``gym.make``."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not valid JSON ({exc.msg}); expected an object such as "
            f"'{{\"init_low\": -0.5, \"init_high\": 0.5}}'") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(
            f"expected a JSON object of gym.make keyword arguments, got {text!r}")
    return value


def json_table(value: Any, name: str) -> Any:
    """A table given as its JSON text (the flag's own form) read into a dict; other values
    are returned as they are."""
    if not isinstance(value, str):
        return value
    try:
        return parse_env_kwargs(value)
    except argparse.ArgumentTypeError as exc:
        raise ValueError(f"{name}: {exc}") from None


def parse_noise_word(text: str) -> float | str:
    """One ``--obs-noise`` word: a non-negative number or 'paper'."""
    if text == PAPER:
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid noise level {text!r}: expected a number >= 0 or 'paper'") from None
    try:
        return NoiseSpec(value).value  # type: ignore[return-value]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"noise level must be finite and >= 0, got {text}") from None


def noise_from_words(words: list[float | str]) -> float | list[float] | str:
    """The noise spec of ``--obs-noise S [S ...]``: one level, or one per dimension."""
    if len(words) == 1:
        return words[0]
    if any(isinstance(v, str) for v in words):
        raise ValueError("--obs-noise 'paper' cannot be combined with numbers")
    return [float(v) for v in words]


# -- the table --------------------------------------------------------------------------------

#: Per algorithm-config field: what it is (the help text; the algorithms are added to it).
ALGO_HELP = {
    "buffer_size": "replay buffer capacity", "learning_starts": "transitions before updates",
    "batch_size": "minibatch size", "gamma": "discount", "tau": "target soft-update rate",
    "target_noise": "target policy smoothing std (normalised action units)",
    "target_noise_clip": "clip of the target smoothing noise",
    "exploration_noise": "Gaussian exploration std: normalised action units for td3, the "
                         "env's action units for infadp and spil",
    "policy_delay": "critic updates per actor and target update",
    "random_steps": "initial uniformly random steps", "train_freq": "env steps per iteration",
    "gradient_steps": "updates per iteration", "actor_lr": "actor learning rate (eta_f)",
    "k_lr": "LipsNet K(x) learning rate (eta_k)", "critic_lr": "critic learning rate",
    "critic_hidden_sizes": "critic (td3) / value network (infadp, spil) hidden layer widths",
    "prediction_steps": "model rollout length n",
    "rollout_obs": "what the policy sees at the first model step: stored (noisy) or clean",
    "rollout_clip": "clip the action inside model rollouts (--no-rollout-clip: the actor's "
                    "unclipped output drives the model, as in the original's vehicle model)",
    "alternate_updates": "value and policy steps on alternate updates (the original code)",
    "reward_scale": "factor of the model rewards in the losses (the original code: 0.1)",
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
    "lr_schedule": "learning rates: constant, or linear down to lr_final_fraction of each",
    "lr_final_fraction": "with --lr-schedule linear: the last update's rate over the first",
}
#: Choices of string-valued algorithm fields.
ALGO_CHOICES = {"rollout_obs": ("stored", "clean"), "lr_schedule": ("constant", "linear")}

#: The actor options that have their own flag (key, dest, kind, help).
ACTOR_OPTIONS = (
    Option("actor_hidden", "hidden_sizes", "sizes", "actor hidden layer widths (64 64)", "actor"),
    Option("k_hidden", "k_hidden_sizes", "sizes", "LipsNet-L: K(x) hidden widths (32)", "actor"),
    Option("k_init", "k_init", "float", "LipsNet: initial K", "actor"),
    Option("penalty", "penalty", "float", "LipsNet: weight lambda of mean(K(x)^2)", "actor",
           aliases=("lambda",)),
    Option("lipsnet_eps", "eps", "float", "LipsNet: eps (1e-4)", "actor"),
    Option("actor_init", "init", "str", "-env LipsNets: weight init (original: the original "
           "code's kaiming / xavier normal)", "actor", choices=("default", "original")),
    Option("k_init_softplus", "k_init_softplus", "bool",
           "lipsnet-g-env: K starts at softplus(k_init), as the original code's", "actor"),
    Option("norm", "norm", "str", "LipsNet: norm of the Jacobian (fro)", "actor",
           choices=("fro", "spectral")),
    Option("layer_norms", "layer_norms", "floats",
           "MLP-SN: spectral norm of every linear layer (one value) or of each", "actor"),
    Option("actor_option", "actor_option", "pairs",
           "any other actor option, e.g. --actor-option width=128", "actor"),
)

#: Options that say how to run, not what to compute (not RunConfig fields).
PROCESS_OPTIONS = (
    Option("method", "method", "methods", "smoothing method(s) NAME or NAME:key=value,... "
           "(see --list-methods); several combine, their loss terms add up"),
    Option("paper_defaults", "paper_defaults", "switch",
           "the algorithm's defaults (td3: the paper's table 13) everywhere, without the "
           "env's table's algorithm values (its actor options still apply)"),
    Option("hyperparams", "hyperparams", "str",
           "the per-env hyperparameter file whose table for --env the run uses (flags "
           "override it): td3, infadp or spil (the shipped agents/hyperparams/NAME.toml), a "
           "TOML file of that layout, or none (default: the shipped file of --algo; see "
           "--list-hyperparams)"),
    Option("threads", "threads", "int", "torch CPU threads (default: 1, fastest for small "
                                        "networks)", "process"),
    Option("progress", "progress", "bool", "progress bar (--no-progress: none)", "process"),
    Option("tensorboard", "tensorboard", "bool", "TensorBoard logs (--no-tensorboard: none)",
           "process"),
    Option("track", "track", "str", "also send the config and the TensorBoard scalars to "
           "Weights & Biases (project $WANDB_PROJECT, default smoothgym; WANDB_MODE=offline "
           "keeps it on disk); needs the 'wandb' extra", "process", choices=("wandb",)),
)

_KINDS = {int: "int", float: "float", str: "str", bool: "bool", tuple: "sizes", dict: "json"}


def _run_options() -> list[Option]:
    out = []
    for f in fields(RunConfig):
        cli = f.metadata.get("cli")
        if cli is None:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        kind = cli.get("kind") or _KINDS[type(default)]
        out.append(Option(f.name, f.name, kind, cli["help"], "run", cli.get("choices"),
                          optional_value=default is None))
    return out


def _algo_options() -> list[Option]:
    """One option per algorithm-config field (a name several configs share is one option)."""
    out, helps = [], {**config_help(), **ALGO_HELP}
    for name, per_algo in config_fields().items():
        default = next(iter(per_algo.values()))
        kind = "bool" if isinstance(default, bool) else _KINDS.get(type(default), "float")  # None
        shown = {(" ".join(map(str, v)) if isinstance(v, tuple) else str(v)) for v in
                 per_algo.values()}
        defaults = (f"default: {shown.pop()}" if len(shown) == 1 else "defaults: " + ", ".join(
            f"{a} {' '.join(map(str, v)) if isinstance(v, tuple) else v}"
            for a, v in per_algo.items()))
        text = f"[{', '.join(per_algo)}] ({defaults})"
        comment = helps.get(name, "")
        out.append(Option(ALGO_KEYS.get(name, name), name, kind,
                          f"{comment} {text}" if comment else text, "algo",
                          ALGO_CHOICES.get(name)))
    return out


def _all_options() -> dict[str, Option]:
    table: dict[str, Option] = {}
    for opt in (*_run_options(), *PROCESS_OPTIONS, *_algo_options(), *ACTOR_OPTIONS):
        for key in (opt.key, *opt.aliases):
            table[key] = opt
    return table


_TABLE: dict[str, Option] | None = None


def option_table() -> dict[str, Option]:
    """key (and alias) -> :class:`Option`, for every run option."""
    global _TABLE
    if _TABLE is None:
        _TABLE = _all_options()
    return _TABLE


def flag_of(dest: str) -> str:
    """The flag of a dest (``critic_hidden_sizes`` -> ``--critic-hidden``)."""
    for opt in option_table().values():
        if opt.dest == dest:
            return opt.flag
    return "--" + dest.replace("_", "-")


# -- the mapping reader (TOML tables, JSON objects) ----------------------------------------------

#: config.json keys a table may hold beside the flags (a run's resolved configuration).
CONFIG_TABLES = ("actor_options", "methods", *ALGORITHMS)
#: config.json keys that are recorded for information and read back as nothing.
INFORMATIONAL = ("versions", "training_path", "preset", "network", "extensions")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _convert(opt: Option, value: Any, where: str) -> Any:
    """The canonical value of ``opt`` from a TOML / JSON value; ValueError naming it."""
    name = f"{where} {opt.key}".strip()

    def bad(expected: str) -> ValueError:
        return ValueError(f"{name} must be {expected}, got {value!r}")

    kind = opt.kind
    if value is None and opt.optional_value:
        return None
    if kind == "int":
        if not _is_int(value):
            raise bad("an integer")
    elif kind == "float":
        if not _is_number(value):
            raise bad("a number")
        value = float(value)
    elif kind == "str":
        if not isinstance(value, str):
            raise bad("a string")
    elif kind in ("bool", "switch"):
        if not isinstance(value, bool):
            raise bad("true or false")
    elif kind == "sizes":
        if _is_int(value):
            value = [value]
        if not (isinstance(value, (list, tuple)) and all(_is_int(v) for v in value)):
            raise bad("a list of integers")
        value = list(value)
    elif kind == "floats":
        if _is_number(value):
            value = [value]
        if not (isinstance(value, (list, tuple)) and value and all(map(_is_number, value))):
            raise bad("a number or a list of numbers")
        value = [float(v) for v in value]
    elif kind == "noise":
        if isinstance(value, bool):
            raise bad(f"a number >= 0, a list or {PAPER!r}")
        try:
            value = NoiseSpec(value, opt.flag).value
        except (ValueError, TypeError):
            raise ValueError(f"{name}: {opt.flag} must be a number, a list or 'paper', "
                             f"finite and >= 0, got {value!r}") from None
    elif kind == "json":
        value = json_table(value, name)
        if not (isinstance(value, Mapping) and all(isinstance(k, str) for k in value)):
            raise bad("a table of gym.make keyword arguments")
        value = dict(value)
    elif kind == "methods":
        value = [value] if isinstance(value, (str, Mapping)) else value
        if not isinstance(value, (list, tuple)) or not all(
                isinstance(v, (str, Mapping)) for v in value):
            raise bad("a method spec, a record or a list of them")
        value = [v for v in value if v != "none"]
    elif kind == "pairs":
        if not isinstance(value, Mapping):
            raise bad("a table of actor options")
        value = dict(value)
    if opt.choices is not None and value not in opt.choices:
        raise ValueError(f"{name} must be one of {', '.join(map(str, opt.choices))}, "
                         f"got {value!r}")
    return value


def options_from_mapping(table: Mapping[str, Any], where: str = "",
                         reserved: Callable[[str], str | None] | None = None) -> dict[str, Any]:
    """The canonical options (dest -> value) of a table of run options.

    Keys are the flags' names (``random_steps``, ``actor_hidden``, ``method``, ...) or the
    tables of a config.json (``td3`` / ``infadp`` / ``spil``: the algorithm's fields;
    ``actor_options``; ``methods``: the method records); ``versions``, ``training_path``,
    ``preset``, ``network`` and ``extensions`` (recorded for information) are ignored.
    ``None`` means "the default". Raises a ValueError naming ``where`` and the key for an
    unknown key (with the closest names) or a value of the wrong type. ``reserved(key)`` may
    return an error for keys the caller sets itself.
    """
    table_ = option_table()
    algo_names = config_fields()
    out: dict[str, Any] = {}
    for key, value in table.items():
        problem = reserved(key) if reserved is not None else None
        if problem:
            raise ValueError(problem)
        if key in INFORMATIONAL:
            continue
        if key in ALGORITHMS:  # a config.json's algorithm table
            if value is None:
                continue
            if not isinstance(value, Mapping):
                raise ValueError(f"{where} {key} must be a table of the algorithm's "
                                 f"hyperparameters, got {value!r}".strip())
            unknown = sorted(set(value) - set(algo_names))
            if unknown:
                raise ValueError(f"{where} unknown algorithm ({key}) key(s) {unknown}".strip())
            for name, v in value.items():
                opt = next(o for o in table_.values() if o.dest == name and o.group == "algo")
                out[name] = _convert(opt, v, f"{where} {key}.")
            continue
        if key == "actor_options":
            if value is not None and not isinstance(value, Mapping):
                raise ValueError(f"{where} actor_options must be a table".strip())
            out["actor_options"] = dict(value or {})
            continue
        if key == "methods":
            out["method"] = _convert(option_table()["method"], value or [], where)
            continue
        opt = table_.get(key)
        if opt is None:
            close = difflib.get_close_matches(key, sorted(table_), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise ValueError(f"unknown key {key!r} in {where or 'the options'}: "
                             f"python -m agents.train has no --{key.replace('_', '-')} "
                             f"flag{hint}")
        if value is None and opt.group != "run":
            continue  # None = the default
        out[opt.dest] = _convert(opt, value, where)
    return out


# -- the argparse reader (the command line) ------------------------------------------------------


def _pairs(words: list[str]) -> dict[str, Any]:
    opts: dict[str, Any] = {}
    for item in words:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--actor-option expects KEY=VALUE, got {item!r}")
        try:
            opts[key] = json.loads(raw)
        except json.JSONDecodeError:
            opts[key] = raw
    return opts


def add_run_arguments(parser: argparse.ArgumentParser, groups: Mapping[str, Any], *,
                      actors: Sequence[str] = ()) -> None:
    """Add every run option to ``parser``, each in the argument group of its ``group``
    (``actors``: the names listed in ``--actor``'s help). Absent flags stay absent when the
    parser's ``argument_default`` is ``argparse.SUPPRESS``."""
    defaults = {f.name: (f.default if f.default is not dataclasses.MISSING else None)
                for f in fields(RunConfig)}
    seen: set[str] = set()
    for opt in option_table().values():
        if opt.key in seen or opt.key in ("progress", "tensorboard"):
            continue
        seen.add(opt.key)
        group = groups[opt.group]
        kwargs: dict[str, Any] = {"dest": opt.dest, "help": opt.help}
        if opt.key == "actor" and actors:
            kwargs["help"] = f"actor network: {', '.join(actors)}"
        if opt.group == "run" and defaults.get(opt.key) not in ("", None):
            kwargs["help"] += f" (default: {defaults[opt.key]})"
        if opt.choices is not None:
            kwargs["choices"] = opt.choices
        kind = opt.kind
        if kind == "switch" or (kind == "bool" and opt.group == "run"):
            kwargs["action"] = "store_true"
        elif kind == "bool":
            kwargs["action"] = argparse.BooleanOptionalAction
        elif kind in ("int", "float", "str"):
            kwargs["type"] = {"int": int, "float": float, "str": str}[kind]
        elif kind == "sizes":
            kwargs.update(type=int, nargs="+", metavar="N")
        elif kind == "floats":
            kwargs.update(type=float, nargs="+", metavar="C")
        elif kind == "noise":
            kwargs.update(type=parse_noise_word, nargs="+", metavar="S")
        elif kind == "json":
            kwargs.update(type=parse_env_kwargs, metavar="JSON")
        elif kind == "methods":
            kwargs.update(nargs="+", action="extend", metavar="SPEC")
        elif kind == "pairs":
            kwargs.update(action="append", metavar="KEY=JSON")
        group.add_argument(opt.flag, *(f"--{a}" for a in opt.aliases), **kwargs)
    groups["process"].add_argument("--no-progress", dest="progress", action="store_false",
                                   help="no progress bar")
    groups["process"].add_argument("--no-tensorboard", dest="tensorboard",
                                   action="store_false", help="no TensorBoard logs")


def canonical_cli_options(given: Mapping[str, Any]) -> dict[str, Any]:
    """argparse's values in the canonical form of :func:`options_from_mapping` (noise words
    to one spec, ``KEY=JSON`` words to a table, one ``--layer-norms`` value to a number)."""
    out = dict(given)
    for key in ("obs_noise", "eval_obs_noise"):
        if key in out and isinstance(out[key], list):
            out[key] = noise_from_words(out[key])
    if "actor_option" in out:
        out["actor_option"] = _pairs(out["actor_option"])
    return out


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The canonical options of a ``--config`` file: a run's config.json, or a TOML file with
    the same keys (flags' names, or config.json's tables); ValueError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--config {path}: no such file")
    where = f"--config {path}:"
    if path.suffix == ".toml":
        from agents.utils import tomllib

        try:
            data = tomllib.loads(path.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"--config {path}: not valid TOML ({exc})") from None
    else:
        from agents.runs.checkpoint import read_json

        data = read_json(path, f"--config {path}")
    return options_from_mapping(data, where)


def _words(value: Any) -> list[str]:
    if isinstance(value, bool):
        return ["true" if value else "false"]
    if isinstance(value, float):
        return [repr(value)]
    if isinstance(value, (list, tuple)):
        return [w for v in value for w in _words(v)]
    return [str(value)]


def command_line(given: Mapping[str, Any]) -> str:
    """The ``python -m agents.train`` flags of canonical options (dest -> value): the
    inverse of the parser, for display (``--dry-run``) and for copying into a shell."""
    import shlex

    by_dest = {opt.dest: opt for opt in option_table().values()}
    words: list[str] = []
    for dest, value in given.items():
        opt = by_dest.get(dest)
        if opt is None or value is None:
            continue
        if opt.kind in ("bool", "switch"):
            if value:
                words.append(opt.flag)
            elif opt.kind == "bool" and (opt.group != "run"):
                words.append("--no-" + opt.key.replace("_", "-"))
        elif opt.kind == "json":
            words += [opt.flag, json.dumps(value)]
        elif opt.kind == "pairs":
            for k, v in value.items():
                words += [opt.flag, f"{k}={json.dumps(v)}"]
        elif opt.kind == "methods":
            specs = [v if isinstance(v, str) else _method_text(v) for v in value]
            if specs:
                words += [opt.flag, *specs]
        else:
            words += [opt.flag, *_words(value)]
    return " ".join(shlex.quote(w) for w in words)


def _method_text(record: Mapping[str, Any]) -> str:
    options = ",".join(f"{k}={v!r}" for k, v in (record.get("options") or {}).items())
    return f"{record['name']}:{options}" if options else str(record["name"])


def make_run_config(options: Mapping[str, Any]) -> RunConfig:
    """The configuration of a new run from a table of run options: the keys of a sweep's
    ``[train]`` table and the flags of ``python -m agents.train`` without ``--`` (``env``,
    ``actor``, ``total_steps``, ``actor_hidden``, ``method``, ...), or a config.json's.

    Presets are applied as on the command line (:func:`agents.runs.config.resolve_options`);
    ValueError naming the first bad option, before anything is built.

        >>> run = make_run_config({"env": "SmoothGym/DoubleIntegrator-v0", "actor": "mlp",
        ...                        "actor_hidden": [32, 32], "batch_size": 64})
        >>> run.actor_options["hidden_sizes"], run.algo_config.batch_size
        ([32, 32], 64)
    """
    given = options_from_mapping(options, "options")
    process = sorted(PROCESS_KEYS & set(given))
    if process:
        raise ValueError(f"{', '.join(process)}: how to run, not what to compute; pass "
                         f"{'them' if len(process) > 1 else 'it'} to train_run")
    return resolve_run(given)


# -- per-env hyperparameter files ------------------------------------------------------------------


def env_hyperparams(env: str, algo: str = "td3", spec: str | Path | None = None
                    ) -> EnvHyperparams | None:
    """The table of ``env`` in hyperparameter file ``spec`` (None: the shipped file of
    ``algo``; ``"none"``: no table), its values checked as run options; None if the file has
    no table for ``env``. ValueError naming the file, the table and the key."""
    label, tables = read_tables(spec, algo)
    table = tables.get(env)
    if table is None:
        return None
    where = f"--hyperparams {label} [{env}]"

    def reserved(key: str) -> str | None:
        return f"{where}: {key} chooses the table or how to run; it cannot be in one" \
            if key in NOT_IN_TABLES else None

    def key(dest: str) -> str:
        return flag_of(dest)[2:].replace("-", "_")

    options = options_from_mapping(table["options"], where, reserved)
    own = {f.name for f in fields(ALGORITHMS[algo].classes()[1])}
    foreign = sorted(k for k in options if k in config_fields() and k not in own)
    if foreign:
        raise ValueError(f"{where}: {key(foreign[0])} does not apply to --algo {algo}")
    actor_dests, actors = {opt.dest for opt in ACTOR_OPTIONS}, {}
    for name, values in table["actors"].items():
        actors[name] = converted = options_from_mapping(values, f"{where} actors.{name}")
        converted.update(converted.pop("actor_option", {}))
        other = sorted(k for k in converted if k not in actor_dests and
                       k in {o.dest for o in option_table().values()})
        if other:
            raise ValueError(f"{where} actors.{name}: {key(other[0])} is not an actor option; "
                             f"put it in the table itself")
    return EnvHyperparams(env, label, table["source"], options, actors)


def resolve_run(given: Mapping[str, Any]) -> RunConfig:
    """The configuration of a new run from canonical options: the env's hyperparameter table
    (``given["hyperparams"]``, default the shipped file of the algorithm) under ``given``,
    then :func:`agents.runs.config.resolve_options`. With ``paper_defaults`` the table's
    algorithm values are left out (its actor options stay)."""
    env, algo = given.get("env"), given.get("algo", "td3")
    table = None
    if env and algo in ALGORITHMS:
        table = env_hyperparams(env, algo, given.get("hyperparams"))
    if table is not None:
        skip = set(config_fields()) if given.get("paper_defaults") else set()
        given = {**{k: v for k, v in table.options.items() if k not in skip}, **given}
    return resolve_options(given, table)

