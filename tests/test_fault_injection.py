"""Kill ``agents.train`` (SIGKILL) anywhere, resume, and get the uninterrupted run's results.

Two kinds of kill, both on a real training process (tiny budget, CPU):

* injected: the child runs ``agents.train.main`` with a hook that SIGKILLs the process at the
  n-th file-system call (write fsync, rename, hard link, unlink) of its k-th checkpoint save:
  n = 0 kills before the save wrote anything (k = 1: before the first checkpoint), other n land
  inside the write of policy.pt, the hand-over to checkpoint.prev.pt, or checkpoint.pt;
* external: ``kill -9`` from the test after a random delay;

every kind of injected kill on TD3 (the checkpoint writer is every algorithm's), and one injected
and one external kill for each of TD3, SAC and PPO (PPO on two sub-envs of the native vector env,
observation noise on).

Then ``--resume`` (or, with no checkpoint yet, a fresh start: the documented way out) runs to the
end, and the result must equal the uninterrupted run's: every network weight bit for bit, the
final evaluation, and progress.csv (but for its timing columns).
"""

from __future__ import annotations

import csv
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from agents.runs.checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_NAME, POLICY_FORMAT, load_file

# Each case trains, kills and resumes real processes: the slow set (pytest -m slow; CI runs it).
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
ENV = "SmoothGym/DoubleIntegrator-v0"
STEPS, EVERY = 400, 100  # checkpoints at 100, 200, 300 and the final one
TIMING = {"steps_per_s", "time_s"}
SEED = int(os.environ.get("FAULT_INJECTION_SEED", "20261216"))

#: The child: agents.train.main with a SIGKILL at the plan's file-system call.
CHILD = r"""
import json, os, signal, sys
plan = json.loads(sys.argv[1])
import agents.runs.checkpoint as ck

state = {"saves": 0, "calls": 0, "armed": False}

def kill_at(n):
    if n == plan["call"]:
        os.kill(os.getpid(), signal.SIGKILL)

original_start = ck._remove_stale_temp_files
def start_of_save(run_dir):  # the first thing save_checkpoint does
    state["saves"] += 1
    if state["saves"] == plan["save"]:
        state["armed"] = True
        kill_at(0)
    return original_start(run_dir)
ck._remove_stale_temp_files = start_of_save

def counted(fn):
    def wrapper(*args, **kwargs):
        if state["armed"]:
            state["calls"] += 1
            kill_at(state["calls"])
        return fn(*args, **kwargs)
    return wrapper
for name in ("fsync", "replace", "link", "unlink"):
    setattr(os, name, counted(getattr(os, name)))

import atexit
atexit.register(lambda: print(f"checkpoint saves: {state['saves']}", file=sys.stderr))
from agents.train import main
sys.exit(main(plan["argv"]))
"""


#: Each algorithm's tiny settings (PPO: 2 sub-envs x 25 steps a rollout, 8 rollouts).
ALGO_ARGS = {
    "td3": ["--random-steps", "100", "--learning-starts", "100", "--buffer-size", "1000"],
    "sac": ["--algo", "sac", "--random-steps", "100", "--learning-starts", "100",
            "--buffer-size", "1000", "--batch-size", "32", "--log-std-hidden-sizes", "8"],
    "ppo": ["--algo", "ppo", "--num-envs", "2", "--num-steps", "25", "--num-minibatches", "2",
            "--update-epochs", "2", "--obs-noise", "0.05"],
}
#: The networks of each algorithm's checkpoint that must come back bit for bit.
NETS = {"td3": ("actor", "actor_target", "critic", "critic_target"),
        "sac": ("actor", "log_std", "critic", "critic_target"),
        "ppo": ("actor", "value", "obs_normalizer")}


def train_args(out: Path, actor: str, algo: str = "td3") -> list[str]:
    args = ["--env", ENV, "--actor", actor, "--total-steps", str(STEPS), "--checkpoint-every",
            str(EVERY), "--seed", "3", "--out", str(out), *ALGO_ARGS[algo], "--actor-hidden",
            "8", "--critic-hidden", "8", "--eval-episodes", "1", "--no-progress",
            "--no-tensorboard"]
    if actor == "lipsnet-l":
        args += ["--k-hidden", "4"]
    return args


def child_env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "LIPSNET_CPP": "0", "OMP_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1"}


def run_train(args: list[str], plan: dict | None = None) -> subprocess.CompletedProcess:
    if plan is None:
        cmd = [sys.executable, "-m", "agents.train", *args]
    else:
        cmd = [sys.executable, "-c", CHILD, json.dumps({**plan, "argv": args})]
    return subprocess.run(cmd, cwd=REPO, env=child_env(), capture_output=True, text=True,
                          timeout=900)


def finish(out: Path, args: list[str]) -> None:
    """Resume to the end; with no checkpoint yet, start the run again (the way out today)."""
    done = run_train(["--resume", str(out)])
    if done.returncode == 2 and "no checkpoint" in done.stderr:
        shutil.rmtree(out)
        done = run_train(args)
    assert done.returncode == 0, done.stderr[-2000:]


def results(out: Path) -> dict:
    policy = load_file(out / "policy.pt", POLICY_FORMAT)
    agent = load_file(out / CHECKPOINT_NAME, CHECKPOINT_FORMAT)["agent"]
    with (out / "progress.csv").open() as f:
        rows = [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(f)]
    evaluation = json.loads((out / "evaluation.json").read_text())["results"]
    algo = json.loads((out / "config.json").read_text()).get("algo", "td3")
    return {"policy": policy["actor"], "nets": {k: agent[k] for k in NETS[algo]},
            "step": agent["counters"]["global_step"], "rows": rows,
            "eval": {k: v["returns"] for k, v in evaluation.items()}}


def assert_same(got: dict, want: dict) -> None:
    assert got["step"] == want["step"] == STEPS
    for name, state in [("policy", got["policy"]), *got["nets"].items()]:
        ref = want["policy"] if name == "policy" else want["nets"][name]
        assert state.keys() == ref.keys()
        for key in state:
            assert torch.equal(state[key], ref[key]), f"{name}.{key} differs"
    assert got["eval"] == want["eval"]
    assert got["rows"] == want["rows"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The uninterrupted runs (python -m agents.train), one per actor, made on first use."""
    cache: dict = {}
    root = tmp_path_factory.mktemp("reference")

    def get(actor: str, algo: str = "td3") -> dict:
        if (actor, algo) not in cache:
            out = root / f"{algo}-{actor}"
            done = run_train(train_args(out, actor, algo))
            assert done.returncode == 0, done.stderr[-2000:]
            cache[actor, algo] = results(out)
        return cache[actor, algo]

    return get


def _plans(n: int, seed: int) -> list[dict]:
    rng = random.Random(seed)
    return [{"save": rng.randint(1, 4), "call": rng.randint(0, 10)} for _ in range(n)]


FAST_PLANS = _plans(1, SEED)  # a random point of a random checkpoint write
# One kill of each kind; with the default seed the fast plan (save 1, call 7) is one more kind:
# inside a later save's write of policy.pt. Calls count from the start of the plan's save on,
# through the saves after it: the first save makes 6 (policy.pt's fsync, rename and directory
# fsync, then checkpoint.pt's), each later one 10 (policy.pt's 3; the hand-over to
# checkpoint.prev.pt: unlink, link, rename, directory fsync; checkpoint.pt's 3).
SLOW_CASES = [
    ("mlp", {"save": 1, "call": 0}),  # before the first checkpoint: a fresh start
    ("mlp", {"save": 1, "call": 3}),  # policy.pt written, no checkpoint.pt yet: a fresh start
    ("lipsnet-l", {"save": 3, "call": 5}),  # in the hand-over to checkpoint.prev.pt
    ("mlp", {"save": 2, "call": 9}),  # in the write of checkpoint.pt, before its rename
    ("mlp", {"save": 5, "call": 7}),  # the final checkpoint, after training ended
]


def _kill_and_resume(tmp_path: Path, reference, actor: str, plan: dict,
                     algo: str = "td3") -> None:
    out = tmp_path / "run"
    args = train_args(out, actor, algo)
    killed = run_train(args, plan)
    assert killed.returncode == -signal.SIGKILL, (plan, killed.returncode,
                                                  killed.stderr[-2000:])
    finish(out, args)
    assert_same(results(out), reference(actor, algo))


@pytest.mark.parametrize("plan", FAST_PLANS, ids=lambda p: f"save{p['save']}-call{p['call']}")
@pytest.mark.parametrize("algo", ["td3", "sac", "ppo"])
def test_kill_inside_checkpointing_then_resume_equals_uninterrupted(tmp_path, reference,
                                                                     algo, plan):
    _kill_and_resume(tmp_path, reference, "mlp", plan, algo)


@pytest.mark.parametrize(("actor", "plan"), SLOW_CASES,
                         ids=[f"{a}-save{p['save']}-call{p['call']}" for a, p in SLOW_CASES])
def test_kill_at_more_points_then_resume_equals_uninterrupted(tmp_path, reference, actor, plan):
    """Every kind of injected kill, on TD3: the points are those of the checkpoint writer
    (``agents.runs.checkpoint``), which every algorithm shares; each algorithm's own state is
    checked by the injected kill above and the external kills below."""
    _kill_and_resume(tmp_path, reference, actor, plan, "td3")


@pytest.mark.parametrize("algo", ["td3", "sac", "ppo"])
def test_external_kill_at_random_times_then_resume(tmp_path, reference, algo):
    """kill -9 from outside after a random delay, twice (once during the resumed run)."""
    rng = random.Random(SEED + 2)
    out = tmp_path / "run"
    args = train_args(out, "mlp", algo)
    for attempt in range(2):
        if attempt == 0 or not (out / CHECKPOINT_NAME).exists():
            shutil.rmtree(out, ignore_errors=True)  # no checkpoint yet: start again
            cmd = [sys.executable, "-m", "agents.train", *args]
        else:
            cmd = [sys.executable, "-m", "agents.train", "--resume", str(out)]
        proc = subprocess.Popen(cmd, cwd=REPO, env=child_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 600
        while not (out / "config.json").exists() and proc.poll() is None:
            if time.monotonic() > deadline:
                proc.kill()
                pytest.fail("the training process did not start")
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 3.0))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finish(out, args)
    assert_same(results(out), reference("mlp", algo))
