"""The paper's section 4.1 / 4.2 grids through agents.sweep: the specs resolve to tables 9 and
10, [eval] env_kwargs reach agents.evaluate, a tiny INFADP sweep runs end to end, and the
paper-format tables equal agents.stats on the same scores."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import tomllib

from agents import sweep
from agents.evaluate import evaluate_policy, load_policy
from agents.report import load_sweep
from agents.train import resolve_run_config

REPO = Path(__file__).resolve().parents[1]
SPECS = REPO / "benchmarks" / "sweeps"
DI = "SmoothGym/DoubleIntegrator-v0"


def resolved(point: sweep.Point) -> Any:
    """The RunConfig agents.train would record in the point's config.json."""
    flags = sweep.TrainFlags()
    return resolve_run_config(flags.parse(flags.point_argv(point.options)))


# -- the specs ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "train_noise"), [("paper_4_1", 0.2), ("paper_4_1_clean", 0)])
def test_paper_4_1_specs_are_table_9_with_the_presets(name: str, train_noise: float) -> None:
    s = sweep.load_spec(SPECS / f"{name}.toml")
    assert {(p.axes["actor"], p.seed) for p in s.points} == {
        (a, seed) for a in ("mlp", "mlp-sn", "lipsnet-g-env", "lipsnet-l-env")
        for seed in range(5)} and len(s.points) == 20
    from agents.infadp import INFADPConfig

    table_9 = INFADPConfig()
    assert (table_9.batch_size, table_9.gamma, table_9.tau, table_9.train_freq,
            table_9.prediction_steps, table_9.actor_lr, table_9.critic_lr) == \
        (64, 0.99, 0.2, 8, 1, 3e-5, 8e-5)
    for p in s.points[:4]:
        run = resolved(p)
        assert run.algo == "infadp" and run.td3.to_dict() == table_9.to_dict()
        assert run.obs_noise == train_noise and run.total_steps == 200_000
        opts = run.actor_options
        if p.axes["actor"].startswith("lipsnet"):
            assert (opts["k_init"], opts["penalty"], opts["eps"]) == (1.0, 0.1, 1e-4)
        if p.axes["actor"] == "mlp-sn":
            assert opts["layer_norms"] == 1.0
    # the actor presets are not repeated in the spec
    spec = tomllib.loads((SPECS / f"{name}.toml").read_text())
    assert not {"k_init", "penalty", "layer_norms"} & set(spec["train"])
    assert spec["eval"] == {"episodes": 30, "obs_noise": [0.01, 0.05, 0.1, 0.2, 0.3],
                            "seed": 10000, "env_kwargs": {"init_low": -0.5, "init_high": 0.5}}


def test_paper_4_2_spec_is_table_10_with_the_presets() -> None:
    s = sweep.load_spec(SPECS / "paper_4_2.toml")
    assert len(s.points) == 2 * 3 * 3
    from agents.spil import SPILConfig

    table_10 = SPILConfig()
    assert (table_10.prediction_steps, table_10.tau, table_10.actor_lr, table_10.k_lr,
            table_10.critic_lr, table_10.exploration_noise) == (10, 0.005, 3e-4, 1e-4, 3e-4,
                                                                0.2)
    for p in s.points[:6]:
        run = resolved(p)
        assert run.algo == "spil" and run.td3.to_dict() == table_10.to_dict()
        assert run.obs_noise == 0.002
        if p.axes["actor"].startswith("lipsnet"):
            assert (run.actor_options["k_init"], run.actor_options["penalty"]) == (5.0, 1e-3)
    task = sweep.task_of(s.points[0], Path("/sweep"), s.resources)
    i = task["eval_argv"].index("--env-kwargs")
    assert json.loads(task["eval_argv"][i + 1]) == {"init_errors": [0, 0, 0, 0]}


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
    s = sweep.expand(tomllib.loads(TINY))
    argv = sweep.task_of(s.points[0], Path("/sweep"), s.resources)["eval_argv"]
    i = argv.index("--env-kwargs")
    assert json.loads(argv[i + 1]) == {"init_low": -0.5, "init_high": 0.5}
    assert sweep.EvalFlags().parse(["RUN", *argv])["env_kwargs"] == {"init_low": -0.5,
                                                                      "init_high": 0.5}
    train = sweep.task_of(s.points[0], Path("/sweep"), s.resources)["train_argv"]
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
        assert {k: config["td3"][k] for k in ("prediction_steps", "rollout_obs",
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
