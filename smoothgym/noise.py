"""Observation-noise levels: what ``ObservationNoise(env, sigma)`` and ``obs_noise=`` take.

:class:`NoiseSpec` is the one place a noise level is parsed, checked, labelled and resolved;
the wrappers (:class:`smoothgym.wrappers.ObservationNoise`, single and vector), the registered
entry points (``gym.make(..., obs_noise=...)``) and command lines all go through it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Union

import numpy as np

from smoothgym import validation
from smoothgym.attributes import PAPER_OBS_NOISE, env_attr

__all__ = ["PAPER", "NoiseLike", "NoiseSpec"]

#: The word for the env's own (the paper's) noise level, ``env_attr(env, "paper_obs_noise")``.
PAPER = "paper"

#: What :class:`NoiseSpec` takes: None (no noise), a number, one number per observation
#: dimension, ``"paper"``, or a NoiseSpec.
NoiseLike = Union["NoiseSpec", None, str, float, Sequence[float], np.ndarray]


class NoiseSpec:
    """An observation-noise level: none, one sigma, one sigma per dimension, or the paper's.

    sigma is the half-width of the U(-sigma, sigma) noise the paper adds to observations (the
    standard deviation with Gaussian noise). A NoiseSpec is immutable and hashable, and is
    checked once, when it is made:

    - ``NoiseSpec(value)`` takes what ``ObservationNoise(env, sigma)`` and
      ``gym.make(..., obs_noise=...)`` take: None (zero noise), a real number, one real number
      per observation dimension (a sequence or an array, of the observation's shape or flat),
      ``"paper"`` (the env's level, resolved by :meth:`resolve`), or a NoiseSpec;
    - :meth:`parse` reads the same from a command-line word: ``"0.1"``, ``"paper"`` or a
      bracketed list ``"[0.1, 0.2]"`` (what :attr:`label` writes);
    - a value that is not finite and >= 0, or is of the wrong type, raises a ValueError naming
      the argument (``name``, ``"obs_noise"`` by default); bools are not numbers here.

    :attr:`label` is the key of the noise level in tables and JSON files (``"0"``, ``"0.1"``,
    ``"paper"``, ``"[0.1, 0.2]"``: numbers in ``%g`` format), :attr:`value` the level as plain
    JSON (``NoiseSpec(spec.value) == spec``), :attr:`is_zero` whether it adds no noise (never
    for ``"paper"`` before it is resolved), and :meth:`per_dimension` the sigma of every
    observation dimension.

    Examples:
        >>> import gymnasium as gym
        >>> import smoothgym
        >>> from smoothgym.noise import NoiseSpec
        >>> [NoiseSpec(v).label for v in (None, 0.1, "paper", [0.1, 0.2])]
        ['0', '0.1', 'paper', '[0.1, 0.2]']
        >>> NoiseSpec.parse("0.1") == NoiseSpec(0.1), NoiseSpec.parse("[0.1, 0.2]").value
        (True, [0.1, 0.2])
        >>> NoiseSpec(None).is_zero, NoiseSpec(0.1).is_zero, NoiseSpec("paper").is_zero
        (True, False, False)
        >>> paper = NoiseSpec("paper").resolve(gym.make("SmoothGym/DoubleIntegrator-v0"))
        >>> paper, paper.per_dimension((2,)).tolist()
        (NoiseSpec(0.2), [0.2, 0.2])
        >>> NoiseSpec(-0.1)
        Traceback (most recent call last):
        ...
        ValueError: obs_noise must be >= 0, got -0.1

    On a command line, ``type=NoiseSpec.parse`` reads an ``--obs-noise`` word (argparse reports
    the ValueError as an invalid value; wrap it in ``argparse.ArgumentTypeError`` to show the
    message).
    """

    __slots__ = ("_sigma",)

    _sigma: np.ndarray | None  # None for "paper", else read-only float64 (0-d: one number)

    def __init__(self, value: NoiseLike = None, name: str = "obs_noise") -> None:
        if isinstance(value, NoiseSpec):
            sigma = value._sigma
        elif value is None:
            sigma = _read_only(np.zeros(()))
        elif isinstance(value, str):
            if value != PAPER:
                raise ValueError(
                    f"{name} must be a number, a sequence or {PAPER!r}, got {value!r}"
                )
            sigma = None
        else:
            sigma = _checked(value, name)
        object.__setattr__(self, "_sigma", sigma)

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError(f"NoiseSpec is immutable: cannot set {key!r}")

    @classmethod
    def parse(cls, text: str, name: str = "obs_noise") -> NoiseSpec:
        """A noise level from a command-line word: a number, ``"paper"`` or ``"[s1, s2, ...]"``.

        The inverse of :attr:`label` (up to its ``%g`` rounding). ValueError naming ``name``
        for anything else.
        """
        if not isinstance(text, str):
            raise validation.ArgumentTypeError(f"{name} must be a string, got {text!r}")
        word = text.strip()
        if word == PAPER:
            return cls(PAPER, name)
        what = f"{name} must be a number >= 0, a bracketed list of them or {PAPER!r}, got {text!r}"
        try:
            if word.startswith("[") and word.endswith("]"):
                values: float | list[float] = [float(v) for v in word[1:-1].split(",")]
            else:
                values = float(word)
        except ValueError:
            raise ValueError(what) from None
        return cls(values, name)

    # ------------------------------------------------------------------------------ reading

    @property
    def is_paper(self) -> bool:
        """Whether this is ``"paper"``: the env's level, known once :meth:`resolve` d."""
        return self._sigma is None

    @property
    def is_zero(self) -> bool:
        """Whether no noise is added (every sigma 0); False for an unresolved ``"paper"``."""
        return self._sigma is not None and not self._sigma.any()

    @property
    def value(self) -> str | float | list[Any]:
        """The level as plain JSON: ``"paper"``, a float, or a (nested) list of floats."""
        if self._sigma is None:
            return PAPER
        return self._sigma.tolist()

    @property
    def label(self) -> str:
        """The table / JSON key: ``"0"``, ``"0.1"``, ``"paper"``, ``"[0.1, 0.2]"`` (``%g``)."""
        if self._sigma is None:
            return PAPER
        if self._sigma.ndim == 0:
            return f"{float(self._sigma):g}"
        return "[" + ", ".join(f"{v:g}" for v in self._sigma.ravel().tolist()) + "]"

    def resolve(self, env: Any, name: str = "obs_noise") -> NoiseSpec:
        """This level with ``"paper"`` replaced by ``env``'s ``paper_obs_noise``.

        The attribute is found through the env's wrappers and vector envs
        (:func:`smoothgym.attributes.env_attr`); a ValueError if it has none. Any other level
        is returned as it is.
        """
        if self._sigma is not None:
            return self
        paper = env_attr(env, PAPER_OBS_NOISE)
        if paper is None:
            base = getattr(env, "unwrapped", env)
            raise ValueError(
                f"{name}={PAPER!r} needs the env to define `{PAPER_OBS_NOISE}`; "
                f"{type(base).__name__} does not: pass a number or a sequence"
            )
        return NoiseSpec(paper, PAPER_OBS_NOISE)

    def per_dimension(self, shape: tuple[int, ...], name: str = "obs_noise") -> np.ndarray:
        """The sigma of every dimension of an observation of ``shape``: a read-only float64
        array of that shape (a number is broadcast; per-dimension values must match its size).

        ``"paper"`` must be resolved first (:meth:`resolve`).
        """
        if self._sigma is None:
            raise ValueError(
                f"{name}={PAPER!r} has no value of its own: resolve it against the env first "
                "(NoiseSpec.resolve(env))"
            )
        arr = self._sigma
        shape = tuple(shape)
        size = int(np.prod(shape))
        if arr.ndim == 0:
            full = np.full(shape, float(arr))
        elif arr.size == size and (arr.ndim == 1 or arr.shape == shape):
            full = arr.reshape(shape).copy()
        else:
            raise ValueError(
                f"{name} has {arr.size} values (shape {arr.shape}) but the observation has "
                f"{size} dimensions (shape {shape}): pass a scalar or one value per dimension"
            )
        return _read_only(full)

    # -------------------------------------------------------------------------- value type

    def _key(self) -> tuple[Any, ...]:
        if self._sigma is None:
            return (PAPER,)
        return (self._sigma.shape, tuple(self._sigma.ravel().tolist()))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, NoiseSpec):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return f"NoiseSpec({self.value!r})"

    def __reduce__(self) -> tuple[Any, ...]:
        return (NoiseSpec, (self.value,))


def _read_only(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def _checked(value: Any, name: str) -> np.ndarray:
    """``value`` as a read-only float64 array of finite values >= 0, or an error naming it."""
    if isinstance(value, (bool, np.bool_)):
        raise validation.ArgumentTypeError(
            f"{name} must be a number or a sequence of numbers, got {value!r}"
        )
    what = f"{name} must be a number or a sequence of numbers, got {value!r}"
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as e:  # ragged nesting
        raise validation.ArgumentTypeError(what) from e
    if raw.dtype.kind == "c":
        raise ValueError(f"{name} must be real, got {value!r}")
    if raw.dtype.kind not in "iuf":
        raise validation.ArgumentTypeError(what)
    arr = raw.astype(np.float64)
    if arr.ndim and not arr.size:
        raise ValueError(f"{name} must have one value per observation dimension, got {value!r}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {value!r}")
    if (arr < 0).any():
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return _read_only(arr + 0.0)  # a copy, with -0.0 as 0.0
