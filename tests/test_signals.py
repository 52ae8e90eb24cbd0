"""Signals: the paper's profiles, every signal type, derivatives, and bad specs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from smric_cli.errors import ConfigError
from smric_cli.signals import parse_signal, table


def test_paper_profiles_match_equations_2_and_3() -> None:
    t = np.array([0.0, 3.999, 4.0, 7.5, 8.0, 9.3, 15.0])
    w1 = parse_signal("paper", "d.w1", "w1")(t)
    w2 = parse_signal("paper", "d.w2", "w2")(t)
    exp1 = [0, 0, 2, 2, 0.6 * math.sin(math.pi / 2 * 8) + 2, 0.6 * math.sin(math.pi / 2 * 9.3) + 2,
            0.6 * math.sin(math.pi / 2 * 15) + 2]
    exp2 = [0, 0, -3, -3, -0.8 * math.sin(math.pi * 8 + math.pi / 2) - 3,
            -0.8 * math.sin(math.pi * 9.3 + math.pi / 2) - 3, -0.8 * math.sin(math.pi * 15 + math.pi / 2) - 3]
    np.testing.assert_allclose(w1, exp1, atol=1e-15)
    np.testing.assert_allclose(w2, exp2, atol=1e-15)


@given(st.floats(0.1, 5), st.floats(0.1, 10), st.floats(-3, 3), st.floats(-2, 2))
def test_sine_derivatives_match_finite_differences(a: float, omega: float, phase: float, off: float) -> None:
    sig = parse_signal({"type": "sine", "amplitude": a, "omega": omega, "phase": phase, "offset": off}, "r")
    t = np.linspace(0.3, 5, 17)
    h = 1e-5
    np.testing.assert_allclose(sig(t, 1), (sig(t + h) - sig(t - h)) / (2 * h), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(sig(t, 2), (sig(t + h, 1) - sig(t - h, 1)) / (2 * h), rtol=1e-5, atol=1e-5)


def test_step_square_ramp_sum_and_frequency() -> None:
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.5])
    assert list(parse_signal({"type": "step", "time": 1.0, "value": 3.0}, "r")(t)) == [0, 0, 3, 3, 3]
    sq = parse_signal({"type": "square", "amplitude": 1.0, "period": 2.0}, "r")(t)
    assert list(sq) == [1, 1, -1, -1, 1]
    ramp = parse_signal({"type": "ramp", "slope": 2.0, "start": 1.0}, "r")
    assert list(ramp(t)) == [0, 0, 0, 1, 3] and list(ramp(t, 1)) == [0, 0, 2, 2, 2]
    total = parse_signal([1.0, {"type": "step", "time": 1.0, "value": 1.0}], "r")(t)
    assert list(total) == [1, 1, 2, 2, 2]
    hz = parse_signal({"type": "sine", "amplitude": 1.0, "frequency": 0.25}, "r")
    np.testing.assert_allclose(hz(np.array([1.0])), [1.0])  # 0.25 Hz: a quarter period at 1 s


def test_random_is_seeded_and_bounded() -> None:
    spec = {"type": "random", "bound": 0.5, "interval": 0.1, "seed": 7}
    t = np.linspace(0, 10, 1001)
    a, b = parse_signal(spec, "w")(t), parse_signal(spec, "w")(t)
    assert np.array_equal(a, b) and np.max(np.abs(a)) <= 0.5 and np.std(a) > 0.1
    assert not np.array_equal(a, parse_signal({**spec, "seed": 8}, "w")(t))


def test_table_groups_derivative_orders() -> None:
    sigs = [parse_signal({"type": "ramp", "slope": 1.0}, "a"), parse_signal(2.0, "b")]
    tab = table(sigs, np.array([1.0, 2.0]), orders=3)
    assert tab.shape == (2, 6)
    np.testing.assert_array_equal(tab[1], [2.0, 2.0, 1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("spec, fragment", [
    ("nope", "unknown signal preset"),
    ({"type": "warp"}, "unknown signal type"),
    ({"type": "step", "value": 1.0}, "needs time"),
    ({"type": "step", "time": 1.0, "value": 1.0, "colour": 2}, "unknown key"),
    ({"type": "square", "amplitude": 1.0, "period": -1.0}, "period must be > 0"),
    ({"type": "sine", "amplitude": float("nan")}, "finite"),
    (True, "expected a number"),
])
def test_bad_specs_name_the_problem(spec: object, fragment: str) -> None:
    with pytest.raises(ConfigError, match=fragment) as info:
        parse_signal(spec, "disturbance.w1", "w1")
    assert "disturbance.w1" in str(info.value)
