"""The person's hand: input devices behind one small interface (the master side of the seam).

In ``liveteach teach`` a person corrects the simulated rig's master handle. Each tick the loop
asks the person's device for the hand force on the simulated handle (N, (3,), world axes x, y, z
of :mod:`liveteach.sim.rig`: y up, the insertion axis; x to the right; z towards the person in
the top view) and passes it to ``rig.apply_hand_force``; it gives the device the display
(coupling) force ``f_master`` to render when the device has motors. :class:`HandInput` is that
contract; the adapters are

- ``"mouse"``: nothing to open (the viewer's Ctrl + drag perturbs the handle itself), so
  :func:`open_hand` gives ``None``;
- :class:`KeyboardHand`: keys held down give a constant force per axis, ramped;
- :class:`SpaceMouseHand`: a 3Dconnexion SpaceMouse through ``pyspacemouse`` (the
  ``spacemouse`` extra), its translation mapped to a force with a gain and a deadband;
- :class:`OmniHand`: a PHANToM Omni / Touch through ``pyOpenHaptics`` (the ``omni`` extra): the
  stylus is coupled to the simulated handle by a virtual spring-damper, and the stylus renders
  the coupling's reaction.

The hardware libraries are imported inside the adapters' ``open`` (this module imports only the
standard library and numpy, as the devices layer must); a missing one is a :class:`DeviceError`
that names the extra to install. A device that is gone mid-run (unplugged, its driver stopped)
makes :meth:`HandInput.hand_force` raise :class:`DeviceLost` with one line naming the device and
what to do; the loop treats it as a safe stop (zero hand force, then the session ends).
``docs/decisions.md`` ("Teaching with a device") says why pyspacemouse and not hidapi.

One tick of the loop with a device (``hand`` from :func:`open_hand`; None for the mouse)::

    st = rig.local()
    rig.apply_hand_force(hand.hand_force(st.t, st.master_pos, st.master_vel))  # DeviceLost: stop
    ...                                    # the teleoperation tick computes f_master
    hand.display(f_master)
"""
from __future__ import annotations

import threading
import time
from typing import Callable, Protocol

import numpy as np

#: the command that `DeviceLost` messages suggest (the CLI's words)
RESTART = "restart `liveteach teach`"

#: optional extras per device: what `pip install 'liveteach[EXTRA]'` adds
EXTRAS = {"spacemouse": "pyspacemouse", "omni": "pyOpenHaptics"}

#: the names :func:`open_hand` takes (``--device``)
DEVICES = ("mouse", "keyboard", "spacemouse", "omni")


class DeviceError(OSError):
    """A device cannot be opened: its driver module is missing, or no device answers."""


class DeviceLost(DeviceError):
    """A device that was open is gone (unplugged, driver stopped): a safe stop for the loop."""


def clip_norm(f: np.ndarray, limit: float) -> np.ndarray:
    """``f`` scaled down (direction kept) so that its Euclidean norm is at most ``limit``."""
    f = np.asarray(f, dtype=float)
    n = float(np.linalg.norm(f))
    return f * (limit / n) if n > limit else f


class HandInput(Protocol):
    """The person's device as the teaching loop sees it.

    Attributes
    ----------
    name : str
        What the device is called in messages ("SpaceMouse", "PHANToM Omni", ...).
    status : str
        ``"closed"`` before :meth:`open` and after :meth:`close`, ``"ok"`` while it works,
        ``"lost: <message>"`` once the device is gone.
    """

    name: str

    @property
    def status(self) -> str: ...

    def open(self) -> None:
        """Connect (a :class:`DeviceError` naming the extra or the device if that fails) and
        start any reading thread."""

    def hand_force(self, t: float, handle_pos: np.ndarray, handle_vel: np.ndarray) -> np.ndarray:
        """The person's force on the simulated handle this tick, N, (3,), world axes.

        ``t`` is the loop's time (s); ``handle_pos`` (m, relative to the master's workspace
        centre) and ``handle_vel`` (m/s) are the simulated handle's, (3,). Cheap and
        non-blocking (devices are read on their own thread). Raises :class:`DeviceLost` once the
        device is gone."""

    def display(self, f_master: np.ndarray) -> None:
        """The display (coupling) force on the master this tick, N, (3,): rendered by a device
        with motors, ignored by one without."""

    def close(self) -> None:
        """Stop rendering forces, stop the reading thread, release the device (idempotent)."""


class _Status:
    """The ``status`` bookkeeping the adapters share."""

    _open = False
    _lost: DeviceLost | None = None

    @property
    def status(self) -> str:
        if self._lost is not None:
            return f"lost: {self._lost}"
        return "ok" if self._open else "closed"

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _missing_driver(extra: str, err: BaseException) -> DeviceError:
    return DeviceError(f"--device {extra} needs the {EXTRAS[extra]} package ({err}): "
                       f"pip install 'liveteach[{extra}]', or use --device keyboard")


# ----------------------------------------------------------------------------- keyboard
#: key -> (axis, sign): arrows and w/a/s/d move in the plate's plane (Up/w away from the person,
#: -z; Down/s towards, +z; Left/a -x; Right/d +x), PageUp/r lifts (+y), PageDown/f pushes down
#: (-y, the insertion). The digits, P, Q and Backspace stay free for the viewer's commands.
KEY_AXES = {"up": (2, -1.0), "w": (2, -1.0), "down": (2, 1.0), "s": (2, 1.0),
            "left": (0, -1.0), "a": (0, -1.0), "right": (0, 1.0), "d": (0, 1.0),
            "pageup": (1, 1.0), "r": (1, 1.0), "pagedown": (1, -1.0), "f": (1, -1.0)}


def key_name(name: str) -> str:
    """A key's name as :data:`KEY_AXES` spells it: lower case, without "arrow", spaces, "_" or
    "-" (the browser's ``"ArrowUp"`` and ``"PageDown"``, GLFW's ``"page_up"`` all work)."""
    n = str(name).lower().replace("arrow", "")
    for c in " _-":
        n = n.replace(c, "")
    return n


class KeyboardHand(_Status):
    """Keys held down push the handle with a constant force per axis, ramped.

    A source with key-down and key-up events (a browser page) feeds them to :meth:`key`; one
    that gives presses only (MuJoCo's desktop viewer calls its key callback on a press and on
    the autorepeat, never on a release; a terminal in raw mode) calls :meth:`press`, which holds
    the key for ``hold`` s of loop time, renewed by the autorepeat. Each axis's force moves
    toward ``force`` N times the keys held on it (+1, -1, or 0 when none or both directions are
    held) at ``force / ramp`` N/s, so a press reaches the full force after ``ramp`` s and a
    release falls back to zero as fast: a step of force would jolt the handle (80 g) and the
    energy monitor would read the jolt as a push. ``|f_i| <= force`` on every axis at all times.

    Parameters
    ----------
    force : float
        Force per axis with a key held, N. 2 N moves the free handle and is a third of what the
        simulated person pushes with at most (``sim.operator``'s 6 N force limit).
    ramp : float
        Time from zero to ``force`` (and back), s.
    hold : float
        How long one :meth:`press` holds its key, s: longer than the usual autorepeat delay
        (0.25-0.6 s), so that holding a key down holds the force without a dip.
    """

    name = "keyboard"

    def __init__(self, force: float = 2.0, ramp: float = 0.25, hold: float = 0.65):
        if not force > 0 or not ramp > 0 or not hold > 0:
            raise ValueError(f"keyboard force, ramp and hold must be > 0, got {force!r}, "
                             f"{ramp!r}, {hold!r}")
        self.force = float(force)
        self.ramp = float(ramp)
        self.hold = float(hold)
        self._held: dict[str, bool] = {}
        self._pressed: set[str] = set()       # presses since the last tick
        self._until: dict[str, float] = {}    # key -> loop time its last press holds it until
        self._f = np.zeros(3)
        self._t: float | None = None

    def open(self) -> None:
        self._open = True

    def key(self, name: str, down: bool) -> bool:
        """A key went down (``down=True``) or up; False if the key moves nothing (ignored)."""
        n = key_name(name)
        if n not in KEY_AXES:
            return False
        self._held[n] = bool(down)
        return True

    def press(self, name: str) -> bool:
        """A key was pressed (or autorepeated) by a source without key-up events: it counts as
        held for ``hold`` s from the next tick; False if the key moves nothing (ignored)."""
        n = key_name(name)
        if n not in KEY_AXES:
            return False
        self._pressed.add(n)
        return True

    def target(self, t: float | None = None) -> np.ndarray:
        """The force the held keys ask for at loop time ``t`` (None: the last tick's), N, (3,)
        (before the ramp)."""
        t = self._t if t is None else t
        want = np.zeros(3)
        for n in KEY_AXES:
            if self._held.get(n, False) or (t is not None and t < self._until.get(n, -np.inf)):
                axis, sign = KEY_AXES[n]
                want[axis] += sign
        return self.force * np.clip(want, -1.0, 1.0)

    def hand_force(self, t, handle_pos=None, handle_vel=None) -> np.ndarray:
        t = float(t)
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        while self._pressed:
            self._until[self._pressed.pop()] = t + self.hold
        step = self.force / self.ramp * dt
        self._f = self._f + np.clip(self.target() - self._f, -step, step)
        return self._f.copy()

    def display(self, f_master) -> None:
        """A keyboard has no motors: ignored."""

    def close(self) -> None:
        self._held.clear()
        self._pressed.clear()
        self._until.clear()
        self._f = np.zeros(3)
        self._open = False


# ----------------------------------------------------------------------------- SpaceMouse
def deadband(u: np.ndarray, width: float) -> np.ndarray:
    """``u`` clipped to [-1, 1] with a deadband: 0 for ``|u| <= width``, then linear to +-1 at
    ``|u| = 1`` (continuous at the band's edge: ``sign(u) (|u| - width) / (1 - width)``)."""
    u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
    return np.sign(u) * np.maximum(np.abs(u) - width, 0.0) / (1.0 - width)


def spacemouse_force(x: float, y: float, z: float, gain: float, width: float) -> np.ndarray:
    """The hand force (N, (3,), the rig's world axes) for a SpaceMouse's translation ``x, y, z``
    (pyspacemouse's ``AxisConvention.HID_Z_UP``: x right, y away from the person, z up; each
    nominally in [-1, 1]).

    World x = puck x (right), world y = puck z (pull the cap up to lift, push it down to
    insert), world z = -puck y (push the cap away from you to move away, -z): a rotation, so
    the hand's direction is kept. Each axis goes through :func:`deadband` and is scaled by
    ``gain`` (N at full deflection), so ``|f_i| <= gain``. The rotations (roll, pitch, yaw) are
    unused: the master is a 3-DOF point.
    """
    return gain * deadband(np.array([x, z, -y], dtype=float), width)


class SpaceMouseHand(_Status):
    """A 3Dconnexion SpaceMouse through pyspacemouse: its cap's translation is the hand force.

    A reading thread polls the device (pyspacemouse's non-blocking ``read``, which processes at
    most one HID report per call and otherwise returns the last state) every ``poll`` s and
    keeps the latest translation; :meth:`hand_force` maps it with :func:`spacemouse_force`. A
    read that raises (easyhid's ``HIDException`` when hidapi's read fails, as on unplugging) ends
    the thread and makes the next :meth:`hand_force` raise :class:`DeviceLost`. A SpaceMouse has
    no motors: :meth:`display` is ignored.

    Parameters
    ----------
    gain : float
        Force at full deflection (a firm push on the cap), N per axis: 4 N, two thirds of the
        simulated person's 6 N limit.
    width : float
        Deadband, in deflection units (0.05: the cap's rest noise is a few counts of 350).
    device : str or None
        pyspacemouse's device name ("SpaceMouse Compact", ...); None: the first one found.
    poll : float
        Reading period of the thread, s.
    """

    name = "SpaceMouse"

    def __init__(self, gain: float = 4.0, width: float = 0.05, device: str | None = None,
                 poll: float = 0.002):
        if not gain > 0 or not 0 <= width < 1 or not poll > 0:
            raise ValueError(f"spacemouse gain must be > 0, width in [0, 1), poll > 0; got "
                             f"{gain!r}, {width!r}, {poll!r}")
        self.gain, self.width, self.device, self.poll = float(gain), float(width), device, poll
        self._dev = None
        self._axes = (0.0, 0.0, 0.0)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def open(self) -> None:
        if self._open:
            return
        try:
            import pyspacemouse
        except ImportError as e:
            raise _missing_driver("spacemouse", e) from e
        try:
            self._dev = pyspacemouse.open(nonblocking=True, device=self.device,
                                          axis_convention=pyspacemouse.AxisConvention.HID_Z_UP)
        except Exception as e:  # the library raises RuntimeError/ValueError/OSError
            raise DeviceError(f"no SpaceMouse found ({e}): plug one in (on Linux the user needs "
                              "read access to /dev/hidraw*, see the README), or use --device "
                              "keyboard") from e
        self._lost = None
        self._stop.clear()
        self._open = True
        self._thread = threading.Thread(target=self._read_loop, name="spacemouse", daemon=True)
        self._thread.start()

    def _read_loop(self) -> None:
        dev, last_t = self._dev, None
        while not self._stop.is_set():
            try:
                for _ in range(32):  # drain the reports that came since the last poll
                    s = dev.read()
                    if s is None or s.t == last_t:
                        break
                    last_t = s.t
                    self._axes = (float(s.x), float(s.y), float(s.z))
                if not dev.connected:
                    raise OSError("the device closed")
            except Exception as e:
                self._axes = (0.0, 0.0, 0.0)
                self._lost = DeviceLost(
                    f"SpaceMouse unplugged ({type(e).__name__}: {e}): plug it back in and "
                    f"{RESTART}, or use --device mouse")
                return
            self._stop.wait(self.poll)

    def hand_force(self, t, handle_pos=None, handle_vel=None) -> np.ndarray:
        if self._lost is not None:
            raise self._lost
        if not self._open:
            raise DeviceError("SpaceMouse is not open: call open() first")
        return spacemouse_force(*self._axes, gain=self.gain, width=self.width)

    def display(self, f_master) -> None:
        """A SpaceMouse has no motors: ignored."""

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None
        if self._dev is not None:
            try:
                self._dev.close()
            except Exception:  # an unplugged device may fail to close; it is gone either way
                pass
            self._dev = None
        self._axes = (0.0, 0.0, 0.0)
        self._open = False


# ----------------------------------------------------------------------------- PHANToM Omni
#: the Omni's nominal peak force, N (3D Systems' spec; its continuous force is 0.88 N)
OMNI_MAX_FORCE = 3.3


class OmniHand(_Status):
    """A PHANToM Omni / Touch through pyOpenHaptics: the stylus *is* the handle.

    The Omni has the same workspace as the simulated master (160 x 120 x 70 mm, which is why
    the rig is sized so), so the stylus stands for the simulated handle. They are joined by a
    virtual coupling, a spring-damper between the stylus's position mapped into the handle's
    workspace and the simulated handle::

        x_s = scale (p - p0) + x0            (p: stylus position, m, device frame)
        f_c = clip(k (x_s - x_h) + b (v_s - v_h), max_force)

    ``f_c`` is the person's force on the simulated handle (:meth:`hand_force`), and the Omni
    renders its reaction ``-f_c``. With the stylus still (``v_s = 0``) it is
    ``k (x_s - x_h) - b v_h``. The damper acts on the relative velocity, so stylus and handle
    moving together feel nothing (a damper on the handle's velocity alone would push the hand
    along its own motion). Both forces have the same norm limit, so the person feels exactly
    the force applied to the simulation (and the Omni's own limit is never exceeded: OpenHaptics
    stops the servo loop with ``HD_EXCEEDED_MAX_FORCE`` above its nominal peak).

    The display force (:meth:`display`) is *not* added to the rendered force: the loop applies
    it to the simulated handle, whose coupling spring then carries it to the stylus (at rest
    ``-f_c = f_master``); adding it as well would render it twice.

    OpenHaptics frame and units: x right, y up, z towards the user, mm, which are the rig's
    world axes (``p`` is the stylus's position in metres). ``p0`` and ``x0`` are taken at the
    first :meth:`hand_force` (the stylus where it is maps onto the handle where it is: no jump
    at the start) unless ``origin`` is given, which maps ``origin`` onto the workspace centre.

    The device is read and commanded in pyOpenHaptics' servo callback (OpenHaptics' scheduler,
    ~1 kHz on its own thread): it publishes the stylus's position and a velocity estimate
    (finite difference, low-passed with time constant ``velocity_tau``) and sets the latest
    ``-f_c``. If :meth:`hand_force` has not been called for ``lost_after`` s (the loop stopped),
    the callback renders zero. pyOpenHaptics' callback stops being scheduled after an
    OpenHaptics error (a communication error on unplugging, a device fault), so a stylus sample
    older than ``lost_after`` s is :class:`DeviceLost`.

    Parameters
    ----------
    stiffness, damping : float
        ``k`` (N/m) and ``b`` (N s/m). 300 N/m is under a third of the Omni's stiffness
        along its softest axis (~1 N/mm), and with the 80 g handle a 9.7 Hz coupling mode that
        2 N s/m damps (damping ratio 0.23 with the handle's own 0.3 N s/m, stylus held still).
    scale : float
        Handle metres per stylus metre (1: the workspaces are the same).
    origin : array (3,) or None
        Stylus position (m, device frame) that maps onto the workspace centre; None: the
        first reading maps onto the handle's position.
    max_force : float
        Norm limit of the coupling force and of the rendered force, N (the Omni's 3.3 N peak;
        lower it for long sessions: the continuous force is 0.88 N).
    lost_after : float
        Age (s) of the stylus's sample after which the device counts as gone.
    start_timeout : float
        Time (s) :meth:`open` waits for the first servo tick.
    velocity_tau : float
        Time constant (s, >= 0) of the low-pass on the stylus's finite-difference velocity.
    device_name : str
        OpenHaptics' device name ("Default Device" or the one set in Touch Setup).
    clock : callable
        Wall clock, s (``time.perf_counter``; the tests pass a fake).
    """

    name = "PHANToM Omni"

    def __init__(self, stiffness: float = 300.0, damping: float = 2.0, scale: float = 1.0,
                 origin=None, max_force: float = OMNI_MAX_FORCE, lost_after: float = 0.1,
                 start_timeout: float = 1.0, velocity_tau: float = 0.01,
                 device_name: str = "Default Device",
                 clock: Callable[[], float] = time.perf_counter):
        for key, v in (("stiffness", stiffness), ("scale", scale), ("max_force", max_force),
                       ("lost_after", lost_after), ("start_timeout", start_timeout)):
            if not v > 0:
                raise ValueError(f"omni {key} must be > 0, got {v!r}")
        if not damping >= 0 or not velocity_tau >= 0:
            raise ValueError(f"omni damping and velocity_tau must be >= 0, got {damping!r}, "
                             f"{velocity_tau!r}")
        self.stiffness, self.damping, self.scale = float(stiffness), float(damping), float(scale)
        self.origin = None if origin is None else np.asarray(origin, dtype=float).reshape(3)
        self.max_force, self.lost_after = float(max_force), float(lost_after)
        self.start_timeout, self.velocity_tau = float(start_timeout), float(velocity_tau)
        self.device_name, self._clock = device_name, clock
        self._device = None
        self._callback = None  # the C callback object: must outlive the scheduler
        self._sample = None    # (time, position (3,) m, velocity (3,) m/s), set by the servo
        self._render = (0.0, np.zeros(3))  # (time set, force (3,) N) for the servo to render
        self._map = None       # (p0, x0)
        self._f_master = np.zeros(3)
        self._servo_error: BaseException | None = None

    # -- the servo thread
    def _servo(self, hd) -> None:
        now = self._clock()
        try:
            tr = hd.get_transform()
            p = np.array([tr[3][0], tr[3][1], tr[3][2]], dtype=float) * 1e-3  # mm -> m
            prev = self._sample
            v = np.zeros(3)
            if prev is not None:
                dt = now - prev[0]
                v = prev[2]
                if dt > 0:
                    a = dt / (self.velocity_tau + dt)
                    v = v + a * ((p - prev[1]) / dt - v)
            self._sample = (now, p, v)
            t_set, f = self._render
            if not self._open or now - t_set > self.lost_after:
                f = np.zeros(3)
            hd.set_force([float(f[0]), float(f[1]), float(f[2])])
        except Exception as e:  # never let an exception out into OpenHaptics' C thread
            self._servo_error = e
            try:
                hd.set_force([0.0, 0.0, 0.0])
            except Exception:
                pass

    def open(self) -> None:
        if self._open:
            return
        try:
            import pyOpenHaptics.hd as hd
            from pyOpenHaptics.hd_callback import hd_callback
            from pyOpenHaptics.hd_device import HapticDevice
        except ImportError as e:
            raise _missing_driver("omni", e) from e
        except OSError as e:  # CDLL("libHD.so") at import: OpenHaptics is not installed
            raise DeviceError(f"PHANToM Omni: the OpenHaptics library is missing ({e}): install "
                              "3D Systems' OpenHaptics and the Touch driver (README), or use "
                              "--device keyboard") from e

        @hd_callback
        def servo():
            self._servo(hd)

        self._callback = servo
        self._sample, self._servo_error, self._lost, self._map = None, None, None, None
        self._render = (0.0, np.zeros(3))
        self._open = True
        try:  # pyOpenHaptics 1.0.1 goes on after a failed init and fails reading the vendor
            self._device = HapticDevice(callback=servo, device_name=self.device_name,
                                        scheduler_type="async")
        except Exception as e:
            self.close()
            raise DeviceError(f"no PHANToM Omni answered as {self.device_name!r} "
                              f"({type(e).__name__}: {e}): plug it in and check it in Touch "
                              "Setup / Touch Diagnostic, or use --device keyboard") from e
        deadline = time.monotonic() + self.start_timeout
        while self._sample is None and time.monotonic() < deadline:
            time.sleep(0.001)
        if getattr(self._device, "id", None) is None or self._sample is None:
            self.close()
            raise DeviceError(f"no PHANToM Omni answered as {self.device_name!r} within "
                              f"{self.start_timeout:g} s: plug it in and check it in Touch "
                              "Setup / Touch Diagnostic, or use --device keyboard")

    def coupling_force(self, handle_pos, handle_vel) -> np.ndarray:
        """``f_c`` (N, (3,)) from the latest stylus sample and the handle's state, without
        setting it for rendering (:meth:`hand_force` does both)."""
        _, p, v = self._sample
        x_h = np.asarray(handle_pos, dtype=float)
        if self._map is None:
            self._map = ((self.origin, np.zeros(3)) if self.origin is not None
                         else (p.copy(), x_h.copy()))
        p0, x0 = self._map
        x_s = self.scale * (p - p0) + x0
        v_s = self.scale * v
        f = (self.stiffness * (x_s - x_h)
             + self.damping * (v_s - np.asarray(handle_vel, dtype=float)))
        return clip_norm(f, self.max_force)

    def hand_force(self, t, handle_pos, handle_vel) -> np.ndarray:
        if self._lost is not None:
            raise self._lost
        if not self._open:
            raise DeviceError("PHANToM Omni is not open: call open() first")
        now = self._clock()
        sample = self._sample
        if self._servo_error is not None or sample is None or now - sample[0] > self.lost_after:
            why = (f"{type(self._servo_error).__name__}: {self._servo_error}"
                   if self._servo_error is not None
                   else f"no servo tick for {now - sample[0]:.2f} s")
            self._lost = DeviceLost(f"PHANToM Omni stopped answering ({why}; unplugged or a "
                                    f"driver error): plug it back in and {RESTART}, or use "
                                    "--device mouse")
            self._render = (0.0, np.zeros(3))
            raise self._lost
        f = self.coupling_force(handle_pos, handle_vel)
        self._render = (now, -f)
        return f

    def display(self, f_master) -> None:
        """Kept (``last_display``), not rendered: the coupling already carries it (see the class
        docstring)."""
        self._f_master = np.asarray(f_master, dtype=float).copy()

    @property
    def last_display(self) -> np.ndarray:
        """The last display force given to :meth:`display`, N, (3,)."""
        return self._f_master

    def close(self) -> None:
        self._render = (0.0, np.zeros(3))
        was_open, self._open = self._open, False  # the servo renders zero from now on
        if self._device is not None:
            try:
                if was_open:
                    time.sleep(0.003)  # a few servo ticks set the zero force
                self._device.close()
            except Exception:  # an unplugged device may fail to close; it is gone either way
                pass
            self._device = None


# ----------------------------------------------------------------------------- the factory
def open_hand(name: str, **options) -> HandInput | None:
    """Open the device ``--device name`` names, with the adapter's keyword ``options``.

    ``"mouse"`` gives ``None`` (the viewer's Ctrl + drag is the hand; nothing to open),
    ``"keyboard"`` a :class:`KeyboardHand`, ``"spacemouse"`` a :class:`SpaceMouseHand`,
    ``"omni"`` an :class:`OmniHand`, each opened. A ``ValueError`` for another name; a
    :class:`DeviceError` when the driver module is missing (naming the extra to install) or no
    device answers.
    """
    kinds = {"keyboard": KeyboardHand, "spacemouse": SpaceMouseHand, "omni": OmniHand}
    if name == "mouse":
        if options:
            raise ValueError(f"--device mouse takes no options, got {sorted(options)}")
        return None
    if name not in kinds:
        raise ValueError(f"--device must be one of {', '.join(DEVICES)}, got {name!r}")
    hand = kinds[name](**options)
    hand.open()
    return hand
