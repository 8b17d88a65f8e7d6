"""Sweeps: a grid of training runs from one TOML spec, resumable, on local processes or on Ray.

    python -m agents.sweep benchmarks/sweeps/actors_double_integrator.toml --workers 2
    python -m agents.sweep SPEC.toml --dry-run                # the grid and its size
    python -m agents.sweep SPEC.toml --backend ray --address auto
    python -m agents.report runs/sweeps/actors_double_integrator

A spec (see docs/sweeps.md)::

    name = "actors_double_integrator"
    baseline = "mlp"                     # the row the others are compared with
    [grid]                               # the Cartesian product of these axes
    env = ["SmoothGym/DoubleIntegrator-v0"]
    actor = ["mlp", "lipsnet-l"]
    seed = [0, 1, 2]
    [train]                              # any agents.train flag, "_" for "-"
    total_steps = 100000
    obs_noise = "paper"
    [eval]                               # the evaluation protocol (agents.evaluate flags)
    episodes = 20
    obs_noise = [0, 0.1, 0.2]

Every grid point is run by ``agents.train.main(argv)`` then ``agents.evaluate.main(argv)`` in a
worker process, in its own directory ``SWEEP_DIR/<env>__<row>__s<seed>__<hash>``: the hash is of
the point's training options, so a changed option is a new point and an unchanged one is found
again. Besides agents.train's files the directory holds ``point.json`` (the point),
``status.json`` (``running`` / ``trained`` / ``interrupted`` / ``failed`` / ``done``),
``sweep.log`` (what the run printed), ``error.txt`` (a failure's traceback) and
``sweep_eval.json`` (the evaluation). ``SWEEP_DIR/sweep.json`` lists the points for the report.

Rerunning the same command skips finished points, resumes interrupted ones from their last
checkpoint (``agents.train --resume``), re-evaluates finished points whose evaluation protocol
changed, and reruns failed points only with ``--retry-failed``.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import hashlib
import itertools
import json
import math
import os
import re
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

SWEEP_FILE = "sweep.json"
POINT_FILE = "point.json"
STATUS_FILE = "status.json"
EVAL_FILE = "sweep_eval.json"
ERROR_FILE = "error.txt"
LOG_FILE = "sweep.log"
LOCK_FILE = ".sweep.lock"

SPEC_SECTIONS = ("name", "description", "baseline", "grid", "train", "eval", "resources")
#: Axes shown without their key in a row label ("mlp", not "actor=mlp").
PLAIN_AXES = ("algo", "actor", "method", "variant")
#: Row labels do not include these axes: env is a column, seed is what the statistics are over.
NOT_IN_LABEL = ("env", "seed")
#: Flags the sweep sets itself.
#: (``config``: a file of options the point's hash would not see.)
RESERVED_TRAIN = {"out", "resume", "progress", "help", "overwrite", "list_methods", "config"}
RESERVED_EVAL = {"run_dir", "json", "help"}
#: agents.train's default --total-steps, used for the progress bar until config.json exists.
DEFAULT_TOTAL_STEPS = 100_000
EVAL_DEFAULTS = {"episodes": 10}

# -- the spec -----------------------------------------------------------------------------------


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

    @property
    def total_steps(self) -> int:
        return int(self.options.get("total_steps", DEFAULT_TOTAL_STEPS))

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "name": self.name, "key": self.key, "env": self.env,
                "label": self.label, "seed": self.seed, "axes": self.axes,
                "options": self.options, "eval": self.eval}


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

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "baseline": self.baseline,
                "axes": self.axes, "resources": self.resources,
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
    flags = TrainFlags()
    eval_flags = EvalFlags()
    _check_eval(evaluation, eval_flags)
    points: list[Point] = []
    seen: dict[str, int] = {}
    for index, combo in enumerate(itertools.product(*axes.values())):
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
        flags.check_point(options)
        key = point_key(options)
        if key in seen:
            raise SpecError(f"grid points {seen[key]} and {index} have the same options "
                            f"{options}")
        seen[key] = index
        label = row_label(chosen, axes, options)
        seed = int(options.get("seed", 0))
        name = "__".join(filter(None, (_slug(str(options["env"]).split("/")[-1]),
                                       _slug(label), f"s{seed}", key)))
        shown = {k: (v.get("label") if k == "variant" else v) for k, v in chosen.items()}
        points.append(Point(index, str(options["env"]), label, seed, shown, options,
                            dict(evaluation), key, name))
    _check_env_kwargs(evaluation, eval_flags, [p.env for p in points])
    baseline = spec.get("baseline")
    labels = sorted({p.label for p in points})
    if baseline is not None and baseline not in labels:
        raise SpecError(f"baseline {baseline!r} is not a row of the grid; rows: {labels}")
    if baseline is None and "mlp" in labels:
        baseline = "mlp"
    return Sweep(str(spec.get("name", default_name)), str(spec.get("description", "")),
                 baseline, axes, resources, points)


def _table(spec: Mapping[str, Any], key: str) -> dict[str, Any]:
    value = spec.get(key, {})
    if not isinstance(value, dict):
        raise SpecError(f"[{key}] must be a table, got {value!r}")
    return dict(value)


def _resources(res: Mapping[str, Any]) -> dict[str, float]:
    unknown = sorted(set(res) - {"cpus", "gpus"})
    if unknown:
        raise SpecError(f"[resources] has unknown key(s) {unknown}; known: cpus, gpus")
    out = {"cpus": res.get("cpus", 1), "gpus": res.get("gpus", 0)}
    for key, value in out.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0 \
                or (key == "cpus" and value <= 0):
            kind = "positive" if key == "cpus" else "non-negative"
            raise SpecError(f"[resources] {key} must be a {kind} number, got {value!r}")
    return {k: float(v) for k, v in out.items()}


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


def _format_value(value: Any) -> str:
    if isinstance(value, list):
        return "+".join(_format_value(v) for v in value) if value else "none"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def row_label(chosen: Mapping[str, Any], axes: Mapping[str, list[Any]],
              options: Mapping[str, Any]) -> str:
    """What a report row calls a point: the varying axes except env and seed.

    Plain axes (algo, actor, method, variant) show their value, others ``key=value``; with
    nothing varying, the actor (``mlp`` by default).
    """
    parts = []
    for key, value in chosen.items():
        if key in NOT_IN_LABEL or len(axes[key]) < 2:
            continue
        if key == "variant":
            parts.append(value["label"])
        elif key in PLAIN_AXES:
            parts.append(_format_value(value))
        else:
            parts.append(f"{key}={_format_value(value)}")
    return " ".join(parts) if parts else str(options.get("actor", "mlp"))


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.=+-]+", "-", text).strip("-")


# -- flags --------------------------------------------------------------------------------------


class _Flags:
    """Spec keys as the flags of a command-line parser: ``random_steps`` -> ``--random-steps``.

    Reads the parser's actions, so that every flag agents.train (or agents.evaluate) gains is a
    spec key at once.
    """

    section = ""

    def __init__(self, parser: argparse.ArgumentParser) -> None:
        parser.error = self._error  # type: ignore[method-assign]  # SpecError, not an exit
        self.parser = parser
        # argparse has no public listing of its actions; _actions is the stable attribute.
        self.actions = {s: a for a in parser._actions for s in a.option_strings}

    def _error(self, message: str) -> None:
        raise SpecError(f"{self.section}: {message}")

    def known(self) -> list[str]:
        return sorted(s[2:].replace("-", "_") for s in self.actions if s.startswith("--"))

    def argv(self, key: str, value: Any) -> list[str]:
        """The command-line words for ``key = value`` (SpecError for an unknown key)."""
        flag = "--" + key.replace("_", "-")
        action = self.actions.get(flag)
        if action is None:
            negated = self.actions.get("--no-" + key.replace("_", "-"))
            if negated is not None and isinstance(value, bool):
                return [] if value else [negated.option_strings[0]]
            close = difflib.get_close_matches(key, self.known(), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise SpecError(f"unknown key {key!r} in {self.section}: {self.parser.prog} has no "
                            f"{flag} flag{hint}")
        if isinstance(action, argparse.BooleanOptionalAction):
            if not isinstance(value, bool):
                raise SpecError(f"{self.section} {key} is an on/off flag: give true or false, "
                                f"got {value!r}")
            return [flag if value else "--no-" + key.replace("_", "-")]
        if action.nargs == 0:
            if not isinstance(value, bool):
                raise SpecError(f"{self.section} {key} is an on/off flag: give true or false, "
                                f"got {value!r}")
            return [flag] if value else []
        if isinstance(value, dict):
            if action.nargs is None and not isinstance(action, argparse._AppendAction):
                # a flag of one value (agents.evaluate --env-kwargs): the table's JSON text
                return [flag, json.dumps(value)]
            value = [f"{k}={json.dumps(v)}" for k, v in value.items()]
        if isinstance(value, list):
            if not value:
                return []
            if isinstance(action, argparse._AppendAction):
                return [w for v in value for w in (flag, _word(v))]
            return [flag, *(_word(v) for v in value)]
        return [flag, _word(value)]

    def parse(self, argv: list[str]) -> dict[str, Any]:
        try:
            return vars(self.parser.parse_args(argv))
        except argparse.ArgumentError as exc:
            raise SpecError(f"{self.section}: {exc}") from None


def _word(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, dict)):
        raise SpecError(f"nested value {value!r} cannot be passed as a flag")
    return str(value)


class TrainFlags(_Flags):
    """agents.train's flags, and the checks of a point's env, actor, methods and noise."""

    section = "[train]/[grid]"

    def __init__(self) -> None:
        from agents.train import build_parser

        super().__init__(build_parser())

    def point_argv(self, options: Mapping[str, Any]) -> list[str]:
        argv: list[str] = []
        for key, value in options.items():
            if key == "method" and value in ("none", []):
                continue  # no smoothing method: the plain agent
            argv += self.argv(key, value)
        return argv

    def check_point(self, options: Mapping[str, Any]) -> None:
        parsed = self.parse(self.point_argv(options))
        check_env(str(options["env"]))
        for key in ("env_kwargs", "eval_env_kwargs"):
            if key in parsed:
                _check_make_kwargs(str(options["env"]), parsed[key], key)
        if "actor" in options:
            from agents.actors import actor_names

            if options["actor"] not in actor_names():
                raise SpecError(f"unknown actor {options['actor']!r}; known actors: "
                                f"{', '.join(actor_names())}")
        if "method" in options:
            check_methods(options["method"])
        if "obs_noise" in options:
            _check_noise(options["obs_noise"], "training obs_noise")


class EvalFlags(_Flags):
    section = "[eval]"

    def __init__(self) -> None:
        from agents.evaluate import build_parser

        super().__init__(build_parser())

    def protocol_argv(self, evaluation: Mapping[str, Any]) -> list[str]:
        return [w for k, v in evaluation.items() for w in self.argv(k, v)]


def _check_eval(evaluation: Mapping[str, Any], flags: EvalFlags) -> None:
    for key in RESERVED_EVAL & set(evaluation):
        raise SpecError(f"[eval] {key} is set by the sweep itself; remove it")
    episodes = evaluation["episodes"]
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise SpecError(f"[eval] episodes must be a positive integer, got {episodes!r}")
    if "obs_noise" in evaluation:
        levels = evaluation["obs_noise"]
        if not isinstance(levels, list) or not levels:
            raise SpecError(f"[eval] obs_noise must be a non-empty list of noise levels, got "
                            f"{levels!r}")
        for level in levels:
            if isinstance(level, list):
                raise SpecError(f"[eval] obs_noise level {level!r}: agents.evaluate takes one "
                                f"number or 'paper' per level")
            _check_noise(level, "[eval] obs_noise level")
        if len(set(map(str, levels))) != len(levels):
            raise SpecError(f"[eval] obs_noise repeats a level: {levels}")
    flags.parse(["RUN_DIR", *flags.protocol_argv(evaluation)])


def _check_env_kwargs(evaluation: Mapping[str, Any], flags: EvalFlags,
                      envs: Sequence[str]) -> None:
    """SpecError unless every env of the grid takes the [eval] env_kwargs (built and reset)."""
    if "env_kwargs" not in evaluation:
        return
    env_kwargs = flags.parse(["RUN_DIR", *flags.protocol_argv(evaluation)])["env_kwargs"]
    for env in dict.fromkeys(envs):
        _check_make_kwargs(env, env_kwargs, "env_kwargs", "[eval]")


def _check_make_kwargs(env: str, env_kwargs: dict[str, Any], key: str,
                       section: str = "[train]/[grid]") -> None:
    """SpecError unless ``gym.make(env, **env_kwargs)`` builds and resets."""
    from agents.evaluate import check_env_kwargs

    try:
        check_env_kwargs(env, env_kwargs, f"{section} {key}")
    except ValueError as exc:
        raise SpecError(str(exc)) from None


def _check_noise(value: Any, what: str) -> None:
    from agents.envs import check_noise

    if isinstance(value, bool):
        raise SpecError(f"{what} must be a number >= 0, a list or 'paper', got {value!r}")
    try:
        check_noise(value)
    except (ValueError, TypeError) as exc:
        raise SpecError(f"bad {what} {value!r}: {exc}") from None


def check_env(env_id: str) -> None:
    """SpecError unless ``env_id`` is registered with Gymnasium (SmoothGym, Shimmy's dm_control)."""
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


def check_methods(value: Any) -> None:
    """SpecError unless every method spec in ``value`` names a registered method."""
    from agents.methods import make_method, method_names, parse_method_spec

    specs = value if isinstance(value, list) else [value]
    for spec in specs:
        if spec == "none":
            continue
        try:
            name, options = parse_method_spec(spec)
            if name not in method_names():
                raise ValueError(f"unknown method {name!r}; known methods: "
                                 f"{', '.join(method_names()) or 'none'}")
            make_method(name, options)
        except (ValueError, TypeError) as exc:
            raise SpecError(f"method {spec!r}: {exc}") from None


# -- one point (runs in a worker process) -------------------------------------------------------


def task_of(point: Point, sweep_dir: Path, resources: Mapping[str, float]) -> dict[str, Any]:
    """Everything a worker needs for one point, as plain data (picklable, JSON-able)."""
    flags = TrainFlags()
    threads = int(point.options.get("threads", max(1, int(resources.get("cpus", 1)))))
    # Flags the sweep adds: no bar (the sweep has one), no TensorBoard unless asked for, the
    # evaluation is the sweep's own (agents.evaluate), one torch thread per CPU of the point.
    quiet = [f for f in ("--no-progress",) if f in flags.actions]
    if "tensorboard" not in point.options and "--no-tensorboard" in flags.actions:
        quiet.append("--no-tensorboard")
    threads_argv = [] if "threads" in point.options else ["--threads", str(threads)]
    no_eval = [] if "eval_episodes" in point.options else ["--eval-episodes", "0"]
    return {"dir": str(sweep_dir / point.name), "point": point.to_dict(),
            "train_argv": [*flags.point_argv(point.options), *quiet, *threads_argv, *no_eval],
            "resume_argv": [*quiet, "--threads", str(threads)],
            "eval_argv": EvalFlags().protocol_argv(point.eval), "threads": threads}


def read_status(run_dir: Path) -> dict[str, Any]:
    try:
        data = json.loads((run_dir / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write_json(path: Path, obj: Any) -> None:
    from agents.checkpoint import atomic_json_save

    atomic_json_save(obj, path)


def _set_status(run_dir: Path, state: str, **extra: Any) -> dict[str, Any]:
    status = {**read_status(run_dir), "state": state, "time": time.time(), **extra}
    _write_json(run_dir / STATUS_FILE, status)
    return status


def evaluation_matches(run_dir: Path, protocol: Mapping[str, Any]) -> bool:
    """Whether ``sweep_eval.json`` exists and was made with this evaluation protocol."""
    try:
        data = json.loads((run_dir / EVAL_FILE).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("protocol") == dict(protocol)


def point_state(run_dir: Path, protocol: Mapping[str, Any]) -> str:
    """What a rerun does with a point: done, failed, evaluate, resume or new."""
    status = read_status(run_dir)
    state = status.get("state")
    if state == "done" and evaluation_matches(run_dir, protocol):
        return "done"
    if state == "failed":
        return "failed"
    if state in ("done", "trained"):
        return "evaluate"
    from agents.checkpoint import CHECKPOINT_NAME

    return "resume" if (run_dir / CHECKPOINT_NAME).is_file() else "new"


def _clear_run_files(run_dir: Path) -> None:
    """Remove a run's files that never reached a checkpoint (so that --out accepts the dir)."""
    import shutil

    from agents.train import RUN_FILES

    for name in (*RUN_FILES, EVAL_FILE, ERROR_FILE):
        path = run_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


@contextlib.contextmanager
def _redirected(path: Path) -> Iterator[None]:
    with path.open("a") as log, contextlib.redirect_stdout(log), \
            contextlib.redirect_stderr(log):
        yield


def last_step(run_dir: Path) -> int:
    """The step of the last row of ``progress.csv`` (0 without one)."""
    path = run_dir / "progress.csv"
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 4096))
            lines = f.read().decode(errors="replace").strip().splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        head = line.split(",", 1)[0]
        if head.isdigit():
            return int(head)
    return 0


def _checkpoint_step(run_dir: Path) -> int | None:
    """The env step of the run's last checkpoint (from the small policy.pt written with it)."""
    from agents.checkpoint import POLICY_FORMAT, POLICY_NAME, load_file

    try:
        return int(load_file(run_dir / POLICY_NAME, POLICY_FORMAT)["step"])
    except (ValueError, KeyError, TypeError):
        return None


def _log_tail(run_dir: Path) -> str:
    try:
        lines = (run_dir / LOG_FILE).read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


def _stop_request(exc: BaseException) -> bool:
    """Whether ``exc`` stops a point from outside rather than failing it.

    Outside training (where ``agents.train`` checkpoints on SIGINT / SIGTERM itself) a stop
    arrives as a ``KeyboardInterrupt`` (Ctrl-C, ``ray.cancel``) or, in a Ray worker, as the
    ``SystemExit`` carrying ``ray_terminate_msg`` that Ray's SIGTERM handler raises when the
    driver died or the node is stopped. Any other ``SystemExit`` is a command-line error.
    """
    return isinstance(exc, KeyboardInterrupt) or (
        isinstance(exc, SystemExit) and hasattr(exc, "ray_terminate_msg"))


def run_point(task: Mapping[str, Any]) -> dict[str, Any]:
    """Train (or resume) and evaluate one point; the outcome is in status.json.

    Returns ``{"name", "state", "error"}``: state ``done``, ``interrupted`` or ``failed``.
    Raises only Ray's own exit request, after recording the point as ``interrupted``.
    """
    run_dir = Path(task["dir"])
    run_dir.mkdir(parents=True, exist_ok=True)
    point = task["point"]
    started = time.time()
    attempts = int(read_status(run_dir).get("attempts", 0)) + 1
    try:
        os.environ.setdefault("OMP_NUM_THREADS", str(task["threads"]))
        import torch

        torch.set_num_threads(int(task["threads"]))
        _write_json(run_dir / POINT_FILE, point)
        action = point_state(run_dir, point["eval"])
        if action == "failed":  # asked to retry
            action = "resume" if (run_dir / "checkpoint.pt").is_file() else "new"
        _set_status(run_dir, "running", attempts=attempts, action=action, started=started,
                    pid=os.getpid(), host=os.uname().nodename, error=None)
        (run_dir / ERROR_FILE).unlink(missing_ok=True)
        with _redirected(run_dir / LOG_FILE):
            print(f"\n== {time.strftime('%Y-%m-%d %H:%M:%S')} attempt {attempts}: {action}",
                  flush=True)
            if action in ("new", "resume"):
                from agents.train import main as train_main

                if action == "new":
                    _clear_run_files(run_dir)
                    argv = [*task["train_argv"], "--out", str(run_dir)]
                else:
                    _set_status(run_dir, "running", resumed_from=_checkpoint_step(run_dir))
                    argv = ["--resume", str(run_dir), *task["resume_argv"]]
                code = train_main(argv)
                if code is not None and code >= 128:  # stopped by a signal: checkpointed
                    _set_status(run_dir, "interrupted", exit_code=code)
                    return {"name": point["name"], "state": "interrupted", "error": None}
                if code != 0:
                    raise RuntimeError(f"agents.train exited with code {code} (see {LOG_FILE})")
                _set_status(run_dir, "trained", train_s=time.time() - started)
            from agents.evaluate import main as evaluate_main

            out = run_dir / f".{EVAL_FILE}.raw"
            t0 = time.time()
            code = evaluate_main([str(run_dir), *task["eval_argv"], "--json", str(out)])
            if code != 0:
                raise RuntimeError(f"agents.evaluate exited with code {code} (see {LOG_FILE})")
            result = json.loads(out.read_text())
            out.unlink()
            result.update(protocol=point["eval"], point=point["name"], label=point["label"],
                          train_seed=point["seed"])
            result["run_dir"] = run_dir.name
            _write_json(run_dir / EVAL_FILE, result)
        _set_status(run_dir, "done", eval_s=time.time() - t0, finished=time.time())
        return {"name": point["name"], "state": "done", "error": None}
    except BaseException as exc:  # noqa: BLE001 - a point's failure must not stop the sweep
        if _stop_request(exc):  # resumable, not failed
            with contextlib.suppress(OSError):
                _set_status(run_dir, "interrupted", error=None)
            if isinstance(exc, SystemExit):
                raise  # Ray asked its worker to exit: let it
            return {"name": point["name"], "state": "interrupted", "error": None}
        message = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, SystemExit):  # a command-line error: its message is in the log
            message = _log_tail(run_dir) or message
        with contextlib.suppress(OSError):
            (run_dir / ERROR_FILE).write_text(traceback.format_exc())
            _set_status(run_dir, "failed", error=message)
        return {"name": point["name"], "state": "failed", "error": message}


# -- backends -----------------------------------------------------------------------------------


@dataclass
class _Worker:
    process: Any
    conn: Any
    task: int | None = None


def _worker_loop(conn: Any) -> None:
    """A local worker process: run the tasks it is sent until it gets None."""
    # agents.train turns SIGINT / SIGTERM into a checkpoint and a clean stop while it trains;
    # elsewhere (evaluation, between points) they stop the point with KeyboardInterrupt.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    while True:
        try:
            task = conn.recv()
        except (EOFError, KeyboardInterrupt):  # the driver is gone, or a stop while idle
            return
        if task is None:
            return
        conn.send(run_point(task))


class LocalBackend:
    """A pool of spawned worker processes, one point at a time each, one torch thread each.

    A worker that dies (a crash, the OOM killer) fails its point only: a new one replaces it.
    """

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp

        self.ctx = mp.get_context("spawn")
        self.size = workers
        self.workers: list[_Worker] = []

    def free(self) -> int:
        return self.size - sum(w.task is not None for w in self.workers)

    def submit(self, index: int, task: Mapping[str, Any]) -> None:
        worker = next((w for w in self.workers if w.task is None), None)
        if worker is None:
            parent, child = self.ctx.Pipe()
            process = self.ctx.Process(target=_worker_loop, args=(child,), daemon=True)
            process.start()
            child.close()
            worker = _Worker(process, parent)
            self.workers.append(worker)
        worker.conn.send(dict(task))
        worker.task = index

    def wait(self, timeout: float) -> list[tuple[int, dict[str, Any]]]:
        from multiprocessing.connection import wait

        busy = [w for w in self.workers if w.task is not None]
        if not busy:
            time.sleep(timeout)
            return []
        ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout))
        out = []
        for w in busy:
            if w.conn in ready or w.process.sentinel in ready:
                try:
                    result = w.conn.recv() if w.conn.poll() else None
                except (EOFError, OSError):
                    result = None
                if result is None:  # the process died without an answer
                    w.process.join(1)
                    self.workers.remove(w)
                    result = {"state": "failed",
                              "error": f"worker process died (exit code {w.process.exitcode})"}
                out.append((w.task, result))
                w.task = None
        return out

    def interrupt(self) -> None:
        for w in self.workers:
            if w.task is not None and w.process.is_alive():
                os.kill(w.process.pid, signal.SIGTERM)  # agents.train checkpoints and returns

    def close(self, *, force: bool = False) -> None:
        for w in self.workers:
            if force and w.process.is_alive():
                w.process.terminate()
            else:
                with contextlib.suppress(OSError):
                    w.conn.send(None)
        for w in self.workers:
            w.process.join(5)
            if w.process.is_alive():
                w.process.terminate()
                w.process.join(5)
        self.workers = []


def _ray_run_point(task: Mapping[str, Any]) -> dict[str, Any]:
    return run_point(task)


class RayBackend:
    """Ray core tasks: one task per point with its CPU / GPU request.

    Connects to ``address`` (e.g. ``auto`` or ``ray://host:10001``) or starts a local runtime
    with ``workers`` CPUs. Workers write to the run directories themselves: on a cluster the
    sweep directory must be on storage every node mounts at the same path.
    """

    def __init__(self, address: str | None, workers: int, cpus: float, gpus: float) -> None:
        try:
            import ray
        except ImportError:
            raise SpecError("--backend ray needs Ray: pip install 'smoothgym[ray]'") from None
        self.ray = ray
        self.own = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address:
                ray.init(address=address, **kwargs)
            else:
                ray.init(num_cpus=workers, **kwargs)
            self.own = True
        self.remote = ray.remote(_ray_run_point).options(num_cpus=cpus, num_gpus=gpus,
                                                          max_retries=0)
        self.refs: dict[Any, int] = {}

    def free(self) -> int:
        return 1 << 30  # Ray queues tasks by their resource requests

    def submit(self, index: int, task: Mapping[str, Any]) -> None:
        self.refs[self.remote.remote(dict(task))] = index

    def wait(self, timeout: float) -> list[tuple[int, dict[str, Any]]]:
        if not self.refs:
            time.sleep(timeout)
            return []
        ready, _ = self.ray.wait(list(self.refs), num_returns=len(self.refs), timeout=timeout)
        out = []
        for ref in ready:
            index = self.refs.pop(ref)
            try:
                result = self.ray.get(ref)
            except Exception as exc:  # noqa: BLE001 - a crashed worker, a lost node
                result = {"state": "failed", "error": f"Ray task failed: {type(exc).__name__}: "
                                                      f"{str(exc).splitlines()[0]}"}
            out.append((index, result))
        return out

    def interrupt(self) -> None:
        for ref in self.refs:
            self.ray.cancel(ref)  # a KeyboardInterrupt in the task: agents.train checkpoints

    def close(self, *, force: bool = False) -> None:
        if force:
            for ref in self.refs:
                self.ray.cancel(ref, force=True)
        if self.own:
            self.ray.shutdown()


# -- the driver ---------------------------------------------------------------------------------


@dataclass
class Outcome:
    """What a sweep run did, per point name."""

    skipped: list[str] = field(default_factory=list)
    done: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    interrupted: list[str] = field(default_factory=list)
    not_retried: list[str] = field(default_factory=list)


@contextlib.contextmanager
def _lock(sweep_dir: Path) -> Iterator[None]:
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    with (sweep_dir / LOCK_FILE).open("w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise SpecError(f"another sweep is running in {sweep_dir}") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class _Stop:
    """Counts SIGINT / SIGTERM received by the driver."""

    def __init__(self) -> None:
        self.count = 0
        self.signum: int | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        self.count += 1
        self.signum = signum


def plan(sweep: Sweep, sweep_dir: Path, *, retry_failed: bool) -> list[tuple[Point, str]]:
    """Each point with what this run does: done (skip), failed (skip), evaluate, resume, new."""
    out = []
    for p in sweep.points:
        state = point_state(sweep_dir / p.name, p.eval)
        if state == "failed" and retry_failed:
            state = "retry"
        out.append((p, state))
    return out


def run_sweep(sweep: Sweep, sweep_dir: str | os.PathLike[str], *, backend: str = "local",
              workers: int | None = None, address: str | None = None,
              retry_failed: bool = False, progress: bool = True, poll: float = 0.5,
              cpus: float | None = None, gpus: float | None = None,
              echo: Callable[[str], None] | None = None) -> Outcome:
    """Run every point of ``sweep`` that is not finished, in ``sweep_dir``."""
    from tqdm.auto import tqdm

    sweep_dir = Path(sweep_dir)
    sweep_dir.mkdir(parents=True, exist_ok=True)
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise SpecError(f"--workers must be >= 1, got {workers}")
    resources = {"cpus": sweep.resources["cpus"] if cpus is None else cpus,
                 "gpus": sweep.resources["gpus"] if gpus is None else gpus}
    outcome = Outcome()
    with _lock(sweep_dir):
        _write_json(sweep_dir / SWEEP_FILE, sweep.to_dict())
        if sweep.spec_text:
            (sweep_dir / "spec.toml").write_text(sweep.spec_text)
        todo: list[tuple[int, Point]] = []
        for p, state in plan(sweep, sweep_dir, retry_failed=retry_failed):
            if state == "done":
                outcome.skipped.append(p.name)
            elif state == "failed":
                outcome.not_retried.append(p.name)
            else:
                todo.append((p.index, p))
        if not todo:
            return outcome
        points = {p.index: p for p in sweep.points}
        tasks = {i: task_of(p, sweep_dir, resources) for i, p in todo}
        os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = \
            str(max(1, int(resources["cpus"])))
        if backend == "local":
            pool: Any = LocalBackend(min(workers, len(todo)))
        elif backend == "ray":
            pool = RayBackend(address, workers, resources["cpus"], resources["gpus"])
        else:
            raise SpecError(f"unknown backend {backend!r}; use local or ray")
        totals = {i: p.total_steps for i, p in points.items()}
        done_steps = sum(totals[i] for i in totals if i not in tasks)
        seen = {i: 0 for i in tasks}
        bar = tqdm(total=sum(totals.values()), initial=done_steps, unit="step",
                   disable=not progress, dynamic_ncols=True, desc=sweep.name, smoothing=0.05)
        write = echo or (lambda s: tqdm.write(s, file=sys.stderr))
        queue = list(tasks)
        running: set[int] = set()
        stop = _Stop()
        old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)} \
            if _main_thread() else {}
        interrupted_sent = False
        shown = ""
        try:
            while queue or running:
                if stop.count and not interrupted_sent:
                    write("stopping: running points checkpoint and stop; rerun to resume")
                    outcome.interrupted += [points[i].name for i in queue]
                    queue.clear()
                    # Ctrl-C reached the local workers too (one process group); a SIGTERM
                    # to the driver alone, or any signal with Ray, is passed on.
                    if backend == "ray" or stop.signum != signal.SIGINT:
                        pool.interrupt()
                    interrupted_sent = True
                if stop.count > 1:
                    pool.close(force=True)
                    outcome.interrupted += [points[i].name for i in running]
                    running.clear()
                    break
                while queue and pool.free() > 0:
                    i = queue.pop(0)
                    pool.submit(i, tasks[i])
                    running.add(i)
                for i, result in pool.wait(poll):
                    running.discard(i)
                    name = points[i].name
                    state = result.get("state")
                    if state == "done":
                        outcome.done.append(name)
                    elif state == "interrupted":
                        outcome.interrupted.append(name)
                    else:
                        error = result.get("error") or "unknown error"
                        outcome.failed[name] = error
                        run_dir = sweep_dir / name
                        if read_status(run_dir).get("state") != "failed":  # died silently
                            run_dir.mkdir(parents=True, exist_ok=True)
                            (run_dir / ERROR_FILE).write_text(error + "\n")
                            _set_status(run_dir, "failed", error=error)
                        write(f"failed: {name}: {error}")
                    _advance(bar, seen, i, totals[i], sweep_dir / name, final=True)
                    if state != "done":  # its remaining steps leave the estimate
                        bar.total -= totals[i] - seen[i]
                for i in running:
                    _advance(bar, seen, i, totals[i], sweep_dir / points[i].name)
                active = sum(read_status(sweep_dir / points[i].name).get("state") == "running"
                             for i in running)
                counts = (f"done {len(outcome.done) + len(outcome.skipped)}/{len(points)} "
                          f"running {active} failed "
                          f"{len(outcome.failed) + len(outcome.not_retried)}")
                if counts != shown:
                    bar.set_postfix_str(counts)
                    shown = counts
        finally:
            bar.close()
            for s, handler in old.items():
                signal.signal(s, handler)
            pool.close()
    return outcome


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _advance(bar: Any, seen: dict[int, int], i: int, total: int, run_dir: Path,
             *, final: bool = False) -> None:
    step = total if final and read_status(run_dir).get("state") == "done" else \
        min(last_step(run_dir), total)
    if step > seen[i]:
        bar.update(step - seen[i])
        seen[i] = step


# -- command line -------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.sweep",
        description="Run a grid of training runs (seeds x methods x envs x noise) from a TOML "
                    "spec, resumably, then evaluate each run; see docs/sweeps.md.")
    p.add_argument("spec", type=Path, help="the sweep spec (TOML)")
    p.add_argument("--out", type=Path, default=None,
                   help="sweep directory (runs/sweeps/<spec name>)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine; ray: Ray tasks (local)")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel points (local) or CPUs of a started Ray runtime "
                        "(default: the CPU count)")
    p.add_argument("--address", default=None,
                   help="Ray: connect to this cluster (e.g. auto) instead of starting one")
    p.add_argument("--cpus-per-task", type=float, default=None,
                   help="CPUs per point (spec [resources] cpus, else 1)")
    p.add_argument("--gpus-per-task", type=float, default=None,
                   help="Ray: GPUs per point (spec [resources] gpus, else 0)")
    p.add_argument("--retry-failed", action="store_true", help="rerun failed points too")
    p.add_argument("--dry-run", action="store_true", help="print the grid, run nothing")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar")
    return p


def format_plan(sweep: Sweep, sweep_dir: Path, rows: list[tuple[Point, str]]) -> str:
    sizes = " x ".join(f"{len(v)} {k}" for k, v in sweep.axes.items())
    counts = {s: sum(1 for _, t in rows if t == s) for s in
              ("new", "resume", "evaluate", "retry", "failed", "done")}
    lines = [f"sweep {sweep.name}: {len(rows)} points ({sizes}) in {sweep_dir}",
             "  " + ", ".join(f"{n} {s}" for s, n in counts.items() if n)]
    width = max(len(p.name) for p, _ in rows)
    for p, state in rows:
        lines.append(f"  {p.index:>4}  {state:<8}  {p.name:<{width}}  "
                     f"{p.total_steps} steps")
    flags = TrainFlags()
    lines.append("each point runs  python -m agents.train " +
                 " ".join(flags.point_argv(rows[0][0].options)) + " ...")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-sweep``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        sweep = load_spec(args.spec)
        sweep_dir = args.out or Path("runs") / "sweeps" / re.sub(r"[^\w.-]+", "-", sweep.name)
        if args.workers is not None and args.workers < 1:
            raise SpecError(f"--workers must be >= 1, got {args.workers}")
        for name in ("cpus_per_task", "gpus_per_task"):
            value = getattr(args, name)
            if value is not None and (not math.isfinite(value) or value < 0):
                raise SpecError(f"--{name.replace('_', '-')} must be >= 0, got {value}")
        if args.backend == "ray" and not args.dry_run:
            try:
                import ray  # noqa: F401
            except ImportError:
                raise SpecError("--backend ray needs Ray: pip install 'smoothgym[ray]'") \
                    from None
        if args.dry_run:
            print(format_plan(sweep, sweep_dir, plan(sweep, sweep_dir,
                                                     retry_failed=args.retry_failed)))
            return 0
        t0 = time.perf_counter()
        outcome = run_sweep(sweep, sweep_dir, backend=args.backend, workers=args.workers,
                            address=args.address, retry_failed=args.retry_failed,
                            progress=args.progress, cpus=args.cpus_per_task,
                            gpus=args.gpus_per_task)
    except SpecError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    minutes = (time.perf_counter() - t0) / 60
    print(f"sweep {sweep.name} in {sweep_dir}: {len(outcome.done)} finished now, "
          f"{len(outcome.skipped)} already finished, {len(outcome.interrupted)} interrupted, "
          f"{len(outcome.failed) + len(outcome.not_retried)} failed ({minutes:.1f} min)")
    for name, error in outcome.failed.items():
        print(f"  failed: {name}: {error}  ({sweep_dir / name / ERROR_FILE})")
    for name in outcome.not_retried:
        error = read_status(sweep_dir / name).get("error")
        print(f"  failed earlier (not retried; --retry-failed reruns it): {name}: {error}")
    if outcome.interrupted:
        print(f"  interrupted: rerun the same command to resume {len(outcome.interrupted)} "
              f"point(s)")
        return 130
    if outcome.failed or outcome.not_retried:
        return 1
    print(f"report:  python -m agents.report {sweep_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
