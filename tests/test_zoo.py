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
from agents.sweep.spec import eval_protocol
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
    assert "zoo entry tiny records at noise 0.1" in capsys.readouterr().out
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


def test_a_zoo_json_without_its_records_is_refused(own_zoo: Path):
    path = own_zoo / "tiny" / "zoo.json"
    meta = json.loads(path.read_text())
    del meta["results"]
    path.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"lacks \['results'\]"):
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


def test_every_file_of_the_shipped_zoo_is_package_data():
    """pyproject's package-data pattern for the zoo covers every file of every entry (the
    wheel ships what the package data lists, nothing else)."""
    from agents.utils import tomllib

    pyproject = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    patterns = pyproject["tool"]["setuptools"]["package-data"]["agents"]
    package = zoo.ZOO_DIR.parent
    files = {p for p in zoo.ZOO_DIR.rglob("*") if p.is_file()}
    shipped = {p for pattern in patterns for p in package.glob(pattern) if p.is_file()}
    assert files and files <= shipped


# -- the shipped zoo: the seed-0 runs behind the results pages ------------------------------------

RESULTS = Path(__file__).parents[1] / "docs" / "results"
METHODS_PAGE = RESULTS / "methods_double_integrator.json"
#: the committed copies of sweeps (agents.report --copy-results) whose seed-0 runs are entries
COMMITTED_SWEEPS = {"dmc_4_3": "docs/results-paper-4.3.md",
                    "paper_4_2_zoo": "docs/results-paper-4.2.md"}


def _page_seed0_runs() -> dict[str, dict]:
    """config hash -> the raw record of each seed-0 run of a page with zoo entries: the
    smoothing-methods table's runs and the committed sweeps' per-seed evaluations (each under
    its sweep's protocol)."""
    page = json.loads(METHODS_PAGE.read_text())
    runs = {r["config_hash"]: {**r, "page": "docs/methods.md#results-on-the-double-integrator",
                               "protocol": EvalProtocol(episodes=10, obs_noise=(0, 0.2))}
            for r in page["runs"] if r["train_seed"] == 0}
    for results, page in COMMITTED_SWEEPS.items():
        for path in sorted((RESULTS / results).glob("**/*__s0__*/sweep_eval.json")):
            r = json.loads(path.read_text())
            runs[r["config_hash"]] = {**r, "page": page, "protocol": eval_protocol(r["protocol"])}
    return runs


def test_the_shipped_entries_are_the_seed_0_runs_of_their_page():
    """One entry per seed-0 run of the pages' tables, each recording its page's own numbers of
    the same run (its config hash), every episode of every noise level, under the page's
    protocol."""
    runs = _page_seed0_runs()
    entries = {e.meta["config_hash"]: e for e in zoo.list_entries()}  # checksums checked
    assert set(entries) == set(runs)
    for config_hash, entry in entries.items():
        assert entry.meta["page"] == runs[config_hash]["page"], entry.name
        assert entry.meta["results"] == runs[config_hash]["results"], entry.name
        assert entry.protocol == runs[config_hash]["protocol"], entry.name


def test_a_shipped_entry_evaluates_to_its_pages_number():
    """The LipsNet-L entry evaluated now gives the page's seed-0 numbers (float rounding
    aside: the same machine gives them bit for bit)."""
    entry = zoo.get_entry("di-td3-15k-lipsnet-l-s0")
    page = _page_seed0_runs()[entry.meta["config_hash"]]["results"]
    now = dict(evaluate_run(entry.path, entry.protocol).rows)
    assert set(now) == set(page) == {"0", "0.2"}
    for label, result in now.items():
        assert result.returns == pytest.approx(page[label]["returns"], rel=zoo.CHECK_RTOL)
        assert result.fluctuations == pytest.approx(page[label]["fluctuations"],
                                                    rel=zoo.CHECK_RTOL)


def test_the_zoo_page_lists_the_shipped_entries():
    page = (Path(__file__).parents[1] / "docs" / "zoo.md").read_text()
    table = page[page.index("<!-- zoo:start -->"):page.index("<!-- zoo:end -->")]
    listed = {line.split("`")[1] for line in table.splitlines() if line.startswith("| `")}
    assert listed == {e.name for e in zoo.list_entries()}
