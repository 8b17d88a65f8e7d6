"""A sweep spec: a TOML grid of training runs, validated and expanded into points.

A spec (see docs/sweeps.md)::

    name = "actors_double_integrator"
    baseline = "mlp"                     # the row the others are compared with
    [grid]                               # the Cartesian product of these axes
    env = ["SmoothGym/DoubleIntegrator-v0"]
    actor = ["mlp", "lipsnet-l"]
    seed = [0, 1, 2]
    [train]                              # run options (agents.train's flags, "_" for "-")
    total_steps = 100000
    obs_noise = "paper"
    [eval]                               # the evaluation protocol (agents.evaluate's flags)
    episodes = 20
    obs_noise = [0, 0.1, 0.2]

Every point is checked with the checks its run makes (:func:`agents.runs.options.resolve_run`,
:class:`agents.runs.EvalProtocol`, the envs built with their keyword arguments) before
anything runs. Its directory is ``<env>__<row>__s<seed>__<hash>``, the hash being that of the
point's training options, so a changed option is a new point and an unchanged one is found
again.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.runs.agent import check_buildable
from agents.runs.config import RunConfig, config_hash
from agents.runs.evaluate import EvalProtocol, check_env_kwargs
from agents.runs.files import check_name
from agents.runs.options import options_from_mapping, resolve_run
from agents.utils import tomllib
from smoothgym import validation

__all__ = ["EVAL_DEFAULTS", "Point", "SpecError", "Sweep", "expand", "load_spec", "point_key"]

SPEC_SECTIONS = ("name", "description", "baseline", "population_size", "grid", "train", "eval",
                 "resources")
#: Axes shown without their key in a row label ("mlp", not "actor=mlp").
PLAIN_AXES = ("algo", "actor", "method", "variant")
#: Row labels do not include these axes: env is a column, seed is what the statistics are over.
NOT_IN_LABEL = ("env", "seed")
#: Keys the sweep sets itself (``config``: a file of options the point's hash would not see).
RESERVED_TRAIN = {"out", "resume", "progress", "help", "overwrite", "list_methods", "config"}
RESERVED_EVAL = {"run_dir", "json", "help"}
#: agents.train's default total_steps, for the progress bar of a point without the key.
DEFAULT_TOTAL_STEPS = 100_000
EVAL_DEFAULTS = {"episodes": 10}
#: Process options of [train]: how a point runs, not what it computes.
PROCESS_OPTIONS = ("threads", "tensorboard", "track")


class SpecError(ValueError):
    """A bad sweep spec (raised before anything runs)."""


@dataclass(frozen=True)
class Point:
    """One grid point: the options of one training run and its evaluation protocol."""

    index: int
    env: str
    label: str
    seed: int
    axes: dict[str, Any]
    options: dict[str, Any]
    eval: dict[str, Any]
    key: str
    name: str
    config_hash: str = ""  # the run's (agents.runs.config.config_hash): its results carry it

    @property
    def total_steps(self) -> int:
        return int(self.options.get("total_steps", DEFAULT_TOTAL_STEPS))

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "name": self.name, "key": self.key, "env": self.env,
                "label": self.label, "seed": self.seed, "axes": self.axes,
                "options": self.options, "eval": self.eval, "config_hash": self.config_hash}


@dataclass
class Sweep:
    """A validated spec expanded into its points."""

    name: str
    description: str
    baseline: str | None
    axes: dict[str, list[Any]]
    resources: dict[str, float]
    points: list[Point]
    spec_path: Path | None = None
    spec_text: str = ""
    merged: list[str] = field(default_factory=list)  # grid combinations that were one point
    #: Points of one configuration that differ only in seed (and member fields) train as
    #: populations of up to this many (1: every point alone; see agents.sweep.groups).
    population_size: int = 1

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "baseline": self.baseline,
                "axes": self.axes, "resources": self.resources,
                "population_size": self.population_size,
                "spec": None if self.spec_path is None else str(self.spec_path),
                "points": [p.to_dict() for p in self.points]}


def load_spec(path: str | os.PathLike[str]) -> Sweep:
    """Read and validate a TOML spec file (SpecError naming the problem)."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"spec file {path} does not exist")
    text = path.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None
    sweep = expand(data, default_name=path.stem)
    sweep.spec_path, sweep.spec_text = path, text
    return sweep


def expand(spec: Mapping[str, Any], *, default_name: str = "sweep") -> Sweep:
    """Validate a spec (a parsed TOML mapping) and expand its grid into points."""
    unknown = sorted(set(spec) - set(SPEC_SECTIONS))
    if unknown:
        raise SpecError(f"unknown spec key(s) {unknown}; a spec has {', '.join(SPEC_SECTIONS)}")
    sweep_name = spec.get("name", default_name)
    try:  # it names the sweep's directory: runs/sweeps/<name>
        check_name(sweep_name, "name")
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    grid = _table(spec, "grid")
    train = _table(spec, "train")
    evaluation = {**EVAL_DEFAULTS, **_table(spec, "eval")}
    resources = _resources(_table(spec, "resources"))
    if not grid:
        raise SpecError("[grid] is empty: give at least one axis, e.g. seed = [0, 1, 2]")
    axes: dict[str, list[Any]] = {}
    for key, values in grid.items():
        if not isinstance(values, list):
            raise SpecError(f"[grid] {key} must be a list of values, got {values!r}")
        if not values:
            raise SpecError(f"[grid] {key} is an empty list: the grid would have no point")
        if key in train:
            raise SpecError(f"{key!r} is both a [grid] axis and a [train] option")
        if key != "variant" and len({_canonical(v) for v in values}) != len(values):
            raise SpecError(f"[grid] {key} repeats a value: {values}")
        axes[key] = values
    if "variant" in axes:
        _check_variants(axes["variant"], train, axes)
    eval_protocol(evaluation)
    entries: list[tuple[dict[str, Any], dict[str, Any], RunConfig]] = []
    seen: dict[str, int] = {}
    merged: list[str] = []
    for combo in itertools.product(*axes.values()):
        chosen = dict(zip(axes, combo, strict=True))
        options = dict(train)
        for key, value in chosen.items():
            if key == "variant":
                options.update({k: v for k, v in value.items() if k != "label"})
            else:
                options[key] = value
        if "env" not in options:
            raise SpecError("no env: give env in [grid] or [train]")
        for key in RESERVED_TRAIN & set(options):
            raise SpecError(f"{key!r} is set by the sweep itself; remove it from the spec")
        config = run_config(options)  # every check the run makes, before anything runs
        same = training_key(config)
        if same in seen:  # e.g. obs_noise 0 and 0.0, method "none" and []: one training
            first = entries[seen[same]][0]
            merged.append(f"{_shown(chosen)} trains exactly as {_shown(first)}: one point")
            continue
        seen[same] = len(entries)
        entries.append((chosen, options, config))
    labels = _distinct_labels([(chosen, options) for chosen, options, _ in entries], axes)
    points: list[Point] = []
    for index, ((chosen, options, config), label) in enumerate(zip(entries, labels,
                                                                   strict=True)):
        key = point_key(options)
        seed = int(options.get("seed", 0))
        name = "__".join(filter(None, (_slug(str(options["env"]).split("/")[-1]),
                                       _slug(label), f"s{seed}", key)))
        shown = {k: (v.get("label") if k == "variant" else v) for k, v in chosen.items()}
        points.append(Point(index, str(options["env"]), label, seed, shown, options,
                            dict(evaluation), key, name, config_hash(config)))
    _check_eval_envs(evaluation, [p.env for p in points])
    baseline = spec.get("baseline")
    labels = sorted({p.label for p in points})
    if baseline is not None and baseline not in labels:
        raise SpecError(f"baseline {baseline!r} is not a row of the grid; rows: {labels}")
    if baseline is None and "mlp" in labels:
        baseline = "mlp"
    try:
        size = validation.positive_int(spec.get("population_size", 1), "population_size")
    except (ValueError, TypeError) as exc:
        raise SpecError(str(exc)) from None
    return Sweep(sweep_name, str(spec.get("description", "")),
                 baseline, axes, resources, points, merged=merged, population_size=size)


def _table(spec: Mapping[str, Any], key: str) -> dict[str, Any]:
    value = spec.get(key, {})
    if not isinstance(value, dict):
        raise SpecError(f"[{key}] must be a table, got {value!r}")
    return dict(value)


def _resources(res: Mapping[str, Any]) -> dict[str, float]:
    unknown = sorted(set(res) - {"cpus", "gpus"})
    if unknown:
        raise SpecError(f"[resources] has unknown key(s) {unknown}; known: cpus, gpus")
    try:
        return {"cpus": validation.positive_real(res.get("cpus", 1), "[resources] cpus"),
                "gpus": validation.nonnegative_real(res.get("gpus", 0), "[resources] gpus")}
    except ValueError as exc:
        raise SpecError(str(exc)) from None


def _check_variants(variants: list[Any], train: Mapping[str, Any],
                    axes: Mapping[str, Any]) -> None:
    labels = []
    for i, v in enumerate(variants):
        if not isinstance(v, dict) or not isinstance(v.get("label"), str) or not v["label"]:
            raise SpecError(f"[grid] variant {i} must be a table with a non-empty 'label' and "
                            f"the options it sets, got {v!r}")
        clash = sorted((set(v) - {"label"}) & (set(axes) | set(train)))
        if clash:
            raise SpecError(f"[grid] variant {v['label']!r} sets {clash}, already set by "
                            f"[train] or another axis")
        labels.append(v["label"])
    if len(set(labels)) != len(labels):
        raise SpecError(f"[grid] variant labels repeat: {labels}")


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def point_key(options: Mapping[str, Any]) -> str:
    """10 hex digits of the SHA-256 of the point's training options (canonical JSON)."""
    return hashlib.sha256(_canonical(dict(options)).encode()).hexdigest()[:10]


def _format_value(value: Any, exact: bool = False) -> str:
    if isinstance(value, list):
        return "+".join(_format_value(v, exact) for v in value) if value else "none"
    if isinstance(value, float):
        return repr(value) if exact else f"{value:g}"
    return str(value)


def row_label(chosen: Mapping[str, Any], axes: Mapping[str, list[Any]],
              options: Mapping[str, Any], *, exact: bool = False) -> str:
    """What a report row calls a point: the varying axes except env and seed.

    Plain axes (algo, actor, method, variant) show their value, others ``key=value``; with
    nothing varying, the actor (``mlp`` by default). A variant's label is shown even when it is
    the only variant: the spec named that row.
    """
    parts = []
    for key, value in chosen.items():
        if key in NOT_IN_LABEL or (len(axes[key]) < 2 and key != "variant"):
            continue
        if key == "variant":
            parts.append(value["label"])
        elif key in PLAIN_AXES:
            parts.append(_format_value(value, exact))
        else:
            parts.append(f"{key}={_format_value(value, exact)}")
    return " ".join(parts) if parts else str(options.get("actor", "mlp"))


def _shown(chosen: Mapping[str, Any]) -> str:
    return " ".join(f"{k}={(v['label'] if k == 'variant' else _canonical(v))}"
                    for k, v in chosen.items())


def _distinct_labels(entries: Sequence[tuple[dict[str, Any], dict[str, Any]]],
                     axes: Mapping[str, list[Any]]) -> list[str]:
    """Each point's :func:`row_label`; where two different rows would share one (0.001 and
    0.0010000001 both print as 0.001), those rows show their values exactly instead, and
    where that is not enough, their position in the grid too."""
    def row(chosen: Mapping[str, Any]) -> str:
        return _canonical({k: v for k, v in chosen.items() if k not in NOT_IN_LABEL})

    labels = [row_label(chosen, axes, options) for chosen, options in entries]
    for exact in (True, None):
        rows_of: dict[str, set[str]] = {}
        for (chosen, _), label in zip(entries, labels, strict=True):
            rows_of.setdefault(label, set()).add(row(chosen))
        clash = {label for label, rows in rows_of.items() if len(rows) > 1}
        if not clash:
            break
        order = {r: i for i, r in enumerate(dict.fromkeys(row(c) for c, _ in entries))}
        labels = [(row_label(chosen, axes, options, exact=True) if exact else
                   f"{label} #{order[row(chosen)]}") if label in clash else label
                  for (chosen, options), label in zip(entries, labels, strict=True)]
    return labels


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.=+-]+", "-", text).strip("-")


# -- what a point runs --------------------------------------------------------------------------


def _reserved(key: str) -> str | None:
    return f"{key!r} is set by the sweep itself; remove it from the spec" \
        if key in RESERVED_TRAIN else None


def point_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """The canonical run options of a point's spec options (SpecError naming a bad key)."""
    try:
        return options_from_mapping(options, "[train]/[grid]", _reserved)
    except ValueError as exc:
        raise SpecError(str(exc)) from None


def run_config(options: Mapping[str, Any]) -> RunConfig:
    """The point's run configuration, checked as the run checks it (SpecError if bad).

    Without ``eval_episodes`` in the spec the run makes no final evaluation (the sweep's own
    evaluation protocol scores it); process options (``threads``, ``tensorboard``) are not
    part of it.
    """
    given = point_options(options)
    for key in PROCESS_OPTIONS:
        given.pop(key, None)
    given.setdefault("eval_episodes", 0)
    check_env(str(given.get("env", "")))
    try:
        config = resolve_run(given)
    except (ValueError, TypeError) as exc:
        raise SpecError(f"[train]/[grid]: {exc}") from None
    for key in ("env_kwargs", "eval_env_kwargs"):
        value = getattr(config, key)
        if value:
            _check_make_kwargs(config.env, value, key)
    buildable = _canonical({k: v for k, v in config.to_dict().items()
                            if k not in ("seed", "versions", "training_path")})
    if buildable not in _BUILDABLE:  # the seed does not change what can be built
        try:
            check_buildable(config)
        except (ValueError, TypeError) as exc:
            raise SpecError(f"[train]/[grid]: {exc}") from None
        _BUILDABLE.add(buildable)
    return config


#: Configurations (but for the seed) already found buildable in this process.
_BUILDABLE: set[str] = set()


def training_key(config: RunConfig) -> str:
    """What makes two points the same training: the run configuration but its records of
    versions and LipsNet's path (options given as 0 or 0.0, [] or "none" resolve alike)."""
    return _canonical({k: v for k, v in config.to_dict().items()
                       if k not in ("versions", "training_path")})


def eval_protocol(evaluation: Mapping[str, Any]) -> EvalProtocol:
    """The evaluation protocol of an ``[eval]`` table (SpecError naming a bad key)."""
    for key in RESERVED_EVAL & set(evaluation):
        raise SpecError(f"[eval] {key} is set by the sweep itself; remove it")
    try:
        return EvalProtocol.from_mapping(evaluation, "[eval]")
    except ValueError as exc:
        raise SpecError(str(exc)) from None


def _check_eval_envs(evaluation: Mapping[str, Any], envs: Sequence[str]) -> None:
    """SpecError unless every env of the grid takes the [eval] env_kwargs (built and reset)."""
    env_kwargs = eval_protocol(evaluation).env_kwargs
    if not env_kwargs:
        return
    for env in dict.fromkeys(envs):
        _check_make_kwargs(env, env_kwargs, "env_kwargs", "[eval]")


def _check_make_kwargs(env: str, env_kwargs: dict[str, Any], key: str,
                       section: str = "[train]/[grid]") -> None:
    """SpecError unless ``gym.make(env, **env_kwargs)`` builds and resets."""
    try:
        check_env_kwargs(env, env_kwargs, f"{section} {key}")
    except ValueError as exc:
        raise SpecError(str(exc)) from None


def check_env(env_id: str) -> None:
    """SpecError unless ``env_id`` is registered with Gymnasium (SmoothGym, Shimmy's dm_control)."""
    import difflib

    import gymnasium as gym

    import smoothgym

    if env_id.startswith("dm_control/"):
        try:
            import shimmy  # noqa: F401  (registers dm_control/* ids)
        except ImportError:
            raise SpecError(f"env {env_id!r} needs Shimmy: pip install 'smoothgym[dmc]'") \
                from None
    try:
        gym.spec(env_id)
    except gym.error.Error:
        close = difflib.get_close_matches(env_id, list(gym.registry), n=3)
        hint = f"did you mean {', '.join(close)}? " if close else ""
        raise SpecError(f"unknown env {env_id!r}; {hint}SmoothGym ids: "
                        f"{', '.join(smoothgym.registered_ids())}") from None
