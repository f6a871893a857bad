"""Momentum observer: first-order convergence to the external torque, contact wrench estimate."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from liveteach.control.observer import MomentumObserver, contact_wrench
from liveteach.sim.arm import HOME, LWR4Arm

K_O = 50.0
DT = 0.001


def run(arm, n, push=None, qdot_cmd=None, gain=K_O):
    """Run the arm ``n`` ticks with an optional push; return residual history."""
    obs = MomentumObserver(7, gain, DT)
    obs.reset(arm.qvel, arm.mass_matrix())
    hist = []
    for k in range(n):
        arm.command_velocity(np.zeros(7) if qdot_cmd is None else qdot_cmd(k * DT))
        if push is not None:
            push(arm)
        arm.step()
        hist.append(obs.update(arm.qvel, arm.mass_matrix(), arm.last_tau, arm.last_bias))
    return np.array(hist)


def test_constant_force_at_end_effector_first_order():
    arm = LWR4Arm()
    f = np.array([6.0, -9.0, 4.0])
    tau_ext0 = arm.jacobian("link7").T @ f
    r = run(arm, 200, push=lambda a: a.apply_force("link7", f))
    # First order with gain K_O: r_k = (1 - (1 - K_O dt)^k) tau_ext (the arm barely yields).
    k = np.arange(1, 201)
    expected = (1 - (1 - K_O * DT) ** k)[:, None] * tau_ext0
    assert np.abs(r - expected).max() < 0.01 * np.abs(tau_ext0).max()
    # After one time constant: 63 %.
    assert np.linalg.norm(r[19]) / np.linalg.norm(tau_ext0) == pytest.approx(1 - np.exp(-1), abs=0.02)
    f_est = contact_wrench(r[-1], arm.jacobian("link7"))
    assert np.linalg.norm(f_est - f) < 0.05 * np.linalg.norm(f)
    assert np.linalg.norm(f_est - f) < 1e-3 * np.linalg.norm(f)  # in fact much closer


def test_constant_wrench_at_end_effector():
    arm = LWR4Arm()
    f, m = np.array([-5.0, 3.0, 8.0]), np.array([0.4, -0.3, 0.5])
    r = run(arm, 200, push=lambda a: a.apply_wrench("link7", f, m, a.ee_position()))
    w = contact_wrench(r[-1], arm.ee_jacobian())
    true = np.concatenate([f, m])
    assert np.linalg.norm(w - true) < 0.05 * np.linalg.norm(true)


def test_constant_force_at_elbow():
    arm = LWR4Arm()
    # A push along the upper arm gives no joint torque; push across it (the observable part).
    upper = arm.link_end("link3") - arm.link_end("link1")
    f = np.cross(upper, [0.0, 1.0, 0.0])
    f = 10.0 * f / np.linalg.norm(f) + np.array([0.0, 4.0, 0.0])
    f -= np.dot(f, upper) / np.dot(upper, upper) * upper
    r = run(arm, 200, push=lambda a: a.apply_force("link3", f))
    assert np.abs(r[-1, 3:]).max() < 1e-6 * np.abs(r[-1]).max()   # nothing beyond the elbow
    f_est = contact_wrench(r[-1], arm.jacobian("link3"))
    assert np.linalg.norm(f_est - f) < 0.05 * np.linalg.norm(f)
    # The component along the upper arm is unobservable and estimated as zero.
    f_along = f + 7.0 * upper / np.linalg.norm(upper)
    arm.reset(HOME)
    r2 = run(arm, 200, push=lambda a: a.apply_force("link3", f_along))
    assert np.linalg.norm(contact_wrench(r2[-1], arm.jacobian("link3")) - f) < 0.05 * np.linalg.norm(f)


def test_zero_when_nothing_touches_moving_robot():
    arm = LWR4Arm()
    cmd = lambda t: 0.6 * np.sin(2.0 * t + np.arange(7))
    r = run(arm, 1500, qdot_cmd=cmd)
    assert np.abs(arm.qvel).max() > 0.3
    assert np.abs(r).max() < 1e-8


def test_moving_robot_with_constant_force():
    arm = LWR4Arm()
    f = np.array([0.0, 10.0, -5.0])
    cmd = lambda t: 0.2 * np.sin(1.5 * t + np.arange(7))
    r = run(arm, 300, push=lambda a: a.apply_force("link7", f), qdot_cmd=cmd)
    f_est = contact_wrench(r[-1], arm.jacobian("link7"))
    assert np.linalg.norm(f_est - f) < 0.05 * np.linalg.norm(f)


@settings(max_examples=25, deadline=None)
@given(st.floats(5.0, 500.0), st.integers(0, 10_000))
def test_discrete_first_order_on_synthetic_system(gain, seed):
    """A 2-DOF system with configuration-dependent inertia, integrated by semi-implicit Euler."""
    rng = np.random.default_rng(seed)
    dt = 0.001
    tau_ext = rng.normal(0, 3, 2)
    q, qd = rng.normal(0, 1, 2), rng.normal(0, 1, 2)

    def M(q):
        return np.array([[2.0 + np.cos(q[1]), 0.3 + 0.5 * np.cos(q[1])],
                         [0.3 + 0.5 * np.cos(q[1]), 0.8]])

    def bias(q, qd):
        return np.array([np.sin(q[0]) * 3 + qd[1] ** 2 * 0.2, np.cos(q[1]) + 0.1 * qd[0] * qd[1]])

    obs = MomentumObserver(2, gain, dt)
    obs.reset(qd, M(q))
    r_expected = np.zeros(2)
    for k in range(200):
        tau = np.array([np.sin(k * 0.01), 0.5 * np.cos(k * 0.02)])
        b = bias(q, qd)
        qd = qd + dt * np.linalg.solve(M(q), tau + tau_ext - b)
        q = q + dt * qd
        r = obs.update(qd, M(q), tau, b)
        r_expected = (1 - gain * dt) * r_expected + gain * dt * tau_ext
    np.testing.assert_allclose(r, r_expected, atol=1e-9)


def test_bad_input():
    with pytest.raises(ValueError, match="gain"):
        MomentumObserver(7, 1000.0, 0.001)
    with pytest.raises(ValueError, match="gain"):
        MomentumObserver(7, -1.0)
    obs = MomentumObserver(7, 50.0)
    with pytest.raises(ValueError, match="reset"):
        obs.update(np.zeros(7), np.eye(7), np.zeros(7), np.zeros(7))
    obs.reset(np.zeros(7), np.eye(7))
    with pytest.raises(ValueError, match="M must"):
        obs.update(np.zeros(7), np.eye(6), np.zeros(7), np.zeros(7))
    with pytest.raises(ValueError, match="tau"):
        obs.update(np.zeros(7), np.eye(7), np.zeros(6), np.zeros(7))
    with pytest.raises(ValueError, match="rows"):
        contact_wrench(np.zeros(7), np.zeros((4, 7)))
    with pytest.raises(ValueError, match="residual"):
        contact_wrench(np.zeros(6), np.zeros((3, 7)))
