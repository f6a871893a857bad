"""Fault injection wrapper: each fault kind against what it must do, counted exactly on a fake
device whose readings encode the time they were taken."""
import math

import numpy as np
import pytest

from liveteach.sim.faults import (SPIKE_TICKS, FaultConfig, FaultyDevices, FaultyState,
                                  parse_fault, parse_faults)
from liveteach.sim.rig import RigState

DT = 1e-3


class FakeDevice:
    """Readings that encode their time: master_pos = (t, 2t, 3t), slave_pos = (-t, 0, 0)."""

    def __init__(self):
        self.k = 0
        self.hand = np.array([0.5, -0.25, 1.0])
        self.applied = []
        self.commands = []
        self.marker = "inner"

    @property
    def t(self):
        return round(self.k * DT, 9)

    def read(self):
        t = self.t
        return RigState(t, np.array([t, 2 * t, 3 * t]), np.array([1.0, 0.0, 0.0]),
                        self.hand.copy(), np.array([-t, 0.0, 0.0]), np.zeros(3),
                        np.array([0.0, 2.0, 0.0]))

    def command(self, v, f):
        self.commands.append((np.array(v), np.array(f)))

    def apply_hand_force(self, f):
        self.hand = np.array(f, dtype=float)
        self.applied.append(self.hand.copy())

    def step(self):
        self.k += 1

    def reset(self):
        self.k = 0


def run(faults, n, seed=0, hand=(0.5, -0.25, 1.0)):
    dev = FakeDevice()
    w = FaultyDevices(dev, faults, rng=seed)
    out, truth = [], []
    for _ in range(n):
        st = w.read()
        assert w.read() is st  # one state per tick
        out.append(st)
        truth.append(w.truth)
        w.command(np.zeros(3), np.zeros(3))
        w.apply_hand_force(np.array(hand))
        w.step()
    return w, dev, out, truth


def test_no_faults_is_transparent():
    w, dev, out, truth = run(None, 300)
    for st, tr in zip(out, truth):
        assert isinstance(st, FaultyState)
        for f in ("master_pos", "master_vel", "hand_force", "slave_pos", "slave_vel",
                  "contact_force"):
            np.testing.assert_array_equal(getattr(st, f), getattr(tr, f))
        assert st.master_valid and st.slave_valid and st.master_age == 0.0 and not st.faults
    assert len(dev.commands) == 300 and w.marker == "inner"  # delegation


def test_constant_delay_delivers_the_sample_taken_delay_ago():
    w, _, out, _ = run("delay:0.05", 400)
    for st in out[:50]:
        assert not st.master_valid and math.isinf(st.master_age)
        assert np.all(np.isnan(st.master_pos))
    for st in out[50:]:
        assert st.master_valid
        assert st.master_pos[0] == pytest.approx(st.t - 0.05, abs=1e-9)
        assert st.master_age == pytest.approx(0.05, abs=1e-9)
        assert "delay" in st.faults
        np.testing.assert_array_equal(st.slave_pos, [-st.t, 0, 0])  # the slave is not delayed


def test_jitter_keeps_order_and_bounds_the_age():
    d, j = 0.02, 0.03
    _, _, out, _ = run(f"delay:{d},jitter:{j}", 3000, seed=3)
    sent = np.array([st.master_pos[0] for st in out if np.isfinite(st.master_pos[0])])
    assert np.all(np.diff(sent) >= 0)  # in-order link
    ages = np.array([st.master_age for st in out[100:]])
    assert ages.min() >= d - 1e-9
    assert ages.max() <= d + j + 1e-9
    assert ages.std() > 0.003  # it does jitter
    # a tick with a new sample delivers a newer one than the last (late packets bunch up and
    # only the newest of a bunch is used)
    new = np.array([st.master_pos[0] for st in out if st.master_valid])
    assert np.all(np.diff(new) > 0)
    assert 0.05 < len(new) / len(out) < 1.0
    # ... and every sample of a bunch is handed over for the energy monitor: each sample sent
    # arrives exactly once, in order, the reading being the last of its tick's bunch
    burst = [st for st in out if len(st.master_velocities)]
    assert all(st.master_valid for st in burst) and len(burst) == len(new)
    assert max(len(st.master_velocities) for st in burst) > 3
    for st in out:
        if len(st.master_hand_forces):
            np.testing.assert_array_equal(st.master_velocities[-1], st.master_vel)
            np.testing.assert_array_equal(st.master_hand_forces[-1], st.hand_force)
    n_arrived = sum(len(st.master_velocities) for st in out)
    assert n_arrived == sum(1 for st in out if st.t <= new[-1] + 1e-12)  # none lost or twice


@pytest.mark.parametrize("p", [0.05, 0.3])
def test_dropout_holds_the_last_sample_and_flags_it(p):
    n = 20000
    w, _, out, _ = run(f"dropout:{p}", n, seed=1)
    mv = np.array([st.master_valid for st in out])
    sv = np.array([st.slave_valid for st in out])
    sig = 4 * math.sqrt(p * (1 - p) / n)
    assert abs((1 - mv.mean()) - p) < sig
    assert abs((1 - sv.mean()) - p) < sig
    assert w.counts["dropout"] == (~mv).sum() + (~sv[1:]).sum() + (~sv[:1]).sum()
    for k in np.flatnonzero(~mv)[:200]:
        if k == 0:
            continue
        st = out[k]
        # held: the values of the last valid sample, and the age counts from when it was taken
        last = max(i for i in range(k) if out[i].master_valid)
        np.testing.assert_array_equal(st.master_pos, out[last].master_pos)
        assert st.master_age == pytest.approx(st.t - out[last].t, abs=1e-9)
        assert "dropout" in st.faults
    for k in np.flatnonzero(~sv)[:200]:
        np.testing.assert_array_equal(out[k].slave_pos, out[k - 1].slave_pos)


def test_nan_samples():
    n, p = 20000, 0.1
    _, _, out, _ = run(f"nan:{p}", n, seed=2)
    nan_m = np.array([np.isnan(st.master_pos).all() for st in out])
    nan_s = np.array([np.isnan(st.slave_pos).all() for st in out])
    inval = np.array([not st.master_valid for st in out])
    np.testing.assert_array_equal(nan_m, inval)
    np.testing.assert_array_equal(nan_s, [not st.slave_valid for st in out])
    sig = 4 * math.sqrt(p * (1 - p) / n)
    assert abs(nan_m.mean() - p) < sig and abs(nan_s.mean() - p) < sig
    # the age keeps counting from the last valid sample
    k = int(np.flatnonzero(nan_m[1:])[0]) + 1
    if not nan_m[k - 1]:
        assert out[k].master_age == pytest.approx(DT, abs=1e-9)


@pytest.mark.parametrize("dur", [0.02, 0.2, 0.5])
def test_stale_master_episodes(dur):
    w, _, out, _ = run(f"stale:{dur}:0.5", 6000, seed=4)
    eps = [e for e in w.episodes if e[0] == "stale"]
    assert len(eps) >= 3
    t = np.array([st.t for st in out])
    for _, a, b in eps:
        assert b - a == pytest.approx(dur)
        inside = (t >= a - 1e-9) & (t < b - 1e-9)
        if not inside.any():
            continue
        ks = np.flatnonzero(inside)
        assert not any(out[k].master_valid for k in ks)
        assert all("stale" in out[k].faults for k in ks)
        ages = np.array([out[k].master_age for k in ks])
        np.testing.assert_allclose(ages, t[ks] - (a - DT), atol=1e-9)  # frozen at the last one
        if ks[-1] + 1 < len(out):
            assert out[ks[-1] + 1].master_valid and out[ks[-1] + 1].master_age == 0.0
    assert min(a for _, a, _ in eps) >= 0.5  # nothing before `start`


def test_force_spikes_in_the_readings_only():
    A = 20.0
    w, dev, out, truth = run(f"spike:{A}:0.2", 5000, seed=5)
    dh = np.array([np.linalg.norm(st.hand_force - tr.hand_force) for st, tr in zip(out, truth)])
    dc = np.array([np.linalg.norm(st.contact_force - tr.contact_force)
                   for st, tr in zip(out, truth)])
    spikes = [e for e in w.episodes if e[0] == "spike"]
    assert len(spikes) > 10
    on = dh > 1e-9
    assert on.sum() == SPIKE_TICKS * len(spikes)
    np.testing.assert_allclose(dh[on], A)
    np.testing.assert_allclose(dc[on], A)
    assert np.all(dc[~on] < 1e-12)
    # physics is not pushed: the device got exactly the forces the hand applied
    np.testing.assert_allclose(np.array(dev.applied), np.tile([0.5, -0.25, 1.0], (5000, 1)))


def test_letgo_zeroes_the_hand_force():
    dur = 1.5
    w, dev, out, truth = run(f"letgo:{dur}:3", 8000, seed=6)
    eps = [e for e in w.episodes if e[0] == "letgo"]
    assert len(eps) >= 1
    applied = np.array(dev.applied)
    t = np.array([st.t for st in out])
    inside = np.zeros(len(t), bool)
    for _, a, b in eps:
        assert b - a == pytest.approx(dur)
        inside |= (t >= a - 1e-9) & (t < b - 1e-9)
    assert inside.sum() >= 1400
    assert np.all(applied[inside] == 0)
    np.testing.assert_array_equal(applied[~inside], np.tile([0.5, -0.25, 1.0], ((~inside).sum(), 1)))
    for k in np.flatnonzero(inside):
        assert np.all(out[k].hand_force == 0) and "letgo" in out[k].faults


def test_seeded_and_reproducible():
    spec = "dropout:0.1,nan:0.05,stale:0.1:0.5,delay:0.02,jitter:0.01,spike:5,letgo:0.3:1"
    a = run(spec, 2000, seed=7)
    b = run(spec, 2000, seed=7)
    c = run(spec, 2000, seed=8)
    pa = np.array([st.master_pos for st in a[2]])
    pb = np.array([st.master_pos for st in b[2]])
    pc = np.array([st.master_pos for st in c[2]])
    np.testing.assert_array_equal(pa, pb)
    assert a[0].episodes == b[0].episodes
    assert not np.array_equal(pa, pc, equal_nan=True)


def test_parser():
    assert parse_fault("dropout:0.05") == {"dropout": 0.05}
    assert parse_fault(" Stale : 0.2 : 3 ") == {"stale": 0.2, "stale_every": 3.0}
    c = parse_faults("dropout:0.05,delay:0.05, jitter:0.01")
    assert (c.dropout, c.delay, c.jitter) == (0.05, 0.05, 0.01)
    c = parse_faults(["spike:20", "letgo:1.5"])
    assert c.spike == 20 and c.letgo == 1.5 and c.active == ("spike", "letgo")
    assert parse_faults(c.describe()) == c
    assert parse_faults(None) == FaultConfig() == parse_faults("")


@pytest.mark.parametrize("spec, words", [
    ("dropout", "missing value"), ("dropout:", "missing value"), ("drop:0.1", "unknown kind"),
    ("dropout:abc", "must be a number"), ("dropout:1.5", "[0, 0.999]"),
    ("delay:-0.01", "[0, 1]"), ("spike:nan", "[0, 1000]"), ("delay:0.1:2", "too many"),
    ("stale:0.2:0", "'every'"), ("stale:0.2:1:2", "too many"), ("letgo:inf", "[0, 60]")])
def test_parser_errors_name_the_spec(spec, words):
    with pytest.raises(ValueError) as e:
        parse_faults(spec)
    assert repr(spec.strip()) in str(e.value) and words in str(e.value)


def test_parser_rejects_duplicates_and_non_strings():
    with pytest.raises(ValueError, match="given twice"):
        parse_faults("delay:0.1,delay:0.2")
    with pytest.raises(ValueError, match="must be a string"):
        parse_faults([0.1])


def test_wraps_the_mujoco_rig():
    from liveteach.sim.rig import SimulatedRig
    rig = SimulatedRig()
    w = FaultyDevices(rig, "dropout:0.2,delay:0.01", rng=0)
    w.set_cap(2, True)  # delegated
    assert rig.blocked == {2}
    for _ in range(100):
        st = w.read()
        w.command(np.zeros(3), np.zeros(3))
        w.apply_hand_force(np.array([0.0, 0.1, 0.0]))
        w.step()
    assert w.time == pytest.approx(0.1)
    assert st.master_age >= 0.01 - 1e-9 and isinstance(st, FaultyState)
    w.reset()
    assert w.read().t == 0.0 and w.read().master_valid is False  # delayed again after reset


def test_wired_loop_on_the_rig_hands_back_without_a_jump():
    """The wiring the scenario is meant to use, on the MuJoCo rig: faults in, safety laws out.
    The hand moves the handle up and down (DAD gives it authority on y), the master goes stale
    for 0.3 s now and then, 2 % of the samples are NaN."""
    from liveteach.control.authority import DynamicAuthority
    from liveteach.control.safety import HoldLast, MasterWatchdog, SafeCommand, limit_force
    from liveteach.sim.rig import SLAVE_WORKSPACE, SLAVE_Y_RANGE, SimulatedRig
    rig = SimulatedRig()
    dev = FaultyDevices(rig, "stale:0.3:0.6,nan:0.02", rng=0)
    lo = np.array([-SLAVE_WORKSPACE[0] / 2, SLAVE_Y_RANGE[0], -SLAVE_WORKSPACE[2] / 2])
    safe = SafeCommand(lo, -lo * [1, 0, 1] + [0, SLAVE_Y_RANGE[1], 0],
                       MasterWatchdog(timeout=0.05))
    auth = DynamicAuthority(enabled=[False, True, False], dt=DT, n_max=1.5)
    x0 = rig.read().slave_pos.copy()
    hold = HoldLast(x0)
    V, G, clear, stale, X = [], [], [], [], []
    for k in range(4000):
        st = dev.read()
        x = hold(st.slave_pos)
        v_a = np.clip(10 * (x0 - x), -0.025, 0.025)  # the agent holds the start position
        ok = st.master_valid
        gamma = auth.update(st.hand_force if ok else np.zeros(3),
                            st.master_vel if ok else np.zeros(3))
        v = safe(gamma, st.master_vel, v_a, x, st.master_age, ok)
        dev.command(v, limit_force(np.zeros(3)))
        tr = dev.truth
        target = 0.02 * math.sin(2 * math.pi * tr.t)
        dev.apply_hand_force([0.0, 4.0 * (target - tr.master_pos[1]) - 0.2 * tr.master_vel[1], 0.0])
        dev.step()
        V.append(v)
        G.append(safe.gamma[1])
        clear.append(safe.clear)
        stale.append("stale" in st.faults)
        X.append(rig.read().slave_pos.copy())
    V, G, clear, stale, X = map(np.array, (V, G, clear, stale, X))
    dv = np.linalg.norm(np.diff(V, axis=0), axis=1)
    bound = safe.jump_bound(d_gamma_max=0.004, d_agent_max=10 * 0.5 * DT)
    assert dv.max() <= bound
    assert G.max() > 0.7  # the operator did get authority
    eps = [e for e in dev.episodes if e[0] == "stale"]
    assert len(eps) >= 2
    t = np.arange(len(G)) * DT
    for _, a, b in eps:
        late = (t >= a + 0.05 + 0.1 + 2e-3) & (t < b)  # timeout + full hand-back
        assert np.all(G[late] == 0.0)  # the agent alone
        assert not clear[(t >= a + 0.05 + 2e-3) & (t < b)].any()  # nothing to the learner
    assert np.all(X >= safe.lo) and np.all(X <= safe.hi)
    print(f"\nwired loop: max |dv| {dv.max() * 1e3:.2f} mm/s per tick (bound "
          f"{bound * 1e3:.1f}), {len(eps)} stale episodes, gamma max {G.max():.3f}")
