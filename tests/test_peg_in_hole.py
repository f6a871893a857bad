"""The teleoperation experiment end to end (seeded), its outputs, and bad input."""
import json
import re

import numpy as np
import pytest

from liveteach import cli
from liveteach.learner import GMRAgent
from liveteach.scenarios import peg_in_hole as P
from liveteach.sim.operator import TaskPlan


def check_must(holes, locality, dom_first, dom_last, updates, threshold=0.7):
    for h in holes:
        if h["blocked"]:
            assert h["depth_last_cycle_mm"] <= -2.0, h  # >= 2 mm above the plate
        else:
            assert h["depth_last_cycle_mm"] >= 0.8 * h["depth_first_cycle_mm"], h
        assert h["depth_first_cycle_mm"] > 5.0, h  # the original agent inserts everywhere
    assert locality < 2.0
    assert dom_first < threshold and dom_last < threshold
    assert updates >= 1


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pih")
    s = P.run_peg_in_hole(out, workload=True, workload_operators=1, workload_cycles=1,
                          progress=False)
    return out, s


def test_default_run_meets_the_seed_claims(default_run):
    out, s = default_run
    assert s["config"]["blocked"] == [1] and s["config"]["batch_size"] == 3000
    check_must(s["holes"], s["locality_rms_mm"], s["dominance_max"]["first_cycle"],
               s["dominance_max"]["last_cycle"], s["updates"])
    # the operator took over in cycle 2 only
    assert s["dominance_max"]["per_cycle"][1] > 0.7
    assert all(s["config"]["period_s"] <= iv[0] < 2 * s["config"]["period_s"]
               for iv in s["operator"]["interventions"])
    assert s["rejected_samples"] == 0
    v = s["update_versions"][0]
    # learned when the batch closed, swapped in at the start of the next tick
    assert v["n_points"] == 3000 and v["t_swapped_s"] == pytest.approx(v["t_closed_s"] + 1e-3)
    assert s["update_ms"]["max"] < 100  # one modified-EM step, well inside a few control ticks


def test_outputs_are_written_from_measurements(default_run):
    out, s = default_run
    for f in ("fig3.png", "fig4.png", "fig5.png", "table1.md", "summary.json",
              "models/original_x.npz", "models/original_y.npz", "models/original_z.npz",
              "models/final_y.npz", "models/y_update_01.npz"):
        assert (out / f).is_file(), f
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["locality_rms_mm"] == pytest.approx(s["locality_rms_mm"])
    lat = s["latency"]
    table = (out / "table1.md").read_text()
    full = re.search(r"\| Full demo\. \| ([\d.]+) \| (\d+) \| ([\d.]+) \|", table).groups()
    mini = re.search(r"\| Mini-batch \| ([\d.]+) \| (\d+) \| ([\d.]+) \|", table).groups()
    assert float(full[0]) == pytest.approx(lat["full_demo"]["total_s"], abs=1e-3)
    assert int(full[1]) == lat["full_demo"]["em_iterations"] > 1
    assert float(mini[2]) == pytest.approx(lat["mini_batch"]["idle_s"], abs=1e-4)
    assert int(mini[1]) == 1
    # recording a full cycle takes a period; a batch of 3000 at 1 kHz at least 3 s
    assert lat["full_demo"]["recording_s"] == pytest.approx(s["config"]["period_s"])
    assert lat["mini_batch"]["recording_s"] >= 2.999
    assert lat["mini_batch"]["idle_s"] < lat["full_demo"]["idle_s"]
    wl = s["workload"]
    assert set(wl) == set(P.CONDITIONS)
    for cond, m in wl.items():
        for key in ("operator_work_J", "time_in_control_s", "peak_force_N", "interventions"):
            assert m[key]["min"] <= m[key]["mean"] <= m[key]["max"]
        assert m["time_in_control_threshold"]["mean"] == s["config"]["threshold"] == 0.7
    assert wl["shared_teleoperation"]["updates"]["max"] == 0
    # the final model is the last update, saved and reloadable
    from liveteach.gmm import GMM
    final = GMM.load(out / "models" / "final_y.npz")
    last = GMM.load(out / "models" / f"y_update_{s['updates']:02d}.npz")
    np.testing.assert_allclose(final.means, last.means)


@pytest.fixture(scope="module")
def fitted():
    plan = TaskPlan()
    t, X, T = P.record_demonstration(0, plan)
    models, _ = P.fit_models(t, X, T)
    agent0 = GMRAgent(models)
    return plan, models, T, agent0, P.cap_time_after_last_insertion(agent0, T, plan)


@pytest.mark.parametrize("blocked", [(3,), (1, 2), (1, 3), (1, 4), (2, 3), (2, 4), (3, 4)])
def test_other_blocked_holes(fitted, blocked):
    # every pair of blocked holes; (1, 4) corrects hole 4 at the end of cycle 2, right before hole
    # 1 at the start of cycle 3: the authority must be back with the agent by the cycle boundary
    plan, models, T, agent0, cap_t = fitted
    log = P.supervise(models, T, cycles=3, blocked=blocked, cap_time=cap_t, plan=plan, seed=0)
    m = P.measure_run(log, agent0, blocked, 0.7)
    check_must(m["holes"], m["locality_rms_mm"], m["dominance_max"][0], m["dominance_max"][-1],
               m["updates"])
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
    from liveteach.scenarios.faults import outcome, run_fault_table
    rows = run_fault_table(tmp_path, grid=(("dropout", ("dropout:0.05",)),
                                           ("stale", ("stale:0.2",))), progress=False)
    assert [r["spec"] for r in rows] == ["dropout:0.05", "stale:0.2"]
    assert rows[0]["outcome"] == "ok"  # 5 % lost samples: the experiment still works
    assert rows[1]["fault_episodes"] > 10
    summary = json.loads((tmp_path / "runs" / "stale_0.2" / "summary.json").read_text())
    assert summary["config"]["faults"] and outcome(summary) == (
        [] if rows[1]["outcome"] == "ok" else rows[1]["outcome"].split("; "))
    text = (tmp_path / "faults.md").read_text()
    assert "`dropout:0.05`" in text and "`stale:0.2`" in text
