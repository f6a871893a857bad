"""The person's input devices (``liveteach.devices.hands``) against fakes of their drivers
(``tests/fakes``): the force mappings' numbers, the keyboard's ramp, the Omni's virtual coupling
in closed form and its rendered-force clip, an unplugged device as DeviceLost, a missing driver
as DeviceError naming the extra."""
import ast
import importlib.abc
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fakes import openhaptics as fake_oh
from fakes import spacemouse as fake_sm
from liveteach.devices.hands import (DEVICES, KEY_AXES, OMNI_MAX_FORCE, DeviceError, DeviceLost,
                                     KeyboardHand, OmniHand, SpaceMouseHand, clip_norm, deadband,
                                     key_name, open_hand, spacemouse_force)

HANDS = Path(__file__).resolve().parents[1] / "src" / "liveteach" / "devices" / "hands.py"
Z3 = np.zeros(3)


def _wait(pred, timeout=5.0):
    """Poll ``pred`` (the adapters read on their own threads) until true or ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.002)
    return pred()


# ----------------------------------------------------------------------------- the seam
def test_devices_is_a_package_with_the_seam_unchanged():
    import liveteach.devices as d
    assert all(hasattr(d, n) for n in ("RigState", "TeleopDevices", "SimulatedTeleop",
                                       "ArmState", "ArmDevice"))
    assert Path(d.__file__).name == "__init__.py" and Path(d.__file__).parent.name == "devices"


def test_hardware_libraries_are_imported_only_inside_functions():
    """The devices layer imports numpy and the standard library at module level; the drivers
    only inside the adapters' open (so ``import liveteach.devices.hands`` works without them)."""
    tree = ast.parse(HANDS.read_text())
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    names = {a.name for n in top if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module for n in top if isinstance(n, ast.ImportFrom)}
    assert names <= {"__future__", "threading", "time", "typing", "numpy"}
    inner = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
             for a in n.names} | {n.module.split(".")[0] for n in ast.walk(tree)
                                  if isinstance(n, ast.ImportFrom) and n.module}
    assert {"pyspacemouse", "pyOpenHaptics"} <= inner
    code = ("import sys, liveteach.devices.hands; "
            "print(any(m in sys.modules for m in ('pyspacemouse', 'pyOpenHaptics', 'mujoco')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_every_adapter_has_the_interface():
    for cls in (KeyboardHand, SpaceMouseHand, OmniHand):
        for m in ("open", "hand_force", "display", "close"):
            assert callable(getattr(cls, m)), (cls, m)
        assert isinstance(cls.name, str) and cls().status == "closed"


# ----------------------------------------------------------------------------- factory
def test_open_hand_names():
    assert DEVICES == ("mouse", "keyboard", "spacemouse", "omni")
    assert open_hand("mouse") is None
    hand = open_hand("keyboard", force=1.0)
    assert isinstance(hand, KeyboardHand) and hand.status == "ok" and hand.force == 1.0
    with pytest.raises(ValueError, match="--device must be one of mouse, keyboard, spacemouse, "
                                         "omni, got 'joystick'"):
        open_hand("joystick")
    with pytest.raises(ValueError, match="keyboard force"):
        open_hand("keyboard", force=0)


@pytest.mark.parametrize("name, modules", [("spacemouse", ["pyspacemouse"]),
                                           ("omni", ["pyOpenHaptics", "pyOpenHaptics.hd"])])
def test_a_missing_driver_names_the_extra(monkeypatch, name, modules):
    for m in modules:
        monkeypatch.setitem(sys.modules, m, None)  # import raises ImportError
    with pytest.raises(DeviceError) as e:
        open_hand(name)
    msg = str(e.value)
    assert isinstance(e.value, OSError) and "\n" not in msg
    assert f"pip install 'liveteach[{name}]'" in msg and f"--device {name}" in msg


def test_omni_without_the_openhaptics_library_says_so(monkeypatch):
    """pyOpenHaptics loads libHD.so at import (ctypes.CDLL): OSError when it is not installed."""

    class NoLibHD(importlib.abc.MetaPathFinder):
        def find_spec(self, fullname, path, target=None):
            if fullname.split(".")[0] == "pyOpenHaptics":
                raise OSError("libHD.so: cannot open shared object file: No such file or "
                              "directory")

    for m in [m for m in sys.modules if m.split(".")[0] == "pyOpenHaptics"]:
        monkeypatch.delitem(sys.modules, m)
    monkeypatch.setattr(sys, "meta_path", [NoLibHD()] + sys.meta_path)
    with pytest.raises(DeviceError, match="OpenHaptics library is missing .*libHD.so.*install "
                                          "3D Systems' OpenHaptics"):
        OmniHand().open()


# ----------------------------------------------------------------------------- keyboard
def test_keyboard_ramp_numbers():
    kb = KeyboardHand(force=2.0, ramp=0.25)
    kb.open()
    assert kb.key("d", True)
    np.testing.assert_allclose(kb.hand_force(0.0, Z3, Z3), [0, 0, 0])    # first tick: no dt
    np.testing.assert_allclose(kb.hand_force(0.1, Z3, Z3), [0.8, 0, 0])  # 2 N / 0.25 s * 0.1 s
    np.testing.assert_allclose(kb.hand_force(0.3, Z3, Z3), [2.0, 0, 0])  # saturated
    kb.key("D", False)
    np.testing.assert_allclose(kb.hand_force(0.4, Z3, Z3), [1.2, 0, 0])  # ramps down too
    np.testing.assert_allclose(kb.hand_force(1.0, Z3, Z3), [0, 0, 0])
    assert not kb.key("x", True)  # moves nothing


def test_keyboard_presses_without_releases_hold_for_a_while():
    """MuJoCo's desktop viewer gives presses and autorepeats, no releases: a press holds its key
    0.65 s (longer than the autorepeat delay, so a key held down gives a steady force)."""
    kb = KeyboardHand(force=2.0, ramp=0.25, hold=0.65)
    kb.open()
    assert kb.press("Right") and not kb.press("x")
    np.testing.assert_allclose(kb.hand_force(0.0, Z3, Z3), Z3)
    np.testing.assert_allclose(kb.hand_force(0.1, Z3, Z3), [0.8, 0, 0])
    np.testing.assert_allclose(kb.hand_force(0.6, Z3, Z3), [2.0, 0, 0])
    np.testing.assert_allclose(kb.hand_force(0.66, Z3, Z3), [1.52, 0, 0])  # held until 0.65
    kb.close()
    kb.open()
    kb.press("w")                      # held down: the first press, then autorepeat from 0.5 s
    forces = []
    for i in range(41):
        t = 0.05 * i
        if 0.5 <= t <= 1.0:
            kb.press("w")
        forces.append(kb.hand_force(t, Z3, Z3)[2])
    np.testing.assert_allclose(forces[5:33], -2.0)   # steady from 0.25 s to 1.6 s
    assert forces[40] == 0.0                         # let go at 1.0 s: zero by 1.9 s


def test_keyboard_axis_map():
    """Browser and GLFW names; Up/w away (-z), PageUp/r lift (+y), opposite keys cancel."""
    assert key_name("ArrowUp") == "up" and key_name("page_down") == "pagedown"
    assert key_name("PageUp") == "pageup"
    kb = KeyboardHand(force=1.5, ramp=0.1)
    for keys, want in [(["ArrowUp"], [0, 0, -1.5]), (["s"], [0, 0, 1.5]),
                       (["ArrowLeft"], [-1.5, 0, 0]), (["PageUp"], [0, 1.5, 0]),
                       (["f"], [0, -1.5, 0]), (["a", "ArrowRight"], [0, 0, 0]),
                       (["w", "up", "d"], [1.5, 0, -1.5])]:
        kb.close()
        kb.open()
        for k in keys:
            kb.key(k, True)
        np.testing.assert_allclose(kb.target(), want)
        kb.hand_force(0.0, Z3, Z3)
        np.testing.assert_allclose(kb.hand_force(1.0, Z3, Z3), want)
    assert not set("pq0123456789") & set(KEY_AXES)  # the viewer's command keys stay free


@settings(max_examples=60)
@given(st.lists(st.tuples(st.sampled_from(sorted(KEY_AXES) + ["x"]),
                          st.sampled_from(["down", "up", "press"]), st.floats(0.0, 0.5)),
                max_size=40),
       st.floats(0.1, 6.0), st.floats(0.01, 1.0))
def test_keyboard_force_is_bounded_and_ramped(events, force, ramp):
    kb = KeyboardHand(force=force, ramp=ramp)
    kb.open()
    t, f = 0.0, kb.hand_force(0.0, Z3, Z3)
    for key, action, dt in events:
        if action == "press":
            kb.press(key)
        else:
            kb.key(key, action == "down")
        t += dt
        g = kb.hand_force(t, Z3, Z3)
        assert np.all(np.abs(g) <= force + 1e-12)
        assert np.all(np.abs(g - f) <= force / ramp * dt + 1e-9)  # never a step
        f = g
    for key in KEY_AXES:
        kb.key(key, False)
    kb.hand_force(t + kb.hold, Z3, Z3)
    np.testing.assert_array_equal(kb.hand_force(t + kb.hold + ramp + 1e-9, Z3, Z3), Z3)  # rest


# ----------------------------------------------------------------------------- SpaceMouse
def test_spacemouse_force_numbers():
    """Gain 4 N, deadband 0.05: 0.525 of deflection is half way through the live band, 2 N;
    world (x, y, z) = puck (x, z, -y) (HID_Z_UP: y away from the person, z up)."""
    np.testing.assert_allclose(spacemouse_force(0.525, 0, 0, 4.0, 0.05), [2.0, 0, 0])
    np.testing.assert_allclose(spacemouse_force(0, 0, 0.525, 4.0, 0.05), [0, 2.0, 0])
    np.testing.assert_allclose(spacemouse_force(0, 0.525, 0, 4.0, 0.05), [0, 0, -2.0])
    np.testing.assert_allclose(spacemouse_force(-1.3, 0.04, -0.05, 4.0, 0.05), [-4.0, 0, 0])
    np.testing.assert_allclose(deadband([0.05, 0.0500001, 1.0, -2.0], 0.05),
                               [0, 1e-7 / 0.95, 1.0, -1.0], atol=1e-12)


@settings(max_examples=100)
@given(st.lists(st.floats(-5, 5), min_size=3, max_size=3), st.floats(0.1, 10.0),
       st.floats(0.0, 0.5))
def test_spacemouse_force_is_bounded_and_zero_in_the_deadband(u, gain, width):
    f = spacemouse_force(*u, gain=gain, width=width)
    assert np.all(np.abs(f) <= gain * (1 + 1e-12))
    src = np.array([u[0], u[2], -u[1]])
    assert np.all(f[np.abs(src) <= width] == 0)
    assert np.all(np.sign(f) * np.sign(src) >= 0)  # never against the push
    small = np.clip(u, -width, width)
    np.testing.assert_array_equal(spacemouse_force(*small, gain=gain, width=width), Z3)


class _no_deprecation:
    """The adapter opts into an axis convention, so pyspacemouse's LEGACY warning never shows."""

    def __enter__(self):
        import warnings
        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("error", DeprecationWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)


@pytest.fixture
def spacemouse(monkeypatch):
    hw = fake_sm.install(monkeypatch)
    hands = []
    yield hw, hands
    for h in hands:
        h.close()


def test_spacemouse_through_the_fake(spacemouse):
    hw, hands = spacemouse
    with _no_deprecation():
        hand = open_hand("spacemouse")
    hands.append(hand)
    assert hw.opened_with == [fake_sm.AxisConvention.HID_Z_UP]
    assert hand.status == "ok"
    np.testing.assert_array_equal(hand.hand_force(0.0, Z3, Z3), Z3)
    # raw HID counts (/350): right 0.5, towards the user 0.5 (HID +y), up 1.0 (HID -z)
    hw.move(175, 175, -350, rx=100)
    want = [4 * 0.45 / 0.95, 4.0, 4 * 0.45 / 0.95]  # world z: towards the person, +z
    assert _wait(lambda: np.allclose(hand.hand_force(0.0, Z3, Z3), want))
    hw.move(0, 0, 0)  # let go: the device sends a zero report
    assert _wait(lambda: np.array_equal(hand.hand_force(0.0, Z3, Z3), Z3))
    hand.display(np.ones(3))  # no motors: ignored
    hand.close()
    assert hand.status == "closed"


def test_spacemouse_unplugged_is_device_lost(spacemouse):
    hw, hands = spacemouse
    hand = open_hand("spacemouse", gain=2.0)
    hands.append(hand)
    hw.move(350, 0, 0)
    assert _wait(lambda: hand.hand_force(0.0, Z3, Z3)[0] == 2.0)
    hw.unplug()

    def lost():
        try:
            hand.hand_force(0.0, Z3, Z3)
        except DeviceLost:
            return True
        return False

    assert _wait(lost)
    with pytest.raises(DeviceLost) as e:
        hand.hand_force(0.0, Z3, Z3)
    msg = str(e.value)
    assert isinstance(e.value, OSError) and "\n" not in msg
    assert msg.startswith("SpaceMouse unplugged (HIDException: Failed to read from HID device")
    assert msg.endswith("plug it back in and restart `liveteach teach`, or use --device mouse")
    assert hand.status == f"lost: {msg}"
    hand.close()  # closing a lost device is fine


def test_spacemouse_absent_is_a_clear_error(spacemouse):
    hw, _ = spacemouse
    hw.plugged = False
    with pytest.raises(DeviceError, match=r"no SpaceMouse found \(No connected or supported "
                                          r"devices found.\): plug one in .* --device keyboard"):
        open_hand("spacemouse")
    with pytest.raises(DeviceError, match="Unknown device: 'Joystick'"):
        SpaceMouseHand(device="Joystick").open()


# ----------------------------------------------------------------------------- Omni
@pytest.fixture
def omni(monkeypatch):
    clock = fake_oh.FakeClock()
    hw = fake_oh.install(monkeypatch, clock=clock)
    hands = []

    def make(**kw):
        hand = OmniHand(clock=clock, **kw)
        hand.open()
        hands.append(hand)
        return hand

    yield hw, clock, make
    for h in hands:
        h.close()


def test_omni_virtual_coupling_closed_form(omni):
    hw, clock, make = omni
    hw.position_mm = [10.0, 20.0, -5.0]
    hand = make(stiffness=300.0, damping=2.0)
    assert hw.ticks == 1 and hand.status == "ok"
    # the first call maps the stylus where it is onto the handle where it is: no jump
    np.testing.assert_allclose(hand.hand_force(0.0, Z3, Z3), Z3)
    hw.position_mm = [14.0, 18.0, -4.0]   # moved by (4, -2, 1) mm, then held still
    hw.servo(600)                          # the velocity estimate settles to 0
    x_h, v_h = np.array([0.001, 0.0, -0.002]), np.array([0.01, -0.02, 0.0])
    f = hand.hand_force(0.6, x_h, v_h)
    want = 300.0 * (np.array([0.004, -0.002, 0.001]) - x_h) - 2.0 * v_h  # k dx - b v
    np.testing.assert_allclose(f, want, atol=1e-12)
    np.testing.assert_allclose(want, [0.88, -0.56, 0.9])
    hw.servo(1)
    np.testing.assert_allclose(hw.forces[-1], -want, atol=1e-12)  # the Omni renders -f_c


def test_omni_damps_the_relative_velocity(omni):
    """The stylus moving at 50 mm/s along x, the handle with it: no damping force; handle
    still: -b (v_h - v_s) = +b v_s."""
    hw, clock, make = omni
    hand = make(stiffness=300.0, damping=2.0)
    hand.hand_force(0.0, Z3, Z3)
    for _ in range(400):
        hw.position_mm[0] += 0.05  # mm per 1 ms tick
        hw.servo(1)
    x_s = np.array([0.020, 0, 0])
    np.testing.assert_allclose(hand.hand_force(0.4, x_s, [0.05, 0, 0]), Z3, atol=1e-9)
    np.testing.assert_allclose(hand.hand_force(0.4, x_s, Z3), [2.0 * 0.05, 0, 0], atol=1e-9)


def test_omni_clips_the_force_the_omni_can_render(omni):
    """50 mm apart at 300 N/m is 15 N: both forces are clipped to 3.3 N along the same line,
    and the servo loop keeps running (above 3.3 N OpenHaptics stops it: the 5 N case)."""
    hw, clock, make = omni
    hand = make()
    hand.hand_force(0.0, Z3, Z3)
    hw.position_mm = [30.0, 0.0, 40.0]
    hw.servo(300)
    f = hand.hand_force(0.3, Z3, Z3)
    np.testing.assert_allclose(np.linalg.norm(f), OMNI_MAX_FORCE)
    np.testing.assert_allclose(f / np.linalg.norm(f), [0.6, 0, 0.8])
    hw.servo(50)
    np.testing.assert_allclose(hw.forces[-1], -f)
    assert len(hw.callbacks) == 1
    loud = make(max_force=5.0)  # a limit above the Omni's: the device stops the callback
    loud.hand_force(0.35, Z3, Z3)
    hw.position_mm = [60.0, 0.0, 80.0]
    hw.servo(2)
    loud.hand_force(0.352, Z3, Z3)
    hw.servo(2)
    assert hw.callbacks == [hand._callback]  # the loud one's callback was ended


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-200, 200), min_size=3, max_size=3),
       st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3),
       st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       st.floats(0.1, OMNI_MAX_FORCE))
def test_omni_forces_are_bounded_and_opposite(stylus_mm, x_h, v_h, limit):
    """For any stylus position (mm), handle state and limit: ``|f_c| <= limit``, the Omni
    renders exactly ``-f_c``, and its servo loop never stops; the handle on the stylus (with
    ``origin`` at the device's origin, ``x_s = p``) and still: zero force."""
    with pytest.MonkeyPatch.context() as mp:
        clock = fake_oh.FakeClock()
        hw = fake_oh.install(mp, clock=clock)
        hw.position_mm = list(stylus_mm)
        hand = OmniHand(clock=clock, max_force=limit, origin=Z3)
        hand.open()
        try:
            hw.servo(3)
            f = hand.hand_force(clock.t, x_h, v_h)
            assert np.linalg.norm(f) <= limit * (1 + 1e-12)
            hw.servo(1)
            np.testing.assert_allclose(hw.forces[-1], -f)
            assert len(hw.callbacks) == 1
            at_rest = hand.hand_force(clock.t, np.array(stylus_mm) * 1e-3, Z3)
            np.testing.assert_allclose(at_rest, Z3, atol=1e-12)
        finally:
            hand.close()


def test_omni_display_is_not_rendered_twice(omni):
    hw, clock, make = omni
    hand = make()
    hand.hand_force(0.0, Z3, Z3)
    hw.servo(1)
    hand.display([1.0, -2.0, 0.5])  # the loop puts it on the simulated handle, not here
    f = hand.hand_force(0.001, Z3, Z3)
    hw.servo(5)
    np.testing.assert_allclose(hw.forces[-1], -f)
    np.testing.assert_allclose(hw.forces[-1], Z3)
    np.testing.assert_allclose(hand.last_display, [1.0, -2.0, 0.5])


def test_omni_renders_zero_when_the_loop_stops_asking(omni):
    hw, clock, make = omni
    hand = make(lost_after=0.1)
    hand.hand_force(0.0, Z3, Z3)
    hw.position_mm = [5.0, 0.0, 0.0]
    hw.servo(600)  # held still: the velocity estimate settles
    hand.hand_force(0.6, Z3, Z3)
    hw.servo(1)
    np.testing.assert_allclose(hw.forces[-1], [-1.5, 0, 0])  # -(300 N/m * 5 mm)
    hw.servo(101)  # no hand_force for 0.101 s: the loop is gone, the motors let go
    np.testing.assert_allclose(hw.forces[-1], Z3)


def test_omni_unplugged_is_device_lost(omni):
    hw, clock, make = omni
    hand = make(lost_after=0.1)
    hand.hand_force(0.0, Z3, Z3)
    hw.unplug()
    hw.servo(1)
    assert hw.callbacks == []  # OpenHaptics' error ended the servo callback
    hw.servo(100)
    with pytest.raises(DeviceLost) as e:
        hand.hand_force(0.2, Z3, Z3)
    msg = str(e.value)
    assert isinstance(e.value, OSError) and "\n" not in msg
    assert msg.startswith("PHANToM Omni stopped answering (no servo tick for 0.10 s; unplugged")
    assert msg.endswith("plug it back in and restart `liveteach teach`, or use --device mouse")
    assert hand.status.startswith("lost: PHANToM Omni")
    with pytest.raises(DeviceLost):  # stays lost
        hand.hand_force(0.3, Z3, Z3)


def test_omni_absent_is_a_clear_error(omni):
    hw, clock, make = omni
    hw.plugged = False
    with pytest.raises(DeviceError, match="no PHANToM Omni answered as 'Default Device' "
                                          r"\(AttributeError: .*\): plug it in .*--device "
                                          "keyboard"):
        OmniHand(clock=clock).open()


def test_omni_close_lets_go(omni):
    hw, clock, make = omni
    hand = make()
    hand.close()
    assert hand.status == "closed" and not hw.running and hw.callbacks == []
    with pytest.raises(DeviceError, match="not open"):
        hand.hand_force(0.0, Z3, Z3)


def test_omni_on_its_servo_thread(monkeypatch):
    """The fake's scheduler on a thread at ~1 kHz with the real clock: forces flow, and an
    unplugged Omni is DeviceLost within a second."""
    hw = fake_oh.install(monkeypatch, threaded=True)
    hand = open_hand("omni", lost_after=0.1)
    try:
        assert np.all(np.isfinite(hand.hand_force(0.0, Z3, Z3)))
        hw.position_mm = [3.0, 0.0, 0.0]
        assert _wait(lambda: hand.hand_force(0.0, Z3, Z3)[0] > 0.8)
        assert _wait(lambda: len(hw.forces) > 0 and hw.forces[-1][0] < -0.8)
        hw.unplug()

        def lost():
            try:
                hand.hand_force(0.0, Z3, Z3)
            except DeviceLost:
                return True
            return False

        assert _wait(lost, timeout=2.0)
    finally:
        hand.close()


def test_clip_norm():
    np.testing.assert_allclose(clip_norm([3.0, 4.0, 0.0], 2.5), [1.5, 2.0, 0.0])
    np.testing.assert_allclose(clip_norm([0.3, 0.4, 0.0], 2.5), [0.3, 0.4, 0.0])


def test_omni_on_the_rig_follows_and_renders_the_display_force_once(omni):
    """The coupling on the MuJoCo rig (1 kHz, the servo ticking with the loop): the handle
    settles on a 20 mm step of the stylus, and with a display force of 1 N on the handle the
    stylus renders 1 N at rest, through the spring alone (``docs/decisions.md``)."""
    from liveteach.sim.rig import SimulatedRig
    hw, clock, make = omni
    rig = SimulatedRig()
    hand = make()

    def run(n, f_master):
        xs = []
        for _ in range(n):
            st = rig.local()
            rig.apply_hand_force(hand.hand_force(st.t, st.master_pos, st.master_vel))
            rig.command(Z3, f_master)
            hand.display(f_master)
            rig.step()
            hw.servo(1)
            xs.append(st.master_pos.copy())
        return np.array(xs)

    run(10, Z3)
    hw.position_mm = [20.0, 10.0, 0.0]
    xs = run(1000, Z3)
    np.testing.assert_allclose(xs[-1], [0.020, 0.010, 0.0], atol=2e-5)
    assert xs[:, 0].max() < 0.030                       # overshoot under 50 %
    assert max(np.linalg.norm(f) for f in hw.forces) <= OMNI_MAX_FORCE + 1e-12
    run(1500, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(hw.forces[-1], [1.0, 0.0, 0.0], atol=2e-3)
