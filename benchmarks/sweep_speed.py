"""Throughput of the sweep's local backend: N workers against running the same points serially.

    python benchmarks/sweep_speed.py                 # 8 runs of 3000 steps, 2 workers

Builds a grid of 8 equal short runs (the double integrator, the MLP actor, seeds 0..7), then
times

- serial: the 8 points one after the other in this process (``agents.sweep.run_point``, the
  function every worker runs; one torch thread), split in two halves, one before and one after
  the parallel run, so that a change of the machine's load hits both measurements alike;
- parallel: ``agents.sweep.run_sweep(..., workers=N)`` (spawned worker processes, one torch
  thread each; their start-up is included).

and prints the ratio parallel / serial (the target for 2 workers on 2 free cores: <= 0.6), the
load average before and after, and whether both produced the same evaluation results (they
must: the points are the same). It also times a pure-Python loop in one process and in N at
once: the ratio (time per pass of N concurrent loops / time of one, the ratio a perfect N-way
pool would get) says how much parallelism the machine gives right now (1/N: N free cores;
1.0: none). On a machine shared with other jobs the sweep ratio says little; rerun it when the
machine is quiet.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _burn(n: int = 10_000_000) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def machine_parallelism(workers: int) -> float:
    """Wall time of ``workers`` concurrent CPU loops over ``workers`` times one loop's."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    with ctx.Pool(workers) as pool:  # workers started before timing
        pool.map(_burn, [1000] * workers)
        t0 = time.perf_counter()
        pool.apply(_burn)
        single = time.perf_counter() - t0
        t0 = time.perf_counter()
        pool.map(_burn, [10_000_000] * workers, chunksize=1)
        many = time.perf_counter() - t0
    return many / (workers * single)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=8, help="grid points (seeds)")
    p.add_argument("--steps", type=int, default=3000, help="env steps per run")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--keep", type=Path, default=None, help="keep the sweep directories here")
    args = p.parse_args(argv)
    if args.runs < 2 or args.steps < 200 or args.workers < 1:
        p.error("--runs >= 2, --steps >= 200 and --workers >= 1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    import torch

    from agents import sweep

    torch.set_num_threads(1)
    spec = sweep.expand({
        "name": "sweep_speed",
        "grid": {"seed": list(range(args.runs))},
        "train": {"env": "SmoothGym/DoubleIntegrator-v0", "total_steps": args.steps,
                  "random_steps": 500, "buffer_size": 20_000,
                  "checkpoint_every": args.steps},
        "eval": {"episodes": 2, "obs_noise": [0.0]},
    })
    root = args.keep or Path(tempfile.mkdtemp(prefix="sweep_speed_"))
    serial_dir, parallel_dir = root / "serial", root / "parallel"
    for d in (serial_dir, parallel_dir):
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
    tasks = [sweep.task_of(pt, serial_dir, spec.resources) for pt in spec.points]
    load0 = os.getloadavg()
    raw0 = machine_parallelism(args.workers)
    print(f"{args.runs} runs x {args.steps} steps; load average {load0[0]:.2f}; "
          f"{args.workers} concurrent CPU loops / serial: {raw0:.2f}", flush=True)

    def serial(part: list[dict]) -> float:
        t0 = time.perf_counter()
        for task in part:
            result = sweep.run_point(task)
            if result["state"] != "done":
                raise RuntimeError(f"serial point failed: {result}")
        return time.perf_counter() - t0

    half = len(tasks) // 2
    t_serial = serial(tasks[:half])
    t0 = time.perf_counter()
    outcome = sweep.run_sweep(spec, parallel_dir, workers=args.workers, progress=False)
    t_parallel = time.perf_counter() - t0
    if outcome.failed:
        raise RuntimeError(f"parallel points failed: {outcome.failed}")
    t_serial += serial(tasks[half:])
    load1 = os.getloadavg()
    raw1 = machine_parallelism(args.workers)

    def results(d: Path) -> dict:
        return {pt.name: json.loads((d / pt.name / sweep.EVAL_FILE).read_text())["results"]
                for pt in spec.points}

    same = results(serial_dir) == results(parallel_dir)
    ratio = t_parallel / t_serial
    print(f"serial (one after the other, in-process): {t_serial:7.1f} s")
    print(f"local backend, {args.workers} workers:          {t_parallel:7.1f} s")
    print(f"ratio parallel / serial: {ratio:.2f}  (target for 2 workers: <= 0.60)")
    print(f"load average before / after: {load0[0]:.2f} / {load1[0]:.2f} "
          f"on {os.cpu_count()} CPUs")
    print(f"the machine now: {args.workers} concurrent pure-Python loops take "
          f"{raw0:.2f} / {raw1:.2f} (before / after) of their serial time "
          f"(1/{args.workers} = {1 / args.workers:.2f}: free cores; 1.0: no spare core)")
    print(f"same per-point results: {same}")
    if args.keep is None:
        shutil.rmtree(root)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
