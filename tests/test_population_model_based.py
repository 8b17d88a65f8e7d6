"""Populations of the model-based agents (agents.algorithms.model_based_population): N INFADP or
SPIL runs trained as one batched computation are N independent runs. A population of one is
the single run bit for bit (MLP-SN: to rounding), a member does not depend on the others (their
seeds, rates, schedules, noise, multiplier gains), a population reproduces itself and resumes
exactly after a kill, and the run level and the sweeps train INFADP and SPIL populations."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import torch

from agents import make_env
from agents.algorithms.infadp import INFADP, INFADPConfig
from agents.algorithms.model_based import ModelBasedAgent
from agents.algorithms.model_based_population import INFADPPopulation, SPILPopulation
from agents.algorithms.population import PopulationError
from agents.algorithms.spil import SPIL, SPILConfig
from agents.runs import make_run_config
from agents.runs.checkpoint import CHECKPOINT_FORMAT, load_file
from agents.runs.population import check_population, resume_population
from agents.sweep.groups import population_groups, population_key
from agents.sweep.spec import expand
from agents.train import main as train_main

REPO = Path(__file__).resolve().parents[1]
DI, VEHICLE = "SmoothGym/DoubleIntegrator-v0", "SmoothGym/VehicleSine-v0"
SMALL = {"learning_starts": 64, "buffer_size": 2000}
HIDDEN = {"hidden_sizes": (16, 16)}


def infadp(seeds: list[int], actor: str = "mlp", **config: Any) -> list[INFADP]:
    cfg = INFADPConfig(**{**SMALL, **config})
    return [INFADP(make_env(DI), actor, HIDDEN, cfg, seed=s) for s in seeds]


def spil(seeds: list[int], actor: str = "mlp", **config: Any) -> list[SPIL]:
    cfg = SPILConfig(**{**SMALL, "prediction_steps": 3, **config})
    return [SPIL(make_env(VEHICLE), actor, HIDDEN, cfg, seed=s) for s in seeds]


def state(agent: ModelBasedAgent) -> list[torch.Tensor]:
    """Every network weight, V' and the buffer (what a member must share with its single run)."""
    return [t.detach().clone() for t in (*agent.actor.parameters(), *agent.value.parameters(),
                                         *agent.value_target.parameters())] + \
        [agent.buffer.data[: len(agent.buffer)].clone()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return len(a) == len(b) and all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize(("make", "actor", "config", "steps"), [
    # 1000 updates through LipsNet-L's penalty terms, a linear schedule of every rate
    (infadp, "lipsnet-l-env", {"gradient_steps": 8, "lr_schedule": "linear"}, 1064),
    # the double integrator's original settings: alternate steps, rewards times 0.1
    (infadp, "mlp", {"alternate_updates": True, "reward_scale": 0.1, "prediction_steps": 2,
                     "rollout_obs": "clean"}, 800),
    (infadp, "lipsnet-g", {"gradient_steps": 2}, 400),
    # SPIL: the multiplier, exploration noise, ten actor calls per rollout, unclipped actions
    (spil, "lipsnet-l-env", {"rollout_clip": False, "policy_bootstrap": True}, 400),
    (spil, "mlp", {}, 400),
])
def test_a_population_of_one_is_the_single_run_bit_for_bit(make: Any, actor: str,
                                                           config: dict, steps: int) -> None:
    single = make([5], actor, **config)[0].learn(steps)
    pop_class = INFADPPopulation if make is infadp else SPILPopulation
    member = pop_class(make([5], actor, **config)).learn(steps).members[0]
    assert same(state(single), state(member))
    assert member.n_updates == single.n_updates > 0
    assert member.training_scalars() == single.training_scalars()  # SPIL's multiplier
    assert [g["lr"] for g in member.actor_opt.param_groups] == \
        [g["lr"] for g in single.actor_opt.param_groups]  # the schedule's last rates


def test_the_unclipped_rollout_is_the_single_runs() -> None:
    """rollout_clip=False: the -env LipsNet's output drives the model unclipped, as in a single
    run (K_init 5 rad starts far outside the 0.4 rad bounds, so clipping would change it)."""
    options = {"hidden_sizes": (16, 16), "k_init": 5.0}
    cfg = SPILConfig(**SMALL, prediction_steps=2, rollout_clip=False)
    members = [SPIL(make_env(VEHICLE), "lipsnet-g-env", options, cfg, seed=s) for s in (1, 1)]
    single, pop = members[0], SPILPopulation(members[1:])
    single.learn(200)
    pop.learn(200)
    assert same(state(single), state(pop.members[0]))
    obs, st = single.buffer.sample(64, torch.Generator().manual_seed(0))
    assert bool((single.actor.env_action(obs, clip=False).abs() > 0.4).any())


def test_an_env_unit_lipsnet_keeps_its_penalty_in_a_td3_population() -> None:
    """The -env LipsNets give their penalty as a loss term (forward_and_penalty): under vmap
    their gradient hook would not fire, and a population would train without the penalty."""
    from agents import TD3, TD3Config
    from agents.algorithms.population import TD3Population

    cfg = TD3Config(random_steps=150, learning_starts=150, buffer_size=2000)

    def make() -> TD3:
        return TD3(make_env(DI), "lipsnet-l-env", HIDDEN, cfg, seed=5)

    single, pop = make().learn(250), TD3Population([make()]).learn(250)
    assert same([*single.actor.parameters()], [*pop.members[0].actor.parameters()])


@pytest.mark.parametrize(("make", "actor"), [(infadp, "lipsnet-l-env"), (spil, "mlp")])
def test_a_member_does_not_depend_on_the_others(make: Any, actor: str) -> None:
    """Changing member 1's seed, rates, schedule, noise (and SPIL's multiplier gains) leaves
    member 0 unchanged over 200 updates, bit for bit; the same population reproduces itself."""
    pop_class = INFADPPopulation if make is infadp else SPILPopulation
    base = {"gradient_steps": 4, "lr_schedule": "linear", **({"prediction_steps": 2}
                                                             if make is spil else {})}
    other = {"actor_lr": 1e-3, "critic_lr": 3e-3, "k_lr": 1e-3, "lr_final_fraction": 0.5,
             "exploration_noise": 0.05, **({"kp": 10.0, "ki": 0.5} if make is spil else {})}

    def population(seed: int, **member: Any) -> Any:
        return pop_class([*make([3], actor, **base), *make([seed], actor, **base, **member)])

    a, b, again = population(4), population(9, **other), population(4)
    for pop in (a, b, again):
        pop.learn(464)
    assert a.members[0].n_updates >= 200
    assert same(state(a.members[0]), state(b.members[0]))
    assert a.members[0].training_scalars() == b.members[0].training_scalars()
    assert not same(state(a.members[1]), state(b.members[1]))
    assert all(same(state(x), state(y)) for x, y in zip(a.members, again.members, strict=True))


@pytest.mark.slow
def test_an_mlp_sn_member_is_its_single_run_to_rounding() -> None:
    """MLP-SN: each member's spectral norm runs its own power iteration, member by member
    (:class:`~agents.algorithms.population.StackedActor`); the stacked weights' gradients round
    differently from the single run's, within 1e-6 after 1000 updates; a member still does
    not depend on the others, bit for bit."""
    config = {"gradient_steps": 8}
    single = infadp([5], "mlp-sn", **config)[0].learn(1064)
    member = INFADPPopulation(infadp([5], "mlp-sn", **config)).learn(1064).members[0]
    assert member.n_updates == single.n_updates >= 1000
    spectral = [*single.actor.buffers()], [*member.actor.buffers()]  # the power iteration's
    for x, y in zip(state(single) + spectral[0], state(member) + spectral[1], strict=True):
        torch.testing.assert_close(x, y, rtol=0, atol=1e-6)
    a = INFADPPopulation([*infadp([3], "mlp-sn", **config), *infadp([4], "mlp-sn", **config)])
    b = INFADPPopulation([*infadp([3], "mlp-sn", **config),
                          *infadp([9], "mlp-sn", **config, actor_lr=1e-3)])
    for pop in (a, b):
        pop.learn(112)  # 56 updates
    assert same(state(a.members[0]) + [*a.members[0].actor.buffers()],
                state(b.members[0]) + [*b.members[0].actor.buffers()])


def test_each_member_follows_its_own_rate_schedule() -> None:
    """A member at its own rates under a linear schedule follows the single run at those rates
    (two members' batched kernels round differently from one's: to float precision)."""
    mine = {"actor_lr": 3e-4, "critic_lr": 1e-3, "lr_schedule": "linear",
            "lr_final_fraction": 0.1, "gradient_steps": 2}
    single = infadp([2], **mine)[0]
    pop = INFADPPopulation([*infadp([2], **mine), *infadp([7], lr_schedule="linear",
                                                         gradient_steps=2)])
    single.learn(304)  # 60 updates, the rates down to ~1/3
    pop.learn(304)
    for x, y in zip(state(single)[:-1], state(pop.members[0])[:-1], strict=True):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-6)
    rates = [[g["lr"] for g in m.critic_opt.param_groups] for m in (single, *pop.members)]
    assert rates[0] == rates[1] != rates[2]


def _configs(algo: str, env: str, *members: dict) -> list:
    return [make_run_config({"env": env, "algo": algo, "seed": s, **m})
            for s, m in enumerate(members)]


def test_members_that_cannot_share_a_population_are_named() -> None:
    with pytest.raises(PopulationError, match="batch_size"):
        INFADPPopulation([*infadp([0]), *infadp([1], batch_size=32)])
    with pytest.raises(PopulationError, match="actor"):
        INFADPPopulation([*infadp([0]), *infadp([1], "lipsnet-l-env")])
    with pytest.raises(PopulationError, match="INFADP agents"):
        INFADPPopulation([*infadp([0]), *spil([1])])
    # the run level: the seed and the algorithm's member fields may differ, nothing else
    check_population(_configs("infadp", DI, {}, {"actor_lr": 1e-4, "lr_schedule": "linear"}))
    check_population(_configs("spil", VEHICLE, {}, {"kp": 30.0, "exploration_noise": 0.1}))
    with pytest.raises(PopulationError, match="prediction_steps"):
        check_population(_configs("infadp", DI, {}, {"prediction_steps": 2}))
    with pytest.raises(PopulationError, match="indicator_tau"):
        check_population(_configs("spil", VEHICLE, {}, {"indicator_tau": 0.1}))
    with pytest.raises(PopulationError, match="--algo sac trains one run per process"):
        check_population(_configs("sac", DI, {}))


def test_infadp_members_write_single_runs_directories(tmp_path: Path) -> None:
    """``agents.train --algo infadp --seeds``: one population, each member's directory a single
    run's (its own rates and schedule in config.json), and a member resumes on its own."""
    out = tmp_path / "pop"
    assert train_main(["--algo", "infadp", "--env", DI, "--actor", "lipsnet-g-env",
                       "--seeds", "0", "1", "--member-options",
                       '[{"actor_lr": 1e-4}, {"actor_lr": 3e-5, "lr_schedule": "linear"}]',
                       "--total-steps", "400", "--learning-starts", "64", "--buffer-size",
                       "2000", "--checkpoint-every", "200", "--eval-episodes", "1",
                       "--actor-hidden", "16", "16", "--critic-hidden", "16", "16",
                       "--out", str(out), "--no-progress", "--no-tensorboard"]) == 0
    for seed, lr, schedule in ((0, 1e-4, "constant"), (1, 3e-5, "linear")):
        config = json.loads((out / f"s{seed}" / "config.json").read_text())
        assert (config["seed"], config["infadp"]["actor_lr"],
                config["infadp"]["lr_schedule"]) == (seed, lr, schedule)
        assert json.loads((out / f"s{seed}" / "evaluation.json").read_text())["step"] == 400
    assert train_main(["--resume", str(out / "s0"), "--total-steps", "480", "--no-progress",
                       "--no-tensorboard"]) == 0


def test_a_sweep_groups_infadp_and_spil_points_into_populations() -> None:
    """Points that differ in seed and rates are one population per algorithm."""
    sweep = expand({"grid": {"seed": [0, 1], "actor_lr": [1e-4, 3e-5],
                             "algo": ["infadp", "spil"]},
                    "train": {"env": VEHICLE, "total_steps": 100}})
    groups = population_groups([(p, "new") for p in sweep.points], 4)
    assert sorted(len(g) for g in groups) == [4, 4]
    assert all(len({p.options["algo"] for p in g}) == 1 for g in groups)
    assert all(population_key(p) is not None for p in sweep.points)


def _spil_script(root: Path, total: int) -> str:
    return (
        "import torch\n"
        "from agents.runs import make_run_config\n"
        "from agents.runs.population import train_population\n"
        "torch.set_num_threads(1)\n"
        f"configs = [make_run_config({{'env': '{VEHICLE}', 'algo': 'spil', "
        f"'actor': 'lipsnet-g-env', 'seed': s, 'kp': 40.0 + 10 * s, 'total_steps': {total}, "
        f"'learning_starts': 64, 'buffer_size': 2000, 'checkpoint_every': 100, "
        f"'eval_episodes': 0, 'prediction_steps': 2, 'lr_schedule': 'linear', "
        f"'actor_hidden': [16, 16], 'critic_hidden': [16, 16]}}) for s in (0, 1, 2)]\n"
        f"train_population(configs, ['{root}/s0', '{root}/s1', '{root}/s2'], "
        f"progress=False, tensorboard=False)\n")


@pytest.mark.slow
def test_a_killed_spil_population_resumes_exactly(tmp_path: Path) -> None:
    """kill -9 after the second checkpoint round, then resume: every member ends where the
    uninterrupted population ends (networks, optimizers and their scheduled rates, buffers,
    random streams, each member's multiplier with its own gain)."""
    from test_run_api import equal

    from agents.runs.checkpoint import POLICY_FORMAT

    env = dict(os.environ, OMP_NUM_THREADS="1", LIPSNET_CPP="0",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    subprocess.run([sys.executable, "-c", _spil_script(whole, 400)], env=env, check=True,
                   timeout=600)
    proc = subprocess.Popen([sys.executable, "-c", _spil_script(killed, 400)], env=env)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        steps = []
        for s in (0, 1, 2):
            try:
                steps.append(load_file(killed / f"s{s}" / "policy.pt", POLICY_FORMAT)["step"])
            except (ValueError, KeyError):
                steps.append(0)
        if max(steps) >= 200:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL  # killed mid-way, not finished
    results = resume_population([killed / f"s{s}" for s in (0, 1, 2)], progress=False,
                                tensorboard=False)
    assert [r.step for r in results] == [400, 400, 400]
    agents = [[load_file(root / f"s{s}" / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
               for s in (0, 1, 2)] for root in (whole, killed)]
    for a, b in zip(*agents, strict=True):
        assert equal({k: v for k, v in a.items() if k != "env"},
                     {k: v for k, v in b.items() if k != "env"})
    assert agents[0][0]["extra"] != agents[0][1]["extra"]  # each member's own multiplier


def test_a_dry_run_estimates_the_training_time(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """``--dry-run --estimate``: a population of 2 and a single run, each kind timed once,
    dealt to 2 workers (the wall time is the longer task), nothing written."""
    from agents import sweep
    from agents.sweep.estimate import estimate

    spec = tmp_path / "s.toml"
    spec.write_text(f'name = "est"\npopulation_size = 2\n[grid]\nseed = [0, 1, 2]\n[train]\n'
                    f'env = "{DI}"\nalgo = "infadp"\ntotal_steps = 5000\n'
                    f'actor_hidden = [16, 16]\ncritic_hidden = [16, 16]\n')
    out = tmp_path / "out"
    assert sweep.main([str(spec), "--out", str(out), "--dry-run", "--estimate",
                       "--workers", "2"]) == 0
    assert "(2 tasks; 2 kinds measured" in capsys.readouterr().out and not out.exists()
    loaded = sweep.load_spec(spec)
    rows = [(p, "new") for p in loaded.points]
    two = estimate(rows, out, 2, workers=2, steps=100)
    assert (two.tasks, two.kinds) == (2, 2)
    assert two.cpu_seconds / 2 <= two.wall_seconds < two.cpu_seconds
    one = estimate(rows, out, 1, workers=1, steps=100)  # one worker: the tasks' sum
    assert (one.tasks, one.kinds) == (3, 1) and one.wall_seconds == one.cpu_seconds
    with pytest.raises(SystemExit):
        sweep.main([str(spec), "--out", str(out), "--estimate"])  # only with --dry-run
