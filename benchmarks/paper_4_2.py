"""Paper section 4.2 (tables 2, 11, 12): SPIL on the vehicle tasks, and MPC, in the paper's layout.

The grid runs through the sweep runner (``benchmarks/sweeps/paper_4_2.toml``: SPIL, table 10,
trained with U(-0.002, 0.002), evaluated from starts on the reference); this script adds what
is specific to the paper::

    python -m agents.sweep benchmarks/sweeps/paper_4_2.toml --workers 2
    python benchmarks/paper_4_2.py mpc runs/sweeps/paper_4_2      # the MPC row (resumable)
    python benchmarks/paper_4_2.py table runs/sweeps/paper_4_2    # the tables (Markdown)

``mpc`` evaluates MPC (horizon 10, ``agents.algorithms.mpc``) from the true state, noise-free (the
paper's
MPC had no observation noise), with the sweep's evaluation protocol (episodes, seeds, start
distribution), one episode at a time into ``SWEEP_DIR/references/mpc__<env>.json``
(per-episode ``returns``, ``fluctuations``, ``lengths`` and ``reference``, as
``benchmarks/mpc_vehicle.py --json`` writes them): a rerun continues after the last finished
episode. Before the sweep has started (no ``SWEEP_DIR/sweep.json``), ``--spec`` gives the
protocol. ``table`` prints one table per task: rows = (noise level, actor), our IQM [95 % CI]
and mean ± std over seeds (``agents.analysis.stats``, as ``agents.report``) beside the paper's mean
±
std, and the MPC row when it exists (partial: with the episodes done so far). Scores per run:
means over its evaluation episodes of the episode return (sum of the rewards of one 200-step
episode) and of the fluctuation ratio (eq. 3, rad).

``ktrace`` draws LipsNet-G's global K over training (the ``k_mean`` column of each run's
``progress.csv``), one line per run, per task, prints each run's first and last K, and with
``--json`` keeps the traces (every ``--every`` env steps) so that ``ktrace --from-json``
redraws the figure without the runs (:mod:`agents.analysis.k_traces`)::

    python benchmarks/paper_4_2.py ktrace runs/sweeps/paper_4_2_lipsnet_g --out k.png --json k.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.analysis.k_traces import add_ktrace_parser, ktrace_command
from agents.analysis.paper_tables import (
    FOOTNOTE,
    Reference,
    describe,
    emit,
    missing_lines,
    protocol_args,
    read_reference,
    reference_path,
    table,
    task_sweeps,
    write_reference,
)

IDS = {"sine": "SmoothGym/VehicleSine-v0", "double_line": "SmoothGym/VehicleDoubleLine-v0"}
TASKS = {v: k for k, v in IDS.items()}
#: The tasks whose names in the paper's text differ from their keys (figure titles).
TITLES = {"double_line": "double lane change"}
#: The paper's column order (and the pilot's LipsNets trained on their unclipped output).
ACTORS = ("mlp", "lipsnet-l-env", "lipsnet-l-env unclipped", "lipsnet-g-env",
          "lipsnet-g-env unclipped")
DIGITS = {"return": 4, "fluctuation": 4}
#: Paper tables 11 / 12 (SPIL, mean +- std): task -> noise -> actor -> (return, fluctuation).
PAPER = {
    "sine": {
        1e-4: {"mlp": ("-0.062 ± 0.0001", "0.005 ± 0.0002"),
               "lipsnet-l": ("-0.066 ± 0.0001", "0.004 ± 0.0001"),
               "lipsnet-g": ("-0.068 ± 0.0001", "0.005 ± 0.0001")},
        5e-4: {"mlp": ("-0.063 ± 0.0001", "0.015 ± 0.0006"),
               "lipsnet-l": ("-0.066 ± 0.0001", "0.005 ± 0.0001"),
               "lipsnet-g": ("-0.068 ± 0.0001", "0.006 ± 0.0001")},
        1e-3: {"mlp": ("-0.067 ± 0.0005", "0.027 ± 0.0016"),
               "lipsnet-l": ("-0.066 ± 0.0001", "0.005 ± 0.0001"),
               "lipsnet-g": ("-0.068 ± 0.0001", "0.006 ± 0.0001")},
        5e-3: {"mlp": ("-0.154 ± 0.0101", "0.122 ± 0.0070"),
               "lipsnet-l": ("-0.068 ± 0.0003", "0.012 ± 0.0007"),
               "lipsnet-g": ("-0.069 ± 0.0002", "0.010 ± 0.0003")},
        1e-2: {"mlp": ("-0.366 ± 0.0322", "0.224 ± 0.0115"),
               "lipsnet-l": ("-0.072 ± 0.0009", "0.022 ± 0.0009"),
               "lipsnet-g": ("-0.072 ± 0.0006", "0.016 ± 0.0001")},
    },
    "double_line": {
        1e-4: {"mlp": ("-0.088 ± 0.0002", "0.024 ± 0.0003"),
               "lipsnet-l": ("-0.113 ± 0.0001", "0.019 ± 0.0001"),
               "lipsnet-g": ("-0.115 ± 0.0001", "0.016 ± 0.0001")},
        5e-4: {"mlp": ("-0.089 ± 0.0005", "0.032 ± 0.0008"),
               "lipsnet-l": ("-0.113 ± 0.0003", "0.019 ± 0.0001"),
               "lipsnet-g": ("-0.115 ± 0.0001", "0.016 ± 0.0001")},
        1e-3: {"mlp": ("-0.092 ± 0.0020", "0.043 ± 0.0018"),
               "lipsnet-l": ("-0.113 ± 0.0005", "0.020 ± 0.0001"),
               "lipsnet-g": ("-0.115 ± 0.0004", "0.017 ± 0.0001")},
        5e-3: {"mlp": ("-0.180 ± 0.0138", "0.137 ± 0.0094"),
               "lipsnet-l": ("-0.113 ± 0.0026", "0.026 ± 0.0005"),
               "lipsnet-g": ("-0.116 ± 0.0014", "0.021 ± 0.0004")},
        1e-2: {"mlp": ("-0.351 ± 0.0187", "0.227 ± 0.0198"),
               "lipsnet-l": ("-0.117 ± 0.0063", "0.034 ± 0.0013"),
               "lipsnet-g": ("-0.119 ± 0.0027", "0.026 ± 0.0009")},
    },
}


def paper_for(env: str) -> Callable[[str, float | None], tuple[str, str] | None]:
    task = PAPER.get(TASKS.get(env, ""), {})
    return lambda actor, noise: task.get(noise, {}).get(actor) if noise is not None else None


# -- MPC ----------------------------------------------------------------------------------------


def evaluate_mpc(env_id: str, *, episodes: int, seed: int,
                 env_kwargs: dict[str, Any] | None = None, config: Any = None,
                 result: Any = None, on_episode: Callable[[Any], None] | None = None) -> Any:
    """MPC from the true state, noise-free, on episodes ``seed + i`` (an EvalResult).

    ``result`` holds episodes already done (they are not run again: episode ``i`` starts from
    ``reset(seed=seed + i)`` and the warm start is reset per episode, so episodes are
    independent); ``on_episode(result)`` is called after each new one.
    """
    from agents.algorithms.envs import make_env
    from agents.algorithms.mpc import MPCConfig, MPCController
    from agents.runs.evaluate import EvalResult, evaluate_policy
    from smoothgym.dynamics.models import model_for_env

    result = result if result is not None else EvalResult()
    done = len(result.returns)
    if done >= episodes:
        return result
    controller = MPCController(model_for_env(make_env(env_id, make_kwargs=env_kwargs)),
                               config or MPCConfig())

    def add(new: EvalResult) -> None:
        result.returns.append(new.returns[-1])
        result.fluctuations.append(new.fluctuations[-1])
        result.lengths.append(new.lengths[-1])
        if on_episode is not None:
            on_episode(result)

    evaluate_policy(controller, env_id, episodes=episodes - done, seed=seed + done,
                    make_kwargs=env_kwargs, on_episode=add)
    return result


def mpc_protocol(protocol: dict[str, Any]) -> tuple[int, dict[str, Any]]:
    """(episodes, identity) of the MPC row under an [eval] protocol: the identity (seeds,
    start distribution) says which episodes are the same; the episode count how many."""
    args = protocol_args(protocol)
    return args.episodes, {"seed": args.seed, "env_kwargs": args.env_kwargs or {}}


def _cached_mpc(path: Path, identity: dict[str, Any], config: dict[str, Any] | None) -> Any:
    """The episodes already in ``path`` for this identity and MPC config (any config if None),
    as an EvalResult, or None."""
    from agents.runs.evaluate import EvalResult

    cached = read_reference(path)
    if cached is None or cached.get("protocol") != identity or \
            (config is not None and cached.get("config") != config):
        return None
    return EvalResult(list(cached["returns"]), list(cached["fluctuations"]),
                      list(cached["lengths"]))


def run_mpc(sweep_dir: Path, protocols: dict[str, dict[str, Any]], envs: list[str],
            config: Any = None, echo: Callable[[str], None] = print) -> None:
    """Evaluate MPC on ``envs`` into ``SWEEP_DIR/references/``, resuming finished episodes."""
    from agents.algorithms.mpc import MPCConfig

    for env in envs:
        _run_mpc_env(sweep_dir, env, protocols[env], config or MPCConfig(), echo)


def _run_mpc_env(sweep_dir: Path, env: str, protocol: dict[str, Any], config: Any,
                 echo: Callable[[str], None]) -> None:
    from agents.runs.evaluate import EvalResult

    episodes, identity = mpc_protocol(protocol)
    path = reference_path(sweep_dir, "mpc", env)
    result = _cached_mpc(path, identity, config.to_dict())
    if result is None:
        if path.exists():
            echo(f"{path}: other seeds, starts or MPC settings: starting again")
        result = EvalResult()
    if len(result.returns) >= episodes:
        echo(f"MPC on {env}: {episodes} episodes done ({path})")
        return
    t0 = time.perf_counter()

    def save(res: Any) -> None:
        write_reference(path, {"controller": "mpc", "reference": TASKS[env], "env": env,
                               "config": config.to_dict(), "protocol": identity,
                               "returns": res.returns, "fluctuations": res.fluctuations,
                               "lengths": res.lengths})
        echo(f"MPC on {env}: episode {len(res.returns)}/{episodes} return "
             f"{res.returns[-1]:.4f} fluctuation {res.fluctuations[-1]:.4f} "
             f"({time.perf_counter() - t0:.0f} s)")

    evaluate_mpc(env, episodes=episodes, seed=identity["seed"],
                 env_kwargs=identity["env_kwargs"], config=config, result=result,
                 on_episode=save)


def mpc_reference(sweep_dir: Path, env: str, protocol: dict[str, Any]) -> Reference | None:
    """The MPC row under the sweep's protocol: its first ``episodes`` episodes, or those done
    so far (None before the first)."""
    from agents.runs.evaluate import EvalResult

    episodes, identity = mpc_protocol(protocol)
    path = reference_path(sweep_dir, "mpc", env)
    done = _cached_mpc(path, identity, None)
    if done is None or not done.returns:
        return None
    n = min(episodes, len(done.returns))
    result = EvalResult(done.returns[:n], done.fluctuations[:n], done.lengths[:n])
    horizon = (read_reference(path) or {}).get("config", {}).get("horizon")
    so_far = "" if n == episodes else f"; {n} of {episodes} episodes so far"
    return Reference(f"MPC (H={horizon}, noise-free{so_far})", {"0": result.to_dict()})


# -- tables -------------------------------------------------------------------------------------


def report(sweep_dirs: list[Path]) -> str:
    """The section 4.2 tables of every sweep directory, as Markdown."""
    lines: list[str] = []
    for sweep, groups in task_sweeps(sweep_dirs, list(IDS.values())):
        lines += missing_lines(sweep)
        for group in groups:
            mpc = mpc_reference(sweep.path, group.env, sweep.protocol[group.env])
            noise = group.train_noise
            trained = f"with noise U(-{noise}, {noise})" if noise else "without noise"
            lines += [f"### SPIL on {group.env} ({TASKS[group.env]}), trained {trained}", "",
                      describe(sweep, group), "",
                      *table(sweep, group, actors=ACTORS, paper=paper_for(group.env),
                             digits=DIGITS, references=[mpc] if mpc else []), ""]
    lines += [FOOTNOTE, "", "*Paper: tables 11 and 12 (SPIL, mean ± std; table 2 repeats "
                            "some fluctuation cells). MPC: horizon 10 from the true state, "
                            "noise-free, the same evaluation starts (benchmarks/paper_4_2.py "
                            "mpc).*"]
    return "\n".join(lines) + "\n"


def _protocols(sweep_dir: Path, spec: Path | None) -> dict[str, dict[str, Any]]:
    """env -> [eval] protocol, from the sweep directory, else from ``--spec``."""
    from agents.sweep import SWEEP_FILE, load_spec

    if spec is not None:
        return {p.env: p.eval for p in load_spec(spec).points}
    path = sweep_dir / SWEEP_FILE
    if not path.is_file():
        raise ValueError(f"{sweep_dir} holds no sweep yet ({SWEEP_FILE} missing): start the "
                         f"sweep first, or give --spec benchmarks/sweeps/paper_4_2.toml")
    return {p["env"]: p["eval"] for p in json.loads(path.read_text())["points"]}


def k_title(sweep: str, env: str) -> str:
    """A ``ktrace`` panel's title: the task as the paper names it."""
    task = TASKS.get(env, env)
    return f"{TITLES.get(task, task)}: LipsNet-G's K over training"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("table", help="print the paper-format tables of sweep directories")
    t.add_argument("sweep_dirs", type=Path, nargs="+", metavar="SWEEP_DIR")
    t.add_argument("--out", type=Path, help="write the Markdown here (default: stdout)")
    m = sub.add_parser("mpc", help="evaluate MPC with a sweep's protocol (resumable)")
    m.add_argument("sweep_dir", type=Path, metavar="SWEEP_DIR")
    m.add_argument("--spec", type=Path, help="take the protocol from this spec (before the "
                                             "sweep has written SWEEP_DIR/sweep.json)")
    m.add_argument("--tasks", nargs="+", choices=sorted(IDS), default=list(IDS))
    add_ktrace_parser(sub)
    args = ap.parse_args(argv)
    try:
        if args.command == "ktrace":
            print(ktrace_command(args, k_title), end="")
            print(f"wrote {args.out}")
            return 0
        if args.command == "mpc":
            import torch

            torch.set_num_threads(1)
            protocols = _protocols(args.sweep_dir, args.spec)
            envs = [IDS[t] for t in args.tasks if IDS[t] in protocols]
            if not envs:
                raise ValueError(f"the sweep has none of the tasks {args.tasks}")
            run_mpc(args.sweep_dir, protocols, envs)
            return 0
        text = report(args.sweep_dirs)
    except ValueError as exc:
        ap.exit(2, f"{ap.prog}: error: {exc}\n")
    emit(text, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
