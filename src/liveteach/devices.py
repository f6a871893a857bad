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
