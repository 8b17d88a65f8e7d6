"""benchmarks/paper_figures.py: the arrays behind figures 2 and 14 and the trajectory plot,
checked against independent computations, on tiny runs trained with the real CLI."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import agents.analysis.paper_figures as pf
from agents.algorithms.envs import make_env
from agents.analysis import stats
from agents.analysis.report import load_sweep
from agents.networks.actors import make_actor
from agents.runs.evaluate import ActorPolicy, load_policy
from agents.train import main as train_main
from smoothgym.dynamics.vehicle import PARAMS, reference_y

REPO = Path(__file__).resolve().parents[1]
DI = "SmoothGym/DoubleIntegrator-v0"
SINE = "SmoothGym/VehicleSine-v0"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _load_script():
    spec = importlib.util.spec_from_file_location("paper_figures",
                                                  REPO / "benchmarks" / "paper_figures.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["paper_figures"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


cli = _load_script()


def _train(out: Path, env: str, algo: str, actor: str, steps: int = 200) -> Path:
    code = train_main(["--algo", algo, "--env", env, "--actor", actor, "--total-steps",
                       str(steps), "--learning-starts", "64", "--eval-episodes", "0",
                       "--no-tensorboard", "--no-progress", "--threads", "1", "--out",
                       str(out)])
    assert code in (0, None)
    return out


@pytest.fixture(scope="module")
def di_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("di_runs")
    return {"mlp": _train(root / "mlp", DI, "infadp", "mlp"),
            "lipsnet": _train(root / "lipsnet", DI, "infadp", "lipsnet-l-env")}


@pytest.fixture(scope="module")
def sine_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _train(tmp_path_factory.mktemp("sine_run") / "mlp", SINE, "spil", "mlp", 160)


def _png(path: Path) -> None:
    assert path.is_file() and path.read_bytes()[:8] == PNG_MAGIC


# -- figure 2 -----------------------------------------------------------------------------------


def test_rollout_band_is_the_mean_and_std_of_independent_rollouts(di_runs) -> None:
    policy, _ = load_policy(di_runs["lipsnet"])
    start, noise, seed, n, steps = (0.4, -0.3), 0.2, 123, 4, 40
    r = pf.noisy_rollouts(policy, start, noise=noise, rollouts=n, seed=seed, steps=steps)
    # the same episodes one at a time through the public single-observation policy
    ref_actions = np.empty((n, steps))
    ref_states = np.empty((n, steps + 1, 2))
    for i in range(n):
        env = make_env(DI, noise)
        obs, _ = env.reset(seed=seed + i, options={"state": list(start)})
        ref_states[i, 0] = env.unwrapped.state
        for k in range(steps):
            a = np.clip(policy(obs), -5.0, 5.0).astype(np.float32)
            ref_actions[i, k] = a[0]
            obs, *_ = env.step(a)
            ref_states[i, k + 1] = env.unwrapped.state
    np.testing.assert_allclose(r.actions, ref_actions, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(r.states, ref_states, rtol=1e-5, atol=1e-6)
    assert np.all(r.states[:, 0] == np.array(start))
    np.testing.assert_allclose(r.times, 0.05 * np.arange(steps))
    mean, std = pf.action_band(r.actions)
    np.testing.assert_allclose(mean, ref_actions.mean(axis=0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(std, ref_actions.std(axis=0), rtol=1e-4, atol=1e-6)
    assert np.all(std > 0)  # the noise makes the rollouts differ


def test_action_band_ignores_steps_after_an_episode_ended() -> None:
    values = np.array([[1.0, 2.0, np.nan], [3.0, 6.0, np.nan], [5.0, np.nan, np.nan]])
    mean, std = pf.action_band(values)
    np.testing.assert_allclose(mean[:2], [3.0, 4.0])
    np.testing.assert_allclose(std[:2], [np.sqrt(8 / 3), 2.0])
    assert np.isnan(mean[2]) and np.isnan(std[2])


def test_k_map_is_the_actors_lipschitz_on_the_grid(di_runs) -> None:
    policy, _ = load_policy(di_runs["lipsnet"])
    km = pf.k_map(policy, half_width=1.0, n=5)
    assert km.scale == 1.0 and "env action units" in km.units
    np.testing.assert_allclose(km.x1, [-1.0, -0.5, 0.0, 0.5, 1.0])
    for j, x2 in enumerate(km.x2):
        for i, x1 in enumerate(km.x1):
            with torch.no_grad():
                k = float(policy.actor.lipschitz(torch.tensor([[x1, x2]],
                                                              dtype=torch.float32))[0, 0])
            assert km.k[j, i] == pytest.approx(k, rel=1e-6)


def test_k_map_of_a_tanh_actor_is_scaled_to_env_units() -> None:
    torch.manual_seed(0)
    actor = make_actor("lipsnet-l", 2, 1, {"k_init": 1.0})
    policy = ActorPolicy(actor, np.array([-5.0]), np.array([5.0]))
    km = pf.k_map(policy, half_width=0.5, n=3)
    with torch.no_grad():
        k = actor.lipschitz(torch.tensor([[-0.5, 0.5]])).item()
    assert km.scale == 5.0
    assert km.k[2, 0] == pytest.approx(5.0 * k, rel=1e-6)


def test_k_map_needs_a_lipschitz_actor(di_runs) -> None:
    policy, _ = load_policy(di_runs["mlp"])
    with pytest.raises(ValueError, match="lipschitz"):
        pf.k_map(policy)


def test_fig2_cli_writes_the_figure_and_is_seeded(di_runs, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib", reason="figures need matplotlib (the report extra)")
    base = ["fig2", "--mlp", str(di_runs["mlp"]), "--lipsnet", str(di_runs["lipsnet"]),
            "--rollouts", "3", "--steps", "25", "--grid", "6"]
    arrays = []
    for name in ("a", "b"):
        assert cli.main([*base, "--seed", "7", "--out", str(tmp_path / name)]) == 0
        _png(tmp_path / name / "fig2_double_integrator.png")
        arrays.append(dict(np.load(tmp_path / name / "fig2_double_integrator.npz")))
    a, b = arrays
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    mlp, _ = load_policy(di_runs["mlp"])
    other = pf.noisy_rollouts(mlp, (0.5, 0.5), noise=0.2, rollouts=3, seed=8, steps=25)
    assert not np.array_equal(a["mlp_actions"], other.actions)  # other seeds, other noise
    assert a["mlp_actions"].shape == (3, 25) and a["k"].shape == (6, 6)
    np.testing.assert_array_equal(a["lipsnet_action_mean"], a["lipsnet_actions"].mean(axis=0))
    np.testing.assert_array_equal(a["start"], [0.5, 0.5])


def test_fig2_rejects_bad_runs_before_any_rollout(di_runs, sine_run, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    cases = [(["--mlp", str(di_runs["mlp"]), "--lipsnet", str(di_runs["mlp"])], "lipschitz"),
             (["--mlp", str(sine_run), "--lipsnet", str(di_runs["lipsnet"])], "trained on"),
             (["--mlp", str(tmp_path / "nothing"), "--lipsnet", str(di_runs["lipsnet"])],
              "does not exist")]
    for argv, message in cases:
        with pytest.raises(SystemExit) as exc:
            cli.main(["fig2", *argv, "--out", str(tmp_path / "out")])
        assert exc.value.code == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "out" / "fig2_double_integrator.png").exists()


# -- figure 14 ----------------------------------------------------------------------------------

#: (row, seed) -> {noise label: (return, fluctuation)}; six seeds, one an outlier, so the IQM
#: (the mean of the middle four) differs from the mean.
LEVELS = ("0", "0.0001", "0.001", "0.01")
SCORES = {
    (row, seed): {n: (-0.06 - (1 + k) * 0.01 * (2 if row == "mlp" else 1) - 0.001 * seed
                      - (0.5 if seed == 3 else 0.0),
                      0.005 * (1 + k) * (3 if row == "mlp" else 1) + 0.001 * seed ** 2)
                  for k, n in enumerate(LEVELS)}
    for row in ("mlp", "lipsnet-l") for seed in range(6)
}
PROTOCOL = {"episodes": 2, "obs_noise": [float(n) for n in LEVELS]}


def make_sweep(root: Path) -> Path:
    """A sweep directory in agents.sweep's layout, as tests/test_report.py builds it."""
    points = []
    for i, ((row, seed), per_noise) in enumerate(SCORES.items()):
        name = f"VehicleSine-v0__{row}__s{seed}__{i:010d}"
        points.append({"index": i, "name": name, "key": f"{i:010d}", "env": SINE, "label": row,
                       "seed": seed, "axes": {}, "options": {}, "eval": PROTOCOL})
        (root / name).mkdir(parents=True)
        results = {n: {"return_mean": r, "fluctuation_mean": f} for n, (r, f)
                   in per_noise.items()}
        (root / name / "sweep_eval.json").write_text(json.dumps(
            {"episodes": 2, "protocol": PROTOCOL, "results": results, "point": name}))
        (root / name / "status.json").write_text(json.dumps({"state": "done"}))
    (root / "sweep.json").write_text(json.dumps({"name": "vehicle", "baseline": "mlp",
                                                 "points": points}))
    return root


def test_trends_are_agents_stats_on_the_sweeps_values(tmp_path: Path) -> None:
    data = load_sweep(make_sweep(tmp_path / "sweep"))
    for metric, col in (("return", 0), ("fluctuation", 1)):
        lines = pf.trends(data, SINE, metric, n_resamples=300, seed=3)
        assert set(lines) == {"mlp", "lipsnet-l"}
        for row, tr in lines.items():
            np.testing.assert_allclose(tr.x, [1e-4, 1e-3, 1e-2])  # "0" is not a table level
            for k, label in enumerate(LEVELS[1:]):
                values = [SCORES[(row, s)][label][col] for s in range(6)]
                iqm, low, high = stats.iqm_ci(values, n_resamples=300, seed=3)
                middle = sorted(values)[1:5]
                assert tr.iqm[k] == pytest.approx(iqm) == pytest.approx(np.mean(middle))
                assert (tr.low[k], tr.high[k]) == pytest.approx((low, high))
                assert tr.low[k] <= tr.iqm[k] <= tr.high[k] and tr.n[k] == 6
    only = pf.trends(data, SINE, "return", levels=[1e-3], n_resamples=300)
    assert only["mlp"].x.tolist() == [1e-3]
    with pytest.raises(ValueError, match="metric"):
        pf.trends(data, SINE, "reward")


def mpc_file(path: Path, reference: str, returns: list[float], fluct: list[float]) -> Path:
    """An MPC result as ``benchmarks/paper_4_2.py mpc`` / ``mpc_vehicle.py --json`` write it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"controller": "mpc", "reference": reference,
                                "returns": returns, "fluctuations": fluct}))
    return path


def test_mpc_reference_files(tmp_path: Path) -> None:
    b = mpc_file(tmp_path / "mpc.json", "double_line", [-0.1, -0.2], [0.01, 0.03])
    env, ref = pf.load_mpc_reference(b)
    assert env == "SmoothGym/VehicleDoubleLine-v0"
    assert ref == pytest.approx({"return": -0.15, "fluctuation": 0.02})
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"results": {}}))
    with pytest.raises(ValueError, match="not an MPC result"):
        pf.load_mpc_reference(bad)


def test_fig14_cli_draws_one_figure_per_task(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib", reason="figures need matplotlib (the report extra)")
    sweep = make_sweep(tmp_path / "sweep")
    mpc = mpc_file(tmp_path / "sine__mpc.json", "sine", [-0.0595], [0.0027])
    out = tmp_path / "figs"
    assert cli.main(["fig14", str(sweep), "--mpc", str(mpc), "--resamples", "200",
                    "--out", str(out)]) == 0
    _png(out / "fig14_VehicleSine-v0.png")
    d = np.load(out / "fig14_VehicleSine-v0.npz")
    assert float(d["return__mpc"]) == -0.0595 and float(d["fluctuation__mpc"]) == 0.0027
    values = [SCORES[("lipsnet-l", s)]["0.01"][1] for s in range(6)]
    assert d["fluctuation__lipsnet-l__iqm"][-1] == pytest.approx(stats.iqm(values))
    # --rows: only these rows, in this order
    assert cli.main(["fig14", str(sweep), "--rows", "lipsnet-l", "--resamples", "200",
                    "--out", str(tmp_path / "one")]) == 0
    one = np.load(tmp_path / "one" / "fig14_VehicleSine-v0.npz")
    assert {k.split("__")[1] for k in one.files if k.count("__") == 2} == {"lipsnet-l"}
    assert str(one["env"]) == "SmoothGym/VehicleSine-v0" and float(one["confidence"]) == 0.95
    with pytest.raises(SystemExit):
        cli.main(["fig14", str(sweep), "--rows", "nope", "--out", str(out)])
    assert "--rows ['nope']: not rows of the sweep" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli.main(["fig14", str(tmp_path / "no-sweep"), "--out", str(out)])
    assert exc.value.code == 2 and "holds no sweep" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["fig14", str(sweep), "--levels", "0.3", "--out", str(out)])
    assert "no env evaluated at the levels" in capsys.readouterr().err


def test_fig14_redraws_from_its_arrays_alone(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib", reason="figures need matplotlib (the report extra)")
    sweep = make_sweep(tmp_path / "sweep")
    mpc = mpc_file(tmp_path / "sine__mpc.json", "sine", [-0.0595], [0.0027])
    assert cli.main(["fig14", str(sweep), "--mpc", str(mpc), "--resamples", "200", "--out",
                     str(tmp_path / "a")]) == 0
    figures: list = []
    monkeypatch.setattr(pf._plt(), "close", figures.append)  # keep the figure to read it
    assert cli.main(["redraw", str(tmp_path / "a" / "fig14_VehicleSine-v0.npz"), "--setting",
                     "a test grid", "--out", str(tmp_path / "b")]) == 0
    monkeypatch.undo()
    a, b = (np.load(tmp_path / d / "fig14_VehicleSine-v0.npz") for d in ("a", "b"))
    assert set(b.files) == set(a.files)
    assert all(np.array_equal(a[k], b[k]) for k in a.files if k != "setting")
    assert str(a["setting"]) == "" and str(b["setting"]) == "a test grid"
    (fig,) = figures
    (title,) = [t.get_text() for t in fig.texts]  # the suptitle
    assert title.startswith("VehicleSine-v0: a test grid") and "paper figure 14's" not in title
    pf._plt().close(fig)
    with pytest.raises(SystemExit):  # not a figure's arrays: nothing drawn
        cli.main(["redraw", str(mpc), "--out", str(tmp_path / "c")])
    assert "not the arrays of a figure" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_fig14_reads_the_mpc_references_of_the_sweep(tmp_path: Path) -> None:
    sweep = make_sweep(tmp_path / "sweep")
    mpc_file(sweep / "references" / "mpc__VehicleSine-v0.json", "sine", [-0.05, -0.07],
             [0.002, 0.004])
    data, mpc = pf.load_results(sweep)
    assert SINE in data.envs
    assert mpc == {SINE: pytest.approx({"return": -0.06, "fluctuation": 0.003})}
    if importlib.util.find_spec("matplotlib") is not None:
        assert cli.main(["fig14", str(sweep), "--resamples", "200", "--out",
                        str(tmp_path / "figs")]) == 0
        d = np.load(tmp_path / "figs" / "fig14_VehicleSine-v0.npz")
        assert float(d["return__mpc"]) == pytest.approx(-0.06)


# -- trajectory ---------------------------------------------------------------------------------


def test_trajectory_starts_where_reset_puts_it_and_follows_the_policy(sine_run) -> None:
    policy, _ = load_policy(sine_run)
    seed, noise, steps = 31, 0.002, 15
    tr = pf.run_trajectory(pf.policy_controller(policy), SINE, seed=seed, noise=noise,
                           steps=steps)
    env = make_env(SINE, noise, make_kwargs={"init_errors": (0.0, 0.0, 0.0, 0.0)})
    obs, info = env.reset(seed=seed)
    assert tr.t[0] == info["t"] and tr.y[0] == info["ground_state"][0]
    assert tr.y[0] == pytest.approx(float(reference_y(info["t"], "sine")), abs=1e-12)
    assert tr.constraint[0] == pytest.approx(-0.1)  # on the reference
    steer = []
    for _ in range(len(tr.steer)):
        a = np.clip(policy(obs), -0.4, 0.4).astype(np.float32)
        steer.append(float(a[0]))
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    np.testing.assert_allclose(tr.steer, steer, rtol=1e-6, atol=1e-7)
    assert tr.y[-1] == info["ground_state"][0]
    np.testing.assert_allclose(tr.x, PARAMS.u * tr.t)
    np.testing.assert_allclose(np.diff(tr.t), PARAMS.dt)
    np.testing.assert_allclose(tr.constraint, np.abs(tr.y - tr.y_ref) - 0.1)
    x, y = pf.reference_path(SINE, 2.0, 4.0, n=5)
    np.testing.assert_allclose(x, PARAMS.u * np.linspace(2.0, 4.0, 5))
    np.testing.assert_allclose(y, 1.5 * np.sin(2 * np.pi * np.linspace(2.0, 4.0, 5) / 10))


def test_trajectory_cli_with_mpc_is_seeded(sine_run, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib", reason="figures need matplotlib (the report extra)")
    argv = ["trajectory", "--run", str(sine_run), "--mpc", "--mpc-iterations", "2",
            "--steps", "4", "--env", SINE]
    arrays = []
    for name in ("a", "b"):
        assert cli.main([*argv, "--out", str(tmp_path / name)]) == 0
        _png(tmp_path / name / "trajectory_VehicleSine-v0.png")
        arrays.append(dict(np.load(tmp_path / name / "trajectory_VehicleSine-v0.npz")))
    a, b = arrays
    assert a.keys() == b.keys() and "MPC__steer" in a and "mlp__y" in a
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert a["MPC__t"][0] == a["mlp__t"][0]  # the same start for every controller
    assert a["MPC__y"][0] == a["mlp__y"][0]
    with pytest.raises(SystemExit) as exc:
        cli.main(["trajectory", "--out", str(tmp_path / "c")])
    assert exc.value.code == 2 and "--run or --mpc" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["trajectory", "--run", str(sine_run), "--env",
                 "SmoothGym/VehicleDoubleLine-v0", "--out", str(tmp_path / "c")])
    assert "trained on" in capsys.readouterr().err


def test_trajectory_redraws_from_its_arrays_alone(sine_run, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib", reason="figures need matplotlib (the report extra)")
    assert cli.main(["trajectory", "--run", str(sine_run), "--steps", "4", "--noise", "0.01",
                     "--seed", "7", "--out", str(tmp_path / "a")]) == 0
    npz = tmp_path / "a" / "trajectory_VehicleSine-v0.npz"
    assert cli.main(["redraw", str(npz), "--out", str(tmp_path / "b")]) == 0
    a, b = (np.load(d / "trajectory_VehicleSine-v0.npz") for d in (tmp_path / "a",
                                                                    tmp_path / "b"))
    assert set(a.files) == set(b.files) and "mlp__steer" in a.files
    assert all(np.array_equal(a[k], b[k]) for k in a.files)
    assert float(b["noise"]) == 0.01 and int(b["seed"]) == 7  # kept, not the defaults


def test_trajectory_labels_name_sweep_points_by_their_row(tmp_path: Path) -> None:
    point, plain, twin = tmp_path / "p", tmp_path / "q", tmp_path / "r"
    for d in (point, plain, twin):
        d.mkdir()
    (point / "point.json").write_text(json.dumps({"label": "lipsnet-g-env unclipped"}))
    run = {"actor": "lipsnet-g-env"}
    assert cli._labels([(point, run), (plain, run)]) == ["lipsnet-g-env unclipped",
                                                        "lipsnet-g-env"]
    assert cli._labels([(plain, run), (twin, run)]) == ["lipsnet-g-env (q)", "lipsnet-g-env (r)"]
