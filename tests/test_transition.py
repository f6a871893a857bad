"""Task Transition Control: damped pseudo-inverse, prioritized solution, barycentric blending."""
import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given, settings, strategies as st

from liveteach.control.transition import (Task, TaskTransitionController, critically_damped_step,
                                          damped_pinv, prioritized_solution)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 6))
def test_damped_pinv_exact_when_well_conditioned(seed, m):
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.normal(size=(m, m)))
    V, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    s = rng.uniform(0.2, 3.0, m)
    A = U @ np.diag(s) @ V[:m]
    np.testing.assert_allclose(damped_pinv(A, 0.05, 0.1), np.linalg.pinv(A), atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 7), st.integers(1, 7),
       st.floats(0.0, 0.2), st.floats(0.01, 0.5))
def test_damped_pinv_equals_its_array_formula_bit_for_bit(seed, m, n, damping, extra):
    """The per-singular-value loop on floats gives exactly the array form's result (small and
    zero singular values included: some under the threshold, one exactly 0 when m, n > 1)."""
    threshold = damping + extra
    rng = np.random.default_rng(seed)
    k = min(m, n)
    U, _ = np.linalg.qr(rng.normal(size=(m, m)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    sv = rng.uniform(0.0, 2 * threshold, k)
    if k > 1:
        sv[-1] = 0.0
    A = U[:, :k] @ np.diag(sv) @ V[:k]
    Uu, s, Vt = np.linalg.svd(A, full_matrices=False)
    lam2 = np.where(s < threshold, damping ** 2 * (1.0 - (s / threshold) ** 2), 0.0)
    expected = (Vt.T * (s / np.maximum(s * s + lam2, 1e-300))) @ Uu.T
    assert np.array_equal(damped_pinv(A, damping, threshold), expected)


def test_damped_pinv_bounded_and_continuous_through_singularity():
    U, V = np.eye(3), np.eye(7)[:3]
    gains = []
    for s3 in np.linspace(0.0, 0.2, 2001):
        A = U @ np.diag([1.0, 0.5, s3]) @ V
        P = damped_pinv(A, 0.05, 0.1)
        gains.append(P[2, 2])
    gains = np.array(gains)
    assert gains[0] == 0.0
    assert gains.max() <= 1 / (2 * 0.05) * 1.2          # bounded near the singularity
    assert np.abs(np.diff(gains)).max() < 0.1             # no jump on a 1e-4 grid
    np.testing.assert_allclose(gains[-1], 1 / 0.2)        # exact above the threshold


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_prioritized_solution_against_constrained_least_squares(seed):
    rng = np.random.default_rng(seed)
    J1, x1 = rng.normal(size=(3, 7)), rng.normal(size=3)
    J2, x2 = rng.normal(size=(6, 7)), rng.normal(size=6)   # conflicts with the first task
    assume(np.linalg.svd(J1, compute_uv=False).min() >= 0.2)
    N = scipy.linalg.null_space(J1)
    assume(np.linalg.svd(J2 @ N, compute_uv=False).min() >= 0.2)
    qd = prioritized_solution([(J1, x1), (J2, x2)], 7)
    np.testing.assert_allclose(J1 @ qd, x1, atol=1e-10)             # first task exact
    q1 = np.linalg.pinv(J1) @ x1
    np.testing.assert_allclose(J1 @ (qd - q1), 0.0, atol=1e-10)      # second only in null space
    # Independent: min ||J2 qd - x2|| over {q1 + N z}, then minimum norm.
    z, *_ = np.linalg.lstsq(J2 @ N, x2 - J2 @ q1, rcond=None)
    np.testing.assert_allclose(qd, q1 + N @ z, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_shared_leading_tasks_are_solved_once_with_the_same_numbers(seed):
    """``memo``: definitions of one tick that start with the same tasks reuse their solution;
    every definition's result is the one it gets alone, bit for bit (in any order of calls)."""
    rng = np.random.default_rng(seed)
    tasks = {n: (rng.normal(size=(m, 7)), rng.normal(size=m))
             for n, m in (("ee", 6), ("elbow", 3), ("interaction", 3))}
    defs = [("ee", "elbow"), ("ee",), ("ee", "interaction"), ("interaction", "ee"),
            ("ee", "elbow", "interaction")]
    memo, calls = {}, []
    import liveteach.control.transition as tr
    real = tr.damped_pinv
    try:
        tr.damped_pinv = lambda *a: calls.append(1) or real(*a)
        shared = [prioritized_solution([tasks[n] for n in d], 7, names=d, memo=memo) for d in defs]
    finally:
        tr.damped_pinv = real
    for d, got in zip(defs, shared):
        assert np.array_equal(got, prioritized_solution([tasks[n] for n in d], 7)), d
    # ee, elbow below it; nothing; interaction below ee; interaction, ee below it; interaction
    # below ee and elbow
    assert len(calls) == 6


def test_compatible_tasks_both_exact():
    rng = np.random.default_rng(3)
    J1, J2 = rng.normal(size=(3, 7)), rng.normal(size=(3, 7))
    x1, x2 = rng.normal(size=3), rng.normal(size=3)
    qd = prioritized_solution([(J1, x1), (J2, x2)], 7)
    np.testing.assert_allclose(J1 @ qd, x1, atol=1e-10)
    np.testing.assert_allclose(J2 @ qd, x2, atol=1e-10)


def test_critically_damped_step_matches_matrix_exponential():
    omega, dt = 12.0, 0.01
    A = np.array([[0.0, 1.0], [-omega ** 2, -2 * omega]])
    x, v, target = 0.3, -1.2, 1.0
    y = scipy.linalg.expm(A * dt) @ np.array([x - target, v])
    xn, vn = critically_damped_step(x, v, target, omega, dt)
    np.testing.assert_allclose([xn - target, vn], y, atol=1e-12)


def _fixed_tasks(seed=0):
    rng = np.random.default_rng(seed)
    return {"ee": Task(rng.normal(size=(6, 7)), rng.normal(size=6)),
            "interaction": Task(rng.normal(size=(3, 7)), 2 * rng.normal(size=3))}


def test_single_switch_moves_without_overshoot():
    ttc = TaskTransitionController(7, 3.0, 6.0, 1.0, omega=10.0, qdot_max=np.full(7, 3.0))
    tasks = _fixed_tasks()
    W = np.array([ttc.step(tasks, 4.0) is not None and ttc.weights.copy() for _ in range(2000)])
    assert ttc.level == 1
    assert np.all(np.diff(W[:, 0]) <= 1e-15) and np.all(np.diff(W[:, 1]) >= -1e-15)
    assert W[:, 1].max() <= 1.0 + 1e-15
    assert W[-1, 1] > 0.999999
    # Critically damped: lambda_1(t) = 1 - (1 + omega t) exp(-omega t), t = k dt (k = 1, 2, ...)
    t = np.arange(1, 2001) * 0.001
    np.testing.assert_allclose(W[:, 1], 1 - (1 + 10 * t) * np.exp(-10 * t), atol=1e-12)


@settings(max_examples=12, deadline=None)  # up to 8,000 controller steps per example
@given(st.lists(st.floats(0.0, 10.0), min_size=5, max_size=40), st.integers(1, 200))
def test_coordinates_stay_on_simplex_and_jumps_bounded(forces, hold):
    """Any sequence of triggers: lambda on the simplex, per-tick command change within the bound."""
    ttc = TaskTransitionController(7, 3.0, 6.0, 1.0, omega=20.0, qdot_max=np.full(7, 2.0))
    tasks = _fixed_tasks(1)
    prev = None
    for f in forces:
        for _ in range(hold):
            qd = ttc.step(tasks, f)
            lam = ttc.weights
            assert np.all(lam >= 0.0) and abs(lam.sum() - 1.0) < 1e-12
            assert np.all(np.abs(qd) <= 2.0 + 1e-12)
            if prev is not None:
                assert np.abs(qd - prev).max() <= ttc.jump_bound() + 1e-12
            prev = qd


def test_triggers_and_hysteresis():
    ttc = TaskTransitionController(7, 3.0, 6.0, 1.0)
    seq = [(0.0, 0), (3.5, 1), (2.5, 1), (1.9, 0), (6.5, 2), (5.5, 2), (4.9, 1), (7.0, 2),
           (1.0, 0), (4.0, 1)]
    for f, level in seq:
        assert ttc.trigger(f) == level, f


def test_interaction_first_then_null_space_on_an_arm_like_stack():
    """With the interaction task first it is met exactly; the ee task gets only the rest."""
    tasks = _fixed_tasks(2)
    ttc = TaskTransitionController(7, 3.0, 6.0, 1.0, omega=50.0)
    for _ in range(2000):
        qd = ttc.step(tasks, 10.0)
    J, v = tasks["interaction"].jacobian, tasks["interaction"].velocity
    np.testing.assert_allclose(J @ qd, v, atol=1e-9)
    for _ in range(2000):
        qd = ttc.step(tasks, 0.0)
    np.testing.assert_allclose(tasks["ee"].jacobian @ qd, tasks["ee"].velocity, atol=1e-9)


def test_velocity_bounded_near_kinematic_singularity():
    ttc = TaskTransitionController(7, 3.0, 6.0, 1.0, qdot_max=np.full(7, 2.0))
    rng = np.random.default_rng(4)
    V, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    prev = None
    for s in np.linspace(0.3, 0.0, 300):
        J = np.diag([1.0, 0.8, 0.6, 0.5, 0.4, s]) @ V[:6]
        qd = ttc.step({"ee": Task(J, np.ones(6) * 0.2), "interaction": Task(np.zeros((3, 7)),
                                                                            np.zeros(3))}, 0.0)
        assert np.abs(qd).max() <= 2.0 + 1e-12
        if prev is not None:
            assert np.abs(qd - prev).max() < 0.2
        prev = qd


def test_joint_limit_damper():
    lim = np.full(7, 1.0)
    ttc = TaskTransitionController(7, 3.0, 6.0, 1.0, q_limits=(-lim, lim), limit_margin=0.1,
                                   limit_gain=10.0)
    J = np.eye(7)[:6]
    q = np.zeros(7)
    q[0] = 0.95                                   # inside the margin: must move back
    qd = ttc.step({"ee": Task(J, np.full(6, 1.0)), "interaction": Task(np.zeros((3, 7)),
                                                                         np.zeros(3))}, 0.0, q)
    assert qd[0] == pytest.approx(10.0 * (0.9 - 0.95))
    assert qd[1] == pytest.approx(1.0)


def test_bad_input():
    with pytest.raises(ValueError, match="f_M"):
        TaskTransitionController(7, 5.0, 5.0)
    with pytest.raises(ValueError, match="f_M"):
        TaskTransitionController(7, 5.0, 2.0)
    with pytest.raises(ValueError, match="hysteresis"):
        TaskTransitionController(7, 2.0, 5.0, hysteresis=2.0)
    with pytest.raises(ValueError, match="definitions"):
        TaskTransitionController(7, 2.0, 5.0, definitions={"free": ("ee",)})
    ttc = TaskTransitionController(7, 2.0, 5.0)
    tasks = _fixed_tasks()
    bad = dict(tasks, interaction=Task(np.zeros((3, 6)), np.zeros(3)))
    with pytest.raises(ValueError, match="'interaction'.*shape"):
        ttc.step(bad, 0.0)
    bad = dict(tasks, ee=Task(np.zeros((6, 7)), np.zeros(3)))
    with pytest.raises(ValueError, match="'ee'.*velocity"):
        ttc.step(bad, 0.0)
    with pytest.raises(ValueError, match="'interaction'"):
        ttc.step({"ee": tasks["ee"]}, 0.0)
    with pytest.raises(ValueError, match="force_norm"):
        ttc.step(tasks, -1.0)
    with pytest.raises(ValueError, match="damping"):
        damped_pinv(np.eye(3), 0.2, 0.1)


def test_on_the_arm_ee_exact_and_joint_limits_respected():
    """LWR4 Jacobians: the 6-D end-effector task is met exactly with an elbow task below it;
    a task driving joint 1 past its limit stops at the damper's margin."""
    from liveteach.sim.arm import JOINT_LIMITS, VELOCITY_LIMITS, LWR4Arm
    arm = LWR4Arm()
    J_ee, J_el = arm.ee_jacobian(), arm.jacobian("link3")
    v_ee, v_el = np.array([0.05, -0.02, 0.03, 0.1, 0.0, -0.1]), np.array([0.0, 0.1, 0.0])
    qd = prioritized_solution([(J_ee, v_ee), (J_el, v_el)], 7)
    np.testing.assert_allclose(J_ee @ qd, v_ee, atol=1e-12)
    assert np.dot(J_el @ qd, v_el) > 0          # the elbow moves the wanted way in the null space

    ttc = TaskTransitionController(7, 3.0, 6.0, 1.0, definitions={
        "free": ("j1",), "low": ("j1",), "high": ("j1",)}, qdot_max=0.9 * VELOCITY_LIMITS,
        q_limits=(-JOINT_LIMITS, JOINT_LIMITS))
    task = Task(np.eye(7)[:1], np.array([1.5]))
    q_max = -np.inf
    for _ in range(3000):
        arm.command_velocity(ttc.step({"j1": task}, 0.0, arm.q))
        arm.step()
        q_max = max(q_max, arm.q[0])
    assert q_max < JOINT_LIMITS[0]
    assert q_max == pytest.approx(JOINT_LIMITS[0] - np.deg2rad(5.0), abs=np.deg2rad(0.5))
