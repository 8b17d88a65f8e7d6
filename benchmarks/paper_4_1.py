"""Paper section 4.1 (tables 17, 19, 20): INFADP on the double integrator, in the paper's layout.

The grid runs through the sweep runner (``benchmarks/sweeps/paper_4_1.toml``: trained with the
paper's U(-0.2, 0.2); ``paper_4_1_clean.toml``: without training noise); this script reads the
finished or partial sweep directories and prints, per training noise, one table: rows = (noise
level, actor), our IQM [95 % CI] and mean ± std over seeds (``agents.analysis.stats``, as
``agents.report``) beside the paper's mean ± std (tables 19 and 20; table 17 is the 0.2 row),
with the LQR row: the discounted LQR gain of ``benchmarks/infadp_lqr.py`` evaluated with the
sweep's own evaluation protocol (episodes, seeds, start distribution, noise levels), cached in
``SWEEP_DIR/references/lqr__DoubleIntegrator-v0.json``::

    python -m agents.sweep benchmarks/sweeps/paper_4_1.toml --workers 2
    python -m agents.sweep benchmarks/sweeps/paper_4_1_clean.toml --workers 2
    python benchmarks/paper_4_1.py runs/sweeps/paper_4_1 runs/sweeps/paper_4_1_clean > tables.md

A run's score is the mean over its evaluation episodes (return: the sum of the 200 rewards;
fluctuation: the paper's eq. 3 ratio in force units over the whole episode).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from agents.analysis.paper_tables import (
    FOOTNOTE,
    Reference,
    Sweep,
    describe,
    emit,
    load,
    missing_lines,
    protocol_args,
    read_reference,
    reference_path,
    table,
    write_reference,
)

ENV = "SmoothGym/DoubleIntegrator-v0"
ACTORS = ("mlp", "mlp-sn", "lipsnet-g-env", "lipsnet-l-env")
DIGITS = {"return": 2, "fluctuation": 3}
#: Paper tables 19 / 20 (INFADP, mean +- std): noise -> actor -> (return, fluctuation).
PAPER = {
    0.01: {"mlp": ("-51.0 ± 0.1", "0.02 ± 0.01"), "mlp-sn": ("-62.0 ± 0.1", "0.01 ± 0.01"),
           "lipsnet-g": ("-53.2 ± 0.1", "0.01 ± 0.01"),
           "lipsnet-l": ("-55.3 ± 0.1", "0.01 ± 0.01")},
    0.05: {"mlp": ("-53.5 ± 0.2", "0.11 ± 0.01"), "mlp-sn": ("-62.3 ± 0.4", "0.03 ± 0.01"),
           "lipsnet-g": ("-54.3 ± 0.3", "0.04 ± 0.01"),
           "lipsnet-l": ("-55.6 ± 0.4", "0.03 ± 0.01")},
    0.1: {"mlp": ("-59.5 ± 0.6", "0.19 ± 0.01"), "mlp-sn": ("-62.8 ± 0.7", "0.06 ± 0.01"),
          "lipsnet-g": ("-54.2 ± 0.7", "0.07 ± 0.01"),
          "lipsnet-l": ("-56.0 ± 0.6", "0.06 ± 0.01")},
    0.2: {"mlp": ("-78.4 ± 1.8", "0.34 ± 0.02"), "mlp-sn": ("-65.9 ± 1.7", "0.13 ± 0.01"),
          "lipsnet-g": ("-59.8 ± 1.1", "0.17 ± 0.01"),
          "lipsnet-l": ("-58.7 ± 1.4", "0.12 ± 0.01")},
    0.3: {"mlp": ("-103.2 ± 3.7", "0.48 ± 0.02"), "mlp-sn": ("-71.8 ± 2.3", "0.20 ± 0.01"),
          "lipsnet-g": ("-74.3 ± 2.1", "0.28 ± 0.01"),
          "lipsnet-l": ("-65.3 ± 1.6", "0.20 ± 0.01")},
}


def paper(actor: str, noise: float | None) -> tuple[str, str] | None:
    return PAPER.get(noise, {}).get(actor) if noise is not None else None


def lqr_reference(sweep: Sweep, train_noise: Any = 0.0, env: str = ENV) -> Reference:
    """The LQR controller ``a = clip(-K x)`` under the sweep's evaluation protocol (cached).

    It acts on the (noisy) observation, as the learned policies do, at every noise level of
    the protocol (``train``: the group's training noise) and from each of its start sets
    (``extra_env_kwargs``); the cache is reused while the protocol is unchanged.
    """
    from agents.algorithms.lqr import LQR
    from agents.runs.evaluate import evaluate_policy

    protocol = sweep.protocol[env]
    path = reference_path(sweep.path, "lqr", env)
    cached = read_reference(path)
    if cached is not None and cached.get("protocol") == protocol and \
            cached.get("train_noise") == train_noise:
        return Reference("LQR", cached["results"])
    args = protocol_args(protocol)
    lqr = LQR()
    results = {}
    for label, noise, kwargs in args.cells({"obs_noise": train_noise}):
        results[label] = evaluate_policy(
            lqr, env, episodes=args.episodes, obs_noise=noise, seed=args.seed,
            make_kwargs=kwargs, score_all_steps=args.score_all_steps).to_dict()
    write_reference(path, {"controller": "lqr", "gain": lqr.gain.ravel().tolist(), "env": env,
                           "protocol": protocol, "train_noise": train_noise,
                           "results": results})
    return Reference("LQR", results)


def report(sweep_dirs: list[Path], *, lqr: bool = True) -> str:
    """The section 4.1 tables of every sweep directory, as Markdown."""
    lines: list[str] = []
    for sweep_dir in sweep_dirs:
        sweep = load(sweep_dir)
        groups = [g for g in sweep.groups if g.env == ENV]
        if not groups:
            raise ValueError(f"{sweep_dir} has no point on {ENV}")
        lines += missing_lines(sweep)
        for group in groups:
            refs = [lqr_reference(sweep, group.train_noise)] if lqr else []
            noise = group.train_noise
            if noise == "paper":  # the env's paper level, U(-0.2, 0.2) on the double integrator
                noise = 0.2
            title = f"with noise U(-{noise}, {noise})" if noise else "without noise"
            algo = " / ".join(sorted(a.upper() for a in group.algos))
            lines += [f"### {algo} trained {title}", "", describe(sweep, group), "",
                      *table(sweep, group, actors=ACTORS, paper=paper, digits=DIGITS,
                             references=refs), ""]
    lines += [FOOTNOTE, "", "*Paper: tables 19 and 20 (INFADP, mean ± std); table 17 is the "
                            "0.2 row. The LQR row is the discounted LQR gain "
                            "(benchmarks/infadp_lqr.py) under the same protocol.*"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dirs", type=Path, nargs="+", metavar="SWEEP_DIR",
                    help="sweep directories of paper_4_1.toml / paper_4_1_clean.toml")
    ap.add_argument("--no-lqr", dest="lqr", action="store_false",
                    help="leave out the LQR row (otherwise evaluated once and cached)")
    ap.add_argument("--out", type=Path, help="write the Markdown here (default: stdout)")
    args = ap.parse_args(argv)
    try:
        text = report(args.sweep_dirs, lqr=args.lqr)
    except ValueError as exc:
        ap.exit(2, f"{ap.prog}: error: {exc}\n")
    emit(text, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
