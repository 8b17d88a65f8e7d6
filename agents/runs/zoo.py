"""The model zoo: trained policies shipped with the package, each with its metadata, its
evaluation and the checksums of its files.

An **entry** is a directory ``ZOO/NAME/`` shaped like a run directory, so everything that takes
a run takes it (:func:`~agents.runs.evaluate.load_policy`, :func:`~agents.runs.evaluate_run`,
:func:`~agents.runs.export_run`)::

    policy.pt      the actor's tensors and the run's configuration (loaded weights-only: no
                   code in it runs, see agents.runs.checkpoint)
    config.json    the run's configuration (its config hash is checked against policy.pt's)
    zoo.json       what the entry is: env, algorithm, actor, network, methods, training seed
                   and steps; the results page it stands for; the evaluation protocol and the
                   numbers it gives (per level, every episode); the SHA-256 and size of the
                   two files above

Nothing in an entry is code: tensors and JSON. :func:`get_entry` checks both files against
``zoo.json``'s checksums before anything uses them, so a damaged or swapped file is refused.
The shipped zoo is ``agents/model_zoo/`` (package data: it ships in the wheel); ``zoo:NAME``
names one of its entries on the command lines (``python -m agents.evaluate zoo:NAME``,
``agents.export zoo:NAME``). :func:`add_entry` makes an entry from a finished run (the sweep's
``--zoo DIR`` calls it for every finished point), :func:`check_entry` evaluates an entry again
under its protocol and compares with the numbers it records.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.runs.checkpoint import CONFIG_NAME, POLICY_NAME, atomic_json_save, read_json
from agents.runs.evaluate import EvalProtocol, EvalResult, evaluate_run, load_policy, run_network
from agents.runs.files import check_name, check_output_dir
from agents.utils import jsonable

__all__ = ["ENTRY_FILE", "ZOO_DIR", "ZOO_PREFIX", "EntryCheck", "ZooEntry", "add_entry",
           "check_entry", "get_entry", "list_entries", "protocol_table", "resolve_run"]

#: The shipped zoo (package data of ``agents``).
ZOO_DIR = Path(__file__).resolve().parents[1] / "model_zoo"
#: What names a shipped entry on the command lines: ``zoo:NAME``.
ZOO_PREFIX = "zoo:"
ENTRY_FILE = "zoo.json"
ENTRY_FORMAT = "smoothgym-zoo-entry"
ENTRY_VERSION = 1
#: The files of an entry that zoo.json's checksums cover.
ENTRY_FILES = (POLICY_NAME, CONFIG_NAME)
#: The keys every zoo.json has.
ENTRY_KEYS = ("env", "algo", "actor", "network", "methods", "seed", "total_steps", "protocol",
              "results", "files")
#: :func:`check_entry`'s tolerance: the same numbers up to float rounding (relative).
CHECK_RTOL = 1e-6


@dataclass(frozen=True)
class ZooEntry:
    """One entry: its directory and its ``zoo.json`` (``meta``)."""

    name: str
    path: Path
    meta: dict[str, Any]

    @property
    def protocol(self) -> EvalProtocol:
        """The evaluation protocol the recorded numbers come from."""
        return EvalProtocol.from_mapping(self.meta["protocol"], f"{self.path / ENTRY_FILE} "
                                                                "protocol")

    @property
    def results(self) -> dict[str, EvalResult]:
        """The recorded numbers: noise label -> the evaluation's episodes."""
        return {label: EvalResult(list(r["returns"]), list(r["fluctuations"]),
                                  list(r.get("lengths", [])))
                for label, r in self.meta["results"].items()}

    @property
    def headline(self) -> tuple[str, EvalResult]:
        """The level the results page quotes (``zoo.json``'s ``headline``, else the first) and
        its numbers."""
        results = self.results
        label = self.meta.get("headline") or next(iter(results))
        return label, results[label]

    @property
    def size(self) -> int:
        """Bytes of the entry's files."""
        return sum(f.stat().st_size for f in self.path.iterdir() if f.is_file())

    def row(self) -> dict[str, Any]:
        """What ``python -m agents.zoo list`` shows of the entry."""
        label, r = self.headline
        m = self.meta
        return {"name": self.name, "env": m["env"], "algo": m["algo"], "actor": m["actor"],
                "network": m["network"], "methods": list(m["methods"]), "seed": m["seed"],
                "total_steps": m["total_steps"], "page": m.get("page"), "noise": label,
                "return": r.return_mean, "fluctuation": r.fluctuation_mean,
                "episodes": len(r.returns), "bytes": self.size}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def _root(zoo: str | Path | None) -> Path:
    return ZOO_DIR if zoo is None else Path(zoo)


def _read_entry(path: Path) -> ZooEntry:
    """The entry in ``path`` with its files checked against its checksums (ValueError)."""
    meta = read_json(path / ENTRY_FILE, f"zoo entry {path.name}")
    if meta.get("format") != ENTRY_FORMAT or meta.get("version") != ENTRY_VERSION:
        raise ValueError(f"{path / ENTRY_FILE} is not a {ENTRY_FORMAT} file of version "
                         f"{ENTRY_VERSION}")
    missing = [k for k in ENTRY_KEYS if k not in meta]
    if missing:
        raise ValueError(f"{path / ENTRY_FILE} lacks {missing}")
    results = meta["results"]
    if not isinstance(results, Mapping) or not results or \
            meta.get("headline") not in (None, *results):
        raise ValueError(f"{path / ENTRY_FILE}: its results must be a non-empty table of noise "
                         f"levels holding its headline level {meta.get('headline')!r}")
    files = meta.get("files")
    if not isinstance(files, Mapping) or set(files) != set(ENTRY_FILES):
        raise ValueError(f"{path / ENTRY_FILE} must record the checksums of {ENTRY_FILES}")
    for name in ENTRY_FILES:
        file = path / name
        if not file.is_file():
            raise ValueError(f"zoo entry {path.name}: {name} is missing")
        digest = _sha256(file)
        if digest != files[name].get("sha256"):
            raise ValueError(f"zoo entry {path.name}: {name} does not match its checksum in "
                             f"{ENTRY_FILE} (SHA-256 {digest[:16]}..., recorded "
                             f"{str(files[name].get('sha256'))[:16]}...): damaged or replaced")
    return ZooEntry(path.name, path, meta)


def list_entries(zoo: str | Path | None = None) -> list[ZooEntry]:
    """Every entry of ``zoo`` (default: the shipped one), by name, each checked."""
    root = _root(zoo)
    if not root.is_dir():
        return []
    return [_read_entry(p) for p in sorted(root.iterdir()) if (p / ENTRY_FILE).is_file()]


def get_entry(name: str, zoo: str | Path | None = None) -> ZooEntry:
    """The entry ``name`` of ``zoo`` (default: the shipped one), its files checked against its
    checksums; ValueError naming the entries there are when it does not exist."""
    root = _root(zoo)
    check_name(name, "zoo entry")
    path = root / name
    if not (path / ENTRY_FILE).is_file():
        known = [p.name for p in sorted(root.iterdir()) if (p / ENTRY_FILE).is_file()] \
            if root.is_dir() else []
        raise ValueError(f"no zoo entry {name!r} in {root} (entries: "
                         f"{', '.join(known) or 'none'}; python -m agents.zoo list)")
    return _read_entry(path)


def resolve_run(ref: str | Path, zoo: str | Path | None = None) -> tuple[Path, ZooEntry | None]:
    """A run directory from a command line's argument: ``zoo:NAME`` is the checked entry's
    directory (and the entry), anything else the path itself (and None)."""
    text = str(ref)
    if text.startswith(ZOO_PREFIX):
        entry = get_entry(text[len(ZOO_PREFIX):], zoo)
        return entry.path, entry
    return Path(ref), None


def protocol_table(protocol: EvalProtocol) -> dict[str, Any]:
    """``protocol`` as a table of ``agents.evaluate`` options (a sweep's ``[eval]`` keys),
    which :meth:`EvalProtocol.from_mapping` reads back into the same protocol."""
    table: dict[str, Any] = {"episodes": protocol.episodes, "obs_noise": list(protocol.obs_noise),
                             "seed": protocol.seed, "score_all_steps": protocol.score_all_steps}
    if protocol.env_kwargs is not None:
        table["env_kwargs"] = dict(protocol.env_kwargs)
    if protocol.imports:
        table["import"] = list(protocol.imports)
    return jsonable(table)


def add_entry(run_dir: str | Path, name: str, *, zoo: str | Path | None = None,
              protocol: EvalProtocol | None = None,
              evaluation: Mapping[str, Any] | None = None, page: str | None = None,
              headline: str | None = None, source: str | None = None,
              overwrite: bool = False) -> ZooEntry:
    """Make zoo entry ``name`` in ``zoo`` (default: the shipped one) from the finished run in
    ``run_dir``: its ``policy.pt`` and ``config.json``, and its numbers under ``protocol``
    (default :class:`EvalProtocol`'s), evaluated here unless ``evaluation`` (the payload of
    :func:`~agents.runs.evaluate_run` under that protocol, e.g. a sweep point's) gives them.

    ``page``: the results page the entry stands for; ``headline``: the noise level of the
    numbers it quotes (default: the first); ``source``: how the run was made (free text).
    Written to a temporary directory beside the entry, then renamed into place. ValueError,
    before any evaluation, for a bad name, an existing entry (unless ``overwrite``), an
    unfinished run or a run whose policy cannot be loaded.
    """
    root = _root(zoo)
    check_name(name, "zoo entry")
    check_output_dir(root, "zoo")
    target = root / name
    if target.exists() and not overwrite:
        raise ValueError(f"zoo entry {name!r} exists in {root} (pass overwrite=True / --force "
                         f"to replace it)")
    run_dir = Path(run_dir)
    protocol = EvalProtocol() if protocol is None else protocol
    policy, run = load_policy(run_dir, protocol.imports)
    if policy.source is not None and policy.source.finished is False:
        raise ValueError(f"{run_dir}: {policy.source.describe()}: a zoo entry is a finished "
                         f"run")
    if evaluation is None:
        evaluation = evaluate_run(run_dir, protocol).payload
    results = dict(evaluation["results"])
    if headline is not None and headline not in results:
        raise ValueError(f"headline {headline!r} is not an evaluated level ({list(results)})")
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{name}.", suffix=".tmp"))
    try:
        shutil.copyfile(run_dir / POLICY_NAME, tmp / POLICY_NAME)
        if (run_dir / CONFIG_NAME).is_file():
            shutil.copyfile(run_dir / CONFIG_NAME, tmp / CONFIG_NAME)
        else:  # a run directory without config.json: the policy's own record of its run
            atomic_json_save(jsonable(run), tmp / CONFIG_NAME)
        meta = {"format": ENTRY_FORMAT, "version": ENTRY_VERSION, "name": name,
                "env": run["env"], "algo": run.get("algo", "td3"), "actor": run["actor"],
                "network": run_network(run),
                "methods": [m["name"] for m in run.get("methods") or []],
                "seed": run.get("seed"), "total_steps": run.get("total_steps"),
                "config_hash": policy.source.config_hash if policy.source else None,
                "page": page, "headline": headline, "source": source,
                "protocol": protocol_table(protocol),
                "results": jsonable(results),
                "files": {f: {"sha256": _sha256(tmp / f), "bytes": (tmp / f).stat().st_size}
                          for f in ENTRY_FILES}}
        atomic_json_save(meta, tmp / ENTRY_FILE)
        for f in tmp.iterdir():  # mkdtemp makes a 0700 directory; entries are shared files
            os.chmod(f, 0o644)
        os.chmod(tmp, 0o755)
        if target.exists():
            shutil.rmtree(target)
        os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return _read_entry(target)


@dataclass(frozen=True)
class EntryCheck:
    """:func:`check_entry`'s answer: the recorded and the new numbers, level by level."""

    entry: ZooEntry
    recorded: dict[str, EvalResult]
    now: dict[str, EvalResult]
    max_rel_error: float

    @property
    def matches(self) -> bool:
        return self.max_rel_error <= CHECK_RTOL


def _rel_error(a: Sequence[float], b: Sequence[float]) -> float:
    if len(a) != len(b):
        return math.inf
    return max((abs(x - y) / max(abs(x), abs(y), 1e-12) for x, y in zip(a, b, strict=True)),
               default=0.0)


def check_entry(entry: ZooEntry) -> EntryCheck:
    """Evaluate ``entry`` again under its protocol and compare every episode's return and
    fluctuation with the recorded ones (relative error; :attr:`EntryCheck.matches` within
    float rounding, :data:`CHECK_RTOL`)."""
    now = dict(evaluate_run(entry.path, entry.protocol).rows)
    recorded = entry.results
    error = 0.0 if set(now) == set(recorded) else math.inf
    for label in set(now) & set(recorded):
        error = max(error, _rel_error(recorded[label].returns, now[label].returns),
                    _rel_error(recorded[label].fluctuations, now[label].fluctuations))
    return EntryCheck(entry, recorded, now, error)
