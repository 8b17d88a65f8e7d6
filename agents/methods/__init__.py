"""Smoothing methods selectable by name: ``python -m agents.train --method caps``.

A method spec is ``NAME`` or ``NAME:key=value,key=value`` (values parsed as Python literals),
e.g. ``caps:lambda_s=1.0,sigma=0.05``, or the record ``{"name": ..., "options": {...}}`` that
config.json stores; :class:`MethodSpec` reads either (:mod:`agents.methods.registry`). See
:mod:`agents.methods.base` for the hooks a method implements.

    >>> from agents.methods import MethodSpec, method_names
    >>> "caps" in method_names()
    True
    >>> MethodSpec.parse("l2c2").build().name
    'l2c2'
"""

from __future__ import annotations

from agents.methods import (  # noqa: F401  (the built-in methods register themselves)
    action_filter,
    action_penalty,
    actors,
    caps,
    grad_caps,
    jerk,
    jerk_penalty,
    l2c2,
    lcp,
    lipsnet_pp,
)
from agents.methods.base import SmoothingMethod, UpdateContext
from agents.methods.registry import (
    MethodSpec,
    build_methods,
    check_algorithm,
    make_method,
    make_methods,
    method_class,
    method_names,
    method_records,
    parse_method_spec,
    parse_methods,
    register_method,
    trained_network,
)

__all__ = [
    "MethodSpec",
    "SmoothingMethod",
    "UpdateContext",
    "build_methods",
    "check_algorithm",
    "make_method",
    "make_methods",
    "method_class",
    "method_names",
    "method_records",
    "parse_method_spec",
    "parse_methods",
    "register_method",
    "trained_network",
]
