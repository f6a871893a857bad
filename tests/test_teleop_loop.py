"""The teleoperation loop on devices that are not a simulation: it calls only the device
protocol (read, local, command, step, in that order), only the learners' common interface, and
the hooks; a dead master link ends the run with a safe stop."""
import numpy as np
import pytest

from liveteach.control.authority import DynamicAuthority
from liveteach.control.coupling import KinestheticCoupling
from liveteach.control.safety import HoldLast, LinkMonitor, MasterWatchdog, SafeCommand
from liveteach.devices import RigState
from liveteach.runtime.loop import SimClock
from liveteach.runtime.teleop import TeleopHooks, TeleopLoop, TeleopSafety

DT = 1e-3
REF = np.array([0.0, 0.01, 0.0])


class Devices:
    """Strict fake devices: only the protocol's four methods exist (anything else the loop asked
    for would raise AttributeError). The slave integrates its velocity command; the master link
    dies at ``dead_after`` (s): samples stop arriving and age."""

    __slots__ = ("t", "x", "calls", "dead_after", "f_master")

    def __init__(self, dead_after=np.inf):
        self.t, self.x, self.calls, self.dead_after = 0.0, np.zeros(3), [], dead_after
        self.f_master = None

    def read(self):
        self.calls.append("read")
        alive = self.t < self.dead_after
        z = np.zeros(3)
        return RigState(self.t, z, z, z, self.x.copy(), z, z, master_valid=alive,
                        master_age=0.0 if alive else self.t - self.dead_after)

    def local(self):
        self.calls.append("local")
        z = np.zeros(3)
        return RigState(self.t, z, z, np.full(3, 0.25), self.x.copy(), z, z)

    def command(self, v_slave, f_master):
        self.calls.append("command")
        self.x = self.x + np.asarray(v_slave) * DT
        self.f_master = np.array(f_master)

    def step(self):
        self.calls.append("step")
        self.t = round(self.t + DT, 9)


class Agent:
    __slots__ = ("models",)

    def __init__(self):
        self.models = {}

    def velocity(self, s, rate, x):
        return 10.0 * (REF - x), REF.copy()

    def set_model(self, axis, model, prepared):
        self.models[axis] = (model, prepared)


class Refusal:
    def __init__(self, reason):
        self.reason = reason


class Learner:
    """The learners' common interface and nothing else."""

    __slots__ = ("offers", "refusals", "prepared", "workers", "finished", "alpha")

    def __init__(self):
        self.offers, self.refusals, self.prepared, self.workers = [], [], {}, {}
        self.finished, self.alpha = False, 10.0

    def offer(self, t, s, x, gamma):
        self.offers.append(t)
        if len(self.offers) == 150:
            self.refusals.append(Refusal("too short"))

    def poll(self, t):
        return []

    def finish(self):
        self.finished = True


class Recorder:
    __slots__ = ("ticks", "events", "log")

    class _Log:
        auto_flush = True

    def __init__(self):
        self.ticks, self.events, self.log = 0, [], self._Log()

    def tick(self, t, s, gamma, master, slave, ref, hand):
        self.ticks += 1

    def event(self, kind, t, **kw):
        self.events.append((kind, t, kw))


class Hooks(TeleopHooks):
    def __init__(self):
        self.started, self.reports = [], []

    def start(self, t):
        self.started.append(t)

    def actuated(self, local, f_master):
        return np.array([0.0, 0.5, 0.0])

    def report(self, t, recorder):
        self.reports.append(t)


def _loop(devices, n, learner=None, recorder=None, hooks=None):
    safe = SafeCommand(np.full(3, -1.0), np.full(3, 1.0), MasterWatchdog(dt=DT))
    safety = TeleopSafety(safe, LinkMonitor(dt=DT), HoldLast(np.zeros(3)), HoldLast(np.zeros(3)),
                          3.3, settle_ticks=50)
    return TeleopLoop(devices, Agent(), DynamicAuthority(dt=DT), KinestheticCoupling(), safety,
                      learner, recorder, period=1.0, n_ticks=n, dt=DT,
                      master_offset=np.array([0.0, 1.0, 0.0]), hooks=hooks)


def test_the_loop_calls_only_the_device_protocol_in_order():
    dev, learner, rec, hooks = Devices(), Learner(), Recorder(), Hooks()
    log = _loop(dev, 300, learner, rec, hooks).run(SimClock(DT))
    assert dev.calls == ["read", "local", "command", "step"] * 300
    assert len(log.t) == 300 and log.stopped is None and log.ticks.summary()["ticks"] == 300
    np.testing.assert_allclose(log.t, np.arange(300) * DT)
    np.testing.assert_allclose(log.phase, 2 * np.pi * log.t)  # period 1 s
    # the hooks' hand force is the logged one; the handle is mapped by the offset
    np.testing.assert_array_equal(log.hand, np.tile([0.0, 0.5, 0.0], (300, 1)))
    np.testing.assert_array_equal(log.master, np.tile([0.0, 1.0, 0.0], (300, 1)))
    # the slave is driven towards the agent's reference (x' = 10 (ref - x) times the agent's
    # share of authority, (1 - gamma) > 0.8 on y: at least 1 - exp(-8 * 0.3) = 91 % of the way)
    assert 0.91 * REF[1] < log.slave[-1, 1] <= REF[1]
    assert hooks.started == list(log.t)
    assert learner.offers == list(log.t) and learner.finished
    assert rec.ticks == 300
    rejections = [e for e in rec.events if e[0] == "rejection"]
    assert rejections == [("rejection", 0.2, {"reason": "too short"})]
    assert hooks.reports == [0.0, 0.1, 0.2, pytest.approx(0.299)]


def test_a_dead_master_link_stops_the_run_safely():
    dev = Devices(dead_after=0.1)
    progress = []
    log = _loop(dev, 5000).run(SimClock(DT), progress=progress.append)
    assert log.stopped is not None and "master" in log.stopped["reason"]
    # the data stop at 0.1 s and are stale from the first tick more than the watchdog's 50 ms
    # after them (0.151 s); the monitor trips on the tick its run of stale ticks exceeds 1 s
    # (1001 ticks: 1.151 s); the command reaches zero, then the run settles for 50 ticks and ends
    assert log.stopped["t_s"] == pytest.approx(0.1 + 0.05 + 0.001 + 1.0, abs=1e-9)
    assert log.stopped["t_s"] < log.stopped["halted_t_s"] < log.t[-1]
    assert len(log.t) == round(log.stopped["halted_t_s"] / DT) + 51
    assert dev.f_master is not None and sum(progress) == 5000


def test_the_experiments_progress_bar_is_on_stderr_and_silenced(capsys):
    from liveteach.scenarios.peg_in_hole import progress_bar
    from liveteach.scenarios.peg_in_hole.experiment import stage
    bar = progress_bar(1000)
    stage(bar, "supervised execution")
    bar.update(1000)
    bar.close()
    out, err = capsys.readouterr()
    assert out == "" and "supervised execution" in err and "100%" in err
    bar = progress_bar(1000, enabled=False)
    bar.update(1000)
    bar.close()
    assert capsys.readouterr() == ("", "")


class HeldAuthority(DynamicAuthority):
    """The person holds the y axis the whole run (dominance 0.85 there): every tick's sample is
    buffered for learning."""

    def update(self, hand_force, master_velocity):
        self.gamma[:] = (0.0, 0.85, 0.0)
        return self.gamma.copy()


class VersionRecorder(Recorder):
    __slots__ = ("versions",)

    def __init__(self):
        super().__init__()
        self.versions = []

    def version(self, model, axis, **kw):
        self.versions.append((axis, kw["n_points"], kw["t"]))


@pytest.mark.parametrize("threaded", [False, True])
def test_what_the_last_ticks_taught_is_learned_and_recorded(threaded):
    """A session that ends while the person still holds the authority (1.5 s of samples, half a
    batch) or with a batch in flight loses nothing: the partial buffer is learned as the
    learner would on release, and the new version is swapped in and recorded."""
    import liveteach as lt
    from conftest import TWO_PI, rhythmic_demo
    from liveteach.learning.learner import OnlineLearner
    from liveteach.learning.learner_thread import ThreadedLearner
    model = lt.GMM(4, periodic={0: TWO_PI}, random_state=0).fit(rhythmic_demo(n=400))
    learner = (ThreadedLearner({1: model}, 3000, 10.0, 0.7, dt=DT, flush_on_release=True)
               if threaded else OnlineLearner({1: model}, 3000, 10.0, 0.7, flush_on_release=True))
    rec = VersionRecorder()
    loop = _loop(Devices(), 1500, learner, rec)
    loop.authority = HeldAuthority(dt=DT)
    loop.run(SimClock(DT))
    assert learner.buffered(1) == 0 and len(learner.updates(1)) == 1
    assert rec.versions == [(1, 1500, pytest.approx(1.5))]
    assert loop.agent.models[1][0] is learner.models[1] is not model
