"""The command-line flags of an :class:`~agents.runs.evaluate.EvalProtocol`, shared by
``python -m agents.evaluate`` and ``python -m agents.zoo add``.

Every flag defaults to None (not given), so that :func:`protocol_from_args` can lay the given
ones over a base protocol: :class:`EvalProtocol`'s defaults for a run, a zoo entry's own
protocol for ``zoo:NAME``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from agents.runs.config import DEFAULT_EVAL_SEED
from agents.runs.evaluate import TRAIN_NOISE, EvalProtocol
from agents.runs.options import parse_env_kwargs, parse_noise_word

__all__ = ["add_protocol_flags", "parse_eval_noise", "protocol_from_args"]

#: flag destination -> EvalProtocol field
_FIELDS = {"episodes": "episodes", "obs_noise": "obs_noise", "seed": "seed",
           "env_kwargs": "env_kwargs", "score_all_steps": "score_all_steps",
           "imports": "imports", "extra_env_kwargs": "extra_env_kwargs"}


def parse_eval_noise(text: str) -> float | str:
    """One evaluation noise level: a number >= 0, 'paper' (the env's) or 'train' (the run's)."""
    if text == TRAIN_NOISE:
        return text
    try:
        return parse_noise_word(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"invalid noise level {text!r}: expected a number >= 0, 'paper' (the env's paper "
            f"noise) or 'train' (the run's training noise)") from None


def named_env_kwargs(text: str) -> tuple[str, dict]:
    """One ``--extra-env-kwargs NAME=JSON`` word."""
    name, sep, raw = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=JSON, got {text!r}")
    return name, parse_env_kwargs(raw)


def add_protocol_flags(p: argparse.ArgumentParser, zoo_note: bool = False) -> None:
    """Add ``--episodes --obs-noise --seed --env-kwargs --extra-env-kwargs --score-all-steps
    --import``.
    ``zoo_note``: say in the help that a zoo entry's own protocol is the default."""
    own = "; zoo:NAME: the entry's own" if zoo_note else ""
    p.add_argument("--episodes", type=int, default=None,
                   help=f"episodes per noise level (10{own})")
    p.add_argument("--obs-noise", type=parse_eval_noise, nargs="+", default=None, metavar="S",
                   help=f"observation noise levels U(-S, S): numbers, 'paper' (the env's paper "
                        f"noise level) or 'train' (the run's training noise; the default{own})")
    p.add_argument("--seed", type=int, default=None,
                   help=f"episode i starts from reset(seed=SEED + i), SEED >= 0 "
                        f"({DEFAULT_EVAL_SEED}{own})")
    p.add_argument("--env-kwargs", type=parse_env_kwargs, default=None, metavar="JSON",
                   help="keyword arguments of the evaluation env's gym.make, a JSON object "
                        "(default: the run's --eval-env-kwargs, else its --env-kwargs; '{}' = "
                        "the env's own), e.g. '{\"init_low\": -0.5, \"init_high\": 0.5}' "
                        "(the double integrator's starts U[-0.5, 0.5]^2) or "
                        "'{\"init_errors\": [0, 0, 0, 0]}' (the vehicles start on the reference)")
    p.add_argument("--extra-env-kwargs", type=named_env_kwargs, action="append", default=None,
                   metavar="NAME=JSON",
                   help="score every level again with these gym.make arguments, rows labelled "
                        "'LEVEL @NAME' (may be repeated), e.g. train_space='{\"init_low\": -1, "
                        "\"init_high\": 1}' beside --env-kwargs' U[-0.5, 0.5]^2")
    p.add_argument("--score-all-steps", action="store_true", default=None,
                   help="score the fluctuation over every step, not the setup's window (the "
                        "paper scored the first 500 steps of cartpole and reacher)")
    p.add_argument("--import", dest="imports", action="append", default=None, metavar="MODULE",
                   help="import MODULE first (one that registers the run's custom actor or "
                        "method); may be repeated")


def protocol_from_args(args: argparse.Namespace, base: EvalProtocol | None = None
                       ) -> EvalProtocol:
    """``base`` (default: :class:`EvalProtocol`'s defaults) with the flags that were given;
    ValueError naming a flag for a bad value."""
    given = {field: getattr(args, dest) for dest, field in _FIELDS.items()
             if getattr(args, dest, None) is not None}
    if "obs_noise" in given:
        given["obs_noise"] = tuple(given["obs_noise"])
    if "imports" in given:
        given["imports"] = tuple(given["imports"])
    if "extra_env_kwargs" in given:
        given["extra_env_kwargs"] = dict(given["extra_env_kwargs"])
    return replace(EvalProtocol() if base is None else base, **given)

