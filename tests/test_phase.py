import numpy as np
import pytest
from hypothesis import given, strategies as st

import liveteach as lt
from liveteach.numerics.phase import min_jerk, shortest_arc, wrap, wrap_centered


def test_rhythmic_phase_values():
    ph = lt.RhythmicPhase(4.0)
    t = np.array([0.0, 1.0, 2.0, 4.0, 5.0, 9.0])
    np.testing.assert_allclose(ph(t), [0, np.pi / 2, np.pi, 0, np.pi / 2, np.pi / 2], atol=1e-12)
    assert ph(1.0) == pytest.approx(np.pi / 2)
    assert ph.rate == pytest.approx(np.pi / 2)
    assert list(ph.cycle(t)) == [0, 0, 0, 1, 1, 2]


def test_discrete_phase_values():
    ph = lt.DiscretePhase(2.0, alpha=3.0)
    t = np.array([0.0, 1.0, 2.0])
    np.testing.assert_allclose(ph(t), np.exp([0, -1.5, -3.0]))
    np.testing.assert_allclose(ph.derivative(t), -1.5 * np.exp([0, -1.5, -3.0]))


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_phase_bad_parameters(bad):
    with pytest.raises(ValueError, match="period"):
        lt.RhythmicPhase(bad)
    with pytest.raises(ValueError, match="duration"):
        lt.DiscretePhase(bad)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_ranges(x):
    w = wrap(x)
    assert 0 <= w < 2 * np.pi
    c = wrap_centered(x)
    assert -np.pi <= c <= np.pi
    # same point on the circle
    assert abs(np.cos(w) - np.cos(x)) < 1e-9 and abs(np.sin(c) - np.sin(x)) < 1e-9


@given(st.lists(st.floats(-30, 30), min_size=1, max_size=50),
       st.sampled_from([1.0, 2 * np.pi, 7.5]))
def test_shortest_arc_is_the_brute_force_smallest_arc(ph, period):
    a, b = shortest_arc(ph, period)
    assert 0 <= a < period and a <= b < a + period
    w = np.mod(ph, period)
    # brute force: the arcs that start at a sample and hold every sample
    brute = min(np.max(np.mod(w - s, period)) for s in w)
    assert b - a == pytest.approx(brute, abs=1e-9)
    d = wrap(np.asarray(ph) - a, period)
    d = np.where(d > period - 1e-9, d - period, d)  # (a sample at the start, rounded below it)
    assert np.all(d <= b - a + 1e-9)


def test_shortest_arc_cases():
    assert shortest_arc([0.2, 0.6, 0.4], 1.0) == pytest.approx((0.2, 0.6))
    assert shortest_arc([0.2, 0.9, 0.5], 1.0) == pytest.approx((0.9, 1.5))  # 0.6 over 0, not 0.7
    assert shortest_arc([0.95, 0.05], 1.0) == pytest.approx((0.95, 1.05))  # across 0
    assert shortest_arc([3.0], 10.0) == (3.0, 3.0)
    with pytest.raises(ValueError, match="empty"):
        shortest_arc([])


def test_min_jerk_closed_form_scalar_and_array_alike():
    tau = np.linspace(-0.2, 1.2, 1401)
    s, ds = min_jerk(tau)
    u = np.clip(tau, 0, 1)
    np.testing.assert_allclose(s, 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5, atol=1e-15)
    np.testing.assert_allclose(ds, 30 * u ** 2 * (1 - u) ** 2, atol=1e-14)
    # the derivative is the derivative of s (central differences inside (0, 1))
    inner = (tau > 0.01) & (tau < 0.99)
    np.testing.assert_allclose(np.gradient(s, tau)[inner], ds[inner], atol=2e-4)
    assert min_jerk(0.5) == (0.5, 1.875) and min_jerk(-1.0) == (0.0, 0.0)
    # one law: a float (the simulated person's every tick) and an array give the same bits
    scalars = [min_jerk(float(x)) for x in tau]
    assert [a for a, _ in scalars] == s.tolist() and [b for _, b in scalars] == ds.tolist()


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False),
       st.floats(min_value=1e-3, max_value=1e3))
def test_rhythmic_phase_float_path_equals_array_path(t, period):
    """The control loop's phase (a float every tick) is the array path's value bit for bit: one
    home for s = 2 pi t / T mod 2 pi, for the fit, the loop and the figures alike."""
    ph = lt.RhythmicPhase(period)
    s = ph(t)
    assert type(s) is float and 0.0 <= s < 2 * np.pi
    assert s == ph(np.array([t]))[0]
    assert s == float(np.mod(2 * np.pi * np.float64(t) / period, 2 * np.pi)) or s == 0.0


def test_wrap_centered_keeps_the_sign_of_an_exact_half_and_works_in_place():
    """(x = -7 in the first column is left alone: only the view is written.)"""
    assert wrap_centered(np.pi) == np.pi and wrap_centered(-np.pi) == -np.pi
    assert abs(wrap_centered(3 * np.pi)) == pytest.approx(np.pi)  # a half, either side
    x = np.array([[0.1, 7.0], [-7.0, 2.0]])
    col = x[:, 1]
    assert wrap_centered(col, 2 * np.pi, out=col) is col
    np.testing.assert_allclose(x, [[0.1, 7.0 - 2 * np.pi], [-7.0, 2.0]])
