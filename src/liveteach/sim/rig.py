"""The peg-in-hole teleoperation rig in MuJoCo: a haptic master, a slave with a peg, a plate.

Frame and units
---------------
SI units (m, s, kg, N). **y is vertical** (gravity along -y), as in the teleoperation paper, whose
DAD axis ``y`` is the vertical insertion axis; x and z span the horizontal plate. The plate's top
surface is ``y = 0``. Holes are numbered 1-4 in visiting order, clockwise seen from above (from
+y, with x to the right and -z up the image): 1 at (-a, -b), 2 at (+a, -b), 3 at (+a, +b),
4 at (-a, +b) with ``a = 30 mm`` and ``b = 25 mm``.

Devices (built in Python as MJCF, 1 ms step, ``implicitfast`` integration)
-------------------------------------------------------------------------
- **Master**, sized like a PHANToM Omni: the handle is a point mass of 80 g on three slide joints
  with 0.3 N s/m viscous damping (friction and back-EMF of the real linkage), a 160 x 120 x 70 mm
  workspace (x, y, z joint limits) and force motors limited to 3.3 N, the Omni's peak force.
  The operator's hand acts on it through :meth:`SimulatedRig.apply_hand_force`; the hand force is
  reported by ``read()`` as a force sensor between hand and handle would.
- **Slave**, sized like a PHANToM Premium 1.5A: a 200 g carriage on three slide joints, a
  195 x 270 x 375 mm workspace, velocity servos (gain 150 N s/m, force limit 8.5 N, the Premium's
  peak force) tracking the commanded velocity ``V_sd``. It carries a cylindrical peg 8 mm in
  diameter and 30 mm long; the slave position is the peg's tip.
- Both devices are gravity compensated (``gravcomp``), as the real ones are.
- **Plate**: aluminium, 120 x 100 mm, 15 mm thick, on a table, so each hole is 15 mm deep and
  blind. A hole is a square opening of 8.6 mm side (0.3 mm clearance to each wall for the 8 mm
  peg); MuJoCo collides convex shapes, so the plate is built from nine boxes around the holes.
- **Caps**: one 18 x 18 x 3 mm cap per hole, each a mocap body parked below the table;
  :meth:`SimulatedRig.set_cap` moves it onto its hole (or back) while the world runs. (Switching
  ``contype`` at run time does not work for world-body geoms: MuJoCo leaves geoms that cannot
  collide out of the static bounding-volume hierarchy at compile time.)
- **Contact force**: the force the environment exerts on the peg, summed over the peg's contacts
  (``mj_contactForce``, rotated to the world frame); this is the ``F_s`` fed back to the master.

Device interface
----------------
:class:`SimulatedRig` implements :class:`liveteach.devices.SimulatedTeleop`: the loop's
:class:`~liveteach.devices.TeleopDevices` (``read``, ``local``, ``command``, ``step``), so real
devices can replace this simulation, and what only a simulation has (``set_cap``,
``apply_hand_force``, ``episodes``), which the scenarios use around the loop.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

# the seam, re-exported for scripts that imported it from here
from liveteach.devices import RigState, SimulatedTeleop, TeleopDevices  # noqa: F401

HOLE_X = 0.030  #: half spacing of the holes along x (m)
HOLE_Z = 0.025  #: half spacing of the holes along z (m)
#: hole centres (x, z) in visiting (clockwise) order, holes 1..4
HOLE_CENTERS = np.array([[-HOLE_X, -HOLE_Z], [HOLE_X, -HOLE_Z], [HOLE_X, HOLE_Z],
                         [-HOLE_X, HOLE_Z]])
PEG_RADIUS = 0.004
PEG_LENGTH = 0.030
HOLE_WIDTH = 0.0086
PLATE_THICKNESS = 0.015  #: also the hole depth (blind holes on the table)
PLATE_HALF = (0.060, 0.050)  #: half extents of the plate along x and z
CAP_HALF = (0.009, 0.0015, 0.009)
MASTER_WORKSPACE = (0.160, 0.120, 0.070)  #: x, y, z extents (m), PHANToM Omni
SLAVE_WORKSPACE = (0.195, 0.270, 0.375)  #: x, y, z extents (m), PHANToM Premium 1.5A
MASTER_MASS = 0.08
MASTER_DAMPING = 0.3
MASTER_MAX_FORCE = 3.3
SLAVE_MASS = 0.2
SLAVE_KV = 150.0
SLAVE_MAX_FORCE = 8.5
TIMESTEP = 0.001
#: where the master's workspace centre sits in the world (far from the plate, no collisions)
MASTER_ORIGIN = np.array([0.5, 0.1, 0.0])
#: slave workspace: y from 35 mm below the plate top to 235 mm above
SLAVE_Y_RANGE = (-0.035, 0.235)
#: where unused caps are parked (below the table, out of reach)
CAP_PARK = np.array([-0.1, -0.5, 0.0])


def _box(name, center, half, rgba="0.75 0.77 0.8 1", extra=""):
    c = " ".join(f"{v:.6g}" for v in center)
    h = " ".join(f"{v:.6g}" for v in half)
    return f'<geom name="{name}" type="box" pos="{c}" size="{h}" rgba="{rgba}" {extra}/>'


def plate_boxes() -> list[tuple[np.ndarray, np.ndarray]]:
    """The nine boxes (centre, half sizes) that make the plate around the four square holes."""
    w = HOLE_WIDTH / 2
    X, Z = PLATE_HALF
    xs = [-X, -HOLE_X - w, -HOLE_X + w, HOLE_X - w, HOLE_X + w, X]
    zs = [-Z, -HOLE_Z - w, -HOLE_Z + w, HOLE_Z - w, HOLE_Z + w, Z]
    yc, yh = -PLATE_THICKNESS / 2, PLATE_THICKNESS / 2
    out = []
    for i in range(5):
        x0, x1 = xs[i], xs[i + 1]
        if i in (0, 2, 4):  # full bands along z
            out.append((np.array([(x0 + x1) / 2, yc, 0.0]), np.array([(x1 - x0) / 2, yh, Z])))
        else:  # bands that hold holes: leave the two openings
            for j in (0, 2, 4):
                z0, z1 = zs[j], zs[j + 1]
                out.append((np.array([(x0 + x1) / 2, yc, (z0 + z1) / 2]),
                            np.array([(x1 - x0) / 2, yh, (z1 - z0) / 2])))
    return out


def build_mjcf() -> str:
    """MJCF text of the rig (see the module docstring for the dimensions)."""
    mx, my, mz = (v / 2 for v in MASTER_WORKSPACE)
    sx, sz = SLAVE_WORKSPACE[0] / 2, SLAVE_WORKSPACE[2] / 2
    geoms = [_box(f"plate{i}", c, h, extra='contype="1" conaffinity="1" friction="0.3 0.005 0.0001"')
             for i, (c, h) in enumerate(plate_boxes())]
    geoms.append(_box("table", [0, -PLATE_THICKNESS - 0.01, 0], [0.15, 0.01, 0.15],
                      rgba="0.4 0.3 0.2 1", extra='contype="1" conaffinity="1"'))
    for i in range(4):
        px = f"{CAP_PARK[0] + 0.05 * i:.6g} {CAP_PARK[1]:.6g} {CAP_PARK[2]:.6g}"
        geoms.append(f'<body name="cap{i + 1}" mocap="true" pos="{px}">'
                     + _box(f"cap{i + 1}", [0, 0, 0], CAP_HALF, rgba="0.8 0.1 0.1 1",
                            extra='contype="1" conaffinity="1"') + "</body>")
    return f"""
<mujoco model="peg_in_hole_rig">
  <compiler angle="radian"/>
  <option timestep="{TIMESTEP}" gravity="0 -9.81 0" integrator="implicitfast"/>
  <worldbody>
    {chr(10).join(geoms)}
    <body name="slave" pos="0 0 0" gravcomp="1">
      <joint name="sx" type="slide" axis="1 0 0" range="{-sx} {sx}" limited="true" damping="0.5"/>
      <joint name="sy" type="slide" axis="0 1 0" range="{SLAVE_Y_RANGE[0]} {SLAVE_Y_RANGE[1]}"
             limited="true" damping="0.5"/>
      <joint name="sz" type="slide" axis="0 0 1" range="{-sz} {sz}" limited="true" damping="0.5"/>
      <geom name="peg" type="cylinder" size="{PEG_RADIUS} {PEG_LENGTH / 2}"
            pos="0 {PEG_LENGTH / 2} 0" zaxis="0 1 0" mass="{SLAVE_MASS}" rgba="0.2 0.3 0.9 1"
            contype="1" conaffinity="1" friction="0.3 0.005 0.0001"/>
      <site name="tip" pos="0 0 0" size="0.001"/>
    </body>
    <body name="master" pos="{MASTER_ORIGIN[0]} {MASTER_ORIGIN[1]} {MASTER_ORIGIN[2]}" gravcomp="1">
      <joint name="mx" type="slide" axis="1 0 0" range="{-mx} {mx}" limited="true"
             damping="{MASTER_DAMPING}"/>
      <joint name="my" type="slide" axis="0 1 0" range="{-my} {my}" limited="true"
             damping="{MASTER_DAMPING}"/>
      <joint name="mz" type="slide" axis="0 0 1" range="{-mz} {mz}" limited="true"
             damping="{MASTER_DAMPING}"/>
      <geom name="handle" type="sphere" size="0.006" mass="{MASTER_MASS}" rgba="0.9 0.9 0.2 1"
            contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="vx" joint="sx" kv="{SLAVE_KV}" forcelimited="true"
              forcerange="{-SLAVE_MAX_FORCE} {SLAVE_MAX_FORCE}"/>
    <velocity name="vy" joint="sy" kv="{SLAVE_KV}" forcelimited="true"
              forcerange="{-SLAVE_MAX_FORCE} {SLAVE_MAX_FORCE}"/>
    <velocity name="vz" joint="sz" kv="{SLAVE_KV}" forcelimited="true"
              forcerange="{-SLAVE_MAX_FORCE} {SLAVE_MAX_FORCE}"/>
    <motor name="fx" joint="mx" ctrllimited="true" ctrlrange="{-MASTER_MAX_FORCE} {MASTER_MAX_FORCE}"/>
    <motor name="fy" joint="my" ctrllimited="true" ctrlrange="{-MASTER_MAX_FORCE} {MASTER_MAX_FORCE}"/>
    <motor name="fz" joint="mz" ctrllimited="true" ctrlrange="{-MASTER_MAX_FORCE} {MASTER_MAX_FORCE}"/>
  </actuator>
</mujoco>
"""


class SimulatedRig:
    """The MuJoCo rig behind the :class:`TeleopDevices` interface.

    Parameters
    ----------
    slave_start : array, shape (3,), optional
        Initial peg tip position (m); default 20 mm above hole 1.
    master_start : array, shape (3,), optional
        Initial handle position relative to the master's workspace centre (m); default the centre.

    Notes
    -----
    ``command`` takes the slave velocity command and the master display force; the simulated
    operator's hand acts through ``apply_hand_force``. Non-finite commands raise ``ValueError``.
    """

    def __init__(self, slave_start=None, master_start=None):
        self.model = mujoco.MjModel.from_xml_string(build_mjcf())
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._peg = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "peg")
        self._caps = [int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"cap{i}")])
                      for i in range(1, 5)]
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
               for n in ("sx", "sy", "sz", "mx", "my", "mz")]
        self._sq = np.array([m.jnt_qposadr[j] for j in jid[:3]])
        self._sv = np.array([m.jnt_dofadr[j] for j in jid[:3]])
        self._mq = np.array([m.jnt_qposadr[j] for j in jid[3:]])
        self._mv = np.array([m.jnt_dofadr[j] for j in jid[3:]])
        # contiguous slices make the reads cheap views
        assert list(self._sq) == [0, 1, 2] and list(self._mq) == [3, 4, 5]
        assert list(self._sv) == [0, 1, 2] and list(self._mv) == [3, 4, 5]
        d = self.data  # views into MjData made once (its buffers live as long as it does)
        self._q6, self._v6 = d.qpos[0:6], d.qvel[0:6]  # slave x, y, z, then master x, y, z
        self._ctrl, self._qfrc_master = d.ctrl, d.qfrc_applied[3:6]
        self._hand = np.zeros(3)
        self._f6 = np.zeros(6)
        self.blocked: set[int] = set()
        self.episodes: list = []  # no fault injection here (liveteach.sim.faults adds it)
        self._last: RigState | None = None
        self.reset(slave_start, master_start)

    def reset(self, slave_start=None, master_start=None) -> None:
        """Put both devices at rest at the given positions (see the constructor), caps kept."""
        mujoco.mj_resetData(self.model, self.data)
        for h in sorted(self.blocked):
            self.set_cap(h, True)
        s = np.array([HOLE_CENTERS[0, 0], 0.02, HOLE_CENTERS[0, 1]]) if slave_start is None \
            else _vec3(slave_start, "slave_start")
        mpos = np.zeros(3) if master_start is None else _vec3(master_start, "master_start")
        self.data.qpos[0:3] = s
        self.data.qpos[3:6] = mpos
        self._hand[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ task
    @staticmethod
    def hole_position(hole: int) -> np.ndarray:
        """Centre of a hole's opening on the plate's top surface, (x, 0, z) in m; hole in 1..4."""
        check_hole(hole)
        x, z = HOLE_CENTERS[hole - 1]
        return np.array([x, 0.0, z])

    def set_cap(self, hole: int, on: bool = True) -> None:
        """Block (``on``) or open a hole while the world runs."""
        check_hole(hole)
        g = self._caps[hole - 1]
        if on:
            x, z = HOLE_CENTERS[hole - 1]
            self.data.mocap_pos[g] = (x, CAP_HALF[1], z)
        else:
            self.data.mocap_pos[g] = CAP_PARK + (0.05 * (hole - 1), 0.0, 0.0)
        if on:
            self.blocked.add(hole)
        else:
            self.blocked.discard(hole)

    # ------------------------------------------------------------------ device interface
    def read(self) -> RigState:
        """State of both devices; see :class:`RigState`."""
        d = self.data
        q, v = self._q6.copy(), self._v6.copy()  # two copies; each field a view into one
        self._last = RigState(d.time, q[3:6], v[3:6], self._hand.copy(), q[0:3], v[0:3],
                              self.contact_force())
        return self._last

    def local(self) -> RigState:
        """This tick's state (no link here: the last :meth:`read`, the same object)."""
        if self._last is None or self._last.t != self.data.time:
            return self.read()
        return self._last

    def contact_force(self) -> np.ndarray:
        """Force of the environment on the peg (N, world frame, shape (3,)), from the contacts.

        Each peg contact's force in its frame (``mj_contactForce``) is rotated to the world on
        floats: ``f[:3] @ frame.reshape(3, 3)``, summed in the same order as numpy's product
        (``tests/test_rig.py`` checks them equal)."""
        d = self.data
        ncon = d.ncon
        if not ncon:
            return np.zeros(3)
        # the contacts' fields as arrays, not one MjContact struct per contact (docs/decisions.md,
        # "Three axes written out")
        con = d.contact
        g1, g2, frames = con.geom1.tolist(), con.geom2.tolist(), con.frame.tolist()
        peg, f6, m = self._peg, self._f6, self.model
        o0 = o1 = o2 = 0.0
        for i in range(ncon):
            if g1[i] != peg and g2[i] != peg:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            # contact frame rows: normal (from geom1 to geom2) and two tangents
            a, b, c = f6.tolist()[:3]
            r = frames[i]
            x, y, z = (a * r[0] + b * r[3] + c * r[6], a * r[1] + b * r[4] + c * r[7],
                       a * r[2] + b * r[5] + c * r[8])
            if g2[i] == peg:
                o0, o1, o2 = o0 + x, o1 + y, o2 + z
            else:
                o0, o1, o2 = o0 - x, o1 - y, o2 - z
        return np.array((o0, o1, o2))

    def command(self, v_slave, f_master) -> None:
        """Slave velocity command (m/s, (3,)) and master display force (N, (3,), clipped at 3.3 N)."""
        ctrl = self._ctrl
        ctrl[0:3] = v_slave
        ctrl[3:6] = f_master
        if not all(map(math.isfinite, ctrl.tolist())):
            bad = int(np.flatnonzero(~np.isfinite(ctrl))[0])
            ctrl[:] = 0.0
            raise ValueError(f"command: {'v_slave' if bad < 3 else 'f_master'} axis {bad % 3} is "
                             "not finite")

    def apply_hand_force(self, f_hand) -> None:
        """Force of the operator's hand on the handle (N, (3,)), held until the next call."""
        self._hand[:] = f_hand
        self._qfrc_master[:] = self._hand

    def step(self) -> None:
        """Advance the physics by 1 ms."""
        mujoco.mj_step(self.model, self.data)

    @property
    def time(self) -> float:
        """Simulated time, s."""
        return float(self.data.time)


def check_hole(hole) -> int:
    """Validate a hole number (1..4); raises ``ValueError`` naming it."""
    if isinstance(hole, bool) or not isinstance(hole, (int, np.integer)) or not 1 <= hole <= 4:
        raise ValueError(f"hole must be one of 1, 2, 3, 4 (visiting order), got {hole!r}")
    return int(hole)


def _vec3(v, name) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 3 finite numbers (m), got {v!r}")
    return v
