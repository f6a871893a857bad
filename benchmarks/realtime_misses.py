"""Where the real-time run's missed deadlines come from: one or more supervised cycles of the
peg-in-hole scenario on the wall clock, with the session recorder, per tick against the
recorder's log-chunk encodes and the hand-offs of chunks to the writer.

Usage: ``.venv/bin/python benchmarks/realtime_misses.py [CYCLES] [rec|norec]`` (default 1, rec).
Prints the misses, the ticks slower than 0.25 ms by their distance after the last chunk hand-off,
and each miss with the recorder event before it. A diagnostic, not part of ``make bench``: it
wraps two private methods of ``liveteach.storage.session.SessionLog``.

Measured 2026-12-13 with it: when the chunks were written by a writer thread, slow ticks were
10-20x more frequent 10-80 ms after a write, on tmpfs and without fsync too, and one cycle missed
35-80 deadlines with the recorder against 0-8 without. The cause was the thread itself (a thread
waking once a second beside an empty loop: 14-22 misses per 20,000 ticks; in a child process:
0-2), so the writes moved to ``liveteach.storage.writer_process.WriterProcess``: 1-19 misses per cycle.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from liveteach.storage import session as S  # noqa: E402
from liveteach.control.agent import GMRAgent  # noqa: E402
from liveteach.runtime.loop import RealClock  # noqa: E402
from liveteach.scenarios import peg_in_hole as pih  # noqa: E402
from liveteach.sim.operator import TaskPlan  # noqa: E402


def main(cycles: int = 1, record: bool = True) -> int:
    plan = TaskPlan()
    t, X, period = pih.record_demonstration(0, plan)
    models, _ = pih.fit_models(t, X, period)
    cap_t = pih.cap_time_after_last_insertion(GMRAgent(models), period, plan)
    events = []  # (perf_counter start, end, kind)
    rec = None
    if record:
        write, flush = S.SessionLog._hand_on, S.SessionLog.maybe_flush

        def timed_write(self, item):
            t0 = time.perf_counter()
            write(self, item)
            events.append((t0, time.perf_counter(), "write"))

        def timed_flush(self):
            t0 = time.perf_counter()
            busy = self._encoding is not None or self._clock() - self._last_flush >= self.flush_every
            flush(self)
            if busy:
                events.append((t0, time.perf_counter(), "encode"))
        S.SessionLog._hand_on, S.SessionLog.maybe_flush = timed_write, timed_flush
        rec = S.SessionRecorder(tempfile.mkdtemp(prefix="rt_misses_"), background=True)
        for i, m in enumerate(models):
            rec.original(m, i)
    clock = RealClock(1e-3)
    log = pih.supervise(models, period, cycles=cycles, cap_time=cap_t, learning=True, seed=0,
                        plan=plan, clock=clock, threaded=True, recorder=rec)
    if rec is not None:
        rec.close()
    st = log.extra["ticks"]
    late, comp, missed = st.lateness_s * 1e3, st.compute_s * 1e3, st.missed
    idx = np.flatnonzero(missed)
    sm = st.summary()
    print(f"{len(comp)} ticks, {len(idx)} missed ({100 * missed.mean():.3f} %), {sm['slots_lost']} "
          f"slots lost, {sm['reanchors']} re-anchors; compute p99 "
          f"{np.percentile(comp, 99):.3f} ms, max {comp.max():.3f} ms")
    ev = sorted(((a - clock.t0) * 1e3, (b - clock.t0) * 1e3, k) for a, b, k in events)
    writes = np.array([s for s, _, k in ev if k == "write"])
    if not len(writes):
        return 0

    def since_write(k):
        prev = writes[writes <= k]
        return k - prev[-1] if len(prev) else np.inf
    slow = np.flatnonzero((comp > 0.25) | (late > 0.2))
    for a, b in ((0, 10), (10, 30), (30, 80), (80, 1000)):
        n = sum(1 for k in slow if a <= since_write(k) < b)
        print(f"slow ticks {a}-{b} ms after a write: {n} ({n / (len(writes) * (b - a)) * 1e3:.1f} "
              f"per 1000 ticks)")
    starts = np.array([s for s, _, _ in ev])
    for k in idx:
        j = int(np.searchsorted(starts, k + 1)) - 1
        last = f"{ev[j][2]} {ev[j][0] - k:+.1f} ticks ({ev[j][1] - ev[j][0]:.2f} ms)" if j >= 0 else "-"
        print(f"  tick {k}: compute {comp[k]:.3f} late {late[k]:.3f} ms; last event: {last}")
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 1,
                  (sys.argv[2] if len(sys.argv) > 2 else "rec") == "rec"))
