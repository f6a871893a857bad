"""Safety laws: hand-back on stale master data without a velocity jump, device limits, workspace."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from liveteach.control.authority import blend
from liveteach.control.safety import (OMNI_MAX_FORCE, PREMIUM_MAX_VELOCITY, HoldLast,
                                      MasterWatchdog, SafeCommand, limit_force, limit_norm,
                                      limit_velocity, workspace_clamp)

DT = 1e-3
LO, HI = np.array([-0.1, -0.035, -0.19]), np.array([0.1, 0.235, 0.19])
vec3 = st.lists(st.floats(-10, 10, allow_nan=False), min_size=3, max_size=3).map(np.array)


def test_command_is_the_authority_blend_per_axis():
    """Fresh data, slow velocities, away from the walls: the command is exactly the seed's blend
    ``V_sd = W V_op + (I - W) V_agent`` of :func:`liveteach.control.authority.blend` (the one law)."""
    safe = SafeCommand(LO, HI, dt=DT)
    g, vm, va = [0.2, 0.7, 0.0], [0.004, -0.003, 0.002], [0.001, 0.002, -0.003]
    v = safe(g, vm, va, np.zeros(3), 0.0, True)
    assert v.tolist() == [blend(a, b, c) for a, b, c in zip(g, vm, va)]
    assert v.tolist() == blend(np.array(g), np.array(vm), np.array(va)).tolist()


# ---------------------------------------------------------------- limits
def test_documented_limits():
    assert OMNI_MAX_FORCE == 3.3
    assert PREMIUM_MAX_VELOCITY == 0.5
    np.testing.assert_allclose(limit_force([3.0, 4.0, 0.0]), [1.98, 2.64, 0.0])  # 3.3 * (0.6, 0.8)
    np.testing.assert_allclose(limit_velocity([0.0, -2.0, 0.0]), [0.0, -0.5, 0.0])
    np.testing.assert_array_equal(limit_velocity([0.1, 0.2, -0.3]), [0.1, 0.2, -0.3])
    np.testing.assert_array_equal(limit_velocity([np.nan, 0.1, 0.0]), [0, 0, 0])
    np.testing.assert_array_equal(limit_force([np.inf, 0.1, 0.0]), [0, 0, 0])


@given(vec3, st.floats(0.01, 5))
def test_limit_norm_property(v, lim):
    out = limit_norm(v, lim)
    n = np.linalg.norm(v)
    assert np.linalg.norm(out) <= lim * (1 + 1e-12)
    if n <= lim:
        np.testing.assert_array_equal(out, v)
    else:  # same direction
        np.testing.assert_allclose(out * n / lim, v, rtol=1e-12, atol=1e-15)


# ---------------------------------------------------------------- workspace
def test_workspace_clamp_values():
    lo, hi = np.zeros(3), np.ones(3)
    v = np.array([1.0, -1.0, 1.0])
    # 5 mm from the top wall in x (moving toward it), 2 mm from the bottom in y (toward it),
    # z in the middle
    out = workspace_clamp([0.995, 0.002, 0.5], v, lo, hi, margin=0.01)
    np.testing.assert_allclose(out, [0.5, -0.2, 1.0])
    # moving away from a near wall is not scaled; beyond a wall nothing moves further out
    np.testing.assert_allclose(workspace_clamp([0.999, 1.2, -0.1], [-1, 1, -1], lo, hi),
                               [-1, 0, 0])


@settings(max_examples=60)
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.002, 0.05))
def test_integrated_slave_never_leaves_the_box(seed, margin):
    rng = np.random.default_rng(seed)
    x = rng.uniform(LO + 1e-3, HI - 1e-3)
    vmax = min(PREMIUM_MAX_VELOCITY, margin / DT)
    for _ in range(400):
        v = limit_norm(rng.normal(0, 1, 3) * rng.choice([0.05, 1.0, 10.0]), vmax)
        x = x + workspace_clamp(x, v, LO, HI, margin) * DT
        assert np.all(x >= LO - 1e-12) and np.all(x <= HI + 1e-12)


def test_pushed_into_a_wall_the_slave_stops_at_it():
    x = np.array([0.0, 0.1, 0.18])
    for _ in range(2000):  # 0.5 m/s toward +z for 2 s
        x = x + workspace_clamp(x, [0, 0, 0.5], LO, HI) * DT
    assert HI[2] - 0.001 < x[2] <= HI[2]


# ---------------------------------------------------------------- watchdog
def test_watchdog_hand_back_and_recovery_timing():
    wd = MasterWatchdog(timeout=0.05, dt=DT, down_time=0.1, up_time=0.5, recover_time=0.1)
    ceil, clear = [], []
    age = 0.0
    for k in range(2000):
        t = k * DT
        stale = 0.5 <= t < 0.8  # no sample from 0.5 s to 0.8 s
        age = round(t - 0.499, 9) if stale else 0.0  # sample of 0.499 s is the last
        ceil.append(wd.update(age, not stale))
        clear.append(wd.clear)
    ceil, clear = np.array(ceil), np.array(clear)
    t = np.arange(2000) * DT
    # full authority until the age passes 50 ms (tick 550), then 1/100 per tick down to 0
    assert np.all(ceil[t < 0.5495] == 1.0)
    k0 = int(np.flatnonzero(ceil < 1)[0])
    assert k0 == 550
    np.testing.assert_allclose(np.diff(ceil[k0 - 1:k0 + 100]), -0.01, atol=1e-12)
    assert ceil[k0 + 99] == pytest.approx(0.0, abs=1e-12) and np.all(ceil[k0 + 99:800] == 0)
    # data back at 0.8 s: rises after 100 ms at 1/500 per tick, back at 1 at 1.4 s
    k1 = int(np.flatnonzero((t > 0.8) & (ceil > 0))[0])
    assert t[k1] == pytest.approx(0.9, abs=1.5e-3)
    np.testing.assert_allclose(np.diff(ceil[k1:k1 + 499]), 0.002, atol=1e-12)
    assert np.all(ceil[t >= 1.401] == 1.0)
    # learning: allowed before, not from the timeout until the data has been fresh for 0.1 s
    # (during the ramp the dominance in use, min(gamma, ceiling), gates the learner)
    assert clear[t < 0.5495].all() and not clear[(t >= 0.5505) & (t < 0.8975)].any()
    assert clear[t >= 0.8985].all()
    assert np.abs(np.diff(ceil)).max() <= 0.01 + 1e-12  # bounded rate


@settings(max_examples=60)
@given(st.lists(st.tuples(st.one_of(st.floats(0, 0.3), st.just(float("inf")),
                                    st.just(float("nan"))), st.booleans()),
                min_size=1, max_size=400))
def test_watchdog_properties(seq):
    wd = MasterWatchdog(timeout=0.05, down_time=0.1, up_time=0.5, recover_time=0.1)
    prev = wd.ceiling
    for age, valid in seq:
        c = wd.update(age, valid)
        assert 0.0 <= c <= 1.0
        assert abs(c - prev) <= 0.01 + 1e-12  # bounded rate
        if not age <= 0.05:
            assert c <= prev and wd.stale and not wd.clear
        if wd.clear:  # fresh for the recovery time: the last 100 ticks within the timeout
            assert age <= 0.05 and not wd.stale
        prev = c


def test_watchdog_nan_age_counts_as_stale_and_validates():
    wd = MasterWatchdog()
    for _ in range(10):
        wd.update(float("nan"), False)
    assert wd.stale and wd.ceiling == pytest.approx(0.9)
    with pytest.raises(ValueError, match="timeout"):
        MasterWatchdog(timeout=0)
    with pytest.raises(ValueError, match="recover_time"):
        MasterWatchdog(recover_time=-1)
    with pytest.raises(ValueError, match="margin"):
        SafeCommand(LO, HI, margin=1e-5)
    with pytest.raises(ValueError, match="lo < hi"):
        SafeCommand(HI, LO)


def test_hold_last():
    h = HoldLast([0.0, 1.0])
    np.testing.assert_array_equal(h([np.nan, 2.0]), [0.0, 2.0])
    np.testing.assert_array_equal(h([3.0, np.inf]), [3.0, 2.0])
    x = np.array([4.0, 5.0])
    out = h(x)
    out[:] = -1.0  # what the hold returned is the caller's: the held value is a copy
    np.testing.assert_array_equal(h([np.nan, np.nan]), [4.0, 5.0])


# ---------------------------------------------------------------- the command
def _run_stale(law, n=1500, a=0.5, b=0.75, nan=True):
    """Operator dominant (gamma 0.86), master moving at ~0.1 m/s, agent at -0.05 m/s; master
    data lost from a to b s (NaN if ``nan``, else the old sample repeated). Returns v_cmd."""
    out = []
    age = 0.0
    for k in range(n):
        t = k * DT
        vm = np.array([0.0, 0.1 * math.sin(4 * t), 0.0])
        lost = a <= t < b
        age = age + DT if lost else 0.0
        if lost:
            vm = np.full(3, np.nan) if nan else out_vm
        else:
            out_vm = vm
        out.append(law(np.array([0.0, 0.86, 0.0]), vm, np.array([0.0, -0.05, 0.0]),
                       np.array([0.0, 0.1, 0.0]), age, not lost))
    return np.array(out)


def test_no_velocity_jump_when_data_goes_stale_and_returns():
    sc = SafeCommand(LO, HI, dt=DT)
    v = _run_stale(sc)
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1)
    # the agent is constant here and gamma too, so the bound is the hand-back + master terms
    bound = sc.jump_bound()
    assert bound == pytest.approx(0.02)
    assert dv.max() <= bound + 1e-12
    # measured: the hand-back steps by 0.01 * |v_m - v_a| <= 1.5 mm/s per tick
    assert dv.max() < 0.0016
    # authority is back with the agent during the outage: from 0.65 s on the command is the agent's
    t = np.arange(len(v)) * DT
    np.testing.assert_allclose(v[(t > 0.651) & (t < 0.75), 1], -0.05, atol=1e-12)
    assert np.all(np.isfinite(v))
    # a naive blend with gamma dropped to 0 at the timeout jumps by gamma |v_m - v_a|
    naive = []
    for k in range(len(t)):
        vm = 0.1 * math.sin(4 * t[k])
        g = 0.0 if 0.55 <= t[k] < 0.75 else 0.86
        naive.append(g * vm + (1 - g) * -0.05)
    assert np.abs(np.diff(naive)).max() > 0.1


def test_held_samples_give_the_same_hand_back():
    v1 = _run_stale(SafeCommand(LO, HI), nan=True)
    v2 = _run_stale(SafeCommand(LO, HI), nan=False)
    np.testing.assert_allclose(v1, v2, atol=1e-15)


@settings(max_examples=40)
@given(st.integers(0, 2 ** 31 - 1))
def test_jump_bound_property(seed):
    """Random outages, NaN samples, DAD-like gamma and a slowly changing agent: the command
    never changes by more than the stated bound per tick (far from the walls)."""
    rng = np.random.default_rng(seed)
    sc = SafeCommand(LO, HI, dt=DT)
    dg, dva = 0.004, 0.002  # DAD changes gamma by at most 0.4 * 0.01 per tick
    bound = sc.jump_bound(dg, dva)
    gamma = rng.uniform(0.1, 0.9, 3)
    va = rng.uniform(-0.1, 0.1, 3)
    vm = rng.uniform(-0.3, 0.3, 3)
    age, prev = 0.0, None
    for k in range(600):
        gamma = np.clip(gamma + rng.uniform(-dg, dg, 3), 0.1, 0.9)
        va = va + limit_norm(rng.uniform(-1, 1, 3), dva)
        vm = vm + rng.normal(0, 0.05, 3)  # the operator may move fast and erratically
        lost = rng.random() < (0.9 if (k // 100) % 2 else 0.05)
        age = age + DT if lost else 0.0
        sample = np.where(rng.random(3) < 0.5, np.nan, vm) if lost else vm
        v = sc(gamma, sample, va, np.array([0.0, 0.1, 0.0]), age, not lost)
        assert np.all(np.isfinite(v)) and np.linalg.norm(v) <= PREMIUM_MAX_VELOCITY + 1e-12
        if prev is not None:
            assert np.linalg.norm(v - prev) <= bound + 1e-12
        prev = v


def test_command_respects_limits_and_walls():
    sc = SafeCommand(LO, HI)
    v = sc(np.array([0.9, 0.9, 0.9]), np.array([5.0, 5.0, 5.0]), np.array([5.0, 5.0, 5.0]),
           np.array([0.0, 0.1, HI[2]]), 0.0, True)
    assert np.linalg.norm(v) <= PREMIUM_MAX_VELOCITY + 1e-12
    assert v[2] == 0.0  # at the +z wall, moving out
    v = sc(np.zeros(3), np.zeros(3), np.array([np.nan, 0.1, 0.0]), np.zeros(3), 0.0, True)
    np.testing.assert_allclose(v, [0.0, 0.1, 0.0])


# ---------------------------------------------------------------- safe stop
def test_link_monitor_trips_on_a_long_outage_with_its_numbers():
    from liveteach.control.safety import LinkMonitor
    mon = LinkMonitor(dt=DT, window=10.0, max_stale_fraction=0.3, max_outage=1.0)
    out = [mon.update(False) for _ in range(500)] + [mon.update(True) for _ in range(1500)]
    tripped = [k for k, r in enumerate(out) if r is not None]
    assert tripped == [500 + 1000]  # the 1001st stale tick is more than 1 s
    assert mon.reason.startswith("master link down for more than 1 s")
    assert mon.update(True) is None and mon.reason == out[1500]  # reported once, kept


def test_link_monitor_trips_on_the_stale_share_only_over_a_full_window():
    from liveteach.control.safety import LinkMonitor
    mon = LinkMonitor(dt=DT, window=1.0, max_stale_fraction=0.3, max_outage=5.0)
    pattern = [True] * 40 + [False] * 60  # 40 % stale in bursts of 40 ms
    res = [mon.update(s) for _ in range(20) for s in pattern]
    k = next(i for i, r in enumerate(res) if r is not None)
    assert k == 999  # the first tick with a whole window
    assert "stale 40.0 % of the last 1 s" in res[k] and "limit 30 %" in res[k]
    calm = LinkMonitor(dt=DT, window=1.0, max_stale_fraction=0.5, max_outage=5.0)
    assert all(calm.update(s) is None for _ in range(50) for s in pattern)
    for kw in ({"window": 0}, {"max_outage": -1}, {"max_stale_fraction": 0},
               {"max_stale_fraction": 1.5}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            LinkMonitor(**kw)


def test_safe_stop_halts_the_slave_without_a_jump_and_stops_learning():
    safe = SafeCommand(LO, HI, MasterWatchdog(timeout=0.05), dt=DT)
    x = np.array([0.0, 0.1, 0.0])
    v_agent = np.array([0.02, -0.025, 0.01])
    gamma = np.array([0.0, 0.86, 0.0])
    v_master = np.array([0.0, 0.03, 0.0])
    for _ in range(300):  # the operator in control on y, fresh data
        safe(gamma, v_master, v_agent, x, 0.0, True)
    assert safe.clear and not safe.stopped
    safe.stop("test reason")
    safe.stop("a later reason is ignored")
    V, C = [], []
    for _ in range(400):
        V.append(safe(gamma, v_master, v_agent, x, 0.0, True))
        C.append(safe.clear)
    V = np.array(V)
    dv = np.abs(np.diff(V, axis=0)).max()
    # ceiling 1 -> 0 in 0.1 s (|v_master - v_agent| = 55 mm/s on y) and the agent 1 -> 0 in 0.25 s
    assert dv <= 0.01 * 0.055 + 0.004 * 0.025 + 1e-12
    assert safe.stopped and safe.stop_reason == "test reason" and not any(C)
    k = int(np.flatnonzero(np.all(V == 0, axis=1))[0])
    assert k == 249  # the agent's ramp is the longer one: 250 ticks
    assert np.all(V[k:] == 0)
    with pytest.raises(ValueError, match="stop_time"):
        safe.stop("x", stop_time=0)
