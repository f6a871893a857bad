"""The teleoperation experiment end to end (seeded), its outputs, and bad input."""
import copy
import json
import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from liveteach import cli
from liveteach.control.agent import GMRAgent
from liveteach.storage.session import read_log
from liveteach.sim.rig import HOLE_CENTERS
from liveteach.scenarios.peg_in_hole import criteria as C
from liveteach.scenarios import peg_in_hole as P
from liveteach.scenarios.peg_in_hole.criteria import describe, judge
from liveteach.sim.operator import TaskPlan

# one xdist worker for the whole module: its module-scoped scenario runs are made once
pytestmark = pytest.mark.xdist_group("test_peg_in_hole")


def check_must_before(holes, locality, dom_first, dom_last, updates, threshold=0.7):
    """The criteria these tests applied before ``criteria.judge`` (kept as a reference: judge
    must be at least as strict)."""
    for h in holes:
        if h["depth_first_cycle_mm"] is None or not h["depth_first_cycle_mm"] > 5.0:
            return False
        if h["depth_last_cycle_mm"] is None:
            return False
        if h["blocked"] and not h["depth_last_cycle_mm"] <= -2.0:
            return False
        if not h["blocked"] and not h["depth_last_cycle_mm"] >= 0.8 * h["depth_first_cycle_mm"]:
            return False
    return locality < 2.0 and dom_first < threshold and dom_last < threshold and updates >= 1


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pih")
    s = P.run_peg_in_hole(out, workload=True, workload_operators=1, workload_cycles=1,
                          progress=False)
    return out, s


def test_default_run_meets_the_seed_claims(default_run):
    out, s = default_run
    assert s["config"]["blocked"] == [1] and s["config"]["batch_size"] == 3000
    assert judge(s) == [] and describe(s) == "ok"
    # measured (seed 0, the local correction): the blocked hole 15.2 mm above the plate, open
    # holes as in cycle 1, locality 0.18 mm RMS, 1.6 mm at the arc's edge, 0.06 mm beyond
    # 0.3 rad of it (the paper's M-step: -15.6 mm, 0.46, 3.15 and 0.14 mm)
    assert s["holes"][0]["depth_last_cycle_mm"] == pytest.approx(-15.2, abs=0.1)
    assert s["locality_rms_mm"] == pytest.approx(0.18, abs=0.01)
    assert s["locality_edge_max_mm"] == pytest.approx(1.60, abs=0.02)
    assert s["locality_max_mm"] == pytest.approx(0.057, abs=0.005)
    assert s["locality_rms_margin_rad"] == 0.0
    assert s["locality_max_margin_rad"] == C.LOCALITY_MAX_MARGIN_RAD
    # the operator took over in cycle 2 only
    assert s["dominance_max"]["per_cycle"][1] > 0.7
    assert all(s["config"]["period_s"] <= iv[0] < 2 * s["config"]["period_s"]
               for iv in s["operator"]["interventions"])
    assert s["rejected_samples"] == 0
    v = s["update_versions"][0]
    # learned when the batch closed, swapped in at the start of the next tick
    assert v["n_points"] == 3000 and v["t_swapped_s"] == pytest.approx(v["t_closed_s"] + 1e-3)
    # the update's own time is recorded (how long it takes is benchmarks/, not a test)
    assert s["update_ms"]["max"] >= s["update_ms"]["median"] > 0


def _gmr_1d(model, s):
    """E[y | phase s] of a (phase, y) GMM, written out here (wrapped phase differences) as an
    independent check of the agent's tables."""
    w, mu, S = model.priors, model.means, model.covariances
    d = np.mod(s[:, None] - mu[None, :, 0] + np.pi, 2 * np.pi) - np.pi  # (N, K)
    logp = np.log(w) - 0.5 * d ** 2 / S[:, 0, 0] - 0.5 * np.log(2 * np.pi * S[:, 0, 0])
    h = np.exp(logp - logp.max(axis=1, keepdims=True))
    h /= h.sum(axis=1, keepdims=True)
    return np.sum(h * (mu[:, 1] + S[:, 1, 0] / S[:, 0, 0] * d), axis=1)


def _depths(ref):
    """Depth below the plate top (mm) of the reference within 2 mm of each hole centre."""
    out = []
    for cx, cz in HOLE_CENTERS:
        near = np.hypot(ref[:, 0] - cx, ref[:, 2] - cz) < 0.002
        out.append(-1000 * ref[near, 1].min() if near.any() else None)
    return out


def test_outputs_are_written_from_measurements(default_run):
    """summary.json and table1.md recomputed from the run's own record (the session log and
    the model files in the output folder), not from the dict they were written from."""
    out, _ = default_run
    for f in ("fig3.png", "fig4.png", "fig5.png", "table1.md", "summary.json",
              "models/original_x.npz", "models/original_y.npz", "models/original_z.npz",
              "models/final_y.npz", "models/y_update_01.npz"):
        assert (out / f).is_file(), f
    from liveteach.models.gmm import GMM
    s = json.loads((out / "summary.json").read_text())
    log = read_log(out)
    t, phase, gamma, ref, slave = (log[k] for k in ("t", "phase", "gamma", "ref", "slave"))
    T, thr = s["config"]["period_s"], s["config"]["threshold"]
    assert len(t) == round(3 * T / 1e-3) and np.allclose(np.diff(t), 1e-3)
    cyc = np.floor(t / T + 1e-9).astype(int)
    # dominance per cycle
    per = [gamma[cyc == c, 1].max() for c in range(3)]
    assert s["dominance_max"]["per_cycle"] == pytest.approx(per, abs=1e-12)
    assert s["dominance_max"]["last_cycle"] == pytest.approx(per[-1], abs=1e-12)
    # hole depths of the executed reference, first and last cycle
    for c, key in ((0, "depth_first_cycle_mm"), (2, "depth_last_cycle_mm")):
        assert [h[key] for h in s["holes"]] == pytest.approx(_depths(ref[cyc == c]), abs=1e-9)
    # the final models' reference over a whole cycle: x and z original, y final
    grid = np.linspace(0, 2 * np.pi, 2048, endpoint=False)
    mod = {n: GMM.load(out / "models" / f"{n}.npz")
           for n in ("original_x", "original_y", "original_z", "final_y")}
    y0, y1 = _gmr_1d(mod["original_y"], grid), _gmr_1d(mod["final_y"], grid)
    final_ref = np.column_stack([_gmr_1d(mod["original_x"], grid), y1,
                                 _gmr_1d(mod["original_z"], grid)])
    assert [h["depth_final_model_mm"] for h in s["holes"]] == pytest.approx(
        _depths(final_ref), abs=1e-6)
    # the modified arcs: runs of ticks over the threshold (gaps under 0.5 s merged), from the
    # phase of a run's first tick to its last
    idx = np.flatnonzero(gamma[:, 1] > thr)
    runs = np.split(idx, np.flatnonzero(np.diff(t[idx]) > 0.5) + 1)
    arcs = [(phase[r[0]], phase[r[-1]]) for r in runs]
    assert len(arcs) == 1
    np.testing.assert_allclose(s["modified_phase_ranges"], arcs, atol=1e-12)

    def outside(margin):
        keep = np.ones(grid.size, bool)
        for a, b in arcs:
            keep &= np.mod(grid - (a - margin), 2 * np.pi) > np.mod(b - a, 2 * np.pi) + 2 * margin
        return keep

    change = 1000 * np.abs(y1 - y0)
    assert s["locality_rms_mm"] == pytest.approx(
        np.sqrt(np.mean(change[outside(0.0)] ** 2)), rel=1e-6)
    assert s["locality_edge_max_mm"] == pytest.approx(change[outside(0.0)].max(), rel=1e-6)
    m = s["locality_max_margin_rad"]
    assert s["locality_max_mm"] == pytest.approx(change[outside(m)].max(), rel=1e-6)
    # updates: one model file per update, the last one is the final model
    files = sorted((out / "models").glob("y_update_*.npz"))
    assert s["updates"] == len(files) == len(s["update_versions"]) >= 1
    np.testing.assert_array_equal(GMM.load(files[-1]).means, mod["final_y"].means)
    # table 1: the full demonstration refitted from the correction cycle's slave y in the log
    table = (out / "table1.md").read_text()
    full = [float(x) for x in re.search(
        r"\| Full demo\. \| ([\d.]+) \| (\d+) \| ([\d.]+) \|", table).groups()]
    mini = [float(x) for x in re.search(
        r"\| Mini-batch \| ([\d.]+) \| (\d+) \| ([\d.]+) \|", table).groups()]
    c2 = cyc == 1
    refit = GMM(s["config"]["n_components"], periodic={0: 2 * np.pi}, tol=P.FIT_TOL).fit(
        np.column_stack([phase[c2], slave[c2, 1]]))
    assert full[1] == refit.n_iter_ > 1
    np.testing.assert_allclose(GMM.load(out / "models" / "full_demo_refit_y.npz").means,
                               refit.means, atol=1e-9)
    # total = recording (the whole correction cycle) + the EM's wall time (idle)
    assert full[0] - full[2] == pytest.approx(c2.sum() * 1e-3, abs=1.5e-3)
    # the first batch: the first 3000 ticks over the threshold, learned with one EM step
    assert mini[1] == 1 and s["update_versions"][0]["n_points"] == 3000
    assert mini[0] - mini[2] == pytest.approx(t[idx[2999]] - t[idx[0]], abs=1.5e-3)
    assert mini[2] < full[2]
    assert s["update_versions"][0]["t_closed_s"] == t[idx[2999]]
    wl = s["workload"]
    assert set(wl) == set(P.CONDITIONS)
    for cond, m in wl.items():
        for key in ("operator_work_J", "time_in_control_s", "peak_force_N", "interventions"):
            assert m[key]["min"] <= m[key]["mean"] <= m[key]["max"]
        assert m["time_in_control_threshold"]["mean"] == s["config"]["threshold"] == 0.7
    assert wl["shared_teleoperation"]["updates"]["max"] == 0


def test_criteria_name_every_failure_of_a_doctored_summary(default_run):
    # the doctored summary: the operator corrects again in the last cycle, locality
    # 5 mm, the blocked hole entered 10 mm deep, hole 3 unreached in cycle 1 (the old
    # faults.outcome returned [] for it)
    _, s = default_run
    d = copy.deepcopy(s)
    d["dominance_max"]["last_cycle"] = d["dominance_max"]["per_cycle"][-1] = 0.86
    d["locality_rms_mm"] = 5.0
    d["holes"][0]["depth_last_cycle_mm"] = d["holes"][0]["depth_final_model_mm"] = 10.0
    d["holes"][2]["depth_first_cycle_mm"] = None
    assert judge(d) == [
        "hole 3 not reached in cycle 1",
        "last cycle: hole 1 entered 10.0 mm",
        "corrected again in the last cycle (dominance 0.86, threshold 0.70)",
        "final model: hole 1 entered 10.0 mm",
        "locality 5.0 mm RMS (limit 2.0)"]
    assert describe(d) == "; ".join(judge(d))
    # hole 3 is open: unreached in cycle 1, it is still judged in the last cycle (against the
    # least insertion, 80 % of 5 mm)
    d = copy.deepcopy(s)
    d["holes"][2]["depth_first_cycle_mm"] = 0.0
    d["holes"][2]["depth_last_cycle_mm"] = 3.0
    assert judge(d) == ["hole 3 only 0.0 mm deep in cycle 1 (limit 5.0)",
                        "last cycle: hole 3 lost depth: 3.0 mm (limit 4.0)"]


def test_criteria_blocked_hole_must_clear_the_cap(default_run):
    # the cap is 3 mm high: a reference 2.5 mm above the plate presses 0.5 mm into it (the old
    # criterion, 2 mm above the plate, passed it)
    _, s = default_run
    assert C.CAP_HEIGHT_MM == pytest.approx(3.0) and C.BLOCKED_MAX_DEPTH_MM == pytest.approx(-5.0)
    d = copy.deepcopy(s)
    d["holes"][0]["depth_last_cycle_mm"] = -2.5
    assert judge(d) == ["last cycle: hole 1 only 2.5 mm above the plate (limit 5.0: cap 3.0 + "
                        "margin 2.0)"]
    d["holes"][0]["depth_last_cycle_mm"] = -5.01
    assert judge(d) == []


def test_criteria_judge_the_largest_change_with_its_margin(default_run):
    _, s = default_run
    d = copy.deepcopy(s)
    d["locality_max_mm"] = 3.2  # the seed-0 spill, at RMS 0.46 mm
    assert judge(d) == ["largest change 3.2 mm beyond 0.30 rad of the arcs (limit 1.0)"]
    d["locality_max_margin_rad"] = 0.0  # measured at the arcs' edges: not the judged measure
    assert judge(d) == ["largest change measured within 0.00 rad of the arcs, not 0.30"]
    del d["locality_max_mm"]  # a summary written before the measure existed
    assert judge(d) == ["largest change outside the arcs not measured"]


def test_criteria_a_stopped_run_reports_the_model_it_left(default_run):
    _, s = default_run
    d = copy.deepcopy(s)
    d["stopped"] = {"t_s": 12.34, "halted_t_s": 12.59, "reason": "master link stale"}
    d["holes"][0]["depth_final_model_mm"] = 6.4
    d["locality_rms_mm"] = 2.28
    assert describe(d) == ("stopped safely at 12.3 s: master link stale; model left: hole 1 "
                           "entered 6.4 mm, locality 2.3 mm RMS (limit 2.0)")
    assert judge(d)[0] == "stopped safely at 12.3 s: master link stale"
    d = copy.deepcopy(s)
    d["stopped"] = {"t_s": 40.0, "halted_t_s": 40.25, "reason": "x"}
    assert describe(d) == "stopped safely at 40.0 s: x; model left: meets the criteria"


depth = st.one_of(st.none(), st.floats(-20, 20))


@settings(max_examples=300, deadline=None)
@given(first=st.lists(depth, min_size=4, max_size=4), last=st.lists(depth, min_size=4, max_size=4),
       blocked=st.sets(st.integers(1, 4), min_size=1, max_size=3),
       loc=st.floats(0, 4), dom=st.tuples(st.floats(0.1, 0.9), st.floats(0.1, 0.9)),
       updates=st.integers(0, 3))
def test_criteria_are_at_least_as_strict_as_the_tests_were(first, last, blocked, loc, dom,
                                                           updates):
    holes = [{"hole": h + 1, "blocked": h + 1 in blocked, "depth_first_cycle_mm": first[h],
              "depth_last_cycle_mm": last[h], "depth_final_model_mm": last[h]}
             for h in range(4)]
    summary = {"holes": holes, "locality_rms_mm": loc, "locality_max_mm": 0.1,
               "locality_max_margin_rad": C.LOCALITY_MAX_MARGIN_RAD,
               "dominance_max": list(dom), "updates": updates, "stopped": None}
    if not check_must_before(holes, loc, dom[0], dom[1], updates):
        assert judge(summary) != []


@pytest.fixture(scope="module")
def fits():
    """The original models of a seed's demonstration, fitted once per seed in this module."""
    cache = {}

    def fit(seed):
        if seed not in cache:
            plan = TaskPlan()
            t, X, T = P.record_demonstration(seed, plan)
            models, _ = P.fit_models(t, X, T)
            agent0 = GMRAgent(models)
            cache[seed] = (plan, models, T, agent0,
                           P.cap_time_after_last_insertion(agent0, T, plan))
        return cache[seed]
    return fit


@pytest.fixture(scope="module")
def fitted(fits):
    return fits(0)


#: the blocked-hole sets tested here: (1, 4), whose second correction ends right before the next
#: cycle's first, and (1, 2, 3), three in one cycle. Over the other seeds and sets the method's
#: success rate is the sweep's (`liveteach sweep peg-in-hole`, docs/reliability.md: 700 of 700
#: cells, (1, 2, 3) on seed 1 among them), not the suite's
BLOCKED_CASES = [((1, 4), 0), ((1, 2, 3), 0)]


@pytest.mark.parametrize("blocked, seed", BLOCKED_CASES)
def test_other_blocked_holes(fits, blocked, seed):
    # every pair of blocked holes; (1, 4) corrects hole 4 at the end of cycle 2, right before hole
    # 1 at the start of cycle 3: the authority must be back with the agent by the cycle boundary.
    # (1, 2, 3): three corrections in one cycle, ~75 mm of the handle's travel (HANDLE_START_Y);
    # with the local update (the default): the paper's M-step moves the rest of the skill by
    # 2.0-2.2 mm RMS after three corrections, just over the 2 mm limit (docs/reliability.md)
    plan, models, T, agent0, cap_t = fits(seed)
    log = P.supervise(models, T, cycles=3, blocked=blocked, cap_time=cap_t, plan=plan, seed=seed)
    m = P.measure_run(log, agent0, blocked, 0.7)
    assert judge(m) == []
    # one correction per blocked hole, all in cycle 2, each handed back (dominance under the
    # threshold) within a second, before the next correction starts
    iv = log.operator.log.interventions
    assert sorted(h for _, _, h, _ in iv) == list(blocked)
    for j, (t0, t1, h, kind) in enumerate(iv):
        assert T <= t0 < t1 < 2 * T + 1.0 and kind == "anticipated"
        t_next = iv[j + 1][0] if j + 1 < len(iv) else np.inf
        after = (log.t > t1) & (log.t < min(t1 + 1.0, t_next))
        assert log.gamma[after, 1].min() < 0.7
    # nothing is left unlearned: the last correction's tail was flushed on release
    assert log.learner.buffered(1) == 0
    # the handle never reached the end of its travel (60 mm; the log's handle is in the slave's
    # coordinates, offset by where it started)
    handle_y = log.master[:, 1] - log.master[0, 1] + P.HANDLE_START_Y
    assert handle_y.max() < 0.058 and handle_y.min() > -0.058


def test_fixed_batches_leave_the_tail_of_the_last_correction_unlearned(fitted):
    # the seed's fixed batches (flush_on_release off): the points recorded after the last full
    # batch wait in the buffer for a batch that never fills
    plan, models, T, agent0, cap_t = fitted
    log = P.supervise(models, T, cycles=2, blocked=(1,), cap_time=cap_t, plan=plan, seed=0,
                      flush_on_release=False)
    rec = int(np.count_nonzero(log.gamma[:, 1] > 0.7))
    ups = log.learner.updates(1)
    assert all(v.n_points == 3000 for v in ups)
    assert log.learner.buffered(1) == rec - 3000 * len(ups) > 0


def test_workload_measures_brute_force(fitted):
    plan, models, T, agent0, cap_t = fitted
    log = P.supervise(models, T, cycles=1, blocked=(1,), cap_time=0.0, plan=plan, seed=3,
                      learning=False)
    m = P.workload_measures(log)
    work = sum(max(float(f @ v), 0.0) * 1e-3 for f, v in zip(log.hand, log.master_vel))
    assert m["operator_work_J"] == pytest.approx(work, rel=1e-9)
    # time in control counts above the learning threshold (0.7 by default), the one Fig. 4 draws
    for thr in (0.5, 0.7):
        mt = P.workload_measures(log, (), thr)
        assert mt["time_in_control_s"] == pytest.approx(
            sum(1e-3 for g in log.gamma[:, 1] if g > thr))
        assert mt["time_in_control_threshold"] == thr
    assert m["time_in_control_s"] == P.workload_measures(log, (), 0.7)["time_in_control_s"]
    assert m["time_in_control_s"] < P.workload_measures(log, (), 0.5)["time_in_control_s"]
    assert m["peak_force_N"] == pytest.approx(max(np.linalg.norm(f) for f in log.hand))
    assert m["interventions"] == len(log.operator.log.interventions) == 1


@pytest.mark.parametrize("kwargs, match", [
    (dict(blocked="5"), "hole must be one of"),
    (dict(blocked="1,x"), "blocked must be hole numbers"),
    (dict(blocked=(1, 2, 3, 4)), "at least one hole must stay open"),
    (dict(batch_size=10), "below the number of model components"),
    (dict(threshold=0.95), "threshold must lie in"),
    (dict(threshold=0.1), "threshold must lie in"),
    (dict(cycles=2), "cycles must be"),
])
def test_bad_input_fails_before_anything_runs(tmp_path, kwargs, match):
    out = tmp_path / "never"
    with pytest.raises(ValueError, match=match):
        P.run_peg_in_hole(out, progress=False, **kwargs)
    assert not out.exists()


def test_cli_reports_bad_input(tmp_path, capsys):
    out = tmp_path / "never"
    code = cli.main(["peg-in-hole", "--blocked", "7", "--out", str(out)])
    assert code == 2
    assert "hole must be one of" in capsys.readouterr().err
    assert not out.exists()
    args = cli.build_parser().parse_args(["peg-in-hole", "--out", "x"])
    assert (args.blocked, args.cycles, args.batch_size, args.alpha, args.threshold,
            args.no_coupling, args.seed) == ("1", 3, 3000, 10.0, 0.7, False, 0)


def test_fault_cells_are_measured(tmp_path):
    from liveteach.scenarios.peg_in_hole.faults import run_fault_table
    rows = run_fault_table(tmp_path, grid=(("stale", ("stale:0.2",)),), progress=False)
    assert [r["spec"] for r in rows] == ["stale:0.2"]
    row = rows[0]
    assert row["fault_episodes"] > 10
    # measured: a stale link hands the authority back in the middle of a push, so hole 1 is
    # learned only 2 mm above the plate and the person corrects again in the last cycle (the
    # rest of the skill stays; with the paper's M-step the cell failed on locality instead)
    assert row["outcome"] == (
        "last cycle: hole 1 only 2.0 mm above the plate (limit 5.0: cap 3.0 + margin 2.0); "
        "corrected again in the last cycle (dominance 0.86, threshold 0.70); final model: hole 1 "
        "only 2.2 mm above the plate (limit 5.0: cap 3.0 + margin 2.0)")
    assert row["locality_rms_mm"] < 2.0 and row["locality_outside_interventions_mm"] < 1.0
    summary = json.loads((tmp_path / "runs" / "stale_0.2" / "summary.json").read_text())
    assert summary["config"]["faults"] and summary["stopped"] is None
    assert row["locality_rms_mm"] == summary["locality_rms_mm"]
    text = (tmp_path / "faults.md").read_text()
    assert "`stale:0.2`" in text


def test_the_cli_says_whether_the_run_meets_the_criteria(default_run, tmp_path, capsys,
                                                          monkeypatch):
    """The verdict of criteria.judge on stderr after the summary: the default run's own summary
    (meets them), then the same with hole 1 still entered (does not, and why)."""
    import copy

    import liveteach.scenarios.peg_in_hole as pih
    s = default_run[1]
    given = []
    monkeypatch.setattr(pih, "run_peg_in_hole", lambda out, **kw: given.append(kw) or s)
    assert cli.main(["peg-in-hole", "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    assert "liveteach peg-in-hole: meets the experiment's criteria" in capsys.readouterr().err
    # and the options reach the run as they were typed
    assert cli.main(["peg-in-hole", "--out", str(tmp_path / "o"), "--no-progress", "--blocked",
                     "1,3", "--alpha", "5", "--batch-size", "2000", "--threshold", "0.65",
                     "--no-coupling", "--seed", "4", "--no-workload", "--input-marginal", "keep",
                     "--power-deadband", "1e-3", "--coupling-gain", "20", "--cycles", "4",
                     "--fault", "dropout:0.05", "--force"]) == 0
    kw = given[-1]
    assert (kw["blocked"], kw["alpha"], kw["batch_size"], kw["threshold"], kw["coupling"],
            kw["seed"], kw["workload"], kw["input_marginal"], kw["power_deadband"],
            kw["coupling_gain"], kw["cycles"], kw["force"], kw["progress"]) == (
        "1,3", 5.0, 2000, 0.65, False, 4, False, "keep", 1e-3, 20.0, 4, True, False)
    assert list(kw["faults"]) == ["dropout:0.05"] and "outflow_deadband" not in kw
    capsys.readouterr()
    bad = copy.deepcopy(s)
    for h in bad["holes"]:
        if h["hole"] == 1:
            h["depth_last_cycle_mm"] = h["depth_final_model_mm"] = 4.0
    monkeypatch.setattr(pih, "run_peg_in_hole", lambda out, **kw: bad)
    assert cli.main(["peg-in-hole", "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "does not meet the experiment's criteria: last cycle: hole 1" in err
