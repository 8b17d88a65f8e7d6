"""The model zoo (agents.runs.zoo, python -m agents.zoo, zoo:NAME, agents.sweep --zoo): entries
made from runs give back the numbers they record, a damaged entry is refused, and the shipped
entries give their results page's numbers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import agents.runs.zoo as zoo
from agents.evaluate import main as evaluate_main
from agents.export import main as export_main
from agents.runs import EvalProtocol, evaluate_run
from agents.sweep.cli import main as sweep_main
from agents.train import main as train_main
from agents.zoo import main as zoo_main

DI = "SmoothGym/DoubleIntegrator-v0"
TINY = ["--total-steps", "200", "--random-steps", "100", "--learning-starts", "100",
        "--buffer-size", "1000", "--actor-hidden", "8", "--critic-hidden", "8",
        "--no-progress", "--no-tensorboard", "--eval-episodes", "0"]
PROTOCOL = EvalProtocol(episodes=2, obs_noise=(0, 0.1), seed=7,
                        env_kwargs={"init_low": -0.5, "init_high": 0.5})


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "di"
    assert train_main(["--env", DI, "--out", str(out), "--seed", "3", *TINY]) == 0
    return out


@pytest.fixture
def own_zoo(run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A zoo with the entry ``tiny`` of ``run``, standing in for the shipped one."""
    root = tmp_path / "zoo"
    zoo.add_entry(run, "tiny", zoo=root, protocol=PROTOCOL, page="docs/x.md", headline="0.1")
    monkeypatch.setattr(zoo, "ZOO_DIR", root)
    return root


def test_an_entry_records_the_run_and_the_numbers_of_its_protocol(run: Path, own_zoo: Path):
    entry = zoo.get_entry("tiny")
    config = json.loads((run / "config.json").read_text())
    assert (entry.path / "config.json").read_bytes() == (run / "config.json").read_bytes()
    assert (entry.path / "policy.pt").read_bytes() == (run / "policy.pt").read_bytes()
    row = entry.row()
    assert (row["env"], row["algo"], row["actor"], row["seed"], row["total_steps"]) == \
        (DI, "td3", "mlp", 3, 200) == (config["env"], config["algo"], config["actor"],
                                       config["seed"], config["total_steps"])
    assert entry.protocol == PROTOCOL
    direct = dict(evaluate_run(run, PROTOCOL).rows)
    assert {k: r.returns for k, r in entry.results.items()} == \
        {k: r.returns for k, r in direct.items()}
    label, headline = entry.headline
    assert label == "0.1" and row["return"] == headline.return_mean == direct["0.1"].return_mean
    assert row["bytes"] == sum(f.stat().st_size for f in entry.path.iterdir())
    assert zoo.check_entry(entry).matches
    assert [e.name for e in zoo.list_entries()] == ["tiny"]


def test_evaluate_zoo_name_uses_the_entrys_protocol_unless_a_flag_replaces_it(
        own_zoo: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    entry = zoo.get_entry("tiny")
    out = tmp_path / "eval.json"
    assert evaluate_main(["zoo:tiny", "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert (payload["episodes"], payload["seed"], payload["env_kwargs"]) == \
        (2, 7, {"init_low": -0.5, "init_high": 0.5})
    assert payload["results"] == entry.meta["results"]
    assert evaluate_main(["zoo:tiny", "--episodes", "1", "--obs-noise", "0.1", "--json",
                          str(out)]) == 0
    payload = json.loads(out.read_text())
    assert list(payload["results"]) == ["0.1"]
    assert payload["results"]["0.1"]["returns"] == entry.meta["results"]["0.1"]["returns"][:1]
    with pytest.raises(SystemExit) as exc:
        evaluate_main(["zoo:nope"])
    assert exc.value.code == 2
    assert "no zoo entry 'nope'" in capsys.readouterr().err


def test_export_zoo_name(own_zoo: Path, tmp_path: Path):
    assert export_main(["zoo:tiny", "--format", "torch", "--out", str(tmp_path / "p.pt2"),
                        "--check", "50"]) == 0


@pytest.mark.parametrize("name", ["policy.pt", "config.json"])
def test_a_damaged_or_replaced_file_is_refused(own_zoo: Path, name: str):
    path = own_zoo / "tiny" / name
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=f"tiny: {name} does not match its checksum"):
        zoo.get_entry("tiny")


def test_names_and_existing_entries_are_checked_before_any_evaluation(run: Path, own_zoo: Path):
    with pytest.raises(ValueError, match="not a plain name"):
        zoo.add_entry(run, "../out", zoo=own_zoo)
    with pytest.raises(ValueError, match="exists"):
        zoo.add_entry(run, "tiny", zoo=own_zoo)
    with pytest.raises(ValueError, match="not a plain name"):
        zoo.resolve_run("zoo:../tiny")
    assert zoo.resolve_run("runs/x") == (Path("runs/x"), None)


def test_zoo_command_line_lists_adds_and_checks(run: Path, own_zoo: Path,
                                                capsys: pytest.CaptureFixture[str]):
    assert zoo_main(["add", str(run), "--name", "tiny2", "--zoo", str(own_zoo), "--episodes",
                     "1", "--obs-noise", "0", "0.2"]) == 0
    assert zoo.get_entry("tiny2").protocol == EvalProtocol(episodes=1, obs_noise=(0, 0.2))
    capsys.readouterr()
    assert zoo_main(["list", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["name"], r["noise"], r["episodes"]) for r in rows] == \
        [("tiny", "0.1", 2), ("tiny2", "0", 1)]
    assert zoo_main(["check", "tiny2"]) == 0
    assert "tiny2: matches" in capsys.readouterr().out


def test_a_sweep_writes_its_finished_points_into_a_zoo(tmp_path: Path):
    spec = tmp_path / "spec.toml"
    spec.write_text(f'name = "z"\n[grid]\nseed = [0]\n[train]\nenv = "{DI}"\n'
                    'total_steps = 200\nrandom_steps = 100\nlearning_starts = 100\n'
                    'buffer_size = 1000\nactor_hidden = [8]\ncritic_hidden = [8]\n'
                    '[eval]\nepisodes = 2\nobs_noise = [0.1]\n')
    out, root = tmp_path / "sweep", tmp_path / "zoo"
    assert sweep_main([str(spec), "--out", str(out), "--zoo", str(root), "--workers", "1",
                       "--no-progress"]) == 0
    [entry] = zoo.list_entries(root)
    [point] = [p for p in out.iterdir() if (p / "sweep_eval.json").is_file()]
    assert entry.name == f"z__{point.name}"
    assert entry.meta["results"] == json.loads((point / "sweep_eval.json").read_text())["results"]
    assert entry.protocol == EvalProtocol(episodes=2, obs_noise=(0.1,))
    assert zoo.check_entry(entry).matches
