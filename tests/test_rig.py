"""The MuJoCo peg-in-hole rig: geometry, caps, contact force, device interface."""
import numpy as np
import pytest

from liveteach.sim import rig as R
from liveteach.sim.rig import SimulatedRig


def _drive(r, v, n, f_master=(0, 0, 0)):
    for _ in range(n):
        r.command(v, f_master)
        r.step()
    return r.read()


def test_dimensions_and_clearance():
    assert R.TIMESTEP == 0.001
    r = SimulatedRig()
    assert r.model.opt.timestep == 0.001
    # peg 8 mm in a hole of 8.6 mm: 0.3 mm per side; depth >= 10 mm
    assert 2 * R.PEG_RADIUS == pytest.approx(0.008)
    assert (R.HOLE_WIDTH - 2 * R.PEG_RADIUS) / 2 == pytest.approx(0.0003)
    assert R.PLATE_THICKNESS >= 0.010
    # holes clockwise seen from above (+y, x right, -z up): signed area negative in (x, -z)
    x, z = R.HOLE_CENTERS[:, 0], -R.HOLE_CENTERS[:, 1]
    area = 0.5 * np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z)
    assert area < 0
    np.testing.assert_allclose(r.hole_position(3), [R.HOLE_X, 0.0, R.HOLE_Z])


def test_peg_enters_open_hole_and_reaches_bottom():
    r = SimulatedRig(slave_start=[-R.HOLE_X, 0.01, -R.HOLE_Z])
    st = _drive(r, [0, -0.02, 0], 1500)
    # bottom of the blind hole is the table, 15 mm below the plate top
    assert st.slave_pos[1] == pytest.approx(-R.PLATE_THICKNESS, abs=3e-4)
    # the velocity servo pushes with kv * 0.02 = 3 N; the table pushes back the same
    np.testing.assert_allclose(st.contact_force, [0, R.SLAVE_KV * 0.02, 0], atol=0.05)


def test_cap_blocks_while_running_and_can_be_removed():
    r = SimulatedRig(slave_start=[-R.HOLE_X, 0.02, -R.HOLE_Z])
    _drive(r, [0, 0, 0], 10)
    r.set_cap(1)
    st = _drive(r, [0, -0.02, 0], 1500)
    assert st.slave_pos[1] == pytest.approx(2 * R.CAP_HALF[1], abs=3e-4)  # on the cap's top
    assert st.contact_force[1] == pytest.approx(3.0, abs=0.05)
    assert r.blocked == {1}
    r.set_cap(1, False)
    st = _drive(r, [0, -0.02, 0], 1000)
    assert st.slave_pos[1] < -0.010


def test_plate_and_wall_contacts():
    r = SimulatedRig(slave_start=[0.0, 0.005, 0.0])  # between the holes: lands on the plate
    st = _drive(r, [0, -0.02, 0], 600)
    assert st.slave_pos[1] == pytest.approx(0.0, abs=3e-4)
    r = SimulatedRig(slave_start=[-R.HOLE_X, -0.008, -R.HOLE_Z])  # inside hole 1, push +x
    st = _drive(r, [0.02, 0, 0], 400)
    wall = -R.HOLE_X + R.HOLE_WIDTH / 2 - R.PEG_RADIUS
    assert st.slave_pos[0] == pytest.approx(wall, abs=1e-4)
    assert st.contact_force[0] == pytest.approx(-3.0, abs=0.05)


def test_master_force_motor_and_hand():
    r = SimulatedRig()
    # constant display force 0.3 N against damping 0.3 N s/m: terminal velocity 1 m/s would exceed
    # the workspace; check the early acceleration F/m instead
    r.command([0, 0, 0], [0.3, 0, 0])
    r.step()
    r.command([0, 0, 0], [0.3, 0, 0])
    r.step()
    st = r.read()
    assert st.master_vel[0] == pytest.approx(2 * 0.001 * 0.3 / R.MASTER_MASS, rel=0.05)
    # display force is limited to the Omni's 3.3 N
    r = SimulatedRig()
    r.command([0, 0, 0], [0, 10.0, 0])
    r.step()
    assert r.data.actuator_force[4] == pytest.approx(R.MASTER_MAX_FORCE)
    # the hand force is reported as applied and moves the handle within the workspace
    r = SimulatedRig()
    r.apply_hand_force([0, 0, 1.0])
    st = _drive(r, [0, 0, 0], 800)
    np.testing.assert_allclose(st.hand_force, [0, 0, 1.0])
    assert st.master_pos[2] == pytest.approx(R.MASTER_WORKSPACE[2] / 2, abs=1e-3)


def test_interface_and_errors():
    r = SimulatedRig()
    st = r.read()
    for f in ("master_pos", "master_vel", "hand_force", "slave_pos", "slave_vel", "contact_force"):
        assert getattr(st, f).shape == (3,)
    with pytest.raises(ValueError, match="v_slave axis 1"):
        r.command([0, np.nan, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="hole"):
        r.set_cap(5)
    with pytest.raises(ValueError, match="hole"):
        SimulatedRig.hole_position(0)
    with pytest.raises(ValueError, match="slave_start"):
        SimulatedRig(slave_start=[0, 0])


def _contact_force_on_arrays(r):
    """The contact force as numpy computes it: each peg contact's force rotated by its frame
    (``f[:3] @ frame``), summed in contact order."""
    import mujoco
    d, out, f6 = r.data, np.zeros(3), np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        if r._peg not in (c.geom1, c.geom2):
            continue
        mujoco.mj_contactForce(r.model, d, i, f6)
        f = f6[:3] @ c.frame.reshape(3, 3)
        out += f if c.geom2 == r._peg else -f
    return out


def test_contact_force_on_floats_equals_the_array_product():
    """Peg on a cap, in a corner of a hole and against a wall while sliding: several contacts
    with tangential forces; the float sum equals numpy's product bit for bit."""
    seen = 0
    for start, v, cap in (([-R.HOLE_X, 0.01, -R.HOLE_Z], [0.003, -0.02, 0.002], True),
                          ([-R.HOLE_X, -0.008, -R.HOLE_Z], [0.02, -0.01, 0.015], False),
                          ([0.0, 0.005, 0.0], [0.01, -0.02, -0.01], False)):
        r = SimulatedRig(slave_start=start)
        if cap:
            r.set_cap(1)
        for k in range(500):
            r.command(v, (0, 0, 0))
            r.step()
            if k % 5 == 0:
                np.testing.assert_array_equal(r.contact_force(), _contact_force_on_arrays(r))
                seen += r.data.ncon
    assert seen > 200  # contacts were there to sum


def test_rig_state_stays_a_frozen_dataclass():
    import dataclasses
    a = np.zeros(3)
    st = R.RigState(0.5, a, a, a, a, a, a)
    assert (st.master_valid, st.master_age, st.slave_valid) == (True, 0.0, True)
    assert dataclasses.replace(st, t=1.0, slave_valid=False).slave_valid is False
    assert [f.name for f in dataclasses.fields(st)][:2] == ["t", "master_pos"]
    assert st == R.RigState(0.5, a, a, a, a, a, a, True, 0.0, True)
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.t = 2.0
