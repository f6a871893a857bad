"""Tests of liveteach.models.datasets: simulated kinesthetic demonstrations."""
import numpy as np
import pytest

from liveteach.models.datasets import (COLUMNS, DEFAULT_GOAL, DEFAULT_START, kinesthetic_demos,
                                       minimum_jerk)
from liveteach.numerics.phase import min_jerk


def min_jerk_profile(tau):
    """The position of the one minimum-jerk law, :func:`liveteach.numerics.phase.min_jerk`."""
    return min_jerk(tau)[0]


def test_min_jerk_profile_closed_form():
    tau = np.linspace(0, 1, 1001)
    s = min_jerk_profile(tau)
    assert s[0] == 0.0 and s[-1] == 1.0 and s[500] == pytest.approx(0.5)
    # Zero velocity and acceleration at both ends; peak velocity 1.875 at the middle.
    ds = np.gradient(s, tau)
    assert abs(ds[0]) < 1e-5 and abs(ds[-1]) < 1e-5
    assert ds.max() == pytest.approx(1.875, rel=1e-5)
    # Constant-coefficient quintic: the fifth difference is constant (6 * 120 * h^5 / 1).
    coarse = np.linspace(0, 1, 21)
    h = coarse[1] - coarse[0]
    np.testing.assert_allclose(np.diff(min_jerk_profile(coarse), 5), 720 * h ** 5, rtol=1e-8)


def test_minimum_jerk_shape_and_end_points():
    X = minimum_jerk([0, 0, 0], [0.3, 0.0, -0.1], duration=1.5, rate=200)
    assert X.shape == (301, 4)
    np.testing.assert_allclose(X[0, 1:], [0, 0, 0])
    np.testing.assert_allclose(X[-1, 1:], [0.3, 0.0, -0.1])
    assert X[-1, 0] == pytest.approx(1.5)
    # Peak speed of a minimum-jerk motion: 1.875 * distance / duration.
    v = np.linalg.norm(np.diff(X[:, 1:], axis=0), axis=1) * 200
    assert v.max() == pytest.approx(1.875 * np.hypot(0.3, 0.1) / 1.5, rel=1e-3)


def test_kinesthetic_demos_seeded_and_varied():
    a = kinesthetic_demos(5, seed=3)
    b = kinesthetic_demos(5, seed=3)
    c = kinesthetic_demos(5, seed=4)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert any(len(x) != len(y) or not np.allclose(x, y) for x, y in zip(a, c))
    assert len(COLUMNS) == 4 and all(d.shape[1] == 4 for d in a)
    lengths = [len(d) for d in a]
    assert len(set(lengths)) > 1  # timing differs from person to person
    for d in a:
        t = d[:, 0]
        np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-12)  # 100 Hz from t = 0
        assert np.linalg.norm(d[0, 1:] - DEFAULT_START) < 0.003
        assert np.linalg.norm(d[-1, 1:] - DEFAULT_GOAL) < 0.015


def test_kinesthetic_demos_variation_statistics():
    rng_demos = kinesthetic_demos(200, seed=0, noise=0.0, path_spread=0.02, goal_spread=0.0,
                                  timing_spread=0.1)
    durations = np.array([d[-1, 0] for d in rng_demos])
    # log-normal durations: std of log(T_d / 2 s) close to 0.1 (sampled on a 10 ms grid).
    assert np.std(np.log(durations / 2.0)) == pytest.approx(0.1, rel=0.15)
    # Mid-course detour perpendicular to the motion, standard deviation 0.02 m per axis of the
    # perpendicular plane: at tau = 0.5 the bump is 16 * 0.5^2 * 0.5^2 = 1 times v.
    u = np.subtract(DEFAULT_GOAL, DEFAULT_START)
    u /= np.linalg.norm(u)
    mids = []
    for d in rng_demos:
        i = (len(d) - 1) // 2
        tau = d[i, 0] / d[-1, 0]
        off = d[i, 1:] - (DEFAULT_START + (np.subtract(DEFAULT_GOAL, DEFAULT_START))
                          * min_jerk_profile(tau))
        mids.append(off)
    mids = np.array(mids)
    # The detour has no component along the motion beyond what the time warp adds.
    perp = mids - np.outer(mids @ u, u)
    assert np.sqrt(np.mean(np.sum(perp ** 2, axis=1)) / 2) == pytest.approx(0.02, rel=0.2)


def test_noise_level():
    clean = kinesthetic_demos(3, seed=1, noise=0.0)
    noisy = kinesthetic_demos(3, seed=1, noise=0.001)
    # Same draws for timing and path (noise is drawn last), so the difference is the noise.
    diff = np.concatenate([n[:, 1:] - c[:, 1:] for n, c in zip(noisy, clean)])
    assert np.std(diff) == pytest.approx(0.001, rel=0.1)


@pytest.mark.parametrize("kw,match", [
    (dict(n_demos=0), "n_demos"), (dict(duration=-1), "duration"), (dict(rate=0), "rate"),
    (dict(noise=-0.1), "noise"), (dict(warp_spread=1.0), "warp_spread"),
    (dict(start=(0, 0)), "3 coordinates"), (dict(goal=(np.nan, 0, 0)), "goal"),
])
def test_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        kinesthetic_demos(**kw)
