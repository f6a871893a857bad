"""The hardware seam: the state types and protocols the control loops use, with no MuJoCo.

A simulation (``liveteach.sim``) and real devices implement these; the loops in
``liveteach.runtime`` call nothing else on them.

The teleoperation seam (:class:`TeleopDevices`)
-----------------------------------------------
The loop runs on the slave's side. Per tick it calls, in this order:

1. :meth:`TeleopDevices.read`: the state as the controller receives it (the master's sample may
   come over a link: late, lost or corrupted, flagged in :class:`RigState`);
2. :meth:`TeleopDevices.local`: the same tick as each device measures it itself, before any
   link (the coupling's damping runs in the master's own haptic loop, on this velocity; the run
   log records this state);
3. :meth:`TeleopDevices.command`: the slave's velocity command and the master's display force;
4. :meth:`TeleopDevices.step`: the end of the tick (a simulation advances its world by one
   period; a real device sends the commands).

The master side is small on purpose (a person's browser or a haptic device plugs in here):
**hand force in** (``RigState.hand_force`` with the handle's position and velocity) and
**display force out** (``command``'s ``f_master``). Nothing else about the person crosses it.

What only a simulation has (caps on the holes, the simulated person's hand, fault episodes) is
on :class:`SimulatedTeleop`, which the scenarios use around the loop (through its hooks), never
the loop itself.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True, init=False)
class RigState:
    """One reading of both devices (all arrays shape (3,), world axes x, y, z).

    Attributes
    ----------
    t : float
        Time, s.
    master_pos, master_vel : array
        Handle position relative to the master's workspace centre (m) and velocity (m/s).
    hand_force : array
        Force of the operator's hand on the handle, N.
    slave_pos, slave_vel : array
        Peg tip position (m) and velocity (m/s) in the world frame.
    contact_force : array
        Force of the environment on the peg, N.
    master_valid : bool
        A new, finite master sample arrived this tick (always, without a link).
    master_age : float
        Seconds since the last valid master sample was taken (0 without a link; ``inf``
        before the first).
    slave_valid : bool
        The slave's sensor sample of this tick is new and finite.
    """

    t: float
    master_pos: np.ndarray
    master_vel: np.ndarray
    hand_force: np.ndarray
    slave_pos: np.ndarray
    slave_vel: np.ndarray
    contact_force: np.ndarray
    master_valid: bool = True
    master_age: float = 0.0
    slave_valid: bool = True

    def __init__(self, t, master_pos, master_vel, hand_force, slave_pos, slave_vel,
                 contact_force, master_valid=True, master_age=0.0, slave_valid=True):
        # the fields at once: a frozen dataclass's own __init__ sets each one through
        # object.__setattr__, which costs more on every 1 ms reading (docs/decisions.md,
        # "Three axes written out")
        self.__dict__.update(t=t, master_pos=master_pos, master_vel=master_vel,
                             hand_force=hand_force, slave_pos=slave_pos, slave_vel=slave_vel,
                             contact_force=contact_force, master_valid=master_valid,
                             master_age=master_age, slave_valid=slave_valid)

    def master_samples(self):
        """Every valid master sample that arrived this tick as ``(hand force (3,) N, handle
        velocity (3,) m/s)`` pairs, oldest first: an energy monitor takes each one, so that it
        counts per master sample. Without a link: this reading's one sample."""
        return ((self.hand_force, self.master_vel),)


class TeleopDevices(Protocol):
    """The device interface the teleoperation loop needs (simulated or real); see the module
    docstring for the order of the calls in a tick."""

    def read(self) -> RigState:
        """Current state of master and slave as the controller receives it."""

    def local(self) -> RigState:
        """This tick's state as each device measures it locally (after :meth:`read` of the same
        tick); equal to :meth:`read` when there is no link between master and controller."""

    def command(self, v_slave: np.ndarray, f_master: np.ndarray) -> None:
        """Set the slave's velocity command (m/s, (3,)) and the master's display force (N, (3,))."""

    def step(self) -> None:
        """End the tick: advance by one control period (1 ms)."""


class SimulatedTeleop(TeleopDevices, Protocol):
    """What a simulated rig has beyond :class:`TeleopDevices`: used by a scenario around the
    loop (the world's events, the simulated person), never by the loop.

    Attributes
    ----------
    episodes : list of (kind, t_start, t_end)
        Fault episodes injected so far (empty without fault injection).
    """

    episodes: list

    def set_cap(self, hole: int, on: bool = True) -> None:
        """Block (``on``) or open a hole (1-4) while the world runs."""

    def apply_hand_force(self, f_hand: np.ndarray) -> None:
        """The simulated person's hand force on the handle (N, (3,)), held until the next call."""


# ----------------------------------------------------------------------------- the arm
@dataclass(frozen=True)
class ArmState:
    """One reading of a torque-sensing arm's joints (what the KUKA LWR4's Fast Research Interface
    gives at 1 kHz), all arrays shape (n_dof,).

    Attributes
    ----------
    t : float
        Time, s.
    q, qdot : array
        Joint angles (rad) and velocities (rad/s).
    tau : array
        Joint torques the motors applied during the last control period, N m.
    bias : array
        ``C(q, qdot) qdot + g(q)`` of the state the last period started from, N m (with ``tau``,
        what a momentum observer needs).
    """

    t: float
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray
    bias: np.ndarray


class ArmDevice(Protocol):
    """The arm interface the arm loop (:class:`liveteach.runtime.arm.ArmLoop`) needs, simulated
    or real: the joint state, the robot model at the current state (inertia, link points and
    Jacobians, as a real arm's interface gives them), a joint velocity command and the step.

    Attributes
    ----------
    n_dof : int
    joint_limits : array, shape (n_dof,)
        Symmetric joint limits, rad: ``|q_i| <= joint_limits[i]``.
    velocity_limits : array, shape (n_dof,)
        Joint speed limits, rad/s.
    """

    n_dof: int
    joint_limits: np.ndarray
    velocity_limits: np.ndarray

    def read(self) -> ArmState:
        """The current joint state."""

    def mass_matrix(self) -> np.ndarray:
        """Joint-space inertia ``M(q)``, kg m^2, shape (n_dof, n_dof)."""

    def jacobian(self, link: str) -> np.ndarray:
        """Linear Jacobian of the end of ``link``, m/s per rad/s, shape (3, n_dof); a
        ``ValueError`` naming ``link`` if the arm has no such link."""

    def link_end(self, link: str) -> np.ndarray:
        """World position of the end of ``link``, m, shape (3,)."""

    def ee_position(self) -> np.ndarray:
        """End-effector position, m, shape (3,)."""

    def ee_rotation(self) -> np.ndarray:
        """End-effector orientation (world from flange), shape (3, 3)."""

    def ee_jacobian(self) -> np.ndarray:
        """End-effector Jacobian, linear rows over angular rows, shape (6, n_dof)."""

    def command(self, qdot: np.ndarray) -> None:
        """Set the joint velocity command, rad/s, shape (n_dof,), held until changed."""

    def step(self) -> None:
        """Advance by one control period (1 ms)."""
