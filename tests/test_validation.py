"""smoothgym.validation: a wrong type raises ArgumentTypeError (a TypeError and a ValueError),
a bad value ValueError, each naming the argument; interval ends are respected."""

from __future__ import annotations

import numpy as np
import pytest

from smoothgym import validation


@pytest.mark.parametrize(
    "check",
    [
        lambda v: validation.nonnegative_real(v, "arg"),
        lambda v: validation.positive_real(v, "arg"),
        lambda v: validation.real_in_open_interval(v, "arg", 0.0, 1.0),
        lambda v: validation.real_in_half_open_interval(v, "arg", 0.0, 1.0),
    ],
)
@pytest.mark.parametrize("bad_type", ["0.5", True, None, [0.5], 0.5j])
def test_wrong_type_is_a_type_error_and_a_value_error(check, bad_type) -> None:
    with pytest.raises(validation.ArgumentTypeError, match="arg"):
        check(bad_type)
    assert issubclass(validation.ArgumentTypeError, TypeError)
    assert issubclass(validation.ArgumentTypeError, ValueError)


def test_half_open_interval_ends() -> None:
    check = validation.real_in_half_open_interval
    assert check(1, "beta", 0.0, 1.0) == 1.0 and type(check(1, "beta", 0.0, 1.0)) is float
    assert check(np.float32(0.25), "beta", 0.0, 1.0) == 0.25
    for bad in (0.0, -0.1, 1.0 + 1e-12, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"beta must be a number in \(0, 1\]"):
            check(bad, "beta", 0.0, 1.0)


def test_nonnegative_real_values() -> None:
    assert validation.nonnegative_real(0, "alpha") == 0.0
    for bad in (-1e-9, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="alpha must be a finite number >= 0"):
            validation.nonnegative_real(bad, "alpha")


# ------------------------------------------------------ the generic checks agents will call
def test_finite_real_and_closed_interval() -> None:
    assert validation.finite_real(-2, "x") == -2.0 and type(validation.finite_real(1, "x")) is float
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError, match="x must be a finite number"):
            validation.finite_real(bad, "x")
    check = validation.real_in_closed_interval
    assert check(0, "gamma", 0.0, 1.0) == 0.0 and check(1, "gamma", 0.0, 1.0) == 1.0
    for bad in (-1e-12, 1.0 + 1e-12, float("nan")):
        with pytest.raises(ValueError, match=r"gamma must be a number in \[0, 1\]"):
            check(bad, "gamma", 0.0, 1.0)
    for bad_type in ("0.5", True, None):
        with pytest.raises(validation.ArgumentTypeError, match="gamma"):
            check(bad_type, "gamma", 0.0, 1.0)


def test_boolean() -> None:
    assert validation.boolean(True, "flag") is True and validation.boolean(np.False_, "f") is False
    for bad in (0, 1, "True", None, 1.0):
        with pytest.raises(validation.ArgumentTypeError, match="flag must be True or False"):
            validation.boolean(bad, "flag")


def test_one_of_and_sizes() -> None:
    assert validation.one_of("cpu", "device", ("auto", "cpu")) == "cpu"
    with pytest.raises(ValueError, match=r"device must be one of \('auto', 'cpu'\), got 'gpu'"):
        validation.one_of("gpu", "device", ["auto", "cpu"])
    assert validation.sizes([64, np.int32(32)], "hidden") == (64, 32)
    assert type(validation.sizes([np.int64(8)], "hidden")[0]) is int
    assert validation.sizes((), "hidden") == ()
    for bad in ("64", 64, None):
        with pytest.raises(validation.ArgumentTypeError, match="hidden must be a sequence"):
            validation.sizes(bad, "hidden")
    for bad in ((64, 0), (64, 2.5), (True,)):
        with pytest.raises(ValueError, match="hidden must contain positive ints"):
            validation.sizes(bad, "hidden")


# --------------------------------------------------- lipsnet's copy: same signatures, messages
_SHARED = ("positive_int", "nonnegative_int", "positive_real", "nonnegative_real", "sizes",
           "one_of", "ArgumentTypeError")
_VALUES = [0, 1, 7, -3, np.int64(5), np.uint8(0), True, False, np.True_, 0.0, 2.5, -1e-9,
           np.float32(0.5), float("nan"), float("inf"), "3", None, [1.0], (8, 8), [], (8, 0)]


def _outcome(fn, *args):
    try:
        return ("ok", fn(*args))
    except Exception as exc:  # noqa: BLE001 - the exception is the outcome compared
        kinds = tuple(k.__name__ for k in (TypeError, ValueError) if isinstance(exc, k))
        return (kinds, str(exc))


def test_lipsnet_validation_has_the_same_signatures_as_smoothgyms() -> None:
    import inspect

    from lipsnet import validation as lipsnet_validation

    assert set(lipsnet_validation.__all__) == set(_SHARED)
    for name in _SHARED[:-1]:
        ours, theirs = getattr(validation, name), getattr(lipsnet_validation, name)
        assert list(inspect.signature(ours).parameters) == list(
            inspect.signature(theirs).parameters
        ), name


@pytest.mark.parametrize("value", _VALUES, ids=repr)
def test_lipsnet_validation_behaves_as_smoothgyms(value) -> None:
    from lipsnet import validation as lipsnet_validation

    calls = [(name, (value, "arg")) for name in _SHARED[:4]]
    calls += [("sizes", (value, "arg")), ("one_of", (value, "arg", (0, 1, "3")))]
    for name, args in calls:
        ours = _outcome(getattr(validation, name), *args)
        theirs = _outcome(getattr(lipsnet_validation, name), *args)
        if ours[0] == "ok" and theirs[0] == "ok":
            assert ours[1] == theirs[1] and type(ours[1]) is type(theirs[1]), (name, value)
        else:
            assert ours == theirs, (name, value)
