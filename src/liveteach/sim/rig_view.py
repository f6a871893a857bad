"""The peg-in-hole rig as a person sees it: the rig's model turned upright for a viewer.

The rig's world has y up (the insertion axis, as the seed's y), but MuJoCo's viewers keep z up
on the screen: shown as it is, the plate would stand like a wall and a vertical drag would move
the handle along z. :class:`RigView` is a copy of the rig for display only: every body but the
caps sits in one body turned by ``R`` (rig y -> view z, rig z -> view -y), the master handle is
shown beside the plate (:data:`HANDLE_SHOWN_AT`, not 0.5 m away as in the rig; only where it is
drawn changes: its joints and their values are the rig's), and the caps (mocap bodies, which
must stay children of the world) are placed by turning their positions. A viewer mirrors
``RigView.data``; :meth:`RigView.update` copies the rig's state into it, :meth:`to_rig` turns a
pull measured in the view back into the rig's axes, :meth:`to_view` turns rig points for the
overlay.
"""
from __future__ import annotations

import re

import mujoco
import numpy as np

from liveteach.sim.rig import build_mjcf

#: rig -> view rotation (a quarter turn about x)
R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
#: ``R`` as a unit quaternion (w, x, y, z)
RQ = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])
#: where the master handle's workspace centre is drawn, rig coordinates (m): right of the plate
HANDLE_SHOWN_AT = np.array([0.13, 0.03, 0.0])


def view_mjcf() -> str:
    """The rig's MJCF with its bodies turned upright (see the module docstring)."""
    xml = build_mjcf()
    head, rest = xml.split("<worldbody>", 1)
    body, tail = rest.split("</worldbody>", 1)
    # the caps are mocap bodies: they stay at the world level
    caps, others = [], []
    i = 0
    while True:
        j = body.find('<body name="cap', i)
        if j < 0:
            others.append(body[i:])
            break
        others.append(body[i:j])
        k = body.index("</body>", j) + len("</body>")
        caps.append(body[j:k])
        i = k
    inner = "".join(others)
    shown = " ".join(f"{v:.6g}" for v in HANDLE_SHOWN_AT)
    inner, n = re.subn(r'name="master" pos="[^"]*"', f'name="master" pos="{shown}"', inner)
    if n != 1:
        raise RuntimeError("the rig's MJCF changed: RigView found no master body to place")
    light = ('<light name="sun" pos="0 0.6 0.4" dir="0 -1 -0.6" directional="true" '
             'diffuse="0.7 0.7 0.7"/>')
    return (head + "<worldbody>" + light
            + '<body name="upright" quat="0.70710678 0.70710678 0 0">' + inner + "</body>"
            + "".join(caps) + "</worldbody>" + tail)


class RigView:
    """A display copy of a :class:`~liveteach.sim.rig.SimulatedRig` (module docstring).

    Attributes
    ----------
    model : mujoco.MjModel
        Give this one to the viewer.
    data : mujoco.MjData
        What :meth:`update` fills; publish this one.
    """

    def __init__(self):
        self.model = mujoco.MjModel.from_xml_string(view_mjcf())
        self.data = mujoco.MjData(self.model)

    def update(self, rig_data: mujoco.MjData) -> mujoco.MjData:
        """Copy the rig's time, joints, velocities, controls and caps into :attr:`data`;
        returns it (cheap: a few small copies)."""
        d = self.data
        d.time = rig_data.time
        d.qpos[:] = rig_data.qpos
        d.qvel[:] = rig_data.qvel
        d.ctrl[:] = rig_data.ctrl
        np.matmul(rig_data.mocap_pos, R.T, out=d.mocap_pos)
        for i in range(len(d.mocap_quat)):
            mujoco.mju_mulQuat(d.mocap_quat[i], RQ, rig_data.mocap_quat[i])
        return d

    @staticmethod
    def to_rig(v) -> np.ndarray:
        """A vector measured in the view (a pull, N), in the rig's axes; shape (3,)."""
        return R.T @ np.asarray(v, dtype=float)[:3]

    @staticmethod
    def to_view(points) -> np.ndarray:
        """Rig points (m, (n, 3) or (3,)) where the view draws them."""
        return np.asarray(points, dtype=float) @ R.T

    def handle_to_view(self, points) -> np.ndarray:
        """Handle positions relative to the master's centre (m, (n, 3)) where the view draws
        them."""
        return self.to_view(np.asarray(points, dtype=float) + HANDLE_SHOWN_AT)
