"""Sweeps on a real Dask cluster (a 2-worker LocalCluster on this machine), their table, resume
and report."""
import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, strategies as st

from liveteach import cli
from liveteach.sweeps.experiments import BLOCKED_SETS, convert
from liveteach.sweeps.grid import Cell, GridError, expand, parse_range, read_toml
from liveteach.sweeps.report import reason_kinds, summarize, wilson, write_report
from liveteach.sweeps.run import run_sweep
from liveteach.sweeps.table import SweepTable, read_rows

pytestmark = pytest.mark.xdist_group("sweep")

#: short cells (0.3 of the task's durations, about 3 s each) and one that raises (cycles < 3)
AXES = {"seed": [0, 1], "blocked": [[1]], "time_scale": [0.3], "cycles": [3]}
BAD = Cell("peg-in-hole", (("seed", 0), ("blocked", [2]), ("time_scale", 0.3), ("cycles", 2)))
VOLATILE = ("wall_s", "worker", "finished_at")


def _cells():
    return expand("peg-in-hole", convert("peg-in-hole", AXES)) + [BAD]


def _stable(rows):
    """Rows by cell id without the columns that differ between runs (a column a row lacks and a
    null column are the same: the files hold every column for every row)."""
    return {r["cell_id"]: {k: v for k, v in r.items() if k not in VOLATILE and v is not None}
            for r in rows}


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    """The cells run in this process (``run_cell`` limits BLAS to one thread there, as in the
    workers, so the rows are the same to the last digit)."""
    d = tmp_path_factory.mktemp("inproc")
    table = SweepTable(d / "t.parquet")
    stats = run_sweep(_cells(), table, runs_dir=d / "runs", scheduler="in-process",
                      progress=False)
    return table, stats, d


def test_the_distributed_table_equals_the_in_process_one(in_process, tmp_path):
    """The local cluster ``liveteach sweep`` makes (``local_cluster``): its workers run the cells
    with one BLAS thread and without Dask's memory-trim setting, and give the in-process rows."""
    import os

    from distributed import Client

    from liveteach.sweeps.run import local_cluster

    table0, stats0, _ = in_process
    assert stats0["ran"] == 3 and stats0["errors"] == 1
    with local_cluster(2) as cluster, Client(cluster) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        env = client.run(lambda: (os.environ.get("MALLOC_TRIM_THRESHOLD_"),
                                  os.environ.get("OPENBLAS_NUM_THREADS")))
        assert sorted(env.values()) == [(None, "1"), (None, "1")]
        table = SweepTable(tmp_path / "t.parquet")
        stats = run_sweep(_cells(), table, runs_dir=tmp_path / "runs", scheduler=client,
                          progress=False)
        workers = {r["worker"] for r in table.rows}
    assert stats["ran"] == 3 and stats["errors"] == 1
    assert len(workers) == 2                       # both workers ran cells
    a, b = _stable(table.rows), _stable(table0.rows)
    assert set(a) == set(b)
    for cid in a:
        diff = {k: (a[cid].get(k), b[cid].get(k)) for k in set(a[cid]) | set(b[cid])
                if a[cid].get(k) != b[cid].get(k)}
        assert not diff, f"cell {cid}: {diff}"
    # the files on disk hold the same rows; the CSV has them too, without the tracebacks
    assert _stable(read_rows(tmp_path / "t.parquet")) == _stable(table0.rows)
    assert pq.read_table(tmp_path / "t.parquet").num_rows == 3
    csv = (tmp_path / "t.csv").read_text().splitlines()
    assert len(csv) == 4 and "traceback" not in csv[0] and csv[0].startswith('"cell_id"')


def test_a_cell_that_raises_is_a_row_with_its_error(in_process):
    table, _, d = in_process
    bad = [r for r in table.rows if r["cell_id"] == BAD.id]
    assert len(bad) == 1
    r = bad[0]
    assert r["success"] is False and "cycles" in r["error"] and ">= 3" in r["error"]
    assert "Traceback" in r["traceback"] and r["reasons"].startswith("raised ")
    ok = [r for r in table.rows if r["cell_id"] != BAD.id]
    assert all(r["error"] is None and r["updates"] >= 1 for r in ok)
    # the run folders: a cell that met its criteria leaves none (keep_runs keeps them), one
    # that did not keeps its own (this one raised before writing anything, so it has none)
    assert [(d / "runs" / r["cell_id"]).exists() for r in ok] == [not r["success"] for r in ok]
    assert all(r["dominance_first_cycle"] < 0.7 for r in ok)


def test_resume_skips_finished_cells_and_retries_errors_when_asked(in_process, tmp_path):
    table0, _, _ = in_process
    path = tmp_path / "t.parquet"
    table = SweepTable(path)
    for r in table0.rows:
        table.add(r)
    with pytest.raises(FileExistsError, match="--resume"):
        run_sweep(_cells(), SweepTable(path), runs_dir=tmp_path / "runs", scheduler="in-process",
                  progress=False)
    seen = []
    stats = run_sweep(_cells(), SweepTable(path), runs_dir=tmp_path / "runs",
                      scheduler="in-process", resume=True, progress=False, on_row=seen.append)
    assert stats["ran"] == 0 and stats["skipped"] == 3 and not seen
    stats = run_sweep(_cells(), SweepTable(path), runs_dir=tmp_path / "runs",
                      scheduler="in-process", resume=True, retry_errors=True, progress=False,
                      on_row=seen.append)
    assert stats["ran"] == 1 and [r["cell_id"] for r in seen] == [BAD.id]
    assert len(SweepTable(path).rows) == 3         # replaced, not added twice


def test_an_interrupted_sweep_keeps_its_finished_cells(tmp_path):
    """A sweep stopped after its first cell (here: the callback raises, as Ctrl-C would) has that
    cell in its table; resuming runs only the others."""
    path = tmp_path / "t.parquet"

    def stop(row):
        raise KeyboardInterrupt

    cells = [BAD, Cell("peg-in-hole", (("seed", 0), ("cycles", 1)))]
    with pytest.raises(KeyboardInterrupt):
        run_sweep(cells, SweepTable(path), runs_dir=tmp_path / "runs", scheduler="in-process",
                  progress=False, on_row=stop)
    assert [r["cell_id"] for r in read_rows(path)] == [BAD.id]
    stats = run_sweep(cells, SweepTable(path), runs_dir=tmp_path / "runs",
                      scheduler="in-process", resume=True, progress=False)
    assert stats["ran"] == 1 and stats["skipped"] == 1


# ------------------------------------------------------------------ the report
def _row(i, seed, success, reasons="", blocked=(1,), error=None):
    return {"cell_id": f"c{i}", "experiment": "peg-in-hole",
            "params": json.dumps({"seed": seed, "blocked": list(blocked)}),
            "success": success, "reasons": reasons, "error": error,
            "locality_rms_mm": 0.5 + i}


def test_the_report_counts_by_hand():
    rows = [_row(0, 0, True), _row(1, 1, True), _row(2, 2, False, "locality 2.05 mm RMS (limit "
                                                                    "2.0); hole 2 only 1.0 mm deep"),
            _row(3, 3, False, "locality 2.10 mm RMS (limit 2.0)"),
            _row(4, 0, True, blocked=(2,)), _row(5, 1, False, "raised ValueError: x", (2,), "x")]
    s = summarize(rows)["peg-in-hole"]
    assert (s["cells"], s["k"]) == (6, 3) and s["rate"] == 0.5
    lo, hi = s["ci95"]
    # Wilson 95 % for 3 of 6 by hand: centre (0.5 + z^2/12) / (1 + z^2/6) = 0.5,
    # half width z sqrt(0.25/6 + z^2/144) / (1 + z^2/6)
    z = 1.959963984540054
    h = z * math.sqrt(0.25 / 6 + z * z / 144) / (1 + z * z / 6)
    assert lo == pytest.approx(0.5 - h) and hi == pytest.approx(0.5 + h)
    assert lo == pytest.approx(0.1876, abs=1e-4) and hi == pytest.approx(0.8124, abs=1e-4)
    assert s["conditions"]["blocked=1"]["k"] == 2 and s["conditions"]["blocked=1"]["n"] == 4
    assert s["conditions"]["blocked=2"]["rate"] == 0.5
    assert s["failure_reasons"] == {"locality # mm RMS (limit #)": 2,
                                    "hole 2 only # mm deep": 1}
    assert [e["cell_id"] for e in s["errors"]] == ["c5"]
    d = s["distributions"]["locality_rms_mm"]
    assert d["n"] == 6 and d["min"] == 0.5 and d["max"] == 5.5 and d["median"] == 3.0


@given(st.integers(0, 200), st.integers(1, 200))
def test_wilson_is_an_interval_around_the_rate(k, n):
    k = min(k, n)
    lo, hi = wilson(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert hi - lo <= wilson(n // 2, n)[1] - wilson(n // 2, n)[0] + 1e-12  # widest at 1/2


def test_wilson_against_scipy():
    """statsmodels' proportion_confint(method='wilson') formula, through scipy's normal quantile."""
    from scipy.stats import norm
    z = norm.ppf(0.975)
    for k, n in [(0, 10), (7, 10), (693, 700), (700, 700)]:
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        assert wilson(k, n) == pytest.approx((max(0, centre - half), min(1, centre + half)))
    assert wilson(693, 700)[0] == pytest.approx(0.9796, abs=1e-4)


def test_reason_kinds_keep_holes_apart():
    assert reason_kinds("hole 2 only 1.0 mm deep in cycle 1 (limit 2.0); nothing learned") == [
        "hole 2 only # mm deep in cycle 1 (limit #)", "nothing learned"]
    assert reason_kinds("") == [] and reason_kinds(None) == []


def test_report_files_and_figures(in_process, tmp_path):
    _, _, d = in_process
    s = write_report(d / "t.parquet", tmp_path / "rep")
    assert s["peg-in-hole"]["cells"] == 3
    assert json.loads((tmp_path / "rep" / "report.json").read_text())["peg-in-hole"]["k"] == \
        s["peg-in-hole"]["k"]
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "Wilson" in md and "| locality_rms_mm |" in md
    for name in ("success_map_peg-in-hole.png", "measures_peg-in-hole.png"):
        assert (tmp_path / "rep" / name).stat().st_size > 5_000


def test_the_success_map_holds_the_cells():
    from liveteach.plots.sweep import success_grid
    rows = [_row(0, 0, True), _row(1, 3, False), _row(2, 0, False, blocked=(2,), error="x")]
    conds, seeds, grid = success_grid(rows)
    assert conds == ["blocked=1", "blocked=2"] and seeds == [0, 3]
    np.testing.assert_array_equal(grid, [[1.0, 0.0], [-1.0, np.nan]])


# ------------------------------------------------------------------ the grid
def test_the_default_blocked_sets_are_the_14_that_leave_a_hole_open():
    assert len(BLOCKED_SETS) == 14 and len({tuple(b) for b in BLOCKED_SETS}) == 14
    assert all(1 <= len(b) <= 3 for b in BLOCKED_SETS)


def test_cell_ids_are_stable_and_order_free():
    a = Cell("peg-in-hole", (("seed", 1), ("alpha", 5.0)))
    b = Cell("peg-in-hole", (("alpha", 5.0), ("seed", 1)))
    assert a.id == b.id and len(a.id) == 12
    assert a.id != Cell("peg-in-hole", (("seed", 2), ("alpha", 5.0))).id
    assert a.id == "%s" % a.id  # a plain string


def test_grid_parsing_and_its_errors(tmp_path):
    assert parse_range("0-3") == [0, 1, 2, 3] and parse_range("0:3") == [0, 1, 2]
    assert parse_range("1,4,7") == [1, 4, 7] and parse_range("0-1,9") == [0, 1, 9]
    with pytest.raises(GridError, match="seeds 'a-b'"):
        parse_range("a-b")
    with pytest.raises(GridError, match="no parameter 'gain'.*alpha"):
        convert("peg-in-hole", {"gain": [1]})
    with pytest.raises(GridError, match="blocked"):
        convert("peg-in-hole", {"blocked": [[1, 2, 3, 4]]})
    with pytest.raises(GridError, match="unknown experiment"):
        convert("pegs", {})
    f = tmp_path / "g.toml"
    f.write_text('experiment = "peg-in-hole"\n[grid]\nseeds = "0-2"\nblocked = [[1], [1, 3]]\n')
    exp, axes = read_toml(f)
    assert exp == "peg-in-hole" and axes == {"seeds": [0, 1, 2], "blocked": [[1], [1, 3]]}
    assert len(expand(exp, convert(exp, axes))) == 6
    f.write_text("[grid\n")
    with pytest.raises(GridError, match="not a TOML file"):
        read_toml(f)


def _crashing(monkeypatch, exc):
    """peg-in-hole's cells raise ``exc`` at once (a run that crashes, without its seconds; the
    real runs are tested above)."""
    from dataclasses import replace

    from liveteach.sweeps import experiments
    calls = []

    def run(params, folder):
        calls.append(params)
        raise exc(f"the simulated crash of cell {len(calls)}")

    monkeypatch.setitem(experiments.EXPERIMENTS, "peg-in-hole",
                        replace(experiments.EXPERIMENTS["peg-in-hole"], run=run))
    return calls


def test_the_cli_runs_and_reports(tmp_path, capsys, monkeypatch):
    _crashing(monkeypatch, RuntimeError)
    out = tmp_path / "s.parquet"
    args = ["sweep", "peg-in-hole", "--seeds", "0-1", "--blocked", "1", "--workers", "0",
            "--no-progress", "--out", str(out)]
    assert cli.main(args) == 1  # cells raised: said, and each is a row
    printed = capsys.readouterr()
    assert "ran 2 cells" in printed.out and "2 cells raised" in printed.err
    rows = read_rows(out)
    assert len(rows) == 2 and all(r["error"].startswith("RuntimeError") for r in rows)
    assert (tmp_path / "s.csv").exists()
    assert cli.main(args) == 2
    assert "--resume" in capsys.readouterr().err
    assert cli.main(["sweep", "report", str(out), "--no-figures"]) == 0
    assert "Success:" in capsys.readouterr().out
    assert cli.main(["sweep", "peg-in-hole", "--param", "gain=1", "--out", str(out)]) == 2
    assert "no parameter 'gain'" in capsys.readouterr().err


def test_the_cli_names_the_errors_of_the_cells(tmp_path, capsys, monkeypatch):
    _crashing(monkeypatch, RuntimeError)
    out = tmp_path / "s.parquet"
    assert cli.main(["sweep", "peg-in-hole", "--seeds", "0-1", "--blocked", "1", "--workers", "0",
                     "--no-progress", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "2 cells raised, with RuntimeError: the simulated crash of cell 1; RuntimeError: " \
           "the simulated crash of cell 2." in err
    assert "--resume --retry-errors" in err


@pytest.mark.parametrize("param, match", [
    ("cycles=2", r"cycles must be an integer >= 3.*\(cell seed=0, blocked=\[1\], cycles=2\); "
                 r"nothing was run"),
    ("input_marginal=sed", r"input_marginal.*'sed'.*nothing was run"),
    ("threshold=0.7,0.95", r"threshold.*threshold=0.95\); nothing was run"),
    ("alpha=-1", r"alpha.*nothing was run"),
])
def test_a_bad_value_is_refused_before_any_cell_runs(tmp_path, capsys, monkeypatch, param, match):
    """A typo in a 700-cell sweep would otherwise run 700 cells to the same error."""
    import re
    calls = _crashing(monkeypatch, RuntimeError)
    out = tmp_path / "s.parquet"
    assert cli.main(["sweep", "peg-in-hole", "--seeds", "0", "--blocked", "1", "--param", param,
                     "--workers", "0", "--no-progress", "--out", str(out)]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert calls == [] and not out.exists()


def test_ctrl_c_keeps_the_finished_cells_and_says_how_to_go_on(tmp_path, capsys, monkeypatch):
    from liveteach.sweeps import experiments
    from dataclasses import replace
    calls = []

    def run(params, folder):
        calls.append(params)
        if len(calls) == 2:
            raise KeyboardInterrupt
        raise RuntimeError("a crash")

    monkeypatch.setitem(experiments.EXPERIMENTS, "peg-in-hole",
                        replace(experiments.EXPERIMENTS["peg-in-hole"], run=run))
    out = tmp_path / "s.parquet"
    assert cli.main(["sweep", "peg-in-hole", "--seeds", "0-2", "--blocked", "1", "--workers", "0",
                     "--no-progress", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "interrupted; 1 of 3 cells are in" in err and "--resume" in err
    assert len(read_rows(out)) == 1


def test_a_grid_file_says_what_it_means(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text('[grid]\nseeds = "0-1"\nblocked = [1, 3]\n')
    with pytest.raises(GridError, match=r"list of hole sets.*\[\[1\], \[3\]\] for 2 cells, or "
                                        r"\[\[1, 3\]\] for one cell"):
        read_toml(f)
    f.write_text('experimnet = "peg-in-hole"\n[grid]\nseeds = "0-1"\n')
    with pytest.raises(GridError, match="unknown key.*'experimnet'"):
        read_toml(f)
    f.write_text('[grid]\nseed = "0-2"\n')
    assert read_toml(f) == (None, {"seed": [0, 1, 2]})


# ------------------------------------------------------------------ tuning with Optuna
def _fake_cells(calls):
    """Rows as a cell runner returns them, from the trial's parameters by a known rule (the
    simulations are tested above; here the study's bookkeeping is)."""
    def run(cells):
        calls.append(len(cells))
        rows = []
        for c in cells:
            p = c.kwargs()
            rows.append({"cell_id": c.id, "success": p["alpha"] > 10.0 and p["seed"] == 0,
                         "operator_time_s": p["threshold"], "locality_rms_mm": p["batch_size"] /
                         1000.0})
        return rows
    return run


def test_tune_writes_a_study_optuna_reloads_and_resumes(tmp_path):
    import optuna
    from optuna.trial import TrialState
    from liveteach.sweeps.tune import OBJECTIVES, open_study, pareto_rows, tune, \
        write_tuning_report

    db = tmp_path / "study.db"
    calls = []
    axes = {"seed": [0, 1], "blocked": [[1]]}
    tune("peg-in-hole", axes, storage=db, study_name="s", n_trials=3, run_cells=_fake_cells(calls),
         progress=False)
    assert calls == [2, 2, 2]
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{db}")   # Optuna's own reader
    assert [d.name for d in study.directions] == ["MAXIMIZE", "MINIMIZE", "MINIMIZE"]
    assert len(study.trials) == 3 and all(t.state == TrialState.COMPLETE for t in study.trials)
    for t in study.trials:
        rate = (t.params["alpha"] > 10.0) / 2
        assert t.values == [rate, pytest.approx(t.params["threshold"]),
                            pytest.approx(t.params["batch_size"] / 1000.0)]
        assert 1.0 <= t.params["alpha"] <= 100.0 and t.params["batch_size"] % 500 == 0
    # an interrupted trial (left running) is failed when the study is opened again; then resume
    study.ask()
    tune("peg-in-hole", axes, storage=db, study_name="s", n_trials=2, run_cells=_fake_cells(calls),
         progress=False)
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{db}")
    states = [t.state for t in study.trials]
    assert states.count(TrialState.COMPLETE) == 5 and states.count(TrialState.FAIL) == 1
    # the Pareto front: no trial of the front is dominated by another complete trial
    front = pareto_rows(study)
    done = [t for t in study.trials if t.state == TrialState.COMPLETE]
    for f in front:
        a = (-f["success_rate"], f["operator_time_s"], f["locality_rms_mm"])
        for t in done:
            b = (-t.values[0], t.values[1], t.values[2])
            assert not (all(x <= y for x, y in zip(b, a)) and b != a)
    rep = write_tuning_report(open_study(db, "s"), tmp_path / "rep")
    assert rep["complete"] == 5 and set(rep["importances"]) <= set(OBJECTIVES)
    assert rep["importances"]      # 5 trials: enough for PED-ANOVA on the varying objectives
    for imp in rep["importances"].values():
        assert set(imp) == {"alpha", "batch_size", "threshold", "n_components", "power_deadband",
                            "outflow_deadband", "coupling_gain"}
    assert (tmp_path / "rep" / "pareto.png").stat().st_size > 5_000
    assert (tmp_path / "rep" / "importances.png").stat().st_size > 5_000


def test_the_dad_deadbands_and_the_coupling_gain_are_axes(tmp_path, capsys):
    """Sweep axes of peg-in-hole (as the scenario's options: W, W, N s/m), refused below 0 or not
    finite with the axis named, before any cell runs."""
    axes = convert("peg-in-hole", {"power_deadband": ["5e-4", 1e-3], "outflow_deadband": [3e-4],
                                   "coupling_gain": ["0", 30]})
    assert axes == {"power_deadband": [5e-4, 1e-3], "outflow_deadband": [3e-4],
                    "coupling_gain": [0.0, 30.0]}
    assert all(type(v) is float for vs in axes.values() for v in vs)
    for axis, value, match in [
            ("power_deadband", "-1e-4", r"^power_deadband: '-1e-4' must be a finite number >= 0 "
                                        r"\(W\)$"),
            ("outflow_deadband", "nan", r"^outflow_deadband: 'nan' must be a finite number >= 0 "
                                        r"\(W\)$"),
            ("coupling_gain", -1, r"^coupling_gain: -1 must be a finite number >= 0 \(N s/m\)$"),
            ("coupling_gain", "inf", r"^coupling_gain: 'inf' must be"),
            ("coupling_gain", "strong", r"^coupling_gain: 'strong' is not a number \(N s/m, "
                                        r">= 0\)$")]:
        with pytest.raises(GridError, match=match):
            convert("peg-in-hole", {axis: [1.0, value]})
    out = tmp_path / "s.parquet"
    assert cli.main(["sweep", "peg-in-hole", "--seeds", "0", "--param",
                     "coupling_gain=30,-5", "--workers", "0", "--out", str(out)]) == 2
    assert "coupling_gain: '-5' must be a finite number >= 0 (N s/m)" in capsys.readouterr().err
    assert not out.exists()


def test_the_tune_space_holds_the_dad_deadbands_and_the_coupling_gain():
    """Each default inside its range; the deadbands drawn on a log scale; Optuna's own trials
    stay in the ranges; a log range from 0 is refused when the space is written."""
    import optuna
    from liveteach.control.coupling import DEFAULT_GAIN
    from liveteach.scenarios.peg_in_hole.config import OUTFLOW_DEADBAND, POWER_DEADBAND
    from liveteach.sweeps.tune import PEG_IN_HOLE_SPACE, Space

    space = {s.name: s for s in PEG_IN_HOLE_SPACE}
    defaults = {"power_deadband": POWER_DEADBAND, "outflow_deadband": OUTFLOW_DEADBAND,
                "coupling_gain": DEFAULT_GAIN}
    for name, default in defaults.items():
        s = space[name]
        assert s.kind == "float" and s.low < default < s.high
        assert s.log == (name != "coupling_gain")
    assert (space["coupling_gain"].low, space["coupling_gain"].high) == (0.0, 80.0)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    drawn = {name: [] for name in defaults}
    for _ in range(50):
        trial = study.ask()
        for name in defaults:
            drawn[name].append(space[name].suggest(trial))
        assert trial.distributions["power_deadband"].log
        study.tell(trial, 0.0)
    for name, v in drawn.items():
        assert min(v) >= space[name].low and max(v) <= space[name].high, name
    # log scale: about half the draws below the geometric centre (50 draws, seeded)
    p = np.array(drawn["power_deadband"])
    assert 15 < (p < np.sqrt(space["power_deadband"].low * space["power_deadband"].high)).sum() \
        < 35
    with pytest.raises(ValueError, match="coupling_gain: a log range needs low > 0, got 0.0"):
        Space("coupling_gain", "float", 0.0, 80.0, log=True)
    with pytest.raises(ValueError, match="alpha: low 5.0 is above high 1.0"):
        Space("alpha", "float", 5.0, 1.0)


def test_the_tune_command(tmp_path, capsys, monkeypatch):
    """Two trials of cells that raise at once, in-process: the command's wiring."""
    import optuna
    _crashing(monkeypatch, RuntimeError)
    out = tmp_path / "t"
    assert cli.main(["tune", "peg-in-hole", "--seeds", "0", "--blocked", "1", "--param",
                     "cycles=2", "--trials", "2", "--workers", "0", "--no-progress",
                     "--out", str(out)]) == 2  # refused before any trial
    assert "cycles must be an integer >= 3" in capsys.readouterr().err
    assert not (out / "study.db").exists()
    assert cli.main(["tune", "peg-in-hole", "--seeds", "0", "--blocked", "1", "--trials", "2",
                     "--workers", "0", "--no-progress", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 complete trials of 2" in text
    study = optuna.load_study(study_name="peg-in-hole", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 2
    assert len(read_rows(out / "cells.parquet")) == 2
    assert cli.main(["tune", "peg-in-hole", "--trials", "0", "--out", str(out)]) == 2
    capsys.readouterr()
    # a value held fixed for a parameter tune searches would be overridden: refused, named
    assert cli.main(["tune", "peg-in-hole", "--param", "alpha=7", "--trials", "1", "--workers",
                     "0", "--no-progress", "--out", str(tmp_path / "u")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "alpha is what tune searches (1 to 100, log)" in err[0], err
    assert "liveteach sweep" in err[0] and not (tmp_path / "u" / "study.db").exists()


def test_every_experiment_a_sweep_names_can_be_imported():
    """The sweep finds each experiment's run function where the scenarios keep it."""
    import importlib
    import inspect
    from liveteach.sweeps.experiments import EXPERIMENTS
    for exp in EXPERIMENTS.values():
        src = inspect.getsource(exp.run)
        for line in src.splitlines():
            line = line.strip()
            if line.startswith("from liveteach.scenarios"):
                mod, _, name = line[5:].partition(" import ")
                assert hasattr(importlib.import_module(mod), name), line


def test_the_learner_variant_is_a_parameter_of_the_experiment(tmp_path):
    """``input_marginal`` reaches the learner: "local" changes the skill less outside the
    correction than the paper's M-step on the same short run, and "local" is what a cell
    without the parameter runs (every default on its way to the learner says so)."""
    import inspect

    from liveteach.scenarios.peg_in_hole import run_peg_in_hole
    from liveteach.scenarios.peg_in_hole.config import PegInHoleConfig
    from liveteach.scenarios.peg_in_hole.experiment import supervise
    from liveteach.sweeps.run import run_cell
    with pytest.raises(ValueError, match="input_marginal must be one of"):
        PegInHoleConfig(input_marginal="update")
    assert PegInHoleConfig().input_marginal == "local"
    for f in (run_peg_in_hole, supervise):
        assert inspect.signature(f).parameters["input_marginal"].default == "local"
    base = {"seed": 0, "blocked": [1], "time_scale": 0.3}
    rows = {v: run_cell("peg-in-hole", dict(base, input_marginal=v), f"c{v}", str(tmp_path))
            for v in ("seed", "local")}
    assert rows["local"]["updates"] >= 1
    assert rows["local"]["locality_rms_mm"] < 0.5 * rows["seed"]["locality_rms_mm"]


def test_the_arm_experiments_rows_and_criteria(monkeypatch, tmp_path):
    """goal-refinement and nullspace cells: the row a summary gives and the success criterion
    (the end point within 10 mm after the 4th refinement; the elbow clear of the obstacle and the
    end effector within 5 mm), on summaries of the runs' own shape."""
    from liveteach.scenarios.arm import goal_refinement, nullspace
    from liveteach.sweeps.experiments import EXPERIMENTS, default_axes
    goal = {"goal_error_mm": [100.0, 52.0, 26.0, 14.0, 9.5], "simulated_time_s": 30.0}
    monkeypatch.setattr(goal_refinement, "run_goal_refinement", lambda folder, **kw: goal)
    row = EXPERIMENTS["goal-refinement"].run({"seed": 3}, tmp_path)
    assert row["success"] is True and row["reasons"] == "" and row["goal_error_final_mm"] == 9.5
    assert [row[f"goal_error_{i}_mm"] for i in range(5)] == goal["goal_error_mm"]
    goal["goal_error_mm"] = [100.0, 52.0, 26.0, 14.0, 10.5, 6.0]  # the 4th counts, not the last
    row = EXPERIMENTS["goal-refinement"].run({"seed": 3, "refinements": 5}, tmp_path)
    assert row["success"] is False
    assert row["reasons"] == "end point 10.5 mm from the goal after refinement 4 (limit 10 mm)"
    ns = {"obstacle_clearance_mm": {"before_learning": -12.0, "after_learning": 8.0},
          "ee_error_max_mm_after_learning": 3.0, "elbow_displacement_mm_during_push": 40.0,
          "simulated_time_s": 20.0}
    monkeypatch.setattr(nullspace, "run_nullspace", lambda folder, **kw: ns)
    row = EXPERIMENTS["nullspace"].run({"seed": 0}, tmp_path)
    assert row["success"] is True and row["clearance_after_mm"] == 8.0
    ns["obstacle_clearance_mm"]["after_learning"] = -1.0
    ns["ee_error_max_mm_after_learning"] = 6.0
    row = EXPERIMENTS["nullspace"].run({"seed": 0}, tmp_path)
    assert row["success"] is False and row["reasons"] == (
        "the learned elbow path hits the obstacle (clearance -1.0 mm); end effector off its "
        "path by 6.0 mm after learning (limit 5 mm)")
    from liveteach.scenarios.peg_in_hole.faults import DEFAULT_GRID
    specs = default_axes("faults")["faults"]
    assert len(specs) == sum(len(s) for _, s in DEFAULT_GRID) == 22
