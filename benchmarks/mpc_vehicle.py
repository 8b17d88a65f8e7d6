"""MPC (horizon 10) on the vehicle tasks: constraint satisfaction and distance to optimal.

Runs ``--episodes`` episodes of the sine (or double lane) task in lockstep, the MPC solving one
batched problem per step from the true states (the paper's MPC saw no observation noise), and
prints the largest |delta_rho| over every step of every episode, the mean return and action
fluctuation. Then, at the states visited, it compares the cost of the plans the controller
used with a much longer solve from several starts (``--check-iterations`` L-BFGS iterations
from the zero plan, the used plan and two random plans): the relative gap says how close to
optimal the per-step solution is. One torch thread.

    python benchmarks/mpc_vehicle.py --reference sine --episodes 5
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import smoothgym  # noqa: F401  (registers the envs)
from agents.algorithms.mpc import MPCConfig, MPCController
from agents.runs.evaluate import Step, evaluate_policy
from smoothgym.dynamics.models import model_for_env

IDS = {"sine": "SmoothGym/VehicleSine-v0", "double_line": "SmoothGym/VehicleDoubleLine-v0"}


class CheckedMPC(MPCController):
    """MPC that, every ``check_every`` steps, compares the cost of each plan it used with a
    ``check_iterations``-iteration solve from four starts (the zero plan, the used plan, two
    random plans): the relative gaps say how close to optimal the per-step solution is."""

    def __init__(self, model: Any, config: MPCConfig, check_every: int,
                 check_iterations: int) -> None:
        super().__init__(model, config)
        self.check_every, self.check_iterations = check_every, check_iterations
        self.gaps: list[float] = []
        self.steps = 0

    def act(self, obs: np.ndarray, info: Any) -> np.ndarray:
        action = super().act(obs, info)
        if self.steps % self.check_every == 0:
            self._check(torch.as_tensor(np.atleast_2d(self.last_states)),
                        self.mpc.last_plan.clone())
        self.steps += 1
        return action

    def _check(self, x: torch.Tensor, z_used: torch.Tensor) -> None:
        mpc = self.mpc
        for j in range(len(x)):
            used = float(mpc.cost(x[j : j + 1], z_used[j : j + 1]))
            starts = [torch.zeros_like(z_used[j : j + 1]), z_used[j : j + 1],
                      torch.randn_like(z_used[j : j + 1]), torch.randn_like(z_used[j : j + 1])]
            costs = []
            for z0 in starts:
                mpc.solve(x[j : j + 1], z0, self.check_iterations)
                costs.append(mpc.last_cost)
            best = min(costs)
            self.gaps.append((used - best) / max(abs(best), 1e-12))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", choices=sorted(IDS), default="sine")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=10_000)
    ap.add_argument("--iterations", type=int, default=MPCConfig.iterations)
    ap.add_argument("--init-errors", type=float, nargs=4, default=[0.0, 0.0, 0.0, 0.0],
                    metavar=("DRHO", "DALPHA", "V", "W"),
                    help="half-widths of the uniform start errors (0: start on the reference)")
    ap.add_argument("--check-every", type=int, default=20, help="steps between optimality checks")
    ap.add_argument("--check-iterations", type=int, default=300)
    ap.add_argument("--json", help="write the numbers here")
    args = ap.parse_args()
    torch.set_num_threads(1)

    env_id = IDS[args.reference]
    model = model_for_env(gym.make(env_id))
    cfg = MPCConfig(iterations=args.iterations)
    controller = CheckedMPC(model, cfg, args.check_every, args.check_iterations)
    max_drho = [0.0]

    def track(step: Step) -> None:  # the largest |delta_rho| of every state visited
        max_drho[0] = max(max_drho[0], abs(float(step.obs[0])))

    t0 = time.perf_counter()
    result = evaluate_policy(controller, env_id, episodes=args.episodes, seed=args.seed,
                             make_kwargs={"init_errors": tuple(args.init_errors)},
                             lockstep=True, on_step=track)
    returns, flucts, gaps, max_drho = (np.asarray(result.returns), result.fluctuations,
                                       controller.gaps, max_drho[0])
    elapsed = time.perf_counter() - t0
    ok = max_drho < 0.1
    print(f"MPC horizon {cfg.horizon}, {cfg.iterations} L-BFGS iterations per step, "
          f"{args.episodes} episodes of {args.reference} (starts: errors U(+-{args.init_errors}), "
          f"seeds {args.seed}..): {elapsed:.0f} s")
    print(f"max |delta_rho| over all steps: {max_drho:.4f} m "
          f"({'satisfies' if ok else 'VIOLATES'} |delta_rho| < 0.1 m on every step)")
    print(f"return {np.mean(returns):.4f} +- {np.std(returns):.4f}; fluctuation "
          f"{np.mean(flucts):.4f} +- {np.std(flucts):.4f}")
    print(f"optimality: {len(gaps)} checked states; relative cost gap to a "
          f"{args.check_iterations}-iteration, 4-start solve: median {np.median(gaps):.2e}, "
          f"max {np.max(gaps):.2e}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"max_abs_drho": max_drho, "returns": returns.tolist(),
                       "fluctuations": flucts, "gaps": gaps, "config": cfg.to_dict(),
                       "reference": args.reference, "init_errors": args.init_errors,
                       "seed": args.seed}, f, indent=1)


if __name__ == "__main__":
    main()
