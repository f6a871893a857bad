"""A KUKA LWR4 arm in MuJoCo, built in Python from its published kinematics and limits.

Kinematics (all joints revolute, zero configuration = arm straight up)::

    joint 1 (z)  at the base            link 1: base -> shoulder, 0.3105 m
    joint 2 (y)  at the shoulder        link 2: shoulder -> joint 3, 0.20 m
    joint 3 (z)                         link 3: joint 3 -> elbow, 0.20 m   (shoulder -> elbow 0.40 m)
    joint 4 (-y) at the elbow           link 4: elbow -> joint 5, 0.20 m
    joint 5 (z)                         link 5: joint 5 -> wrist, 0.19 m   (elbow -> wrist 0.39 m)
    joint 6 (y)  at the wrist           link 6: the wrist (no length)
    joint 7 (z)  at the wrist           link 7: wrist -> flange, 0.078 m

Limits: +-170 deg on joints 1, 3, 5, 7 and +-120 deg on joints 2, 4, 6; velocity limits
110, 110, 128, 128, 204, 184, 184 deg/s; torque limits 176, 176, 100, 100, 100, 38, 38 N m (the
motors' ``ctrlrange``: MuJoCo clips every command to them).

Masses and inertias are not published; the model uses solid cylinders of radius 0.06 m with link
masses 3.0, 3.0, 2.7, 2.7, 2.0, 1.8, 0.8 kg (16 kg in all, the LWR4's weight class) and a rotor
armature of 0.02 kg m^2 per joint (part of ``M(q)`` as MuJoCo reports it). Joints have no passive
damping or friction, so the rigid-body model that :mod:`liveteach.control.observer` uses is exact; the
only unknown torques are the ones a person (or an obstacle) applies.

Control: torque-controlled at 1 kHz (``timestep = 0.001``, semi-implicit Euler). Underneath the
kinematic controller sits a joint-velocity tracking loop, like the robot's own joint controller::

    q_ref  += qdot_ref * dt
    tau     = bias(q, qdot) + M(q) (K_v (qdot_ref - qdot) + K_p (q_ref - q))

``bias`` is MuJoCo's ``qfrc_bias`` (gravity compensation plus Coriolis/centrifugal terms). The
loop is a PI controller on velocity (the integral being the position error), stiff enough that
a person's push changes the arm's motion only through the kinematic controller (admittance), as
on the real robot in position mode.

Links are capsules that do not collide with each other nor with obstacles: obstacles are
geometry placed on request, and the scenarios measure the distance to them
(:meth:`LWR4Arm.distance_to_obstacle`) rather than simulate impacts.

:class:`LWR4Arm` is an :class:`liveteach.devices.ArmDevice` (what the arm loop reads and
commands). What only the simulation has stays here, used by the scenarios and never by the loop:
the pushes (:meth:`LWR4Arm.apply_force`), the simulated person's hand (:class:`Hand`) and the arm
with that hand on it (:class:`ArmWithHand`, an ``ArmDevice`` whose step lets the hand push first
and keeps the true force, the ground truth of the loop's estimate).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np

from liveteach.devices import ArmState

N_DOF = 7
LINK_NAMES = tuple(f"link{i}" for i in range(1, 8))
# Offsets of each link's child joint (or flange) along the link's z axis, metres.
LINK_LENGTHS = (0.3105, 0.20, 0.20, 0.20, 0.19, 0.0, 0.078)
JOINT_AXES = ((0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1))
JOINT_LIMITS_DEG = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0)
VELOCITY_LIMITS_DEG = (110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0)
TORQUE_LIMITS = (176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0)
LINK_MASSES = (3.0, 3.0, 2.7, 2.7, 2.0, 1.8, 0.8)
LINK_RADIUS = 0.06
ARMATURE = 0.02

JOINT_LIMITS = np.deg2rad(JOINT_LIMITS_DEG)           # rad, symmetric: [-lim, +lim]
VELOCITY_LIMITS = np.deg2rad(VELOCITY_LIMITS_DEG)     # rad/s

# A comfortable elbow-up configuration in front of the robot (rad).
HOME = np.deg2rad([0.0, 30.0, 0.0, -70.0, 0.0, 80.0, 0.0])


@dataclass(frozen=True)
class Obstacle:
    """Static geometry placed in the arm's world.

    Parameters
    ----------
    name : str
        Unique name (becomes the MuJoCo geom name).
    kind : {"sphere", "box", "capsule", "cylinder"}
        MuJoCo geom type.
    pos : sequence of 3 floats
        Centre in the world frame, metres.
    size : sequence of floats
        MuJoCo geom size (radius for a sphere; half sizes for a box; radius, half length for a
        capsule or cylinder), metres.
    collide : bool
        Whether MuJoCo simulates contact between the arm and this obstacle (default False: the
        obstacle is measured, not hit).
    """
    name: str
    kind: str
    pos: tuple
    size: tuple
    collide: bool = False

    def __post_init__(self):
        if self.kind not in ("sphere", "box", "capsule", "cylinder"):
            raise ValueError(f"obstacle {self.name!r}: kind must be sphere, box, capsule or "
                             f"cylinder, got {self.kind!r}")
        pos = np.asarray(self.pos, dtype=float)
        size = np.asarray(self.size, dtype=float)
        if pos.shape != (3,) or not np.isfinite(pos).all():
            raise ValueError(f"obstacle {self.name!r}: pos must be 3 finite numbers, got {self.pos!r}")
        if size.ndim != 1 or size.size == 0 or not np.isfinite(size).all() or np.any(size <= 0):
            raise ValueError(f"obstacle {self.name!r}: size must be positive numbers, got "
                             f"{self.size!r}")


def _fmt(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.atleast_1d(v))


def build_mjcf(obstacles: tuple = (), timestep: float = 0.001) -> str:
    """MJCF text of the LWR4 world.

    Parameters
    ----------
    obstacles : tuple of Obstacle
    timestep : float
        Simulation step, seconds.

    Returns
    -------
    str
        The XML model.
    """
    lines = [
        '<mujoco model="kuka_lwr4">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{timestep:.17g}" integrator="Euler" gravity="0 0 -9.81"/>',
        '  <visual><global offwidth="800" offheight="600"/></visual>',
        '  <worldbody>',
        '    <light pos="0 0 3" dir="0 0 -1"/>',
        '    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.8 0.8 0.8 1" contype="0" '
        'conaffinity="0"/>',
        '    <geom name="base" type="cylinder" size="0.08 0.01" pos="0 0 0.01" contype="0" '
        'conaffinity="0"/>',
    ]
    indent = "    "
    parent_len = 0.02  # base plate height: joint 1 sits on top of it
    for i in range(N_DOF):
        name, L, m = LINK_NAMES[i], LINK_LENGTHS[i], LINK_MASSES[i]
        lim = JOINT_LIMITS[i]
        r = LINK_RADIUS
        L_inertia = max(L, 0.10)
        ixx = m * (3 * r * r + L_inertia ** 2) / 12.0
        izz = m * r * r / 2.0
        com = (0.0, 0.0, 0.5 * L if L > 0 else 0.0)
        lines.append(f'{indent}<body name="{name}" pos="0 0 {parent_len:.17g}">')
        lines.append(f'{indent}  <joint name="joint{i + 1}" type="hinge" axis="{_fmt(JOINT_AXES[i])}" '
                     f'range="{-lim:.17g} {lim:.17g}" armature="{ARMATURE:.17g}" damping="0"/>')
        lines.append(f'{indent}  <inertial pos="{_fmt(com)}" mass="{m:.17g}" '
                     f'diaginertia="{ixx:.17g} {ixx:.17g} {izz:.17g}"/>')
        if L > 0:
            lines.append(f'{indent}  <geom name="{name}_geom" type="capsule" fromto="0 0 0 0 0 {L:.17g}" '
                         f'size="{r * (0.85 if i >= 4 else 1.0):.17g}" contype="0" conaffinity="0" '
                         f'rgba="1 0.5 0.1 1"/>')
        else:
            lines.append(f'{indent}  <geom name="{name}_geom" type="sphere" size="{r:.17g}" contype="0" '
                         f'conaffinity="0" rgba="1 0.5 0.1 1"/>')
        lines.append(f'{indent}  <site name="{name}_end" pos="0 0 {L:.17g}" size="0.01"/>')
        if i == N_DOF - 1:
            lines.append(f'{indent}  <site name="ee" pos="0 0 {L:.17g}" size="0.015"/>')
        indent += "  "
        parent_len = L
    for i in range(N_DOF):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    for ob in obstacles:
        col = ' contype="1" conaffinity="1"' if ob.collide else ' contype="0" conaffinity="0"'
        lines.append(f'    <geom name="{ob.name}" type="{ob.kind}" pos="{_fmt(ob.pos)}" '
                     f'size="{_fmt(ob.size)}" rgba="0.8 0.1 0.1 0.6"{col}/>')
    lines.append('  </worldbody>')
    lines.append('  <actuator>')
    for i in range(N_DOF):
        lines.append(f'    <motor name="motor{i + 1}" joint="joint{i + 1}" gear="1" '
                     f'ctrlrange="{-TORQUE_LIMITS[i]:.17g} {TORQUE_LIMITS[i]:.17g}"/>')
    lines.append('  </actuator>')
    lines.append('</mujoco>')
    return "\n".join(lines)


class LWR4Arm:
    """The simulated KUKA LWR4 with its joint-velocity loop, pushes and obstacles.

    After construction, :meth:`reset` and every :meth:`step`, MuJoCo's position- and
    velocity-dependent quantities (``M(q)``, bias forces, site positions, Jacobians) are those of
    the current state.

    Parameters
    ----------
    obstacles : sequence of Obstacle
    q0 : array, shape (7,), optional
        Initial joint angles, rad (default :data:`HOME`).
    kv : float
        Velocity gain of the inner loop, 1/s.
    kp : float
        Gain on the integrated velocity error (position), 1/s^2.
    """

    n_dof = N_DOF
    joint_limits = JOINT_LIMITS
    velocity_limits = VELOCITY_LIMITS

    def __init__(self, obstacles=(), q0=None, kv: float = 60.0, kp: float = 900.0):
        obstacles = tuple(obstacles)
        names = [o.name for o in obstacles]
        if len(set(names)) != len(names):
            raise ValueError(f"obstacles: names must be unique, got {names}")
        if not (np.isfinite(kv) and kv > 0 and np.isfinite(kp) and kp >= 0):
            raise ValueError(f"kv must be > 0 and kp >= 0, got kv={kv!r}, kp={kp!r}")
        self.obstacles = obstacles
        self.kv, self.kp = float(kv), float(kp)
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(obstacles))
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self._body_ids = {n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, n)
                          for n in LINK_NAMES}
        self._end_sites = {n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f"{n}_end")
                           for n in LINK_NAMES}
        self._ee_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "ee")
        self._link_geoms = {n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_geom")
                            for n in LINK_NAMES}
        self._M = np.zeros((N_DOF, N_DOF))
        self._jacp = np.zeros((3, N_DOF))
        self._jacr = np.zeros((3, N_DOF))
        self.reset(HOME if q0 is None else q0)

    # ----------------------------------------------------------------- state
    def reset(self, q, qvel=None) -> None:
        """Put the arm at rest (or at ``qvel``) in configuration ``q`` and clear pushes.

        Parameters
        ----------
        q : array, shape (7,)
            Joint angles, rad; must be inside the joint limits.
        qvel : array, shape (7,), optional
            Joint velocities, rad/s (default zero).
        """
        q = self._check_vec(q, "q")
        if np.any(np.abs(q) > JOINT_LIMITS):
            bad = int(np.argmax(np.abs(q) - JOINT_LIMITS))
            raise ValueError(f"q: joint {bad + 1} = {np.rad2deg(q[bad]):.1f} deg is outside "
                             f"+-{JOINT_LIMITS_DEG[bad]:.0f} deg")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0 if qvel is None else self._check_vec(qvel, "qvel")
        self.time = 0.0
        self.q_ref = q.copy()
        self.qdot_ref = np.zeros(N_DOF)
        self.last_tau = np.zeros(N_DOF)
        self.last_bias = np.zeros(N_DOF)
        mujoco.mj_step1(self.model, self.data)

    @staticmethod
    def _check_vec(v, name: str, n: int = N_DOF) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        if v.shape != (n,) or not np.isfinite(v).all():
            raise ValueError(f"{name} must be {n} finite numbers, got shape {v.shape}")
        return v.copy()

    @property
    def q(self) -> np.ndarray:
        """Joint angles, rad, shape (7,) (a copy)."""
        return self.data.qpos.copy()

    @property
    def qvel(self) -> np.ndarray:
        """Joint velocities, rad/s, shape (7,) (a copy)."""
        return self.data.qvel.copy()

    def read(self) -> ArmState:
        """The joint state (copies): time, ``q``, ``qdot``, :attr:`last_tau`, :attr:`last_bias`."""
        return ArmState(self.time, self.data.qpos.copy(), self.data.qvel.copy(),
                        self.last_tau.copy(), self.last_bias.copy())

    def mass_matrix(self) -> np.ndarray:
        """Joint-space inertia ``M(q)`` (``mj_fullM``), kg m^2, shape (7, 7)."""
        mujoco.mj_fullM(self.model, self.data, self._M)
        return self._M.copy()

    def bias_forces(self) -> np.ndarray:
        """``C(q, qdot) qdot + g(q)`` (MuJoCo's ``qfrc_bias``), N m, shape (7,)."""
        return self.data.qfrc_bias.copy()

    def gravity_torques(self) -> np.ndarray:
        """``g(q)``, N m, shape (7,): the bias forces of the current configuration at rest."""
        d = mujoco.MjData(self.model)
        d.qpos[:] = self.data.qpos
        mujoco.mj_forward(self.model, d)
        return d.qfrc_bias.copy()

    # ------------------------------------------------------------- geometry
    def _link(self, link: str) -> int:
        if link not in self._body_ids:
            raise ValueError(f"contact link {link!r} does not exist; links are {list(LINK_NAMES)}")
        return self._body_ids[link]

    def link_end(self, link: str) -> np.ndarray:
        """World position of the end of ``link`` (its child joint, or the flange), m, shape (3,)."""
        self._link(link)
        return self.data.site_xpos[self._end_sites[link]].copy()

    def ee_position(self) -> np.ndarray:
        """End-effector (flange) position in the world, m, shape (3,)."""
        return self.data.site_xpos[self._ee_site].copy()

    def ee_rotation(self) -> np.ndarray:
        """End-effector orientation (rotation matrix, world from flange), shape (3, 3)."""
        return self.data.site_xmat[self._ee_site].reshape(3, 3).copy()

    def elbow_position(self) -> np.ndarray:
        """Elbow (joint 4 centre = end of link 3) position in the world, m, shape (3,)."""
        return self.link_end("link3")

    def jacobian(self, link: str, point=None, rotational: bool = False) -> np.ndarray:
        """Jacobian of a point fixed to ``link`` (``mj_jac``).

        Parameters
        ----------
        link : str
            One of ``link1`` ... ``link7``.
        point : array, shape (3,), optional
            World position of the point (default: the end of the link).
        rotational : bool
            Also return the angular rows.

        Returns
        -------
        array, shape (3, 7) (linear velocity, m/s per rad/s) or (6, 7) (linear over angular).
        """
        body = self._link(link)
        p = self.link_end(link) if point is None else self._check_vec(point, "point", 3)
        mujoco.mj_jac(self.model, self.data, self._jacp, self._jacr, p, body)
        if rotational:
            return np.concatenate((self._jacp, self._jacr))
        return self._jacp.copy()

    def ee_jacobian(self) -> np.ndarray:
        """Geometric Jacobian of the flange (linear over angular rows), shape (6, 7)."""
        return self.jacobian("link7", self.ee_position(), rotational=True)

    def distance_to_obstacle(self, name: str, link: str = "link3") -> float:
        """Signed distance between a link's capsule and an obstacle (``mj_geomDistance``), m.

        Negative values are penetration depths (obstacles do not collide unless asked to).
        """
        self._link(link)
        gid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid < 0:
            raise ValueError(f"obstacle {name!r} does not exist")
        fromto = np.zeros(6)
        return float(mujoco.mj_geomDistance(self.model, self.data, self._link_geoms[link], gid,
                                            10.0, fromto))

    # -------------------------------------------------------------- actions
    def apply_force(self, link: str, force, point=None) -> None:
        """Push ``link`` with a force at a point (a person's hand), held until changed.

        Parameters
        ----------
        link : str
        force : array, shape (3,)
            World-frame force, N.
        point : array, shape (3,), optional
            World position where it acts (default: the end of the link).
        """
        body = self._link(link)
        f = self._check_vec(force, "force", 3)
        p = self.link_end(link) if point is None else self._check_vec(point, "point", 3)
        self.data.xfrc_applied[body, :3] = f
        r = p - self.data.xipos[body]
        self.data.xfrc_applied[body, 3:] = (r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2],
                                            r[0] * f[1] - r[1] * f[0])

    def apply_wrench(self, link: str, force, torque, point=None) -> None:
        """Like :meth:`apply_force`, plus a pure torque (N m, world frame, shape (3,))."""
        self.apply_force(link, force, point)
        body = self._body_ids[link]
        self.data.xfrc_applied[body, 3:] += self._check_vec(torque, "torque", 3)

    def clear_forces(self) -> None:
        """Remove every push."""
        self.data.xfrc_applied[:] = 0.0

    def command_velocity(self, qdot_ref) -> None:
        """Set the joint-velocity reference of the inner loop, rad/s, shape (7,)."""
        self.qdot_ref = self._check_vec(qdot_ref, "qdot_ref")

    command = command_velocity  # the ArmDevice protocol's name

    def step(self, n: int = 1) -> None:
        """Advance ``n`` ticks of 1 ms with the inner velocity loop.

        After it, :attr:`last_tau` holds the motor torques applied during the last tick and
        :attr:`last_bias` the bias forces of the state that tick started from (what a momentum
        observer needs), and all kinematic quantities are those of the new state.
        """
        m, d = self.model, self.data
        for _ in range(n):
            q, qd = d.qpos, d.qvel
            # np.minimum/np.maximum: np.clip's values, without its per-call overhead
            self.q_ref = np.minimum(np.maximum(self.q_ref + self.qdot_ref * self.dt, -JOINT_LIMITS),
                                    JOINT_LIMITS)
            # Bound the integral (position) error so that a blocked arm does not wind up.
            self.q_ref = q + np.minimum(np.maximum(self.q_ref - q, -0.05), 0.05)
            mujoco.mj_fullM(m, d, self._M)
            tau = d.qfrc_bias + self._M @ (self.kv * (self.qdot_ref - qd)
                                           + self.kp * (self.q_ref - q))
            d.ctrl[:] = tau
            self.last_bias = d.qfrc_bias.copy()
            mujoco.mj_step2(m, d)
            self.last_tau = d.qfrc_actuator.copy()
            mujoco.mj_step1(m, d)
            self.time += self.dt


# ----------------------------------------------------------------------------- the person
@dataclass
class Hand:
    """A simulated person's hand on one link: a delayed impedance toward what they intend.

    ``F = sat(K (x_i + b - x_c(t - delay)) - D v_c(t - delay)) + noise``, with
    ``b' = k_i (x_i - x_c(t - delay))`` while that error is below ``integral_zone`` (the person,
    close to where they want the link, keeps pushing until it is there; ``|b| <= b_max``) and
    ``|F| <= f_max``; ``x_i`` is the intended position of the contact point
    (``intent(t, x_c_delayed)`` returns it, or None when the person does not touch the robot).

    Parameters
    ----------
    link : str
        Link held (the force acts at its end).
    intent : callable (t, x_seen) -> array (3,) or None
    stiffness, damping : float
        N/m and N s/m.
    f_max : float
        Force limit, N.
    delay : float
        Reaction delay, s.
    integral_gain : float
        1/s.
    b_max : float
        m.
    integral_zone : float
        m.
    noise : float
        Standard deviation of the force noise, N (low-pass filtered at ~5 Hz).
    seed : int
    """
    link: str
    intent: Callable
    stiffness: float = 500.0
    damping: float = 30.0
    f_max: float = 25.0
    delay: float = 0.08
    integral_gain: float = 3.0
    b_max: float = 0.02
    integral_zone: float = 0.02
    noise: float = 0.2
    seed: int = 0
    _hist: list = field(default_factory=list, repr=False)

    def __post_init__(self):
        self._rng = np.random.default_rng(self.seed)
        self._b = np.zeros(3)
        self._n = np.zeros(3)
        self._hist = []

    def force(self, t: float, x_c, v_c, dt: float) -> np.ndarray:
        """The force (N, world frame, shape (3,)) the hand applies at time ``t`` (s)."""
        self._hist.append((np.array(x_c), np.array(v_c)))
        lag = int(round(self.delay / dt))
        if len(self._hist) > lag + 1:
            self._hist.pop(0)
        x_seen, v_seen = self._hist[0]
        x_i = self.intent(t, x_seen)
        self._n += (dt / 0.03) * (self._rng.normal(0.0, self.noise * np.sqrt(2 * 0.03 / dt), 3)
                                  - self._n)
        if x_i is None:
            self._b[:] = 0.0
            return np.zeros(3)
        err = np.asarray(x_i) - x_seen
        if np.linalg.norm(err) < self.integral_zone:
            self._b = np.clip(self._b + dt * self.integral_gain * err, -self.b_max, self.b_max)
        f = self.stiffness * (err + self._b) - self.damping * v_seen
        n = np.linalg.norm(f)
        if n > self.f_max:
            f *= self.f_max / n
        return f + self._n


class ArmWithHand:
    """The simulated arm with a person's hand on one link, as an
    :class:`liveteach.devices.ArmDevice`: every :meth:`step` first lets the hand push the end of
    its link (at time ``k dt`` of the k-th step, seeing that point's position and velocity), then
    steps the arm. The forces it applied are the ground truth of the loop's estimate.

    Parameters
    ----------
    arm : LWR4Arm
        Already where the execution starts.
    hand : Hand, optional
        None: nobody touches the robot (the forces are zero).
    """

    def __init__(self, arm: LWR4Arm, hand: Hand | None = None):
        if hand is not None:
            arm.link_end(hand.link)  # a clear error for a link that does not exist
        self.arm, self.hand = arm, hand
        self.n_dof, self.joint_limits, self.velocity_limits = (arm.n_dof, arm.joint_limits,
                                                               arm.velocity_limits)
        self.dt = arm.dt
        self._k = 0
        self._forces = []

    def read(self) -> ArmState:
        return self.arm.read()

    def mass_matrix(self) -> np.ndarray:
        return self.arm.mass_matrix()

    def jacobian(self, link: str) -> np.ndarray:
        return self.arm.jacobian(link)

    def link_end(self, link: str) -> np.ndarray:
        return self.arm.link_end(link)

    def ee_position(self) -> np.ndarray:
        return self.arm.ee_position()

    def ee_rotation(self) -> np.ndarray:
        return self.arm.ee_rotation()

    def ee_jacobian(self) -> np.ndarray:
        return self.arm.ee_jacobian()

    def command(self, qdot) -> None:
        self.arm.command(qdot)

    def step(self) -> None:
        """The hand's push (if any) for this step, then one step of the arm."""
        arm, hand = self.arm, self.hand
        if hand is None:
            f = np.zeros(3)
        else:
            f = hand.force(self._k * self.dt, arm.link_end(hand.link),
                           arm.jacobian(hand.link) @ arm.qvel, self.dt)
            arm.apply_force(hand.link, f)
        self._forces.append(f)
        self._k += 1
        arm.step()

    def true_forces(self) -> np.ndarray:
        """The hand's force at every step so far, N, world frame, shape (steps, 3)."""
        return np.asarray(self._forces).reshape(-1, 3)
