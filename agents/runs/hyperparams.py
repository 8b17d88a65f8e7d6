"""Per-env hyperparameter files: ``agents/hyperparams/<algo>.toml``, one table per env id.

The shipped files (``td3.toml``, ``sac.toml``, ``ppo.toml``, ``infadp.toml``, ``spil.toml``,
package data) are the source of the env presets: what a run on that env uses unless its flags,
its ``--config`` file or a sweep's ``[train]`` table say otherwise
(:func:`agents.runs.options.resolve_run`). :mod:`agents.runs.presets` is a view of them. A
table holds run options under their keys (:mod:`agents.runs.options`: the flags without
``--``), only the values that differ from the
algorithm's defaults (the paper's tables 13, 9 and 10: ``TD3Config``, ``INFADPConfig``,
``SPILConfig``), and three reserved keys:

- ``source``: where the numbers come from (config.json's ``preset`` records it);
- ``actors``: a table per actor name of that actor's options on the env;
- ``same_as``: the id of another table of the file that this env uses (``dm_control/*`` ids).

``--hyperparams FILE`` (``"hyperparams"`` in a table of options) uses another file of that
layout, a shipped one by name (``td3``, ``sac``, ``ppo``, ``infadp``, ``spil``), or ``none``
for no table. This module reads the files; :func:`agents.runs.options.env_hyperparams`
checks a table's values as every other run option is checked.

    >>> label, tables = read_tables(None, "td3")
    >>> label, tables["SmoothGym/DoubleIntegrator-v0"]["actors"]["lipsnet-l"]
    ('agents/hyperparams/td3.toml', {'k_init': 1.0, 'penalty': 0.1})
"""

from __future__ import annotations

import functools
import importlib.resources
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["NONE", "NOT_IN_TABLES", "RESERVED", "SHIPPED", "EnvHyperparams", "read_tables",
           "shipped_names"]

#: ``--hyperparams none``: no table (the algorithm's and the actors' own defaults).
NONE = "none"
#: Keys of a table that are not run options.
RESERVED = ("source", "actors", "same_as")
#: Run options a table cannot hold: they choose the table, or how to run.
NOT_IN_TABLES = frozenset({"env", "algo", "actor", "hyperparams", "paper_defaults",
                           "config_file", "threads", "progress", "tensorboard", "track"})
#: Where the shipped files are, as their records name them.
SHIPPED = "agents/hyperparams"


def shipped_names() -> list[str]:
    """The shipped files' names (``td3``, ...), sorted."""
    folder = importlib.resources.files("agents") / "hyperparams"
    return sorted(p.name.removesuffix(".toml") for p in folder.iterdir()
                  if p.name.endswith(".toml"))


@dataclass(frozen=True)
class EnvHyperparams:
    """One env's table, checked: ``options`` and each actor's options are canonical run
    options (dest -> value, :func:`agents.runs.options.options_from_mapping`)."""

    env: str
    file: str
    source: str = ""
    options: Mapping[str, Any] = field(default_factory=dict)
    actors: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def describe(self) -> str:
        """How config.json's ``preset`` names it: the file, the table and its source."""
        return f"{self.file} [{self.env}]" + (f": {self.source}" if self.source else "")


def _locate(spec: str | Path | None, algo: str) -> tuple[str, Any] | None:
    """(label, readable file) of ``--hyperparams spec`` for ``algo``; None for no file."""
    if spec is None:
        spec = algo
        if spec not in shipped_names():
            return None  # an algorithm without a shipped file
    if isinstance(spec, str) and spec == NONE:
        return None
    if isinstance(spec, str) and spec in shipped_names():
        return (f"{SHIPPED}/{spec}.toml",
                importlib.resources.files("agents") / "hyperparams" / f"{spec}.toml")
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"--hyperparams {spec}: no such file (shipped: "
                         f"{', '.join(shipped_names())}; {NONE}: no table)")
    return str(path), path


def read_tables(spec: str | Path | None, algo: str) -> tuple[str, dict[str, dict[str, Any]]]:
    """(the file's label, its tables by env id with ``same_as`` followed) of ``--hyperparams
    spec`` (None: the shipped file of ``algo``); ``("", {})`` without a file. ValueError naming
    the file and the table for a malformed one."""
    found = _locate(spec, algo)
    if found is None:
        return "", {}
    label, file = found
    return label, _parse(label, file.read_text())


@functools.lru_cache(maxsize=16)
def _parse(label: str, text: str) -> dict[str, dict[str, Any]]:
    from agents.utils import tomllib

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--hyperparams {label}: not valid TOML ({exc})") from None
    tables: dict[str, dict[str, Any]] = {}
    for env, table in data.items():
        where = f"--hyperparams {label} [{env}]"
        if not isinstance(table, Mapping):
            raise ValueError(f"{where} must be a table of run options, got {table!r}")
        if "same_as" in table:
            target = data.get(table["same_as"])
            if set(table) != {"same_as"} or not isinstance(target, Mapping) \
                    or "same_as" in target:
                raise ValueError(f"{where}: same_as must be alone and name another table of "
                                 f"the file (without same_as), got {table!r}")
            table = target
        source, actors = table.get("source", ""), table.get("actors", {})
        if not isinstance(source, str):
            raise ValueError(f"{where} source must be a string, got {source!r}")
        if not (isinstance(actors, Mapping) and all(isinstance(v, Mapping)
                                                    for v in actors.values())):
            raise ValueError(f"{where} actors must hold one table of options per actor, got "
                             f"{actors!r}")
        tables[env] = {"source": source, "actors": {k: dict(v) for k, v in actors.items()},
                       "options": {k: v for k, v in table.items() if k not in RESERVED}}
    return tables
