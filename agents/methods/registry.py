"""The method registry and :class:`MethodSpec`, a method as a run records it.

A method is chosen by a spec: the command line's ``NAME`` or ``NAME:key=value,key=value``
(values parsed as Python literals), or a table ``{"name": ..., "options": {...}}`` (config.json,
a sweep spec). :meth:`MethodSpec.parse` reads either once, checks the name and options against
the registered class, and keeps every option with its resolved value; the spec is what
config.json stores, what a checkpoint compares and what :meth:`MethodSpec.build` turns into
the method object, in this one place.

    >>> from agents.methods import MethodSpec, parse_method_spec
    >>> parse_method_spec("lipsnet++:hidden_sizes=(32, 32),history=10")
    ('lipsnet++', {'hidden_sizes': (32, 32), 'history': 10})
    >>> spec = MethodSpec.parse("caps:sigma=0.05")
    >>> spec.record()
    {'name': 'caps', 'options': {'lambda_t': 0.1, 'lambda_s': 0.5, 'sigma': 0.05}}
    >>> MethodSpec.parse(spec.record()) == spec
    True
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from agents.methods.base import SmoothingMethod
from agents.utils import jsonable

#: The actor of a run that names none; a method that builds its own network replaces it.
DEFAULT_ACTOR = "mlp"

_REGISTRY: dict[str, type[SmoothingMethod]] = {}


def register_method(
    cls: type[SmoothingMethod], *, overwrite: bool = False
) -> type[SmoothingMethod]:
    """Make the dataclass ``cls`` selectable by ``cls.name`` (usable as a class decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, SmoothingMethod)):
        raise TypeError(f"a method must subclass SmoothingMethod, got {cls!r}")
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    if cls.name in _REGISTRY and not overwrite and _REGISTRY[cls.name] is not cls:
        raise ValueError(f"method {cls.name!r} is already registered (pass overwrite=True)")
    _REGISTRY[cls.name] = cls
    return cls


def method_names() -> list[str]:
    """The registered method names, sorted."""
    return sorted(_REGISTRY)


def method_class(name: str) -> type[SmoothingMethod]:
    """The class registered as ``name``; ValueError listing the known names otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown method {name!r}; known methods: {', '.join(method_names()) or 'none'}"
        ) from None


def make_method(name: str, options: Mapping[str, Any] | None = None) -> SmoothingMethod:
    """Build method ``name`` with ``options``; unknown options are a ValueError naming them."""
    cls = method_class(name)
    options = dict(options or {})
    unknown = sorted(set(options) - set(cls.option_names()))
    if unknown:
        raise ValueError(
            f"method {name!r} has no option(s) {', '.join(unknown)}; "
            f"its options: {', '.join(cls.option_names()) or 'none'}"
        )
    return cls(**options)


def _split_top_level(text: str) -> list[str]:
    """Split on the commas outside brackets and quotes, so values may be tuples or lists
    (``lipsnet++:hidden_sizes=(32, 32),history=10``)."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def parse_method_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``"NAME:key=value,..."`` -> ``(NAME, {key: value})``; ValueError on a malformed spec."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"method spec must be a non-empty string, got {spec!r}")
    name, _, rest = spec.strip().partition(":")
    options: dict[str, Any] = {}
    for item in filter(None, (part.strip() for part in _split_top_level(rest))):
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"method spec {spec!r}: expected key=value, got {item!r}")
        try:
            value = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError):
            value = text.strip()
        options[key.strip()] = value
    return name.strip(), options


@dataclass(frozen=True)
class MethodSpec:
    """One smoothing method of a run: its registered name and every option, resolved.

    Immutable and comparable (two specs are equal when they build the same method). Make it
    with :meth:`parse` (from a command-line string, a record or another spec), store it with
    :meth:`record`, turn it into the method object with :meth:`build`.
    """

    name: str
    options: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def parse(cls, spec: str | Mapping[str, Any] | MethodSpec) -> MethodSpec:
        """The spec of ``"NAME[:key=value,...]"`` or ``{"name": ..., "options": {...}}``.

        ValueError for an unknown name or option, or a value the method rejects: the method
        is built once here, and its options as it resolved them (defaults filled in) are kept.
        """
        if isinstance(spec, MethodSpec):
            return spec
        if isinstance(spec, str):
            name, options = parse_method_spec(spec)
        elif isinstance(spec, Mapping):
            unknown = sorted(set(spec) - {"name", "options"})
            if unknown or not isinstance(spec.get("name"), str):
                raise ValueError(f"a method record is {{'name': ..., 'options': {{...}}}}, got "
                                 f"{dict(spec)!r}")
            name, options = spec["name"], spec.get("options") or {}
            if not isinstance(options, Mapping):
                raise ValueError(f"method {name!r}: options must be a table, got {options!r}")
        else:
            raise ValueError(f"a method spec is 'NAME[:key=value,...]' or a record, got "
                             f"{spec!r}")
        method = make_method(name, options)
        return cls(name, tuple((k, jsonable(v)) for k, v in method.options().items()))

    def record(self) -> dict[str, Any]:
        """``{"name": ..., "options": {...}}``: the spec as config.json stores it."""
        return {"name": self.name, "options": dict(self.options)}

    def build(self) -> SmoothingMethod:
        """The method object (a new one on every call: methods may hold state)."""
        return make_method(self.name, dict(self.options))


def parse_methods(specs: Iterable[str | Mapping[str, Any] | MethodSpec] | None
                  ) -> tuple[MethodSpec, ...]:
    """Specs in order (``None`` or ``"none"`` entries: no method); a name twice is a ValueError."""
    out: list[MethodSpec] = []
    for spec in specs or ():
        if spec == "none":
            continue
        parsed = MethodSpec.parse(spec)
        if any(s.name == parsed.name for s in out):
            raise ValueError(f"method {parsed.name!r} given twice")
        out.append(parsed)
    return tuple(out)


def build_methods(specs: Iterable[MethodSpec]) -> list[SmoothingMethod]:
    """The method objects of ``specs``, in order."""
    return [spec.build() for spec in specs]


def make_methods(specs: Iterable[str]) -> list[SmoothingMethod]:
    """Methods from spec strings, in order; the same name twice is a ValueError."""
    return build_methods(parse_methods(specs))


def method_records(methods: Iterable[SmoothingMethod | MethodSpec]) -> list[dict[str, Any]]:
    """``[{"name": ..., "options": {...}}, ...]``: methods (or specs) as config.json has them."""
    return [(m if isinstance(m, MethodSpec) else
             MethodSpec(m.name, tuple((k, jsonable(v)) for k, v in m.options().items()))).record()
            for m in methods]


def check_algorithm(methods: Iterable[Any], algo: str) -> None:
    """ValueError naming the first method (an object, class or spec with a ``name``) that does
    not declare ``algo`` in its ``algorithms``, and the algorithms it does support."""
    for method in methods:
        cls = method if isinstance(method, type) else (
            type(method) if isinstance(method, SmoothingMethod) else method_class(method.name))
        if algo not in cls.algorithms:
            supported = ", ".join(sorted(cls.algorithms)) or "none"
            raise ValueError(f"--method {cls.name} is not supported by --algo {algo} (method "
                             f"{cls.name!r} supports: {supported})")


def trained_network(actor: str, methods: Iterable[Any], *, strict: bool = True) -> str:
    """The actor network a run trains: ``actor``, or the ``network`` of the method that builds
    its own (LipsNet++, the actor methods).

    ``methods`` are method objects or classes, :class:`~agents.methods.registry.MethodSpec`
    records or config.json's ``{"name": ..., "options": ...}``. ValueError when two choices of
    the network meet: a method that builds its own beside an ``actor`` other than the default
    ``"mlp"``, or two such methods (the last one would silently replace the others). With
    ``strict=False`` (reading a run recorded before the check existed) the network is the one
    that was built: the last such method's.

        >>> from agents.methods import MethodSpec
        >>> trained_network("mlp", [MethodSpec.parse("lipsnet++:history=5")])
        'lipsnet++'
        >>> trained_network("lipsnet-l", [MethodSpec.parse("caps")])
        'lipsnet-l'
    """
    builders = []
    for m in methods:
        if isinstance(m, type):
            cls = m
        else:
            cls = method_class(m["name"] if isinstance(m, Mapping) else m.name)
        if cls.network is not None:
            builders.append(cls)
    if not strict:
        return str(builders[-1].network) if builders else actor
    if len(builders) > 1:
        names = " and ".join(f"--method {c.name}" for c in builders)
        built = ", ".join(str(c.network) for c in builders)
        raise ValueError(f"{names} each build the actor network ({built}); give one of them")
    if not builders:
        return actor
    cls = builders[0]
    if actor != DEFAULT_ACTOR:
        raise ValueError(f"--actor {actor} and --method {cls.name} both choose the actor "
                         f"network (--method {cls.name} trains {cls.network}); give --method "
                         f"{cls.name} with the default --actor {DEFAULT_ACTOR}, or --actor "
                         f"{actor} without it")
    return str(cls.network)
