"""A real teaching session on disk: the peg-in-hole run records its history and log while it runs,
survives SIGKILL at random moments, and resumes from its current (or a reverted) version."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from liveteach import cli
from liveteach.scenarios.peg_in_hole import run_peg_in_hole
from liveteach.scenarios.peg_in_hole.resume import resume_session
from liveteach.storage.session import ModelHistory, SessionError, read_config, read_log

#: one xdist worker for the tests that share the `session` run (made once); not a module mark:
#: xdist would join it with the SIGKILL tests' own group, the wall-clock one
SHARES_SESSION = pytest.mark.xdist_group("test_session_scenario")

@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("session") / "run"
    summary = run_peg_in_hole(folder, workload=False, figures=False, progress=False)
    return folder, summary


@SHARES_SESSION
def test_the_run_is_recorded_while_it_runs(session):
    folder, s = session
    h = ModelHistory(folder, create=False)
    originals = [r for r in h.versions() if r.parent is None]
    assert [r.axis for r in originals] == [0, 1, 2]
    ups = h.versions(1)[1:]
    assert len(ups) == s["updates"] == 2
    assert [r.n_points for r in ups] == [v["n_points"] for v in s["update_versions"]]
    assert [r.parent for r in ups] == [originals[1].id, ups[0].id]
    assert all(r.alpha == 10.0 for r in ups)
    # the final model of the run is the current version, bit for bit
    from liveteach.models.gmm import GMM
    final = GMM.load(folder / "models" / "final_y.npz")
    cur = h.current_model(1)
    np.testing.assert_array_equal(cur.means, final.means)
    np.testing.assert_array_equal(cur.covariances, final.covariances)
    log = read_log(folder)
    n = int(round(3 * s["config"]["period_s"] / 1e-3))
    assert log.rows == n and log.chunks > 3  # flushed while running
    np.testing.assert_allclose(np.diff(log["t"]), 1e-3, atol=1e-9)
    logged = [e["version"] for e in log.events if e["kind"] == "update"]
    assert logged == [r.id for r in ups]
    assert read_config(folder)["blocked"] == [1] and read_config(folder)["faults"] is None


@SHARES_SESSION
def test_revert_then_resume_learns_from_the_reverted_version(session, tmp_path):
    import shutil
    folder = tmp_path / "copy"
    shutil.copytree(session[0], folder)
    h = ModelHistory(folder, create=False)
    first_update = h.versions(1)[1]
    assert cli.main(["revert", str(folder), str(first_update.id)]) == 0
    s = resume_session(folder, cycles=1, progress=False)
    assert s["resume"] == 1 and s["started_from"]["y"] == first_update.id
    h2 = ModelHistory(folder, create=False)  # the history survives a restart
    new = [h2.get(i) for i in s["new_versions"]]
    assert new and new[0].parent == first_update.id
    assert h2.current(1).id == new[-1].id == s["current"]["y"]
    # the resumed run ends with hole 1 still avoided and the open holes intact
    assert s["holes"][0]["depth_final_model_mm"] < -10
    assert all(h["depth_final_model_mm"] > 9 for h in s["holes"][1:])
    log = read_log(folder)
    resumes = [e for e in log.events if e["kind"] == "resume"]
    assert len(resumes) == 1 and resumes[0]["from_versions"]["y"] == first_update.id
    assert json.loads((folder / "resume_01.json").read_text())["resume"] == 1
    assert read_config(folder)["resumes"] == 1
    # a second resume continues the same history
    s2 = resume_session(folder, cycles=1, progress=False)
    assert s2["resume"] == 2 and s2["started_from"]["y"] == new[-1].id
    with pytest.raises(SessionError, match="session settings"):
        resume_session(tmp_path / "nothing", cycles=1)
    with pytest.raises(ValueError, match="cycles"):
        resume_session(folder, cycles=0)


def _kill_scenario(folder, delay, realtime=False, started=None, kill_times=None):
    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    p = subprocess.Popen([sys.executable, "-m", "liveteach.cli", "peg-in-hole", "--no-workload",
                          "--no-progress", "--out", str(folder)] + ["--realtime"] * realtime,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    t0 = time.monotonic()  # the kill comes `delay` after the session began recording
    while not (folder / "history.json").exists() and p.poll() is None \
            and time.monotonic() - t0 < 120:
        time.sleep(0.01)
    t_recording = time.time()
    time.sleep(delay)
    if started is not None:  # the run's pid and its writer processes just before the kill
        started += [p.pid, _writer_children(p.pid)]
    t_kill = time.time()
    p.send_signal(signal.SIGKILL)
    _, err = p.communicate()
    if kill_times is not None:
        kill_times.append((t_recording, t_kill))
    return p.returncode, err


# "A crash loses at most the last second": the session log flushes every second of wall time;
# slack for the chunk's write (through the writer process in real time) on a busy machine.
FLUSH_S, KILL_SLACK_S = 1.0, 0.5


def _seconds_lost(folder, t_recording, t_kill):
    """Wall time between the last chunk on disk taking its rows (its header's ``wall_time``; the
    recording's start if no chunk is) and the kill: what the kill lost is at most this."""
    from liveteach.storage.files import load_arrays
    chunks = sorted((folder / "log").glob("chunk_*.npz"))
    last = load_arrays(chunks[-1], "SessionLogChunk")[0]["wall_time"] if chunks else t_recording
    return t_kill - last


@pytest.mark.xdist_group("wall_clock_timing")  # kill timing: one at a time
def test_sigkill_of_a_real_session_at_random_moments(tmp_path):
    from concurrent.futures import ThreadPoolExecutor
    rng = np.random.default_rng(11)
    delays = rng.uniform(0.0, 4.0, 2)  # the supervised execution takes ~4-5 s
    folders = [tmp_path / f"kill{i}" for i in range(len(delays))]
    times = [[] for _ in folders]
    with ThreadPoolExecutor(max_workers=2) as pool:
        codes = list(pool.map(lambda f, d, t: _kill_scenario(f, d, kill_times=t), folders,
                              delays, times))
    seen = {"sessions": 0, "versions": 0, "rows": 0}
    lost = []
    for folder, (code, err), ((t_rec, t_kill),) in zip(folders, codes, times):
        assert code in (-signal.SIGKILL, 0), err
        seen["sessions"] += 1
        h = ModelHistory(folder, create=False)
        ids = [r.id for r in h.versions()]
        assert ids == list(range(len(ids))) and len(ids) >= 3
        for r in h.versions():  # every completed version loads, valid
            m = h.model(r.id)
            assert np.all(np.isfinite(m.means)) and np.all(np.isfinite(m.priors))
            np.linalg.cholesky(m.covariances)
            assert r.parent is None or r.parent in ids
        log = read_log(folder)  # readable up to its last flush, rows contiguous from t = 0
        if log.rows:
            np.testing.assert_allclose(log["t"], np.arange(log.rows) * 1e-3, atol=1e-9)
        assert {e["version"] for e in log.events if e["kind"] == "update"} <= set(ids)
        # the kill lost at most the last second of rows (none if the run had logged them all)
        if log.rows < round(3 * read_config(folder)["period_s"] / 1e-3):
            lost.append(_seconds_lost(folder, t_rec, t_kill))
            assert lost[-1] <= FLUSH_S + KILL_SLACK_S, (folder, lost[-1])
        seen["versions"] += len(ids)
        seen["rows"] += log.rows
    print(f"\n{len(folders)} SIGKILLed peg-in-hole sessions (kills {np.round(delays, 2)} s "
          f"into the recording): {seen['versions']} versions and {seen['rows']} log rows "
          f"read back; last flush {np.round(lost, 2)} s before the kills mid-run")
    # rows read back (how many the runs logged before the kills depends on the machine's speed
    # and load: 7,386 once with both cores busy, over 10,000 on a quiet machine)
    assert seen["sessions"] == len(folders) and seen["rows"] > 2000
    # a killed session resumes from its last completed version
    folder = folders[0]
    last = ModelHistory(folder, create=False).current(1).id
    s = resume_session(folder, cycles=1, progress=False)
    assert s["started_from"]["y"] == last


def _writer_children(parent: int) -> list[int]:
    """Live liveteach writer processes started by ``parent`` (their command line names it)."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            cmd = open(f"/proc/{d}/cmdline", "rb").read().split(b"\0")
            state = open(f"/proc/{d}/stat").read().split(")")[-1].split()[0]
        except OSError:
            continue
        if state != "Z" and any(a.endswith(b"writer_process.py") for a in cmd) \
                and str(parent).encode() in cmd:
            out.append(int(d))
    return out


@pytest.mark.xdist_group("wall_clock_timing")  # kill timing: one at a time
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_a_real_time_session(tmp_path):
    """--realtime writes through a writer process: after a SIGKILL the session reads back like
    one written by the loop itself, and the writer has died with the run."""
    folder = tmp_path / "rt"
    seen, times = [], []
    code, err = _kill_scenario(folder, 2.5, realtime=True, started=seen, kill_times=times)
    assert code == -signal.SIGKILL, err
    pid, writers = seen
    assert len(writers) == 1  # one writer process for the history and the log
    deadline = time.monotonic() + 5.0
    while _writer_children(pid) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not _writer_children(pid)
    h = ModelHistory(folder, create=False)
    assert [r.id for r in h.versions()][:3] == [0, 1, 2]
    for r in h.versions():
        np.linalg.cholesky(h.model(r.id).covariances)
    log = read_log(folder)
    # 2.5 s of ticks, flushed every second: two chunks at least (the rows in them depend on how
    # many ticks this machine ran in that time: 631 on a loaded 2-core VM, ~2500 on an idle one)
    assert log.chunks >= 2 and log.rows > 0
    np.testing.assert_allclose(log["t"], np.arange(log.rows) * 1e-3, atol=1e-9)
    # the kill lost at most the last second (the rows since the last flush)
    assert _seconds_lost(folder, *times[0]) <= FLUSH_S + KILL_SLACK_S


# ------------------------------------------------------------------ issue 14, items 4-6
def test_a_session_folder_is_refused_then_moved_aside_with_force(tmp_path, capsys):
    """Item 4: a run into a folder holding a session refuses (one line, exit 2); with --force
    the old session is moved aside intact and the new folder holds only the new run's files."""
    from liveteach.storage.session import write_config
    folder = tmp_path / "out"
    stale = {"fig5.png": b"old fig5", "resume_01.json": b"{}", "summary.json": b"{}",
             "models/y_update_03.npz": b"old model"}
    write_config(folder, {"scenario": "peg-in-hole", "seed": 5})
    for name, data in stale.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    assert cli.main(["peg-in-hole", "--no-workload", "--no-progress", "--out", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(folder) in err and "--force" in err
    assert all((folder / n).read_bytes() == d for n, d in stale.items())  # untouched
    assert cli.build_parser().parse_args(["peg-in-hole", "--out", "x", "--force"]).force
    run_peg_in_hole(folder, force=True, time_scale=0.3, workload=False, figures=False,
                    progress=False)
    aside = [d for d in tmp_path.iterdir() if d.name.startswith("out.old-")]
    assert len(aside) == 1 and str(aside[0]) in capsys.readouterr().err
    assert all((aside[0] / n).read_bytes() == d for n, d in stale.items())
    assert read_config(aside[0])["seed"] == 5
    for name in ("fig5.png", "resume_01.json", "models/y_update_03.npz"):
        assert not (folder / name).exists()
    assert read_config(folder)["seed"] == 0 and (folder / "summary.json").stat().st_size > 100


@SHARES_SESSION
def test_the_demonstration_is_recorded_bit_for_bit(session):
    """Item 5: the recorded demonstration is the demonstration a run without recording takes."""
    from liveteach.scenarios.peg_in_hole import record_demonstration
    from liveteach.sim.operator import TaskPlan
    folder, s = session
    d = read_log(folder, "demo")
    t, X, period = record_demonstration(0, TaskPlan())  # no recording
    np.testing.assert_array_equal(d["t"] - d["t"][0], t)
    np.testing.assert_array_equal(d["slave"], X)
    assert [e["kind"] for e in d.events] == ["demonstration_start", "demonstration_end"]
    assert d.events[-1]["period_s"] == period == s["config"]["period_s"]
    assert d.rows == s["demonstration"]["samples"] and d.chunks >= 2
    assert read_config(folder)["stage"] == "supervised execution"


def _start_run(folder):
    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    return subprocess.Popen([sys.executable, "-m", "liveteach.cli", "peg-in-hole",
                             "--no-workload", "--no-progress", "--out", str(folder)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)


def _stage(folder):
    try:
        return json.loads((folder / "session.json").read_text())["config"]["stage"]
    except (OSError, ValueError, KeyError):
        return None


def _kill_when(folder, ready):
    """Start the default run, SIGKILL it as soon as ``ready(folder)`` holds (files watched)."""
    p = _start_run(folder)
    t0 = time.monotonic()
    while not ready(folder) and p.poll() is None and time.monotonic() - t0 < 300:
        time.sleep(0.005)
    p.send_signal(signal.SIGKILL)
    _, err = p.communicate()
    return p.returncode, err


def _in_demonstration(folder):  # two chunks of the demonstration on disk, still taking it
    return (folder / "demo" / "chunk_000001.npz").exists() and _stage(folder) == "demonstration"


def _in_fit(folder):
    return _stage(folder) == "fit"


@SHARES_SESSION
def test_sigkill_during_the_demonstration_and_the_fit(session, tmp_path, capsys):
    """Item 5: a run killed while the demonstration is taken leaves it so far on disk (and
    resume says it cannot continue); killed during the fit it leaves the whole demonstration,
    and resume fits the same models from it and ends where the uninterrupted run ended."""
    from concurrent.futures import ThreadPoolExecutor

    from liveteach.models.gmm import GMM
    ref_folder, ref = session
    full = read_log(ref_folder, "demo")
    demo_f, fit_f = tmp_path / "killed_in_demo", tmp_path / "killed_in_fit"
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = list(pool.map(_kill_when, [demo_f, fit_f], [_in_demonstration, _in_fit]))
    for code, err in runs:
        assert code == -signal.SIGKILL, err
    # killed during the demonstration: the settings and the demonstration so far, exact
    d = read_log(demo_f, "demo")
    assert d.chunks >= 2 and 0 < d.rows < full.rows and not (demo_f / "history.json").exists()
    np.testing.assert_array_equal(d["slave"], full["slave"][:d.rows])
    np.testing.assert_array_equal(d["t"], full["t"][:d.rows])
    assert read_config(demo_f)["stage"] == "demonstration"
    assert cli.main(["resume", str(demo_f), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(demo_f) in err
    assert "incomplete" in err and f"{d.rows} samples" in err and "cannot be resumed" in err
    # killed during the fit: the whole demonstration, no models yet
    d = read_log(fit_f, "demo")
    np.testing.assert_array_equal(d["slave"], full["slave"])
    assert not (fit_f / "history.json").exists() and read_config(fit_f)["stage"] == "fit"
    s = resume_session(fit_f, progress=False, figures=False)
    assert s["fitted_from_demonstration"] and s["cycles"] == 3
    h, h_ref = ModelHistory(fit_f, create=False), ModelHistory(ref_folder, create=False)
    for a in range(3):  # the originals fitted from the recording are the run's, bit for bit
        m, m_ref = h.model(a), h_ref.model(a)
        np.testing.assert_array_equal(m.means, m_ref.means)
        np.testing.assert_array_equal(m.covariances, m_ref.covariances)
    # ... and the session continues as the uninterrupted run: same updates, holes, locality
    assert s["updates"] == ref["updates"] == 2
    assert s["holes"] == ref["holes"] and s["locality_rms_mm"] == ref["locality_rms_mm"]
    np.testing.assert_array_equal(h.current_model(1).means, h_ref.current_model(1).means)
    assert read_config(fit_f)["cap_time_s"] == ref["config"]["cap_time_s"]


@SHARES_SESSION
def test_resume_restores_what_the_person_knows_and_draws_its_figures(session, tmp_path):
    """Item 6: the person remembers that it corrected hole 1 and does not push there again, so
    the first resumed cycle learns nothing (before the fix: two updates over hole 1, from an
    anticipated push, although the agent already avoided it at -15.6 mm)."""
    import shutil
    folder = tmp_path / "copy"
    shutil.copytree(session[0], folder)
    s = resume_session(folder, cycles=1, progress=False)
    assert s["person"] == {"known_blocked": [1], "expects_learned": [1]}
    assert s["updates_per_cycle"] == [0] and s["interventions"] == [] and not s["new_versions"]
    assert s["holes"][0]["depth_first_cycle_mm"] < -15 and s["locality_rms_mm"] == 0.0
    assert s["dominance_max_per_cycle"][0] < 0.7
    for name in ("resume_01_fig3.png", "resume_01_fig4.png"):
        assert (folder / name).read_bytes()[:4] == b"\x89PNG"
    log = read_log(folder)
    assert [e for e in log.events if e["kind"] == "person"][-1]["expects_learned"] == [1]
    # the old behaviour, for contrast: a person who forgot (a revert resets what it expects)
    h = ModelHistory(folder, create=False)
    cur = h.current(1).id
    h.revert(h.current(1).parent)
    h.revert(cur)  # back to the same model, but the person knows a revert happened
    s2 = resume_session(folder, cycles=1, progress=False, figures=False)
    assert s2["person"]["expects_learned"] == []
    assert s2["updates_per_cycle"][0] >= 1
    assert [iv[2:] for iv in s2["interventions"]][0] == [1, "anticipated"]


#: session.json as the code before PegInHoleConfig wrote it (the default run's, read back from a
#: real run): the options it held, and the run's state
OLD_SESSION_CONFIG = {"scenario": "peg-in-hole", "blocked": [1], "cycles": 3, "batch_size": 3000,
                      "alpha": 10.0, "threshold": 0.7, "coupling": True, "seed": 0,
                      "n_components": 20, "time_scale": 1.0, "period_s": 18.629330245020096,
                      "cap_time_s": 17.464937225460627, "faults": None, "resumes": 0,
                      "stage": "supervised execution"}


@SHARES_SESSION
def test_the_configuration_is_written_to_the_session_and_read_back_as_the_dataclass(session):
    from liveteach.scenarios.peg_in_hole import PegInHoleConfig
    folder, s = session
    settings = read_config(folder)
    cfg = PegInHoleConfig.from_session(settings)
    assert cfg == PegInHoleConfig(workload=False, figures=False, progress=False)
    assert {k: settings[k] for k in ("period_s", "cap_time_s", "resumes", "stage")} == {
        "period_s": s["config"]["period_s"], "cap_time_s": s["config"]["cap_time_s"],
        "resumes": 0, "stage": "supervised execution"}
    old = PegInHoleConfig.from_session(OLD_SESSION_CONFIG)  # options it lacks: the defaults
    assert old == PegInHoleConfig() and old.blocked == (1,) and old.faults is None
    assert PegInHoleConfig.from_session({**OLD_SESSION_CONFIG, "faults": "dropout:0.05",
                                         "blocked": [2, 1]}).faults == "dropout:0.05"
    with pytest.raises(ValueError, match="cycles must be an integer >= 3"):
        PegInHoleConfig.from_session({**OLD_SESSION_CONFIG, "cycles": 2})
    with pytest.raises(ValueError, match="time_scale must be a finite number > 0"):
        PegInHoleConfig(time_scale=0)


@SHARES_SESSION
def test_a_session_json_of_the_earlier_format_resumes(session, tmp_path):
    """A session whose session.json the code before PegInHoleConfig wrote resumes as a new one
    does (the same person, nothing relearned: as in the test above), and its settings come back
    with every option."""
    import shutil

    from liveteach.scenarios.peg_in_hole import PegInHoleConfig
    from liveteach.storage.session import write_config
    folder = tmp_path / "old"
    shutil.copytree(session[0], folder)
    new = read_config(folder)
    write_config(folder, {**OLD_SESSION_CONFIG, "period_s": new["period_s"],
                          "cap_time_s": new["cap_time_s"]})
    s = resume_session(folder, cycles=1, progress=False, figures=False)
    assert s["resume"] == 1 and s["person"] == {"known_blocked": [1], "expects_learned": [1]}
    assert s["updates_per_cycle"] == [0] and s["interventions"] == [] and not s["new_versions"]
    assert s["holes"][0]["depth_first_cycle_mm"] < -15 and s["locality_rms_mm"] == 0.0
    back = read_config(folder)
    assert back["resumes"] == 1 and back["period_s"] == new["period_s"]
    assert PegInHoleConfig.from_session(back) == PegInHoleConfig()


def test_sigterm_ends_a_run_as_ctrl_c_does(tmp_path):
    """A terminal closed or a ``kill`` (SIGTERM), here during the demonstration: the run closes
    its session as on Ctrl+C (the demonstration recorded so far readable), says so on one line
    and exits 130, without a traceback."""
    import signal
    import subprocess
    import sys
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "liveteach.cli", "peg-in-hole", "--no-workload",
                          "--no-progress", "--out", str(out)], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    deadline = time.monotonic() + 120
    while not (out / "demo").is_dir() or not any((out / "demo").glob("chunk_*.npz")):
        assert p.poll() is None and time.monotonic() < deadline, p.stderr.read()
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 130, err
    assert "interrupted (SIGTERM)" in err and "Traceback" not in err
    demo = read_log(out, name="demo")
    assert demo["t"].size >= 1000  # at least the first second's chunk, every row intact
    np.testing.assert_allclose(np.diff(demo["t"]), 1e-3, atol=1e-9)
    assert read_config(out)["stage"] == "demonstration"


def test_resume_says_what_to_do_with_a_teaching_session(tmp_path, capsys):
    from liveteach.storage.session import write_config
    write_config(tmp_path, {"scenario": "teach peg-in-hole"})
    assert cli.main(["resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "a teaching session ('teach peg-in-hole')" in err and "--resume" in err
