"""End-to-end tests of ``agents.train`` / ``agents.evaluate``: files, resume, signals, errors."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.evaluate import main as evaluate_main
from agents.networks.actors import make_actor
from agents.runs.checkpoint import CHECKPOINT_FORMAT, load_file
from agents.runs.logger import CSV_COLUMNS
from agents.train import main as train_main

REPO = Path(__file__).resolve().parents[1]
CONTROL_ENVS = ["SmoothGym/DoubleIntegrator-v0", "SmoothGym/VehicleSine-v0",
                "SmoothGym/VehicleDoubleLine-v0"]
ACTORS = ["mlp", "mlp-sn", "lipsnet-g", "lipsnet-l"]
TINY = ["--random-steps", "100", "--learning-starts", "100", "--buffer-size", "2000",
        "--actor-hidden", "16", "16", "--critic-hidden", "16", "16", "--no-progress"]
TIMING = {"steps_per_s", "time_s"}


def tiny_args(env: str, actor: str, out: Path, steps: int = 300, *extra: str) -> list[str]:
    args = ["--env", env, "--actor", actor, "--total-steps", str(steps), "--out", str(out),
            *TINY, *extra]
    if actor == "lipsnet-l":
        args += ["--k-hidden", "8"]
    return args


def snapshot(run_dir: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run_dir)): p.read_bytes()
            for p in sorted(run_dir.rglob("*")) if p.is_file()}


def csv_rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "di-mlp"
    assert train_main(tiny_args(CONTROL_ENVS[0], "mlp", out, 400, "--eval-episodes", "2")) == 0
    return out


# -- short runs write their files -------------------------------------------------------------


@pytest.mark.parametrize("env_id", CONTROL_ENVS)
@pytest.mark.parametrize("actor", ACTORS)
def test_short_run_writes_its_files(env_id: str, actor: str, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert train_main(tiny_args(env_id, actor, out, 300, "--eval-episodes", "1")) == 0
    printed = capsys.readouterr().out
    assert "return" in printed and "fluctuation" in printed and "±" in printed
    config = json.loads((out / "config.json").read_text())
    assert (config["env"], config["actor"], config["total_steps"]) == (env_id, actor, 300)
    assert config["td3"]["random_steps"] == 100 and config["td3"]["batch_size"] == 100
    if actor.startswith("lipsnet"):  # the paper presets reached the actor
        expected = (1.0, 0.1) if "Double" in env_id and "Integrator" in env_id else (5.0, 1e-3)
        assert (config["actor_options"]["k_init"], config["actor_options"]["penalty"]) == \
            expected
    rows = csv_rows(out / "progress.csv")
    assert rows and list(rows[0]) == list(CSV_COLUMNS)
    assert all(r["fluctuation"] != "" and float(r["fluctuation"]) >= 0 for r in rows)
    assert int(rows[-1]["step"]) <= 300
    if actor.startswith("lipsnet") and int(rows[-1]["step"]) > 150:
        assert float(rows[-1]["k_mean"]) > 0
    ckpt = load_file(out / "checkpoint.pt", CHECKPOINT_FORMAT)
    assert ckpt["agent"]["counters"]["global_step"] == 300
    # 50-step iterations; updates follow every iteration that ends with >= 100 transitions
    assert ckpt["agent"]["counters"]["n_updates"] == 50 * len(range(100, 301, 50))
    evaluation = json.loads((out / "evaluation.json").read_text())
    level = next(iter(evaluation["results"].values()))
    assert {"return_mean", "return_std", "fluctuation_mean", "fluctuation_std"} <= set(level)
    assert any(p.name.startswith("events.out.tfevents") for p in (out / "tb").iterdir())


PAPER_SETUPS = [("SmoothGym/CartpoleSwingup-v0", "lipsnet-l"),
                ("SmoothGym/ReacherEasy-v0", "mlp-sn"),
                ("SmoothGym/CheetahRun-v0", "lipsnet-g"),
                ("SmoothGym/WalkerWalk-v0", "mlp"),
                ("SmoothGym/Humanoid-v0", "lipsnet-l")]


@pytest.mark.parametrize(("env_id", "actor"), PAPER_SETUPS)
def test_paper_setup_short_run(env_id: str, actor: str, tmp_path: Path) -> None:
    pytest.importorskip("mujoco", reason="the paper setups need MuJoCo")
    if "Humanoid" not in env_id:
        pytest.importorskip("dm_control", reason="DeepMind Control setups need dm_control")
    out = tmp_path / "run"
    args = tiny_args(env_id, actor, out, 100, "--eval-episodes", "0", "--train-freq", "50",
                     "--no-tensorboard")
    args[args.index("--random-steps") + 1] = "50"
    args[args.index("--learning-starts") + 1] = "50"
    assert train_main(args) == 0
    config = json.loads((out / "config.json").read_text())
    if actor.startswith("lipsnet"):
        assert config["actor_options"]["k_init"] == 50.0  # table 13
    ckpt = load_file(out / "checkpoint.pt", CHECKPOINT_FORMAT)
    assert ckpt["agent"]["counters"]["global_step"] == 100
    assert (out / "policy.pt").exists() and (out / "progress.csv").exists()


# -- resume equivalence -----------------------------------------------------------------------


@pytest.mark.parametrize("actor", ["mlp", "lipsnet-l"])
def test_resume_continues_exactly(actor: str, tmp_path: Path) -> None:
    env = CONTROL_ENVS[0]
    full, half = tmp_path / "full", tmp_path / "half"
    extra = ("--eval-episodes", "0", "--no-tensorboard")
    assert train_main(tiny_args(env, actor, full, 500, *extra)) == 0
    assert train_main(tiny_args(env, actor, half, 250, *extra)) == 0
    assert train_main(["--resume", str(half), "--total-steps", "500", "--no-progress",
                       "--no-tensorboard"]) == 0
    a = load_file(full / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    b = load_file(half / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    for key in ("actor", "actor_target", "critic", "critic_target"):
        assert a[key].keys() == b[key].keys()
        for name in a[key]:
            assert torch.equal(a[key][name], b[key][name]), (key, name)
    for key in ("actor_opt", "critic_opt"):
        for pid, state in a[key]["state"].items():
            for name, value in state.items():
                assert torch.equal(value, b[key]["state"][pid][name]), (key, pid, name)
    assert torch.equal(a["buffer"]["data"], b["buffer"]["data"])
    assert a["counters"] == b["counters"] and a["np_rng"] == b["np_rng"]
    strip = [{k: v for k, v in r.items() if k not in TIMING} for r in csv_rows(full /
                                                                               "progress.csv")]
    assert strip == [{k: v for k, v in r.items() if k not in TIMING}
                     for r in csv_rows(half / "progress.csv")]
    assert json.loads((half / "config.json").read_text())["total_steps"] == 500


def test_resume_drops_progress_rows_after_the_checkpoint(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert train_main(tiny_args(CONTROL_ENVS[0], "mlp", out, 400, "--eval-episodes", "0")) == 0
    rows = csv_rows(out / "progress.csv")
    with (out / "progress.csv").open("a") as f:  # a crash after the checkpoint logged more
        f.write("999999,99,0,0,0,0,0,,,,,,,0,0\n")
    assert train_main(["--resume", str(out), "--total-steps", "400", "--no-progress",
                       "--eval-episodes", "0"]) == 0
    assert csv_rows(out / "progress.csv") == rows


# -- signals ----------------------------------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.slow
def test_signal_checkpoints_then_resume_works(sig: signal.Signals, tmp_path: Path) -> None:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "agents.train",
           *tiny_args(CONTROL_ENVS[0], "mlp", out, 10_000_000, "--eval-episodes", "0",
                      "--no-tensorboard")]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        seen = 0  # the step of the latest episode logged before the signal
        while time.monotonic() < deadline and proc.poll() is None:
            progress = out / "progress.csv"
            lines = progress.read_text().splitlines() if progress.exists() else []
            if len(lines) >= 3:
                seen = int(lines[-1].split(",")[0])
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + sig, err
    assert "--resume" in err
    ckpt = load_file(out / "checkpoint.pt", CHECKPOINT_FORMAT)
    step = ckpt["agent"]["counters"]["global_step"]
    assert seen <= step < 10_000_000 and step % 50 == 0  # saved at an iteration boundary
    assert train_main(["--resume", str(out), "--total-steps", str(step + 100), "--no-progress",
                       "--no-tensorboard", "--eval-episodes", "0"]) == 0
    ckpt = load_file(out / "checkpoint.pt", CHECKPOINT_FORMAT)
    assert ckpt["agent"]["counters"]["global_step"] == step + 100


# -- bad input ----------------------------------------------------------------------------------


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    with pytest.raises(SystemExit) as info:
        train_main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    for needle in needles:
        assert needle in err, err
    return err


def test_bad_new_runs_fail_clearly_and_write_nothing(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    _fails(tiny_args("CartPole-v1", "mlp", out), capsys, "Box", "Discrete")
    _fails(tiny_args("SmoothGym/NoSuch-v0", "mlp", out), capsys, "unknown env id")
    err = _fails(tiny_args(CONTROL_ENVS[0], "resnet", out), capsys, "unknown actor")
    assert all(name in err for name in ACTORS)
    _fails(tiny_args(CONTROL_ENVS[0], "mlp", out, 300, "--k-init", "2"), capsys,
           "--k-init", "mlp")
    _fails(tiny_args(CONTROL_ENVS[0], "mlp", out, 300, "--gamma", "2"), capsys, "gamma")
    _fails(["--total-steps", "10", "--out", str(out)], capsys, "--env")
    assert not out.exists()


def test_existing_run_is_not_overwritten(trained_run: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    before = snapshot(trained_run)
    _fails(tiny_args(CONTROL_ENVS[0], "mlp", trained_run), capsys, "already holds a run",
           "--resume")
    assert snapshot(trained_run) == before


def test_corrupt_checkpoint_on_resume(trained_run: Path, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "copy"
    shutil.copytree(trained_run, run)
    data = (run / "checkpoint.pt").read_bytes()
    (run / "checkpoint.pt").write_bytes(data[: len(data) // 2])
    before = snapshot(run)
    _fails(["--resume", str(run), "--total-steps", "800"], capsys, "corrupt")
    assert snapshot(run) == before
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint at all")
    _fails(["--resume", str(run), "--total-steps", "800"], capsys, "checkpoint.pt")
    (run / "config.json").write_text("{broken")
    _fails(["--resume", str(run)], capsys, "config.json")
    _fails(["--resume", str(tmp_path / "nowhere")], capsys, "no such run")


def test_mismatched_checkpoint_on_resume(trained_run: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "other"
    assert train_main(tiny_args(CONTROL_ENVS[0], "lipsnet-g", other, 100,
                                "--eval-episodes", "0", "--no-tensorboard")) == 0
    run = tmp_path / "copy"
    shutil.copytree(trained_run, run)
    shutil.copy(other / "checkpoint.pt", run / "checkpoint.pt")
    before = snapshot(run)
    _fails(["--resume", str(run), "--total-steps", "800"], capsys, "different run")
    assert snapshot(run) == before
    # the config.json of the other run with this run's checkpoint: networks do not fit either
    shutil.copy(trained_run / "checkpoint.pt", run / "checkpoint.pt")
    cfg = json.loads((other / "config.json").read_text())
    (run / "config.json").write_text(json.dumps(cfg))
    _fails(["--resume", str(run), "--total-steps", "800"], capsys, "different run")
    # flags that contradict the saved run
    _fails(["--resume", str(trained_run), "--seed", "5"], capsys, "--seed")
    _fails(["--resume", str(trained_run), "--actor", "mlp-sn"], capsys, "--actor")
    _fails(["--resume", str(trained_run), "--total-steps", "10"], capsys, "below")


# -- evaluation -------------------------------------------------------------------------------


def _hand_rollout(run_dir: Path, noise: float, episodes: int, seed: int) -> tuple[list, list]:
    """Independent rollout: the actor by hand, gym.make, the metric formulas written out."""
    from smoothgym.wrappers import ObservationNoise

    policy = torch.load(run_dir / "policy.pt", weights_only=False)
    obs_dim, act_dim = policy["dims"]
    actor = make_actor(policy["run"]["actor"], obs_dim, act_dim, policy["run"]["actor_options"])
    actor.load_state_dict(policy["actor"])
    actor.eval()
    low, high = np.array(policy["action_low"]), np.array(policy["action_high"])
    env = gym.make(policy["run"]["env"])
    if noise > 0:
        env = ObservationNoise(env, noise)
    returns, flucts = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, actions, done = 0.0, [], False
        while not done:
            with torch.no_grad():
                a = actor(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()
            action = np.clip(low + (a + 1) / 2 * (high - low), low, high).astype(np.float32)
            actions.append(action)
            obs, r, term, trunc, _ = env.step(action)
            total += float(r)
            done = term or trunc
        acts = np.array(actions, dtype=np.float64)
        returns.append(total)
        flucts.append(float(np.mean(np.linalg.norm(np.diff(acts, axis=0), axis=1))))
    return returns, flucts


def test_evaluate_equals_a_hand_rollout(trained_run: Path, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eval.json"
    assert evaluate_main([str(trained_run), "--episodes", "3", "--obs-noise", "0", "0.1",
                          "--seed", "7", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "±" in table and "0.1" in table
    results = json.loads(out.read_text())["results"]
    assert set(results) == {"0", "0.1"}
    for label, noise in (("0", 0.0), ("0.1", 0.1)):
        returns, flucts = _hand_rollout(trained_run, noise, 3, 7)
        r = results[label]
        np.testing.assert_allclose(r["returns"], returns, rtol=1e-5)
        np.testing.assert_allclose(r["fluctuations"], flucts, rtol=1e-4)
        assert r["return_mean"] == pytest.approx(np.mean(returns), rel=1e-5)
        assert r["return_std"] == pytest.approx(np.std(returns), rel=1e-4, abs=1e-6)
        assert r["fluctuation_mean"] == pytest.approx(np.mean(flucts), rel=1e-4)
        assert r["fluctuation_std"] == pytest.approx(np.std(flucts), rel=1e-3, abs=1e-7)
    assert results["0"]["returns"] != results["0.1"]["returns"]  # the noise took effect


def test_train_summary_matches_evaluation_file(trained_run: Path) -> None:
    data = json.loads((trained_run / "evaluation.json").read_text())
    returns, flucts = _hand_rollout(trained_run, 0.0, 2, data["seed"])
    np.testing.assert_allclose(data["results"]["0"]["returns"], returns, rtol=1e-5)
    np.testing.assert_allclose(data["results"]["0"]["fluctuations"], flucts, rtol=1e-4)


def test_evaluate_bad_input(trained_run: Path, tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        evaluate_main([str(trained_run), "--obs-noise", "-1"])
    with pytest.raises(SystemExit) as info:
        evaluate_main([str(tmp_path / "missing")])
    assert info.value.code == 2 and "does not exist" in capsys.readouterr().err


# -- every argument and output path checked before any work -----------------------------------


def _exit2(main, argv: list[str], capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 or "usage:" in err, err  # one clear line (argparse adds usage)
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err
    return err


def test_bad_arguments_fail_before_any_work(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    env = CONTROL_ENVS[0]
    _exit2(train_main, tiny_args(env, "mlp", out, 300, "--eval-seed", "-5"), capsys,
           "--eval-seed", "-5")
    _exit2(train_main, tiny_args(env, "mlp", out, 300, "--threads", "0"), capsys, "--threads")
    _exit2(train_main, tiny_args(env, "mlp", out, 300, "--seed", "-1"), capsys, "--seed")
    assert not out.exists()
    a_file = tmp_path / "file"
    a_file.write_text("x")
    _exit2(train_main, tiny_args(env, "mlp", a_file / "run"), capsys, "--out", "is a file")
    _exit2(train_main, tiny_args(env, "mlp", a_file), capsys, "not a directory")
    # /proc accepts no new files, whoever runs the test (root ignores permission bits)
    _exit2(train_main, tiny_args(env, "mlp", Path("/proc/smoothgym-run")), capsys,
           "--out", "not writable")


def test_values_the_run_cannot_use_fail_before_any_work(
        trained_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    env = CONTROL_ENVS[0]
    _exit2(train_main, tiny_args(env, "mlp", out, 0), capsys, "--total-steps", "positive")
    _exit2(train_main, tiny_args(env, "mlp", out, 300, "--env-kwargs",
                                 '{"max_episode_steps": -1}'), capsys,
           "--env-kwargs", "max_episode_steps must be a positive integer, got -1")
    _exit2(train_main, tiny_args(env, "mlp", out, 300, "--seed", str(2**64)), capsys,
           "--seed must be at most 2**32 - 1", str(2**64))
    assert not out.exists()
    before = snapshot(trained_run)
    _exit2(train_main, ["--resume", str(trained_run), "--overwrite", "--no-progress"], capsys,
           "--resume", "--overwrite", "give one of them")
    assert snapshot(trained_run) == before


def test_bad_eval_seed_on_resume_keeps_the_config(trained_run: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "copy"
    shutil.copytree(trained_run, run)
    before = snapshot(run)
    _exit2(train_main, ["--resume", str(run), "--eval-seed", "-5"], capsys, "--eval-seed")
    assert snapshot(run) == before


def test_evaluate_checks_arguments_and_output_first(
        trained_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import agents.runs.evaluate as ev

    calls: list[int] = []
    real = ev.evaluate_policy
    monkeypatch.setattr(ev, "evaluate_policy", lambda *a, **k: calls.append(1) or real(*a, **k))
    _exit2(evaluate_main, [str(trained_run), "--seed", "-1"], capsys, "--seed")
    _exit2(evaluate_main, [str(trained_run), "--json", str(tmp_path)], capsys, "--json",
           "is a directory")
    _exit2(evaluate_main, [str(trained_run), "--json", "/proc/eval.json"], capsys, "--json",
           "not writable")
    a_file = tmp_path / "file"
    a_file.write_text("x")
    _exit2(evaluate_main, [str(trained_run), "--json", str(a_file / "e.json")], capsys,
           "is a file")
    assert calls == []  # nothing was evaluated


def test_results_are_kept_when_the_json_cannot_be_written(
        trained_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import agents.runs.files as ev

    target = tmp_path / "e.json"
    real = ev.atomic_json_save

    def failing(obj, path):  # the disk goes away after the checks passed
        if Path(path) == target:
            raise OSError(28, "No space left on device")
        return real(obj, path)

    monkeypatch.setattr(ev, "atomic_json_save", failing)
    monkeypatch.setattr(ev.tempfile, "tempdir", str(tmp_path / "fallback"))
    (tmp_path / "fallback").mkdir()
    assert evaluate_main([str(trained_run), "--episodes", "1", "--json", str(target)]) == 1
    err = capsys.readouterr().err
    saved = list((tmp_path / "fallback").glob("smoothgym-eval-*.json"))
    assert len(saved) == 1 and str(saved[0]) in err and "No space left" in err
    assert json.loads(saved[0].read_text())["results"]


def test_obs_noise_paper_and_train_are_distinct(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert train_main(tiny_args(CONTROL_ENVS[0], "mlp", out, 150, "--obs-noise", "0.05",
                                "--eval-episodes", "0", "--no-tensorboard")) == 0
    js = tmp_path / "e.json"
    assert evaluate_main([str(out), "--episodes", "2", "--obs-noise", "train", "paper",
                          "0.05", "--json", str(js)]) == 0
    results = json.loads(js.read_text())["results"]
    assert set(results) == {"train (0.05)", "paper", "0.05"}
    assert results["train (0.05)"]["returns"] == results["0.05"]["returns"]
    assert results["paper"]["returns"] != results["0.05"]["returns"]  # the env's 0.2 noise
    assert evaluate_main([str(out), "--episodes", "2", "--json", str(js)]) == 0
    assert set(json.loads(js.read_text())["results"]) == {"train (0.05)"}  # the default


# -- no dead ends -------------------------------------------------------------------------------


def test_a_run_stopped_before_its_first_checkpoint_has_a_way_out(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    env = CONTROL_ENVS[0]
    ref, out = tmp_path / "ref", tmp_path / "run"
    extra = ("--eval-episodes", "0", "--no-tensorboard")
    assert train_main(tiny_args(env, "mlp", ref, 200, *extra)) == 0
    assert train_main(tiny_args(env, "mlp", out, 200, *extra)) == 0
    for name in ("checkpoint.pt", "policy.pt"):  # as if killed before the first checkpoint
        (out / name).unlink()
    (out / "progress.csv").write_text("step,episode\n12,1\n25,,")
    err = _exit2(train_main, tiny_args(env, "mlp", out, 200, *extra), capsys,
                 "already holds a run", "--overwrite", "--resume")
    assert "step 0" in err
    assert train_main(["--resume", str(out), "--no-progress", "--no-tensorboard"]) == 0
    assert "no checkpoint yet" in capsys.readouterr().err
    a = load_file(ref / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    b = load_file(out / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    assert all(torch.equal(a["actor"][k], b["actor"][k]) for k in a["actor"])
    strip = [{k: v for k, v in r.items() if k not in TIMING}
             for r in csv_rows(ref / "progress.csv")]
    assert strip == [{k: v for k, v in r.items() if k not in TIMING}
                     for r in csv_rows(out / "progress.csv")]
    keep = out / "notes.txt"
    keep.write_text("mine")
    assert train_main(tiny_args(env, "mlp", out, 100, "--overwrite", *extra)) == 0
    assert load_file(out / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]["counters"][
        "global_step"] == 100
    assert keep.read_text() == "mine"  # --overwrite removes only the run's own files


def test_progress_after_resume_drops_torn_rows_and_uses_one_line_ending(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert train_main(tiny_args(CONTROL_ENVS[0], "mlp", out, 400, "--eval-episodes", "0",
                                "--no-tensorboard")) == 0
    raw = (out / "progress.csv").read_bytes()
    assert b"\r" not in raw
    rows = csv_rows(out / "progress.csv")
    with (out / "progress.csv").open("ab") as f:  # killed while writing the next row
        f.write(b"25,,,,,,,,,,\r\n410,7,-3.5")
    assert train_main(["--resume", str(out), "--total-steps", "500", "--no-progress",
                       "--eval-episodes", "0", "--no-tensorboard"]) == 0
    raw = (out / "progress.csv").read_bytes()
    assert b"\r" not in raw and raw.endswith(b"\n")
    after = csv_rows(out / "progress.csv")
    assert after[: len(rows)] == rows
    assert all(r["return"] != "" and r["length"] != "" for r in after)
    assert [int(r["step"]) for r in after] == sorted(int(r["step"]) for r in after)
