"""Atomic file writes, and a child process that makes them for a real-time loop.

:func:`atomic_write_buffers` writes a file through a temporary name, fsync and a rename, so a
reader (or a session restarted after a crash) sees the old file or the new one, never half of
one. :class:`WriterProcess` hands such writes to a child Python process that does nothing else.

Why a process and not a thread. A second Python thread that wakes up while a 1 kHz loop runs
must take the GIL from the loop's thread; the loop's thread then waits, blocked, until the other
thread holds it, and later until it is given back. On a virtual machine each of those
hand-offs can wait for an idle virtual CPU to be woken by the host, for longer than a tick, so a
writer thread costs the loop missed deadlines that the same work in a child process does not
(the measurements: ``docs/decisions.md``, "file_writer: writes in a child process").

The child is started with the interpreter running this process, on this file as a script (it
imports only the standard library, so it starts in milliseconds and loads neither numpy nor
liveteach). It reads frames from its stdin, writes each one with :func:`atomic_write_buffers`
in order, and answers each with a line on its stdout. The parent never blocks while the loop
runs: frames go into the pipe without blocking, and whatever does not fit yet is written by
:meth:`WriterProcess.pump`. On Linux the child is killed with the thread that created it, so a
killed run leaves what a killed thread would have left (complete files only); it ignores Ctrl-C
(which reaches the whole process group), so that the parent's :meth:`WriterProcess.close` still
has it for the last files. A file can be made to depend on the one before it
(``after_previous``: an index written only if the file it lists was).

This module imports only the standard library (``tests/test_layers.py`` checks it).
"""
from __future__ import annotations

import itertools
import os
import select
import signal
import struct
import subprocess
import sys
import threading
from collections import deque
from pathlib import Path
from typing import Callable

_MAGIC = b"LTWF"
_HEAD = struct.Struct("<4sIII")  # magic, path length in bytes, number of buffers, flags
_AFTER_PREVIOUS = 1  # flag: write only if the frame before it was written
_PIPE_BYTES = 1 << 20  # asked of the kernel for the pipe to the child (Linux, F_SETPIPE_SZ)
_F_SETPIPE_SZ = 1031


def atomic_write_buffers(path, buffers) -> None:
    """Write the concatenation of ``buffers`` (bytes-like) to ``path`` atomically, in one
    ``os.writev`` where possible: a temporary name in the same folder, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
    try:
        try:
            views = [memoryview(b).cast("B") for b in buffers if len(b)]
            total = sum(v.nbytes for v in views)
            done = os.writev(fd, views) if views else 0
            if done < total:  # a short write (or too many buffers): the rest piece by piece
                for v in views:
                    if done >= v.nbytes:
                        done -= v.nbytes
                        continue
                    v = v[done:]
                    done = 0
                    while v.nbytes:
                        v = v[os.write(fd, v):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class WriterProcess:
    """Atomic file writes made, in order, by a child process (module docstring).

    Methods :meth:`put`, :meth:`pump` and :meth:`poll` never block; :meth:`close` does. Not
    thread-safe: use it from one thread (the loop's).

    Attributes
    ----------
    pending : bool
        Bytes of frames not yet in the pipe (call :meth:`pump`).
    outstanding : int
        Frames handed over and not yet answered by the child.
    """

    def __init__(self):
        # -I -S: no environment, no site-packages, not even this file's folder on the path
        self._proc = subprocess.Popen(
            [sys.executable, "-I", "-S", str(Path(__file__).resolve()), str(os.getpid())],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, close_fds=True)
        self._w = self._proc.stdin.fileno()
        self._r = self._proc.stdout.fileno()
        try:
            import fcntl
            fcntl.fcntl(self._w, _F_SETPIPE_SZ, _PIPE_BYTES)
        except (ImportError, OSError):  # not Linux, or above the system's limit: the default
            pass
        os.set_blocking(self._w, False)
        os.set_blocking(self._r, False)
        self._out: deque = deque()        # memoryviews still to write into the pipe
        self._done: deque = deque()       # per frame in order: callback(error or None)
        self._answers = b""
        self._broken: str | None = None   # why the child can no longer be reached
        self.pending = False
        self.outstanding = 0

    def put(self, path, buffers, done: Callable[[str | None], None] | None = None,
            after_previous: bool = False) -> None:
        """Queue ``buffers`` (C-contiguous bytes-like) to be written to ``path`` atomically.

        ``done(error)`` is called once the child has answered (from :meth:`poll`,
        :meth:`wait` or :meth:`close`; at once if the child is already gone): ``error`` None
        when the file is written, else a message. With ``after_previous`` the file is written
        only if the frame put before it was (an index after the file it lists).
        """
        if self._proc is None:
            raise ValueError("this WriterProcess is closed")
        p = os.fsencode(os.path.abspath(path))  # the child's folder is the one at its start
        views = [memoryview(b).cast("B") for b in buffers]
        head = _HEAD.pack(_MAGIC, len(p), len(views), _AFTER_PREVIOUS * bool(after_previous)) \
            + p + struct.pack(f"<{len(views)}Q", *(v.nbytes for v in views))
        self._done.append(done)
        self.outstanding += 1
        if self._broken is not None:
            self._answer(self._broken)
            return
        self._out.append(memoryview(head))
        self._out.extend(v for v in views if v.nbytes)
        self.pending = True
        self.pump()

    def pump(self) -> None:
        """Write into the pipe what fits now, without blocking."""
        out = self._out
        while out:
            try:
                n = os.writev(self._w, list(itertools.islice(out, 64)))
            except BlockingIOError:
                break
            except OSError as e:  # the child is gone
                self._fail(f"the writer process is gone ({e})")
                break
            while n:
                v = out[0]
                if n >= v.nbytes:
                    n -= v.nbytes
                    out.popleft()
                else:
                    out[0] = v[n:]
                    n = 0
        self.pending = bool(out)

    def poll(self) -> None:
        """Read the child's answers so far and call their callbacks, without blocking."""
        if self.outstanding == 0:
            return
        try:
            data = os.read(self._r, 65536)
        except BlockingIOError:
            return
        except OSError as e:
            self._fail(f"the writer process is gone ({e})")
            return
        if not data:
            self._fail(self._exited())
            return
        self._take_answers(data)

    def wait(self) -> None:
        """Block until every frame handed over is written and answered (the child stays).

        Writes the rest of the frames and reads the answers in one loop, so that neither side
        can block the other with a full pipe."""
        if self._proc is None:
            return
        while self.outstanding:
            want_write = [self._w] if self._out else []
            try:
                readable, writable, _ = select.select([self._r], want_write, [])
            except (OSError, ValueError) as e:
                self._fail(f"the writer process is gone ({e})")
                break
            if writable:
                self.pump()
            if readable:
                try:
                    data = os.read(self._r, 65536)
                except BlockingIOError:
                    continue
                except OSError:
                    data = b""
                if not data:
                    self._fail(self._exited())
                    break
                self._take_answers(data)

    def close(self) -> None:
        """Write everything queued, wait for the child's answers and for the child to exit."""
        if self._proc is None:
            return
        self.wait()
        for f in (self._proc.stdin, self._proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        self._proc.wait()
        self._proc = None

    def _take_answers(self, data: bytes) -> None:
        lines = (self._answers + data).split(b"\n")
        self._answers = lines.pop()
        for line in lines:
            self._answer(None if line == b"ok" else line.decode("utf-8", "replace"))

    def _answer(self, error: str | None) -> None:
        done = self._done.popleft()
        self.outstanding -= 1
        if done is not None:
            done(error)

    def _exited(self) -> str:
        code = self._proc.poll() if self._proc is not None else None
        return "the writer process exited" + ("" if code is None else f" (code {code})")

    def _fail(self, why: str) -> None:
        """The child cannot be reached: every frame not answered fails with ``why`` (answers
        it wrote before it went are taken first)."""
        if self._broken is None and self.outstanding:
            while True:
                try:
                    data = os.read(self._r, 65536)
                except OSError:
                    break
                if not data:
                    break
                self._take_answers(data)
        self._broken = why
        self._out.clear()
        self.pending = False
        while self.outstanding:
            self._answer(why)


def _die_with_parent(parent: int) -> None:
    """Linux: be killed with the thread that started this process (prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError, ImportError):  # elsewhere: stdin's end of file is the signal
        return
    if os.getppid() != parent:  # the parent died before prctl
        os._exit(0)


def _read_exactly(f, n: int) -> bytes | None:
    data = f.read(n)
    return data if len(data) == n else None


def _child(parent: int) -> int:
    """The child's loop: one frame, one atomic write, one answer, until stdin ends."""
    _die_with_parent(parent)
    # a Ctrl-C in the terminal reaches the whole process group: the parent decides when to
    # stop (its close() hands over the last files), not the child
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    previous_ok = True
    while True:
        head = _read_exactly(inp, _HEAD.size)
        if head is None:
            return 0
        magic, n_path, n_buf, flags = _HEAD.unpack(head)
        if magic != _MAGIC:
            out.write(b"bad frame from the parent process\n")
            out.flush()
            return 2
        path = _read_exactly(inp, n_path)
        sizes = _read_exactly(inp, 8 * n_buf)
        if path is None or sizes is None:
            return 0
        buffers = []
        for size in struct.unpack(f"<{n_buf}Q", sizes):
            b = _read_exactly(inp, size)
            if b is None:  # the parent died in the middle of a frame: nothing half-written
                return 0
            buffers.append(b)
        name = os.fsdecode(path)
        if flags & _AFTER_PREVIOUS and not previous_ok:
            answer = f"{name}: not written, as the write before it failed"
        else:
            try:
                atomic_write_buffers(name, buffers)
                answer = "ok"
            except Exception as e:  # noqa: BLE001 - reported to the parent, which raises it
                answer = f"{name}: {type(e).__name__}: {e}"
        previous_ok = answer == "ok"
        out.write(answer.replace("\n", " ").encode("utf-8", "backslashreplace") + b"\n")
        out.flush()


if __name__ == "__main__":
    sys.exit(_child(int(sys.argv[1])))
