"""Every Python code block of README.md and docs/**/*.md runs (so the docs cannot rot).

One test per block (``test_doc_block[docs/wrappers.md:2]``: the file's second Python block),
run in a fresh namespace inside a temporary working directory. HTML comments on the lines right
before a block's opening fence (blank lines between are allowed) change how it runs:

* ``<!-- no-test -->``: not run (a fragment, a placeholder, a block that needs a GPU ...);
* ``<!-- slow -->``: marked ``slow`` (deselect with ``-m "not slow"``);
* ``<!-- continue -->``: run after the file's previous block(s), in their namespace (an example
  split by prose; previous ``no-test`` blocks are skipped).

Blocks with ``>>>`` prompts run as doctests (their printed output is compared). Each block may
use ``DOC_BLOCK_TIMEOUT`` seconds of CPU time (default 120): what the block itself costs, so that
a busy machine (parallel test workers, other jobs) does not fail it; a block that hangs without
computing is stopped after ten times as long on the wall clock. Only fences tagged ``python`` /
``py`` / ``pycon`` are run; ``bash`` and untagged blocks are not.
"""

from __future__ import annotations

import doctest
import os
import re
import signal
import sys
import types
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*(?P<info>[^`\s]*)[^`]*$")
MARKER = re.compile(r"^\s*<!--\s*(?P<words>[a-z][a-z \-]*?)\s*-->\s*$")
PYTHON_TAGS = {"python", "py", "python3", "pycon"}
KNOWN_MARKERS = {"no-test", "slow", "continue"}
TIMEOUT = float(os.environ.get("DOC_BLOCK_TIMEOUT", "120"))  # CPU seconds per block
WALL_FACTOR = 10  # the wall-clock limit, for a block that waits instead of computing


@dataclass
class Block:
    path: Path
    index: int  # 1-based among the file's Python blocks
    line: int  # 1-based line of the opening fence
    code: str
    markers: set[str] = field(default_factory=set)

    @property
    def id(self) -> str:
        return f"{self.path.relative_to(REPO).as_posix()}:{self.index}"


def markdown_files() -> list[Path]:
    files = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
    return [f for f in files if f.is_file()]


def parse_blocks(path: Path, text: str | None = None) -> list[Block]:
    """The Python blocks of a Markdown file, with the markers written before each."""
    lines = (path.read_text(encoding="utf-8") if text is None else text).splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, indent = m["fence"], len(m["indent"].expandtabs())
        tag = m["info"].lower().strip("{}.")
        start = i
        body: list[str] = []
        i += 1
        while i < len(lines):
            close = FENCE.match(lines[i])
            if (close and close["fence"][0] == fence[0] and len(close["fence"]) >= len(fence)
                    and not close["info"]):
                break
            body.append(lines[i])
            i += 1
        i += 1  # past the closing fence (or the end of an unclosed block)
        if tag not in PYTHON_TAGS:
            continue
        markers = _markers_before(lines, start)
        dedented = [ln[indent:] if ln[:indent].strip() == "" else ln for ln in body]
        blocks.append(Block(path, len(blocks) + 1, start + 1, "\n".join(dedented) + "\n",
                            markers))
    return blocks


def _markers_before(lines: list[str], fence_line: int) -> set[str]:
    found: set[str] = set()
    j = fence_line - 1
    while j >= 0:
        if not lines[j].strip():
            j -= 1
            continue
        m = MARKER.match(lines[j])
        if not m:
            break
        words = set(m["words"].split())
        if words <= KNOWN_MARKERS:
            found |= words
        j -= 1
    return found


def all_blocks() -> list[Block]:
    return [b for f in markdown_files() for b in parse_blocks(f)]


def _chain(block: Block, blocks: list[Block]) -> list[Block]:
    """The block and, with ``continue``, the earlier blocks of its file it continues."""
    same = [b for b in blocks if b.path == block.path and b.index <= block.index]
    chain = [block]
    for b in reversed(same[:-1]):
        if "continue" not in chain[0].markers:
            break
        chain.insert(0, b)
    return chain


def _params() -> list:
    params = []
    for b in all_blocks():
        marks = []
        if "no-test" in b.markers:
            marks.append(pytest.mark.skip(reason="marked <!-- no-test --> in the Markdown"))
        if "slow" in b.markers:
            marks.append(pytest.mark.slow)
        params.append(pytest.param(b, id=b.id, marks=marks))
    return params


@contextmanager
def _time_limit(seconds: float, what: str) -> Iterator[None]:
    """Raise TimeoutError in the block once this process used ``seconds`` of CPU time (all its
    threads) in it, or ``WALL_FACTOR`` times as long passed on the wall clock."""
    if not hasattr(signal, "setitimer") or seconds <= 0:
        yield
        return

    def expired(signum: int, frame: object) -> None:
        if signum == signal.SIGPROF:
            spent = f"used more than {seconds:g} s of CPU time"
        else:
            spent = f"ran longer than {WALL_FACTOR * seconds:g} s (wall clock: a hang?)"
        raise TimeoutError(f"{what} {spent} (mark it <!-- slow --> and make it shorter, or set "
                           "DOC_BLOCK_TIMEOUT)")

    timers = {signal.SIGPROF: (signal.ITIMER_PROF, seconds),
              signal.SIGALRM: (signal.ITIMER_REAL, WALL_FACTOR * seconds)}
    old = {sig: signal.signal(sig, expired) for sig in timers}
    for timer, limit in timers.values():
        signal.setitimer(timer, limit)
    try:
        yield
    finally:
        for sig, (timer, _) in timers.items():
            signal.setitimer(timer, 0)
            signal.signal(sig, old[sig])


@contextmanager
def _isolated_registries() -> Iterator[None]:
    """Undo what a block registers (Gymnasium envs, agents' actors) after it ran."""
    import gymnasium as gym

    import smoothgym  # noqa: F401 - its own registrations belong to the baseline

    env_ids = set(gym.registry)
    actors = None
    if "agents.networks.actors" in sys.modules:
        actors = dict(sys.modules["agents.networks.actors"]._REGISTRY)
    try:
        yield
    finally:
        for env_id in set(gym.registry) - env_ids:
            del gym.registry[env_id]
        if actors is not None:
            registry = sys.modules["agents.networks.actors"]._REGISTRY
            registry.clear()
            registry.update(actors)


def run_block(block: Block, namespace: dict) -> None:
    """Execute one block (as doctest when it has ``>>>`` prompts) in ``namespace``."""
    name = f"{block.id} (line {block.line})"
    if re.search(r"^\s*>>>", block.code, re.MULTILINE):
        test = doctest.DocTestParser().get_doctest(block.code, namespace, name,
                                                   str(block.path), block.line)
        runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS
                                       | doctest.NORMALIZE_WHITESPACE)
        out: list[str] = []
        runner.run(test, out=out.append, clear_globs=False)
        if runner.failures:
            pytest.fail(f"{name}: doctest failed\n" + "".join(out), pytrace=False)
        return
    code = compile(block.code, f"{block.path}:{block.line}", "exec")
    exec(code, namespace)


@pytest.mark.parametrize("block", _params())
def test_doc_block(block: Block, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.syspath_prepend(str(REPO))
    # a real module, so that what needs its definitions' module (dataclasses, pickle) finds it
    module = types.ModuleType("__doc_block__")
    monkeypatch.setitem(sys.modules, module.__name__, module)
    namespace = module.__dict__
    blocks = all_blocks()
    with _isolated_registries(), _time_limit(TIMEOUT, block.id):
        for b in _chain(block, blocks):
            if "no-test" not in b.markers:  # a continued no-test block is skipped too
                run_block(b, namespace)


# -- the runner itself ----------------------------------------------------------------------------


SAMPLE = """\
Intro.

```python
x = 1
```

<!-- no-test -->
```python
raise RuntimeError("never run")
```

<!-- slow -->

<!-- continue -->
```py
y = x + 1
```

```bash
echo not python
```

- a list item:

  ```python
  z = 3
  ```

````python
s = '''```'''
````

```pycon
>>> 1 + 1
2
```
"""


def test_parser_finds_blocks_markers_and_indented_fences(tmp_path: Path) -> None:
    path = REPO / "docs" / "sample.md"  # only its name is used
    blocks = parse_blocks(path, SAMPLE)
    assert [b.code for b in blocks] == ["x = 1\n", 'raise RuntimeError("never run")\n',
                                        "y = x + 1\n", "z = 3\n", "s = '''```'''\n",
                                        ">>> 1 + 1\n2\n"]
    assert [b.markers for b in blocks] == [set(), {"no-test"}, {"slow", "continue"}, set(),
                                           set(), set()]
    assert [b.line for b in blocks] == [3, 8, 15, 25, 29, 33]
    assert _chain(blocks[2], blocks) == blocks[1:3]  # (the no-test one is skipped when run)
    assert _chain(blocks[3], blocks) == [blocks[3]]
    ns: dict = {}
    run_block(blocks[5], ns)  # a passing doctest
    bad = Block(path, 9, 1, ">>> 1 + 1\n3\n")
    with pytest.raises(pytest.fail.Exception, match="doctest failed"):
        run_block(bad, {})


def test_every_markdown_file_is_collected() -> None:
    names = {f.relative_to(REPO).as_posix() for f in markdown_files()}
    assert "README.md" in names and "docs/index.md" in names
    assert all(n == "README.md" or n.startswith("docs/") for n in names)


def test_time_limit_is_cpu_time_with_a_wall_clock_backstop(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    monkeypatch.setattr(sys.modules[__name__], "WALL_FACTOR", 1000)
    with _time_limit(0.1, "waiting"):
        time.sleep(0.3)  # three times the limit, but no CPU time: a busy machine's wait
    with (pytest.raises(TimeoutError, match=r"busy used more than 0.1 s of CPU time"),
          _time_limit(0.1, "busy")):
        while True:
            pass
    monkeypatch.setattr(sys.modules[__name__], "WALL_FACTOR", 2)
    with (pytest.raises(TimeoutError, match=r"hung ran longer than 0.2 s \(wall clock"),
          _time_limit(0.1, "hung")):
        time.sleep(30)


def _tables(text: str) -> list[list[list[str]]]:
    """The Markdown tables of ``text``, each as rows of stripped cells (header first)."""
    tables, rows = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            if not re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", line.strip()):
                rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            tables.append(rows)
            rows = []
    return tables


def test_no_page_prints_a_95_percent_ci_over_fewer_than_five_values() -> None:
    """Below 5 scores the bootstrap interval of the IQM is their range: a table whose header
    says "95 % CI", or a row whose cell labels its interval "(95 % CI)", may not have a count
    column (n, runs, seeds) below 5."""
    bad = []
    for path in [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]:
        for table in _tables(path.read_text()):
            head = table[0]
            ci_head = any("95 % CI" in h for h in head) and not any("range" in h for h in head)
            counts = [i for i, h in enumerate(head) if h in ("n", "runs", "seeds")]
            for row in table[1:]:
                small = [row[i] for i in counts if i < len(row) and row[i].isdigit()
                         and int(row[i]) < 5]
                if small and (ci_head or any("(95 % CI)" in cell for cell in row)):
                    bad.append(f"{path.relative_to(REPO)}: {' | '.join(row[:3])}")
    assert not bad, "\n".join(bad)


def test_ci_runs_the_readme_test_command_and_the_slow_set_it_leaves_out() -> None:
    readme = (REPO / "README.md").read_text()
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    setup = next(line for line in readme.splitlines() if "pip install torch==2.13.0" in line
                 and "pytest" in line)
    command = "python -m pytest" + setup.split("python -m pytest", 1)[1]
    assert command == 'python -m pytest -q -n auto -m "not slow"'
    assert command in ci and "python -m pytest -q -n auto -m slow" in ci
