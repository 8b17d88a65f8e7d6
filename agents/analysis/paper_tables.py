"""The paper's result tables from sweep directories: shared by ``benchmarks/paper_4_1.py``,
``paper_4_2.py`` and ``paper_4_3.py``.

A sweep directory (``agents.sweep``) is read with ``agents.report.load_sweep``; each cell's
scores over seeds are summarised by ``agents.analysis.stats.summarize`` (the interquartile mean
with its 95 % percentile-bootstrap CI, the range below 5 seeds, and mean ± std), exactly as
``agents.report`` does. What is specific to the paper's tables lives here: one table per env
and training noise, rows = (noise level, actor), our numbers beside the paper's mean ± std;
the same runs seed by seed (:func:`seed_table`); and reference controllers (LQR, MPC)
evaluated with the sweep's own evaluation protocol, cached as JSON under
``SWEEP_DIR/references/`` (outside the points' directories, which the sweep owns).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.analysis import stats
from agents.analysis.report import SweepData, best_row, load_sweep
from agents.runs.evaluate import EvalProtocol
from agents.sweep.state import point_results, read_sweep

REFERENCES = "references"
#: Display names of the paper's actors; an ``-env`` actor is the same LipsNet in env units.
PAPER_NAMES = {"mlp": "MLP", "mlp-sn": "MLP-SN", "lipsnet-g": "LipsNet-G",
               "lipsnet-l": "LipsNet-L"}


def paper_actor(actor: str) -> str:
    """The paper's key for one of our actors (``lipsnet-l-env`` -> ``lipsnet-l``)."""
    return actor.removesuffix("-env")


def noise_value(label: str) -> float | None:
    """The number of a noise label of the evaluation JSON (``"0.0001"``; ``"0.2 @train_space"``
    of a further start set), else None."""
    try:
        return float(label.split(" @")[0])
    except ValueError:
        return None


# -- the sweep ----------------------------------------------------------------------------------


@dataclass
class Group:
    """The points of one sweep directory on one env with one training noise."""

    env: str
    train_noise: Any
    actors: dict[str, str] = field(default_factory=dict)  # actor or variant -> the row label
    actor_of: dict[str, str] = field(default_factory=dict)  # actor or variant -> its actor
    smoothed: set[str] = field(default_factory=set)  # rows trained with a smoothing method
    steps: set[int] = field(default_factory=set)
    seeds: set[int] = field(default_factory=set)
    algos: set[str] = field(default_factory=set)  # agents.train --algo of its points


@dataclass
class Sweep:
    """A sweep directory's scores (``agents.report``) and what the paper's tables index."""

    path: Path
    data: SweepData
    groups: list[Group]
    protocol: dict[str, dict[str, Any]]  # env -> the [eval] protocol of its points

    def summary(self, group: Group, actor: str, noise: str, metric: str,
                best: bool = False) -> stats.Summary | None:
        """The cell's summary over seeds (``best``: of the runs' ``best/`` policies)."""
        row = best_row(group.actors[actor]) if best else group.actors[actor]
        sample = self.data.sample(group.env, noise, row, metric)
        return stats.summarize(sample) if sample else None


def load(sweep_dir: str | Path) -> Sweep:
    """Read a (finished or partial) sweep directory; ValueError if it holds no sweep or its
    rows are not one per (env, training noise, actor or variant)."""
    sweep_dir = Path(sweep_dir)
    data = load_sweep(sweep_dir)  # ValueError naming the directory if there is no sweep
    points = read_sweep(sweep_dir)["points"]
    groups: dict[tuple[str, str], Group] = {}
    protocol: dict[str, dict[str, Any]] = {}
    for p in points:
        opts = p["options"]
        train_noise = opts.get("obs_noise", 0)
        key = (p["env"], json.dumps(train_noise))
        g = groups.setdefault(key, Group(p["env"], train_noise))
        # a row is named by its actor, or by its variant's label (several rows per actor)
        actor = p["label"] if "variant" in p.get("axes", {}) else str(opts.get("actor", "mlp"))
        g.actor_of[actor] = str(opts.get("actor", "mlp"))
        if opts.get("method") or opts.get("methods"):
            g.smoothed.add(actor)
        if g.actors.setdefault(actor, p["label"]) != p["label"]:
            raise ValueError(
                f"{sweep_dir}: rows {g.actors[actor]!r} and {p['label']!r} are both actor "
                f"{actor} with training noise {train_noise} on {p['env']}; the paper's tables "
                f"take one row per actor (use a sweep that varies only actor, seed, env and "
                f"obs_noise)")
        g.steps.add(int(opts.get("total_steps", 0)))
        g.seeds.add(int(p["seed"]))
        g.algos.add(str(opts.get("algo", "td3")))
        protocol.setdefault(p["env"], p["eval"])
    return Sweep(sweep_dir, data, list(groups.values()), protocol)


def task_sweeps(sweep_dirs: Sequence[str | Path], envs: Sequence[str]
                ) -> list[tuple[Sweep, list[Group]]]:
    """Each sweep directory read with :func:`load`, with its groups on ``envs``; ValueError
    naming a directory that has no point on any of them."""
    out = []
    for sweep_dir in sweep_dirs:
        sweep = load(sweep_dir)
        groups = [g for g in sweep.groups if g.env in envs]
        if not groups:
            raise ValueError(f"{sweep_dir} has no point on {' or '.join(envs)}")
        out.append((sweep, groups))
    return out


def protocol_args(protocol: Mapping[str, Any]) -> EvalProtocol:
    """An [eval] protocol table as the sweep reads it (:class:`agents.runs.EvalProtocol`)."""
    from agents.sweep.spec import eval_protocol

    return eval_protocol(protocol)


# -- reference controllers ----------------------------------------------------------------------


def reference_path(sweep_dir: Path, name: str, env: str) -> Path:
    return sweep_dir / REFERENCES / f"{name}__{env.split('/')[-1]}.json"


def read_reference(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_reference(path: Path, payload: Mapping[str, Any]) -> None:
    from agents.runs.checkpoint import atomic_json_save

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_json_save(dict(payload), path)


# -- Markdown -----------------------------------------------------------------------------------

METRICS = (("return", "return"), ("fluctuation", "fluct."))


def fmt_iqm(s: stats.Summary | None, digits: int) -> str:
    if s is None:
        return "-"
    ci = f" [{s.ci_low:.{digits}f}, {s.ci_high:.{digits}f}]" if math.isfinite(s.ci_low) \
        else " [n/a]"
    return f"{s.iqm:.{digits}f}{ci}"


def fmt_mean(mean: float, std: float, digits: int) -> str:
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


@dataclass
class Reference:
    """A reference controller's row: one deterministic policy, no seeds."""

    name: str
    results: dict[str, dict[str, Any]]  # noise label -> agents.evaluate's per-level dict
    note: str = ""


def table(sweep: Sweep, group: Group, *, actors: Sequence[str],
          paper: Callable[[str, float | None], tuple[str, str] | None],
          digits: Mapping[str, int], references: Sequence[Reference] = ()) -> list[str]:
    """One paper-format table (Markdown lines): rows (noise, actor), ours beside the paper's.

    ``paper(actor, noise)`` gives the paper's (return, fluctuation) strings or None; it is
    asked for the row's own label first, then (for a row without a smoothing method) for the
    paper's name of the row's actor.
    """
    data = sweep.data
    present = [a for a in actors if a in group.actors] + \
        [a for a in group.actors if a not in actors]
    ns = {len(v) for k, v in data.scores.items() if k[0] == group.env}
    interval = "95 % CI" if ns and min(ns) >= stats.MIN_CI_N else \
        "range" if ns and max(ns) < stats.MIN_CI_N else f"95 % CI; range if n < {stats.MIN_CI_N}"
    head = "| noise | actor | n |" + "".join(
        f" {short} IQM [{interval}] | {short} mean ± std | paper {short} |"
        for _, short in METRICS)
    lines = [head, "|---" * (3 + 3 * len(METRICS)) + "|"]

    def reference_row(ref: Reference, noise: str) -> str:
        r = ref.results[noise]
        cells = [f"| {noise} | {ref.name} | {r['episodes']} ep. |"]
        for metric, _ in METRICS:
            ours = fmt_mean(r[f"{metric}_mean"], r[f"{metric}_std"], digits[metric])
            cells.append(f" - | {ours} | - |")
        return "".join(cells)

    levels = data.noise.get(group.env, [])
    lines += [reference_row(ref, noise) for ref in references for noise in ref.results
              if noise not in levels]  # e.g. the noise-free MPC
    for noise in levels:
        for actor, best in ((a, b) for a in present for b in (False, True)):
            sums = {m: sweep.summary(group, actor, noise, m, best) for m, _ in METRICS}
            if best and all(s is None for s in sums.values()):
                continue  # no best/ policies
            n = max((s.n for s in sums.values() if s is not None), default=0)
            cells = [f"| {noise} | {actor}{' (best)' if best else ''} | {n} |"]
            # a row the paper names itself (appendix tables), else its actor's row, unless a
            # smoothing method changed it
            theirs = paper(actor, noise_value(noise))
            if theirs is None and actor not in group.smoothed:
                theirs = paper(paper_actor(group.actor_of[actor]), noise_value(noise))
            for i, (metric, _) in enumerate(METRICS):
                s = sums[metric]
                ours = fmt_mean(s.mean, s.std, digits[metric]) if s else "-"
                cells.append(f" {fmt_iqm(s, digits[metric])} | {ours} | "
                             f"{theirs[i] if theirs else '-'} |")
            lines.append("".join(cells))
        lines += [reference_row(ref, noise) for ref in references if noise in ref.results]
    return lines


def seed_table(sweep: Sweep, group: Group, noise: str, *, digits: Mapping[str, int],
               best: bool = False, above: float | None = None) -> list[str]:
    """Each row's scores seed by seed at evaluation noise ``noise`` (Markdown lines).

    One column per seed, two lines per row: the run's mean return and mean fluctuation ratio
    over its episodes (the numbers the summary tables summarise), and with ``above`` a third,
    how many of its episodes returned more than ``above``: a return mean hides whether a policy
    solves some episodes or none. ``best``: the runs' ``best/`` policies. A seed without a
    result is ``-``; a row without any is left out.
    """
    seeds = sorted(group.seeds)
    lines = ["| row | seed | " + " | ".join(map(str, seeds)) + " |",
             "|---" * (2 + len(seeds)) + "|"]
    points = [] if above is None else [
        p for p in read_sweep(sweep.path)["points"] if p["env"] == group.env and
        json.dumps(p["options"].get("obs_noise", 0)) == json.dumps(group.train_noise)]
    for actor, label in group.actors.items():
        row = best_row(label) if best else label
        if not sweep.data.scores.get((group.env, noise, row, "return")):
            continue  # no run of the row has finished
        name = f"{actor}{' (best)' if best else ''}"
        for metric, title in (("return", "return"), ("fluctuation", "fluctuation ratio")):
            score = sweep.data.scores.get((group.env, noise, row, metric), {})
            cells = [f"{score[s]:.{digits[metric]}f}" if s in score else "-" for s in seeds]
            lines.append(f"| {name} | {title} | " + " | ".join(cells) + " |")
        if above is not None:
            counts = {}
            for p in (p for p in points if p["label"] == label):
                result = point_results(sweep.path / p["name"], p)
                if isinstance(result, dict):
                    scored = (result.get("best") or {}).get("results", {}) if best else \
                        result["results"]
                    if noise in scored:
                        counts[int(p["seed"])] = sum(r > above for r in scored[noise]["returns"])
            n = sweep.data.episodes.get(group.env, "?")
            lines.append(f"| {name} | episodes above {above:g} (of {n}) | " +
                         " | ".join(str(counts.get(s, "-")) for s in seeds) + " |")
    return lines


def describe(sweep: Sweep, group: Group) -> str:
    """What a table is: the sweep, env, training noise, budget, seeds and evaluation."""
    p = sweep.protocol.get(group.env, {})
    steps = ", ".join(f"{s:,}" for s in sorted(group.steps))
    kwargs = f", env kwargs `{json.dumps(p['env_kwargs'])}`" if p.get("env_kwargs") else ""
    kwargs += "".join(f"; @{k}: env kwargs `{json.dumps(v)}`"
                      for k, v in (p.get("extra_env_kwargs") or {}).items())
    return (f"`{sweep.path}` ({sweep.data.name}), {group.env}, training noise "
            f"{group.train_noise}, {steps} env steps, seeds {sorted(group.seeds)}; evaluation: "
            f"{p.get('episodes', '?')} episodes per noise level, seeds {p.get('seed', '?')}.."
            f"{kwargs}")


FOOTNOTE = ("*Ours: each run's mean over its evaluation episodes, then over seeds (n): the "
            "interquartile mean with, from 5 seeds on, its 95 % percentile bootstrap CI, and "
            "below 5 seeds the range [min, max] of the n scores (what that bootstrap gives "
            "there; not a confidence interval) (agents.analysis.stats, as agents.report), and "
            "mean ± std (population) for comparison with the paper's mean ± std. A row "
            "'(best)' scores the runs' best periodic-evaluation policies (best/), the other "
            "rows their final policies; a noise level '@NAME' is the protocol's further start "
            "set NAME. A reference controller is one deterministic policy: its cells are mean "
            "± std over its evaluation episodes (n = episodes).*")


def missing_lines(sweep: Sweep) -> list[str]:
    if not sweep.data.missing:
        return []
    states: dict[str, int] = {}
    for why in sweep.data.missing.values():
        states[why.split(":")[0]] = states.get(why.split(":")[0], 0) + 1
    shown = ", ".join(f"{n} {s}" for s, n in sorted(states.items()))
    return [f"{len(sweep.data.missing)} of {sum(len(v) for v in sweep.data.run_dirs.values())} "
            f"runs have no result yet ({shown}): left out.", ""]


def emit(text: str, out: Path | None) -> None:
    """Write the tables to ``out``, or to standard output without one."""
    if out:
        out.write_text(text)
    else:
        sys.stdout.write(text)
