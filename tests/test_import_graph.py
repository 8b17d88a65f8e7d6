"""The import graph of ``smoothgym``, ``lipsnet`` and ``agents``: layered and without cycles.

Every module of the three packages is parsed with :mod:`ast`; each ``import`` (at module level
and inside functions) becomes an edge to the most specific module of the three packages that
exists: ``from a.b import c`` is ``a.b.c`` when that is a module, else ``a.b``; ``import a.b``
is ``a.b``. No implicit edge is added to parent packages (Python runs ``a/__init__.py`` before
``a.b``, but that edge would make every package look cyclic with its own modules).

The rules:

- no import cycle inside ``smoothgym`` and inside ``lipsnet`` (a cycle makes the import order
  matter and the modules impossible to read one at a time);
- nothing imports upward: ``smoothgym`` imports neither ``lipsnet`` nor ``agents``, ``lipsnet``
  imports neither ``smoothgym`` nor ``agents``; the one exception is
  ``smoothgym.integrations``, the optional bridges to RL libraries, which may import
  ``lipsnet`` inside a function (never at module level);
- at module level ``smoothgym`` needs only Gymnasium and NumPy and ``lipsnet`` only torch
  (besides the standard library and themselves); any other third-party import is inside a
  function, so that the optional extras stay optional.

Imports under ``if TYPE_CHECKING:`` are not run and are not edges.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("smoothgym", "lipsnet", "agents")

#: Third-party top-level packages each package may import at module level.
MODULE_LEVEL_DEPENDENCIES = {"smoothgym": {"gymnasium", "numpy"}, "lipsnet": {"torch"}}


@dataclass(frozen=True)
class Import:
    """One import statement's target, as written (absolute) and where it is."""

    source: str  # the importing module
    target: str  # the module named, e.g. "a.b" for `from a.b import c`
    names: tuple[str, ...]  # the names imported from it (empty for `import a.b`)
    line: int
    in_function: bool


def module_files() -> dict[str, Path]:
    """Module name -> file, for every ``.py`` file of the three packages."""
    modules: dict[str, Path] = {}
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            parts = path.relative_to(REPO).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join(parts)] = path
    return modules


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(
    nodes: Iterable[ast.AST], in_function: bool
) -> Iterator[tuple[ast.Import | ast.ImportFrom, bool]]:
    """The import statements among ``nodes`` and inside them, each with whether it is in a
    function (run on a call, not at import)."""
    for node in nodes:
        if isinstance(node, ast.If) and _is_type_checking(node):
            yield from _imports(node.orelse, in_function)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node, in_function
        function = isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        yield from _imports(ast.iter_child_nodes(node), in_function or function)


def parse_imports(name: str, path: Path) -> list[Import]:
    """The imports of module ``name`` (relative ones made absolute)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    found = []
    for node, in_function in _imports(tree.body, False):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append(Import(name, alias.name, (), node.lineno, in_function))
            continue
        if node.level:
            base = name.split(".")
            if not is_package:
                base = base[:-1]
            base = base[: len(base) - (node.level - 1)]
            target = ".".join([*base, *([node.module] if node.module else [])])
        else:
            target = node.module or ""
        names = tuple(alias.name for alias in node.names)
        found.append(Import(name, target, names, node.lineno, in_function))
    return found


def resolve(imp: Import, modules: dict[str, Path]) -> list[str]:
    """The modules of the three packages an import reaches (most specific that exists)."""

    def existing(dotted: str) -> str | None:
        parts = dotted.split(".")
        for n in range(len(parts), 0, -1):
            candidate = ".".join(parts[:n])
            if candidate in modules:
                return candidate
        return None

    if imp.target.split(".")[0] not in PACKAGES:
        return []
    if not imp.names:
        found = existing(imp.target)
        return [found] if found else []
    out = []
    for alias in imp.names:
        sub = f"{imp.target}.{alias}"
        found = sub if sub in modules else existing(imp.target)
        if found and found not in out:
            out.append(found)
    return out


@pytest.fixture(scope="module")
def graph() -> tuple[dict[str, Path], list[Import], dict[str, set[str]]]:
    modules = module_files()
    imports = [imp for name, path in modules.items() for imp in parse_imports(name, path)]
    edges: dict[str, set[str]] = {name: set() for name in modules}
    for imp in imports:
        edges[imp.source].update(t for t in resolve(imp, modules) if t != imp.source)
    return modules, imports, edges


def find_cycles(edges: dict[str, set[str]], package: str) -> list[list[str]]:
    """One cycle (its modules in import order, first repeated last) per strongly connected
    component of more than one module among ``package``'s modules (Tarjan's algorithm)."""
    nodes = sorted(n for n in edges if n.split(".")[0] == package)
    inside = set(nodes)
    succ = {n: sorted(t for t in edges[n] if t in inside) for n in nodes}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def strongconnect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in succ[v]:
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in nodes:
        if v not in index:
            strongconnect(v)

    cycles = []
    for component in components:
        members = set(component)
        start = component[0]
        # Breadth-first from start's successors back to start: the shortest cycle through it.
        parent: dict[str, str] = {}
        frontier = [start]
        while frontier and start not in parent:
            nxt = []
            for v in frontier:
                for w in succ[v]:
                    if w in members and w not in parent:
                        parent[w] = v
                        nxt.append(w)
            frontier = nxt
        path = [start]
        v = parent[start]
        while v != start:
            path.append(v)
            v = parent[v]
        path.append(start)
        cycles.append(path[::-1])
    return cycles


def describe(cycles: list[list[str]], modules: dict[str, Path]) -> str:
    return "\n".join(
        " -> ".join(modules[m].relative_to(REPO).as_posix() for m in cycle) for cycle in cycles
    )


# -------------------------------------------------------------------------- the checker itself


def test_the_checker_resolves_imports_to_the_most_specific_module(tmp_path):
    modules = {
        name: tmp_path / f"{name}.py"
        for name in ("smoothgym", "smoothgym.wrappers", "smoothgym.wrappers.utils")
    }
    wrapper = Import("smoothgym.setups", "smoothgym.wrappers", ("ObservationNoise",), 1, False)
    module = Import("smoothgym.setups", "smoothgym.wrappers", ("utils", "X"), 1, False)
    plain = Import("smoothgym.setups", "smoothgym.wrappers.utils.deep", (), 1, True)
    other = Import("smoothgym.setups", "numpy.random", ("default_rng",), 1, False)
    assert resolve(wrapper, modules) == ["smoothgym.wrappers"]
    assert resolve(module, modules) == ["smoothgym.wrappers.utils", "smoothgym.wrappers"]
    assert resolve(plain, modules) == ["smoothgym.wrappers.utils"]
    assert resolve(other, modules) == []


def test_the_checker_reads_relative_and_function_level_imports(tmp_path):
    path = tmp_path / "network.py"
    path.write_text(
        "from typing import TYPE_CHECKING\n"
        "from . import validation as check\n"
        "if TYPE_CHECKING:\n"
        "    import smoothgym\n"
        "class A:\n"
        "    import math\n"
        "    def f(self):\n"
        "        from .jacobian import jvp\n"
        "        import numpy\n",
        encoding="utf-8",
    )
    found = {(i.target, i.names, i.in_function) for i in parse_imports("lipsnet.network", path)}
    assert found == {
        ("typing", ("TYPE_CHECKING",), False),
        ("lipsnet", ("validation",), False),
        ("math", (), False),
        ("lipsnet.jacobian", ("jvp",), True),
        ("numpy", (), True),
    }


def test_the_checker_finds_a_cycle_and_names_its_modules():
    edges = {"p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a", "p.d"}, "p.d": set(), "q.x": {"q.x"}}
    assert find_cycles(edges, "p") == [["p.a", "p.b", "p.c", "p.a"]]
    assert find_cycles({"p.a": {"p.b"}, "p.b": set()}, "p") == []


# -------------------------------------------------------------------------------- the packages


@pytest.mark.parametrize("package", ["smoothgym", "lipsnet", "agents"])
def test_no_import_cycle(graph, package):
    modules, _, edges = graph
    cycles = find_cycles(edges, package)
    assert not cycles, f"import cycles in {package}:\n{describe(cycles, modules)}"


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [("smoothgym", {"lipsnet", "agents"}), ("lipsnet", {"smoothgym", "agents"})],
)
def test_nothing_imports_upward(graph, package, forbidden):
    modules, imports, _ = graph
    bad = []
    for imp in imports:
        top = imp.target.split(".")[0]
        if imp.source.split(".")[0] != package or top not in forbidden:
            continue
        bridge = imp.source.startswith("smoothgym.integrations") and top == "lipsnet"
        if bridge and imp.in_function:
            continue
        bad.append(f"{modules[imp.source].relative_to(REPO)}:{imp.line} imports {imp.target}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", ["smoothgym", "lipsnet"])
def test_module_level_imports_are_the_declared_dependencies(graph, package):
    modules, imports, _ = graph
    allowed = MODULE_LEVEL_DEPENDENCIES[package] | set(sys.stdlib_module_names) | {package}
    allowed.add("__future__")
    bad = [
        f"{modules[imp.source].relative_to(REPO)}:{imp.line} imports {imp.target} at module level"
        for imp in imports
        if imp.source.split(".")[0] == package
        and not imp.in_function
        and imp.target.split(".")[0] not in allowed
    ]
    assert not bad, "\n".join(bad)


#: The rooms of agents, lowest first: a room imports only rooms below it (and itself).
AGENTS_LAYERS = ("agents.utils", "agents.networks", "agents.methods", "agents.algorithms",
                 "agents.runs", "agents.sweep", "agents.analysis")
#: The command lines: nothing in the package imports them (they are its top).
AGENTS_COMMANDS = ("agents.train", "agents.evaluate", "agents.export", "agents.report",
                   "agents.plot", "agents.zoo", "agents.__main__")


def _room(module: str) -> str | None:
    return next((room for room in AGENTS_LAYERS
                 if module == room or module.startswith(room + ".")), None)


def test_agents_rooms_import_downward_only(graph):
    """networks < methods < algorithms < runs < sweep < analysis, the command lines on top: a
    room never imports a room above it or a command line (module level and inside functions)."""
    modules, imports, _ = graph
    bad = []
    for imp in imports:
        if not imp.source.startswith("agents.") or not imp.target.startswith("agents"):
            continue
        source, target = _room(imp.source), _room(imp.target)
        upward = (source is not None and target is not None and
                  AGENTS_LAYERS.index(target) > AGENTS_LAYERS.index(source))
        command = imp.target in AGENTS_COMMANDS and imp.source != "agents.__main__"
        if upward or command:
            bad.append(f"{modules[imp.source].relative_to(REPO)}:{imp.line} imports "
                       f"{imp.target}")
    assert not bad, "\n".join(bad)


def test_agents_has_its_rooms_and_no_long_file():
    """The folder shows the architecture; no module is over 600 lines."""
    root = REPO / "agents"
    for room in ("networks", "methods", "algorithms", "runs", "sweep", "analysis"):
        assert (root / room / "__init__.py").is_file(), room
    long = {str(p.relative_to(REPO)): n for p in root.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 600}
    assert not long, long


def test_the_dynamics_know_no_env(graph):
    """The models are named by the env classes (``dynamics_model()``), not looked up by the
    dynamics: ``smoothgym.dynamics`` imports only itself (and the argument checks)."""
    modules, imports, edges = graph
    allowed = ("smoothgym.dynamics", "smoothgym.validation")
    bad = [
        f"{modules[source].relative_to(REPO)} imports {target}"
        for source, targets in edges.items()
        if source.startswith("smoothgym.dynamics")
        for target in sorted(targets)
        if target.split(".")[0] in PACKAGES and not target.startswith(allowed)
    ]
    assert not bad, "\n".join(bad)


def test_the_wrappers_know_no_setup(graph):
    """The recorders read the scoring window from the env, not from the setups by env id."""
    modules, _, edges = graph
    bad = [
        f"{modules[source].relative_to(REPO)} imports {target}"
        for source, targets in edges.items()
        if source.startswith(("smoothgym.wrappers", "smoothgym.noise", "smoothgym.attributes"))
        for target in sorted(targets)
        if target.startswith(("smoothgym.setups", "smoothgym.envs", "smoothgym.registration"))
    ]
    assert not bad, "\n".join(bad)


def _private_torch_uses(path: Path) -> list[str]:
    """``torch._name`` attribute uses in a file (``torch.__version__`` and dunders are public)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id == "torch" and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            found.append(f"{path.relative_to(REPO)}:{node.lineno} torch.{node.attr}")
    return found


def test_the_checker_finds_private_torch_functions(tmp_path):
    bad = tmp_path / "m.py"
    bad.write_text("import torch\ntorch._foreach_add_([], 1)\nprint(torch.__version__)\n")
    old_repo = REPO
    try:
        globals()["REPO"] = tmp_path
        assert _private_torch_uses(bad) == ["m.py:2 torch._foreach_add_"]
    finally:
        globals()["REPO"] = old_repo


def test_no_private_torch_functions():
    """The code uses PyTorch's public API only (``torch._*`` may change without notice)."""
    files = [p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py")]
    found = [use for p in files for use in _private_torch_uses(p)]
    assert not found, "\n".join(found)
