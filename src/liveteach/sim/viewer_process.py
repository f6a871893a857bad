"""The viewer in its own process: :class:`ProcessViewer`, a drop-in for :class:`~.viewer.Viewer`.

Why a process. An in-process viewer runs Python threads (Studio's UI frames, its asyncio server,
the mirror's refresh) that take the GIL from the 1 kHz control loop's thread; with a page open
they made the loop miss its deadlines (``docs/teaching.md``). Here :func:`~.viewer.open_viewer`
runs unchanged in a child process (``multiprocessing``'s "spawn" context), on a model passed as
MJB bytes (no pickle of the user's model), and the loop talks to it through shared memory:

- :meth:`ProcessViewer.publish` writes ``mj_getState(STATE_SIG)`` into a shared buffer under a
  sequence counter (a seqlock: odd while the loop writes; the child retries a copy that saw the
  counter odd or changed). No lock, no system call in the loop's path; one writer (the loop).
- a thread of the child copies each new state into its viewer (``viewer.publish``) and, when the
  viewer has refreshed the person's pull, writes every body's ``xfrc_applied`` row (shape
  ``(nbody, 6)``, N and N m), the pulled body's id and the time it was received back into shared
  memory under a second counter; :meth:`ProcessViewer.wrench` and
  :meth:`ProcessViewer.perturbation` read them without blocking. The child also stamps a
  heartbeat: a child that stopped stamping (killed, frozen) for
  :attr:`ProcessViewer.stale_after_s` pulls nothing.
- every other method (``select``, ``look_at``, and any public method or attribute of the
  viewer, including those added to :class:`~.viewer.Viewer` later) is forwarded over a
  ``multiprocessing`` pipe as ``(name, args, kwargs)`` of plain data (numpy arrays, str, numbers,
  lists, tuples, dicts, sets, the dataclasses of :mod:`.viewer`), encoded with :mod:`marshal`
  (no pickle), one call at a time (a lock: several threads may call); the result comes back the
  same way, and an error in the child comes back as the same exception class with its message.

The child dies with its parent: its main thread ends at the pipe's end of file, and a watcher
thread ends it when ``os.getppid()`` changes (the parent was killed, even with SIGKILL, while
another process still holds the pipe). :meth:`ProcessViewer.close` asks it to close its viewer,
joins it (10 s), then terminates it. Ctrl-C (which reaches the whole process group) is ignored
in the child: the parent decides when it stops.

As with every "spawn" child, a script that opens a process viewer must guard its top level with
``if __name__ == "__main__":`` (the child imports the parent's main module).

The seqlock relies on the loop's stores reaching memory in program order (x86-64's ordering),
which numpy's stores into the shared buffer do there.
"""
import dataclasses
import marshal
import multiprocessing
import os
import signal
import threading
import time
from collections import deque as _deque

import mujoco
import numpy as np

from . import viewer as _viewer
from .viewer import STATE_SIG, Perturbation, Viewer, ViewerError, ViewerOptionError

# the shared block: [control words | state (float64) | xfrc (float64, nbody x 6)]; the two
# counters on their own cache lines (the loop writes one, the child the other)
#: the viewer process's niceness (lower priority than the control loop's process)
NICE = 10

_SEQ_IN = 0            # int64 index: the state's sequence counter (the loop writes)
_SEQ_OUT = 8           # the pull's counter (the child writes), then:
_RECEIVED = 9          # float64: time.monotonic() the viewer received the pull (s)
_BODY = 10             # int64: the pulled body's id, -1 for none
_HEARTBEAT = 11        # float64: time.monotonic() of the child's last poll (s)
_RUNNING = 12          # int64: 1 while the child's viewer runs
_CTL_WORDS = 16
_CTL_BYTES = 8 * _CTL_WORDS

#: the mirror's state as :attr:`ProcessViewer.mirror` fetches it (everything a step integrates)
MIRROR_SIG = int(mujoco.mjtState.mjSTATE_INTEGRATION)

_ND, _DC = "\0ndarray", "\0dataclass"
_SCALARS = (type(None), bool, int, float, complex, str, bytes)
_SCALAR_SET = frozenset(_SCALARS)


def encode(obj):
    """``obj`` as bytes of plain data (see the module docstring); ``TypeError`` names what is
    not plain."""
    return marshal.dumps(_plain(obj))


def decode(raw: bytes):
    """The inverse of :func:`encode`."""
    return _unplain(marshal.loads(raw))


def _plain(x):
    if type(x) in _SCALARS:  # exactly: marshal takes no subclasses (np.float64, enums)
        return x
    if isinstance(x, np.ndarray):
        if x.dtype.hasobject:
            raise TypeError("a numpy array of Python objects is not plain data")
        return {_ND: (x.dtype.str, x.shape, np.ascontiguousarray(x).tobytes())}
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple):
        return tuple(_plain(v) for v in x)
    if isinstance(x, (list, _deque)):
        if set(map(type, x)) <= _SCALAR_SET:  # e.g. input_times: no walk in Python
            return list(x)
        return [_plain(v) for v in x]
    if isinstance(x, (set, frozenset)):
        return type(x)(_plain(v) for v in x)
    if isinstance(x, dict):
        return {_plain(k): _plain(v) for k, v in x.items()}
    if dataclasses.is_dataclass(x) and not isinstance(x, type) \
            and getattr(_viewer, type(x).__name__, None) is type(x):
        return {_DC: (type(x).__name__, {f.name: _plain(getattr(x, f.name))
                                         for f in dataclasses.fields(x)})}
    raise TypeError(f"a {type(x).__module__}.{type(x).__qualname__} is not plain data "
                    "(numpy arrays, str, numbers, lists, tuples, dicts)")


def _unplain(x):
    if type(x) in _SCALARS:
        return x
    if isinstance(x, tuple):
        return tuple(_unplain(v) for v in x)
    if isinstance(x, list):
        if set(map(type, x)) <= _SCALAR_SET:
            return x
        return [_unplain(v) for v in x]
    if isinstance(x, (set, frozenset)):
        return x
    if isinstance(x, dict):
        if len(x) == 1 and _ND in x:
            dtype, shape, raw = x[_ND]
            return np.frombuffer(raw, dtype=np.dtype(dtype)).reshape(shape).copy()
        if len(x) == 1 and _DC in x:
            name, fields = x[_DC]
            cls = getattr(_viewer, name, None)
            if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
                raise TypeError(f"no dataclass {name!r} in liveteach.sim.viewer")
            return cls(**{k: _unplain(v) for k, v in fields.items()})
        return {_unplain(k): _unplain(v) for k, v in x.items()}
    raise TypeError(f"a {type(x).__name__} is not plain data")


def _error_reply(e: BaseException) -> tuple:
    return ("err", type(e).__name__, str(e))


def _raise_from_child(cls_name: str, message: str):
    """The child's exception as the same class in the parent (the viewer's errors, the builtin
    exceptions); any other class becomes a ViewerError that names it."""
    cls = getattr(_viewer, cls_name, None)
    if not (isinstance(cls, type) and issubclass(cls, Exception)):
        import builtins
        cls = getattr(builtins, cls_name, None)
    if isinstance(cls, type) and issubclass(cls, Exception):
        try:
            err = cls(message)
        except Exception:  # noqa: BLE001 - a class that wants other arguments
            err = None
        if err is not None:
            raise err
    raise ViewerError(f"viewer process: {cls_name}: {message}")


def _model_bytes(model: mujoco.MjModel) -> bytes:
    buf = np.empty(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf.tobytes()


def _views(shm, nstate: int, nbody: int):
    """(control words as int64, the same as float64, state, xfrc) views of the shared block.
    The control words are memoryviews: one item costs less than a numpy scalar."""
    ctl_i = shm.buf[:_CTL_BYTES].cast("q")
    ctl_f = shm.buf[:_CTL_BYTES].cast("d")
    state = np.ndarray((nstate,), np.float64, shm.buf, _CTL_BYTES)
    xfrc = np.ndarray((nbody, 6), np.float64, shm.buf, _CTL_BYTES + 8 * nstate)
    return ctl_i, ctl_f, state, xfrc


def _block_bytes(nstate: int, nbody: int) -> int:
    return _CTL_BYTES + 8 * (nstate + 6 * nbody)


class ProcessViewer(Viewer):
    """``open_viewer(kind, model, **options)`` in a child process (see the module docstring).

    Parameters
    ----------
    kind : str
        'web' or 'desktop', as :func:`~.viewer.open_viewer`.
    model : mujoco.MjModel
        The world's model; the child gets a copy (MJB bytes).
    quiet : bool
        Do not print the URL (the child never prints it; the parent does, unless quiet).
    start_timeout : float
        How long the child may take to start its viewer (s); then ``ViewerError``.
    poll_hz : float
        How often the child's thread takes a new state and hands on a new pull (Hz); a pull
        reaches :meth:`wrench` within one period of the viewer receiving it.
    **options
        The other keywords of :func:`~.viewer.open_viewer` (``host``, ``port``, ``token``,
        ``rate_hz``, ``select``, ...), plain data.

    Attributes ``url``, ``kind`` and those of the child's viewer among ``host``, ``port``,
    ``token``, ``title``, ``rate_hz`` are copied at start; any other public attribute or method
    of the child's viewer is read, set or called through the pipe. :attr:`mirror` is a copy of
    the child's mirror, fetched on each access.
    """

    #: set on the instance from the child's viewer (forwarded otherwise)
    _COPIED = ("kind", "url", "host", "port", "token", "title", "rate_hz")
    #: a pull from a child that stopped stamping its heartbeat this long (s) counts as let go
    stale_after_s = 1.0

    def __init__(self, kind: str, model: mujoco.MjModel, *, quiet: bool = False,
                 start_timeout: float = 60.0, poll_hz: float = 500.0, **options):
        # not Viewer.__init__: the mirror and the refresh thread live in the child
        from multiprocessing import shared_memory
        if not 1.0 <= float(poll_hz) <= 5000.0:
            raise ViewerOptionError(f"process viewer poll_hz {poll_hz!r}: give 1 to 5000 (Hz)")
        try:
            encode(options)
        except TypeError as e:
            raise ViewerOptionError(f"process viewer options: {e}") from None
        self.model = model
        self._closed = False
        self._call_lock = threading.Lock()
        self._ids: dict[str, int] = {}
        self._nstate = mujoco.mj_stateSize(model, STATE_SIG)
        self._shm = shared_memory.SharedMemory(create=True,
                                               size=_block_bytes(self._nstate, model.nbody))
        self._ctl, self._ctlf, self._state, self._xfrc = _views(self._shm, self._nstate,
                                                                model.nbody)
        for k in range(_CTL_WORDS):
            self._ctl[k] = 0
        self._ctl[_BODY] = -1
        self._ctlf[_HEARTBEAT] = -np.inf
        self._xfrc[:] = 0.0
        self._seq = 0
        ctx = multiprocessing.get_context("spawn")
        self._conn, child_conn = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(
            target=_child_main, name=f"liveteach-{kind}-viewer", daemon=True,
            args=(child_conn, kind, _model_bytes(model), encode(options), self._shm.name,
                  float(poll_hz), os.getpid()))
        try:
            self._proc.start()
        except BaseException:
            self._release()
            raise
        child_conn.close()  # the child's end lives in the child only: its EOF is our death
        try:
            if not self._conn.poll(start_timeout):
                raise ViewerError(f"{kind} viewer process did not start within "
                                  f"{start_timeout:g} s")
            reply = self._recv()
        except BaseException:
            self._stop_child(ask=False)
            raise
        if reply[0] == "err":
            self._stop_child(ask=False)
            _raise_from_child(reply[1], reply[2])
        info = reply[1]
        self.pid = self._proc.pid  #: the child's process id
        for name in self._COPIED:
            if name in info["attrs"]:
                setattr(self, name, info["attrs"][name])
        self._methods = frozenset(info["methods"])  # from here on, unknown names are forwarded
        if not quiet and self.url:
            print(f"liveteach viewer: open {self.url}", flush=True)

    # ------------------------------------------------------------------ the loop's side
    def publish(self, data: mujoco.MjData) -> None:
        """Copy the world's state into the shared buffer (one ``mj_getState``; one thread)."""
        s = self._seq + 1
        ctl = self._ctl
        ctl[_SEQ_IN] = s          # odd: a copy in progress
        mujoco.mj_getState(self.model, data, self._state, STATE_SIG)
        ctl[_SEQ_IN] = s + 1
        self._seq = s + 1

    def _body(self, body) -> int:
        if isinstance(body, str):
            i = self._ids.get(body)
            if i is None:
                i = self._ids[body] = self.body_id(body)
            return i
        return int(body)

    def _fresh(self) -> bool:
        return time.monotonic() - self._ctlf[_HEARTBEAT] <= self.stale_after_s

    def wrench(self, body: str | int) -> np.ndarray:
        i = self._body(body)
        ctl, row = self._ctl, self._xfrc[i]
        for _ in range(1000):
            s = ctl[_SEQ_OUT]
            if s & 1:
                continue
            w = row.copy()
            if ctl[_SEQ_OUT] == s:
                break
        else:  # the child died mid-write: no pull
            return np.zeros(6)
        return w if self._fresh() else np.zeros(6)

    def perturbation(self) -> Perturbation:
        ctl = self._ctl
        for _ in range(1000):
            s = ctl[_SEQ_OUT]
            if s & 1:
                continue
            i, received = ctl[_BODY], self._ctlf[_RECEIVED]
            w = self._xfrc[i].copy() if i >= 0 else None
            if ctl[_SEQ_OUT] == s:
                break
        else:
            i, received = -1, 0.0
        if i < 0 or not self._fresh():
            return Perturbation("", np.zeros(6), received)
        return Perturbation(mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, i) or str(i),
                            w, received)

    # ------------------------------------------------------------------ forwarded
    def call(self, name: str, *args, **kwargs):
        """Call the child viewer's method ``name`` with plain data; its result (plain data)."""
        return self._request(("call", name, args, kwargs))

    def select(self, body: str) -> None:
        self.call("select", body)

    def look_at(self, body: str, distance: float = 0.3) -> None:
        self.call("look_at", body, distance)

    @property
    def mirror(self) -> mujoco.MjData:
        """A copy of the child's mirror (its integration state, then ``mj_forward``)."""
        d = mujoco.MjData(self.model)
        mujoco.mj_setState(self.model, d, self._request(("mirror",)), MIRROR_SIG)
        mujoco.mj_forward(self.model, d)
        return d

    def __getattr__(self, name):
        # only for what the instance and the class do not have: the child viewer's attributes
        if name.startswith("_") or self.__dict__.get("_closed", True):
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        if name in self.__dict__.get("_methods", ()):
            return _Forwarded(self, name)
        kind, value = self._request(("get", name))
        return _Forwarded(self, name) if kind == "method" else value

    def __setattr__(self, name, value):
        if name.startswith("_") or name in self.__dict__ or hasattr(type(self), name) \
                or "_methods" not in self.__dict__:
            object.__setattr__(self, name, value)
        else:  # an attribute of the child's viewer (e.g. stale_s)
            self._request(("set", name, value))

    def _request(self, message):
        try:
            raw = encode(message)
        except TypeError as e:
            raise TypeError(f"viewer {message[1]!r}: {e}") from None
        with self._call_lock:
            if self._closed:
                raise ViewerError("the process viewer is closed")
            try:
                self._conn.send_bytes(raw)
                if not self._conn.poll(30.0):
                    raise ViewerError(f"the viewer process did not answer {message[:2]!r} "
                                      "within 30 s")
                reply = self._recv()
            except (EOFError, OSError) as e:
                raise ViewerError(f"the viewer process has gone ({self._exit_text()}): "
                                  f"{type(e).__name__}") from None
        if reply[0] == "err":
            _raise_from_child(reply[1], reply[2])
        return reply[1]

    def _recv(self):
        try:
            return decode(self._conn.recv_bytes())
        except EOFError:
            self._proc.join(timeout=5.0)
            raise ViewerError(f"the viewer process exited ({self._exit_text()})") from None

    def _exit_text(self) -> str:
        code = self._proc.exitcode
        return "still running" if code is None else f"exit code {code}"

    # ------------------------------------------------------------------ life
    def is_running(self) -> bool:
        return (not self._closed and bool(self._ctl[_RUNNING]) and self._fresh()
                and self._proc.is_alive())

    def close(self) -> None:
        """Ask the child to close its viewer, join it (10 s), else terminate it; idempotent."""
        with self._call_lock:
            if self._closed:
                return
            self._stop_child(ask=True)

    def _stop_child(self, ask: bool) -> None:
        self._closed = True
        if ask and self._proc.is_alive():
            try:
                self._conn.send_bytes(encode(("close",)))
                if self._conn.poll(10.0):
                    self._conn.recv_bytes()
            except (EOFError, OSError):
                pass
        self._conn.close()  # the child's end of file, if it did not hear the close
        self._proc.join(timeout=10.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout=5.0)
        self._release()

    def _release(self) -> None:
        # local arrays in place of the shared views (a closed viewer pulls nothing), then free
        # the block; a view another thread still holds (a wrench in flight) keeps the mapping
        # until it drops it, so the block is only unlinked then
        local = bytearray(_CTL_BYTES)
        ctl, ctlf = memoryview(local).cast("q"), memoryview(local).cast("d")
        ctl[_BODY] = -1
        ctlf[_HEARTBEAT] = -np.inf
        self._ctl, self._ctlf = ctl, ctlf
        self._state = np.zeros(self._nstate)
        self._xfrc = np.zeros((self.model.nbody, 6))
        try:
            self._shm.close()
        except BufferError:
            pass
        self._shm.unlink()


class _Forwarded:
    """A method of the child's viewer, called through the pipe."""

    def __init__(self, owner: ProcessViewer, name: str):
        self._owner, self.__name__ = owner, name

    def __call__(self, *args, **kwargs):
        return self._owner.call(self.__name__, *args, **kwargs)

    def __repr__(self):
        return f"<forwarded viewer method {self.__name__}>"


def _forward_viewer_api() -> None:
    """Every public method and property of :class:`Viewer` that :class:`ProcessViewer` does not
    define itself (those added to Viewer later too) is forwarded to the child."""
    import inspect
    for name in dir(Viewer):
        if name.startswith("_") or name in ProcessViewer.__dict__:
            continue
        attr = inspect.getattr_static(Viewer, name)
        if isinstance(attr, property):
            setattr(ProcessViewer, name,
                    property(lambda self, _n=name: self._request(("get", _n))[1]))
        elif inspect.isfunction(attr) and name != "body_id":  # body_id: the parent has the model
            def method(self, *args, _n=name, **kwargs):
                return self.call(_n, *args, **kwargs)
            method.__name__ = name
            method.__doc__ = attr.__doc__
            setattr(ProcessViewer, name, method)


_forward_viewer_api()


# ====================================================================== the child
def _child_main(conn, kind: str, mjb: bytes, options: bytes, shm_name: str, poll_hz: float,
                parent: int) -> None:
    """The child process: open the viewer, then serve the parent's calls until it closes us or
    goes away."""
    from multiprocessing import shared_memory
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when we stop
    try:  # the control loop comes first: the view can wait a frame, a tick cannot
        os.nice(NICE)
    except OSError:
        pass
    # (a spawned child shares its parent's resource tracker: the parent's unlink unregisters
    # the block for both; a killed parent's block is unlinked by the tracker)
    shm = shared_memory.SharedMemory(name=shm_name)
    viewer = views = None
    stop = threading.Event()
    try:
        try:
            model = mujoco.MjModel.from_binary_path("model.mjb", {"model.mjb": mjb})
            viewer = _viewer.open_viewer(kind, model, quiet=True, **decode(options))
        except Exception as e:  # noqa: BLE001 - reported to the parent
            conn.send_bytes(encode(_error_reply(e)))
            return
        nstate = mujoco.mj_stateSize(model, STATE_SIG)
        views = _views(shm, nstate, model.nbody)
        copier = threading.Thread(target=_copy_loop, daemon=True, name="liveteach-viewer-copy",
                                  args=(viewer, model, views, 1.0 / poll_hz, stop))
        copier.start()
        threading.Thread(target=_watch_parent, args=(parent, conn, stop), daemon=True,
                         name="liveteach-viewer-watch").start()
        attrs = {n: getattr(viewer, n) for n in ProcessViewer._COPIED if hasattr(viewer, n)}
        methods = [n for n in dir(viewer) if not n.startswith("_")
                   and not isinstance(getattr(type(viewer), n, None), property)
                   and callable(getattr(viewer, n, None))]
        conn.send_bytes(encode(("ready", {"attrs": attrs, "methods": methods})))
        _serve(conn, viewer, model, stop)
    finally:
        stop.set()
        if viewer is not None:
            viewer.close()
        del views  # the shared views, before the block closes
        try:
            shm.close()
        except BufferError:  # the copier thread still holds them: the exit unmaps the block
            pass


def _serve(conn, viewer, model, stop) -> None:
    while not stop.is_set():
        try:
            if not conn.poll(0.2):
                continue
            message = decode(conn.recv_bytes())
        except (EOFError, OSError):  # the parent has gone
            return
        op = message[0]
        try:
            if op == "close":
                conn.send_bytes(encode(("ok", None)))
                return
            if op == "call":
                _, name, args, kwargs = message
                reply = ("ok", getattr(viewer, name)(*args, **kwargs))
            elif op == "get":
                value = getattr(viewer, message[1])
                reply = ("ok", ("method", None) if callable(value) else ("value", value))
            elif op == "set":
                setattr(viewer, message[1], message[2])
                reply = ("ok", None)
            elif op == "mirror":
                state = np.empty(mujoco.mj_stateSize(model, MIRROR_SIG))
                mujoco.mj_getState(model, viewer.mirror, state, MIRROR_SIG)
                reply = ("ok", state)
            else:
                reply = ("err", "ViewerError", f"unknown request {op!r}")
            raw = encode(reply)
        except Exception as e:  # noqa: BLE001 - the caller's error, sent back
            raw = encode(_error_reply(e))
        try:
            conn.send_bytes(raw)
        except (EOFError, OSError):
            return


def _watch_parent(parent: int, conn, stop) -> None:
    """End the child when the parent has died (reparented), even if the pipe stays open."""
    while not stop.wait(0.2):
        if os.getppid() != parent:
            stop.set()
            return


def _body_index(model, name: str) -> int:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    return i if i >= 0 else int(name)  # Perturbation names a nameless body by its id


def _copy_loop(viewer, model, views, period: float, stop) -> None:
    """The child's fast path: a new state in (seqlock read), a new pull out (seqlock write)."""
    ctl, ctlf, state, xfrc = views
    scratch = mujoco.MjData(model)
    buf = np.empty_like(state)
    rows = np.zeros_like(xfrc)
    last_seq, last_received = -1, None
    ctl[_RUNNING] = 1
    try:
        while not stop.is_set():
            s = ctl[_SEQ_IN]
            if s != last_seq and not s & 1:
                np.copyto(buf, state)
                if ctl[_SEQ_IN] == s:  # not torn: the loop did not write meanwhile
                    mujoco.mj_setState(model, scratch, buf, STATE_SIG)
                    viewer.publish(scratch)
                    last_seq = s
            running = viewer.is_running()
            p = viewer.perturbation()
            if p.received != last_received or not running:
                for i in range(model.nbody):
                    rows[i] = viewer.wrench(i) if running else 0.0
                body = _body_index(model, p.body) if p.body and running else -1
                out = ctl[_SEQ_OUT] + 1
                ctl[_SEQ_OUT] = out           # odd: a write in progress
                xfrc[:] = rows
                ctl[_BODY] = body
                ctlf[_RECEIVED] = float(p.received)
                ctl[_SEQ_OUT] = out + 1
                last_received = p.received
            ctlf[_HEARTBEAT] = time.monotonic()
            if not running:
                ctl[_RUNNING] = 0
            stop.wait(period)
    finally:
        ctl[_RUNNING] = 0
        out = ctl[_SEQ_OUT] + 1
        ctl[_SEQ_OUT] = out
        xfrc[:] = 0.0                    # a viewer that is gone pulls nothing
        ctl[_BODY] = -1
        ctl[_SEQ_OUT] = out + 1
