"""The control loop and the learning handoff (correctness only; timing is benchmarked)."""
import os
import threading
import time

import numpy as np
import pytest

from liveteach.learning.worker import UpdateWorker
from liveteach.runtime.loop import ControlLoop, RealClock, SimClock, format_tick_summary


def add(model, batch):
    return model + [float(np.sum(batch))]


def test_sim_time_swap_is_deterministic_and_in_order():
    seen = []
    worker = UpdateWorker(add, [], threaded=False, latency_ticks=3)

    def tick(k):
        seen.append(list(worker.model))
        if k in (10, 20):
            worker.submit(np.array([k]), k)

    stats = ControlLoop(SimClock(1e-3), [worker]).run(40, tick)
    # the old model until the swap tick, then exactly the worker's result
    assert seen[12] == [] and seen[13] == [10.0]
    assert seen[22] == [10.0] and seen[23] == [10.0, 20.0]
    assert [r.swapped_tick for r in worker.records] == [13, 23]
    assert stats.events["handoff"] == [10, 20] and stats.events["swap"] == [13, 23]
    assert worker.records[1].model is worker.model


def test_threaded_worker_loses_nothing_and_swaps_at_tick_start():
    swapped = []
    worker = UpdateWorker(add, [], threaded=True, on_swap=swapped.append)
    models_seen = []

    def tick(k):
        models_seen.append(worker.model)
        if k % 50 == 0 and k < 500:
            worker.submit(np.array([k]), k)
            time.sleep(2e-3)  # let the worker finish, as it would during a real tick gap

    ControlLoop(SimClock(1e-3), [worker]).run(600, tick)
    worker.drain()
    worker.close()
    assert worker._latest == [float(k) for k in range(0, 500, 50)]  # every batch, once, in order
    assert swapped, "no model was swapped in"
    for rec in swapped:
        # the swapped-in model is exactly the worker's result, first seen at its swap tick
        assert models_seen[rec.swapped_tick] is rec.model
        assert models_seen[rec.swapped_tick - 1] is not rec.model
        assert rec.swapped_tick > rec.submitted_tick


def test_failed_update_is_reported_and_loop_keeps_last_good_model():
    def flaky(model, batch):
        if batch[0] == 2:
            raise FloatingPointError("covariance not positive definite")
        return model + [int(batch[0])]

    worker = UpdateWorker(flaky, [], threaded=True)
    for i in range(4):
        worker.submit(np.array([i]), i)
    worker.drain()
    worker.poll(10)
    worker.close()
    assert worker.model == [0, 1, 3]
    assert len(worker.errors) == 1 and "positive definite" in worker.errors[0].error
    assert worker.errors[0].traceback and "FloatingPointError" in worker.errors[0].traceback


# Tests that measure wall-clock pacing run one at a time under pytest-xdist (--dist loadgroup).
timing = pytest.mark.xdist_group("wall_clock_timing")


@timing
def test_real_clock_paces_ticks():
    n, dt = 200, 1e-3
    starts = []
    clock = RealClock(dt)
    t0 = time.perf_counter()
    stats = ControlLoop(clock).run(n, lambda k: starts.append(time.perf_counter()))
    wall = time.perf_counter() - t0
    s = stats.summary()
    assert s["ticks"] == n and s["clock"] == "real time"
    # Paced: no tick starts before its slot, k * dt after the clock's start (an unpaced loop runs
    # these 200 empty ticks in well under 1 ms) ...
    since = np.array(starts) - clock.t_start
    assert np.all(since >= np.arange(n) * dt)
    assert wall >= (n - 1) * dt
    # ... and one slot apart: the median gap between tick starts is dt (a loop paced at 2 dt, or
    # unpaced, is far off). A loaded machine makes some ticks late (a gap of several slots, then
    # dt again after the re-anchor), not the median. (The wall time itself is no test of the
    # pacing on a shared machine: this run once took 1.26 s on a 2-core VM at load 9.)
    assert abs(np.median(np.diff(starts)) - dt) < 0.25 * dt
    # The wall time is n slots plus the ones lost to late ticks, each accounted by a re-anchor.
    assert (n - 1) * dt <= s["elapsed_s"] <= wall   # wall also holds the loop's set-up (gc)
    assert s["slots_lost"] == max(0, round(s["elapsed_s"] / dt) - n)
    assert abs(s["slots_lost"] - clock.reanchored_s / dt) <= 2 + 0.01 * n
    assert s["reanchors"] == int(np.sum(stats.lateness_s > dt))
    table = stats.table()
    assert "missed deadlines" in table and "slots lost" in table and "re-anchored" in table


def _stalled_run(catch_up, n=100, stall_at=50, stall_s=0.030, dt=1e-3):
    def tick(k):
        if k == stall_at:
            time.sleep(stall_s)

    clock = RealClock(dt, catch_up=catch_up)
    t0 = time.perf_counter()
    stats = ControlLoop(clock).run(n, tick)
    return stats, clock, time.perf_counter() - t0


@timing
def test_a_stall_counts_the_slots_it_lost_not_only_the_misses():
    """A tick that sleeps 30 ms: the re-anchored schedule counts it as two misses (the stalled
    tick and the late one after it), but about 29 slots had no tick; both are reported."""
    n, dt = 100, 1e-3
    stats, clock, wall = _stalled_run(catch_up=False)
    s = stats.summary()
    assert stats.missed[50] and stats.missed[51]           # the misses, counted as before
    assert s["missed_deadlines"] == int(stats.missed.sum()) >= 2
    assert stats.lateness_s[51] >= 0.029                    # the tick after the stall
    # One re-anchor for the stall (more only if this loaded machine was late elsewhere too).
    assert s["reanchors"] >= 1 and s["reanchors"] == int(np.sum(stats.lateness_s > dt))
    assert s["reanchors"] == clock.reanchored
    # Slots lost: wall time / dt minus the ticks run; at least the 29 the stall skipped, and
    # exactly what the re-anchors skipped.
    assert s["slots_lost"] >= 29
    assert abs(s["slots_lost"] - clock.reanchored_s / dt) <= 2 + 0.01 * n
    assert s["slots_lost"] <= wall / dt - n + 1           # wall: the test's own stopwatch
    assert s["slots_lost_fraction"] == pytest.approx(s["slots_lost"] / (n + s["slots_lost"]))
    assert f"slots lost: {s['slots_lost']} " in stats.table()


@timing
def test_with_catch_up_a_stall_is_many_misses_and_no_lost_slot():
    stats, clock, wall = _stalled_run(catch_up=True)
    s = stats.summary()
    # the late ticks ran back to back: no slot lost but what the last tick was late
    assert s["reanchors"] == 0 and s["slots_lost"] <= round(stats.lateness_s[-1] / 1e-3) + 2
    assert s["missed_deadlines"] >= 28                      # ... each after its deadline


def test_sim_clock_loses_no_slot_and_old_summaries_still_format():
    stats = ControlLoop(SimClock(1e-3)).run(100, lambda k: None)
    s = stats.summary()
    assert s["elapsed_s"] == pytest.approx(0.1) and s["slots_lost"] == 0 and s["reanchors"] == 0
    old = {k: v for k, v in s.items() if k not in ("elapsed_s", "slots_lost",
                                                   "slots_lost_fraction", "reanchors")}
    assert "missed deadlines: 0" in format_tick_summary(old)
    assert "slots lost" not in format_tick_summary(old)


@pytest.mark.xdist_group("wall_clock_timing")
@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling calls")
def test_real_time_priority_while_the_loop_runs_and_back_after():
    """``RealClock(priority=)``: the loop's thread is under SCHED_FIFO during the ticks (where the
    machine gives the right to; otherwise the stats say it was refused) and back to its old
    policy after the run."""
    before = os.sched_getscheduler(0)
    seen = []
    stats = ControlLoop(RealClock(1e-3, spin_s=2e-4, priority=10)).run(
        50, lambda k: seen.append(os.sched_getscheduler(0)))
    if stats.scheduling == "SCHED_FIFO 10":
        assert set(seen) == {os.SCHED_FIFO} and os.sched_getparam(0).sched_priority == 0
    else:
        assert stats.scheduling.startswith("normal (SCHED_FIFO 10 refused")
        assert set(seen) == {before}
    assert os.sched_getscheduler(0) == before
    assert stats.summary()["scheduling"] == stats.scheduling
    assert ControlLoop(RealClock(1e-3)).run(5, lambda k: None).scheduling == "normal"
    for bad in (0, 100, 1.5):
        with pytest.raises(ValueError, match="priority must be an integer 1-99"):
            RealClock(1e-3, priority=bad)


@pytest.mark.xdist_group("wall_clock_timing")
@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling calls")
def test_the_processs_other_threads_run_one_below_the_loop_and_back_after():
    """Under ``SCHED_FIFO`` N the process's other Python threads (they share the loop's GIL)
    run at FIFO N-1 for the run and at their old policy after it; the summary names them. A
    thread started during the run is not one of them: it has its creator's policy (Linux)."""
    import threading
    stop = threading.Event()
    helper = threading.Thread(target=stop.wait, name="lt-test-helper", daemon=True)
    helper.start()
    late = []
    seen = []

    def tick(k):
        if k == 10:
            t = threading.Thread(target=stop.wait, name="lt-test-late", daemon=True)
            t.start()
            late.append(t)
        seen.append((os.sched_getscheduler(helper.native_id),
                     os.sched_getparam(helper.native_id).sched_priority,
                     os.sched_getscheduler(late[0].native_id) if late else None))
    try:
        stats = ControlLoop(RealClock(1e-3, spin_s=2e-4, priority=10)).run(30, tick)
        after = os.sched_getscheduler(helper.native_id)
    finally:
        stop.set()
    assert after == os.SCHED_OTHER
    if stats.scheduling != "SCHED_FIFO 10":  # a machine that refuses real-time scheduling
        assert stats.helper_threads == [] and set(seen) == {(os.SCHED_OTHER, 0, None)} | {
            (os.SCHED_OTHER, 0, os.SCHED_OTHER)}
        return
    assert "lt-test-helper" in stats.helper_threads and "lt-test-late" not in \
        stats.helper_threads
    assert stats.summary()["helper_threads"] == stats.helper_threads
    assert {(p, q) for p, q, _ in seen} == {(os.SCHED_FIFO, 9)}
    assert {x for *_, x in seen[11:]} == {os.SCHED_FIFO}  # started by the loop's thread
    assert ControlLoop(RealClock(1e-3)).run(5, lambda k: None).helper_threads == []


def test_loop_stops_early_and_bad_parameters():
    stats = ControlLoop(SimClock()).run(100, lambda k: False if k == 9 else None)
    assert len(stats.compute_s) == 10
    with pytest.raises(ValueError, match="dt"):
        SimClock(0)
    with pytest.raises(ValueError, match="latency_ticks"):
        UpdateWorker(add, [], latency_ticks=0)


def test_prepare_runs_on_the_worker_and_failures_are_reported():
    import threading as th
    where = []

    def prepare(model):
        where.append(th.current_thread().name)
        if model == [3.0]:
            raise ValueError("model gives a non-finite reference")
        return len(model)

    worker = UpdateWorker(lambda m, b: [float(b[0])], [], threaded=True, prepare=prepare)
    worker.submit(np.array([1.0]), 0)
    worker.drain()
    rec = worker.poll(1)
    assert rec.prepared == 1 and where == ["liveteach-learner"]
    worker.submit(np.array([3.0]), 2)
    worker.drain()
    assert worker.poll(3) is None and "non-finite reference" in worker.errors[-1].error
    assert worker.model == [1.0]
    worker.close()


@timing
def test_supervised_run_on_the_wall_clock():
    """The peg-in-hole loop paced by RealClock (a short cycle; timing is benchmarked, not
    asserted)."""
    from liveteach.learning.learner_thread import ThreadedLearner
    from liveteach.scenarios import peg_in_hole as P
    from liveteach.sim.operator import TaskPlan
    plan = TaskPlan().scaled(0.12)
    t, X, period = P.record_demonstration(0, plan)
    models, _ = P.fit_models(t, X, period)
    log = P.supervise(models, period, cycles=1, blocked=(1,), cap_time=0.0, seed=0, plan=plan,
                      batch_size=200, clock=RealClock(1e-3), threaded=True)
    s = log.extra["ticks"].summary()
    assert s["clock"] == "real time" and s["ticks"] == len(log.t) == round(period / 1e-3)
    assert isinstance(log.learner, ThreadedLearner) and not log.learner.errors


def test_threaded_learning_in_the_supervised_loop():
    """One correction cycle with the learner on a worker thread: batches handed off, models
    swapped in at tick starts, each marked in the tick statistics."""
    from liveteach.scenarios import peg_in_hole as P
    from liveteach.sim.operator import TaskPlan
    plan = TaskPlan()
    t, X, period = P.record_demonstration(0, plan)
    models, _ = P.fit_models(t, X, period)
    log = P.supervise(models, period, cycles=1, blocked=(1,), cap_time=0.0, seed=0, plan=plan,
                      threaded=True)
    s = log.extra["ticks"].summary()
    submitted = sum(len(w.records) for w in log.learner.workers.values())
    assert submitted >= 1 and not log.learner.errors
    assert s["handoff_count"] == submitted
    assert s["swap_count"] == len(log.learner.updates()) >= 1
    for v in log.learner.updates():
        assert v.t_swapped > v.t_closed
    # the last model in use is the worker's last result
    assert log.learner.models[1] is log.learner.workers[1]._latest


@timing
def test_idle_hook_runs_between_ticks_outside_their_compute_time():
    calls = []

    def idle(k):
        calls.append(k)
        t = time.perf_counter()
        while time.perf_counter() - t < 3e-4:  # 0.3 ms of work between ticks
            pass

    stats = ControlLoop(RealClock(1e-3)).run(200, lambda k: None, idle=idle)
    assert calls == list(range(200))
    assert np.median(stats.compute_s) < 1e-4  # the idle work is not in the ticks
    stops = ControlLoop(SimClock()).run(10, lambda k: False if k == 4 else None, idle=calls.append)
    assert len(stops.compute_s) == 5 and calls[-1] == 3  # not after the tick that stopped
