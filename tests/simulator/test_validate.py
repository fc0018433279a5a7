"""The one validation layer (simulator/validate.py): each check's accept/refuse boundary and its message form."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from simulator import validate
from simulator.errors import UsageError

FORM = re.compile(r"^(?P<name>\S+) = (?P<value>.+): must be (?P<allowed>.+)$")


def _message(call) -> str:
    with pytest.raises(UsageError) as info:
        call()
    text = str(info.value)
    assert FORM.match(text), text
    assert isinstance(info.value, ValueError)  # callers that catch ValueError keep working
    return text


@pytest.mark.parametrize("value, low_open, ok", [(0.0, False, True), (0.0, True, False), (1e-300, True, True)])
def test_number_lower_bound_open_or_closed(value, low_open, ok):
    call = lambda: validate.number("x", value, 0.0, 1.0, low_open=low_open)  # noqa: E731
    if ok:
        assert call() == value and isinstance(call(), float)
    else:
        assert _message(call) == f"x = {value!r}: must be a finite real number in (0, 1]"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, True, "1.0", None, 1.5])
def test_number_refuses_non_finite_non_real_and_out_of_range(bad):
    text = _message(lambda: validate.number("Cfg.gain", bad, 0.0, 1.0))
    assert text.startswith(f"Cfg.gain = {bad!r}: must be a finite real number in [0, 1]")


def test_number_accepts_numpy_scalars_and_converts():
    assert validate.number("x", np.float32(0.5), 0.0, 1.0) == 0.5
    assert type(validate.number("x", np.int64(1), 0.0, 1.0)) is float


@pytest.mark.parametrize("bad", [2.0, True, np.bool_(True), "3", 11, 2])
def test_integer_bounds_and_types(bad):
    text = _message(lambda: validate.integer("n", bad, 3, 10))
    assert text.endswith("must be an integer in [3, 10]")
    assert validate.integer("n", np.int32(3), 3, 10) == 3 and validate.integer("n", 10, 3, 10) == 10


def test_integer_one_sided_message():
    assert _message(lambda: validate.integer("epochs", 0, 1)) == "epochs = 0: must be an integer >= 1"
    assert validate.integer("seed", 2**40, 0) == 2**40


def test_flag_takes_bools_only():
    assert validate.flag("stop", np.bool_(False)) is False
    assert _message(lambda: validate.flag("stop", 1)) == "stop = 1: must be true or false"


def test_choice_and_bool_confusion():
    assert validate.choice("split", "val", ("train", "val", "test")) == "val"
    assert _message(lambda: validate.choice("split", "Val", ("train", "val", "test"))) == \
        "split = 'Val': must be one of ('train', 'val', 'test')"
    _message(lambda: validate.choice("k", True, (0, 1)))  # True == 1, but a bool is not an option here
    _message(lambda: validate.choice("k", [1], (0, 1)))  # unhashable values are refused, not a TypeError


def test_instance_optional():
    assert validate.instance("m", None, dict, optional=True) is None
    assert _message(lambda: validate.instance("m", 3, dict)) == "m = 3: must be a dict"
    assert _message(lambda: validate.instance("m", 3, (dict, list), optional=True)) == \
        "m = 3: must be None or a dict or list"


@pytest.mark.parametrize("bad", [(2.0, 1.0), (0.0, 1.0), (1.0,), "ab", (1.0, math.nan), (0.5, 50.0)])
def test_number_range(bad):
    text = _message(lambda: validate.number_range("snr_db", bad, 0.0, 45.0, low_open=True))
    assert text.endswith("must be two numbers lo <= hi in (0, 45]")
    assert validate.number_range("snr_db", [5, 30], 0.0, 45.0) == (5.0, 30.0)


def test_array_names_the_first_bad_element():
    frame = np.zeros((4, 5))
    frame[2, 3] = np.nan
    frame[3, 0] = -1.0
    with pytest.raises(UsageError, match=r"frame = array of shape \(4, 5\): must be finite and in \[0, inf\); "
                                         r"2 of 20 elements are not, first at index \(2, 3\)"):
        validate.array("frame", frame, 0.0)
    out = validate.array("frame", np.ones((2, 2), np.float32), 0.0)
    assert out.dtype == np.float64


def test_generator_is_a_type_error():
    with pytest.raises(TypeError, match=r"^rng = RandomState object: must be a numpy.random.Generator$"):
        validate.generator("rng", np.random.RandomState(0))
    rng = np.random.default_rng(0)
    assert validate.generator("rng", rng) is rng


def test_float_dtype():
    assert validate.float_dtype("dtype", "float32") == np.float32
    assert _message(lambda: validate.float_dtype("dtype", np.float16)).endswith("must be float32 or float64")
    assert _message(lambda: validate.float_dtype("dtype", "nonsense")).endswith("must be float32 or float64")


def test_fail_returns_the_error_to_raise():
    err = validate.fail("translation_px", "in [0, window/2 = 16)", 17)
    assert isinstance(err, UsageError) and str(err) == "translation_px = 17: must be in [0, window/2 = 16)"
