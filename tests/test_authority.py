"""DAD energy monitoring and dominance: the seed's equations on hand-computed cases."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from liveteach.control.authority import (STEP, DynamicAuthority, blend, counter_step, dominance,
                                         energy_increment)


def test_dominance_closed_form_and_bounds():
    n = np.array([-50.0, -1.0, 0.0, 0.5, 1.0, 50.0])
    g = dominance(n)
    np.testing.assert_allclose(g, 0.5 + 0.4 * np.tanh(n))
    assert g[2] == 0.5
    assert np.all(g > 0.1 - 1e-12) and np.all(g < 0.9 + 1e-12)
    assert math.isclose(float(dominance(np.arctanh(0.5))), 0.7)


def test_counter_sequence_by_hand():
    # forces and velocities chosen so that dE = F V dT has signs +, +, -, 0, +, -
    F = [1.0, 2.0, 1.0, 0.0, -1.0, 3.0]
    V = [0.1, 0.2, -0.1, 0.5, -0.2, -0.01]
    a = DynamicAuthority(enabled=[True], n0=0.0, n_max=10.0)
    ns, gs = [], []
    for f, v in zip(F, V):
        gs.append(a.update([f], [v])[0])
        ns.append(a.n[0])
    np.testing.assert_allclose(ns, [0.01, 0.02, 0.01, 0.01, 0.02, 0.01], atol=1e-15)
    np.testing.assert_allclose(gs, 0.5 + 0.4 * np.tanh(ns))


def test_clamp_and_default_start():
    a = DynamicAuthority(enabled=[True], n_max=2.0)
    assert a.n[0] == -2.0
    assert math.isclose(a.gamma[0], 0.5 - 0.4 * math.tanh(2.0))
    for _ in range(1000):  # 1000 ticks of inflow
        a.update([1.0], [1.0])
    assert a.n[0] == 2.0
    # from -n_max to the 0.7 threshold takes ceil((2 + atanh(0.5)) / 0.01) ticks
    a.reset()
    k = 0
    while a.gamma[0] <= 0.7:
        a.update([1.0], [1.0])
        k += 1
    assert k == math.ceil((2.0 + math.atanh(0.5)) / 0.01 - 1e-9)


def test_enable_mask_gives_zero_and_nan_is_ignored():
    a = DynamicAuthority(enabled=(False, True, False), n0=0.0)
    g = a.update([5.0, 1.0, 5.0], [5.0, 1.0, 5.0])
    assert g[0] == 0.0 and g[2] == 0.0
    assert math.isclose(g[1], 0.5 + 0.4 * math.tanh(0.01))
    g = a.update([np.nan, np.nan, 0.0], [1.0, 1.0, 1.0])
    assert math.isclose(g[1], 0.5 + 0.4 * math.tanh(0.01))


def test_deadband_in_and_out():
    a = DynamicAuthority(enabled=[True], n0=0.0, power_deadband=1e-3, outflow_deadband=0.0)
    a.update([0.01], [0.05])  # 0.5 mW inflow: inside the deadband
    assert a.n[0] == 0.0
    a.update([0.01], [-0.05])  # 0.5 mW outflow: counted
    assert math.isclose(a.n[0], -0.01)
    a.update([0.1], [0.05])  # 5 mW inflow
    assert math.isclose(a.n[0], 0.0, abs_tol=1e-15)


def test_vectorised_laws_match_class():
    rng = np.random.default_rng(3)
    F, V = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    a = DynamicAuthority(enabled=(True, True, True), n0=0.0, n_max=1.5)
    n = np.zeros(3)
    ref = np.zeros(3)
    for f, v in zip(F, V):
        a.update(f, v)
        dE = energy_increment(f, v, 0.001)
        n = np.array([counter_step(float(ni), float(di), n_max=1.5) for ni, di in zip(n, dE)])
        ref = np.clip(ref + STEP * np.sign(dE), -1.5, 1.5)  # the seed's law, written out
    np.testing.assert_allclose(a.n, n, atol=1e-12)
    np.testing.assert_allclose(a.gamma, dominance(n))
    np.testing.assert_array_equal(a.n, n)  # the class runs the same law, bit for bit
    np.testing.assert_allclose(n, ref, atol=1e-12)


def test_counter_step_by_hand_with_both_deadbands():
    # inflow above the inflow deadband steps up, within it holds; the same for outflow
    assert counter_step(0.0, 2e-6, 0.01, 2.0, 1e-6, 3e-6) == 0.01
    assert counter_step(0.0, 1e-6, 0.01, 2.0, 1e-6, 3e-6) == 0.0
    assert counter_step(0.0, -2e-6, 0.01, 2.0, 1e-6, 3e-6) == 0.0
    assert counter_step(0.0, -4e-6, 0.01, 2.0, 1e-6, 3e-6) == -0.01
    # the clamp, and a NaN increment (no information) leaves the counter alone
    assert counter_step(1.995, 1.0, 0.01, 2.0) == 2.0
    assert counter_step(-1.995, -1.0, 0.01, 2.0) == -2.0
    assert counter_step(0.3, float("nan"), 0.01, 2.0) == 0.3
    # the class's deadbands are powers (W): counter_step gets them as energies (J) per tick
    a = DynamicAuthority(enabled=[True], n0=0.0, dt=1e-3, power_deadband=1e-3,
                         outflow_deadband=3e-3)
    for f, v in [(0.1, 0.02), (0.1, 0.005), (0.1, -0.02), (0.1, -0.04)]:
        expect = counter_step(a.n[0], f * v * 1e-3, STEP, 2.0, 1e-6, 3e-6)
        a.update([f], [v])
        assert a.n[0] == expect
    assert a.n[0] == pytest.approx(0.0, abs=1e-15)  # +, hold, hold, -


def test_blend_per_axis():
    g = np.array([0.0, 0.7, 0.9])
    v_op = np.array([1.0, 2.0, -1.0])
    v_ag = np.array([3.0, -1.0, 1.0])
    np.testing.assert_allclose(blend(g, v_op, v_ag), [3.0, 0.7 * 2 - 0.3 * 1, -0.9 + 0.1])
    np.testing.assert_allclose(blend(g, v_op, v_ag), np.diag(g) @ v_op + (np.eye(3) - np.diag(g)) @ v_ag)
    # per axis with floats, as the safety layer calls it on every tick: the same numbers
    assert [blend(float(a), float(b), float(c)) for a, b, c in zip(g, v_op, v_ag)] == \
        blend(g, v_op, v_ag).tolist()
    a = DynamicAuthority(enabled=(True, True, True), n0=[-50.0, np.arctanh(0.5), 50.0])
    np.testing.assert_allclose(a.blend([1.0, 2.0, -1.0], [3.0, -1.0, 1.0]),
                               blend(a.gamma, v_op, v_ag))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(-1, 1)), min_size=1, max_size=200),
       st.floats(0.1, 5.0))
def test_gamma_always_within_bounds(seq, n_max):
    a = DynamicAuthority(enabled=[True], n_max=n_max, n0=0.0)
    lo, hi = 0.5 - 0.4 * math.tanh(n_max), 0.5 + 0.4 * math.tanh(n_max)
    for f, v in seq:
        g = a.update([f], [v])[0]
        assert lo - 1e-12 <= g <= hi + 1e-12
        assert abs(a.n[0]) <= n_max + 1e-12


def test_bad_parameters():
    with pytest.raises(ValueError, match="n_max"):
        DynamicAuthority(n_max=0)
    with pytest.raises(ValueError, match="power_deadband"):
        DynamicAuthority(power_deadband=-1)
    with pytest.raises(ValueError, match="enabled"):
        DynamicAuthority(enabled=[])


# ------------------------------------------------------------------ letting go (issue 17)
DT = 0.001


def _push_then_let_go(a, push_s=1.0, after_s=1.5):
    """A scripted drag: 1 N along a handle moving at 50 mm/s, then the hand off (0 N) while the
    handle coasts to rest; returns gamma per tick."""
    g = []
    for k in range(int(round(push_s / DT))):
        g.append(a.update([1.0], [0.05])[0])
    v = 0.05
    for k in range(int(round(after_s / DT))):
        v *= 0.99
        g.append(a.update([0.0], [v])[0])
    return np.array(g)


def test_without_release_letting_go_leaves_the_authority_with_the_person():
    g = _push_then_let_go(DynamicAuthority(enabled=[True], n_max=2.0))
    assert g[999] == pytest.approx(0.5 + 0.4 * math.tanh(2.0))
    assert g[-1] == g[999]                      # the seed's law: zero power changes nothing


def test_letting_go_returns_the_authority_within_a_second():
    a = DynamicAuthority(enabled=[True], n_max=2.0, release_force=0.05)
    g = _push_then_let_go(a)
    assert g[999] == pytest.approx(0.5 + 0.4 * math.tanh(2.0))
    after = g[1000:]
    # by hand: 0.15 s of waiting (the 150th idle tick, index 149, is the first that decays),
    # then 0.004 per tick from n = 2: n = 0 after 500 decaying ticks (index 648, gamma = 0.5 to
    # rounding), n < 0 at the next, n = -2 after 1000
    assert after[148] == g[999] and after[149] < after[148]
    k_half = int(np.argmax(after < 0.5))
    assert k_half in (648, 649)
    assert (k_half + 1) * DT <= 1.0              # within a second of letting go
    assert after[-1] == pytest.approx(0.5 - 0.4 * math.tanh(2.0))   # back to the clamp
    assert np.all(np.diff(after) <= 0)           # falls smoothly, never jumps back


def test_holding_still_against_the_agent_keeps_the_authority():
    """A hand that holds the handle still pushes with a force: zero power, but not let go."""
    a = DynamicAuthority(enabled=[True], n_max=2.0, release_force=0.05)
    for _ in range(1000):
        a.update([1.0], [0.05])
    for _ in range(3000):
        g = a.update([0.8], [0.0])[0]
    assert g == pytest.approx(0.5 + 0.4 * math.tanh(2.0))


def test_a_short_lift_does_not_release_and_restarts_the_wait():
    a = DynamicAuthority(enabled=[True], n_max=2.0, release_force=0.05)
    for _ in range(1000):
        a.update([1.0], [0.05])
    for _ in range(3):
        for _ in range(140):                     # 0.14 s off: shorter than release_after
            a.update([0.0], [0.0])
        a.update([0.3], [0.0])                   # touched again: the wait starts over
    assert a.n[0] == 2.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.06, 5.0), st.sampled_from([-1.0, 1.0]),
                          st.floats(-0.2, 0.2)), min_size=1, max_size=300))
def test_while_the_person_pushes_the_law_is_the_seeds(seq):
    """With every force above the release force, the counters are exactly the seed's."""
    seed = DynamicAuthority(enabled=[True], n_max=1.5, power_deadband=5e-4)
    rel = DynamicAuthority(enabled=[True], n_max=1.5, power_deadband=5e-4, release_force=0.05)
    for mag, sign, v in seq:
        f = mag * sign
        assert rel.update([f], [v])[0] == seed.update([f], [v])[0]
    assert rel.n[0] == seed.n[0]


def test_release_parameters_are_checked():
    with pytest.raises(ValueError, match="release_force"):
        DynamicAuthority(release_force=-0.1)
    with pytest.raises(ValueError, match="release_rate"):
        DynamicAuthority(release_force=0.1, release_rate=0.0)
    with pytest.raises(ValueError, match="release_after"):
        DynamicAuthority(release_force=0.1, release_after=-1)


@pytest.mark.parametrize("f, v", [(math.inf, 0.1), (-math.inf, 0.1), (0.01, math.inf),
                                  (0.01, math.nan), (math.nan, 0.1), (0.0, -math.inf)])
def test_a_non_finite_sample_changes_nothing_on_its_axis(f, v):
    """NaN or infinite force or velocity: no information. The counter, the dominance and the
    release wait stay as they were (a small force with a NaN velocity does not go on
    releasing), while the other axis takes its own sample."""
    a = DynamicAuthority(enabled=[True, True], n0=0.5, n_max=2.0, release_force=0.05,
                         release_after=0.0)
    a.update([0.01, 0.01], [0.0, 0.0])  # both axes let go: each release has begun
    n, g, idle = a.n.copy(), a.gamma.copy(), a.idle_s.copy()
    out = a.update([f, 1.0], [v, 1.0])
    assert a.n[0] == n[0] and a.gamma[0] == g[0] and a.idle_s[0] == idle[0] and out[0] == g[0]
    assert a.n[1] == n[1] + STEP and a.idle_s[1] == 0.0  # 1 W inflow, a push: counted
