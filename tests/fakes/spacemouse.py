"""A fake of pyspacemouse 2.1 (and of the easyhid module it reads through), from their sources.

What it keeps of the real library (pyspacemouse/api.py, device.py, types.py, config_helpers.py of
the 2.1.0 wheel; easyhid/easyhid.py):

- ``pyspacemouse.open(callback=None, ..., nonblocking=True, device=None, device_index=0,
  device_spec=None, axis_convention=None)`` returns a ``SpaceMouseDevice``; with no supported
  device connected it raises ``RuntimeError("No connected or supported devices found.")``, with
  an unknown ``device`` name ``ValueError``; without ``axis_convention`` it warns
  (``DeprecationWarning``, the LEGACY convention).
- ``SpaceMouseDevice.read()`` processes at most one HID report per call and returns the state
  object (the same mutable ``SpaceMouseState`` every time); in non-blocking mode with no report
  pending it returns the last state unchanged (stale values, same ``t``). Axis values are the
  raw int16 counts divided by the device's ``axis_scale`` (350), so nominally in [-1, 1] but
  not clipped. ``t`` is ``timeit.default_timer()`` of the last report. Translation and rotation
  come in separate reports (channels 1 and 2).
- Unplugged: hidapi's read returns -1 and easyhid raises
  ``HIDException("Failed to read from HID device: -1")`` out of ``read()``; ``connected`` stays
  True (it only says whether ``close`` was called).
- Axis conventions (raw HID: +x right, +y towards the user, +z down): HID_Z_UP and LEGACY give
  x = HID x, y = -HID y, z = -HID z for the translations.

The hardware side (:class:`Hardware`, the module's ``HARDWARE``) is for the tests: ``move`` queues
the reports a push on the cap sends, ``unplug`` pulls the cable.
"""
from __future__ import annotations

import enum
import sys
import timeit
import types
import warnings
from collections import deque
from dataclasses import dataclass, field

easyhid = types.ModuleType("easyhid")


class HIDException(Exception):
    """easyhid's exception (a plain Exception, not an OSError)."""


easyhid.HIDException = HIDException


class AxisConvention(str, enum.Enum):
    LEGACY = "legacy"
    HID = "hid"
    HID_Z_UP = "hid_z_up"
    ROS = "ros"
    UNITY = "unity"


#: translation remaps from raw HID, output <- (source, sign) (config_helpers._HID_TO_CONVENTION)
_TRANSLATION = {AxisConvention.HID: {"x": ("x", 1), "y": ("y", 1), "z": ("z", 1)},
                AxisConvention.LEGACY: {"x": ("x", 1), "y": ("y", -1), "z": ("z", -1)},
                AxisConvention.HID_Z_UP: {"x": ("x", 1), "y": ("y", -1), "z": ("z", -1)}}

SUPPORTED = ("SpaceNavigator", "SpaceMouse Compact", "SpaceMouse Pro", "SpaceMouse Wireless")


@dataclass
class SpaceMouseState:
    t: float = -1.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    buttons: list = field(default_factory=list)


class Hardware:
    """The SpaceMouse on the USB bus: plugged or not, and the HID reports it has sent."""

    axis_scale = 350.0

    def __init__(self, name: str = "SpaceMouse Compact"):
        self.name = name
        self.plugged = True
        self.reports: deque = deque()
        self.opened_with: list = []  # the axis_convention of every open

    def move(self, hid_x: int, hid_y: int, hid_z: int, rx: int = 0, ry: int = 0, rz: int = 0):
        """The cap pushed: raw counts along the HID axes (+x right, +y towards the user, +z
        down); one translation and one rotation report, as the device sends them."""
        self.reports.append((1, (int(hid_x), int(hid_y), int(hid_z))))
        self.reports.append((2, (int(rx), int(ry), int(rz))))

    def unplug(self) -> None:
        self.plugged = False


HARDWARE = Hardware()


class SpaceMouseDevice:
    def __init__(self, hw: Hardware, convention: AxisConvention, nonblocking: bool):
        self._hw = hw
        self._conv = convention
        self._nonblocking = nonblocking
        self._open = True
        self._state = SpaceMouseState(buttons=[0, 0])

    @property
    def name(self) -> str:
        return self._hw.name

    @property
    def connected(self) -> bool:
        return self._open

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def read(self) -> SpaceMouseState:
        if not self._open:
            return self._state
        if not self._hw.plugged:
            raise HIDException("Failed to read from HID device: -1")
        if not self._hw.reports:
            if not self._nonblocking:
                raise AssertionError("a blocking read with nothing to read would hang")
            return self._state  # hid_read returned 0 bytes: easyhid gives None, state is stale
        channel, raw = self._hw.reports.popleft()
        if channel == 1:
            hid = dict(zip("xyz", raw))
            for out, (src, sign) in _TRANSLATION[self._conv].items():
                setattr(self._state, out, sign * hid[src] / self._hw.axis_scale)
        else:
            self._state.roll, self._state.pitch, self._state.yaw = (
                r / self._hw.axis_scale for r in raw)
        self._state.t = timeit.default_timer()
        return self._state

    def close(self) -> None:
        self._open = False


def open(callback=None, dof_callback=None, dof_callbacks=None, button_callback=None,
         button_callbacks=None, nonblocking=True, device=None, device_index=0, device_spec=None,
         axis_convention=None) -> SpaceMouseDevice:
    hw = HARDWARE
    if device is None:
        if not hw.plugged:
            raise RuntimeError("No connected or supported devices found.")
        device = hw.name
    if device not in SUPPORTED:
        raise ValueError(f"Unknown device: '{device}'. Available: {list(SUPPORTED)}")
    if not hw.plugged or device != hw.name:
        raise RuntimeError(f"Device '{device}' not found.")
    if axis_convention is None:
        warnings.warn("AxisConvention.LEGACY is deprecated for built-in device specs",
                      DeprecationWarning, stacklevel=2)
        axis_convention = AxisConvention.LEGACY
    axis_convention = AxisConvention(axis_convention)
    hw.opened_with.append(axis_convention)
    print(f"{device} found")
    return SpaceMouseDevice(hw, axis_convention, nonblocking)


def install(monkeypatch) -> Hardware:
    """Put this fake in ``sys.modules`` as ``pyspacemouse`` (and ``easyhid``) with a fresh
    SpaceMouse plugged in; returns its :class:`Hardware`."""
    global HARDWARE
    HARDWARE = Hardware()
    monkeypatch.setitem(sys.modules, "pyspacemouse", sys.modules[__name__])
    monkeypatch.setitem(sys.modules, "easyhid", easyhid)
    return HARDWARE
