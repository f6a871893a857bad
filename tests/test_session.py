"""Session folder: model history with undo, a log that survives SIGKILL, the CLI commands."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import liveteach as lt
from liveteach.cli import main
from liveteach.storage.files import ModelFileError
from liveteach.models.partial import partial_update
from liveteach.storage.session import (FIG4_SIGNALS, ModelHistory, SessionError, SessionLog,
                                       SessionRecorder, read_config, read_log, write_config)

TWO_PI = 2 * np.pi


@pytest.fixture(scope="module")
def model():
    s = np.linspace(0, TWO_PI, 600, endpoint=False)
    return lt.GMM(6, periodic={0: TWO_PI}).fit(np.c_[s, 0.05 * np.sin(s)])


def _batch(lo, hi, offset, n=200):
    s = np.linspace(lo, hi, n)
    return np.c_[s, 0.05 * np.sin(s) + offset]


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        self.t += 1.0
        return self.t


# ---------------------------------------------------------------- history
def test_versions_revert_and_parent(tmp_path, model):
    h = ModelHistory(tmp_path / "s", clock=Clock())
    r0 = h.add(model, 1, note="original")
    assert (r0.id, r0.parent, r0.file) == (0, None, "models/v0000_axis1.npz")
    m1 = partial_update(model, _batch(1, 2, 0.01), alpha=10)
    r1 = h.add(m1, 1, phase_range=(1.0, 2.0), n_points=200, alpha=10.0, t=12.5)
    m2 = partial_update(m1, _batch(3, 4, -0.02), alpha=10)
    r2 = h.add(m2, 1, phase_range=(3.0, 4.0), n_points=200, alpha=10.0)
    assert (r1.parent, r2.parent) == (0, 1)
    assert h.current(1).id == 2
    # undo the wrong correction: back to version 1, nothing deleted
    h.revert(1)
    assert h.current(1).id == 1 and len(h.versions()) == 3
    assert (tmp_path / "s" / r2.file).exists()
    np.testing.assert_array_equal(h.current_model(1).means, m1.means)
    # the next update is learned from the reverted version and says so
    m3 = partial_update(h.current_model(1), _batch(3, 4, 0.0), alpha=10)
    r3 = h.add(m3, 1, phase_range=(3.0, 4.0), n_points=200, alpha=10.0)
    assert r3.parent == 1 and h.lineage(3) == [3, 1, 0]
    assert h.events[0]["kind"] == "revert" and h.events[0]["previous"] == 2
    # other axes have their own current version
    rx = h.add(model, 0)
    assert rx.parent is None and h.axes == [0, 1] and h.current(1).id == 3
    assert r1.wall_time == 1002.0 and r1.t == 12.5


def test_history_survives_a_restart(tmp_path, model):
    h = ModelHistory(tmp_path)
    h.add(model, 1)
    m1 = partial_update(model, _batch(1, 2, 0.01), alpha=10)
    h.add(m1, 1, phase_range=(1.0, 2.0), n_points=200, alpha=10.0)
    h.revert(0)
    h2 = ModelHistory(tmp_path)  # a new process on the same folder
    assert [asdict_(r) for r in h2.versions()] == [asdict_(r) for r in h.versions()]
    assert h2.current(1).id == 0 and h2.events == h.events
    np.testing.assert_array_equal(h2.model(1).means, m1.means)
    np.testing.assert_array_equal(h2.model(1).covariances, m1.covariances)
    r = h2.add(partial_update(model, _batch(2, 3, 0.0), alpha=10), 1)
    assert r.id == 2 and r.parent == 0
    doc = json.loads((tmp_path / "history.json").read_text())
    assert doc["format"] == "liveteach-session-history" and doc["current"] == {"1": 2}


def asdict_(r):
    from dataclasses import asdict
    return asdict(r)


def test_history_file_is_the_json_of_the_whole_history(tmp_path, model):
    """history.json, rewritten at every change from each version's text encoded once, is byte
    for byte what io.write_json makes of the whole history (any version, note, revert)."""
    from dataclasses import asdict

    from liveteach.storage.files import json_bytes
    from liveteach.storage.session import FORMAT_VERSION, HISTORY_FORMAT

    def expected(h):
        return json_bytes({"format": HISTORY_FORMAT, "format_version": FORMAT_VERSION,
                           "current": {str(a): v for a, v in sorted(h.current_ids.items())},
                           "versions": [asdict(h.records[i]) for i in sorted(h.records)],
                           "events": h.events})

    h = ModelHistory(tmp_path, clock=Clock())
    assert h._history_bytes() == expected(h)  # no version yet
    h.add(model, 0, note="original x")
    h.add(model, 1, note='a "quoted" note,\nover two lines, \u00e9')
    h.add(model, 1, phase_range=(0.5, 1.5), n_points=200, alpha=10.0, t=2.5)
    h.revert(1)
    h.add(model, 1, phase_range=(-0.1, 0.2), n_points=7, alpha=None, t=None, note="@@")
    assert (tmp_path / "history.json").read_bytes() == expected(h)
    h2 = ModelHistory(tmp_path)  # read back; its first write encodes every record again
    h2.revert(2)
    assert (tmp_path / "history.json").read_bytes() == expected(h2)
    assert [r.note for r in h2.versions()][1] == 'a "quoted" note,\nover two lines, \u00e9'


def test_history_errors(tmp_path, model):
    with pytest.raises(SessionError, match="no history.json"):
        ModelHistory(tmp_path / "nothing", create=False)
    h = ModelHistory(tmp_path)
    h.add(model, 1)
    with pytest.raises(SessionError, match="version 7 is not in the history"):
        h.revert(7)
    with pytest.raises(SessionError, match="integer id"):
        h.get("x")
    with pytest.raises(SessionError, match="axis 2 has no model"):
        h.current(2)
    (tmp_path / "history.json").write_text("{not json")
    with pytest.raises(SessionError, match="cannot read the history"):
        ModelHistory(tmp_path)


# ---------------------------------------------------------------- log
def test_log_roundtrip_and_events(tmp_path):
    clock = iter(np.arange(0, 100, 0.25))  # each call a quarter second later
    log = SessionLog(tmp_path, flush_every=1.0, clock=lambda: next(clock))
    assert list(log.signals) == list(FIG4_SIGNALS)
    rows = []
    for k in range(10):
        v = [k * 1e-3, 0.1 * k, np.full(3, k), np.arange(3) + k, -np.arange(3.0) * k,
             np.ones(3) * k, np.array([k, 2 * k, 3 * k])]
        rows.append(v)
        log.append(*v)
    log.event("update", t=0.005, version=3, phase_range=[1.0, 2.0])
    log.record(t=1.0, phase=2.0, gamma=np.zeros(3), master=np.zeros(3), slave=np.zeros(3),
               ref=np.zeros(3), hand=np.zeros(3))
    log.close()
    d = read_log(tmp_path)
    assert d.rows == 11 and d.chunks >= 3  # a flush each second of (fake) wall time
    np.testing.assert_array_equal(d["t"][:10], [r[0] for r in rows])
    np.testing.assert_array_equal(d["hand"][:10], np.array([r[6] for r in rows]))
    assert d["gamma"].shape == (11, 3) and d["t"].shape == (11,)
    assert d.events[0]["kind"] == "update" and d.events[0]["version"] == 3
    # a log reopened on the folder continues the numbering, nothing is overwritten
    n = d.chunks
    log2 = SessionLog(tmp_path)
    log2.append(*rows[0])
    log2.close()
    assert read_log(tmp_path).chunks == n + 1 and read_log(tmp_path).rows == 12
    with pytest.raises(ValueError, match="missing signals"):
        log2.record(t=1.0)


def test_background_writer(tmp_path):
    log = SessionLog(tmp_path, signals={"t": 1, "x": 2}, flush_every=1e9, capacity=100,
                     background=True)
    for k in range(1050):  # 10 forced flushes at capacity, the rest at close
        log.append(k * 1e-3, (k, -k))
    log.event("fault", t=1.0, fault="stale", start=1.0, end=1.2)
    assert log.rows_flushed == 1000
    log.close()
    assert log.rows_written == 1050
    d = read_log(tmp_path)
    np.testing.assert_array_equal(d["t"], np.arange(1050) * 1e-3)
    np.testing.assert_array_equal(d["x"][:, 1], -np.arange(1050.0))
    assert d.chunks == 11 and d.events[0]["kind"] == "fault" and d.events[0]["end"] == 1.2


def test_flush_between_ticks_in_steps_keeps_every_row_in_order(tmp_path):
    """auto_flush=False: the loop calls maybe_flush between ticks; a due chunk is encoded one
    array per call (never a whole flush in one call), chunks stay in order even when a forced
    flush (a full buffer, close) comes in the middle of one."""
    now = [0.0]
    log = SessionLog(tmp_path, signals={"t": 1, "x": 2}, flush_every=0.1, capacity=500,
                     background=True, auto_flush=False, clock=lambda: now[0])
    for k in range(3000):
        now[0] = k * 1e-3  # one tick per ms of this fake clock
        log.append(k * 1e-3, (k, -k))
        if k == 1234:
            log.event("update", t=k * 1e-3, version=7)
        log.maybe_flush()
    log.close()
    d = read_log(tmp_path)
    np.testing.assert_array_equal(d["t"], np.arange(3000) * 1e-3)
    np.testing.assert_array_equal(d["x"][:, 0], np.arange(3000.0))
    assert [e["version"] for e in d.events if e["kind"] == "update"] == [7]
    assert d.chunks >= 25  # every ~0.1 s of the fake clock
    # a forced flush while a chunk is being encoded in steps: the older chunk goes first
    log = SessionLog(tmp_path / "b", signals={"t": 1}, flush_every=1e-9, capacity=10**4,
                     auto_flush=False)
    for k in range(10):
        log.append(float(k))
    log.maybe_flush()  # rows 0-9 taken, their chunk half encoded
    assert log._encoding is not None
    for k in range(10, 15):
        log.append(float(k))
    log.close()
    np.testing.assert_array_equal(read_log(tmp_path / "b")["t"], np.arange(15.0))


def test_background_recorder_writes_versions_and_log_from_idle(tmp_path, model):
    """background=True: a version is only queued by version(); idle() adds it (its files go to
    the writer process) and logs its update event; everything is on disk after close()."""
    rec = SessionRecorder(tmp_path, background=True, flush_every=1e-9)
    rec.original(model, 1)
    v1 = partial_update(model, _batch(0.5, 1.5, 0.01), alpha=10.0)
    v2 = partial_update(v1, _batch(2.0, 3.0, 0.02), alpha=10.0)
    zeros = [np.zeros(w) for w in FIG4_SIGNALS.values()]
    for k in range(300):
        rec.tick(k * 1e-3, *zeros[1:])
        if k in (100, 200):
            rec.version(v1 if k == 100 else v2, 1, phase_range=(0.5, 1.5), n_points=200,
                        alpha=10.0, t=k * 1e-3)
            assert len(rec.history.versions()) == (1 if k == 100 else 2)  # queued only
        rec.idle(k)
    rec.close()
    h = ModelHistory(tmp_path, create=False)
    assert [(r.id, r.parent) for r in h.versions()] == [(0, None), (1, 0), (2, 1)]
    np.testing.assert_array_equal(h.current_model(1).means, v2.means)
    np.testing.assert_array_equal(h.model(1).covariances, v1.covariances)
    log = read_log(tmp_path)
    np.testing.assert_allclose(log["t"], np.arange(300) * 1e-3)
    ups = [e for e in log.events if e["kind"] == "update"]
    assert [(e["version"], e["parent"], e["t"]) for e in ups] == [(1, 0, 0.1), (2, 1, 0.2)]
    h2 = rec.history  # after close, a revert on the recorder's history is written directly
    h2.revert(1)
    assert ModelHistory(tmp_path, create=False).current(1).id == 1


def test_background_write_errors_are_raised(tmp_path, model):
    rec = SessionRecorder(tmp_path / "s", background=True)
    rec.original(model, 1)
    (tmp_path / "s" / "models").rename(tmp_path / "s" / "old_models")
    (tmp_path / "s" / "models").write_text("no longer a folder")
    rec.version(model, 1, t=0.0)
    rec.idle()
    rec.version(model, 1, t=0.1)  # after a failure nothing more is written
    rec.idle()
    with pytest.raises(OSError, match="writing the history failed.*v0001_axis1"):
        rec.close()
    h = ModelHistory(tmp_path / "s", create=False)  # the last history on disk: files it lists
    assert [r.id for r in h.versions()] == [0] and h.current(1).id == 0
    assert not (tmp_path / "s" / "old_models" / "v0002_axis1.npz").exists()


def test_background_log_write_errors_are_raised(tmp_path):
    log = SessionLog(tmp_path, signals={"t": 1}, flush_every=1e9, background=True)
    log.append(0.0)
    (tmp_path / "log").rename(tmp_path / "old_log")
    (tmp_path / "log").write_text("no longer a folder")
    log.flush()
    log.append(1.0)
    with pytest.raises(OSError, match="writing a log chunk failed.*chunk_000000"):
        log.close()
    assert log._writer is None  # its own writer process is closed all the same


def test_config_roundtrip(tmp_path):
    write_config(tmp_path, {"faults": "dropout:0.05", "seed": np.int64(3), "alpha": 10.0})
    assert read_config(tmp_path) == {"faults": "dropout:0.05", "seed": 3, "alpha": 10.0}
    with pytest.raises(SessionError, match="cannot read"):
        read_config(tmp_path / "none")


def test_log_errors(tmp_path):
    with pytest.raises(SessionError, match="no log folder"):
        read_log(tmp_path)
    with pytest.raises(ValueError, match="width"):
        SessionLog(tmp_path, signals={"t": 0})
    with pytest.raises(ValueError, match="flush_every"):
        SessionLog(tmp_path, flush_every=0)
    log = SessionLog(tmp_path, flush_every=10)
    log.append(*(np.zeros(w) for w in FIG4_SIGNALS.values()))
    log.close()
    (tmp_path / "log" / "chunk_000000.npz").rename(tmp_path / "log" / "chunk_000001.npz")
    (tmp_path / "log" / "chunk_000000.npz").write_bytes(b"garbage")  # a bad chunk before the last
    with pytest.raises(ModelFileError):
        read_log(tmp_path)


# ---------------------------------------------------------------- SIGKILL at random moments
CHILD = r"""
import sys, time
import numpy as np
from liveteach.models.gmm import GMM
from liveteach.models.partial import partial_update
from liveteach.storage.session import ModelHistory, SessionLog
folder = sys.argv[1]
s = np.linspace(0, 2 * np.pi, 400, endpoint=False)
m = GMM(4, periodic={0: 2 * np.pi}).fit(np.c_[s, 0.05 * np.sin(s)])
h = ModelHistory(folder)
r = h.add(m, 1, note="original")
print("V", r.id, flush=True)
log = SessionLog(folder, flush_every=0.05, capacity=4096)
print("READY", flush=True)
k = 0
while True:
    t = k * 1e-3
    f = float(k)
    log.append(t, (t % 1.0) * 2 * np.pi, (f, f + 1, f + 2), (f, -f, 0.5 * f), (2 * f, 0, 0),
               (0, 0, 3 * f), (1, 2, 3))
    if log.rows_flushed != getattr(log, "_reported", 0):
        log._reported = log.rows_flushed
        print("F", log.rows_flushed, flush=True)
    if k % 150 == 149:
        lo = (k // 150) * 0.3 % 6.0
        X = np.c_[np.linspace(lo, lo + 0.3, 150), 0.05 * np.sin(np.linspace(lo, lo + 0.3, 150)) + 0.01]
        cur = h.current_model(1)
        r = h.add(partial_update(cur, X, alpha=10.0), 1, phase_range=(lo, lo + 0.3), n_points=150,
                  alpha=10.0, t=t)
        log.event("update", t=t, version=r.id)
        print("V", r.id, flush=True)
    if k % 10 == 0:
        time.sleep(0.001)
    k += 1
"""


def _kill_run(folder, delay):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(folder)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    first = p.stdout.readline()  # "V 0": the original is saved
    ready = p.stdout.readline()
    assert first.startswith("V 0") and ready.strip() == "READY", (first, ready, p.stderr.read())
    t_ready = time.time()  # the log exists: its flush schedule has started
    time.sleep(delay)
    t_kill = time.time()
    p.send_signal(signal.SIGKILL)
    out, err = p.communicate()
    assert p.returncode == -signal.SIGKILL, err
    lines = [first] + out.splitlines()
    versions = [int(x.split()[1]) for x in lines if x.startswith("V ")]
    flushed = [int(x.split()[1]) for x in lines if x.startswith("F ")]
    return versions, (flushed[-1] if flushed else 0), t_ready, t_kill


def _last_flush_wall_time(folder):
    """``time.time()`` at which the last chunk on disk took its rows (its header's
    ``wall_time``): every row appended before it is on disk. None if no chunk is."""
    from liveteach.storage.files import load_arrays
    chunks = sorted((Path(folder) / "log").glob("chunk_*.npz"))
    return load_arrays(chunks[-1], "SessionLogChunk")[0]["wall_time"] if chunks else None


# A kill loses at most the rows since the last flush, flush_every seconds of them (the session
# log's claim); slack for the write itself and a busy machine's scheduling.
KILL_SLACK_S = 0.5


@pytest.mark.xdist_group("wall_clock_timing")  # kill timing: one at a time
def test_sigkill_at_random_moments_loses_nothing_completed(tmp_path):
    from concurrent.futures import ThreadPoolExecutor
    rng = np.random.default_rng(7)
    runs = 8
    delays = rng.uniform(0.2, 1.5, runs)
    folders = [tmp_path / f"run{i:02d}" for i in range(runs)]
    with ThreadPoolExecutor(max_workers=2) as pool:  # two sessions at a time (2 cores)
        results = list(pool.map(_kill_run, folders, delays))
    totals = {"versions": 0, "rows": 0, "tmp_left": 0, "orphans": 0}
    gaps = []
    for folder, (versions, flushed, t_ready, t_kill) in zip(folders, results):
        # every version whose add() returned is in the history and loads, with its lineage
        h = ModelHistory(folder, create=False)
        ids = [r.id for r in h.versions()]
        assert set(versions) <= set(ids)
        assert ids == list(range(len(ids)))
        assert len(ids) - len(versions) in (0, 1)  # at most the one being added when killed
        for r in h.versions():
            m = h.model(r.id)
            assert np.all(np.isfinite(m.means)) and r.parent == (None if r.id == 0 else r.id - 1)
            np.linalg.cholesky(m.covariances)
        assert h.current(1).id == ids[-1]
        # the log reads back up to (at least) its last reported flush, every row intact
        d = read_log(folder)
        assert d.rows >= flushed
        k = np.arange(d.rows, dtype=float)
        np.testing.assert_array_equal(d["t"], k * 1e-3)
        np.testing.assert_array_equal(d["gamma"], np.c_[k, k + 1, k + 2])
        np.testing.assert_array_equal(d["ref"][:, 2], 3 * k)
        logged = [e["version"] for e in d.events if e["kind"] == "update"]
        assert set(logged) <= set(ids) and logged == sorted(logged)
        # the kill lost at most the rows of the last flush_every (0.05 s) before it
        last = _last_flush_wall_time(folder)
        gaps.append(t_kill - (t_ready if last is None else last))
        assert gaps[-1] <= 0.05 + KILL_SLACK_S, (folder, gaps[-1])
        totals["versions"] += len(ids)
        totals["rows"] += d.rows
        totals["tmp_left"] += len([p for p in folder.rglob("*.tmp")])
        listed = {r.file for r in h.versions()}
        totals["orphans"] += len([p for p in (folder / "models").glob("*.npz")
                                  if f"models/{p.name}" not in listed])
    print(f"\n{runs} SIGKILLed sessions: {totals['versions']} model versions and "
          f"{totals['rows']} log rows read back; {totals['tmp_left']} temporary files and "
          f"{totals['orphans']} unlisted model files left by kills mid-write; last flush "
          f"{1e3 * min(gaps):.0f}-{1e3 * max(gaps):.0f} ms before the kill")
    assert totals["versions"] > runs and totals["rows"] > 1000 * runs
    # a killed session continues: a new history and log on the same folder
    folder = tmp_path / "run00"
    h = ModelHistory(folder)
    last = h.current(1).id
    r = h.add(h.current_model(1), 1)
    assert r.parent == last and r.id == last + 1
    n = read_log(folder).chunks
    log = SessionLog(folder)
    log.append(*(np.zeros(w) for w in FIG4_SIGNALS.values()))
    log.close()
    assert read_log(folder).chunks == n + 1


# ---------------------------------------------------------------- CLI
def test_cli_history_and_revert(tmp_path, model, capsys):
    h = ModelHistory(tmp_path)
    h.add(model, 1)
    h.add(partial_update(model, _batch(1, 2, 0.01), alpha=10), 1, phase_range=(1.0, 2.0),
          n_points=200, alpha=10.0)
    assert main(["history", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["id", "parent", "time", "axis", "phase", "range", "(rad)",
                              "points", "alpha", "note"]
    assert out[1].split()[0] == "0" and out[1].split()[1] == "-"
    row = out[2].split()
    assert row[0] == "*" and row[1:3] == ["1", "0"] and "1.000-2.000" in row and "200" in row
    assert main(["revert", str(tmp_path), "0"]) == 0
    assert "current version 1 -> 0" in capsys.readouterr().out
    assert ModelHistory(tmp_path).current(1).id == 0
    assert main(["history", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].startswith("*") and not out[2].startswith("*")
    assert main(["revert", str(tmp_path), "9"]) == 2
    assert "version 9 is not in the history" in capsys.readouterr().err
    assert main(["history", str(tmp_path / "none")]) == 2


# ---------------------------------------------------------------- output folders (issue 14, item 4)
def test_a_folder_holding_a_session_is_refused_or_moved_aside(tmp_path):
    from liveteach.storage.session import (SessionExistsError, move_aside, prepare_output_folder,
                                           session_markers)
    assert prepare_output_folder(tmp_path / "new") is None and (tmp_path / "new").is_dir()
    other = tmp_path / "other"  # a folder with files that are not a session is used as it is
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert prepare_output_folder(other) is None and (other / "notes.txt").read_text() == "mine"
    old = tmp_path / "run"
    write_config(old, {"scenario": "peg-in-hole"})
    (old / "fig5.png").write_bytes(b"png")
    assert session_markers(old) == ["session.json"]
    with pytest.raises(SessionExistsError) as e:
        prepare_output_folder(old)
    msg = str(e.value)
    assert str(old) in msg and "--force" in msg and "aside" in msg and "\n" not in msg
    assert (old / "fig5.png").exists()  # refused: untouched
    moved = prepare_output_folder(old, force=True)
    assert moved.name.startswith("run.old-") and (moved / "fig5.png").read_bytes() == b"png"
    assert read_config(moved) == {"scenario": "peg-in-hole"}
    assert old.is_dir() and not list(old.iterdir())  # a new, empty folder
    # a free name: a second move in the same second gets a suffix, nothing is overwritten
    (old / "history.json").write_text("{}")
    a = move_aside(old, now=lambda: 0.0)
    old.mkdir()
    b = move_aside(old, now=lambda: 0.0)
    assert b == a.with_name(a.name + "-2") and (a / "history.json").exists() and b.is_dir()


def test_cli_faults_refuses_earlier_runs_and_moves_them_aside(tmp_path, capsys, monkeypatch):
    import liveteach.scenarios.peg_in_hole.faults as F
    out = tmp_path / "table"
    write_config(out / "runs" / "dropout_0.01", {"scenario": "peg-in-hole"})
    assert main(["faults", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(out / "runs") in err and "--force" in err
    assert (out / "runs" / "dropout_0.01" / "session.json").exists()

    def fake_run(folder, **kw):  # the folder handling only, not the experiment
        assert not Path(folder).exists()
        write_config(folder, {"scenario": "peg-in-hole"})
        return {"stopped": {"t_s": 1.0, "reason": "test"}, "holes": [], "updates": 0,
                "locality_rms_mm": None, "locality_max_mm": None,
                "locality_max_margin_rad": None, "locality_outside_interventions_mm": None,
                "dominance_max": {"first_cycle": 0, "last_cycle": 0, "per_cycle": [0]},
                "rejected_batches": [], "fault_episodes": []}
    monkeypatch.setattr(F, "run_peg_in_hole", fake_run)
    rows = F.run_fault_table(out, grid=(("dropout", ("dropout:0.01",)),), progress=False,
                             force=True)
    assert len(rows) == 1
    aside = [d for d in out.iterdir() if d.name.startswith("runs.old-")]
    assert len(aside) == 1 and (aside[0] / "dropout_0.01" / "session.json").exists()
    assert "moved the earlier runs" in capsys.readouterr().err


def test_cli_revert_to_the_current_version_says_so_and_changes_nothing(tmp_path, model, capsys):
    h = ModelHistory(tmp_path)
    h.add(model, 1)
    h.add(partial_update(model, _batch(1, 2, 0.01), alpha=10), 1)
    before = (tmp_path / "history.json").read_bytes()
    assert main(["revert", str(tmp_path), "1"]) == 0
    out = capsys.readouterr().out.strip()
    assert out == "axis y: version 1 is already current; nothing changed"
    assert (tmp_path / "history.json").read_bytes() == before  # no revert event
    assert ModelHistory(tmp_path).events == []


def test_demo_log_is_its_own_folder(tmp_path):
    from liveteach.storage.session import DEMO_SIGNALS
    with SessionLog(tmp_path, signals=DEMO_SIGNALS, name="demo") as log:
        for k in range(5):
            log.append(k * 1e-3, [k, 2 * k, 3 * k])
    assert not (tmp_path / "log").exists()
    d = read_log(tmp_path, "demo")
    np.testing.assert_array_equal(d["slave"][:, 2], 3 * np.arange(5.0))
    with pytest.raises(SessionError, match="no log folder"):
        read_log(tmp_path)


def test_the_parts_are_importable_from_storage_session():
    """The history, the log and the recorder have their own modules; every name they had in
    ``storage.session`` is still there (the same object), and importing ``storage.session`` for
    its folder functions loads neither the parts nor the writer process."""
    import importlib

    import liveteach.storage.session as S
    parts = {"history": ["ModelHistory", "VersionRecord"],
             "log": ["SessionLog", "LogData", "read_log", "FIG4_SIGNALS", "DEMO_SIGNALS"],
             "recorder": ["SessionRecorder"]}
    for module, names in parts.items():
        m = importlib.import_module(f"liveteach.storage.{module}")
        for name in names:
            assert getattr(S, name) is getattr(m, name) and name in S.__all__, name
    ns = {}
    exec("from liveteach.storage.session import *", ns)
    assert set(S.__all__) <= set(ns) and "SessionRecorder" in dir(S)
    with pytest.raises(AttributeError, match="no attribute 'Nothing'"):
        S.Nothing
    code = ("import sys; from liveteach.storage.session import SessionError, write_config; "
            "print(sorted(m for m in sys.modules if m.startswith('liveteach.storage')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(Path(S.__file__).parents[2])})
    assert out.stdout.split() == ["['liveteach.storage',", "'liveteach.storage.files',",
                                  "'liveteach.storage.session']"]


@pytest.mark.parametrize("background", [False, True])
def test_undo_reverts_to_the_parent_and_keeps_every_version(tmp_path, model, background):
    """The person's undo while a session runs: an original has nothing to undo (None); a
    version still queued for the writer is added first, then undone; the history keeps it, the
    log says what was undone, and the folder on disk reads the same after close()."""
    rec = SessionRecorder(tmp_path, background=background, flush_every=1e-9)
    rec.original(model, 1)
    assert rec.undo(1, t=0.0) is None
    v1 = partial_update(model, _batch(0.5, 1.5, 0.01), alpha=10.0)
    rec.version(v1, 1, phase_range=(0.5, 1.5), n_points=200, alpha=10.0, t=0.1)
    back = rec.undo(1, t=0.2)  # v1 may still be queued (background): added, then undone
    assert back.id == 0 and rec.history.current(1).id == 0
    assert [r.id for r in rec.history.versions()] == [0, 1]
    rec.close()
    h = ModelHistory(tmp_path, create=False)
    assert h.current(1).id == 0 and [r.id for r in h.versions()] == [0, 1]
    np.testing.assert_array_equal(h.model(1).means, v1.means)  # the undone version is kept
    undos = [e for e in read_log(tmp_path).events if e["kind"] == "undo"]
    assert [(e["t"], e["axis"], e["version"], e["undone"]) for e in undos] == [(0.2, 1, 0, 1)]


def test_a_damaged_last_chunk_is_left_out_with_a_warning(tmp_path):
    """Our writes are atomic, but a power cut or a copy cut short can damage the newest chunk:
    the log reads without it (and says so); a damaged chunk before the last is an error."""
    log = SessionLog(tmp_path, signals={"t": 1, "x": 3}, flush_every=1e9)
    for k in range(30):
        log.append(float(k), np.full(3, k))
        if k % 10 == 9:
            log.flush()
    log.close()
    chunks = sorted((tmp_path / "log").glob("chunk_*.npz"))
    assert len(chunks) == 3
    data = chunks[-1].read_bytes()
    chunks[-1].write_bytes(data[:len(data) // 2])
    with pytest.warns(UserWarning, match=r"chunk_000002\.npz cannot be read.*last chunk"):
        got = read_log(tmp_path)
    np.testing.assert_array_equal(got["t"], np.arange(20.0))
    chunks[0].write_bytes(b"not a chunk")
    with pytest.raises((OSError, ValueError)):
        read_log(tmp_path)


def test_a_running_session_folder_is_never_moved_or_changed_by_another_command(tmp_path, capsys,
                                                                              model):
    """While a process holds a session's lock (it runs there), --force does not move the folder
    away from under it, and revert and resume do not write its history; once it ends (the lock
    is released, as the OS does when a process dies) they go through."""
    from liveteach import cli
    from liveteach.storage.session import SessionBusyError, SessionLock, session_busy
    d = tmp_path / "s"
    write_config(d, {"scenario": "peg-in-hole"})
    rec = SessionRecorder(d)
    rec.original(model, 1)
    rec.close()
    with SessionLock(d):
        assert session_busy(d)
        assert str(os.getpid()) in (d / ".lock").read_text()
        for argv in (["peg-in-hole", "--out", str(d), "--force", "--no-progress"],
                     ["resume", str(d)], ["revert", str(d), "0"]):
            assert cli.main(argv) == 2
            assert "in use by a running session" in capsys.readouterr().err, argv
        with pytest.raises(SessionBusyError, match=r"process \d+"):
            SessionLock(d).__enter__()
        assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]  # nothing moved aside
    assert not session_busy(d)
    from liveteach.storage.session import prepare_output_folder
    assert prepare_output_folder(d, force=True) is not None  # now it may be moved aside
