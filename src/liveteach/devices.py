"""The hardware seam: the state types and protocols the control loops use, with no MuJoCo.

A simulation (``liveteach.sim``) and real devices implement these; the loops in
``liveteach.runtime`` call nothing else on them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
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
    """

    t: float
    master_pos: np.ndarray
    master_vel: np.ndarray
    hand_force: np.ndarray
    slave_pos: np.ndarray
    slave_vel: np.ndarray
    contact_force: np.ndarray


class TeleopDevices(Protocol):
    """The device interface the teleoperation loop needs (simulated or real)."""

    def read(self) -> RigState:
        """Current state of master and slave."""

    def command(self, v_slave: np.ndarray, f_master: np.ndarray) -> None:
        """Set the slave's velocity command (m/s, (3,)) and the master's display force (N, (3,))."""

    def step(self) -> None:
        """Advance by one control period (1 ms)."""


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
