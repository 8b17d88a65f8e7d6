"""Sweeps that train populations (``population_size``): the groups, what the points hold, a
kill and a rerun."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents import sweep
from agents.runs import make_run_config, train_run
from agents.runs.checkpoint import CHECKPOINT_FORMAT, load_file
from agents.runs.population import resumable_together, train_population
from agents.sweep.groups import population_groups, population_key

REPO = Path(__file__).resolve().parents[1]
DI = "SmoothGym/DoubleIntegrator-v0"
TRAIN = {"env": DI, "total_steps": 400, "checkpoint_every": 100, "random_steps": 100,
         "learning_starts": 100, "buffer_size": 2000, "actor_hidden": [16, 16],
         "critic_hidden": [16, 16]}
SPEC = f"""
name = "pop"
population_size = 2
[grid]
seed = [0, 1, 2]
[train]
{chr(10).join(f"{k} = {json.dumps(v)}" for k, v in TRAIN.items())}
[eval]
episodes = 2
"""


def _expand(text: str) -> sweep.Sweep:
    import tomllib

    return sweep.expand(tomllib.loads(text))


def _agent(run_dir: Path) -> dict:
    agent = load_file(run_dir / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    return {k: v for k, v in agent.items() if k != "env"}


def _equal_to(run_dirs: list[Path], references: list[Path]) -> None:
    from test_run_api import equal

    for a, b in zip(run_dirs, references, strict=True):
        assert equal(_agent(a), _agent(b)), f"{a} differs from {b}"


def test_groups_are_configurations_that_differ_in_seed_and_member_fields() -> None:
    grid = _expand(SPEC.replace("seed = [0, 1, 2]", 'seed = [0, 1, 2]\nactor_lr = [1e-3, 3e-4]\n'
                                                    'algo = ["td3", "sac"]'))
    rows = [(p, "new") for p in grid.points]
    groups = [[(p.axes["algo"], p.seed, p.axes["actor_lr"]) for p in g]
              for g in population_groups(rows, 4)]
    # td3: the 6 (seed, lr) points are one configuration up to member fields, 4 + 2;
    # sac trains one run per process: every point alone
    assert sorted(map(len, groups)) == [1] * 6 + [2, 4]
    assert all(len({a for a, _, _ in g}) == 1 for g in groups)
    assert all(population_key(p) is None for p in grid.points if p.axes["algo"] == "sac")
    # what differs in a field of no member makes another population
    other = _expand(SPEC.replace("seed = [0, 1, 2]", 'seed = [0, 1]\nbatch_size = [32, 64]'))
    assert len({population_key(p) for p in other.points}) == 2
    # new and resumed points never share a population; size 1 is every point alone
    states = ["new", "resume", "new", "evaluate"] + ["new"] * (len(rows) - 4)
    mixed = population_groups([(p, s) for (p, _), s in zip(rows, states, strict=True)], 8)
    for g in mixed:
        assert len({states[grid.points.index(p)] for p in g}) == 1
    assert all(len(g) == 1 for g in population_groups(rows, 1))
    with pytest.raises(ValueError, match="population_size"):
        population_groups(rows, 0)


def test_a_bad_population_size_is_refused_before_anything_runs(tmp_path: Path) -> None:
    with pytest.raises(sweep.SpecError, match="population_size"):
        _expand(SPEC.replace("population_size = 2", "population_size = 0"))
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    with pytest.raises(SystemExit) as exc:
        sweep.main([str(spec), "--out", str(tmp_path / "out"), "--population-size", "0"])
    assert exc.value.code == 2 and not (tmp_path / "out").exists()


def test_resumable_together_needs_a_checkpoint_of_one_step_in_every_run(tmp_path: Path) -> None:
    dirs = {}
    # a checkpoint every 100 steps and a final one: {200}, {250, 200}, {100}
    for total in (200, 250, 100):
        config = make_run_config({**TRAIN, "total_steps": total, "eval_episodes": 0})
        dirs[total] = tmp_path / str(total)
        train_run(config, dirs[total], progress=False, tensorboard=False)
    assert resumable_together([dirs[200], dirs[250]])  # both hold step 200
    assert not resumable_together([dirs[100], dirs[250]])  # 250's hold 250 and 200


def _run_and_kill(spec: Path, out: Path, members: list[str]) -> None:
    """Start the sweep in its own process group; SIGKILL it once every member of the
    population has a checkpoint and the population is still training."""
    env = dict(os.environ, OMP_NUM_THREADS="1", LIPSNET_CPP="0",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-m", "agents.sweep", str(spec), "--out", str(out),
                             "--workers", "1", "--no-progress"], env=env, cwd=REPO,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    try:
        while True:
            assert time.monotonic() < deadline and proc.poll() is None, "no mid-way kill"
            states = [sweep.read_status(out / m).get("state") for m in members]
            if all(s == "running" and (out / m / "checkpoint.pt").exists()
                   for s, m in zip(states, members, strict=True)):
                break
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.mark.slow
def test_a_sweep_trains_populations_and_resumes_them_after_a_kill(tmp_path: Path) -> None:
    """Seeds 0 and 1 train as one population, seed 2 alone; killed mid-way and rerun, each
    point ends where the uninterrupted population (or single run) ends, bit for bit, and
    holds a single run's files."""
    spec = tmp_path / "pop.toml"
    spec.write_text(SPEC)
    grid = _expand(SPEC)
    names = [p.name for p in grid.points]
    out = tmp_path / "sweep"
    _run_and_kill(spec, out, names[:2])
    assert sweep.main([str(spec), "--out", str(out), "--no-progress", "--workers", "1"]) == 0
    for name in names:
        status = sweep.read_status(out / name)
        assert status["state"] == "done"
        assert json.loads((out / name / "sweep_eval.json").read_text())["results"]
    for name in names[:2]:
        status = sweep.read_status(out / name)
        assert status["population"] == names[:2] and status["action"] == "resume"
        assert status["attempts"] == 2
    log = (out / names[0] / "sweep.log").read_text()  # the population's one log
    assert all(f"attempt 2 of {n}: resume" in log for n in names[:2])
    assert f"its log is ../{names[0]}/sweep.log" in (out / names[1] / "sweep.log").read_text()
    assert "population" not in sweep.read_status(out / names[2])
    configs = [make_run_config({**TRAIN, "seed": s, "eval_episodes": 0}) for s in (0, 1, 2)]
    reference = [tmp_path / "ref" / f"s{s}" for s in (0, 1, 2)]
    train_population(configs[:2], reference[:2], progress=False, tensorboard=False)
    train_run(configs[2], reference[2], progress=False, tensorboard=False)
    _equal_to([out / n for n in names], reference)
