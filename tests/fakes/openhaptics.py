"""A fake of pyOpenHaptics 1.0.1 (the PyPI wheel) over a fake PHANToM Omni, from its sources.

What it keeps of the real library (pyOpenHaptics/hd.py, hd_callback.py, hd_device.py,
hd_define.py, hdu_matrix.py) and of OpenHaptics' HD API it wraps:

- ``HapticDevice(callback, device_name="Default Device", scheduler_type="async")`` initialises
  the device (``init_device``: on failure it prints and returns None, and the constructor goes
  on: reading the vendor string then fails, ``None.decode()``: AttributeError), enables forces,
  starts the scheduler and schedules ``callback`` asynchronously. ``close()`` stops the
  scheduler and disables the device.
- ``hd_callback(f)`` wraps a function of no arguments into the C callback the scheduler calls
  at the servo rate (1 kHz) on its own thread: begin frame, ``f()``, end frame, then
  ``get_error()``: on an error the callback returns ``HD_CALLBACK_DONE`` and is never called
  again (the real ``get_error`` raises KeyError for codes it has no exception for, such as
  HD_COMM_ERROR; ctypes then returns 0, which is also HD_CALLBACK_DONE).
- ``hd.get_transform()`` is an ``hduMatrix`` ((c_double * 4) * 4, column-major): the stylus's
  position in mm is ``transform[3][0:3]``; OpenHaptics' frame is x right, y up, z towards the
  user. ``hd.set_force([fx, fy, fz])`` in N; above the device's nominal maximum force (3.3 N
  for the Omni) OpenHaptics' software force limit raises HD_EXCEEDED_MAX_FORCE (so the callback
  stops) and outputs no force.
- Unplugged: the device's calls fail with HD_COMM_ERROR, so the callback stops being scheduled.

The hardware side (:class:`Omni`, the module's ``HARDWARE``) is for the tests: ``position_mm``
is where the person holds the stylus, ``forces`` what the motors rendered, ``servo(n)`` runs n
servo ticks (manual mode: the first tick runs when the callback is scheduled, as the real
scheduler's first tick comes within 1 ms), or ``threaded=True`` runs them on a thread at ~1 kHz.
"""
from __future__ import annotations

import ctypes
import functools
import math
import sys
import threading
import time
import types

HD_SUCCESS = 0x000
HD_EXCEEDED_MAX_FORCE = 0x0201
HD_COMM_ERROR = 0x0302
HD_CALLBACK_DONE = 0
HD_CALLBACK_CONTINUE = 1
HD_BAD_HANDLE = 0x0104

hduMatrix = (ctypes.c_double * 4) * 4


class FakeClock:
    """A clock the servo ticks advance by 1 ms each (pass it to the adapter and the Omni)."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


class Omni:
    """The PHANToM Omni on the bus."""

    nominal_max_force = 3.3

    def __init__(self, plugged: bool = True, threaded: bool = False, clock: FakeClock = None):
        self.plugged = plugged
        self.threaded = threaded
        self.clock = clock
        self.position_mm = [0.0, 0.0, 0.0]
        self.forces: list = []          # every force the motors rendered, N
        self.error = HD_SUCCESS
        self.callbacks: list = []       # the scheduled callbacks still running
        self.running = False
        self.ticks = 0
        self._thread = None
        self._lock = threading.RLock()

    def servo(self, n: int = 1) -> None:
        """n servo ticks: each runs every scheduled callback once (1 ms apart)."""
        for _ in range(n):
            with self._lock:
                if self.clock is not None:
                    self.clock.t += 0.001
                self.ticks += 1
                for cb in list(self.callbacks):
                    if cb(None) == HD_CALLBACK_DONE:
                        self.callbacks.remove(cb)

    def unplug(self) -> None:
        self.plugged = False

    def schedule(self, cb) -> None:
        self.callbacks.append(cb)
        if not self.running:
            return
        if self.threaded:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, daemon=True)
                self._thread.start()
        else:
            self.servo(1)

    def _run(self) -> None:
        while self.running:
            self.servo(1)
            time.sleep(0.001)

    def stop(self) -> None:
        self.running = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None
        self.callbacks.clear()


HARDWARE = Omni()


# ----------------------------------------------------------------- pyOpenHaptics.hd
def init_device(name: str = "Default Device"):
    if not HARDWARE.plugged:
        print("Unable to initialize the device. Check the connection!")
        return None
    return 1


def get_transform():
    m = hduMatrix()
    for i in range(4):
        m[i][i] = 1.0
    if not HARDWARE.plugged:
        HARDWARE.error = HD_COMM_ERROR
        return m
    for i in range(3):
        m[3][i] = HARDWARE.position_mm[i]
    return m


def set_force(feedback) -> None:
    f = [float(v) for v in feedback]
    if not HARDWARE.plugged:
        HARDWARE.error = HD_COMM_ERROR
        return
    if math.sqrt(sum(v * v for v in f)) > HARDWARE.nominal_max_force + 1e-9:
        HARDWARE.error = HD_EXCEEDED_MAX_FORCE
        HARDWARE.forces.append([0.0, 0.0, 0.0])
        return
    HARDWARE.forces.append(f)


def get_error() -> bool:
    if HARDWARE.error == HD_SUCCESS:
        return False
    print(f"error 0x{HARDWARE.error:04x}: Error during the main scheduler.")
    HARDWARE.error = HD_SUCCESS
    return True


def get_buttons() -> int:
    return 0


def get_current_device() -> int:
    return 1


def begin_frame(id) -> None:
    pass


def end_frame(id) -> None:
    pass


def enable_force() -> None:
    print("Force feedback enabled!")


def start_scheduler() -> None:
    HARDWARE.running = True


def stop_scheduler() -> None:
    HARDWARE.stop()


def close_device(id) -> None:
    pass


def get_vendor() -> str:
    if not HARDWARE.plugged:
        raise AttributeError("'NoneType' object has no attribute 'decode'")
    return "SensAble Technologies"


def get_model() -> str:
    if not HARDWARE.plugged:
        raise AttributeError("'NoneType' object has no attribute 'decode'")
    return "PHANTOM Omni"


# ----------------------------------------------------------------- pyOpenHaptics.hd_callback
def hd_callback(input_function):
    @functools.wraps(input_function)
    def _callback(pUserData):
        begin_frame(get_current_device())
        input_function()
        end_frame(get_current_device())
        if get_error():
            return HD_CALLBACK_DONE
        return HD_CALLBACK_CONTINUE

    return _callback


def hdAsyncSheduler(callback) -> None:
    HARDWARE.schedule(callback)


def hdSyncSheduler(callback) -> None:
    HARDWARE.schedule(callback)


# ----------------------------------------------------------------- pyOpenHaptics.hd_device
class HapticDevice(object):
    def __init__(self, callback, device_name: str = "Default Device",
                 scheduler_type: str = "async"):
        print("Initializing haptic device with name {}".format(device_name))
        self.id = init_device(device_name)
        print("Intialized device! {}/{}".format(get_vendor(), get_model()))
        enable_force()
        start_scheduler()
        get_error()
        if scheduler_type == "async":
            hdAsyncSheduler(callback)
        else:
            hdSyncSheduler(callback)

    def close(self):
        stop_scheduler()
        close_device(self.id)


_HD = ("HD_SUCCESS", "HD_EXCEEDED_MAX_FORCE", "HD_COMM_ERROR", "HD_CALLBACK_DONE",
       "HD_CALLBACK_CONTINUE", "HD_BAD_HANDLE")


def install(monkeypatch, **omni) -> Omni:
    """Put the fake in ``sys.modules`` as ``pyOpenHaptics`` (``.hd``, ``.hd_callback``,
    ``.hd_device``) with a fresh :class:`Omni` (``Omni``'s keyword arguments); returns it."""
    global HARDWARE
    HARDWARE = Omni(**omni)
    me = sys.modules[__name__]
    mods = {n: types.ModuleType(n) for n in ("pyOpenHaptics", "pyOpenHaptics.hd",
                                             "pyOpenHaptics.hd_callback",
                                             "pyOpenHaptics.hd_device")}
    hd_names = ("init_device", "get_transform", "set_force", "get_error", "get_buttons",
                "get_current_device", "begin_frame", "end_frame", "enable_force",
                "start_scheduler", "stop_scheduler", "close_device", "get_vendor", "get_model")
    for n in hd_names + _HD:
        setattr(mods["pyOpenHaptics.hd"], n, getattr(me, n))
    for n in ("hd_callback", "hdAsyncSheduler", "hdSyncSheduler") + _HD:
        setattr(mods["pyOpenHaptics.hd_callback"], n, getattr(me, n))
    mods["pyOpenHaptics.hd_device"].HapticDevice = HapticDevice
    pkg = mods["pyOpenHaptics"]
    pkg.__path__ = []  # a package, so that `import pyOpenHaptics.hd` finds the submodules
    pkg.hd, pkg.hd_callback = mods["pyOpenHaptics.hd"], mods["pyOpenHaptics.hd_callback"]
    pkg.hd_device = mods["pyOpenHaptics.hd_device"]
    for n, m in mods.items():
        monkeypatch.setitem(sys.modules, n, m)
    return HARDWARE
