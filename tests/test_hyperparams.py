"""Per-env hyperparameter files (agents/hyperparams/<algo>.toml): one table per env id in the
run options' schema, the source of the presets, chosen with --hyperparams, listed with
--list-hyperparams, under --config files and flags."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import agents.algorithms.model_based  # noqa: F401  (registers the env-unit actors)
from agents.runs import make_run_config
from agents.runs.hyperparams import read_tables, shipped_names
from agents.runs.options import env_hyperparams, options_from_mapping
from agents.runs.presets import PRESETS, preset_options, preset_td3_options
from agents.train import list_hyperparams
from agents.train import main as train_main
from agents.utils import tomllib

DI = "SmoothGym/DoubleIntegrator-v0"
REACHER = "SmoothGym/ReacherEasy-v0"
QUIET = ["--total-steps", "1", "--eval-episodes", "0", "--no-progress", "--no-tensorboard"]


def test_the_shipped_files_are_the_algorithms_and_every_table_is_valid() -> None:
    assert shipped_names() == ["infadp", "ppo", "sac", "spil", "td3"]
    for algo in shipped_names():
        label, tables = read_tables(None, algo)
        assert label == f"agents/hyperparams/{algo}.toml" and tables
        for env in tables:
            table = env_hyperparams(env, algo)
            assert table is not None and table.source  # every table says where it is from
            for actor in table.actors:
                make_run_config({"env": env, "algo": algo, "actor": actor})


def test_the_presets_are_read_from_the_files() -> None:
    assert preset_options(REACHER, "mlp-sn") == {"layer_norms": [5.8]}
    assert preset_options("dm_control/reacher-easy-v0", "lipsnet-l") == \
        {"k_init": 50.0, "penalty": 1e-5}  # same_as
    assert preset_td3_options(DI) == {"random_steps": 1000, "buffer_size": 20_000,
                                      "actor_lr": 1e-4}
    assert set(PRESETS) == set(read_tables(None, "td3")[1])
    assert PRESETS[DI].actors["lipsnet-l"] == {"k_init": 1.0, "penalty": 0.1}
    with pytest.raises(KeyError):
        PRESETS["Pendulum-v1"]
    run = make_run_config({"env": REACHER, "actor": "mlp-sn"})
    assert run.actor_options["layer_norms"] == 5.8  # one norm for every layer, as a number
    assert run.preset.startswith(f"agents/hyperparams/td3.toml [{REACHER}]: tables 13 and 14")


def test_hyperparams_none_and_paper_defaults() -> None:
    plain = make_run_config({"env": REACHER, "actor": "lipsnet-l", "hyperparams": "none"})
    assert (plain.actor_options["k_init"], plain.preset) == (1.0, None)  # the actor's own
    di = make_run_config({"env": DI, "actor": "lipsnet-l", "paper_defaults": True})
    assert di.algo_config.random_steps == 25_000 and di.actor_options["penalty"] == 0.1


def _file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "mine.toml"
    path.write_text(text)
    return path


MINE = f"""
["{DI}"]
source = "tuned here"
batch_size = 32
total_steps = 5000
obs_noise = "paper"

["{DI}".actors.lipsnet-l]
k_init = 3.0
actor_hidden = [16, 16]
"""


def test_a_file_of_ones_own_under_config_files_and_flags(tmp_path: Path) -> None:
    mine = _file(tmp_path, MINE)
    config = tmp_path / "run.toml"
    config.write_text("batch_size = 48\n")
    out = tmp_path / "run"
    assert train_main(["--env", DI, "--actor", "lipsnet-l", "--hyperparams", str(mine),
                       "--config", str(config), "--k-init", "4", "--out", str(out),
                       "--critic-hidden", "8", "--total-steps", "1", "--eval-episodes", "0",
                       "--no-progress", "--no-tensorboard"]) == 0
    run = json.loads((out / "config.json").read_text())
    assert run["td3"]["batch_size"] == 48            # the --config file over the table
    assert run["actor_options"]["k_init"] == 4.0     # the flag over the table
    assert run["actor_options"]["hidden_sizes"] == [16, 16]  # the table over the defaults
    assert run["obs_noise"] == "paper" and run["total_steps"] == 1
    assert run["td3"]["random_steps"] == 25_000      # the shipped table is not used
    assert run["preset"] == f"{mine} [{DI}]: tuned here"


def test_the_listing_of_a_table_is_a_train_table_that_gives_the_same_run() -> None:
    for env, actor in ((DI, "lipsnet-l"), (REACHER, "mlp-sn"), (DI, "mlp")):
        text = list_hyperparams("td3", None, env, actor)
        table = tomllib.loads(text)
        options_from_mapping(table, "[train]")  # the sweep's reader takes it
        listed = make_run_config({**table, "env": env, "actor": actor, "hyperparams": "none"})
        shipped = make_run_config({"env": env, "actor": actor})
        assert {**listed.to_dict(), "preset": None, "versions": None} == \
            {**shipped.to_dict(), "preset": None, "versions": None}
        assert "# batch_size = 100" in text  # table 13's value, shown as a comment


def test_list_hyperparams_on_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert train_main(["--list-hyperparams", "--algo", "infadp"]) == 0
    out = capsys.readouterr().out
    assert "agents/hyperparams/infadp.toml" in out and \
        f"{DI}: reward_scale, alternate_updates, actors.mlp-sn" in out
    assert train_main(["--list-hyperparams", "--env", REACHER, "--actor", "lipsnet-l"]) == 0
    out = capsys.readouterr().out
    assert "k_init = 50.0\npenalty = 1e-05" in out


@pytest.mark.parametrize(("text", "message"), [
    (f'["{DI}"]\nbatch_sise = 3\n', "unknown key 'batch_sise'.*did you mean batch_size"),
    (f'["{DI}"]\nenv = "{DI}"\n', "env chooses the table"),
    (f'["{DI}"]\nbatch_size = "big"\n', "batch_size must be an integer"),
    (f'["{DI}"]\npolicy_delay = 3\n', None),  # a TD3 key: fine for TD3 ...
    (f'["{DI}".actors.mlp]\nbatch_size = 3\n', "batch_size is not an actor option"),
    (f'["{DI}"]\nsame_as = "nowhere"\n', "same_as must be alone and name another table"),
    (f'["{DI}"]\nsource = 3\n', "source must be a string"),
])
def test_a_bad_table_is_an_error_naming_the_file_and_the_table(tmp_path: Path, text: str,
                                                               message: str | None) -> None:
    path = _file(tmp_path, text)
    if message is None:
        assert make_run_config({"env": DI, "hyperparams": str(path)}).algo_config \
            .policy_delay == 3
        with pytest.raises(ValueError, match="policy_delay does not apply to --algo infadp"):
            make_run_config({"env": DI, "algo": "infadp", "hyperparams": str(path)})
        return
    with pytest.raises(ValueError, match=message) as info:
        make_run_config({"env": DI, "hyperparams": str(path)})
    assert str(path) in str(info.value)


def test_bad_hyperparams_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="no such file.*shipped: infadp, ppo, sac, spil, td3"):
        make_run_config({"env": DI, "hyperparams": "td4"})
    with pytest.raises(SystemExit) as info:
        train_main(["--list-hyperparams", "--env", "Pendulum-v1"])
    assert info.value.code == 2 and "has no table for Pendulum-v1" in capsys.readouterr().err
    out = tmp_path / "run"
    assert train_main(["--env", DI, "--out", str(out), "--critic-hidden", "8", *QUIET]) == 0
    with pytest.raises(SystemExit) as info:
        train_main(["--resume", str(out), "--hyperparams", "none", "--no-progress"])
    assert info.value.code == 2 and "do not give --hyperparams" in capsys.readouterr().err


def test_a_sweep_point_takes_a_hyperparams_file(tmp_path: Path) -> None:
    from agents.sweep.spec import run_config

    mine = _file(tmp_path, MINE)
    config = run_config({"env": DI, "actor": "lipsnet-l", "hyperparams": str(mine)})
    assert (config.algo_config.batch_size, config.actor_options["k_init"]) == (32, 3.0)
