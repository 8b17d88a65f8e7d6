"""Cost of each smoothing method per TD3 update, as a ratio to a plain autograd TD3 update; and
with ``--agents``, per update of our TD3, SAC and PPO themselves.

    python benchmarks/method_cost.py              # batch 100, double-integrator sizes
    python benchmarks/method_cost.py --agents     # every method x agents.TD3 / SAC / PPO

``--agents``: each (algorithm, method) pair is a real agent on the double integrator (the
method's wrappers, actor and buffer fields as in training; LipsNet++ on its 20-step window);
TD3 and SAC with their default sizes and batch (100 / 256) after 1000 random steps, timed over
``agent.update(n)`` (one gradient step each: TD3's critic step, with the actor step every
second one; SAC's critic, actor and temperature step); PPO on 8 sub-envs x 32 steps with
minibatches of 64, timed over ``agent.update(rollout)`` on one collected rollout, per minibatch
step. The reward penalties and the action filter change no update (their cost is per env step,
the table below).

One "update" here is one critic step and one actor step of a lean autograd TD3 written into
this script (target policy smoothing, twin critics as one batched module, Adam), on random
replay data of the double integrator's sizes (obs 2, action 1), batch 100, actor and critics
(64, 64) ReLU as the agent's defaults. A method adds its hooks exactly where the agent calls
them (``critic_loss`` in the critic step, ``actor_loss`` after ``actions = actor(obs)``) or
replaces the actor (``make_actor``; LipsNet++ also widens the observation to its 20-step
window). The wrappers of action-penalty / action-filter cost nothing per update; their cost
per env step is measured separately on the double integrator.

Timing: process CPU time, one torch thread, the variants interleaved round by round (the
machine is shared), the median over rounds of the mean time per update. Ratios > 1 are
slower than plain TD3.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable
from types import SimpleNamespace

import torch
from torch import nn

import agents.methods as methods
from agents.methods import UpdateContext, make_method

OBS, ACT, BATCH = 2, 1, 100


def mlp(sizes: list[int], out_act: nn.Module | None = None) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


class Twin(nn.Module):
    """Two Q networks; ``(obs, act) -> (2, B, 1)`` as the agent's twin critic."""

    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.q = nn.ModuleList(mlp([obs_dim + act_dim, 64, 64, 1]) for _ in range(2))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], dim=1)
        return torch.stack([q(x) for q in self.q])


class LeanTD3:
    """A plain autograd TD3 update with the method hooks at the agent's call points."""

    def __init__(self, obs_dim: int, actor: nn.Module, hooks: list[methods.SmoothingMethod]):
        torch.manual_seed(0)
        self.actor, self.critic = actor, Twin(obs_dim, ACT)
        self.actor_t, self.critic_t = copy.deepcopy(actor), copy.deepcopy(self.critic)
        self.opt_a = torch.optim.Adam(self.actor.parameters(), lr=1e-4)
        self.opt_c = torch.optim.Adam(self.critic.parameters(), lr=1e-3)
        self.methods = hooks
        self.gen = torch.Generator().manual_seed(0)
        g = torch.Generator().manual_seed(1)
        obs = torch.randn(BATCH, obs_dim, generator=g)
        self.batch = SimpleNamespace(
            obs=obs, next_obs=obs + 0.05 * torch.randn(BATCH, obs_dim, generator=g),
            prev_obs=obs - 0.05 * torch.randn(BATCH, obs_dim, generator=g),
            actions=torch.rand(BATCH, ACT, generator=g) * 2 - 1,
            rewards=torch.randn(BATCH, 1, generator=g), terminated=torch.zeros(BATCH, 1))

    def update(self) -> None:
        b = self.batch
        with torch.no_grad():
            noise = (torch.randn(BATCH, ACT, generator=self.gen) * 0.2).clamp(-0.5, 0.5)
            a_next = (self.actor_t(b.next_obs) + noise).clamp(-1, 1)
            q_next = self.critic_t(b.next_obs, a_next).min(0)[0]
            target = b.rewards + 0.99 * (1 - b.terminated) * q_next
        loss_c = (self.critic(b.obs, b.actions) - target).square().mean(dim=(1, 2)).sum()
        ctx = UpdateContext(self.actor, self.critic, b, None, self.gen)
        for m in self.methods:
            term = m.critic_loss(ctx)
            if term is not None:
                loss_c = loss_c + term
        self.opt_c.zero_grad()
        loss_c.backward()
        self.opt_c.step()
        actions = self.actor(b.obs)
        loss_a = -self.critic(b.obs, actions)[0].mean()
        ctx = UpdateContext(self.actor, self.critic, b, actions, self.gen)
        for m in self.methods:
            term = m.actor_loss(ctx)
            if term is not None:
                loss_a = loss_a + term
        self.opt_a.zero_grad()
        loss_a.backward()
        self.opt_a.step()
        with torch.no_grad():
            for net, tgt in ((self.actor, self.actor_t), (self.critic, self.critic_t)):
                for p, pt in zip(net.parameters(), tgt.parameters(), strict=True):
                    pt.lerp_(p, 0.005)


def variants() -> dict[str, Callable[[], LeanTD3]]:
    def plain() -> LeanTD3:
        return LeanTD3(OBS, mlp([OBS, 64, 64, ACT], nn.Tanh()), [])

    def hooked(name: str) -> Callable[[], LeanTD3]:
        return lambda: LeanTD3(OBS, mlp([OBS, 64, 64, ACT], nn.Tanh()), [make_method(name)])

    def actor_method(name: str) -> Callable[[], LeanTD3]:
        def build() -> LeanTD3:
            torch.manual_seed(0)
            method = make_method(name)
            history = getattr(method, "history", 1)
            obs_dim = OBS * history
            return LeanTD3(obs_dim, method.make_actor(obs_dim, ACT, nn.Identity()), [method])
        return build

    out: dict[str, Callable[[], LeanTD3]] = {"td3 (plain)": plain}
    for name in ("caps", "l2c2", "grad-caps"):
        out[name] = hooked(name)
    for name in ("lipsnet++", "mlp-sn", "lipsnet-g", "lipsnet-l"):
        out[name] = actor_method(name)
    return out


def time_updates(agent: LeanTD3, n: int) -> float:
    t0 = time.process_time()
    for _ in range(n):
        agent.update()
    return (time.process_time() - t0) / n


def wrapper_step_cost(steps: int, rounds: int) -> dict[str, float]:
    """Median CPU microseconds per env step: the double integrator alone and wrapped."""
    import gymnasium as gym
    import numpy as np

    import smoothgym  # noqa: F401
    from smoothgym.wrappers import ActionRatePenalty, LowPassFilterAction

    builds = {
        "env alone": lambda: gym.make("SmoothGym/DoubleIntegrator-v0"),
        "+ ActionRatePenalty": lambda: ActionRatePenalty(
            gym.make("SmoothGym/DoubleIntegrator-v0"), alpha=0.1),
        "+ LowPassFilterAction": lambda: LowPassFilterAction(
            gym.make("SmoothGym/DoubleIntegrator-v0"), beta=0.5),
    }
    envs = {k: b() for k, b in builds.items()}
    actions = np.random.default_rng(0).uniform(-5, 5, (steps, 1)).astype(np.float32)
    samples: dict[str, list[float]] = {k: [] for k in envs}
    for _ in range(rounds):
        for key, env in envs.items():
            env.reset(seed=0)
            t0 = time.process_time()
            for a in actions:
                _, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    env.reset()
            samples[key].append((time.process_time() - t0) / steps * 1e6)
    return {k: statistics.median(v) for k, v in samples.items()}


AGENT_METHODS = ("none", "caps", "l2c2", "grad-caps", "lcp", "jerk", "action-penalty",
                 "jerk-penalty", "action-filter", "mlp-sn", "lipsnet-g", "lipsnet-l",
                 "lipsnet++")


def agent_timer(algo: str, method: str) -> Callable[[int], float]:
    """A function ``n -> CPU seconds per update`` of one (algorithm, method) agent."""
    from agents.algorithms import ALGORITHMS
    from agents.algorithms.envs import make_env

    agent_cls, config_cls = ALGORITHMS[algo].classes()
    specs = [] if method == "none" else methods.make_methods([method])
    env_id = "SmoothGym/DoubleIntegrator-v0"
    if algo == "ppo":
        cfg = config_cls(num_envs=8, num_steps=32, num_minibatches=4, update_epochs=1)
        agent = agent_cls(agent_cls.training_env(env_id, None, cfg, specs), "mlp", None, cfg,
                          methods=specs)
        rollout, _ = agent.collect(cfg.num_steps)
        agent.advantages(rollout, cfg.num_steps)
        agent.actor.train()

        def run(n: int) -> float:
            t0 = time.process_time()
            for _ in range(n):
                agent.update(rollout)
            return (time.process_time() - t0) / (n * cfg.num_minibatches)
        return run
    cfg = config_cls(random_steps=1000, learning_starts=1000, buffer_size=5000)
    agent = agent_cls(make_env(env_id), "mlp", None, cfg, methods=specs)
    agent.learn(1000)
    agent.actor.train()

    def run(n: int) -> float:
        t0 = time.process_time()
        agent.update(n)
        return (time.process_time() - t0) / n
    return run


def agents_table(algos: list[str], updates: int, rounds: int) -> None:
    """Median CPU ms per update of every method on every algorithm, and the ratio to none."""
    timers = {(a, m): agent_timer(a, m) for a in algos for m in AGENT_METHODS}
    for timer in timers.values():
        timer(5)  # warm up
    samples: dict[tuple[str, str], list[float]] = {k: [] for k in timers}
    for _ in range(rounds):
        for key, timer in timers.items():
            samples[key].append(timer(updates))
    med = {k: statistics.median(v) * 1e3 for k, v in samples.items()}
    print(f"agents on SmoothGym/DoubleIntegrator-v0: {rounds} interleaved rounds x {updates} "
          f"updates; median CPU ms per update (x the same algorithm without a method)")
    print("| method | " + " | ".join(algos) + " |")
    print("|---|" + "---|" * len(algos))
    for m in AGENT_METHODS:
        cells = [f"{med[a, m]:.2f} ({med[a, m] / med[a, 'none']:.2f}x)" for a in algos]
        print(f"| {m} | " + " | ".join(cells) + " |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--updates", type=int, default=100, help="updates per variant per round")
    p.add_argument("--rounds", type=int, default=7, help="interleaved rounds")
    p.add_argument("--env-steps", type=int, default=2000, help="env steps per wrapper round")
    p.add_argument("--agents", nargs="*", default=None, metavar="ALGO",
                   help="time every method on these agents (none given: td3 sac ppo)")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.agents is not None:
        agents_table(args.agents or ["td3", "sac", "ppo"], args.updates, args.rounds)
        return
    agents = {name: build() for name, build in variants().items()}
    for agent in agents.values():  # warm up (allocator, first-call dispatch)
        time_updates(agent, 10)
    samples: dict[str, list[float]] = {name: [] for name in agents}
    for _ in range(args.rounds):
        for name, agent in agents.items():
            samples[name].append(time_updates(agent, args.updates))
    base = statistics.median(samples["td3 (plain)"])
    print(f"batch {BATCH}, obs {OBS}, action {ACT}; {args.rounds} interleaved rounds x "
          f"{args.updates} updates; median CPU time per update (critic + actor step)")
    print(f"{'variant':<16} {'ms/update':>10} {'x plain TD3':>12}")
    for name, values in samples.items():
        ms = statistics.median(values) * 1e3
        print(f"{name:<16} {ms:>10.3f} {statistics.median(values) / base:>12.2f}")
    print()
    costs = wrapper_step_cost(args.env_steps, args.rounds)
    alone = costs["env alone"]
    print(f"{'env step':<24} {'us/step':>8} {'x env alone':>12}")
    for key, us in costs.items():
        print(f"{key:<24} {us:>8.2f} {us / alone:>12.2f}")


if __name__ == "__main__":
    main()
