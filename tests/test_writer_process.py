"""The writer process behind real-time session recording: atomic writes in order, answered; a
put never blocks; failures are reported, not hung on; the child does not outlive its parent."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from liveteach.storage.writer_process import WriterProcess, atomic_write_buffers

LINUX = sys.platform.startswith("linux")


def _collect():
    answers = []
    return answers, lambda tag: (lambda err: answers.append((tag, err)))


def test_frames_are_written_in_order_and_answered(tmp_path):
    answers, done = _collect()
    w = WriterProcess()
    big = np.random.default_rng(0).standard_normal(400_000)  # 3.2 MB, over the pipe's size
    w.put(tmp_path / "a" / "one.bin", [b"head", big, memoryview(b"tail")], done("one"))
    w.put(tmp_path / "two.bin", [b""], done("two"))  # an empty file
    w.put(tmp_path / "one.bin", [b"second"], done("three"))
    w.wait()
    assert answers == [("one", None), ("two", None), ("three", None)]
    assert w.outstanding == 0 and not w.pending
    data = (tmp_path / "a" / "one.bin").read_bytes()
    assert data[:4] == b"head" and data[-4:] == b"tail"
    np.testing.assert_array_equal(np.frombuffer(data[4:-4]), big)
    assert (tmp_path / "two.bin").read_bytes() == b""
    w.put(tmp_path / "two.bin", [b"after a wait"], done("four"))
    w.close()
    assert answers[-1] == ("four", None)
    assert (tmp_path / "two.bin").read_bytes() == b"after a wait"
    assert not [p for p in tmp_path.rglob(".*.tmp")]  # no temporary file left
    with pytest.raises(ValueError, match="closed"):
        w.put(tmp_path / "x", [b"x"])
    w.close()  # twice is harmless


def test_a_relative_path_is_the_callers(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    w = WriterProcess()
    (tmp_path / "elsewhere").mkdir()
    w.put("rel.bin", [b"here"])
    monkeypatch.chdir(tmp_path / "elsewhere")
    w.put("rel.bin", [b"there"])
    w.close()
    assert (tmp_path / "rel.bin").read_bytes() == b"here"
    assert (tmp_path / "elsewhere" / "rel.bin").read_bytes() == b"there"


@pytest.mark.skipif(not LINUX, reason="SIGSTOP of the child")
def test_put_does_not_block_when_the_child_is_stalled(tmp_path):
    answers, done = _collect()
    w = WriterProcess()
    w.put(tmp_path / "warm.bin", [b"x"], done("warm"))
    w.wait()  # the child is up
    os.kill(w._proc.pid, signal.SIGSTOP)
    try:
        t0 = time.perf_counter()
        w.put(tmp_path / "big.bin", [bytes(4 << 20)], done("big"))  # 4 MB > the pipe
        w.pump()
        assert time.perf_counter() - t0 < 1.0 and w.pending and answers == [("warm", None)]
    finally:
        os.kill(w._proc.pid, signal.SIGCONT)
    w.close()
    assert answers[-1] == ("big", None) and (tmp_path / "big.bin").stat().st_size == 4 << 20


def test_a_failed_write_is_reported_and_the_next_ones_still_happen(tmp_path):
    answers, done = _collect()
    (tmp_path / "file").write_text("a file, not a folder")
    w = WriterProcess()
    w.put(tmp_path / "file" / "x.bin", [b"x"], done("bad"))
    w.put(tmp_path / "ok.bin", [b"ok"], done("ok"))
    w.close()
    (tag, err), ok = answers
    assert tag == "bad" and "x.bin" in err and "Error" in err
    assert ok == ("ok", None) and (tmp_path / "ok.bin").read_bytes() == b"ok"


def test_a_dead_child_fails_the_frames_instead_of_hanging(tmp_path):
    answers, done = _collect()
    w = WriterProcess()
    w._proc.kill()
    w._proc.wait()
    w.put(tmp_path / "a.bin", [b"a" * 100_000], done("a"))
    w.put(tmp_path / "b.bin", [b"b"], done("b"))
    w.close()
    assert [t for t, _ in answers] == ["a", "b"]
    assert all(e is not None and "writer process" in e for _, e in answers)


def test_a_child_that_dies_with_frames_in_flight_fails_each_once(tmp_path):
    answers, done = _collect()
    w = WriterProcess()
    w.put(tmp_path / "first.bin", [b"1"], done(0))
    w.wait()
    os.kill(w._proc.pid, signal.SIGSTOP)  # frames stay in the pipe, unanswered
    for i in range(1, 6):
        w.put(tmp_path / f"f{i}.bin", [bytes(300_000)], done(i))
    os.kill(w._proc.pid, signal.SIGKILL)
    w.wait()
    assert [t for t, _ in answers] == list(range(6)) and w.outstanding == 0
    assert answers[0] == (0, None)
    assert all(e is not None and "the writer process" in e for _, e in answers[1:])
    w.close()


@pytest.mark.skipif(not LINUX, reason="signals")
def test_the_child_ignores_ctrl_c(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group; the parent's close() still has its
    writer for the last files."""
    answers, done = _collect()
    w = WriterProcess()
    w.put(tmp_path / "a.bin", [b"a"], done("a"))
    w.wait()
    os.kill(w._proc.pid, signal.SIGINT)
    time.sleep(0.2)
    w.put(tmp_path / "b.bin", [b"b"], done("b"))
    w.close()
    assert answers == [("a", None), ("b", None)] and (tmp_path / "b.bin").read_bytes() == b"b"


def test_after_previous_skips_a_file_whose_predecessor_failed(tmp_path):
    answers, done = _collect()
    (tmp_path / "file").write_text("not a folder")
    w = WriterProcess()
    w.put(tmp_path / "file" / "model.npz", [b"m"], done("model"))
    w.put(tmp_path / "index.json", [b"lists model"], done("index"), after_previous=True)
    w.put(tmp_path / "ok.npz", [b"m"], done("model2"))
    w.put(tmp_path / "index.json", [b"lists model2"], done("index2"), after_previous=True)
    w.close()
    assert [t for t, e in answers if e is not None] == ["model", "index"]
    assert "not written" in answers[1][1]
    assert (tmp_path / "index.json").read_bytes() == b"lists model2"


@pytest.mark.skipif(not LINUX, reason="prctl(PR_SET_PDEATHSIG) is Linux's")
def test_the_child_dies_with_its_parent(tmp_path):
    """Killed with its parent even while another process keeps the pipe to it open (so it is
    the death signal, not the pipe's end of file, that stops it)."""
    code = textwrap.dedent(f"""
        import os, signal, subprocess, sys
        from liveteach.storage.writer_process import WriterProcess
        w = WriterProcess()
        w.put({str(tmp_path / 'f.bin')!r}, [b"written"])
        w.wait()
        holder = subprocess.Popen(["sleep", "30"], pass_fds=(w._w,), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        print(w._proc.pid, holder.pid, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == -signal.SIGKILL, out.stderr
    child, holder = map(int, out.stdout.split())
    try:
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and _alive(child):
            time.sleep(0.01)
        assert not _alive(child) and _alive(holder)
    finally:
        os.kill(holder, signal.SIGKILL)
    assert (tmp_path / "f.bin").read_bytes() == b"written"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_atomic_write_replaces_whole_files(tmp_path):
    p = tmp_path / "sub" / "f.bin"
    atomic_write_buffers(p, [b"abc", np.arange(3, dtype=np.uint8), b""])
    assert p.read_bytes() == b"abc\x00\x01\x02"
    atomic_write_buffers(p, [b"z"])
    assert p.read_bytes() == b"z" and sorted(os.listdir(p.parent)) == ["f.bin"]
