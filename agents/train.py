"""Command line: ``python -m agents.train`` (console script ``smoothgym-train``).

    python -m agents.train --env SmoothGym/DoubleIntegrator-v0 --actor lipsnet-l \\
        --total-steps 30000 --random-steps 5000 --out runs/di-lipsnet

A thin shell over the run API (:mod:`agents.runs`): the flags are the run options
(:mod:`agents.runs.options`, one per :class:`~agents.runs.config.RunConfig` field, algorithm
config field and actor option), resolved by :func:`~agents.runs.options.resolve_run`
(defaults < the env's table in ``agents/hyperparams/<algo>.toml`` or ``--hyperparams FILE`` <
``--config FILE`` < the flags given), then trained by
:func:`~agents.runs.lifecycle.train_run`, or continued by
:func:`~agents.runs.lifecycle.resume_run` with ``--resume OUT``. Prints return and fluctuation
side by side at the end. Every argument and output path is checked before any work starts: a
bad one exits with status 2 and one line naming it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
from collections.abc import Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import agents.methods  # noqa: F401  (registers the built-in smoothing methods)
from agents.algorithms import ALGORITHMS
from agents.algorithms.envs import describe_scoring
from agents.methods import method_class, method_names
from agents.networks.actors import actor_names
from agents.runs.config import ALGO_KEYS
from agents.runs.evaluate import constant_action_note, format_table, noise_label
from agents.runs.hyperparams import read_tables
from agents.runs.lifecycle import RunFailed, resume_run, train_run
from agents.runs.options import (
    add_run_arguments,
    canonical_cli_options,
    env_hyperparams,
    option_table,
    options_from_mapping,
    read_config_file,
    resolve_run,
)
from agents.runs.population import resume_population, train_population

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The flags: every run option (:mod:`agents.runs.options`), plus run handling."""
    import agents.algorithms.model_based  # noqa: F401  (registers the env-unit actors)

    p = argparse.ArgumentParser(
        prog="python -m agents.train", argument_default=argparse.SUPPRESS,
        description="Train TD3 (or the model-based INFADP / SPIL, --algo) with a smooth actor "
                    "and report return and action fluctuation.")
    run = p.add_argument_group("run")
    groups = {
        "run": run, "process": run,
        "algo": p.add_argument_group(
            "algorithm hyperparameters (defaults: td3 paper table 13, infadp table 9, spil "
            "table 10; a flag applies only to the algorithms its help names)"),
        "actor": p.add_argument_group(
            "actor options (defaults: the actor's, then the env's preset)"),
    }
    add_run_arguments(p, groups, actors=actor_names())
    run.add_argument("--list-methods", action="store_true", dest="list_methods",
                     help="list the smoothing methods, their papers and options, and exit")
    run.add_argument("--list-hyperparams", action="store_true", dest="list_hyperparams",
                     help="list the env ids of the hyperparameter file (--hyperparams, default "
                          "the shipped file of --algo) and exit; with --env, print that env's "
                          "table for --actor as TOML (a [train] table or --config file)")
    run.add_argument("--out", type=Path, help="run directory (default: runs/<env>__<actor>"
                                              "__s<seed>__<time>); must not hold a run already")
    run.add_argument("--overwrite", action="store_true", dest="overwrite",
                     help="replace the run files already in --out (a stopped or unwanted run)")
    run.add_argument("--seeds", type=int, nargs="+", metavar="SEED",
                     help="train one run per seed as one population (one process, batched "
                          "networks: docs/populations.md); run i goes to OUT/s<seed>")
    run.add_argument("--member-options", type=parse_members, metavar="JSON",
                     help="with --seeds: a JSON list of option tables, one per seed, for the "
                          "options the members may differ in (e.g. '[{\"actor_lr\": 1e-3}, "
                          "{\"actor_lr\": 3e-4}]')")
    run.add_argument("--resume", type=Path, nargs="+", metavar="OUT",
                     help="continue the run in OUT from its last checkpoint (from step 0 if it "
                          "stopped before the first one)")
    run.add_argument("--config", type=Path, metavar="FILE", dest="config_file",
                     help="read the run configuration from FILE (a config.json or a TOML file "
                          "with the same keys); flags given here override it")
    return p


def list_methods() -> str:
    """The registered smoothing methods: name, paper, options with their defaults."""
    lines = []
    for name in method_names():
        cls = method_class(name)
        opts = ", ".join(f"{f.name}={f.default!r}" for f in fields(cls)
                         if f.default is not dataclasses.MISSING) or "no options"
        lines.append(f"{name:<16} {cls.paper}\n{'':<16} options: {opts}")
    return "\n".join(lines) if lines else "no smoothing methods registered"


def list_hyperparams(algo: str = "td3", spec: str | Path | None = None,
                       env: str | None = None, actor: str | None = None) -> str:
    """``--list-hyperparams``: the file's env ids, each with its keys and source; with
    ``env``, that env's table for ``actor`` as TOML in the run options' keys (a table that
    works as a sweep's ``[train]`` or a ``--config`` file), with the algorithm's defaults
    for the keys it does not set shown as comments."""
    label, tables = read_tables(spec, algo)
    if not tables:
        return f"no hyperparameter file for --algo {algo}" if spec is None else \
            f"--hyperparams {spec}: no table"
    if env is None:
        lines = [f"# {label}: {len(tables)} env ids (--list-hyperparams --env ID [--actor "
                 f"NAME] shows one table)"]
        for name, table in tables.items():
            keys = [*table["options"], *(f"actors.{a}" for a in table["actors"])]
            lines.append(f"{name}: {', '.join(keys) or '(the defaults)'}")
            if table["source"]:
                lines.append(f"    {table['source']}")
        return "\n".join(lines)
    if env not in tables:
        raise ValueError(f"--hyperparams {label} has no table for {env}; its env ids: "
                         f"{', '.join(tables)}")
    table = env_hyperparams(env, algo, spec)
    assert table is not None
    actor = actor or "mlp"
    raw = {**tables[env]["options"], **tables[env]["actors"].get(actor, {})}
    lines = [f"# {env}, --algo {algo}, --actor {actor}: {table.describe()}"]
    lines += [f"{key} = {json.dumps(value)}" for key, value in raw.items()]
    defaults = ALGORITHMS[algo].classes()[1]().to_dict()
    shown = {option_table()[k].dest for k in raw if k in option_table()}
    rest = [f"# {ALGO_KEYS.get(k, k)} = {json.dumps(v)}" for k, v in defaults.items()
            if k not in shown]
    if rest:
        lines += [f"# the other {algo} values: the defaults", *rest]
    return "\n".join(lines)


def _print_result(result: Any) -> int:
    run = result.config
    if result.stopped_by is not None:
        name = signal.Signals(result.stopped_by).name
        if result.aborted:
            kept = ("no checkpoint was written yet" if result.checkpoint_step is None else
                    f"the last checkpoint (step {result.checkpoint_step}) is kept")
            print(f"\naborted by a second {name} at step {result.step}, before its "
                  f"checkpoint: {kept}; continue with  python -m agents.train --resume "
                  f"{result.run_dir}", file=sys.stderr)
        else:
            print(f"\ninterrupted by {name} at step {result.step}: checkpoint saved; "
                  f"continue with  python -m agents.train --resume {result.run_dir}",
                  file=sys.stderr)
        return 128 + result.stopped_by
    if result.evaluation is not None:
        ev = result.evaluation
        print(format_table([(noise_label(run.obs_noise), ev)],
                           f"deterministic evaluation, {len(ev.returns)} episodes, "
                           f"{describe_scoring(run.env, run.score_all_steps)}"
                           + (f", env kwargs {json.dumps(run.evaluation_env_kwargs)}"
                              if run.evaluation_env_kwargs else "") + ":"))
        note = constant_action_note([ev])
        if note:
            print(note)
        if not math.isfinite(ev.return_mean):
            return 1
    return 0


def _options(given: Mapping[str, Any]) -> dict[str, Any]:
    """The canonical run options of the parsed flags, under a ``--config`` file's."""
    given = canonical_cli_options(given)
    if "config_file" in given and "resume" not in given:
        given = {**read_config_file(Path(given["config_file"])),
                 **{k: v for k, v in given.items() if k != "config_file"}}
    return given


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-train``); returns the exit code."""
    parser = build_parser()
    given = vars(parser.parse_args(argv))
    if given.pop("list_methods", False):
        print(list_methods())
        return 0
    if given.pop("list_hyperparams", False):
        try:
            print(list_hyperparams(given.get("algo", "td3"), given.get("hyperparams"),
                                     given.get("env"), given.get("actor")))
        except ValueError as exc:
            parser.exit(2, f"{parser.prog}: error: {exc}\n")
        return 0
    process = {"progress": given.pop("progress", True),
               "tensorboard": given.pop("tensorboard", True),
               "threads": given.pop("threads", 1), "echo": print,
               "track": given.pop("track", None)}
    try:
        if process["threads"] < 1:
            raise ValueError(f"--threads must be >= 1, got {process['threads']}")
        given = _options(given)
        if "resume" in given:
            outs = given.pop("resume")
            if given.pop("overwrite", False):
                raise ValueError(f"--resume {' '.join(map(str, outs))} continues the runs there "
                                 f"and --overwrite replaces them: give one of them")
            if "out" in given and (len(outs) > 1 or
                                   Path(given["out"]).resolve() != Path(outs[0]).resolve()):
                raise ValueError("--resume OUT continues the run in OUT; do not also give "
                                 "another --out")
            given.pop("out", None)
            results = resume_population(outs, given, **process) if len(outs) > 1 else \
                [resume_run(outs[0], given, **process)]
        elif "seeds" in given:
            results = _population(given, process)
        else:
            out = given.pop("out", None)
            overwrite = bool(given.pop("overwrite", False))
            results = [train_run(resolve_run(given), out, overwrite=overwrite, **process)]
    except (ValueError, TypeError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    except KeyError as exc:  # a run configuration without a required entry
        parser.exit(2, f"{parser.prog}: error: the run configuration lacks {exc}\n")
    except RunFailed as exc:  # diverged, or a checkpoint could not be written
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 1
    codes = []
    for r in results:
        if len(results) > 1:
            print(f"\n{r.run_dir} (seed {r.config.seed}):")
        codes.append(_print_result(r))
    return max(codes)


def parse_members(text: str) -> list[dict[str, Any]]:
    """``--member-options``: a JSON list of option tables."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not valid JSON ({exc.msg})") from None
    if not (isinstance(value, list) and all(isinstance(v, dict) for v in value)):
        raise argparse.ArgumentTypeError(f"expected a JSON list of option tables, got {text!r}")
    return value


def _population(given: dict[str, Any], process: dict[str, Any]) -> list[Any]:
    """``--seeds``: one run per seed (with its ``--member-options``), as one population."""
    seeds = given.pop("seeds")
    members = given.pop("member_options", None) or [{}] * len(seeds)
    if len(members) != len(seeds):
        raise ValueError(f"--member-options has {len(members)} tables for {len(seeds)} "
                         f"--seeds")
    if "seed" in given:
        raise ValueError("--seeds gives each run its seed; do not also give --seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds repeats a seed: {seeds}")
    base = given.pop("out", None)
    overwrite = bool(given.pop("overwrite", False))
    root = Path(base) if base is not None else Path("runs") / (
        f"{str(given.get('env', 'run')).replace('/', '-')}__{given.get('actor', 'mlp')}"
        f"__population")
    configs = []
    for seed, member in zip(seeds, members, strict=True):
        extra = options_from_mapping(member, f"--member-options[{len(configs)}]")
        configs.append(resolve_run({**given, **extra, "seed": seed}))
    return train_population(configs, [root / f"s{seed}" for seed in seeds],
                            overwrite=overwrite, **process)


if __name__ == "__main__":
    sys.exit(main())
