"""The boundary validators: every edge of every range, and the message that names the field."""

import math

import numpy as np
import pytest

from omnilpv import ConfigError
from omnilpv.validate import count, is_number, number, state_vector


@pytest.mark.parametrize(
    "value,expected",
    [
        (1, True),
        (1.5, True),
        (np.int64(3), True),
        (np.float32(0.5), True),
        (-0.0, True),
        (math.inf, True),
        (True, False),
        (np.bool_(False), False),
        ("1", False),
        (None, False),
        ([1.0], False),
        (1j, False),
    ],
)
def test_is_number(value, expected):
    assert is_number(value) is expected


def test_number_edges_of_its_range():
    assert number("a", 0.0, minimum=0.0) == 0.0  # minimum included by default
    with pytest.raises(ConfigError, match=r"^a must be a finite number > 0, got 0.0$"):
        number("a", 0.0, minimum=0.0, exclusive=True)
    assert number("a", 1e-300, minimum=0.0, exclusive=True) == 1e-300
    with pytest.raises(ConfigError, match=r">= 0, got -1e-300"):
        number("a", -1e-300, minimum=0.0)
    assert number("a", 5.0, maximum=5.0) == 5.0  # maximum included
    with pytest.raises(ConfigError, match=r"^a must be a finite number <= 5, got 5.000001$"):
        number("a", 5.000001, maximum=5.0)
    assert number("a", 2, minimum=1, maximum=3) == 2.0 and isinstance(number("a", 2), float)
    with pytest.raises(ConfigError, match=r"^b must be a finite number in \[1, 3\] m, got 4$"):
        number("b", 4, minimum=1, maximum=3, unit="m")
    with pytest.raises(ConfigError, match=r"in \[1, 3\]"):
        number("b", 0.5, minimum=1, maximum=3)
    with pytest.raises(ConfigError, match=r"^c must be a finite number in \(0, 1\], got 0$"):
        number("c", 0, minimum=0, maximum=1, exclusive=True)
    assert number("c", 1, minimum=0, maximum=1, exclusive=True) == 1.0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, True, "1.0", None, [1.0]])
def test_number_refuses_what_is_not_a_finite_number(bad):
    with pytest.raises(ConfigError, match=r"^rate must be a finite number, got "):
        number("rate", bad)


def test_number_of_an_integer_kind():
    assert number("n", 3.0, integer=True) == 3.0
    with pytest.raises(ConfigError, match=r"^n must be a finite integer >= 1, got 2.5$"):
        number("n", 2.5, minimum=1, integer=True)


def test_count_edges_and_exact_integers():
    assert count("n", 0) == 0 and count("n", 1000.0) == 1000 and isinstance(count("n", 1000.0), int)
    assert count("n", np.int64(7), minimum=7, maximum=7) == 7
    assert count("seed", 2**64 - 1) == 2**64 - 1  # every digit kept
    for bad, match in (
        (-1, r"^n must be an integer >= 0, got -1$"),
        (2.5, ">= 0"),
        (True, ">= 0"),
        (math.inf, ">= 0"),
        ("3", ">= 0"),
    ):
        with pytest.raises(ConfigError, match=match):
            count("n", bad)
    with pytest.raises(ConfigError, match=r"^n must be an integer in \[1, 10\] runs, got 11$"):
        count("n", 11, minimum=1, maximum=10, unit="runs")
    with pytest.raises(ConfigError, match=r"in \[1, 10\]"):
        count("n", 0, minimum=1, maximum=10)
    assert count("n", 10, minimum=1, maximum=10) == 10


def test_state_vector():
    q = state_vector("initial_state", [0, 1.5, np.float64(2), 3, 4, 5])
    assert q.dtype == float and q.tolist() == [0, 1.5, 2, 3, 4, 5]
    assert state_vector("s", np.arange(6.0)).tolist() == list(range(6))
    assert state_vector("s", [0, 1, 2, 3, 4, 5]).dtype == float  # integers in, floats out
    assert state_vector("s", (1, 2, 3, 4, 5, 6)).shape == (6,)
    for bad in (
        [0] * 5,
        [0] * 7,
        [0, 0, 0, 0, 0, math.nan],
        [0, 0, 0, 0, 0, "1"],
        [0, 0, 0, 0, 0, True],
        [0, 0, 0, 0, 0, "x"],
        [0, 0, 0, 0, 0, None],  # not even convertible: still a ConfigError
        "abcdef",
        None,
        6,
        {0: 1},
    ):
        with pytest.raises(
            ConfigError,
            match=r"^initial_state must be 6 finite numbers \(x, vx, y, vy, theta, "
            r"omega\), got ",
        ):
            state_vector("initial_state", bad)
