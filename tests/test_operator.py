"""The simulated operator: the task plan, the demonstration, supervision behaviour."""
import numpy as np
import pytest

from liveteach.models.gmm import GMM
from liveteach.scenarios import peg_in_hole as P
from liveteach.numerics.phase import min_jerk
from liveteach.sim.operator import (OperatorParams, PlanTrajectory, SimulatedOperator, TaskPlan,
                                    demonstrate)
from liveteach.sim.rig import HOLE_CENTERS, SimulatedRig

# one xdist worker for the module: its module-scoped runs are made once
pytestmark = pytest.mark.xdist_group("test_operator")

def test_min_jerk_profile():
    assert min_jerk(0.0) == (0.0, 0.0) and min_jerk(1.0)[0] == pytest.approx(1.0)
    f, df = min_jerk(0.5)
    assert f == pytest.approx(0.5) and df == pytest.approx(30 * 0.25 * 0.25)


def test_plan_is_continuous_and_visits_holes_clockwise():
    plan = TaskPlan()
    segs, period = plan.waypoints()
    assert period == pytest.approx(plan.period)
    traj = PlanTrajectory(segs, period)
    t = np.arange(0, period, 1e-3)
    pos = np.array([traj(x)[0] for x in t])
    assert np.max(np.abs(np.diff(pos, axis=0))) < 2e-4  # continuous at 1 kHz
    np.testing.assert_allclose(pos[0], pos[-1], atol=1e-6)  # starts and ends above hole 1
    # velocity is the derivative of position
    vel = np.array([traj(x)[1] for x in t])
    np.testing.assert_allclose(vel[1:-1], (pos[2:] - pos[:-2]) / 2e-3, atol=2e-3)
    # the insertions come in visiting order 1, 2, 3, 4
    down = pos[:, 1] < -0.005
    first = [np.flatnonzero(down & ((pos[:, 0] - cx) ** 2 + (pos[:, 2] - cz) ** 2 < 1e-6))[0]
             for cx, cz in HOLE_CENTERS]
    assert first == sorted(first)
    with pytest.raises(ValueError, match="segments"):
        TaskPlan(segments=(1, 2, 3))


def test_demonstration_inserts_into_every_hole_with_human_variability():
    rig = SimulatedRig()
    t1, x1, T1 = demonstrate(rig, TaskPlan(), OperatorParams(), np.random.default_rng(1))
    t2, x2, T2 = demonstrate(rig, TaskPlan(), OperatorParams(), np.random.default_rng(2))
    assert len(t1) == int(round(T1 / 1e-3)) and T1 != T2  # timing jitter
    assert abs(T1 - TaskPlan().period) < 0.15 * TaskPlan().period
    for cx, cz in HOLE_CENTERS:
        near = (x1[:, 0] - cx) ** 2 + (x1[:, 2] - cz) ** 2 < 0.001 ** 2
        assert -x1[near, 1].min() > 0.008  # at least 8 mm into each hole
    assert x1[:, 1].max() < 0.03


@pytest.fixture(scope="module")
def fitted():
    plan = TaskPlan()
    t, X, T = P.record_demonstration(0, plan)
    models, _ = P.fit_models(t, X, T)
    return plan, models, T


@pytest.fixture(scope="module")
def runs(fitted):
    plan, models, T = fitted

    def run(blocked, coupling, **kw):
        # one cycle, caps on from the start (the person knows): the first 8 s cover hole 1 and 2
        log = P.supervise(models, T, cycles=1, blocked=blocked, cap_time=0.0, coupling=coupling,
                          learning=True, plan=plan, seed=5, **kw)
        return log

    # (the handle held at the slave's height, 15 mm above the centre of its travel: the second
    # push without coupling then reaches the end of the travel)
    return {"open": run((), True), "blocked": run((1,), True), "blocked_nc": run((1,), False),
            "blocked13_nc": run((1, 3), False, handle_start_y=0.015)}


def test_yields_when_the_agent_does_what_it_intends(runs):
    log = runs["open"]
    assert log.operator.log.interventions == []
    assert log.gamma[:, 1].max() < 0.5
    # it follows the agent: slave within a few mm of the reference all along
    assert np.max(np.abs(log.slave[:, 1] - log.ref[:, 1])) < 0.004


def test_pushes_over_a_blocked_hole_and_hands_back(runs):
    log = runs["blocked"]
    iv = log.operator.log.interventions
    assert len(iv) == 1 and iv[0][2] == 1 and iv[0][3] == "anticipated"
    assert log.gamma[:, 1].max() > 0.8
    # the slave never reaches the cap (3 mm high) while the agent's reference goes into the hole
    near = (log.slave[:, 0] - HOLE_CENTERS[0, 0]) ** 2 + (log.slave[:, 2] - HOLE_CENTERS[0, 1]) ** 2 \
        < 0.002 ** 2
    assert log.ref[near, 1].min() < 0 and log.slave[near, 1].min() > 0.005
    # authority is back with the agent before the next insertion (hole 2)
    assert log.gamma[log.t > iv[0][1] + 2.0, 1].min() < 0.2
    # hand force within the person's limit
    assert np.abs(log.hand).max() <= OperatorParams().force_limit + 1e-9


def test_without_coupling_it_relies_on_vision(runs):
    a, b = runs["blocked"], runs["blocked_nc"]
    assert len(b.operator.log.interventions) >= 1
    # the same person reacts later without the haptic channel
    assert b.operator.log.interventions[0][0] > a.operator.log.interventions[0][0]


def test_without_coupling_hands_back_only_when_the_slave_moves_on_its_own(runs):
    # Holes 1 and 3 blocked, no coupling: after the first correction the master sits ~35 mm above
    # the slave (the velocity coupling's offset), so the second push runs the handle into the top
    # of the master's workspace (60 mm) and holds the slave near the transit height. A person who
    # took "the slave is near the transit height" as the sign that the agent has it stopped
    # handing back at once and kept the authority (0.78) for the rest of the run; it must go on
    # until the slave no longer follows its jerks.
    log = runs["blocked13_nc"]
    iv = log.operator.log.interventions
    assert [i[2] for i in iv] == [1, 3] and all(i[1] is not None for i in iv)
    at_stop = log.master[:, 1] > 0.0600  # (the log's handle: its y + ~0.3 mm to the slave's)
    assert at_stop.any()  # the handle reached the end stop in the second push
    big = np.abs(log.hand[:, 1]) > 3.0
    assert big.any() and not (big & ~at_stop).any()  # forces over 3 N only at the end stop
    after = log.t > iv[-1][1] + 3.5
    assert log.gamma[after, 1].max() < 0.3
    assert len(log.learner.updates()) <= 4


def test_cap_becomes_known_after_reaction_time():
    op = SimulatedOperator(OperatorParams(cap_reaction=0.5), True, np.random.default_rng(0))
    rig = SimulatedRig()
    op.cap_placed(2, 0.0)
    for _ in range(499):
        op.act(rig.read())
        rig.step()
    assert op.known_blocked == set()
    for _ in range(3):
        op.act(rig.read())
        rig.step()
    assert op.known_blocked == {2}


def test_sampled_people_differ_within_bounds():
    a = OperatorParams.sample(np.random.default_rng(0))
    b = OperatorParams.sample(np.random.default_rng(1))
    assert a != b
    base = OperatorParams()
    for name in base.__dataclass_fields__:
        v0 = getattr(base, name)
        assert 0.74 * v0 <= getattr(a, name) <= 1.26 * v0 or v0 == 0


def test_hands_back_when_the_agent_already_does_what_it_intends(fitted):
    # an agent whose y reference stays flat, 2 mm below the height the person raises the slave to
    # (21 mm), over every hole: the person (not expecting learning) still pushes over the blocked
    # hole 1, and once the agent moves on there is almost no motion in y to yield to. Relaxing
    # alone leaves the authority with the person; lifting the handle a little and letting go
    # returns it.
    plan, models, T = fitted
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 2 * np.pi, 2000)
    h = plan.transit_height + OperatorParams().raise_height - 0.002
    flat = GMM(4, periodic={0: 2 * np.pi}).fit(
        np.column_stack([s, h + 1e-5 * rng.standard_normal(s.size)]))
    after = {}
    for lift in (0.004, 0.0):
        log = P.supervise([models[0], flat, models[2]], T, cycles=1, blocked=(1,), cap_time=0.0,
                          learning=False, plan=plan, seed=5,
                          op_params=OperatorParams(release_lift=lift))
        iv = log.operator.log.interventions
        assert len(iv) == 1 and iv[0][2] == 1
        t1 = iv[0][1]
        after[lift] = log.gamma[(log.t > t1 + 0.5) & (log.t < t1 + 1.0), 1].max()
        # the release lifts the handle by about release_lift within release_time
        rel = (log.t >= t1) & (log.t < t1 + 0.12)
        rise = log.master[rel, 1].max() - log.master[rel, 1][0]
        assert rise == pytest.approx(lift, abs=0.0015)
    assert after[0.004] < 0.7 < after[0.0]


def test_tremor_drawn_in_blocks_equals_three_normals_a_tick():
    """The hand force of a yielding person on a still handle moving at a constant velocity:
    ``B (0 - v) + tremor`` with the tremor filtered from three normals a tick, over two and a
    half blocks of drawn noise (x and z yield; y too, nothing being blocked)."""
    from liveteach.devices import RigState
    from liveteach.sim.operator import NOISE_BLOCK
    p = OperatorParams(tremor=0.5)
    op = SimulatedOperator(p, True, np.random.default_rng(7))
    twin = np.random.default_rng(7)
    a = np.exp(-2 * np.pi * 10.0 * 1e-3)
    b = np.sqrt(1 - a * a) * p.tremor
    x, v = np.array([0.01, 0.02, -0.01]), np.array([0.003, -0.002, 0.001])
    r = np.zeros(3)
    for k in range(int(2.5 * NOISE_BLOCK)):
        f = op.act(RigState(k * 1e-3, x, v, np.zeros(3), x, np.zeros(3), np.zeros(3)))
        r = np.array([float(a) * ri + float(b) * ni for ri, ni in zip(r, twin.standard_normal(3))])
        expected = p.yield_stiffness * (x - x) + p.yield_damping * (0.0 - v) + r
        np.testing.assert_array_equal(f, np.clip(expected, -p.force_limit, p.force_limit))


def _trajectory_on_arrays(segments, period, t):
    """The plan's position and velocity at ``t`` as numpy computes them (searchsorted, (3,)
    arrays), the reference for :meth:`PlanTrajectory.floats`."""
    starts = np.array([s[0] for s in segments])
    tau = t % period
    i = int(np.searchsorted(starts, tau, side="right")) - 1
    t0, d, p0, p1, arc = segments[max(i, 0)]
    u = min(max((tau - t0) / d, 0.0), 1.0)
    f, df = min_jerk(u)
    pos, vel = p0 + (p1 - p0) * f, (p1 - p0) * (df / d)
    if arc:
        pos[1] += arc * 16.0 * u * u * (1 - u) ** 2
        vel[1] += arc * 32.0 * u * (1 - u) * (1 - 2 * u) / d
    return pos, vel


def test_plan_on_floats_equals_the_array_law():
    """A jittered rendition (arcs, uneven durations), at every ms of two cycles, at the segment
    boundaries and before 0: the same bits."""
    segs, period = TaskPlan().waypoints(np.random.default_rng(4), 0.06, 0.0007)
    traj = PlanTrajectory(segs, period)
    times = np.concatenate([np.arange(-0.5, 2 * period, 1e-3), [s[0] for s in segs],
                            [s[0] + s[1] for s in segs]])
    for t in times.tolist():
        pos, vel = traj(t)
        ref_pos, ref_vel = _trajectory_on_arrays(segs, period, t)
        np.testing.assert_array_equal(pos, ref_pos)
        np.testing.assert_array_equal(vel, ref_vel)


def test_demonstration_draws_what_three_normals_a_tick_draw():
    """The demonstration's tremor comes from one draw of all its normals: the generator ends
    where n draws of three would leave it (a caller's next number is the same)."""
    plan = TaskPlan().scaled(0.05)
    rng, twin = np.random.default_rng(9), np.random.default_rng(9)
    _, _, period = demonstrate(SimulatedRig(), plan, OperatorParams(), rng)
    plan.waypoints(twin, 0.06, 0.0007)
    for _ in range(int(round(period / 1e-3))):
        twin.standard_normal(3)
    assert rng.standard_normal() == twin.standard_normal()
