"""The default peg-in-hole experiment (hole 1 blocked, seed 0) under every fault kind at several
intensities: it still ends with the blocked hole avoided and the open ones inserted, or it stops
safely with a message naming the measured value and the limit. Each cell is a full run (~6 s)."""
import json

import numpy as np
import pytest

from liveteach import cli
from liveteach.scenarios.peg_in_hole.faults import cell_outcome, outcome
from liveteach.scenarios.peg_in_hole import run_peg_in_hole
from liveteach.storage.session import ModelHistory, read_log
from liveteach.sim.rig import SLAVE_WORKSPACE, SLAVE_Y_RANGE

#: cells that meet every criterion, covering the paths through the link and the safety layer:
#: NaN samples held and short stale stretches in one run, a hand let go in another (stale:0.2
#: does not: its measured outcome is pinned in tests/test_peg_in_hole.py::
#: test_fault_cells_are_measured, with dropout:0.05, which does). The fault grid's other cells
#: are the fault sweep's (`liveteach sweep faults`, docs/reliability.md), not the suite's.
OK_CELLS = ["nan:0.2,stale:0.05", "letgo:1.5"]


def run(tmp_path, spec):
    return run_peg_in_hole(tmp_path / spec.replace(":", "_").replace(",", "+"),
                           faults=spec.split(","), workload=False, figures=False,
                           progress=False)


@pytest.mark.parametrize("spec", OK_CELLS)
def test_fault_cell_still_teaches(tmp_path, spec):
    s = run(tmp_path, spec)
    assert s["stopped"] is None and outcome(s) == [], cell_outcome(s)
    h1, *open_holes = s["holes"]
    assert h1["depth_final_model_mm"] < -10  # well above the plate (the fault-free run: -15.6)
    for h in open_holes:  # inserted as deep as in the first cycle
        assert h["depth_final_model_mm"] == pytest.approx(h["depth_first_cycle_mm"], abs=1.0)
    assert s["locality_outside_interventions_mm"] < 1.0
    assert s["config"]["faults"]
    if "stale" in spec or "letgo" in spec:
        assert len(s["fault_episodes"]) >= 5
    # the session recorded the faults and every version it swapped in
    folder = tmp_path / spec.replace(":", "_").replace(",", "+")
    log = read_log(folder)
    kinds = {e["kind"] for e in log.events}
    assert "update" in kinds and ("fault" in kinds) == bool(s["fault_episodes"])
    assert len(ModelHistory(folder, create=False).versions(1)) == 1 + s["updates"]


def test_stale_link_stops_safely_with_a_clear_message(tmp_path):
    """A 2 s outage (one every ~20 s) trips the link monitor: the slave is brought to rest, the
    run ends, and the reason names the limit; nothing after the stop was learned."""
    s = run(tmp_path, "stale:2:20")
    st = s["stopped"]
    assert st is not None and st["reason"] == ("master link down for more than 1 s in one "
                                               "stretch: the operator cannot take over")
    assert cell_outcome(s).startswith(f"stopped safely at {st['t_s']:.1f} s: master link down")
    ep = [e for e in s["fault_episodes"] if e[0] == "stale"][0]
    # timeout 50 ms, then 1 s of outage; at rest after the 0.25 s ramp
    assert st["t_s"] == pytest.approx(ep[1] + 0.05 + 1.0, abs=3e-3)
    assert st["halted_t_s"] == pytest.approx(st["t_s"] + 0.25, abs=3e-3)
    assert all(v["t_closed_s"] < st["t_s"] for v in s["update_versions"])
    folder = tmp_path / "stale_2_20"
    log = read_log(folder)
    assert [e["reason"] for e in log.events if e["kind"] == "stop"] == [st["reason"]]
    assert log["t"][-1] == pytest.approx(st["halted_t_s"] + 0.2, abs=1.5e-3)  # settled
    # the slave came to rest smoothly and stayed in its workspace
    y = log["slave"]
    v = np.diff(y, axis=0) / 1e-3
    assert np.abs(v[-20:]).max() < 1e-3  # m/s: at rest
    assert np.abs(np.diff(v[-400:], axis=0)).max() < 0.05  # no jump in the last 0.4 s
    half = np.array([SLAVE_WORKSPACE[0] / 2, 0, SLAVE_WORKSPACE[2] / 2])
    assert np.all(np.abs(y[:, [0, 2]]) <= half[[0, 2]])
    assert np.all((y[:, 1] >= SLAVE_Y_RANGE[0]) & (y[:, 1] <= SLAVE_Y_RANGE[1]))
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["stopped"] == st and summary["cycles_run"] < 3


def test_cli_reports_the_stop_and_exits_3(tmp_path, capsys):
    code = cli.main(["peg-in-hole", "--fault", "stale:0.5", "--no-workload", "--no-progress",
                     "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 3
    assert "stopped safely at t = " in err and "master link stale" in err and "limit 30 %" in err
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    # the fault table names the state the stopped run left its model in (measured: the saved
    # final model still goes 6.7 mm into the blocked hole; the rest of the skill kept)
    assert cell_outcome(s) == (
        "stopped safely at 23.0 s: master link stale 30.0 % of the last 10 s (limit 30 %): the "
        "operator cannot take over reliably; model left: hole 1 entered 6.7 mm")
