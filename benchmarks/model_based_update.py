"""Model-based update speed: one model rollout per update against one per step.

INFADP and SPIL read the value step's targets from the rollout the policy step differentiates
(``agents.algorithms.model_based``). The baseline is the same update with each step rolling the
model
itself (the losses' default when no rollout is passed). Both run on identical agents,
interleaved in rounds, one torch thread; prints CPU seconds per update and the ratio.

    python benchmarks/model_based_update.py --updates 200 --rounds 3
"""

from __future__ import annotations

import argparse
import time

import torch

from agents.algorithms.envs import make_env
from agents.algorithms.infadp import INFADP
from agents.algorithms.model_based import ModelBasedAgent
from agents.algorithms.spil import SPIL

CASES = [("infadp", "SmoothGym/DoubleIntegrator-v0", "mlp"),
         ("spil", "SmoothGym/VehicleSine-v0", "mlp"),
         ("spil", "SmoothGym/VehicleSine-v0", "lipsnet-l-env")]


def two_rollout_update(agent: ModelBasedAgent, n: int) -> None:
    """The baseline: the value and the policy step each roll the model."""
    for _ in range(n):
        obs, state = agent.buffer.sample(agent.config.batch_size, agent.gen)
        if isinstance(agent, SPIL):
            loss_v, _, agent.p_hat = agent.value_loss_and_safety(obs, state)
            agent.critic_step(loss_v)
            w_r, w_c = agent.multiplier.update(agent.p_hat)
            agent.actor_step(agent.policy_loss(obs, state, w_r, w_c))
        else:
            agent.critic_step(agent.value_loss(obs, state)[0])
            agent.actor_step(agent.policy_loss(obs, state))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=200, help="updates per round and variant")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    if args.updates < 1 or args.rounds < 1:
        ap.error("--updates and --rounds must be >= 1")
    torch.set_num_threads(1)
    for algo, env, actor in CASES:
        cls = INFADP if algo == "infadp" else SPIL
        agents = [cls(make_env(env), actor, seed=0) for _ in range(2)]
        for a in agents:
            a.collect(a.config.learning_starts)
        fused_s = base_s = 0.0
        for _ in range(args.rounds):
            t = time.process_time()
            agents[0].update(args.updates)
            fused_s += time.process_time() - t
            t = time.process_time()
            two_rollout_update(agents[1], args.updates)
            base_s += time.process_time() - t
        n = args.updates * args.rounds
        print(f"{algo:6s} {actor:14s} one rollout {1e3 * fused_s / n:6.1f} ms/update, two "
              f"rollouts {1e3 * base_s / n:6.1f} ms/update: {base_s / fused_s:.2f}x", flush=True)


if __name__ == "__main__":
    main()
