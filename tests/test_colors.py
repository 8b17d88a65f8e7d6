"""agents.analysis.colors: one colour per actor and method, whatever the figure and row order."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import agents.runs  # noqa: F401  (registers every actor and method, the -env actors too)
from agents.analysis import colors, report
from agents.analysis.colors import COLORS, FALLBACK_COLORS, REFERENCE_COLOR, color_of, styles
from agents.methods.registry import method_class, method_names
from agents.networks.actors import actor_names, actor_spec

REPO = Path(__file__).resolve().parents[1]


def _project(obj: Any) -> bool:
    return obj.__module__.split(".")[0] == "agents"  # not a test's own registration


#: The project's registered actors and methods.
REGISTERED = sorted({n for n in actor_names() if _project(actor_spec(n).factory)}
                    | {n for n in method_names() if _project(method_class(n))})


def test_every_registered_actor_and_method_has_its_own_fixed_colour() -> None:
    assert set(REGISTERED) <= set(COLORS), "add a colour to agents/analysis/colors.py"
    fixed = [color_of(name) for name in REGISTERED]
    assert fixed == [COLORS[name] for name in REGISTERED]
    assert len(set(fixed)) == len(fixed)  # distinct from each other
    # ... and from the reference controllers' black and every fallback colour
    assert REFERENCE_COLOR not in fixed and not set(FALLBACK_COLORS) & set(COLORS.values())
    assert len(set(FALLBACK_COLORS)) == len(FALLBACK_COLORS)


@pytest.mark.parametrize(("label", "name"), [
    ("mlp", "mlp"), ("MLP", "mlp"), ("mlp-sn", "mlp-sn"), ("LipsNet-L", "lipsnet-l"),
    ("lipsnet-g (best)", "lipsnet-g"), ("lipsnet-l-env unclipped", "lipsnet-l-env"),
    ("lipsnet-l project", "lipsnet-l"), ("td3 caps", "caps"), ("sac-caps", "caps"),
    ("lipsnet-l+caps", "caps"), ("td3 grad-caps", "grad-caps"), ("jerk-penalty", "jerk-penalty"),
    ("ppo jerk", "jerk"), ("lipsnet++", "lipsnet++"), ("td3 none", "mlp"),
    ("TD3-MLP, seed 0", "mlp"), ("td3 lipsnet-l", "lipsnet-l"),
])
def test_a_label_takes_the_colour_of_the_name_in_it(label: str, name: str) -> None:
    assert color_of(label) == COLORS[name]


def test_references_are_black_and_unknown_labels_take_a_fallback_colour() -> None:
    assert color_of("MPC (noise-free)") == color_of("LQR") == REFERENCE_COLOR
    for label in ("cartpole, no noise", "mlpx", "xcaps", "caps+l2c2"):  # no whole single name
        assert color_of(label) in FALLBACK_COLORS


@settings(max_examples=50, deadline=None)
@given(st.text(max_size=30), st.sampled_from(REGISTERED), st.text(max_size=30))
def test_a_name_set_apart_colours_any_label_it_is_the_only_name_of(
        before: str, name: str, after: str) -> None:
    label = f"{before} {name} {after}"
    if [n for n in colors.names_in(label) if n not in colors.ALIASES] == [name]:
        assert color_of(label) == COLORS[name]
    assert color_of(label) == color_of(label)


def test_fallback_colours_do_not_depend_on_the_interpreters_hash_seed() -> None:
    labels = ["cartpole, no noise", "reacher, table 15 noise", "my-actor"]
    code = ("import runpy; color_of = runpy.run_path('agents/analysis/colors.py')['color_of']; "
            f"print([color_of(s) for s in {labels}])")  # the module alone: no torch to import
    outs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, cwd=REPO,
                           env={**os.environ, "PYTHONHASHSEED": seed}).stdout
            for seed in ("1", "2")}
    assert outs == {f"{[color_of(s) for s in labels]}\n"}


LABELS = ["mlp", "mlp (best)", "lipsnet-l", "td3 caps", "sac caps", "MPC", "unknown"]


@settings(max_examples=50, deadline=None)
@given(st.permutations(LABELS))
def test_styles_do_not_depend_on_the_order_of_the_labels(labels: list[str]) -> None:
    got = styles(labels)
    assert list(got) == labels and got == styles(LABELS)


def test_labels_that_share_a_colour_are_told_apart() -> None:
    first = styles(LABELS)
    assert first["mlp"].linestyle == "-" and first["mlp (best)"].linestyle == "--"
    assert first["MPC"].linestyle == "--"  # a reference: dashed
    same = [first[s] for s in ("td3 caps", "sac caps")]  # one colour, told apart
    assert same[0].color == same[1].color and same[0] != same[1]


def test_shades_run_from_darker_to_lighter() -> None:
    grey = [int(s[1:3], 16) for s in colors.shades("#808080", 3)]
    assert grey[0] < 0x80 < grey[2] and grey == sorted(grey)
    assert colors.shades("#1f77b4", 1) == ["#1f77b4"]
    with pytest.raises(ValueError, match="n must be"):
        colors.shades("#1f77b4", 0)


def _draw(rows: list[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> list[Any]:
    """The report's figures (kept open) of two rows, three seeds, two noise levels."""
    env = "SmoothGym/DoubleIntegrator-v0"
    data = report.SweepData("hand", "mlp", [env], rows, {env: ["0", "0.1"]})
    for k, row in enumerate(sorted(rows)):
        for noise in ("0", "0.1"):
            data.scores[(env, noise, row, "return")] = {s: -100.0 - 10 * k - s for s in range(3)}
            data.scores[(env, noise, row, "fluctuation")] = {s: 0.1 * (1 + k) + 0.01 * s
                                                             for s in range(3)}
    numbers = report.compute(data, n_resamples=100)
    figures: list[Any] = []
    monkeypatch.setattr(report._plt(), "close", figures.append)  # keep them open to look at
    figure = pytest.importorskip("matplotlib.figure", reason="figures need the report extra")
    monkeypatch.setattr(figure.Figure, "savefig", lambda *a, **k: None)  # fast: no PNG
    report.draw_figures(data, numbers, tmp_path)
    monkeypatch.undo()
    return figures


def test_a_report_colours_each_row_the_same_in_either_order(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    seen = []
    for rows in (["mlp", "lipsnet-l"], ["lipsnet-l", "mlp"]):
        pareto, noise = _draw(rows, monkeypatch, tmp_path)
        lines = {ln.get_label(): ln.get_color() for ax in noise.axes for ln in ax.get_lines()}
        points = {c.get_label(): c.lines[0].get_color() for c in pareto.axes[0].containers}
        assert lines == points == {r: COLORS[r] for r in rows}
        seen.append(lines)
        for fig in (pareto, noise):
            report._plt().close(fig)
    assert seen[0] == seen[1]
