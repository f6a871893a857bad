"""Benchmarks of the teleoperation loop: one control tick, and the whole default scenario.

The tick is what runs at 1 kHz, without the world's physics step: the phase, the agent (GMR
reference of the three axes, tabulated at each model swap; and, as a variant, three direct scalar
GMR queries), DAD, the velocity blend, the coupling force, and the learner's offer of the sample;
a third row adds the safety layer that every scenario run has (:mod:`liveteach.control.safety`).
The peer is the same tick written as users glue it today, with gmr's ``GMM.predict`` for the
three axes. The scenario row runs ``run_peg_in_hole`` with its defaults (workload included) and
reports simulated seconds per wall second. The real-time row runs it on the wall clock
(``liveteach peg-in-hole --realtime --no-workload``: 3 cycles at 1 kHz, learning on a worker
thread, the session recorded) and reports its tick timing against the 1 ms deadline: missed
deadlines, slots lost and re-anchors of the schedule (:meth:`liveteach.runtime.loop.TickStats.summary`).
The whole-simulated-tick row (:func:`sim_tick_rows`) times what a sweep pays per tick: MuJoCo step,
simulated person, safety layer and control tick (``sim_tick.py``), against the issue's target of
30 µs, or, with ``BENCH_BASELINE_SRC`` naming another tree's ``src`` folder (an older commit),
against that tree, the two run alternately in the same minutes.
"""
from __future__ import annotations

import tempfile
import time

import numpy as np

from bench_gmm import demonstration, median_spread, _row

TWO_PI = 2 * np.pi


def _models():
    import liveteach as lt
    X = demonstration(10.0, D=2)
    return [lt.GMM(20, periodic={0: TWO_PI}).fit(np.c_[X[:, 0], X[:, 1] + 0.01 * a])
            for a in range(3)]


def tick_rows(repeats: int) -> list[dict]:
    from gmr import GMM as GmrGMM
    from liveteach.control.authority import DynamicAuthority
    from liveteach.control.coupling import KinestheticCoupling
    from liveteach.control.agent import GMRAgent
    from liveteach.learning.learner import OnlineLearner
    models = _models()
    agent = GMRAgent(models)
    auth = DynamicAuthority(enabled=(False, True, False), dt=1e-3)
    coup = KinestheticCoupling(enabled=True)
    learner = OnlineLearner({1: models[1]}, 3000, 10.0, 0.7)
    rate = TWO_PI / 18.6
    rng = np.random.default_rng(0)
    x = np.array([0.0, 0.015, 0.0])
    f_hand = rng.normal(scale=0.2, size=(1000, 3))
    v_m = rng.normal(scale=0.01, size=(1000, 3))
    f_c = np.zeros(3)
    peers = [GmrGMM(20, priors=m.priors, means=m.means, covariances=m.covariances)
             for m in models]
    idx = np.array([0])
    state = {"k": 0}

    def tick_tabulated():
        k = state["k"] = (state["k"] + 1) % 1000
        t = k * 1e-3
        s = (rate * t) % TWO_PI
        v_a, ref = agent.velocity(s, rate, x)
        gamma = auth.update(f_hand[k], v_m[k])
        v_cmd = gamma * v_m[k] + (1.0 - gamma) * v_a
        f_m = coup(gamma, v_a, v_m[k], f_c)
        learner.offer(t, s, x, gamma)
        return v_cmd, f_m

    def tick_direct(predict):
        k = state["k"] = (state["k"] + 1) % 1000
        t = k * 1e-3
        s = (rate * t) % TWO_PI
        ref = np.array([predict(a, s) for a in range(3)])
        v_a = 10.0 * (ref - x)
        gamma = auth.update(f_hand[k], v_m[k])
        v_cmd = gamma * v_m[k] + (1.0 - gamma) * v_a
        f_m = coup(gamma, v_a, v_m[k], f_c)
        learner.offer(t, s, x, gamma)
        return v_cmd, f_m

    from liveteach.control.safety import (HoldLast, LinkMonitor, MasterWatchdog, SafeCommand,
                                          limit_force)
    safe = SafeCommand(np.array([-0.0975, -0.035, -0.1875]), np.array([0.0975, 0.235, 0.1875]),
                       MasterWatchdog(timeout=0.05))
    monitor, hold_x, hold_f = LinkMonitor(), HoldLast(x), HoldLast(f_c)

    def tick_safe():
        k = state["k"] = (state["k"] + 1) % 1000
        t = k * 1e-3
        s = (rate * t) % TWO_PI
        xs = hold_x(x)
        v_a, ref = agent.velocity(s, rate, xs)
        auth.update(f_hand[k], v_m[k])
        v_cmd = safe(auth.gamma, v_m[k], v_a, xs, 0.0, True)
        monitor.update(safe.watchdog.stale)
        f_m = limit_force(coup(safe.gamma, v_a, v_m[k], hold_f(f_c)))
        if safe.clear:
            learner.offer(t, s, xs, safe.gamma)
        return v_cmd, f_m

    ours_direct = lambda: tick_direct(lambda a, s: models[a].predict(s)[0])
    peer_direct = lambda: tick_direct(lambda a, s: peers[a].predict(idx, np.array([[s]]))[0, 0])
    peer = median_spread(peer_direct, repeats, 100)
    return [
        _row("one control tick (phase, tabulated GMR x3, DAD, blend, coupling, learner offer)",
             median_spread(tick_tabulated, repeats, 1000), "same tick with gmr predict x3", peer),
        _row("one control tick with three direct scalar GMR queries", median_spread(
            ours_direct, repeats, 1000), "same tick with gmr predict x3", peer),
        _row("the tabulated tick with the safety layer (watchdog, limits, workspace clamp, "
             "link monitor, held samples), as the scenario runs it", median_spread(
                 tick_safe, repeats, 1000), "same tick with gmr predict x3", peer),
    ]


def scenario_rows() -> list[dict]:
    from liveteach.scenarios.peg_in_hole import run_peg_in_hole
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        s = run_peg_in_hole(d, progress=False)
        wall = time.perf_counter() - t0
    sim = s["timing"]["simulated_s"]
    return [{"name": "default peg-in-hole scenario (demo, fit, 3 cycles, workload 3x3x3 cycles)",
             "ours_ms_median": wall * 1e3, "ours_ms_spread": 0.0, "peer": "real time",
             "peer_ms_median": sim * 1e3, "ratio": wall / sim,
             "note": f"{sim:.0f} simulated s in {wall:.1f} wall s: {sim / wall:.1f}x faster than "
                     f"real time"}]


def realtime_rows(time_scale: float = 1.0) -> list[dict]:
    """The real-time row: the default run's 3 supervised cycles on the wall clock (``time_scale``
    < 1 shortens the task, for a quick check of this function).

    The note gives the missed deadlines (ticks that ended after their slot) and, beside them,
    the slots lost (wall time / dt minus the ticks run: after a late tick the clock re-anchors
    its schedule, so a 30 ms stall is one or two misses but about 30 slots without a tick) and
    how many times the schedule was re-anchored.
    """
    from liveteach.scenarios.peg_in_hole import run_peg_in_hole
    with tempfile.TemporaryDirectory() as d:
        s = run_peg_in_hole(d, progress=False, realtime=True, workload=False, figures=False,
                            time_scale=time_scale)
    rt = s["realtime"]
    c, late = rt["compute_ms"], rt["lateness_ms"]
    none = {"max": float("nan")}  # a run without a handoff (too short) has no such entry
    at_h, at_s = rt.get("compute_ms_at_handoff") or none, rt.get("compute_ms_at_swap") or none
    scale = "" if time_scale == 1.0 else f", time scale {time_scale:g}"
    return [{"name": f"peg-in-hole on the wall clock at 1 kHz (--realtime --no-workload: 3 "
                     f"cycles{scale}, learning on, session recorded), p99 tick compute time",
             "ours_ms_median": c["p99"], "ours_ms_spread": 0.0, "peer": "tick deadline",
             "peer_ms_median": rt["dt_ms"], "ratio": c["p99"] / rt["dt_ms"],
             "note": f"{rt['ticks']} ticks: {rt['missed_deadlines']} missed "
                     f"({100 * rt['missed_fraction']:.3f} %), {rt['slots_lost']} slots lost "
                     f"({100 * rt['slots_lost_fraction']:.3f} % of {rt['elapsed_s']:.1f} s: no "
                     f"tick ran in them), schedule re-anchored {rt['reanchors']} times; compute "
                     f"p50 {c['p50']:.3f} ms, max {c['max']:.2f} ms; lateness p99 "
                     f"{late['p99']:.3f} ms, max "
                     f"{late['max']:.2f} ms; {rt.get('handoff_count', 0)} handoff ticks <= "
                     f"{at_h['max']:.3f} ms, {rt.get('swap_count', 0)} swap ticks <= "
                     f"{at_s['max']:.3f} ms; {s['updates']} updates"}]


SIM_TICK_TARGET_US = 30.0  #: the issue's target for the whole simulated tick (issue 18, item 5)


def sim_tick_rows(repeats: int = 3, baseline: str | None = None) -> list[dict]:
    """The whole simulated tick, µs: the best median over ``repeats`` runs of one cycle (the
    machine's load only adds time). ``baseline``: another tree's ``src`` folder (default the
    environment's ``BENCH_BASELINE_SRC``), run alternately with this one."""
    from trees import alternate, tick_row
    ours, base, baseline = alternate("sim_tick.py", repeats, baseline, "1")
    best = min(ours, key=lambda r: r["median_us"])
    wall = min(r["wall_us"] for r in ours)
    note = (f"{best['ticks']} ticks; best of {len(ours)} runs: median {best['median_us']:.1f} "
            f"µs, p10 {best['p10_us']:.1f} µs; the loop's wall time per tick (learning "
            f"updates and the machine's load included) {wall:.1f} µs")
    return [tick_row("whole simulated tick (MuJoCo step, simulated person, safety layer, control "
                     "tick; supervised peg-in-hole, 1 cycle), median per tick", ours, base,
                     baseline, note, "target (issue 18)", SIM_TICK_TARGET_US * 1e-3, "logs")]


def run(repeats: int = 15) -> list[dict]:
    """Tick rows, the whole simulated tick, the scenario row and the real-time row (see the
    module docstring)."""
    return tick_rows(repeats) + sim_tick_rows() + scenario_rows() + realtime_rows()
