"""One colour per actor and smoothing method in every figure (reports, learning curves, the
paper's figures), so that figures read side by side agree: MLP is always the same blue,
LipsNet-L always the same red, CAPS always the same brown.

A figure's lines are labelled by rows such as ``"mlp"``, ``"lipsnet-g (best)"``, ``"td3 caps"``,
``"lipsnet-l+caps"`` or ``"LipsNet-L"``; :func:`color_of` finds the registered actor and method
names inside such a label (whole names, case-insensitive, the longest first, so
``"lipsnet-l-env"`` is not ``"lipsnet-l"`` and ``"grad-caps"`` not ``"caps"``) and returns that
name's fixed colour:

- a smoothing method names the row's colour before the actor it is applied to (``"td3 caps"``
  and ``"lipsnet-l+caps"`` are CAPS's), a row of several methods gets a colour of its own;
- ``"none"`` (no smoothing method: the plain MLP) is the MLP's colour;
- the reference controllers (``"LQR"``, ``"MPC"``) are black, drawn dashed;
- any other label gets one of :data:`FALLBACK_COLORS`, chosen by a hash of the label: the
  same colour in every figure and never one of the fixed colours (two unknown labels may
  share one).

Rows that share a colour in one figure (a row and its ``(best)`` row, one method under TD3 and
SAC, one actor in two settings) are told apart by line style and marker (:func:`styles`): the
bare name solid, the others dashed, dotted, dash-dotted in sorted order, so that the styles do
not depend on the order of the rows either.

    >>> color_of("lipsnet-l (best)") == color_of("LipsNet-L") == COLORS["lipsnet-l"]
    True
    >>> color_of("td3 caps") == color_of("lipsnet-l+caps") == COLORS["caps"]
    True
    >>> [s.linestyle for s in styles(["mlp (best)", "mlp"]).values()]
    ['--', '-']
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable
from dataclasses import dataclass

__all__ = ["ACTOR_COLORS", "ALIASES", "COLORS", "FALLBACK_COLORS", "LINESTYLES", "MARKERS",
           "METHOD_COLORS", "REFERENCES", "REFERENCE_COLOR", "Style", "color_key", "color_of",
           "names_in", "shades", "styles"]

#: The registered actors (``agents.networks.actors``, ``agents.algorithms.model_based``); the
#: ``-env`` variants are a darker shade of their LipsNet's colour.
ACTOR_COLORS: dict[str, str] = {
    "mlp": "#1f77b4",  # blue
    "mlp-sn": "#ff7f0e",  # orange
    "lipsnet-g": "#2ca02c",  # green
    "lipsnet-l": "#d62728",  # red
    "lipsnet-g-env": "#117733",  # dark green
    "lipsnet-l-env": "#882255",  # wine
}
#: The registered smoothing methods (``agents.methods``) that are not actors.
METHOD_COLORS: dict[str, str] = {
    "lipsnet++": "#9467bd",  # purple
    "caps": "#8c564b",  # brown
    "grad-caps": "#e377c2",  # pink
    "l2c2": "#bcbd22",  # olive
    "lcp": "#17becf",  # cyan
    "action-penalty": "#332288",  # indigo
    "action-filter": "#44aa99",  # teal
    "jerk": "#aa4499",  # magenta
    "jerk-penalty": "#7f7f7f",  # grey
}
COLORS: dict[str, str] = {**ACTOR_COLORS, **METHOD_COLORS}
#: Reference controllers: black, dashed.
REFERENCES = ("lqr", "mpc")
REFERENCE_COLOR = "#000000"
#: Other words that name a fixed colour: a row without a smoothing method is the plain MLP.
ALIASES = {"none": "mlp"}
#: Colours of labels without a known name, none of them a fixed colour.
FALLBACK_COLORS = ("#cc6677", "#999933", "#88ccee", "#ddcc77", "#661100")

LINESTYLES = ("-", "--", ":", "-.")
MARKERS = ("o", "s", "^", "D", "v", "P")
_NAMES = sorted([*COLORS, *REFERENCES, *ALIASES], key=len, reverse=True)  # longest first


def _bounded(text: str, start: int, end: int) -> bool:
    """Whether ``text[start:end]`` is a whole name: no letter or digit on either side."""
    return (start == 0 or not text[start - 1].isalnum()) and \
        (end == len(text) or not text[end].isalnum())


def names_in(label: str) -> list[str]:
    """The known names (actors, methods, references, aliases) in ``label``, left to right."""
    text, found, i = label.lower(), [], 0
    while i < len(text):
        name = next((n for n in _NAMES if text.startswith(n, i)
                     and _bounded(text, i, i + len(n))), None)
        if name is None:
            i += 1
        else:
            found.append(name)
            i += len(name)
    return found


def color_key(label: str) -> str | None:
    """What colours ``label``: its method(s) (``"caps"``, ``"caps+l2c2"``), else its actor,
    else a reference (``"lqr"``, ``"mpc"``), else an alias's name; None if it names none."""
    found = list(dict.fromkeys(names_in(label)))
    for group in (METHOD_COLORS, ACTOR_COLORS, REFERENCES):
        hits = [n for n in found if n in group]
        if hits:
            return "+".join(hits)
    aliased = [ALIASES[n] for n in found if n in ALIASES]
    return aliased[0] if aliased else None


def color_of(label: str) -> str:
    """The colour (``#rrggbb``) of the row ``label`` in every figure (see the module doc)."""
    key = color_key(label)
    if key in COLORS:
        return COLORS[key]
    if key in REFERENCES:
        return REFERENCE_COLOR
    text = key or " ".join(label.lower().split())
    return FALLBACK_COLORS[zlib.crc32(text.encode()) % len(FALLBACK_COLORS)]


@dataclass(frozen=True)
class Style:
    """How one row is drawn: ``plot(..., color=s.color, linestyle=s.linestyle,
    marker=s.marker)``."""

    color: str
    linestyle: str
    marker: str


def styles(labels: Iterable[str]) -> dict[str, Style]:
    """The :class:`Style` of each of one figure's ``labels`` (in their order): its colour
    (:func:`color_of`), and where labels share a colour a line style and marker each, the bare
    name first (solid, ``o``), then the others in sorted order; references dashed first."""
    labels = list(dict.fromkeys(labels))
    groups: dict[str, list[str]] = {}
    for label in labels:
        groups.setdefault(color_of(label), []).append(label)
    out: dict[str, Style] = {}
    for color, group in groups.items():
        group.sort(key=lambda s: (s.strip().lower() != color_key(s), s.lower(), s))
        first = 1 if color == REFERENCE_COLOR else 0
        for k, label in enumerate(group):
            out[label] = Style(color, LINESTYLES[(first + k) % len(LINESTYLES)],
                               MARKERS[k % len(MARKERS)])
    return {label: out[label] for label in labels}


def shades(color: str, n: int) -> list[str]:
    """``n`` shades of ``color`` (``#rrggbb``) from darker to lighter, for the seeds of one
    actor in one figure (``[color]`` for one)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    rgb = [int(color[i:i + 2], 16) / 255 for i in (1, 3, 5)]
    out = []
    for k in range(n):
        t = 0.0 if n == 1 else -0.6 + 1.25 * k / (n - 1)  # < 0: toward black, > 0: white
        mixed = [c * (1 + t) if t < 0 else c + (1 - c) * t for c in rgb]
        out.append("#" + "".join(f"{round(255 * c):02x}" for c in mixed))
    return out
