"""Member env-steps per CPU-second of a population against one single run, end to end.

    python benchmarks/population_speed.py [--steps 2000] [--rounds 3] [--cases di-mlp ...]

The TD3 cases train with table 13's settings ([64, 64] networks, batch 100, 50 env steps then
50 updates per iteration; the actor of the case), the INFADP cases with table 9's (batch 64,
8 env steps then 1 update per iteration, one prediction step; the double integrator's
hyperparameter table where table 9 is silent: value and policy steps on alternate updates),
each as one single run (the agent's own ``learn``) and as populations of N members
(:data:`agents.runs.population.POPULATIONS`: ``TD3Population``, ``INFADPPopulation``; seeds
0..N-1): first 1000 warm-up steps per member (TD3: random actions; INFADP: the untrained
policy, as table 9 has no random steps; no updates), then ``--steps`` timed env steps per
member with updates, collection and updates included. Rounds are interleaved (single, N = 5,
N = 10, ... of one case, then the next round) so that load on a shared machine hits all alike;
the table gives each one's median member env-steps per CPU second of this process
(``time.process_time``, one torch thread: the work done) and its ratio to the single run's.

The last column is the limit batching can reach on this CPU, estimated from a population of
``--limit-n`` (40) members: its cost per member step is what stays when the fixed per-call
overhead is shared by many (the arithmetic, the env steps and the per-member Python), so
``single / (population of 40 / 40)`` bounds what any N can give; the closer a ratio is to it,
the less overhead is left.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch

from agents.runs import make_run_config
from agents.runs.lifecycle import make_agent
from agents.runs.population import POPULATIONS

WARMUP = 1000


@dataclass(frozen=True)
class Case:
    name: str
    env: str
    actor: str
    sizes: tuple[int, ...]  # population sizes compared with the single run
    algo: str = "td3"


CASES = {
    "di-mlp": Case("DoubleIntegrator, MLP", "SmoothGym/DoubleIntegrator-v0", "mlp", (5, 10)),
    "di-lipsnet-l": Case("DoubleIntegrator, LipsNet-L", "SmoothGym/DoubleIntegrator-v0",
                         "lipsnet-l", (10,)),
    "cartpole-mlp": Case("CartpoleSwingup, MLP", "SmoothGym/CartpoleSwingup-v0", "mlp", (10,)),
    "infadp-di-mlp": Case("INFADP, DoubleIntegrator, MLP", "SmoothGym/DoubleIntegrator-v0",
                          "mlp", (10,), "infadp"),
    "infadp-di-lipsnet-l-env": Case("INFADP, DoubleIntegrator, LipsNet-L (env units)",
                                    "SmoothGym/DoubleIntegrator-v0", "lipsnet-l-env", (10,),
                                    "infadp"),
}


def _members(case: Case, n: int) -> list:
    warmup = {"learning_starts": WARMUP, **({"random_steps": WARMUP} if case.algo == "td3"
                                            else {})}
    configs = [make_run_config({"env": case.env, "algo": case.algo, "actor": case.actor,
                                "seed": s, **warmup}) for s in range(n)]
    return [make_agent(c) for c in configs]


def _timed(fn: Callable[[], object]) -> float:
    c0 = time.process_time()
    fn()
    return time.process_time() - c0


def member_rate(case: Case, n: int, steps: int) -> float:
    """Member env steps per CPU second: a single run for ``n == 0``, else a population of n."""
    members = _members(case, max(n, 1))
    learner = members[0] if n == 0 else POPULATIONS[case.algo][0](members)
    learner.learn(WARMUP)
    seconds = _timed(lambda: learner.learn(WARMUP + steps))
    return max(n, 1) * steps / seconds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000, help="timed env steps per member")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--limit-n", type=int, default=40,
                   help="the large population whose cost per member estimates the limit")
    p.add_argument("--limit-steps", type=int, default=500)
    p.add_argument("--cases", nargs="+", choices=sorted(CASES), default=sorted(CASES))
    args = p.parse_args()
    torch.set_num_threads(1)
    rates: dict[tuple[str, int], list[float]] = {}
    for r in range(args.rounds):
        for key in args.cases:
            case = CASES[key]
            for n in (0, *case.sizes):
                rates.setdefault((key, n), []).append(member_rate(case, n, args.steps))
            print(f"round {r + 1}/{args.rounds} {case.name}: " + ", ".join(
                f"{'single' if n == 0 else f'N={n}'} {rates[(key, n)][-1]:.0f}"
                for n in (0, *case.sizes)), flush=True)
    limits = {key: member_rate(CASES[key], args.limit_n, args.limit_steps)
              for key in args.cases}
    print(f"\nTD3 (table 13), INFADP (table 9): median of {args.rounds} interleaved rounds, "
          f"member env steps per CPU second ({args.steps} timed steps per member after "
          f"{WARMUP} warm-up steps; torch {torch.__version__}, one thread)\n")
    print("| case | N | member steps / CPU s | x single | limit (N = "
          f"{args.limit_n}) |")
    print("|---|---|---|---|---|")
    for key in args.cases:
        case = CASES[key]
        single = statistics.median(rates[(key, 0)])
        limit = limits[key] / single
        print(f"| {case.name} | single | {single:.0f} | 1.00 | {limit:.2f} |")
        for n in case.sizes:
            rate = statistics.median(rates[(key, n)])
            print(f"| {case.name} | {n} | {rate:.0f} | {rate / single:.2f} | {limit:.2f} |")


if __name__ == "__main__":
    main()
