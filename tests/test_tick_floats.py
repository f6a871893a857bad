"""The control tick's laws computed on floats equal their numpy reference, bit for bit.

The tick runs on 3-vectors, where the agent, the coupling and the force limits work on Python
floats (numpy's per-call overhead costs more than the arithmetic). Each reference here is the
law written on arrays, as it was before; NaN and inf inputs included.
"""
import math

import numpy as np
from hypothesis import given, settings, strategies as st

from liveteach.control.agent import GMRAgent
from liveteach.control.coupling import KinestheticCoupling, coupling_force
from liveteach.control.safety import (MasterWatchdog, SafeCommand, limit_display_force,
                                     limit_force, limit_norm)

finite = st.floats(-10.0, 10.0, allow_nan=False)
anything = st.floats(allow_nan=True, allow_infinity=True, width=64)
vec3 = st.lists(finite, min_size=3, max_size=3)
vec3_any = st.lists(st.one_of(finite, anything), min_size=3, max_size=3)


class _Table:
    """A stand-in model: ``predict`` gives a smooth periodic reference per axis."""

    def __init__(self, a, b):
        self.a, self.b = a, b

    def predict(self, s):
        return self.a * np.sin(s) + self.b * np.cos(2 * s)


def _agent():
    return GMRAgent([_Table(0.01, 0.002), _Table(0.02, -0.003), _Table(-0.005, 0.001)],
                    grid=256)


def _reference_velocity(agent, s, ds_dt, x):
    """The agent's law on arrays: interpolation in the tables, feedback saturated."""
    u = (s % (2 * np.pi)) * (agent.n_grid / (2 * np.pi))
    j = min(int(u), agent.n_grid - 1)
    f = u - j
    r0, d0 = agent._ref[j], agent._dref[j]
    r = r0 + f * (agent._ref[j + 1] - r0)
    d = d0 + f * (agent._dref[j + 1] - d0)
    with np.errstate(all="ignore"):
        fb = agent.kp * (r - np.asarray(x, dtype=float))
    vm = agent.v_fb_max
    return d * ds_dt + np.minimum(np.maximum(fb, -vm), vm), r, d


@settings(max_examples=300, deadline=None)
@given(s=st.floats(-50.0, 50.0), ds_dt=st.floats(-2.0, 2.0), x=vec3_any)
def test_agent_velocity_equals_the_array_law(s, ds_dt, x):
    agent = _agent()
    v, r = agent.velocity(s, ds_dt, np.array(x))
    v_ref, r_ref, d_ref = _reference_velocity(agent, s, ds_dt, x)
    np.testing.assert_array_equal(v, v_ref)
    np.testing.assert_array_equal(r, r_ref)
    r2, d2 = agent.reference(s)
    np.testing.assert_array_equal(r2, r_ref)
    np.testing.assert_array_equal(d2, d_ref)


def test_agent_tables_follow_a_model_swap():
    agent = _agent()
    agent.set_model(1, _Table(0.05, 0.0))
    v, r = agent.velocity(1.0, 0.3, np.zeros(3))
    v_ref, r_ref, _ = _reference_velocity(agent, 1.0, 0.3, np.zeros(3))
    np.testing.assert_array_equal(v, v_ref)
    assert abs(r[1] - 0.05 * math.sin(1.0)) < 1e-5  # the new model's reference


@settings(max_examples=300, deadline=None)
@given(g=vec3_any, va=vec3_any, vo=vec3_any, fs=vec3_any,
       gain=st.floats(0.0, 100.0), enabled=st.booleans())
def test_coupling_equals_the_array_law(g, va, vo, fs, gain, enabled):
    args = [np.array(a) for a in (g, va, vo, fs)]
    f = KinestheticCoupling(gain, enabled)(*args)
    with np.errstate(all="ignore"):  # inf - inf and the like: NaN in both
        expected = coupling_force(*args, gain=gain, enabled=enabled)
        np.testing.assert_array_equal(f, expected)
        # lists and other shapes take the array law itself
        np.testing.assert_array_equal(KinestheticCoupling(gain, enabled)(g, va, vo, fs), f)


def _reference_limit_norm(v, limit):
    v = np.asarray(v, dtype=float)
    n = math.sqrt(float(v @ v))
    if not math.isfinite(n):
        return np.zeros_like(v)
    return v * (limit / n) if n > limit else v.copy()


@settings(max_examples=400, deadline=None)
@given(u=vec3, ulps=st.integers(-3000, 3000), limit=st.floats(0.01, 10.0))
def test_limit_norm_at_the_limit_equals_the_array_law(u, ulps, limit):
    n = math.sqrt(sum(x * x for x in u))
    if n == 0:
        return
    # vectors whose norm is within a few thousand ulps of the limit: where the floats and
    # numpy's dot may round differently, the norm must decide as before
    v = np.array(u) * (limit * (1.0 + ulps * 2.0 ** -52) / n)
    np.testing.assert_array_equal(limit_norm(v, limit), _reference_limit_norm(v, limit))


@settings(max_examples=300, deadline=None)
@given(f=vec3_any, clip=st.floats(0.1, 5.0), f_max=st.floats(0.1, 5.0))
def test_limit_display_force_equals_clip_then_limit(f, clip, f_max):
    f = np.array(f)
    with np.errstate(all="ignore"):
        expected = _reference_limit_norm(np.minimum(np.maximum(f, -clip), clip), f_max)
    np.testing.assert_array_equal(limit_display_force(f, clip, f_max), expected)
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(limit_force(np.minimum(np.maximum(f, -clip), clip), f_max),
                                      expected)


def test_limit_norm_examples():
    np.testing.assert_array_equal(limit_norm([3.0, 4.0, 0.0], 5.0), [3.0, 4.0, 0.0])
    np.testing.assert_allclose(limit_norm([3.0, 4.0, 0.0], 2.5), [1.5, 2.0, 0.0])
    np.testing.assert_array_equal(limit_norm([np.nan, 0.0, 0.0], 1.0), [0.0, 0.0, 0.0])


# ------------------------------------------------- three axes written out, other lengths generic
vecn_any = st.integers(1, 5).flatmap(
    lambda n: st.tuples(*[st.lists(st.one_of(finite, anything), min_size=n, max_size=n)] * 4))


@settings(max_examples=300, deadline=None)
@given(vecs=vecn_any, gain=st.floats(0.0, 100.0), enabled=st.booleans())
def test_coupling_on_any_length_equals_the_array_law(vecs, gain, enabled):
    args = [np.array(a) for a in vecs]
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(KinestheticCoupling(gain, enabled)(*args),
                                      coupling_force(*args, gain=gain, enabled=enabled))


@settings(max_examples=300, deadline=None)
@given(vecs=vecn_any, clip=st.floats(0.1, 5.0), f_max=st.floats(0.1, 5.0))
def test_limit_display_force_on_any_length_equals_clip_then_limit(vecs, clip, f_max):
    f = np.array(vecs[0])
    with np.errstate(all="ignore"):
        expected = _reference_limit_norm(np.minimum(np.maximum(f, -clip), clip), f_max)
    np.testing.assert_array_equal(limit_display_force(f, clip, f_max), expected)


@settings(max_examples=200, deadline=None)
@given(s=st.floats(-50.0, 50.0), ds_dt=st.floats(-2.0, 2.0), x=vec3_any)
def test_agent_on_two_axes_equals_the_array_law(s, ds_dt, x):
    agent = GMRAgent([_Table(0.01, 0.002), _Table(-0.005, 0.001)], grid=128)
    v, r = agent.velocity(s, ds_dt, np.array(x[:2]))
    v_ref, r_ref, _ = _reference_velocity(agent, s, ds_dt, x[:2])
    np.testing.assert_array_equal(v, v_ref)
    np.testing.assert_array_equal(r, r_ref)


def _twins():
    """Two equal safe commands of 3 axes, one of them advanced a few ticks."""
    lo, hi = np.array([-0.1, -0.035, -0.18]), np.array([0.1, 0.235, 0.18])
    return [SafeCommand(lo, hi, MasterWatchdog(dt=1e-3), v_max=0.5, a_max=10.0, margin=0.01)
            for _ in range(2)]


@settings(max_examples=400, deadline=None)
@given(steps=st.lists(st.tuples(vec3_any, vec3_any, vec3_any, st.lists(
    st.one_of(st.floats(-0.2, 0.3), anything), min_size=3, max_size=3),
    st.floats(0.0, 1.0), st.booleans()), min_size=1, max_size=6))
def test_safe_command_on_three_axes_equals_the_generic_law(steps):
    """The written-out three axes against the per-axis list law, over a few ticks (the held
    master velocity carries over), NaN and inf included."""
    a, b = _twins()
    for g, vm, va, x, c, valid in steps:
        args = [np.array(v) for v in (g, vm, va, x)]
        out3 = a._command3(*args, c, valid)
        outn = b._command_n(*args, c, valid)
        np.testing.assert_array_equal(out3, outn)
        np.testing.assert_array_equal(a.gamma, b.gamma)
        assert a._vm == b._vm


@settings(max_examples=200, deadline=None)
@given(steps=st.lists(st.tuples(vec3_any, vec3_any, vec3_any, st.lists(
    st.one_of(st.floats(-0.2, 0.3), anything), min_size=3, max_size=3),
    st.floats(0.0, 1.0), st.booleans()), min_size=1, max_size=6))
def test_safe_command_equals_the_laws_it_writes_out(steps):
    """SafeCommand's float laws against the array laws they restate: limit_norm (the master's
    target, its rate limit, the agent's velocity, the blend), authority.blend and
    workspace_clamp. The norms differ (math.hypot against sqrt of the dot product) in the last
    bit, so equal to 1e-12."""
    from liveteach.control.authority import blend
    from liveteach.control.safety import limit_norm, workspace_clamp
    safe = _twins()[0]
    vm = np.zeros(3)
    for g, v_m, v_a, x, c, valid in steps:
        g, v_m, v_a, x = (np.array(v, dtype=float) for v in (g, v_m, v_a, x))
        out = safe._command3(g, v_m, v_a, x, c, valid)
        with np.errstate(over="ignore", invalid="ignore"):  # 1e300 and inf are drawn on purpose
            if valid:
                vm = vm + limit_norm(limit_norm(v_m, safe.v_max) - vm, safe.a_max * safe.dt)
            va = limit_norm(np.where(np.isfinite(v_a), v_a, 0.0), safe.v_max)
            gam = np.where(np.isfinite(g), np.minimum(g, c), 0.0)
            v = limit_norm(blend(gam, vm, va * 1.0), safe.v_max)
            ref = workspace_clamp(x, v, safe.lo, safe.hi, safe.margin)
        np.testing.assert_allclose(safe.v_master, vm, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(safe.gamma, gam)
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-15)
