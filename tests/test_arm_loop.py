"""The arm loop (runtime/arm.py) on the device seam (devices.ArmDevice): it runs on a device that
has nothing but the protocol (a linear arm in numpy, no MuJoCo), and the simulated person's side
(sim/arm.ArmWithHand) keeps the ground truth."""
import numpy as np
import pytest

from liveteach.devices import ArmState
from liveteach.runtime.arm import ArmLoop, ControlGains, Reference
from liveteach.runtime.loop import SimClock
from liveteach.sim.arm import HOME, ArmWithHand, Hand, LWR4Arm

DT = 0.001


class LinearArm:
    """A 7-DOF arm whose points are linear in q (``x = A q + x0``), with unit inertia and joints
    that take the commanded velocity in one tick; an external force ``f`` on the end effector
    adds ``A^T f dt`` to the joint velocities. The torque it reports is the one that made the
    commanded change, ``(qdot_cmd - qdot) / dt``, so the only momentum the motors do not explain is
    the external force's: a momentum observer must find ``A^T f``. Only the ArmDevice protocol."""

    n_dof = 7
    joint_limits = np.full(7, 3.0)
    velocity_limits = np.full(7, 2.0)

    def __init__(self, seed=0, force=np.zeros(3)):
        rng = np.random.default_rng(seed)
        self.A = rng.normal(size=(3, 7))          # end effector (link7), linear rows
        self.B = rng.normal(size=(3, 7))          # end effector, angular rows
        self.C = rng.normal(size=(3, 7))          # elbow (link3)
        self.q = np.zeros(7)
        self.qdot = np.zeros(7)
        self.tau = np.zeros(7)
        self.cmd = np.zeros(7)
        self.force = np.asarray(force, dtype=float)
        self.t = 0.0
        self.calls = set()

    def read(self):
        self.calls.add("read")
        return ArmState(self.t, self.q.copy(), self.qdot.copy(), self.tau.copy(), np.zeros(7))

    def mass_matrix(self):
        return np.eye(7)

    def _J(self, link):
        if link not in ("link7", "link3"):
            raise ValueError(f"contact link {link!r} does not exist")
        return self.A if link == "link7" else self.C

    def jacobian(self, link):
        return self._J(link).copy()

    def link_end(self, link):
        return self._J(link) @ self.q

    def ee_position(self):
        return self.A @ self.q

    def ee_rotation(self):
        return np.eye(3)

    def ee_jacobian(self):
        return np.vstack([self.A, self.B])

    def command(self, qdot):
        self.calls.add("command")
        self.cmd = np.array(qdot, dtype=float)

    def step(self):
        self.calls.add("step")
        self.tau = (self.cmd - self.qdot) / DT
        self.qdot = self.cmd + self.A.T @ self.force * DT
        self.q = self.q + self.qdot * DT
        self.t += DT


def test_the_loop_needs_only_the_protocol_and_reaches_its_reference():
    arm = LinearArm()
    goal = np.array([0.02, -0.01, 0.015])
    t = np.linspace(0.0, 0.5, 51)
    ref = Reference(t, np.outer(np.clip(t / 0.5, 0, 1), goal))
    log = ArmLoop(arm, 1.0, ee_ref=ref).run(SimClock(DT))
    assert {"read", "command", "step"} <= arm.calls
    assert len(log["t"]) == 100 and log["t"][1] == pytest.approx(0.01)
    np.testing.assert_allclose(log["ee"][-1], goal, atol=1e-4)
    np.testing.assert_allclose(arm.B @ arm.qdot, 0.0, atol=1e-6)   # orientation held
    assert log["level"].max() == 0                     # nobody pushes: the free definition
    np.testing.assert_allclose(log["force_est"], 0.0, atol=1e-6)
    assert log["tick_stats"].summary()["ticks"] == 1000
    assert log["max_qdot_jump"] <= log["jump_bound"]


def test_an_external_force_is_estimated_and_takes_the_first_priority():
    """The observer, contact force and trigger chain: a 10 N push (above f_M = 6 N) on the end
    effector is estimated to within its filter (gain 60 1/s: 63 % after 17 ms) and the interaction
    task goes first."""
    f = np.array([6.0, -8.0, 0.0])                     # 10 N
    arm = LinearArm(force=f)
    ref = Reference([0.0, 1.0], np.zeros((2, 3)))
    status = {}  # what a view's panel reads while the arm runs
    log = ArmLoop(arm, 0.6, ee_ref=ref, gains=ControlGains(), status=status).run(SimClock(DT))
    np.testing.assert_allclose(log["force_est"][-1], f, atol=0.05)
    assert log["level"][0] == 0 and log["level"][-1] == 2
    assert status == {"level": 2, "force": float(np.linalg.norm(log["force_est"][-1]))}
    assert log["weights"][-1, 2] > 0.99               # omega = 15 1/s: settled after ~0.5 s


def test_bad_input():
    arm = LinearArm()
    ref = Reference([0.0, 1.0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="link9"):
        ArmLoop(arm, 0.1, ee_ref=ref, contact_link="link9")
    with pytest.raises(ValueError, match="ee_ref"):
        ArmLoop(arm, 0.1)
    with pytest.raises(ValueError, match="mode"):
        ArmLoop(arm, 0.1, ee_ref=ref, mode="fly")
    with pytest.raises(ValueError, match="reanchor"):
        ArmLoop(arm, 0.1, ee_ref=ref, reanchor="spring")
    with pytest.raises(ValueError, match="period"):
        ArmLoop(arm, 0.1, ee_ref=ref).run(SimClock(0.002))


def test_arm_with_hand_keeps_the_true_force_the_loop_estimates():
    """The hand pushes before every step at time k dt; its forces are the ground truth, and the
    loop's estimate (the momentum observer on the MuJoCo arm) follows them."""
    arm = LWR4Arm(q0=HOME)
    target = arm.ee_position() + np.array([0.0, 0.0, 0.05])
    seen = []
    hand = Hand("link7", lambda t, x: seen.append(t) or target, seed=1)
    dev = ArmWithHand(arm, hand)
    ref = Reference([0.0, 1.0], np.tile(arm.ee_position(), (2, 1)))
    loop = ArmLoop(dev, 0.3, ee_ref=ref, contact_link="link7")
    log = loop.run(SimClock(DT))
    truth = dev.true_forces()
    assert truth.shape == (300, 3)
    np.testing.assert_allclose(seen, np.arange(300) * DT)          # one push per step, at k dt
    # From 50 ms on (3 time constants of the observer, gain 60 1/s) the estimate lags the true
    # force only by its filter: at most 1.7 N while the force falls from 25 N to 9 N at ~90 N/s
    # (90 N/s over 1/60 s = 1.5 N); the 50 mm it asks for pushes far above f_M: interaction first.
    true = truth[::10]
    err = np.linalg.norm(log["force_est"] - true, axis=1)
    assert np.linalg.norm(true, axis=1)[5:].min() > 8.0
    assert err[5:].max() < 1.7
    assert np.all(log["level"][1:] == 2)
    nobody = ArmWithHand(LWR4Arm(q0=HOME))
    ArmLoop(nobody, 0.01, ee_ref=ref).run(SimClock(DT))
    np.testing.assert_array_equal(nobody.true_forces(), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="link9"):
        ArmWithHand(LWR4Arm(), Hand("link9", lambda t, x: None))


def test_lwr4_reads_its_state():
    arm = LWR4Arm(q0=HOME)
    arm.command(np.full(7, 0.1))
    arm.step(5)
    s = arm.read()
    np.testing.assert_array_equal(s.q, arm.q)
    np.testing.assert_array_equal(s.qdot, arm.qvel)
    np.testing.assert_array_equal(s.tau, arm.last_tau)
    np.testing.assert_array_equal(s.bias, arm.last_bias)
    assert s.t == pytest.approx(0.005)
    s.q[:] = 0.0                                    # a copy: the arm is unchanged
    assert np.any(arm.q != 0.0)
