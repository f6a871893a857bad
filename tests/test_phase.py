import numpy as np
import pytest
from hypothesis import given, strategies as st

import liveteach as lt
from liveteach.phase import wrap, wrap_centered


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
    assert -np.pi <= c < np.pi
    # same point on the circle
    assert abs(np.cos(w) - np.cos(x)) < 1e-9 and abs(np.sin(c) - np.sin(x)) < 1e-9
