"""The paper's section 4.1 / 4.2 grids through agents.sweep: the specs resolve to tables 9 and
10, [eval] env_kwargs reach agents.evaluate, a tiny INFADP sweep runs end to end, and the
paper-format tables equal agents.analysis.stats on the same scores."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomllib

from agents import sweep
from agents.analysis import stats
from agents.analysis.report import load_sweep
from agents.runs.evaluate import evaluate_policy, load_policy

REPO = Path(__file__).resolve().parents[1]
SPECS = REPO / "benchmarks" / "sweeps"
DI = "SmoothGym/DoubleIntegrator-v0"
# One test worker runs this module (pytest -n with --dist loadgroup): the tiny INFADP sweep (a
# module fixture) is made once.
pytestmark = pytest.mark.xdist_group("paper-grids")


def resolved(point: sweep.Point) -> Any:
    """The RunConfig agents.train would record in the point's config.json."""
    return sweep.spec.run_config(point.options)


# -- the specs ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "train_noise"), [("paper_4_1", 0.2), ("paper_4_1_clean", 0)])
def test_paper_4_1_specs_are_table_9_with_the_presets(name: str, train_noise: float) -> None:
    s = sweep.load_spec(SPECS / f"{name}.toml")
    assert {(p.axes["actor"], p.seed) for p in s.points} == {
        (a, seed) for a in ("mlp", "mlp-sn", "lipsnet-g-env", "lipsnet-l-env")
        for seed in range(5)} and len(s.points) == 20
    from agents.algorithms.infadp import INFADPConfig

    table_9 = INFADPConfig()
    assert (table_9.batch_size, table_9.gamma, table_9.tau, table_9.train_freq,
            table_9.prediction_steps, table_9.actor_lr, table_9.critic_lr) == \
        (64, 0.99, 0.2, 8, 1, 3e-5, 8e-5)
    # where table 9 is silent, the original implementation's values (the env's table)
    original = {**table_9.to_dict(), "reward_scale": 0.1, "alternate_updates": True}
    for p in s.points[:4]:
        run = resolved(p)
        assert run.algo == "infadp" and run.algo_config.to_dict() == original
        assert run.obs_noise == train_noise and run.total_steps == 2_800_000
        assert (run.eval_every, run.best_after, run.eval_seed) == (50_000, 0.2, 20_000)
        opts = run.actor_options
        if p.axes["actor"].startswith("lipsnet"):
            assert (opts["k_init"], opts["penalty"], opts["eps"]) == (1.0, 0.1, 1e-4)
            assert opts["init"] == "original"
        if p.axes["actor"] == "mlp-sn":
            assert opts["layer_norms"] == 1.0
    # the actor presets are not repeated in the spec
    spec = tomllib.loads((SPECS / f"{name}.toml").read_text())
    assert not {"k_init", "penalty", "layer_norms"} & set(spec["train"])
    assert spec["eval"] == {"episodes": 30, "obs_noise": [0.01, 0.05, 0.1, 0.2, 0.3],
                            "seed": 10000, "env_kwargs": {"init_low": -0.5, "init_high": 0.5},
                            "extra_env_kwargs": {"train_space": {"init_low": -1.0,
                                                                 "init_high": 1.0}}}


def test_paper_4_2_spec_is_table_10_with_the_presets() -> None:
    s = sweep.load_spec(SPECS / "paper_4_2.toml")
    assert len(s.points) == 2 * 3 * 3
    from agents.algorithms.spil import SPILConfig

    table_10 = SPILConfig()
    assert (table_10.prediction_steps, table_10.tau, table_10.actor_lr, table_10.k_lr,
            table_10.critic_lr, table_10.exploration_noise) == (10, 0.005, 3e-4, 1e-4, 3e-4,
                                                                0.2)
    for p in s.points[:6]:
        run = resolved(p)
        # table 10, with the model applying the unclipped steering (the original's model)
        assert run.algo == "spil" and run.algo_config.to_dict() == {**table_10.to_dict(),
                                                             "rollout_clip": False}
        assert run.obs_noise == 0.002
        if p.axes["actor"].startswith("lipsnet"):
            assert (run.actor_options["k_init"], run.actor_options["penalty"]) == (5.0, 1e-3)
    assert sweep.spec.eval_protocol(s.points[0].eval).env_kwargs == \
        {"init_errors": [0, 0, 0, 0]}


#: The section 4.3 / 4.4 specs beyond the first four grids: spec -> (the grid whose protocol
#: (budget, training noise, [eval]) it keeps, its rows).
REMAINING = {
    "dmc_methods_reacher": ("dmc_reacher_noise", [
        "mlp", "lipsnet-l", "lipsnet-g", "lipsnet-l k_init 5", "caps", "l2c2", "mlp-sn",
        "lipsnet++", "action-penalty", "action-filter"]),
    "dmc_methods_cartpole": ("dmc_cartpole_noise", [
        "mlp", "lipsnet-l", "lipsnet-g", "caps", "l2c2", "lipsnet++", "action-penalty",
        "action-filter"]),
    "dmc_reacher_mlp_sn": ("dmc_reacher_clean", ["mlp", "mlp-sn 5.0", "mlp-sn 5.5",
                                                 "mlp-sn 5.8", "mlp-sn 6.0"]),
    "dmc_cartpole_reward_penalty": ("dmc_cartpole_clean", [
        "mlp", "action-penalty alpha=0.01", "action-penalty alpha=0.1", "action-penalty alpha=1"]),
    "dmc_cartpole_learning_starts": ("dmc_cartpole_clean", ["mlp", "mlp learning_starts=25000"]),
    "dmc_cartpole_caps_sigma": ("dmc_cartpole_noise", ["mlp", "caps sigma=0.02",
                                                       "caps sigma=0.002"]),
    "dmc_reacher_lipsnetpp_filter": ("dmc_reacher_noise", [
        "mlp", "lipsnet++ filter_penalty=0.01", "lipsnet++ filter_penalty=0.001"]),
    "dmc_reacher_noise_learning_starts": ("dmc_reacher_noise", [
        "mlp", "mlp learning_starts=25000", "lipsnet-l", "lipsnet-l learning_starts=25000"]),
    "dmc_cheetah_noise": ("dmc_reacher_noise", ["mlp", "lipsnet-l", "lipsnet-g"]),
    "dmc_cheetah_clean": ("dmc_reacher_clean", ["mlp", "lipsnet-l", "lipsnet-g"]),
    "dmc_walker_noise": ("dmc_reacher_noise", ["mlp", "lipsnet-l", "lipsnet-g"]),
    "dmc_walker_clean": ("dmc_reacher_clean", ["mlp", "lipsnet-l", "lipsnet-g"]),
    "humanoid": ("dmc_reacher_clean", ["mlp", "lipsnet-l"]),
}


@pytest.mark.parametrize("name", sorted(REMAINING))
def test_remaining_4_3_and_4_4_specs_keep_the_grids_protocol(name: str) -> None:
    """Table 13's TD3, 5 seeds per row trained as one population, and the budget, training
    noise and [eval] of the grid they stand beside (cheetah, walker, Humanoid: 1M steps)."""
    from agents.algorithms.td3 import TD3Config
    from agents.sweep.groups import population_groups

    other, labels = REMAINING[name]
    s, like = sweep.load_spec(SPECS / f"{name}.toml"), sweep.load_spec(SPECS / f"{other}.toml")
    assert sorted({p.label for p in s.points}) == sorted(labels) and s.baseline == "mlp"
    groups = population_groups([(p, "new") for p in s.points], s.population_size)
    assert [([p.label for p in g], [p.seed for p in g]) for g in groups] == \
        [([label] * 5, [0, 1, 2, 3, 4]) for label in labels]
    budget = like.points[0].total_steps if name.startswith(("dmc_methods", "dmc_cartpole",
                                                             "dmc_reacher")) else 1_000_000
    table_13 = TD3Config().to_dict()
    for p in s.points:
        run = resolved(p)
        warm_up = {"learning_starts": 25_000} if "learning_starts" in p.label else {}
        assert run.algo == "td3" and run.algo_config.to_dict() == {**table_13, **warm_up}
        assert run.total_steps == budget and run.eval_every == 10_000
        assert run.obs_noise == resolved(like.points[0]).obs_noise
        assert p.eval == like.points[0].eval
        if p.label == "lipsnet-l":  # the env presets: K_init 50, table 14's lambda
            lam = {"SmoothGym/CheetahRun-v0": 1e-7,
                   "SmoothGym/CartpoleSwingup-v0": 1e-3}.get(p.env, 1e-5)
            assert (run.actor_options["k_init"], run.actor_options["penalty"]) == (50.0, lam)


@pytest.mark.parametrize(("name", "actor", "k_inits"), [
    ("dmc_reacher_noise_k_init", "lipsnet-l", [5.0, 1.0]),
    ("dmc_reacher_noise_lipsnet_g_k_init", "lipsnet-g", [5.0])])
def test_k_init_specs_change_only_k_init_from_the_reacher_noise_grid(
        name: str, actor: str, k_inits: list[float]) -> None:
    """The K_init experiments: the actor at each K_init, 5 seeds as one population, with
    everything else (table 13, table 14's lambda, budget, noise, [eval]) the first grid's."""
    from agents.sweep.groups import population_groups

    s, like = (sweep.load_spec(SPECS / f"{n}.toml") for n in (name, "dmc_reacher_noise"))
    first = resolved(next(p for p in like.points if p.label == actor))
    labels = [f"{actor} k_init {k:g}" for k in k_inits]
    groups = population_groups([(p, "new") for p in s.points], s.population_size)
    assert [([p.label for p in g], [p.seed for p in g]) for g in groups] == \
        [([label] * 5, [0, 1, 2, 3, 4]) for label in labels]
    for p in s.points:
        run = resolved(p)
        k_init = k_inits[labels.index(p.label)]
        assert run.actor == actor and run.actor_options == {**first.actor_options,
                                                            "k_init": k_init}
        assert run.algo_config == first.algo_config and run.obs_noise == first.obs_noise
        assert (run.total_steps, run.eval_every) == (first.total_steps, first.eval_every)
        assert p.eval == like.points[0].eval


#: Rows of the remaining specs that other grids than their first one have run (copied in).
ALSO_COPIED = {"dmc_methods_reacher": {"lipsnet-l k_init 5": "dmc_reacher_noise_k_init"}}


@pytest.mark.parametrize(("name", "other"), [
    (name, other) for name, (other, _) in REMAINING.items()
    if name.startswith(("dmc_methods", "dmc_cartpole", "dmc_reacher"))])
def test_baseline_rows_are_the_first_grids_mlp_points(name: str, other: str) -> None:
    """The MLP rows, and every other row the first grid (or :data:`ALSO_COPIED`'s) has too, are
    that grid's points (the same names, hashes and [eval]), so its finished points copied in
    are done, as the specs' headers say."""
    points = sweep.load_spec(SPECS / f"{name}.toml").points
    labels = {p.label for p in points}
    first = {p.label for p in sweep.load_spec(SPECS / f"{other}.toml").points}
    copied = {**{label: other for label in first & labels}, **ALSO_COPIED.get(name, {})}
    assert "mlp" in copied and set(copied) <= labels
    for label, grid in copied.items():
        theirs = sweep.load_spec(SPECS / f"{grid}.toml").points
        ours = [(p.name, p.config_hash, p.eval) for p in points if p.label == label]
        assert ours == [(p.name, p.config_hash, p.eval) for p in theirs if p.label == label]
        assert len(ours) == 5


def test_remaining_4_3_specs_set_the_documented_constants() -> None:
    """CAPS's sigma at table 15's level, table 18's layer norms, table 16's alphas, the other
    methods' documented defaults."""
    def rows(name: str) -> dict[str, Any]:
        return {p.label: resolved(p) for p in sweep.load_spec(SPECS / f"{name}.toml").points
                if p.seed == 0}

    def method(run: Any) -> tuple[str, dict[str, Any]]:
        (spec,) = run.methods
        return spec.name, dict(spec.options)

    reacher, cartpole = rows("dmc_methods_reacher"), rows("dmc_methods_cartpole")
    for runs, sigma in ((reacher, 0.001), (cartpole, 0.2)):
        assert method(runs["caps"]) == ("caps", {"lambda_t": 0.1, "lambda_s": 0.5,
                                                 "sigma": sigma})
        assert method(runs["l2c2"])[1] == {"lambda_min": 1e-5, "lambda_max": 1e-3,
                                           "scale": 1.0, "critic_gain": 1.0}
        name, opts = method(runs["lipsnet++"])
        assert (opts["history"], opts["hidden_sizes"], opts["filter_penalty"],
                opts["jacobian_penalty"]) == (20, [64, 64], 0.1, 1e-3)
        assert method(runs["action-penalty"]) == ("action-penalty", {"alpha": 0.1})
        assert method(runs["action-filter"]) == ("action-filter", {"beta": 0.5,
                                                                   "observe": True})
        assert runs["mlp"].methods == () and runs["mlp"].actor == "mlp"
    # the checks of one constant: the methods grid's method but for that option
    for name, base, option, values in (
            ("dmc_cartpole_caps_sigma", cartpole["caps"], "sigma", (0.02, 0.002)),
            ("dmc_reacher_lipsnetpp_filter", reacher["lipsnet++"], "filter_penalty",
             (0.01, 0.001))):
        varied, (base_name, base_options) = rows(name), method(base)
        for value in values:
            assert method(varied[f"{base_name} {option}={value:g}"]) == (
                base_name, {**base_options, option: value})
    assert reacher["mlp-sn"].actor_options["layer_norms"] == [5.8, 5.8, 5.8]
    for label, run in rows("dmc_reacher_mlp_sn").items():
        if label != "mlp":
            assert run.actor_options["layer_norms"] == [float(label.split()[1])] * 3
    penalty = rows("dmc_cartpole_reward_penalty")
    assert sorted(method(r)[1]["alpha"] for label, r in penalty.items() if label != "mlp") == \
        [0.01, 0.1, 1.0]


# -- [eval] env_kwargs in a spec ----------------------------------------------------------------

TINY_TRAIN = f"""
[train]
env = "{DI}"
algo = "infadp"
total_steps = 300
checkpoint_every = 100
learning_starts = 100
batch_size = 16
buffer_size = 1000
actor_hidden = [16, 16]
critic_hidden = [16, 16]
prediction_steps = 2
rollout_obs = "clean"
alternate_updates = true
"""
TINY_EVAL = """
[eval]
episodes = 3
obs_noise = [0, 0.1]
seed = 10000
env_kwargs = { init_low = -0.5, init_high = 0.5 }
"""
TINY = 'name = "tiny_infadp"\n[grid]\nactor = ["mlp", "lipsnet-l-env"]\n' + TINY_TRAIN + \
    TINY_EVAL


def test_an_inline_table_is_the_flags_json() -> None:
    from agents.runs.options import command_line

    s = sweep.expand(tomllib.loads(TINY))
    protocol = sweep.spec.eval_protocol(s.points[0].eval)
    assert protocol.env_kwargs == {"init_low": -0.5, "init_high": 0.5}
    # the same table as its JSON text (the flag's form) reads the same
    as_text = TINY.replace("env_kwargs = { init_low = -0.5, init_high = 0.5 }",
                           "env_kwargs = '{\"init_low\": -0.5, \"init_high\": 0.5}'")
    assert sweep.spec.eval_protocol(sweep.expand(tomllib.loads(as_text)).points[0].eval) == \
        protocol
    train = command_line(sweep.spec.point_options(s.points[0].options)).split()
    for words in (["--algo", "infadp"], ["--prediction-steps", "2"],
                  ["--rollout-obs", "clean"], ["--alternate-updates"]):
        assert train[train.index(words[0]):train.index(words[0]) + len(words)] == words


@pytest.mark.parametrize(("table", "needle"), [
    ("{ init_lo = -0.5 }", "unexpected keyword argument 'init_lo'"),
    ("{ init_low = 1.0, init_high = -1.0 }", "low must be <= high"),
    ("'[1, 2]'", "expected a JSON object"),
    ("'{init_low: 1}'", "not valid JSON"),
])
def test_bad_env_kwargs_in_a_spec_fail_before_anything_runs(table: str, needle: str) -> None:
    text = TINY.replace("env_kwargs = { init_low = -0.5, init_high = 0.5 }",
                        f"env_kwargs = {table}")
    with pytest.raises(sweep.SpecError, match="env_kwargs|env-kwargs") as info:
        sweep.expand(tomllib.loads(text))
    assert needle in str(info.value)


# -- a tiny INFADP sweep, end to end ------------------------------------------------------------


@pytest.fixture(scope="module")
def infadp_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    spec = tmp_path_factory.mktemp("spec") / "tiny.toml"
    spec.write_text(TINY)
    out = tmp_path_factory.mktemp("sweeps") / "tiny"
    assert sweep.main([str(spec), "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    return out


def test_a_tiny_infadp_sweep_runs_end_to_end(infadp_sweep: Path) -> None:
    points = json.loads((infadp_sweep / "sweep.json").read_text())["points"]
    assert [p["label"] for p in points] == ["mlp", "lipsnet-l-env"]
    for p in points:
        run_dir = infadp_sweep / p["name"]
        assert json.loads((run_dir / "status.json").read_text())["state"] == "done"
        config = json.loads((run_dir / "config.json").read_text())
        assert config["algo"] == "infadp" and config["total_steps"] == 300
        assert {k: config["infadp"][k] for k in ("prediction_steps", "rollout_obs",
                                              "alternate_updates", "batch_size")} == \
            {"prediction_steps": 2, "rollout_obs": "clean", "alternate_updates": True,
             "batch_size": 16}
        if p["label"] == "lipsnet-l-env":  # the env's preset, not given in the spec
            assert (config["actor_options"]["k_init"], config["actor_options"]["penalty"]) \
                == (1.0, 0.1)
        result = json.loads((run_dir / "sweep_eval.json").read_text())
        assert result["env_kwargs"] == {"init_low": -0.5, "init_high": 0.5}
        assert sorted(result["results"]) == ["0", "0.1"]
        # the sweep's numbers are those of the policy evaluated from U[-0.5, 0.5]^2
        policy, run = load_policy(run_dir)
        for noise in (0, 0.1):
            direct = evaluate_policy(policy, run["env"], episodes=3, obs_noise=noise,
                                     seed=10000, make_kwargs=result["env_kwargs"])
            assert result["results"][f"{noise:g}"]["returns"] == direct.returns
        wide = evaluate_policy(policy, run["env"], episodes=3, seed=10000)
        assert result["results"]["0"]["returns"] != wide.returns
    data = load_sweep(infadp_sweep)
    assert not data.missing and data.rows == ["mlp", "lipsnet-l-env"]
    assert len(data.sample(DI, "0.1", "lipsnet-l-env", "return")) == 1


# -- the paper-format tables --------------------------------------------------------------------


@pytest.fixture
def scripts(monkeypatch: pytest.MonkeyPatch) -> Any:
    """benchmarks/paper_4_1.py and paper_4_2.py as modules (they import their neighbours)."""
    import importlib

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    return importlib.import_module("paper_4_1"), importlib.import_module("paper_4_2")


def synthetic_sweep(root: Path, env: str, actors: list[str], seeds: int,
                    protocol: dict[str, Any], train_noise: float | str,
                    rng: np.random.Generator,
                    skip: tuple[str, int] | None = None,
                    variants: dict[str, str] | None = None) -> dict[tuple[str, str, str], list]:
    """A sweep directory as agents.sweep writes it, with random scores; returns them as
    ``{(actor, noise label, metric): [score per seed]}``. ``variants``: row labels among
    ``actors`` that are a spec's [grid] variant rows, with the actor each one runs."""
    variants = variants or {}
    points, scores = [], {}
    labels = [x if isinstance(x, str) else f"{x:g}" for x in protocol["obs_noise"]]
    for actor in actors:
        axis = "variant" if actor in variants else "actor"
        for seed in range(seeds):
            name = f"{env.split('/')[-1]}__{actor.replace(' ', '-')}__s{seed}__0123456789"
            points.append({"index": len(points), "name": name, "key": "0123456789",
                           "env": env, "label": actor, "seed": seed,
                           "axes": {axis: actor, "seed": seed},
                           "options": {"env": env, "algo": "spil" if "Vehicle" in env
                                       else "infadp", "actor": variants.get(actor, actor),
                                       "seed": seed, "obs_noise": train_noise,
                                       "total_steps": 1000},
                           "eval": protocol})
            run_dir = root / name
            run_dir.mkdir(parents=True)
            if skip == (actor, seed):  # a point that has not finished
                (run_dir / "status.json").write_text(json.dumps({"state": "running"}))
                continue
            results = {}
            for label in labels:
                r, f = float(rng.normal(-1, 0.3)), float(rng.uniform(0.01, 0.2))
                # the episodes' returns spread evenly about their mean r, 1 apart end to end
                returns = (r + np.linspace(-0.5, 0.5, protocol["episodes"])).tolist()
                results[label] = {"return_mean": r, "fluctuation_mean": f, "returns": returns}
                scores.setdefault((actor, label, "return"), []).append(r)
                scores.setdefault((actor, label, "fluctuation"), []).append(f)
            (run_dir / "sweep_eval.json").write_text(json.dumps(
                {"protocol": protocol, "episodes": protocol["episodes"], "results": results,
                 "point": name}))
            (run_dir / "status.json").write_text(json.dumps({"state": "done"}))
    (root / "sweep.json").write_text(json.dumps({"name": root.name, "baseline": "mlp",
                                                 "points": points}))
    return scores


def rows(markdown: str) -> dict[tuple[str, str], list[str]]:
    """Table rows by (noise, actor): the cells after those two."""
    out = {}
    for line in markdown.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 9 and cells[0] not in ("noise", "---"):
            out[(cells[0], cells[1])] = cells[2:]
    return out


def test_4_1_table_is_agents_stats_beside_the_paper(scripts: Any, tmp_path: Path) -> None:
    paper_4_1, _ = scripts
    protocol = {"episodes": 2, "obs_noise": [0.01, 0.2], "seed": 10000,
                "env_kwargs": {"init_low": -0.5, "init_high": 0.5}}
    actors = ["mlp", "mlp-sn", "lipsnet-g-env", "lipsnet-l-env"]
    scores = synthetic_sweep(tmp_path / "s41", DI, actors, 5, protocol, 0.2,
                             np.random.default_rng(0), skip=("mlp-sn", 4))
    text = paper_4_1.report([tmp_path / "s41"])
    got = rows(text)
    assert "1 of 20 runs have no result yet (1 running)" in text
    assert "trained with noise U(-0.2, 0.2)" in text
    assert "### INFADP trained" in text  # the points' --algo names the table
    for actor in actors:
        for noise in ("0.01", "0.2"):
            cells = got[(noise, actor)]
            ret, flu = scores[(actor, noise, "return")], scores[(actor, noise, "fluctuation")]
            assert cells[0] == str(len(ret)) == ("4" if actor == "mlp-sn" else "5")
            # IQM by hand: floor(n / 4) = 1 score cut from each end, both for n = 4 and 5
            for values, (iqm_cell, mean_cell, paper_cell), digits, col in (
                    (ret, cells[1:4], 2, 0), (flu, cells[4:7], 3, 1)):
                v = np.sort(values)
                assert iqm_cell.startswith(f"{v[1:-1].mean():.{digits}f} [")
                _, low, high = stats.iqm_ci(values)
                assert iqm_cell == f"{v[1:-1].mean():.{digits}f} [{low:.{digits}f}, " \
                                   f"{high:.{digits}f}]"
                assert mean_cell == f"{np.mean(values):.{digits}f} ± " \
                                    f"{np.std(values):.{digits}f}"
                key = actor.removesuffix("-env")
                assert paper_cell == paper_4_1.PAPER[float(noise)][key][col]
    # the LQR row: the LQR gain under the same protocol, cached beside the points
    from infadp_lqr import lqr_gain

    gain = lqr_gain()
    for noise in (0.01, 0.2):
        lqr = evaluate_policy(lambda o: -(gain @ o.astype(np.float64)), DI, episodes=2,
                              obs_noise=noise, seed=10000, make_kwargs=protocol["env_kwargs"])
        cells = got[(f"{noise:g}", "LQR")]
        assert cells[0] == "2 ep." and cells[3] == "-"
        assert cells[2] == f"{lqr.return_mean:.2f} ± {lqr.return_std:.2f}"
        assert cells[5] == f"{lqr.fluctuation_mean:.3f} ± {lqr.fluctuation_std:.3f}"
    cache = tmp_path / "s41" / "references" / "lqr__DoubleIntegrator-v0.json"
    before = cache.stat().st_mtime_ns
    assert paper_4_1.report([tmp_path / "s41"]) == text and cache.stat().st_mtime_ns == before


def test_4_1_table_of_the_tiny_infadp_sweep(scripts: Any, infadp_sweep: Path) -> None:
    paper_4_1, _ = scripts
    data = load_sweep(infadp_sweep)
    got = rows(paper_4_1.report([infadp_sweep], lqr=False))
    for actor in ("mlp", "lipsnet-l-env"):
        for noise in ("0", "0.1"):
            (value,) = data.sample(DI, noise, actor, "return")  # one seed: no interval
            assert got[(noise, actor)][:3] == ["1", f"{value:.2f} [n/a]",
                                               f"{value:.2f} ± 0.00"]
    assert got[("0.1", "mlp")][3] == paper_4_1.PAPER[0.1]["mlp"][0]
    assert got[("0", "mlp")][3] == "-"  # the paper has no noise-free column


def test_4_2_table_and_a_resumable_mpc_row(scripts: Any, tmp_path: Path) -> None:
    _, paper_4_2 = scripts
    import importlib

    from agents.algorithms.mpc import MPCConfig

    env = "SmoothGym/VehicleSine-v0"
    starts = {"init_errors": [0, 0, 0, 0], "max_episode_steps": 3}  # 3-step episodes
    protocol = {"episodes": 3, "obs_noise": [1e-4, 1e-2], "seed": 10000, "env_kwargs": starts}
    # a variant row is compared with the paper's numbers of the actor it runs, whatever its label
    paper_key = {"mlp": "mlp", "lipsnet-l-env": "lipsnet-l", "lipsnet-g-env": "lipsnet-g",
                 "G without the clip": "lipsnet-g"}
    actors = list(paper_key)
    scores = synthetic_sweep(tmp_path / "s42", env, actors, 3, protocol, 0.002,
                             np.random.default_rng(1),
                             variants={"G without the clip": "lipsnet-g-env"})
    tiny = MPCConfig(horizon=2, iterations=2)
    said: list[str] = []
    # two episodes first, then the third only
    paper_4_2.run_mpc(tmp_path / "s42", {env: {**protocol, "episodes": 2}}, [env], tiny,
                      said.append)
    first = json.loads((tmp_path / "s42" / "references" / "mpc__VehicleSine-v0.json")
                       .read_text())
    paper_4_2.run_mpc(tmp_path / "s42", {env: protocol}, [env], tiny, said.append)
    paper_4_2.run_mpc(tmp_path / "s42", {env: protocol}, [env], tiny, said.append)
    assert [s.split(" return")[0] for s in said] == [
        f"MPC on {env}: episode 1/2", f"MPC on {env}: episode 2/2",
        f"MPC on {env}: episode 3/3", f"MPC on {env}: 3 episodes done "
        f"({tmp_path / 's42' / 'references' / 'mpc__VehicleSine-v0.json'})"]
    whole = paper_4_2.evaluate_mpc(env, episodes=3, seed=10000, env_kwargs=starts, config=tiny)
    mpc = json.loads((tmp_path / "s42" / "references" / "mpc__VehicleSine-v0.json")
                     .read_text())
    # the shape of benchmarks/mpc_vehicle.py --json: paper_figures.py fig14 --mpc reads it
    figures = importlib.import_module("agents.analysis.paper_figures")
    assert figures.load_mpc_reference(tmp_path / "s42" / "references" /
                                      "mpc__VehicleSine-v0.json") == \
        (env, {"return": np.mean(whole.returns), "fluctuation": np.mean(whole.fluctuations)})
    assert mpc["returns"][:2] == first["returns"] and mpc["returns"] == whole.returns
    assert mpc["lengths"] == [3, 3, 3]

    got = rows(paper_4_2.report([tmp_path / "s42"]))
    for actor in actors:
        for noise in ("0.0001", "0.01"):
            cells = got[(noise, actor)]
            ret = scores[(actor, noise, "return")]
            # 3 seeds: the IQM trims nothing, it is the mean
            _, low, high = stats.iqm_ci(ret)
            assert cells[:3] == ["3", f"{np.mean(ret):.4f} [{low:.4f}, {high:.4f}]",
                                 f"{np.mean(ret):.4f} ± {np.std(ret):.4f}"]
            paper = paper_4_2.PAPER["sine"][float(noise)][paper_key[actor]]
            assert (cells[3], cells[6]) == paper
    mpc_row = got[("0", "MPC (H=2, noise-free)")]
    assert mpc_row[0] == "3 ep." and mpc_row[2] == \
        f"{np.mean(whole.returns):.4f} ± {np.std(whole.returns):.4f}"


def test_k_traces_keep_each_lipsnet_runs_k_every_n_steps_and_redraw_from_json(
        scripts: Any, tmp_path: Path) -> None:
    from agents.analysis.k_traces import k_table, k_traces

    _, paper_4_2 = scripts
    env = "SmoothGym/VehicleSine-v0"
    points = [{"name": f"p{i}", "env": env, "label": label, "seed": i, "eval": {},
               "options": {"actor": actor}} for i, (label, actor) in
              enumerate([("fast", "lipsnet-g-env"), ("slow", "lipsnet-l-env"),
                         ("mlp", "mlp")])]
    (tmp_path / "sweep.json").write_text(json.dumps({"name": "grid", "points": points}))
    for i, p in enumerate(points):
        (tmp_path / p["name"]).mkdir()
        rows = ["step,episode,return,k_mean"] + [
            f"{150 * k},{k},-1.0,{'' if p['label'] == 'mlp' else 5 - i - k / 10}"
            for k in range(1, 21 - i)]
        (tmp_path / p["name"] / "progress.csv").write_text("\n".join(rows) + "\n")
    traces = k_traces(tmp_path, every=1000)
    # the MLP logs no K; a run is named by its sweep, label and seed
    assert [(t["sweep"], t["label"], t["seed"]) for t in traces] == [("grid", "fast", 0),
                                                                     ("grid", "slow", 1)]
    # logged at 150, 300, ...: the first row at or past 0, 1000, 2000 and 3000 steps, and the
    # last row (2850 for the run logged to 19 * 150 steps)
    assert traces[0]["step"] == [150, 1050, 2100, 3000]
    assert traces[1]["step"] == [150, 1050, 2100, 2850]
    assert traces[1]["k"] == pytest.approx([4 - 0.1, 4 - 0.7, 4 - 1.4, 4 - 1.9])
    table = k_table(traces).splitlines()
    assert table[0] == "| sweep | env | label | K | seed 0 | seed 1 |"
    assert table[2:] == ["| grid | VehicleSine-v0 | fast | first (step) | 4.90 (150) | - |",
                         "| grid | VehicleSine-v0 | fast | last (step) | 3.00 (3,000) | - |",
                         "| grid | VehicleSine-v0 | slow | first (step) | - | 3.90 (150) |",
                         "| grid | VehicleSine-v0 | slow | last (step) | - | 2.10 (2,850) |"]
    out, kept = tmp_path / "k.png", tmp_path / "k.json"
    assert paper_4_2.main(["ktrace", str(tmp_path), "--every", "1000", "--out", str(out),
                           "--json", str(kept)]) == 0
    assert json.loads(kept.read_text()) == traces and out.stat().st_size > 0
    out.unlink()
    assert paper_4_2.main(["ktrace", "--from-json", str(kept), str(kept), "--out",
                           str(out)]) == 0
    assert out.stat().st_size > 0
    with pytest.raises(SystemExit):
        paper_4_2.main(["ktrace", str(tmp_path), "--from-json", str(kept), "--out", str(out)])
    with pytest.raises(SystemExit):
        paper_4_2.main(["ktrace", str(tmp_path), "--every", "0", "--out", str(out)])
    (tmp_path / "p0" / "progress.csv").unlink()
    (tmp_path / "p1" / "progress.csv").unlink()
    with pytest.raises(ValueError, match="no run with a k_mean column"):
        k_traces(tmp_path)


def test_4_3_tables_set_the_papers_cells_beside_its_settings_only(tmp_path: Path,
                                                                 monkeypatch: Any) -> None:
    import importlib

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    paper_4_3 = importlib.import_module("paper_4_3")
    env, actors = "SmoothGym/ReacherEasy-v0", ["mlp", "lipsnet-l", "lipsnet-g"]
    noisy = synthetic_sweep(tmp_path / "noise", env, actors, 5,
                            {"episodes": 2, "obs_noise": ["paper", 0], "seed": 1000000},
                            "paper", np.random.default_rng(2))
    clean = synthetic_sweep(tmp_path / "clean", env, actors, 5,
                            {"episodes": 2, "obs_noise": [0], "seed": 1000000}, 0,
                            np.random.default_rng(3))
    text = paper_4_3.report([tmp_path / "noise", tmp_path / "clean"])
    assert "trained with table 15's noise (paper tables 5 and 6)" in text
    assert "trained without noise (paper tables 3 and 4)" in text
    noise_rows, clean_rows = (rows(part) for part in text.split("### TD3")[1:3])
    for actor in actors:
        ret = noisy[(actor, "paper", "return")]
        _, low, high = stats.iqm_ci(ret)
        cells = noise_rows[("paper", actor)]
        assert cells[:2] == ["5", f"{np.sort(ret)[1:-1].mean():.1f} [{low:.1f}, {high:.1f}]"]
        assert (cells[3], cells[6]) == paper_4_3.PAPER["noise"]["reacher"][actor]
        # evaluated without noise after training with it: not a setting of the paper
        assert (noise_rows[("0", actor)][3], noise_rows[("0", actor)][6]) == ("-", "-")
        assert clean_rows[("0", actor)][0] == "5" and len(clean[(actor, "0", "return")]) == 5
        assert (clean_rows[("0", actor)][3], clean_rows[("0", actor)][6]) == \
            paper_4_3.PAPER["clean"]["reacher"][actor]
    out = tmp_path / "fig11.png"
    paper_4_3.figure([tmp_path / "noise", tmp_path / "clean"], out)
    assert out.stat().st_size > 0
    with pytest.raises(ValueError, match="trained with table 15's noise"):
        paper_4_3.figure([tmp_path / "clean"], tmp_path / "none.png")


def test_4_3_seed_table_is_each_runs_scores_and_its_episodes_above_a_return(
        tmp_path: Path, monkeypatch: Any) -> None:
    """``paper_4_3.py seeds``: one column per seed with the run's mean return and fluctuation
    ratio at the training setting's evaluation noise, a run without a result as ``-``, and with
    ``--above`` the count of episodes above that return."""
    import importlib

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    paper_4_3 = importlib.import_module("paper_4_3")
    env = "SmoothGym/ReacherEasy-v0"
    scores = synthetic_sweep(tmp_path, env, ["mlp", "lipsnet-l"], 3,
                             {"episodes": 3, "obs_noise": ["paper", 0], "seed": 1000000},
                             "paper", np.random.default_rng(5), skip=("lipsnet-l", 1))
    text = paper_4_3.seeds([tmp_path], above=-1.0)
    assert "1 of 6 runs have no result yet (1 running)" in text
    assert "trained and evaluated with table 15's noise" in text
    lines = {tuple(c.strip() for c in line.strip("|").split("|")[:2]): line
             for line in text.splitlines() if line.startswith("| ") and "| seed |" not in line}
    ret, flu = scores[("mlp", "paper", "return")], scores[("mlp", "paper", "fluctuation")]
    assert lines[("mlp", "return")] == "| mlp | return | " + " | ".join(
        f"{r:.1f}" for r in ret) + " |"
    assert lines[("mlp", "fluctuation ratio")] == "| mlp | fluctuation ratio | " + " | ".join(
        f"{f:.3f}" for f in flu) + " |"
    # the episodes' returns are r - 0.5, r, r + 0.5 (synthetic_sweep)
    above = [sum(x > -1.0 for x in (r - 0.5, r, r + 0.5)) for r in ret]
    assert lines[("mlp", "episodes above -1 (of 3)")].endswith(
        " | ".join(map(str, above)) + " |")
    l_ret = scores[("lipsnet-l", "paper", "return")]  # seeds 0 and 2: seed 1 did not finish
    assert lines[("lipsnet-l", "return")] == \
        f"| lipsnet-l | return | {l_ret[0]:.1f} | - | {l_ret[1]:.1f} |"
    assert "episodes above" not in paper_4_3.seeds([tmp_path])
    assert "| mlp (best) |" not in paper_4_3.seeds([tmp_path], best=True)  # none has best/
    path = next(tmp_path.glob("*__mlp__s1__*")) / "sweep_eval.json"
    result = json.loads(path.read_text())
    result["best"] = {"step": 500, "results": {
        label: {"return_mean": 2.0, "fluctuation_mean": 0.5, "returns": [1.0, 2.0, 3.0]}
        for label in ("paper", "0")}}
    path.write_text(json.dumps(result))
    best = paper_4_3.seeds([tmp_path], best=True, above=1.5)
    assert "| mlp (best) | return | - | 2.0 | - |" in best
    assert "| mlp (best) | episodes above 1.5 (of 3) | - | 2 | - |" in best
    assert paper_4_3.main(["seeds", str(tmp_path), "--above", "-1",
                           "--out", str(tmp_path / "s.md")]) == 0
    assert (tmp_path / "s.md").read_text() == text


def test_4_3_tables_set_tables_16_and_18_beside_their_rows(tmp_path: Path,
                                                           monkeypatch: Any) -> None:
    import importlib

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    paper_4_3 = importlib.import_module("paper_4_3")
    protocol = {"episodes": 2, "obs_noise": [0], "seed": 1000000}
    for env, row, table_no in (("SmoothGym/CartpoleSwingup-v0", "action-penalty alpha=0.1", 16),
                               ("SmoothGym/ReacherEasy-v0", "mlp-sn 5.8", 18)):
        task = paper_4_3.TASKS[env]
        root = tmp_path / task
        synthetic_sweep(root, env, ["mlp", row, "caps"], 5, protocol, 0,
                        np.random.default_rng(4),
                        variants={"mlp": "mlp", row: "mlp-sn" if "sn" in row else "mlp",
                                  "caps": "mlp"})
        methods = {"caps": "caps", "action-penalty alpha=0.1": "action-penalty:alpha=0.1"}
        sweep_json = json.loads((root / "sweep.json").read_text())
        for p in sweep_json["points"]:  # the method rows, as the specs write them
            if p["label"] in methods:
                p["options"]["method"] = methods[p["label"]]
        (root / "sweep.json").write_text(json.dumps(sweep_json))
        text = paper_4_3.report([root])
        assert f"(paper tables 3 and 4; table {table_no})" in text
        got = rows(text)
        assert (got[("0", row)][3], got[("0", row)][6]) == paper_4_3.APPENDIX[task][row]
        assert (got[("0", "mlp")][3], got[("0", "mlp")][6]) == \
            paper_4_3.PAPER["clean"][task]["mlp"]
        # a method row the paper does not report: no paper cell, not the MLP's
        assert (got[("0", "caps")][3], got[("0", "caps")][6]) == ("-", "-")


def _rows_not_on_page(text: str, page: str) -> tuple[list[str], list[str]]:
    """The scored table rows of a paper script's output (n > 0: a row with n = 0 has no
    finished run yet), and those of them that ``docs/PAGE`` does not print as they are."""
    shown = (REPO / "docs" / page).read_text()
    scored = [line for line in text.splitlines()
              if line.startswith("| ") and not line.startswith("| noise")
              and line.split(" | ")[2] != "0"]
    return scored, [line for line in scored if line not in shown]


def test_the_4_3_page_s_tables_are_the_committed_results_tables(monkeypatch: Any) -> None:
    """Every row of section 4.3's tables that has a result, rebuilt from the per-seed files
    committed under docs/results/dmc_4_3/ (no runs needed), stands on the page as printed."""
    import importlib

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    paper_4_3 = importlib.import_module("paper_4_3")
    committed = sorted(p for p in (REPO / "docs" / "results" / "dmc_4_3").iterdir()
                       if (p / "sweep.json").is_file())
    assert committed
    scored, missing = _rows_not_on_page(paper_4_3.report(committed), "results-paper-4.3.md")
    assert scored
    assert not missing, missing
    # and every grid's runs seed by seed (the reacher grids with their solved episodes)
    page = (REPO / "docs" / "results-paper-4.3.md").read_text()
    for text in (paper_4_3.seeds(committed),
                 paper_4_3.seeds([d for d in committed if "reacher" in d.name], above=800)):
        lines = [line for line in text.splitlines()
                 if line.startswith("| ") and "| seed |" not in line]
        assert lines and [line for line in lines if line not in page] == []
    # and the LipsNet runs' K at the start and end of training, from the kept traces
    from agents.analysis.k_traces import k_table

    traces = [t for d in committed if (d / "k_traces.json").is_file()
              for t in json.loads((d / "k_traces.json").read_text())]
    lines = k_table(traces).splitlines()[2:]
    assert lines and [line for line in lines if line not in page] == []


def test_the_4_2_lipsnet_g_section_is_the_committed_results_table(scripts: Any) -> None:
    """Every scored row of section 4.2's LipsNet-G experiment, rebuilt from the per-seed files
    committed under docs/results/paper_4_2_lipsnet_g/, stands on the page as printed."""
    _, paper_4_2 = scripts
    scored, missing = _rows_not_on_page(
        paper_4_2.report([REPO / "docs" / "results" / "paper_4_2_lipsnet_g"]),
        "results-paper-4.2.md")
    assert len(scored) >= 10  # both tasks' eta_k 1e-3 rows at the five noise levels
    assert not missing, missing


def test_the_4_3_page_s_landscape_slopes_are_the_zoo_policies(tmp_path: Path,
                                                              monkeypatch: Any) -> None:
    """Figure 10's slope table on the 4.3 page is what ``landscape`` prints for the four
    committed zoo policies it names (no runs needed)."""
    import importlib

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    paper_4_3 = importlib.import_module("paper_4_3")
    zoo = REPO / "agents" / "model_zoo"
    table = paper_4_3.landscape(
        [zoo / f"dmc-reacher-noise-td3-250k-{name}-s0"
         for name in ("mlp", "lipsnet-l", "lipsnet-l-k-init-5", "lipsnet-l-k-init-1")],
        tmp_path / "fig10.png")
    scored, missing = _rows_not_on_page(table, "results-paper-4.3.md")
    assert len(scored) == 5  # the header and the four policies
    assert not missing, missing


def test_4_3_landscape_is_the_policy_on_figure_10s_probe(tmp_path: Path,
                                                         monkeypatch: Any) -> None:
    import importlib

    from agents.runs import make_run_config, train_run

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    paper_4_3 = importlib.import_module("paper_4_3")
    seen = []

    def policy(obs: np.ndarray) -> np.ndarray:
        seen.append(obs)
        return np.column_stack([2 * obs[:, 0] - obs[:, 1], obs[:, 2]])

    x1, x2, a1 = paper_4_3.landscape_grid(policy, n=5, span=1.0)
    assert x1.shape == a1.shape == (5, 5) and x1[0, 0] == x2[0, 0] == -1.0
    np.testing.assert_allclose(a1, 2 * x1 - x2, atol=1e-6)
    np.testing.assert_array_equal(seen[0][:, 2:], np.tile([0.1, 0.1, 0, 0], (25, 1))
                                  .astype(np.float32))
    # a plane a_1 = 2 x_1 - x_2 has the slope sqrt(5) everywhere; a unit step between two
    # grid columns 0.5 apart has 1 / (2 * 0.5) = 1 on the two columns beside it, 0 elsewhere
    np.testing.assert_allclose(paper_4_3.landscape_slopes(x1, x2, a1), [5 ** 0.5] * 2)
    step = (x1 > 0).astype(float)
    np.testing.assert_allclose(paper_4_3.landscape_slopes(x1, x2, step, (0.5, 0.7)), [0, 1])
    assert paper_4_3.landscape_title({"network": "lipsnet-l", "seed": 3,
                                      "actor_options": {"k_init": 5.0}}) == \
        "lipsnet-l (K_init 5), seed 3"
    assert paper_4_3.landscape_title({"network": "mlp", "seed": 0}) == "mlp, seed 0"
    runs = {}
    for name, env in (("reacher", "SmoothGym/ReacherEasy-v0"), ("di", DI)):
        runs[name] = tmp_path / name
        train_run(make_run_config({"env": env, "total_steps": 60, "random_steps": 60,
                                   "learning_starts": 60, "buffer_size": 100,
                                   "eval_episodes": 0}), runs[name], progress=False,
                  tensorboard=False)
    table = paper_4_3.landscape([runs["reacher"]], tmp_path / "fig10.png", n=9)
    assert (tmp_path / "fig10.png").stat().st_size > 0
    assert table.splitlines()[2].startswith("| mlp, seed 0 | ")
    with pytest.raises(ValueError, match="not SmoothGym/ReacherEasy-v0"):
        paper_4_3.landscape([runs["di"]], tmp_path / "no.png")


def test_table_scripts_reject_a_directory_without_a_sweep(scripts: Any, tmp_path: Path,
                                                          capsys: Any) -> None:
    paper_4_1, paper_4_2 = scripts
    for main, argv in ((paper_4_1.main, [str(tmp_path)]),
                       (paper_4_2.main, ["table", str(tmp_path)]),
                       (paper_4_2.main, ["mpc", str(tmp_path)])):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2 and "sweep" in capsys.readouterr().err


def test_infadp_lqr_summary_counts_the_bar_per_run_and_setting(
        scripts: Any, tmp_path: Path) -> None:
    """``infadp_lqr.py --summary``: first evaluation within 5 %, held or not, the final
    ratio, and per setting the IQM of the final ratios (agents.analysis.stats on the same
    numbers)."""
    from infadp_lqr import summarize_runs  # benchmarks/ is on the path (the scripts fixture)

    config = {"prediction_steps": 10, "critic_hidden_sizes": [256, 256]}
    runs = {0: [2.0, 1.04, 1.01, 1.003], 1: [1.2, 1.02, 1.3, 1.08], 2: [3.0, 1.5, 1.1, 1.06],
            3: [1.3, 1.01, 1.2, 1.04]}  # s3: out again at 30, within from 40
    paths = []
    for seed, ratios in runs.items():
        path = tmp_path / f"s{seed}.json"
        select = {"step": 20, "ratio": ratios[1]} if seed != 2 else None  # s2: no held-out
        path.write_text(json.dumps({
            "seed": seed, "steps": 40, "train_episode_steps": 50, "config": config,
            "history": [{"step": 10 * (i + 1), "ratio": r} for i, r in enumerate(ratios)],
            "select": select}))
        paths.append(str(path))
    other = tmp_path / "other.json"  # another setting: its own summary row
    other.write_text(json.dumps({"seed": 0, "steps": 40, "train_episode_steps": None,
                                 "config": config, "history": [{"step": 40, "ratio": 1.2}]}))
    lines = summarize_runs([*paths, str(other)]).splitlines()
    cells = {line.split(" | ")[0].strip("| "): line.strip("|").split(" | ") for line in lines}
    assert [c.strip() for c in cells["s0.json"][4:]] == ["20", "20", "yes", "1.0030",
                                                         "20: 1.0400"]
    assert [c.strip() for c in cells["s1.json"][4:]] == ["20", "never", "no", "1.0800",
                                                         "20: 1.0200"]
    assert [c.strip() for c in cells["s2.json"][4:]] == ["never", "never", "no", "1.0600", "-"]
    assert [c.strip() for c in cells["s3.json"][4:]] == ["20", "40", "no", "1.0400",
                                                         "20: 1.0100"]
    point, low, high = stats.iqm_ci([1.003, 1.08, 1.06, 1.04])
    setting = cells["1 (40 steps, episodes 50)"]
    assert [c.strip() for c in setting[1:]] == [  # 4 runs: the bootstrap's range, named so
        "4", "2", "1", f"{point:.4f} [{low:.4f}, {high:.4f}] (range)", "3 of 3"]
    assert [c.strip() for c in cells["2 (40 steps, episodes 200)"][1:4]] == ["1", "0", "0"]


def test_infadp_lqr_evaluations_do_not_restart_the_schedule(scripts: Any) -> None:
    """The benchmark's evaluation pauses leave the run as one uninterrupted ``learn``: the
    same rates at each pause (the linear decay over the whole run, not to its final rate
    before every evaluation, as ``learn(next evaluation step)`` would) and the same weights."""
    import torch
    from infadp_lqr import train_with_evaluations

    from agents.algorithms.envs import make_env
    from agents.algorithms.infadp import INFADP, INFADPConfig

    cfg = INFADPConfig(buffer_size=500, learning_starts=16, batch_size=8, prediction_steps=2,
                       critic_hidden_sizes=(8, 8), lr_schedule="linear", lr_final_fraction=0.1)

    def agent() -> INFADP:
        return INFADP(make_env(DI), "mlp", {"hidden_sizes": [8]}, cfg, seed=3)

    def lr(a: INFADP) -> float:
        return a.actor_opt.param_groups[0]["lr"]

    full, seen = agent(), {}
    full.learn(96, lambda a, _: seen.update({a.global_step: lr(a)}))
    paused = agent()
    history = train_with_evaluations(paused, 96, 32, lambda a: {"step": a.global_step,
                                                                "lr": lr(a)})
    assert [h["step"] for h in history] == [32, 64, 96]
    assert [h["lr"] for h in history] == [seen[32], seen[64], seen[96]]
    assert seen[32] == pytest.approx(cfg.actor_lr * (1 - 0.9 * 32 / 96), rel=1e-12)
    for a, b in zip(full.actor.parameters(), paused.actor.parameters(), strict=True):
        assert torch.equal(a, b)
    restarted = agent().learn(32)  # what the pause avoids: the decay ends at each evaluation
    assert lr(restarted) == pytest.approx(0.1 * cfg.actor_lr, rel=1e-12) != seen[32]
