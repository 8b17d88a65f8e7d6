"""Populations (agents.algorithms.population, agents.runs.population): N TD3 runs trained as
one batched computation are N independent runs: a population of one is the single run bit for
bit, a member does not depend on the others, a population reproduces itself and resumes
exactly after a kill, and every member writes a single run's directory."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from agents import TD3, TD3Config, make_env
from agents.algorithms.population import PopulationError, TD3Population
from agents.methods import make_methods
from agents.runs import evaluate_run, make_run_config
from agents.runs.checkpoint import CHECKPOINT_FORMAT, load_file
from agents.runs.population import resume_population, train_population
from agents.train import main as train_main

REPO = Path(__file__).resolve().parents[1]
DI = "SmoothGym/DoubleIntegrator-v0"
SMALL = {"random_steps": 150, "learning_starts": 150, "buffer_size": 3000}


def members(seeds: list[int], actor: str = "mlp", methods: tuple[str, ...] = (),
            **config: float) -> list[TD3]:
    cfg = TD3Config(**SMALL, **config)
    return [TD3(make_env(DI), actor, {"hidden_sizes": (16, 16)}, cfg, seed=s,
                methods=make_methods(list(methods))) for s in seeds]


def state(agent: TD3) -> list[torch.Tensor]:
    return [t.detach().clone() for t in (*agent.actor.parameters(), *agent.critic.parameters(),
                                         *agent.actor_target.parameters(),
                                         *agent.actor.buffers(), *agent.actor_target.buffers())
            ] + \
        [agent.buffer.data[: len(agent.buffer)].clone()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return len(a) == len(b) and all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize(("actor", "methods"), [
    ("mlp", ()), *(pytest.param(a, m, marks=pytest.mark.slow) for a, m in [
        ("lipsnet-l", ()), ("lipsnet-g", ("caps",)), ("lipsnet-l", ("l2c2",)),
        ("mlp", ("grad-caps", "action-filter"))]),
])
def test_a_population_of_one_is_the_single_run_bit_for_bit(actor: str,
                                                           methods: tuple[str, ...]) -> None:
    single = members([5], actor, methods)[0].learn(1200)
    pop = TD3Population(members([5], actor, methods)).learn(1200)
    assert same(state(single), state(pop.members[0]))
    assert pop.members[0].n_updates == single.n_updates == 1100  # from step 150, 50 per 50


@pytest.mark.slow
def test_a_member_does_not_depend_on_the_others() -> None:
    """Changing member 1's seed and learning rates leaves member 0 unchanged, bit for bit."""
    a = TD3Population(members([3, 4], "lipsnet-l", ("caps",))).learn(500)
    other = [*members([3], "lipsnet-l", ("caps",)),
             *members([9], "lipsnet-l", ("caps",), actor_lr=3e-4, exploration_noise=0.2)]
    b = TD3Population(other).learn(500)
    assert same(state(a.members[0]), state(b.members[0]))
    assert not same(state(a.members[1]), state(b.members[1]))
    again = TD3Population(members([3, 4], "lipsnet-l", ("caps",))).learn(500)
    assert all(same(state(x), state(y)) for x, y in zip(a.members, again.members,
                                                          strict=True))  # reproducible


def test_a_spectral_norm_population_of_one_is_the_single_run_to_rounding() -> None:
    """MLP-SN: not bit for bit (the first layer's weight gradient, through the stacked
    parametrised weights, rounds differently by about 1e-8), equal to rounding after 100
    updates, the power-iteration vectors included."""
    single = members([5], "mlp-sn")[0].learn(250)
    pop = TD3Population(members([5], "mlp-sn")).learn(250)
    assert pop.members[0].n_updates == single.n_updates == 150
    for x, y in zip(state(single)[:-1], state(pop.members[0])[:-1], strict=True):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-6)


def test_spectral_norm_members_iterate_their_own_vectors() -> None:
    """MLP-SN's power iteration (in place, in every training call: not mappable by vmap)
    runs per member: member 0 is the same beside another seed, and its vectors moved."""
    fresh = members([3], "mlp-sn")[0]
    a = TD3Population(members([3, 4], "mlp-sn", ("caps",))).learn(400)
    b = TD3Population([*members([3], "mlp-sn", ("caps",)),
                       *members([8], "mlp-sn", ("caps",), actor_lr=3e-4)]).learn(400)
    assert same(state(a.members[0]), state(b.members[0]))
    assert not same(state(a.members[1]), state(b.members[1]))
    after = dict(a.members[0].actor.named_buffers())
    for name, before in fresh.actor.named_buffers():
        # u and v move (but a unit vector of one entry: the last layer's u), the scales stay
        moves = name.endswith(("_u", "_v")) and before.numel() > 1
        assert torch.equal(before, after[name]) is not moves, name


def test_per_member_learning_rates_are_each_members_own() -> None:
    """A member at its own rates follows the single run at those rates (two members' batched
    kernels round differently from one's: to float precision, over a few updates)."""
    single = members([2], actor_lr=3e-4, critic_lr=5e-4)[0]
    pop_members = members([2, 7])
    pop_members[0] = members([2], actor_lr=3e-4, critic_lr=5e-4)[0]
    pop = TD3Population(pop_members)
    single.learn(170)  # 20 updates
    pop.learn(170)
    for x, y in zip(state(single)[:-1], state(pop.members[0])[:-1], strict=True):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-6)


def test_members_that_cannot_share_a_population_are_named() -> None:
    with pytest.raises(PopulationError, match="batch_size"):
        TD3Population([*members([0]), *members([1], batch_size=50)])
    with pytest.raises(PopulationError, match="actor"):
        TD3Population([*members([0], "mlp"), *members([1], "lipsnet-l")])
    with pytest.raises(PopulationError, match="methods"):
        TD3Population([*members([0]), *members([1], "mlp", ("caps",))])
    configs = [make_run_config({"env": DI, "actor": a, "seed": s})
               for a, s in (("mlp", 0), ("mlp-sn", 1))]
    with pytest.raises(PopulationError, match="actor"):
        train_population(configs, ["a", "b"])


def test_every_member_writes_a_single_runs_directory(tmp_path: Path) -> None:
    out = tmp_path / "pop"
    assert train_main(["--env", DI, "--actor", "lipsnet-l", "--seeds", "0", "1",
                       "--member-options", '[{"actor_lr": 1e-3}, {"actor_lr": 5e-4}]',
                       "--total-steps", "400", "--random-steps", "150", "--learning-starts",
                       "150", "--buffer-size", "2000", "--checkpoint-every", "200",
                       "--eval-episodes", "1", "--out", str(out), "--no-progress",
                       "--no-tensorboard"]) == 0
    for seed, lr in ((0, 1e-3), (1, 5e-4)):
        run_dir = out / f"s{seed}"
        config = json.loads((run_dir / "config.json").read_text())
        assert (config["seed"], config["td3"]["actor_lr"]) == (seed, lr)
        assert json.loads((run_dir / "evaluation.json").read_text())["step"] == 400
        assert evaluate_run(run_dir).rows[0][1].returns  # agents.evaluate reads a member
        import csv

        rows = list(csv.DictReader((run_dir / "progress.csv").open()))
        steps = [int(r["step"]) for r in rows]  # one row per finished episode, in order
        assert steps and steps == sorted(steps) and steps[-1] <= 400
        assert sum(int(r["length"]) for r in rows) == steps[-1]
    # a member's checkpoint is a single run's: it resumes on its own
    assert train_main(["--resume", str(out / "s1"), "--total-steps", "600", "--no-progress",
                       "--no-tensorboard"]) == 0


def _population_script(root: Path, total: int) -> str:
    return (
        "import torch\n"
        "from agents.runs import make_run_config\n"
        "from agents.runs.population import train_population\n"
        "torch.set_num_threads(1)\n"
        f"configs = [make_run_config({{'env': '{DI}', 'actor': 'lipsnet-l', 'seed': s, "
        f"'total_steps': {total}, 'random_steps': 150, 'learning_starts': 150, "
        f"'buffer_size': 2000, 'checkpoint_every': 100, 'eval_episodes': 0, "
        f"'actor_hidden': [16, 16], 'method': ['caps']}}) for s in (0, 1, 2)]\n"
        f"train_population(configs, ['{root}/s0', '{root}/s1', '{root}/s2'], "
        f"progress=False, tensorboard=False)\n")


def _agents(root: Path) -> list[dict]:
    return [load_file(root / f"s{s}" / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
            for s in (0, 1, 2)]


@pytest.mark.slow
def test_a_killed_population_resumes_exactly(tmp_path: Path) -> None:
    """kill -9 at a random moment after the second checkpoint round, then resume: every
    member ends where the uninterrupted population ends (networks, optimizers, buffers)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", LIPSNET_CPP="0",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    subprocess.run([sys.executable, "-c", _population_script(whole, 700)], env=env,
                   check=True, timeout=600)
    proc = subprocess.Popen([sys.executable, "-c", _population_script(killed, 700)], env=env)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        steps = []
        for s in (0, 1, 2):
            try:
                steps.append(load_file(killed / f"s{s}" / "policy.pt", "smoothgym-td3-policy")
                             ["step"])
            except (ValueError, KeyError):
                steps.append(0)
        if max(steps) >= 300:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    results = resume_population([killed / f"s{s}" for s in (0, 1, 2)], progress=False,
                                tensorboard=False)
    assert [r.step for r in results] == [700, 700, 700]
    from test_run_api import equal

    for a, b in zip(_agents(whole), _agents(killed), strict=True):
        assert equal({k: v for k, v in a.items() if k != "env"},
                     {k: v for k, v in b.items() if k != "env"})
