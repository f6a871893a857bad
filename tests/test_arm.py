"""The LWR4 world: kinematics, dynamics and limits checked against independent computations."""
import mujoco
import numpy as np
import pytest

from liveteach.sim.arm import (HOME, JOINT_LIMITS, LINK_NAMES, TORQUE_LIMITS, LWR4Arm, Obstacle,
                               build_mjcf)


def rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    x, y, z = axis
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=float)
    return np.eye(3) + s * K + (1 - c) * K @ K


def fk_flange(q):
    """Independent forward kinematics from the published offsets (base plate 0.02 m)."""
    axes = [(0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1)]
    offs = [0.02, 0.3105, 0.2, 0.2, 0.2, 0.19, 0.0]
    R, p = np.eye(3), np.zeros(3)
    for i in range(7):
        p = p + R @ np.array([0, 0, offs[i]])
        R = R @ rot(axes[i], q[i])
    return p + R @ np.array([0, 0, 0.078]), R


def test_model_constants():
    arm = LWR4Arm()
    m = arm.model
    assert m.opt.timestep == pytest.approx(0.001)
    assert m.body_mass.sum() == pytest.approx(16.0)
    assert np.all((m.body_mass[1:] >= 0.8) & (m.body_mass[1:] <= 4.0))
    np.testing.assert_allclose(m.jnt_range[:, 1], np.deg2rad([170, 120, 170, 120, 170, 120, 170]))
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], TORQUE_LIMITS)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_forward_kinematics_and_jacobian(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-0.8, 0.8, 7) * JOINT_LIMITS
    arm = LWR4Arm(q0=q)
    p, R = fk_flange(q)
    np.testing.assert_allclose(arm.ee_position(), p, atol=1e-12)
    np.testing.assert_allclose(arm.ee_rotation(), R, atol=1e-12)
    # Jacobian against central finite differences of the independent kinematics.
    J = arm.ee_jacobian()
    eps = 1e-6
    Jn = np.column_stack([(fk_flange(q + eps * e)[0] - fk_flange(q - eps * e)[0]) / (2 * eps)
                          for e in np.eye(7)])
    np.testing.assert_allclose(J[:3], Jn, atol=1e-8)
    # Angular rows: R_dot R^T = [w]x
    for i, e in enumerate(np.eye(7)):
        dR = (fk_flange(q + eps * e)[1] - fk_flange(q - eps * e)[1]) / (2 * eps)
        W = dR @ R.T
        np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], J[3:, i], atol=1e-8)
    assert np.linalg.norm(fk_flange(np.zeros(7))[0] - [0, 0, 0.02 + 0.3105 + 0.4 + 0.39 + 0.078]) < 1e-12


def test_gravity_bias_is_gradient_of_potential_energy():
    q = HOME + 0.1
    arm = LWR4Arm(q0=q)
    g = arm.gravity_torques()
    np.testing.assert_allclose(arm.bias_forces(), g, atol=1e-12)   # at rest: bias = gravity

    def V(qq):
        a = LWR4Arm(q0=qq)
        return 9.81 * float(a.model.body_mass @ a.data.xipos[:, 2])
    eps = 1e-6
    dV = np.array([(V(q + eps * e) - V(q - eps * e)) / (2 * eps) for e in np.eye(7)])
    np.testing.assert_allclose(g, dV, atol=1e-6)


def test_mass_matrix_is_kinetic_energy_hessian():
    arm = LWR4Arm(q0=HOME + 0.2)
    M = arm.mass_matrix()
    np.testing.assert_allclose(M, M.T, atol=1e-14)
    assert np.linalg.eigvalsh(M).min() > 0
    # Independent: sum over bodies m Jv^T Jv + Jw^T R I R^T Jw + armature.
    m, d = arm.model, arm.data
    Mi = np.diag(m.dof_armature.copy())
    jp, jr = np.zeros((3, 7)), np.zeros((3, 7))
    for b in range(1, m.nbody):
        mujoco.mj_jacBodyCom(m, d, jp, jr, b)
        R = d.ximat[b].reshape(3, 3)
        Mi += m.body_mass[b] * jp.T @ jp + jr.T @ R @ np.diag(m.body_inertia[b]) @ R.T @ jr
    np.testing.assert_allclose(M, Mi, atol=1e-10)


def test_gravity_compensation_holds_and_velocity_loop_tracks():
    arm = LWR4Arm()
    arm.command_velocity(np.zeros(7))
    arm.step(1000)
    assert np.abs(arm.q - HOME).max() < 1e-9
    cmd = np.deg2rad([10, -8, 12, 6, -15, 10, 20])
    arm.command_velocity(cmd)
    arm.step(800)
    assert np.abs(arm.qvel - cmd).max() < 1e-5


def test_push_enters_dynamics_as_jacobian_transpose():
    arm = LWR4Arm()
    f = np.array([3.0, -4.0, 5.0])
    for link in ("link7", "link3"):
        arm.reset(HOME)
        J = arm.jacobian(link)
        M = arm.mass_matrix()
        arm.apply_force(link, f)
        arm.command_velocity(np.zeros(7))
        arm.step()
        qacc = arm.data.qacc.copy()
        expected = np.linalg.solve(M, arm.last_tau + J.T @ f - arm.last_bias)
        np.testing.assert_allclose(qacc, expected, atol=1e-9)


def test_torque_limits_clip_commands():
    arm = LWR4Arm()
    arm.command_velocity(np.full(7, 50.0))  # absurd, torque must saturate
    arm.step(5)
    assert np.all(np.abs(arm.last_tau) <= np.asarray(TORQUE_LIMITS) + 1e-9)
    assert np.any(np.isclose(np.abs(arm.last_tau), TORQUE_LIMITS))


def test_obstacle_distance_matches_geometry():
    ob = Obstacle("ball", "sphere", (0.35, 0.15, 0.6), (0.05,))
    arm = LWR4Arm(obstacles=[ob])
    a = arm.data.xpos[arm.model.body("link3").id]
    b = arm.link_end("link3")
    c = np.array(ob.pos)
    s = np.clip(np.dot(c - a, b - a) / np.dot(b - a, b - a), 0, 1)
    expected = np.linalg.norm(a + s * (b - a) - c) - 0.06 - 0.05
    assert arm.distance_to_obstacle("ball") == pytest.approx(expected, abs=1e-9)
    assert "ball" in build_mjcf((ob,))


def test_bad_input():
    with pytest.raises(ValueError, match="joint 2"):
        LWR4Arm(q0=np.deg2rad([0, 130, 0, 0, 0, 0, 0]))
    arm = LWR4Arm()
    with pytest.raises(ValueError, match="link9"):
        arm.jacobian("link9")
    with pytest.raises(ValueError, match="link0"):
        arm.apply_force("link0", [1, 0, 0])
    with pytest.raises(ValueError, match="kind"):
        Obstacle("x", "cone", (0, 0, 0), (0.1,))
    with pytest.raises(ValueError, match="unique"):
        LWR4Arm(obstacles=[Obstacle("x", "sphere", (0, 0, 1), (0.1,))] * 2)
    with pytest.raises(ValueError, match="qdot_ref"):
        arm.command_velocity([1.0, 2.0])
    assert LINK_NAMES[-1] == "link7"
