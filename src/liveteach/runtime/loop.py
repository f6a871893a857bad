"""The control loop: one runner for every scenario, in simulated time or on the wall clock, with
per-tick timing statistics and learning that never runs inside a tick.

Clocks
------
- :class:`SimClock`: simulated time, ticks run back to back as fast as the machine allows; for
  experiments. Results never depend on the machine's speed (see :class:`liveteach.learning.worker.UpdateWorker`).
- :class:`RealClock`: paced at ``1/dt`` on ``time.perf_counter``: sleep coarsely until a margin
  before the tick's slot, then spin the last fraction. The OS wakes a sleeping thread late, and
  even short sleeps let the core idle, while a core that never idles keeps its clock and caches
  warm: the default spin is therefore the whole slot (the fewest missed deadlines and the
  shortest ticks; ``docs/decisions.md``, "runtime: RealClock spins the whole slot"). The loop
  sleeps only when more than a slot ahead, so its thread keeps a core to itself; the learning
  worker and the other threads need another one.
  A tick that starts more than a slot late re-anchors the schedule (one miss, then ticks on
  time again) instead of running the missed slots back to back, which would step the commanded
  velocity; ``catch_up=True`` keeps the fixed schedule.

For every tick the runner records its start lateness (start minus scheduled start), its compute
time, and whether it missed its deadline (ended after the end of its slot). Because of the
re-anchoring, the missed deadlines undercount a stall: a tick that stalls 30 ms is one or two
misses, but the run lost about 30 slots (the slots that had no tick). :meth:`TickStats.summary`
therefore also reports the run's wall time, the slots it lost (wall time / dt minus the ticks
run: the ticks a 1/dt loop would have run in that time and did not) and how many times the
schedule was re-anchored.

Learning runs off the control thread in :class:`liveteach.learning.worker.UpdateWorker`; the loop
only polls it at a tick boundary.
"""
from __future__ import annotations

import gc
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np


class SimClock:
    """Simulated time: tick k starts at ``k * dt``; nothing waits.

    Parameters
    ----------
    dt : float
        Tick period in seconds (1e-3 for 1 kHz).
    """

    realtime = False

    def __init__(self, dt: float = 1e-3):
        if not dt > 0:
            raise ValueError(f"dt must be > 0 seconds, got {dt!r}")
        self.dt = float(dt)

    def start(self) -> None:
        """Start the clock (nothing to do in simulated time)."""

    def wait_for_tick(self, k: int) -> float:
        """Return the lateness of tick ``k`` in seconds (always 0 in simulated time)."""
        return 0.0

    def elapsed(self, n_ticks: int) -> float:
        """Simulated time of ``n_ticks`` ticks (s): ``n_ticks * dt``."""
        return n_ticks * self.dt


#: how long before each tick a loop under ``SCHED_FIFO`` spins (s): the kernel wakes a real-time
#: thread on time, so it sleeps most of the slot and leaves the core to the other threads
RT_SPIN_S = 2e-4
#: the ``SCHED_FIFO`` priority ``liveteach teach`` asks for its loop where the OS allows it (the
#: missed ticks with a browser on the machine: benchmarks/results.md)
RT_PRIORITY = 10


class RealClock:
    """Wall-clock pacing at ``1/dt`` with coarse sleep and a final spin.

    Parameters
    ----------
    dt : float
        Tick period in seconds.
    spin_s : float, optional
        How long before a slot to stop sleeping and spin (seconds); default the whole slot.
    catch_up : bool
        False (default): a tick starting more than one slot late shifts the schedule by its
        lateness. True: keep the fixed schedule and run late ticks back to back.
    priority : int, optional
        Run the loop's thread under Linux's ``SCHED_FIFO`` at this priority (1-99) while it
        runs: the kernel then wakes it on time even with a busy machine (a browser rendering
        the view, say). Needs the right to (root, CAP_SYS_NICE or an rtprio limit); without it
        the loop runs at normal priority and :class:`TickStats` says why. Spin only part of the
        slot with it (``spin_s`` well under ``dt``): a real-time thread that spins whole slots
        takes its core from every other thread, and Linux throttles it for 50 ms of each second.
        None (default): normal priority.
    """

    realtime = True

    def __init__(self, dt: float = 1e-3, spin_s: float | None = None, catch_up: bool = False,
                 priority: int | None = None):
        if not dt > 0:
            raise ValueError(f"dt must be > 0 seconds, got {dt!r}")
        if priority is not None and not (isinstance(priority, int) and 1 <= priority <= 99):
            raise ValueError(f"priority must be an integer 1-99 (SCHED_FIFO), got {priority!r}")
        self.dt = float(dt)
        self.spin_s = self.dt if spin_s is None else float(spin_s)
        self.catch_up = bool(catch_up)
        self.priority = priority
        self.t0 = None
        self.t_start = None
        self.reanchored = 0
        self.reanchored_s = 0.0

    def start(self) -> None:
        """Start counting slots from now (and the re-anchor counts from zero)."""
        self.t0 = self.t_start = time.perf_counter()
        self.reanchored = 0
        self.reanchored_s = 0.0

    def elapsed(self, n_ticks: int) -> float:
        """Wall time (s) from :meth:`start` to the end of tick ``n_ticks - 1``'s slot, or to now
        if that tick ran past its slot's end."""
        if self.t_start is None:
            return 0.0
        return max(time.perf_counter(), self.t0 + n_ticks * self.dt) - self.t_start

    def wait_for_tick(self, k: int) -> float:
        """Wait until tick ``k``'s slot starts; return how late the tick starts (seconds, >= 0)."""
        if self.t0 is None:
            self.start()
        target = self.t0 + k * self.dt
        now = time.perf_counter()
        if target - now > self.spin_s:
            time.sleep(target - now - self.spin_s)
        while True:
            now = time.perf_counter()
            if now >= target:
                late = now - target
                if late > self.dt and not self.catch_up:
                    self.t0 += late
                    self.reanchored += 1
                    self.reanchored_s += late
                return late


def session_clock(dt: float, priority: int | None = None, spin_s: float | None = None):
    """The wall clock of a person's session: a :class:`RealClock` of period ``dt`` (s) under
    ``SCHED_FIFO`` at ``priority`` (spinning only :data:`RT_SPIN_S` of each slot unless
    ``spin_s`` says otherwise), or at normal priority spinning the whole slot (``priority``
    None)."""
    if spin_s is None and priority is not None:
        spin_s = RT_SPIN_S
    return RealClock(dt, spin_s=spin_s, priority=priority)


@dataclass
class TickStats:
    """Per-tick timing of a run.

    Attributes
    ----------
    lateness_s, compute_s : arrays, shape (n_ticks,), seconds
    missed : bool array, shape (n_ticks,): the tick ended after its slot
    events : dict name -> list of tick indices (for instance "handoff", "swap")
    elapsed_s : float or None
        Wall time of the run (s, from the clock's start to the end of the last tick's slot);
        simulated time for a :class:`SimClock`. None: ``n_ticks * dt``.
    reanchors : int
        How many times a :class:`RealClock` shifted its schedule after a late tick.
    scheduling : str
        How the loop's thread was scheduled: "normal", "SCHED_FIFO N", or why the asked
        priority could not be had.
    helper_threads : list of str
        The process's other Python threads that ran under ``SCHED_FIFO`` one below the loop
        for the run (see :func:`_raise_helpers`); empty at normal priority.
    """

    dt: float
    lateness_s: np.ndarray
    compute_s: np.ndarray
    missed: np.ndarray
    realtime: bool
    events: dict = field(default_factory=dict)
    elapsed_s: float | None = None
    reanchors: int = 0
    scheduling: str = "normal"
    helper_threads: list = field(default_factory=list)

    def mark(self, name: str, tick: int) -> None:
        """Record that event ``name`` happened at ``tick``."""
        self.events.setdefault(name, []).append(int(tick))

    def summary(self) -> dict:
        """p50/p99/max compute time and lateness (ms), misses, slots lost, re-anchors, and the
        compute time at event ticks.

        Returns
        -------
        dict, JSON-ready. ``missed_deadlines`` counts ticks that ended after their slot;
        ``elapsed_s`` is the run's wall time (s); ``slots_lost`` = round(elapsed_s / dt) minus
        the ticks run (>= 0; the slots in which no tick ran, which a re-anchored schedule does
        not count as misses); ``slots_lost_fraction`` = slots_lost / (ticks + slots_lost);
        ``reanchors`` how many times the schedule was shifted after a late tick.
        """
        c = self.compute_s * 1e3
        late = self.lateness_s * 1e3
        n = len(c)
        elapsed = n * self.dt if self.elapsed_s is None else float(self.elapsed_s)
        lost = max(0, int(round(elapsed / self.dt)) - n)
        out = {
            "clock": "real time" if self.realtime else "simulated time",
            "ticks": n, "dt_ms": self.dt * 1e3,
            "compute_ms": _percentiles(c),
            "lateness_ms": _percentiles(late),
            "missed_deadlines": int(self.missed.sum()),
            "missed_fraction": float(self.missed.mean()) if n else 0.0,
            "elapsed_s": elapsed,
            "slots_lost": lost,
            "slots_lost_fraction": lost / (n + lost) if n + lost else 0.0,
            "reanchors": int(self.reanchors),
            "scheduling": self.scheduling,
            "helper_threads": list(self.helper_threads),
        }
        for name, ticks in self.events.items():
            ticks = [t for t in ticks if 0 <= t < n]
            out[f"compute_ms_at_{name}"] = _percentiles(c[ticks]) if ticks else None
            out[f"{name}_count"] = len(ticks)
        return out

    def table(self) -> str:
        """A plain-text table of :meth:`summary` for the terminal."""
        return format_tick_summary(self.summary())


def format_tick_summary(s: dict) -> str:
    """A plain-text table of a :meth:`TickStats.summary` (also as read back from JSON)."""
    rows = [("compute time (ms)", s["compute_ms"]), ("start lateness (ms)", s["lateness_ms"])]
    for key in s:
        if key.startswith("compute_ms_at_") and s[key]:
            name = key[len("compute_ms_at_"):]
            rows.append((f"compute at {s.get(name + '_count', '')} {name} tick(s) (ms)", s[key]))
    lines = [f"tick timing, {s['clock']}, {s['ticks']} ticks of {s['dt_ms']:g} ms",
             f"{'':34s} {'p50':>8s} {'p99':>8s} {'max':>8s}"]
    for label, p in rows:
        lines.append(f"{label:34s} {p['p50']:8.4f} {p['p99']:8.4f} {p['max']:8.4f}")
    lines.append(f"missed deadlines: {s['missed_deadlines']} "
                 f"({100 * s['missed_fraction']:.3f}% of ticks)")
    if "slots_lost" in s:  # summaries written before these keys existed have none
        lines.append(f"slots lost: {s['slots_lost']} ({100 * s['slots_lost_fraction']:.3f}% of "
                     f"{s['elapsed_s']:.3f} s at {s['dt_ms']:g} ms: no tick ran in them); "
                     f"schedule re-anchored {s['reanchors']} time(s)")
    return "\n".join(lines)


def _raise_priority(priority: int | None, stats: TickStats):
    """Put the calling thread under ``SCHED_FIFO`` at ``priority`` (None: leave it); note the
    outcome in ``stats.scheduling``; return the function that puts the thread back, or None."""
    if priority is None:
        return None
    try:
        old_policy = os.sched_getscheduler(0)  # 0: the calling thread (Linux)
        old_param = os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as e:
        why = getattr(e, "strerror", None) or type(e).__name__
        stats.scheduling = f"normal (SCHED_FIFO {priority} refused: {why})"
        print(f"liveteach: the loop runs at normal priority: SCHED_FIFO {priority} was refused "
              f"({why}); run as root or give the user an rtprio limit", file=sys.stderr)
        return None
    stats.scheduling = f"SCHED_FIFO {priority}"
    restore_helpers = _raise_helpers(max(1, priority - 1), stats)

    def restore():
        restore_helpers()
        os.sched_setscheduler(0, old_policy, old_param)
    return restore


def _raise_helpers(priority: int, stats: TickStats):
    """Put the process's other Python threads that run at normal priority (a learner's worker,
    a presenter, a caller waiting for the run) under ``SCHED_FIFO`` at ``priority`` (one below
    the loop's); their names go into ``stats.helper_threads``. Returns the function that puts
    them back (threads that ended meanwhile are skipped).

    Why: they share the loop's GIL. A thread at normal priority that holds the GIL when a
    busier process (a software-rendering browser on the same cores) preempts it keeps the
    real-time loop waiting for milliseconds; one step below the loop it still yields the GIL
    within the switch interval and never takes the CPU from the loop (measured:
    ``docs/teaching.md``). A thread started during the run has its creator's policy (Linux):
    one that a tick or a raised helper starts stays real-time after the run; start helpers
    before it."""
    me = threading.get_ident()
    raised = []
    for th in threading.enumerate():
        tid = getattr(th, "native_id", None)
        if th.ident == me or tid is None or not th.is_alive():
            continue
        try:
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:
                continue  # someone chose its scheduling already
            old = os.sched_getparam(tid)
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except OSError:  # ended meanwhile, or not ours to change
            continue
        raised.append((tid, old))
        stats.helper_threads.append(th.name)

    def restore():
        for tid, old in raised:
            try:
                os.sched_setscheduler(tid, os.SCHED_OTHER, old)
            except OSError:  # the thread has ended
                pass
    return restore


def _percentiles(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0}
    p50, p99 = np.percentile(x, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(np.max(x))}


class ControlLoop:
    """Runs a tick function at a fixed rate on a clock and records its timing.

    Parameters
    ----------
    clock : SimClock or RealClock
    workers : list of UpdateWorker, optional
        Polled at the start of every tick, before the tick function, so that a finished model is
        swapped in at a tick boundary.
    watch : list of UpdateWorker, optional
        Workers polled by the tick function itself (for instance through a learner): not polled
        here, but their handoffs and swaps are marked in the run's statistics.
    """

    def __init__(self, clock, workers: list | None = None, watch: list | None = None):
        self.clock = clock
        self.workers = list(workers or [])
        self.watch = list(watch or [])

    def run(self, n_ticks: int, tick: Callable[[int], Any],
            progress: Callable[[int], None] | None = None,
            idle: Callable[[int], None] | None = None) -> TickStats:
        """Run ``tick(k)`` for ``k = 0 .. n_ticks - 1``.

        Parameters
        ----------
        n_ticks : int
        tick : callable(k) -> anything; returning ``False`` stops the loop early.
        progress : callable(k), optional, called every 100 ticks (outside the timed part).
        idle : callable(k), optional
            Called after every tick, outside its compute time, in the rest of its slot: work
            that must happen in the loop's thread but not inside a tick (a session log's flush).
            Keep it well under a slot: what it overruns shows as the next tick's lateness.

        Returns
        -------
        TickStats over the ticks that ran.
        """
        dt = self.clock.dt
        late = np.zeros(n_ticks)
        comp = np.zeros(n_ticks)
        missed = np.zeros(n_ticks, dtype=bool)
        stats = TickStats(dt, late, comp, missed, self.clock.realtime)
        for w in self.workers + self.watch:
            w.stats = stats
        realtime = self.clock.realtime
        if realtime:
            # A worker thread running Python code holds the GIL for up to the switch interval
            # (5 ms by default): hand it back within 0.1 ms. A garbage collection pass inside
            # a tick is a spike of milliseconds: no cyclic collection during the run.
            old_switch = sys.getswitchinterval()
            sys.setswitchinterval(1e-4)
            gc_was_enabled = gc.isenabled()
            gc.collect()
            gc.disable()
            restore = _raise_priority(getattr(self.clock, "priority", None), stats)
        self.clock.start()
        perf = time.perf_counter
        ran = n_ticks
        try:
            ran = self._loop(n_ticks, tick, progress, late, comp, missed, dt, perf, idle)
            if hasattr(self.clock, "elapsed"):
                stats.elapsed_s = self.clock.elapsed(ran)
            stats.reanchors = int(getattr(self.clock, "reanchored", 0))
        finally:
            if realtime:
                sys.setswitchinterval(old_switch)
                if gc_was_enabled:
                    gc.enable()
                if restore is not None:
                    restore()
        if ran < n_ticks:
            stats.lateness_s, stats.compute_s, stats.missed = late[:ran], comp[:ran], missed[:ran]
        return stats

    def _loop(self, n_ticks, tick, progress, late, comp, missed, dt, perf, idle=None) -> int:
        wait, workers = self.clock.wait_for_tick, self.workers
        for k in range(n_ticks):
            lk = wait(k)
            t0 = perf()
            for w in workers:
                w.poll(k)
            result = tick(k)
            ck = perf() - t0
            late[k], comp[k], missed[k] = lk, ck, lk + ck > dt
            if result is False:
                return k + 1
            if idle is not None:
                idle(k)
            if progress is not None and k % 100 == 0:
                progress(k)
        return n_ticks
