"""agents.sweep: spec validation, flag mapping, and tiny sweeps on both backends that are killed
mid-way and rerun (nothing lost, nothing finished recomputed, the same results everywhere)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, ClassVar

import pytest

from agents import sweep
from agents.analysis.report import load_sweep
from agents.report import main as report_main

REPO = Path(__file__).resolve().parents[1]
# One test worker runs this module (pytest -n with --dist loadgroup): the killed local sweep
# is made once for the tests that compare against it, and one Ray runtime runs at a time.
pytestmark = pytest.mark.xdist_group("sweep")
ENV_ID = "SmoothGym/DoubleIntegrator-v0"
TRAIN = f"""
[train]
env = "{ENV_ID}"
total_steps = 400
checkpoint_every = 100
random_steps = 100
learning_starts = 100
buffer_size = 2000
actor_hidden = [16, 16]
critic_hidden = [16, 16]
"""
GRID = '[grid]\nactor = ["mlp", "mlp-sn"]\nseed = [0, 1]\n'
EVAL = "[eval]\nepisodes = 2\nobs_noise = [0, 0.1]\n"
SPEC = 'name = "tiny"\n' + GRID + TRAIN + EVAL


def write_spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def expand(text: str) -> sweep.Sweep:
    import tomllib

    return sweep.expand(tomllib.loads(text))


# -- the spec -----------------------------------------------------------------------------------


def test_grid_expands_to_readable_hashed_points() -> None:
    s = expand(SPEC)
    assert len(s.points) == 4 and s.baseline == "mlp"
    assert [(p.label, p.seed) for p in s.points] == [("mlp", 0), ("mlp", 1), ("mlp-sn", 0),
                                                     ("mlp-sn", 1)]
    p = s.points[2]
    assert p.name == f"DoubleIntegrator-v0__mlp-sn__s0__{p.key}" and len(p.key) == 10
    assert p.options["actor"] == "mlp-sn" and p.options["random_steps"] == 100
    assert len({q.key for q in s.points}) == 4
    # the key is of the options, not of their order or of the evaluation protocol
    reordered = 'name = "tiny"\n' + '[grid]\nseed = [0, 1]\nactor = ["mlp", "mlp-sn"]\n' + \
        TRAIN + "[eval]\nepisodes = 5\n"
    assert {q.key for q in expand(reordered).points} == {q.key for q in s.points}


def test_keys_are_run_options(tmp_path: Path) -> None:
    """A point's [train] keys are agents.train's flags: they resolve to the run configuration
    the same flags give on the command line, and the sweep adds only what it owns."""
    from agents.runs.options import canonical_cli_options, command_line
    from agents.train import build_parser

    s = expand(SPEC.replace("[train]", "[train]\ntensorboard = false\nexploration_noise = 0.2"))
    point = s.points[0]
    run = sweep.spec.run_config(point.options)
    assert run.algo_config.random_steps == 100 and run.actor_options["hidden_sizes"] == [16, 16]
    assert run.algo_config.exploration_noise == 0.2 and run.actor == "mlp" and run.seed == 0
    assert run.algo_config.critic_hidden_sizes == (16, 16)
    assert run.eval_episodes == 0  # the sweep evaluates itself
    task = sweep.task_of(point, tmp_path, s.resources)
    assert task["tensorboard"] is False and task["threads"] == 1
    protocol = sweep.spec.eval_protocol(point.eval)
    assert (protocol.episodes, protocol.obs_noise) == (2, (0, 0.1))
    # the same options as flags (what --dry-run prints) parse back to the same options
    given = sweep.spec.point_options(point.options)
    argv = command_line(given).split()
    assert argv[argv.index("--random-steps"):][:2] == ["--random-steps", "100"]
    assert argv[argv.index("--actor-hidden"):][:3] == ["--actor-hidden", "16", "16"]
    assert "--no-tensorboard" in argv
    parsed = canonical_cli_options(vars(build_parser().parse_args(argv)))
    assert parsed == given


def test_on_off_keys() -> None:
    """On/off options take true / false only; false of a --no- flag and of a --flag differ."""
    from agents.runs.options import command_line, options_from_mapping

    assert options_from_mapping({"score_all_steps": True}) == {"score_all_steps": True}
    assert options_from_mapping({"tensorboard": False}) == {"tensorboard": False}
    assert command_line({"score_all_steps": True}) == "--score-all-steps"
    assert command_line({"score_all_steps": False}) == ""
    assert command_line({"rollout_clip": False}) == "--no-rollout-clip"
    assert command_line({"rollout_clip": True}) == "--rollout-clip"
    assert command_line({"actor_option": {"width": 8, "act": "relu"}}) == \
        "--actor-option width=8 --actor-option 'act=\"relu\"'"
    with pytest.raises(ValueError, match="true or false"):
        options_from_mapping({"score_all_steps": 1})


def test_variants_set_several_options_under_one_label() -> None:
    text = ('[grid]\nseed = [0]\nvariant = [{label = "lam-0.1", actor = "lipsnet-l", '
            'penalty = 0.1}, {label = "lam-1e-3", actor = "lipsnet-l", penalty = 1e-3}]\n'
            + TRAIN)
    s = expand(text)
    assert [p.label for p in s.points] == ["lam-0.1", "lam-1e-3"]
    assert s.points[1].options["penalty"] == 1e-3 and s.baseline is None
    # a single variant keeps the name its spec gave it (a single actor does not: "mlp")
    one = expand('[grid]\nseed = [0, 1]\nvariant = [{label = "lam-0.1", actor = "lipsnet-l", '
                 'penalty = 0.1}]\n' + TRAIN)
    assert [p.label for p in one.points] == ["lam-0.1", "lam-0.1"]
    assert "__lam-0.1__s1__" in one.points[1].name


BAD_SPECS = {
    "unknown spec key": ('[grid]\nseed = [0]\n[training]\nx = 1\n' + TRAIN,
                         "unknown spec key"),
    "unknown train key": (GRID + TRAIN + "random_stepz = 5\n", "did you mean random_steps"),
    "unknown env": (GRID + TRAIN.replace(ENV_ID, "SmoothGym/DoubleIntegrater-v0"),
                    "unknown env 'SmoothGym/DoubleIntegrater-v0'"),
    "unknown actor": (GRID.replace("mlp-sn", "mpl") + TRAIN, "unknown actor 'mpl'"),
    "empty grid": (TRAIN, r"\[grid\] is empty"),
    "empty axis": ('[grid]\nseed = []\n' + TRAIN, "seed is an empty list"),
    "negative eval noise": (GRID + TRAIN + "[eval]\nobs_noise = [0, -0.1]\n",
                            "obs_noise level -0.1"),
    "word eval noise": (GRID + TRAIN + '[eval]\nobs_noise = ["loud"]\n', "loud"),
    "bad train noise": (GRID + TRAIN + "obs_noise = -1.0\n", "obs-noise.*finite and >= 0"),
    "zero episodes": (GRID + TRAIN + "[eval]\nepisodes = 0\n", "episodes must be a positive"),
    "bad value type": (GRID + TRAIN + 'batch_size = "many"\n', "batch.size|batch-size"),
    "reserved key": (GRID + TRAIN + 'out = "x"\n', "set by the sweep"),
    "axis and option": ('[grid]\nseed = [0, 1]\n' + TRAIN + "seed = 3\n", "both"),
    "unknown baseline": ('baseline = "lqr"\n' + GRID + TRAIN, "baseline 'lqr'"),
    "unknown eval key": (GRID + TRAIN + "[eval]\nepisodez = 3\n", "unknown key.*'episodez'"),
    "option of another actor": ('[grid]\nseed = [0]\nvariant = [{label = "bad", k_init = 2.0}]\n'
                                + TRAIN, "--k-init does not apply to actor 'mlp'"),
    # the values the run itself rejects, each checked before any point runs
    "negative seed": ('[grid]\nseed = [0, -1]\n' + TRAIN, "--seed must be a non-negative"),
    "seed too large": ('[grid]\nseed = [0, 4294967296]\n' + TRAIN, "--seed must be at most"),
    "negative total_steps": (GRID + TRAIN.replace("400", "-5"), "--total-steps must be a pos"),
    "zero total_steps": (GRID + TRAIN.replace("400", "0"), "--total-steps must be a positive"),
    "gamma above one": (GRID + TRAIN + "gamma = 1.5\n", r"gamma must be a number in \[0, 1\]"),
    "nan learning rate": (GRID + TRAIN + "actor_lr = nan\n", "actor_lr must be a positive fin"),
    "zero batch": (GRID + TRAIN + "batch_size = 0\n", "batch_size must be a positive"),
    "zero checkpoint_every": (GRID + TRAIN.replace("checkpoint_every = 100", "checkpoint_every"
                                                   " = 0"), "--checkpoint-every must be a pos"),
    "learning_starts above buffer": (GRID + TRAIN.replace("learning_starts = 100",
                                                          "learning_starts = 5000"),
                                     r"learning_starts \(5000\) must not exceed buffer_size"),
    "negative k_init": ('[grid]\nseed = [0]\nactor = ["lipsnet-l"]\n' + TRAIN
                        + "k_init = -1.0\n", "k_init must be a positive"),
    "option of another algorithm": (GRID + TRAIN + "indicator_tau = 1.0\n",
                                    "--indicator-tau does not apply to --algo td3"),
    "noise of another env's size": (GRID + TRAIN + "obs_noise = [0.1, 0.1, 0.1]\n",
                                    "sigma has 3 values .* the observation has 2 dimensions"),
    "negative max_episode_steps": (GRID + TRAIN + "env_kwargs = {max_episode_steps = -1}\n",
                                   "max_episode_steps must be a positive integer"),
    "nan cpus": (GRID + TRAIN + "[resources]\ncpus = nan\n", "cpus must be a positive finite"),
    "inf cpus": (GRID + TRAIN + "[resources]\ncpus = inf\n", "cpus must be a positive finite"),
}
if not __import__("torch").cuda.is_available():
    BAD_SPECS["cuda without a GPU"] = (GRID + TRAIN + 'device = "cuda"\n',
                                       "CUDA is not available")


def test_axis_values_that_train_alike_are_one_point(capsys: pytest.CaptureFixture[str],
                                                   tmp_path: Path) -> None:
    s = expand('[grid]\nobs_noise = [0, 0.0, 0.1]\nmethod = ["none", []]\n' + TRAIN)
    assert [p.label for p in s.points] == ["obs_noise=0 none", "obs_noise=0.1 none"]
    assert len({p.config_hash for p in s.points}) == 2 and len(s.merged) == 4
    assert sweep.main([str(write_spec(tmp_path, 'name = "m"\n[grid]\nmethod = ["none", []]\n'
                                      + TRAIN)), "--dry-run", "--out",
                       str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "1 points" in out and 'method=[] trains exactly as method="none": one point' in out


def test_distinct_values_get_distinct_labels() -> None:
    s = expand('[grid]\nactor_lr = [0.001, 0.0010000001, 0.002]\n' + TRAIN)
    assert [p.label for p in s.points] == ["actor_lr=0.001", "actor_lr=0.0010000001",
                                           "actor_lr=0.002"]
    assert len({p.name for p in s.points}) == 3


@pytest.mark.parametrize("case", sorted(BAD_SPECS))
def test_bad_specs_fail_before_anything_runs(case: str, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    text, message = BAD_SPECS[case]
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit) as exc:
        sweep.main([str(write_spec(tmp_path, text)), "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err
    import re

    assert re.search(message, err), err
    assert not out.exists()


def test_method_axis_sets_the_methods(tmp_path: Path) -> None:
    from agents.methods import method_names

    name = method_names()[0]
    s = expand(f'[grid]\nseed = [0]\nmethod = ["none", "{name}"]\n' + TRAIN)
    assert [p.label for p in s.points] == ["none", name]
    plain, with_method = (sweep.spec.run_config(p.options) for p in s.points)
    assert plain.methods == ()
    assert [m.name for m in with_method.methods] == [name]


def test_methods_are_checked_against_the_registry() -> None:
    from dataclasses import dataclass

    from agents.methods import SmoothingMethod, method_names, register_method

    @dataclass
    class TinyMethod(SmoothingMethod):
        name: ClassVar[str] = "sweep-test-tiny"
        paper: ClassVar[str] = "none (a test method)"
        weight: float = 1.0

        def validate(self) -> None:
            if self.weight < 0:
                raise ValueError(f"weight must be >= 0, got {self.weight}")

    if "sweep-test-tiny" not in method_names():
        register_method(TinyMethod)

    def check(methods: Any) -> None:
        sweep.spec.run_config({"env": ENV_ID, "method": methods})

    check("sweep-test-tiny:weight=0.5")
    check(["none"])
    with pytest.raises(sweep.SpecError, match="unknown method 'nope'"):
        check(["sweep-test-tiny", "nope"])
    with pytest.raises(sweep.SpecError, match="no option"):
        check("sweep-test-tiny:wieght=1")
    with pytest.raises(sweep.SpecError, match="weight must be >= 0"):
        check("sweep-test-tiny:weight=-1")


@pytest.mark.parametrize("spec", sorted((REPO / "benchmarks" / "sweeps").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_shipped_specs_are_valid(spec: Path) -> None:
    s = sweep.load_spec(spec)
    size = 1
    for values in s.axes.values():
        size *= len(values)
    assert len(s.points) == size and s.name == spec.stem
    assert s.baseline in {p.label for p in s.points}  # compared against one of its own rows
    assert all(p.total_steps > 0 for p in s.points)
    assert "Budget" in spec.read_text()  # every spec states its cost on this machine


def test_dry_run_prints_the_grid_and_writes_nothing(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sweep"
    assert sweep.main([str(write_spec(tmp_path, SPEC)), "--out", str(out), "--dry-run"]) == 0
    printed = capsys.readouterr().out
    assert "4 points (2 actor x 2 seed)" in printed and "4 new" in printed
    assert "DoubleIntegrator-v0__mlp-sn__s1__" in printed and "--random-steps 100" in printed
    assert not out.exists()


# -- tiny sweeps, killed and rerun --------------------------------------------------------------


def _env() -> dict[str, str]:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", LIPSNET_CPP="0")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return env


def _points(sweep_dir: Path) -> list[Path]:
    return sorted(d for d in sweep_dir.iterdir() if (d / "point.json").is_file())


def _states(sweep_dir: Path) -> dict[str, str | None]:
    return {d.name: sweep.read_status(d).get("state") for d in _points(sweep_dir)}


def _snapshot(run_dir: Path) -> dict[str, Any]:
    return {name: ((run_dir / name).read_bytes(), (run_dir / name).stat().st_mtime_ns)
            for name in ("sweep_eval.json", "status.json", "checkpoint.pt", "progress.csv")}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_and_kill(argv: list[str], sweep_dir: Path, timeout: float = 300) -> dict[str, set[str]]:
    """Start a sweep in its own process group; SIGKILL it (and its local workers) as soon as
    one point is done and another is mid-way with a checkpoint. Returns the states then."""
    proc = subprocess.Popen([sys.executable, "-m", "agents.sweep", *argv, "--no-progress"],
                            env=_env(), cwd=REPO, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + timeout
    try:
        while True:
            assert time.monotonic() < deadline, "the sweep did not reach its mid-way point"
            assert proc.poll() is None, f"the sweep ended before it was killed: " \
                                        f"{proc.stderr.read().decode()[-2000:]}"
            if sweep_dir.is_dir():
                states = _states(sweep_dir)
                done = {n for n, s in states.items() if s == "done"}
                midway = {n for n, s in states.items()
                          if s == "running" and (sweep_dir / n / "checkpoint.pt").exists()}
                if done and midway:
                    break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    states = _states(sweep_dir)
    running = {n for n, s in states.items() if s == "running"}
    for n in running:  # Ray stops the dead driver's workers on its own; wait for them
        pid = sweep.read_status(sweep_dir / n).get("pid")
        while pid and _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.1)
    return {"done": {n for n, s in states.items() if s == "done"}, "running": running}


def check_rerun(sweep_dir: Path, spec: Path, before: dict[str, set[str]],
                extra: list[str]) -> None:
    """Rerun a killed sweep: finished points untouched, interrupted ones resumed, all done."""
    snapshots = {n: _snapshot(sweep_dir / n) for n in before["done"]}
    midway = {n for n in before["running"] if (sweep_dir / n / "checkpoint.pt").exists()}
    assert midway, "no point was killed after its first checkpoint"
    assert sweep.main([str(spec), "--out", str(sweep_dir), "--no-progress", *extra]) == 0
    states = _states(sweep_dir)
    assert len(states) == 4 and set(states.values()) == {"done"}
    for name, snap in snapshots.items():  # nothing finished was recomputed
        assert _snapshot(sweep_dir / name) == snap
        assert sweep.read_status(sweep_dir / name)["attempts"] == 1
    for name in midway:  # resumed from its checkpoint, not restarted
        status = sweep.read_status(sweep_dir / name)
        assert status["action"] == "resume" and status["attempts"] == 2
        assert status["resumed_from"] >= 100
        assert "attempt 2: resume" in (sweep_dir / name / "sweep.log").read_text()
    for name in states:  # nothing lost: one progress row per episode, in order, to the end
        rows = (sweep_dir / name / "progress.csv").read_text().strip().splitlines()[1:]
        steps = [int(r.split(",")[0]) for r in rows]
        assert steps == sorted(set(steps)) and steps[-1] <= 400
        assert [int(r.split(",")[1]) for r in rows] == list(range(1, len(rows) + 1))


def results(sweep_dir: Path) -> dict[str, Any]:
    return {d.name: json.loads((d / "sweep_eval.json").read_text())["results"]
            for d in _points(sweep_dir)}


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_spec(tmp_path_factory.mktemp("spec"), SPEC)


@pytest.fixture(scope="module")
def local_sweep(spec_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "sweep"
    before = run_and_kill([str(spec_file), "--out", str(out), "--workers", "2"], out)
    check_rerun(out, spec_file, before, ["--workers", "2"])
    return out


@pytest.mark.slow
def test_local_sweep_killed_and_rerun(local_sweep: Path, spec_file: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    # a third run has nothing left to do and changes nothing
    snap = {d.name: _snapshot(d) for d in _points(local_sweep)}
    assert sweep.main([str(spec_file), "--out", str(local_sweep), "--no-progress"]) == 0
    assert "0 finished now, 4 already finished" in capsys.readouterr().out
    assert {d.name: _snapshot(d) for d in _points(local_sweep)} == snap
    # the report has one row per actor, two seeds each, at both noise levels
    assert report_main([str(local_sweep), "--no-figures", "--resamples", "200"]) == 0
    md = (local_sweep / "report" / "report.md").read_text()
    data = load_sweep(local_sweep)
    assert data.rows == ["mlp", "mlp-sn"] and data.noise[ENV_ID] == ["0", "0.1"]
    assert not data.missing
    for row in ("mlp", "mlp-sn"):
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {row} |"))
        assert line.count("(n=2, range)") == 2


@pytest.mark.slow
def test_changed_evaluation_protocol_reevaluates_only(local_sweep: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    copy = tmp_path / "sweep"
    shutil.copytree(local_sweep, copy)
    spec = write_spec(tmp_path, SPEC.replace("obs_noise = [0, 0.1]", "obs_noise = [0.2]"))
    ckpts = {d.name: (d / "checkpoint.pt").stat().st_mtime_ns for d in _points(copy)}
    assert sweep.main([str(spec), "--out", str(copy), "--no-progress", "--workers", "2"]) == 0
    for d in _points(copy):
        assert (d / "checkpoint.pt").stat().st_mtime_ns == ckpts[d.name]  # not retrained
        assert list(json.loads((d / "sweep_eval.json").read_text())["results"]) == ["0.2"]
        assert sweep.read_status(d)["action"] == "evaluate"


def test_a_failed_point_does_not_stop_the_others(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    # An actor registered in this process only: the spec is valid here, and the point fails
    # in its (spawned) worker, which does not know the actor.
    from torch import nn

    from agents import actor_names, register_actor

    if "sweep-test-here-only" not in actor_names():
        register_actor("sweep-test-here-only",
                       lambda obs_dim, act_dim, hidden_sizes=(16,): nn.Sequential(
                           nn.Linear(obs_dim, act_dim), nn.Tanh()),
                       defaults={"hidden_sizes": [16]})
    text = ('[grid]\nseed = [0]\nvariant = [{label = "ok"}, {label = "bad", actor = '
            '"sweep-test-here-only"}]\n' + TRAIN.replace("400", "200") + "[eval]\nepisodes = 1\n")
    spec, out = write_spec(tmp_path, text), tmp_path / "sweep"
    assert sweep.main([str(spec), "--out", str(out), "--no-progress", "--workers", "1"]) == 1
    printed = capsys.readouterr().out
    assert "1 finished now" in printed and "1 failed" in printed
    bad = next(out.glob("*__bad__*"))
    status = sweep.read_status(bad)
    assert status["state"] == "failed" and (bad / "error.txt").is_file()
    assert f"failed: {bad.name}: {status['error']}" in printed  # listed with its error
    assert "unknown actor 'sweep-test-here-only'" in status["error"]  # the run's own message
    ok = next(out.glob("*__ok__*"))
    assert sweep.read_status(ok)["state"] == "done"
    # rerun: the failed point is listed, not retried; with --retry-failed it is
    assert sweep.main([str(spec), "--out", str(out), "--no-progress"]) == 1
    assert "not retried" in capsys.readouterr().out
    assert sweep.read_status(bad)["attempts"] == 1
    assert sweep.main([str(spec), "--out", str(out), "--no-progress", "--retry-failed"]) == 1
    assert sweep.read_status(bad)["attempts"] == 2
    assert sweep.read_status(ok)["attempts"] == 1


def _ray_exit() -> BaseException:
    """The SystemExit Ray's SIGTERM handler raises in a worker (its own helper when installed)."""
    try:
        from ray._raylet import raise_sys_exit_with_custom_error_message
    except ImportError:
        exc = SystemExit(1)
        exc.ray_terminate_msg = "The process receives a SIGTERM."  # type: ignore[attr-defined]
        return exc
    try:
        raise_sys_exit_with_custom_error_message("The process receives a SIGTERM.", 1)
    except SystemExit as exc:
        return exc
    raise AssertionError("Ray's helper did not raise")


@pytest.mark.parametrize("case", ["ray-exit", "ctrl-c", "cli-error"])
def test_a_stop_outside_training_is_resumable_not_a_failure(
        case: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A stop that reaches run_point itself (not agents.train's checkpointing handler) leaves
    # the point interrupted, so that a rerun resumes it; only a real error marks it failed.
    raised = {"ray-exit": _ray_exit(), "ctrl-c": KeyboardInterrupt(),
              "cli-error": SystemExit(2)}[case]

    def stopped(*args: Any, **kwargs: Any) -> Any:
        raise raised

    monkeypatch.setattr(sweep.point, "train_run", stopped)
    point = expand(SPEC).points[0]
    run_dir = tmp_path / point.name
    task = sweep.task_of(point, tmp_path, {"cpus": 1})
    if case == "ray-exit":  # Ray's request to exit goes on to Ray, recorded first
        with pytest.raises(SystemExit):
            sweep.run_point(task)
    else:
        result = sweep.run_point(task)
        assert result["state"] == {"ctrl-c": "interrupted", "cli-error": "failed"}[case]
    state = sweep.read_status(run_dir)["state"]
    assert state == ("failed" if case == "cli-error" else "interrupted")
    assert sweep.point_state(run_dir, point.eval) == ("failed" if case == "cli-error" else "new")


# -- Ray ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray_address() -> Any:
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'smoothgym[ray]')")
    saved = dict(os.environ)
    os.environ.update(_env())  # the runtime's workers inherit it: this tree, one thread
    os.environ.pop("RAY_ADDRESS", None)  # a runtime of the test's own, not one of the machine's
    os.environ.pop("RAY_worker_niceness", None)
    from agents.sweep.backends import start_local_ray

    start_local_ray(2)  # the runtime --backend ray starts
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()
        os.environ.clear()
        os.environ.update(saved)


@pytest.mark.slow
def test_ray_sweep_killed_and_rerun_matches_local(ray_address: str, spec_file: Path,
                                                  local_sweep: Path, tmp_path: Path) -> None:
    import ray

    # the runtime's workers run at the driver's priority, not Ray's default +15
    assert ray.get(ray.remote(lambda: os.nice(0)).remote()) == os.nice(0)
    out = tmp_path / "sweep"
    before = run_and_kill([str(spec_file), "--out", str(out), "--backend", "ray",
                           "--address", ray_address], out)
    check_rerun(out, spec_file, before, ["--backend", "ray"])  # reuses the running runtime
    # the same per-point results as the local backend, point by point (CPU, one thread each)
    assert results(out) == results(local_sweep)
    assert len(results(out)) == 4


def _gone(pid: int) -> bool:
    """Whether ``pid`` has exited (a zombie no one has reaped yet counts as exited)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return not _alive(pid)
    return state in ("Z", "X")


@pytest.mark.slow
def test_workers_stop_when_their_driver_is_killed(tmp_path: Path) -> None:
    """SIGKILL reaches the driver alone: its worker notices, checkpoints and stops."""
    spec = write_spec(tmp_path, 'name = "orphan"\n[grid]\nseed = [0]\n'
                      + TRAIN.replace("total_steps = 400", "total_steps = 10000000") + EVAL)
    out = tmp_path / "sweep"
    proc = subprocess.Popen([sys.executable, "-m", "agents.sweep", str(spec), "--out", str(out),
                             "--workers", "1", "--no-progress"], env=_env(), cwd=REPO,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 180
        point = None
        while point is None or not (point / "checkpoint.pt").exists():
            assert time.monotonic() < deadline and proc.poll() is None
            points = _points(out) if out.is_dir() else []
            point = points[0] if points else None
            time.sleep(0.1)
        worker = sweep.read_status(point)["pid"]
        os.kill(proc.pid, signal.SIGKILL)  # the driver only, not its process group
        proc.wait()
        while not _gone(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _gone(worker), "the worker outlived its driver"
        assert sweep.read_status(point)["state"] == "interrupted"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def test_a_locked_point_is_left_to_its_holder(tmp_path: Path) -> None:
    from agents.sweep.point import point_lock, run_point, task_of

    s = expand('name = "lock"\n[grid]\nseed = [0]\n' + TRAIN + EVAL)
    task = task_of(s.points[0], tmp_path, s.resources)
    run_dir = Path(task["dir"])
    run_dir.mkdir(parents=True)
    with point_lock(run_dir) as holder:
        assert holder is None
        result = run_point(task)
    assert result["state"] == "busy" and f"pid {os.getpid()}" in result["error"]
    assert sorted(p.name for p in run_dir.iterdir()) == [".point.lock"]  # nothing touched


def test_a_new_attempt_clears_the_last_attempts_exit_code_and_error(tmp_path: Path) -> None:
    """A point interrupted by a signal (status exit code 130) and then resumed to the end
    must not report that exit code beside its final state: status.json describes the
    current attempt, and only ``attempts`` accumulates (a population from an earlier
    attempt goes too)."""
    from agents.sweep.point import _start
    from agents.sweep.state import set_status

    run_dir = tmp_path / "point"
    run_dir.mkdir()
    set_status(run_dir, "interrupted", attempts=1, exit_code=130, error="stopped",
               population=["point", "other"])
    assert _start({"point": {"name": "point", "eval": {}}}, run_dir, started=1.0) == "new"
    status = sweep.read_status(run_dir)
    assert status["state"] == "running" and status["attempts"] == 2
    assert status.get("exit_code") is None and status["error"] is None
    assert "population" not in status
