"""A person's view of a running MuJoCo world, and their hand on it: the web or the desktop viewer.

The control loop owns the world (its ``MjModel`` / ``MjData``, stepped at 1 kHz). A viewer keeps a
*mirror* ``MjData`` of the same model on its own thread; the loop only copies its state in
(:meth:`Viewer.publish`, one ``mj_getState`` into a buffer) and reads the person's perturbation out
(:meth:`Viewer.wrench`, a 6-vector copy). Everything slow (serving the page, rendering, the
viewer's messages) happens on the viewer's threads at ``rate_hz`` (30-60 Hz), so the loop never
waits for it.

The person's hand is MuJoCo's own mouse perturbation: Ctrl + drag on a selected body (double-click
selects; :meth:`Viewer.select` preselects, e.g. the master handle) pulls it with a spring
(``mjv_applyPerturbForce``) and the viewer reports that pull as the selected body's
``xfrc_applied`` row, ``(fx, fy, fz, tx, ty, tz)`` in N and N m, world frame, at the body's centre
of mass. The viewer does not apply it to the loop's world: the loop decides what it is (the hand
force on the master handle, an external wrench on an arm link).

Two backends behind the same interface:

- :class:`WebViewer` (MuJoCo Studio's web viewer, ``mujoco.studio``): serves the page over
  HTTP/WebSocket on ``127.0.0.1`` by default. Studio has no authentication; this module adds it:
  any other address requires a ``token``, passed in the page's URL (``?token=...``), turned into an
  HttpOnly cookie on the first page load and checked on every HTTP request and WebSocket upgrade.
  One browser at a time: while a page is connected, the WebSockets of any other page are refused
  (Studio itself would let a second page watch and even force control away from the first).
- :class:`DesktopViewer` (``mujoco.viewer.launch_passive``, a GLFW window; needs a display, e.g.
  Xvfb).

``open_viewer(kind, model, ...)`` makes either. See ``docs/teaching.md`` for the design.
"""

import collections
import hmac
import secrets
import threading
import time
import urllib.parse
from dataclasses import dataclass

import mujoco
import numpy as np

#: what the loop copies into the mirror each publish: time, joints, velocities, actuator
#: activations, mocap poses (caps), controls. Not ``xfrc_applied``: the viewer owns that row.
STATE_SIG = int(mujoco.mjtState.mjSTATE_TIME | mujoco.mjtState.mjSTATE_QPOS
                | mujoco.mjtState.mjSTATE_QVEL | mujoco.mjtState.mjSTATE_ACT
                | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT
                | mujoco.mjtState.mjSTATE_CTRL)

LOOPBACK = ("127.0.0.1", "localhost", "::1")

#: the cookie that carries the token after the first page load
TOKEN_COOKIE = "liveteach_token"


class ViewerError(RuntimeError):
    """The viewer cannot start or cannot guarantee what was asked (address, token, display)."""


class ViewerOptionError(ViewerError, ValueError):
    """A bad viewer option (kind, host, token, body name, rate)."""


@dataclass(frozen=True)
class Perturbation:
    """The person's latest pull, as the viewer reported it.

    ``body`` is the selected body's name ('' when nothing is pulled), ``wrench`` its
    ``xfrc_applied`` row (shape (6,), N and N m, world frame, at the body's centre of mass),
    ``received`` the ``time.monotonic()`` at which the viewer thread handed it over (s).
    """

    body: str
    wrench: np.ndarray
    received: float


class Viewer:
    """The interface both backends share (see the module docstring).

    Parameters
    ----------
    model : mujoco.MjModel
        The world's model; the viewer mirrors it (it never steps or edits the caller's data).
    rate_hz : float
        How often the viewer thread refreshes the mirror and the view (Hz, 1-240).
    """

    kind = ""

    def __init__(self, model: mujoco.MjModel, rate_hz: float = 60.0):
        if not 1.0 <= float(rate_hz) <= 240.0:
            raise ViewerOptionError(f"viewer rate_hz {rate_hz!r}: give 1 to 240 (Hz)")
        self.model = model
        self.rate_hz = float(rate_hz)
        self.mirror = mujoco.MjData(model)
        self._size = mujoco.mj_stateSize(model, STATE_SIG)
        self._in = np.zeros(self._size)       # written by publish (the loop)
        self._fresh = False
        self._xfrc = np.zeros((model.nbody, 6))  # written by the viewer thread
        self._received = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._wake = threading.Event()  # set by a backend whose viewer has news (a pull)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.sync_seconds: list[float] = []   #: the last syncs' durations (s), for measurement
        self.url = ""
        # the page's overlay (set by show, drawn by the viewer thread) and the person's commands
        self._overlay: tuple = ((), "", ())
        self._overlay_new = False
        self._commands: list[str] = []

    # ------------------------------------------------------------------ the loop's side
    def publish(self, data: mujoco.MjData) -> None:
        """Copy the world's state for the next refresh (cheap: one ``mj_getState``; any rate)."""
        with self._lock:
            mujoco.mj_getState(self.model, data, self._in, STATE_SIG)
            self._fresh = True

    def body_id(self, body: str) -> int:
        """The id of a body by name; ``ViewerOptionError`` names it when the model has none."""
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if i < 0:
            raise ViewerOptionError(f"viewer: the model has no body {body!r}")
        return i

    def wrench(self, body: str | int) -> np.ndarray:
        """The person's latest pull on ``body`` (name or id): shape (6,), N and N m, world frame;
        zeros when they pull nothing or another body."""
        i = self.body_id(body) if isinstance(body, str) else int(body)
        with self._lock:
            return self._xfrc[i].copy()

    def perturbation(self) -> Perturbation:
        """The body being pulled and its wrench (see :class:`Perturbation`)."""
        with self._lock:
            xfrc, received = self._xfrc.copy(), self._received
        rows = np.flatnonzero(np.abs(xfrc).sum(axis=1) > 0)
        if rows.size == 0:
            return Perturbation("", np.zeros(6), received)
        i = int(rows[0])
        return Perturbation(mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, i) or str(i),
                            xfrc[i], received)

    # ------------------------------------------------------------------ overlay and controls
    def show(self, lines=(), text: str = "", buttons=()) -> None:
        """What the view draws over the scene until the next call (any thread; a few times a
        second is plenty: the loop's tick never calls it).

        Parameters
        ----------
        lines : sequence of dict
            Polylines, each ``{"points": (n, 3) m, world frame, "rgba": 4 floats in [0, 1],
            "width": m, "tolerance": m, "style": "line" or "tube"}`` (e.g. the agent's
            reference and its ghost). Drawn between successive points of the line simplified
            to within ``tolerance`` (default half the width; 0 keeps the points off the
            segments), as thin lines (``"line"``, the default: cheap for the page) or as
            capsules ``width`` thick (``"tube"``: a marker, a bar); at most
            :data:`MAX_OVERLAY_GEOMS` segments in all (the rest are dropped, the last lines
            first).
        text : str
            Status lines (the authority per axis, the last update): the web page's panel, the
            desktop window's corner.
        buttons : sequence of (command, label)
            The panel's buttons (web); a press queues ``command`` for :meth:`commands`.
        """
        geoms = _overlay_geoms(lines)
        buttons = tuple((str(c), str(lab)) for c, lab in buttons)
        with self._lock:
            self._overlay = (geoms, str(text), buttons)
            self._overlay_new = True

    def commands(self) -> list[str]:
        """The commands the person gave since the last call (buttons, keys), oldest first.
        The arrow and page keys come as ``"key NAME down"`` / ``"key NAME up"`` (web) or
        ``"press NAME"`` (desktop: presses and autorepeats only), for a keyboard input device
        (:class:`liveteach.devices.hands.KeyboardHand`)."""
        with self._lock:
            out, self._commands = self._commands, []
        return out

    def press(self, command: str) -> None:
        """Queue ``command`` as if the person had pressed its button or key (the viewer's own
        threads call this; a script may too)."""
        with self._lock:
            self._commands.append(str(command))

    def _take_overlay(self):
        """The overlay if it changed since the last call, else None (viewer thread)."""
        with self._lock:
            if not self._overlay_new:
                return None
            self._overlay_new = False
            return self._overlay

    def select(self, body: str) -> None:
        """Preselect ``body`` for Ctrl + drag, as a double-click on it would."""
        raise NotImplementedError

    def look_at(self, body: str, distance: float = 0.3) -> None:
        """Point the view's camera at ``body`` from ``distance`` (m)."""
        raise NotImplementedError

    def is_running(self) -> bool:
        """False once the viewer has stopped (window closed, server down, an error)."""
        return self._thread is not None and self._thread.is_alive() and not self._stop.is_set()

    def close(self) -> None:
        """Stop the viewer thread and release the window or the port (idempotent)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ the viewer thread
    def _start(self) -> None:
        ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(ready,), daemon=True,
                                        name=f"liveteach-{self.kind}-viewer")
        self._thread.start()
        ready.wait(timeout=60.0)
        if self._error is not None:
            self._thread.join(timeout=10.0)
            raise ViewerError(f"{self.kind} viewer: {self._error}") from self._error
        if not ready.is_set():
            self.close()
            raise ViewerError(f"{self.kind} viewer did not start within 60 s")

    def _run(self, ready: threading.Event) -> None:
        try:
            self._open()
        except BaseException as e:  # noqa: BLE001 - reported to the caller by _start
            self._error = e
            try:
                self._shut()
            except BaseException:  # noqa: BLE001 - the first error is the one to report
                pass
            ready.set()
            return
        ready.set()
        period = 1.0 / self.rate_hz
        nxt = time.monotonic()
        try:
            while not self._stop.is_set():
                self._wake.clear()  # before the sync: a pull that lands during it wakes the next
                t0 = time.perf_counter()
                if not self._sync():
                    break
                with self._lock:
                    np.copyto(self._xfrc, self.mirror.xfrc_applied)
                    self._received = time.monotonic()
                self.sync_seconds.append(time.perf_counter() - t0)
                del self.sync_seconds[:-1000]
                # the next refresh: at the next tick, or as soon as the viewer has a pull
                nxt = max(nxt + period, time.monotonic() - period)
                while not self._stop.is_set() and not self._wake.is_set():
                    delay = nxt - time.monotonic()
                    if delay <= 0:
                        break
                    self._wake.wait(min(delay, 0.05))
        except BaseException as e:  # noqa: BLE001 - the loop must not die silently
            self._error = e
        finally:
            with self._lock:
                self._xfrc[:] = 0.0  # a viewer that is gone pulls nothing
            self._stop.set()
            self._shut()

    def _take_state(self) -> None:
        """Copy the last published state into the mirror (on the viewer thread, in ``_sync``)."""
        with self._lock:
            fresh, self._fresh = self._fresh, False
            if fresh:
                mujoco.mj_setState(self.model, self.mirror, self._in, STATE_SIG)

    def _open(self) -> None:
        raise NotImplementedError

    def _sync(self) -> bool:
        """Refresh the view from the mirror and the mirror's ``xfrc_applied`` from the view;
        False once the viewer has gone."""
        raise NotImplementedError

    def _shut(self) -> None:
        raise NotImplementedError


# ====================================================================== overlay
#: segments the overlay may hold (MuJoCo Studio streams at most 1024 extra geoms per state)
MAX_OVERLAY_GEOMS = 1000
#: how an overlay line is drawn: "line" (``mjGEOM_LINE``, :data:`LINE_PIXELS` wide on the desktop,
#: a thin line on the web page) or "tube" (capsules ``width`` m thick). The web page builds each
#: tube segment anew every frame, a line costs it next to nothing (``docs/teaching.md``)
OVERLAY_STYLES = ("line", "tube")
LINE_PIXELS = 2.0


def spring_mass(model: mujoco.MjModel, data: mujoco.MjData, body: str) -> float:
    """The mass MuJoCo's mouse spring uses for ``body`` in the state ``data`` (kg):
    ``mjv_initPerturb``'s ``localmass`` at the body's centre of mass. The mouse spring's force
    grows with this mass, so a scenario that wants the same pull per metre of drag on every link
    divides the viewer's wrench by it (``scenarios.arm.teach``). ``data`` is brought up to date
    with ``mj_forward``."""
    mujoco.mj_forward(model, data)
    scn = mujoco.MjvScene(model, 1000)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, mujoco.MjvCamera(),
                           int(mujoco.mjtCatBit.mjCAT_ALL), scn)
    p = mujoco.MjvPerturb()
    p.select = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    p.active = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)
    mujoco.mjv_initPerturb(model, data, scn, p)
    return float(p.localmass)


def simplify_polyline(points, tolerance: float) -> np.ndarray:
    """The points of a polyline that keep every other point within ``tolerance`` of it
    (Ramer-Douglas-Peucker): (m, d), m <= n, first and last points kept, order unchanged.

    Why: each segment of the overlay is a geom the page draws every frame (its cost:
    ``docs/teaching.md``); a cycle's reference of 2,048 table points is a few dozen segments
    within a fraction of a millimetre.

    Parameters
    ----------
    points : array (n, d)
    tolerance : float
        Largest distance of a dropped point from the segment that replaces it (the points'
        unit); 0 keeps every point that is not exactly (to the last bit) on a segment.
    """
    P = np.asarray(points, dtype=float)
    n = len(P)
    if n <= 2:
        return P.copy()
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    todo = [(0, n - 1)]
    while todo:
        i, j = todo.pop()
        if j <= i + 1:
            continue
        a, seg = P[i], P[j] - P[i]
        q = P[i + 1:j] - a
        length2 = float(seg @ seg)
        if length2 > 0.0:
            u = np.clip(q @ seg / length2, 0.0, 1.0)
            q = q - u[:, None] * seg
        dist = np.sqrt(np.einsum("ij,ij->i", q, q))
        k = int(np.argmax(dist))
        if dist[k] > tolerance:
            m = i + 1 + k
            keep[m] = True
            todo += [(i, m), (m, j)]
    return P[keep]


def _overlay_geoms(lines) -> tuple:
    """``MjvGeom`` lines or capsules (by ``style``) for :meth:`Viewer.show`'s polylines, each
    simplified to within its ``tolerance`` (:func:`simplify_polyline`); ``ViewerOptionError``
    names a malformed line."""
    out = []
    for i, line in enumerate(lines):
        try:
            pts = np.asarray(line["points"], dtype=float)
            rgba = np.asarray(line.get("rgba", (1, 1, 1, 1)), dtype=np.float32)
            width = float(line.get("width", 0.001))
            tol = float(line.get("tolerance", width / 2))
            style = line.get("style", "line")
        except (KeyError, TypeError, ValueError) as e:
            raise ViewerOptionError(f"viewer overlay line {i}: give a dict with 'points' (n, 3) "
                                    f"and optional 'rgba' (4,), 'width' (m), 'tolerance' (m) "
                                    f"and 'style': {e}") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or rgba.shape != (4,) or not width > 0 \
                or not np.isfinite(pts).all() or not tol >= 0:
            raise ViewerOptionError(f"viewer overlay line {i}: points must be finite (n, 3), "
                                    f"rgba 4 floats, width > 0 m, tolerance >= 0 m")
        if style not in OVERLAY_STYLES:
            raise ViewerOptionError(f"viewer overlay line {i}: style {style!r}: give one of "
                                    f"{', '.join(OVERLAY_STYLES)}")
        kind, thick = (int(mujoco.mjtGeom.mjGEOM_LINE), LINE_PIXELS) if style == "line" else \
            (int(mujoco.mjtGeom.mjGEOM_CAPSULE), width)
        pts = simplify_polyline(pts, tol)
        for a, b in zip(pts[:-1], pts[1:]):
            if len(out) >= MAX_OVERLAY_GEOMS:
                return tuple(out)
            g = mujoco.MjvGeom()
            mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
            mujoco.mjv_connector(g, kind, thick, a, b)
            out.append(g)
    return tuple(out)


# ====================================================================== web
def _check_host(host: str, token: str | None) -> None:
    if not isinstance(host, str) or not host:
        raise ViewerOptionError(f"viewer host {host!r}: give an address such as 127.0.0.1")
    if host not in LOOPBACK and not token:
        raise ViewerOptionError(
            f"viewer host {host!r} is reachable from other machines: give a token "
            "(--token, or leave --host at 127.0.0.1)")
    if token is not None and (not isinstance(token, str) or len(token) < 16
                              or not token.isascii() or not token.isprintable()
                              or any(c in token for c in " ;,&=?#%\"'")):
        raise ViewerOptionError("viewer token: give 16 or more URL-safe characters "
                                "(e.g. from secrets.token_urlsafe())")


class _Guard:
    """Studio's web server with a token and one browser: a wrapper of the ``serve`` call that
    ``mujoco.studio.web.web_server`` makes (websockets' public ``serve``, with its
    ``process_request`` hook and its connection handler).

    Per listening socket: ``token`` (or None) and the session id (``?sid=`` of the page's
    WebSockets) of the one page allowed while it has a socket open."""

    #: a page's claim holds this long (s) even before its first socket is open
    HOLD_S = 2.0
    _installed = False
    _by_sock: dict[int, "_Guard"] = {}
    _install_lock = threading.Lock()

    def __init__(self, sock, token: str | None):
        self.sock_id = id(sock)
        self.token = token
        self.owner: str | None = None
        self.claimed = 0.0  # time.monotonic() of the owner's claim
        self.live: dict[str, int] = {}
        self.served = threading.Event()    # the server did go through the guard
        self.refused: list[str] = []       # why requests were refused, for the tests and the log
        #: (time.monotonic(), 'open' | 'close', path, session id) of each WebSocket
        self.sockets: collections.deque = collections.deque(maxlen=256)

    @classmethod
    def install(cls) -> None:
        from mujoco.studio.web import web_server
        with cls._install_lock:
            if cls._installed:
                return
            orig = getattr(web_server, "serve", None)
            if orig is None:
                raise ViewerError("mujoco.studio's web server has changed (no serve); the "
                                  "token and the one-browser guard cannot be enforced")

            def serve(handler, *args, **kw):
                guard = cls._by_sock.get(id(kw.get("sock")))
                if guard is None:
                    return orig(handler, *args, **kw)
                guard.served.set()
                kw["process_request"] = guard._wrap_request(kw.get("process_request"))
                return orig(guard._wrap_handler(handler), *args, **kw)

            web_server.serve = serve
            cls._installed = True

    def register(self) -> None:
        type(self)._by_sock[self.sock_id] = self

    def unregister(self) -> None:
        type(self)._by_sock.pop(self.sock_id, None)

    # ---------------------------------------------------------------- checks
    @staticmethod
    def _split(request):
        raw = request.path
        if "://" in raw:
            p = urllib.parse.urlsplit(raw)
            return p.path or "/", p.query
        path, _, query = raw.partition("?")
        return path, query

    def _token_ok(self, query: str, headers) -> tuple[bool, bool]:
        """(allowed, came in the URL)."""
        if self.token is None:
            return True, False
        given = urllib.parse.parse_qs(query).get("token", [""])[0]
        if given and hmac.compare_digest(given.encode(), self.token.encode()):
            return True, True
        for cookie in headers.get_all("Cookie"):
            for part in cookie.split(";"):
                k, _, v = part.strip().partition("=")
                if k == TOKEN_COOKIE and hmac.compare_digest(v.encode(), self.token.encode()):
                    return True, False
        return False, False

    def _wrap_request(self, orig):
        from mujoco.studio.web import web_server
        # websockets' response types, as Studio's server imports them (MuJoCo's dependency)
        Headers, Response = web_server.Headers, web_server.Response

        def process_request(connection, request):
            path, query = self._split(request)
            ok, in_url = self._token_ok(query, request.headers)
            if not ok:
                self.refused.append(f"token {path}")
                return Response(403, "Forbidden", Headers(),
                                b"liveteach viewer: open the URL with its ?token=...\n")
            if path in ("/ui", "/state", "/drop"):
                sid = urllib.parse.parse_qs(query).get("sid", [""])[0]
                now = time.monotonic()
                held = self.owner is not None and (self.live.get(self.owner, 0) > 0
                                                   or now - self.claimed < self.HOLD_S)
                if held and sid != self.owner:
                    self.refused.append(f"second browser {path}")
                    return Response(409, "Conflict", Headers(),
                                    b"liveteach viewer: another browser holds this session\n")
                if not held:  # claimed at the upgrade, so two pages at once cannot both pass
                    self.owner, self.claimed = sid, now
            response = orig(connection, request) if orig is not None else None
            if in_url and response is not None:
                response.headers["Set-Cookie"] = (f"{TOKEN_COOKIE}={self.token}; Path=/; "
                                                  "HttpOnly; SameSite=Strict")
            return response
        return process_request

    def _wrap_handler(self, handler):
        async def guarded(ws):
            query = self._split(ws.request)[1] if ws.request is not None else ""
            sid = urllib.parse.parse_qs(query).get("sid", [""])[0] or f"anon-{id(ws)}"
            path = self._split(ws.request)[0] if ws.request is not None else ""
            self.live[sid] = self.live.get(sid, 0) + 1
            self.sockets.append((time.monotonic(), "open", path, sid))
            try:
                await handler(ws)
            finally:
                self.live[sid] -= 1
                self.sockets.append((time.monotonic(), "close", path, sid))
        return guarded


class _TimedInput:
    """Studio's headless UI as its web server sees it, noting when each input packet arrives."""

    def __init__(self, ui, times):
        self._ui, self._times = ui, times

    def push_input(self, message):
        self._times.append(time.monotonic())
        return self._ui.push_input(message)

    def __getattr__(self, name):
        return getattr(self._ui, name)


class WebViewer(Viewer):
    """MuJoCo Studio's web viewer on the mirror (see the module docstring).

    Parameters
    ----------
    model : mujoco.MjModel
    host : str
        Address to bind; ``127.0.0.1`` (this machine only) unless told otherwise. Any other address
        requires ``token``.
    port : int
        TCP port; 0 takes the first free one from 8080.
    token : str, optional
        Required for a non-loopback ``host`` (16+ URL-safe characters); allowed on loopback too.
        The printed URL carries it.
    rate_hz : float
        Refresh rate of the mirror (Hz).
    title : str
        The page's title.
    quiet : bool
        Do not print the URL (the caller prints it).
    """

    kind = "web"
    #: Studio's headless UI sets one process-wide ImGui context: two web viewers at once crash
    _one = threading.Lock()

    def __init__(self, model, *, host: str = "127.0.0.1", port: int = 0,
                 token: str | None = None, rate_hz: float = 60.0, title: str = "liveteach",
                 quiet: bool = False):
        _check_host(host, token)
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise ViewerOptionError(f"viewer port {port!r}: give 0 (any free) to 65535")
        super().__init__(model, rate_hz)
        if not WebViewer._one.acquire(blocking=False):
            raise ViewerError("a web viewer is already running in this process: close it first "
                              "(MuJoCo Studio's UI context is process-wide)")
        self._holds_one = True
        self.host, self.port, self.token, self.title = host, port, token, title
        self._handle = None
        self._web = None          # studio's WebViewer (lives on its own thread)
        self._guard: _Guard | None = None
        self._pending: list = []  # viewer-side commands (select), run on the viewer thread
        self._pending_lock = threading.Lock()
        self._last_perturb = 0.0
        #: ``time.monotonic()`` of the last input packets the page sent (for latency measurements)
        self.input_times: collections.deque = collections.deque(maxlen=4096)
        self.stale_s = 0.3  #: a pull older than this (s, no page frame since) counts as let go
        self._start()
        if not quiet:
            print(f"liveteach viewer: open {self.url}", flush=True)

    @property
    def sockets(self) -> list:
        """(time.monotonic(), 'open' | 'close', path, session id) of the pages' WebSockets."""
        return list(self._guard.sockets) if self._guard is not None else []

    @property
    def refused(self) -> list[str]:
        """Why requests were refused so far ('token /path', 'second browser /path')."""
        return list(self._guard.refused) if self._guard is not None else []

    def select(self, body: str) -> None:
        i = self.body_id(body)
        with self._pending_lock:
            self._pending.append(("select", i))

    def look_at(self, body: str, distance: float = 0.3) -> None:
        """Point the page's camera at ``body`` from ``distance`` (m)."""
        i = self.body_id(body)
        with self._pending_lock:
            self._pending.append(("look", (i, float(distance))))

    def _open(self) -> None:
        import contextlib
        import io

        from mujoco.studio import app as studio_app
        from mujoco.studio import messages, plugin, viewer_protocol
        from mujoco.studio import web_viewer

        _Guard.install()
        outer = self
        box: dict = {}
        made = threading.Event()

        class _Guarded(web_viewer.WebViewer):
            def _start_server(self):  # the socket is bound; register it before serving
                outer._guard = _Guard(self._http_sock, outer.token)
                outer._guard.register()
                super()._start_server()
                self._web_server.ui = _TimedInput(self._web_server.ui, outer.input_times)

        class _Commands(plugin.ViewerPlugin):
            """Runs this module's requests (select) on the viewer thread, each frame."""

            @messages.handler
            def on_update(self, _: messages.UpdateEvent) -> None:
                with outer._pending_lock:
                    todo, outer._pending[:] = list(outer._pending), []
                for what, arg in todo:
                    if what == "look":
                        body, dist = arg
                        cam = self.viewer.camera
                        cam.type = int(mujoco.mjtCamera.mjCAMERA_FREE)
                        cam.lookat[:] = self.viewer.data.xpos[body]
                        cam.distance = dist
                    elif what == "select":
                        p, d = self.viewer.perturb, self.viewer.data
                        p.select, p.flexselect, p.skinselect = arg, -1, -1
                        p.localpos[:] = d.xmat[arg].reshape(3, 3).T @ (d.xipos[arg] - d.xpos[arg])

        from mujoco.studio import sim as studio_sim
        from mujoco.studio.dear_imgui import dear_imgui as imgui

        class _Panel(plugin.ViewerPlugin):
            """The overlay (extra geoms), the status text and the buttons: liveteach's panel."""

            state = {"text": "", "buttons": ()}
            keys = {"up": imgui.Key.UpArrow, "down": imgui.Key.DownArrow,
                    "left": imgui.Key.LeftArrow, "right": imgui.Key.RightArrow,
                    "pageup": imgui.Key.PageUp, "pagedown": imgui.Key.PageDown}
            held: dict = {}

            @messages.handler
            def on_update(self, _: messages.UpdateEvent) -> None:
                for name, key in self.keys.items():  # an input device's keys: down and up
                    down = bool(imgui.IsKeyDown(key))
                    if down != self.held.get(name, False):
                        self.held[name] = down
                        outer.press(f"key {name} {'down' if down else 'up'}")
                new = outer._take_overlay()
                if new is not None:
                    geoms, text, buttons = new
                    self.viewer.extra_geoms[:] = list(geoms)
                    self.state = {"text": text, "buttons": buttons}
                if not self.state["text"] and not self.state["buttons"]:
                    return
                imgui.SetNextWindowPos(imgui.Vec2(10, 40), int(imgui.Cond.FirstUseEver))
                imgui.SetNextWindowSize(imgui.Vec2(330, 0), int(imgui.Cond.FirstUseEver))
                imgui.Begin("liveteach")
                # the buttons first: where they are does not move with the text below them
                for j, (cmd, label) in enumerate(self.state["buttons"]):
                    if j % 4:
                        imgui.SameLine()
                    if imgui.Button(label):
                        outer.press(cmd)
                if self.state["buttons"]:
                    imgui.Separator()
                for line in self.state["text"].splitlines():
                    imgui.TextUnformatted(line)
                imgui.End()

        class _NoPause(plugin.ViewerPlugin):
            """After Studio's UI (priority 0 runs last): Studio's own pause (Space, and whatever
            else sets it) would turn a drag into a pose edit without force; it is undone here.
            Pausing the world is the panel's ``pause`` button, never Studio's state (a state
            change Studio makes by itself must not pause or resume a session)."""

            @messages.handler(priority=0)
            def on_update(self, _: messages.UpdateEvent) -> None:
                sc = app.step_control_state
                if sc.get_pause_state() != studio_sim.PauseState.UNPAUSED:
                    sc.set_pause_state(studio_sim.PauseState.UNPAUSED)

        app = studio_app.App(studio_app.Config(show_toolbar=False, show_options=False,
                                               show_inspector=False))
        bind_host = "127.0.0.1" if self.host in ("127.0.0.1", "localhost") else self.host
        config = viewer_protocol.ViewerConfig(gfx="web", title=self.title, http_port=self.port,
                                              private=True)

        def target(endpoint):
            banner = io.StringIO()
            try:
                with contextlib.redirect_stdout(banner):  # Studio's banner names no token
                    v = _Guarded(config, endpoint,
                                 plugins=[app, _Commands(), _Panel(), _NoPause()])
            except BaseException as e:  # noqa: BLE001
                box["error"] = e
                made.set()
                raise
            box["viewer"] = v
            made.set()
            viewer_protocol.run_viewer_loop(v)

        if bind_host != "127.0.0.1":
            # Studio binds loopback when private and '::' otherwise; bind the asked address.
            from mujoco.studio.web import web_server
            orig_bind = web_server.bind_public_socket

            def target_any(endpoint, _t=target):
                web_viewer.web_server.bind_public_socket = \
                    lambda _h, port=0: orig_bind(bind_host, port)
                try:
                    _t(endpoint)
                finally:
                    web_viewer.web_server.bind_public_socket = orig_bind
            run = target_any
        else:
            run = target
        class _Stamp(plugin.SimPlugin):
            """Notes when the page's last perturbation arrived (a closed tab sends none)."""

            @messages.handler(priority=messages.Priority.CRITICAL)
            def on_perturb(self, _: messages.PerturbSnapshot) -> None:
                outer._last_perturb = time.monotonic()

        self._handle = self._launch(run, [_Stamp()])
        made.wait(timeout=60.0)
        if "error" in box or "viewer" not in box:
            self._handle.close()
            raise ViewerError(str(box.get("error", "the web viewer did not start")))
        self._web = box["viewer"]
        if not self._guard.served.wait(timeout=10.0):
            self._handle.close()
            raise ViewerError("mujoco.studio's web server did not go through liveteach's guard; "
                              "refusing to serve without the token and one-browser checks")
        self.port = int(self._web.port)
        shown = "127.0.0.1" if bind_host == "127.0.0.1" else self.host
        if shown in ("0.0.0.0", "::"):
            import socket
            shown = socket.getfqdn()
        if ":" in shown:
            shown = f"[{shown}]"
        self.url = f"http://{shown}:{self.port}/" + (f"?token={self.token}" if self.token else "")
        self._handle.set_model(self.model, data=self.mirror)

    def _launch(self, target, sim_plugins):
        """``mujoco.studio.launch_thread.launch_thread`` with a viewer-to-sim snapshot channel
        that also wakes this module's sync thread, so a page's pull is handed on the moment the
        viewer computes it instead of at the next tick."""
        from mujoco.studio import endpoints, launch_thread, viewer_handle

        wake = self._wake

        class _WakingChannel(launch_thread.ThreadSnapshotChannel):
            def put(self, snapshot):
                super().put(snapshot)
                wake.set()

        v_end, s_end = endpoints.make_endpoints(
            s2v_snapshot=launch_thread.ThreadSnapshotChannel(),
            s2v_events=launch_thread.ThreadEventChannel(),
            v2s_events=launch_thread.ThreadEventChannel(),
            v2s_snapshot=_WakingChannel())
        error: list[BaseException] = []

        def run():
            try:
                target(v_end)
            except BaseException as e:  # noqa: BLE001 - re-raised by the handle's close
                error.append(e)

        def forward_error():
            if error:
                raise error.pop()

        thread = threading.Thread(target=run, daemon=True, name="liveteach-studio-web")
        thread.start()
        return viewer_handle.ViewerHandle(s_end, is_alive_fn=thread.is_alive,
                                          shutdown_fn=thread.join,
                                          forward_error_fn=forward_error,
                                          sim_plugins=sim_plugins)

    def _sync(self) -> bool:
        if not self._handle.is_running():
            return False
        self._take_state()
        self._handle.sync()
        if time.monotonic() - self._last_perturb > self.stale_s:
            # no page drives the view (tab closed or hidden): its last pull no longer holds
            self.mirror.xfrc_applied[:] = 0.0
        return True

    def _shut(self) -> None:
        try:
            if self._handle is not None:
                self._handle.close()
        finally:
            if self._guard is not None:
                self._guard.unregister()
            if getattr(self, "_holds_one", False):
                self._holds_one = False
                WebViewer._one.release()


# ====================================================================== desktop
#: the desktop window's keys (it has no buttons): command -> what the corner text says
DESKTOP_KEYS = {**{f"cap {h}": f"{h}: cap {h}" for h in range(1, 5)}, "pause": "P: pause",
                "undo": "Backspace: undo", "save": "Q: save and quit"}


class DesktopViewer(Viewer):
    """MuJoCo's desktop passive viewer (``mujoco.viewer.launch_passive``) on the mirror.

    Needs a display (``DISPLAY``; Xvfb on a headless machine). Parameters as :class:`Viewer`.
    """

    kind = "desktop"

    def __init__(self, model, *, rate_hz: float = 60.0):
        super().__init__(model, rate_hz)
        self._handle = None
        self._select: int | None = None
        self._look: tuple[int, float] | None = None
        self._start()

    def select(self, body: str) -> None:
        self._select = self.body_id(body)

    def look_at(self, body: str, distance: float = 0.3) -> None:
        """Point the window's camera at ``body`` from ``distance`` (m)."""
        self._look = (self.body_id(body), float(distance))

    @property
    def perturb(self):
        """The window's ``MjvPerturb`` (what a mouse drag fills); for scripted drags."""
        return self._handle.perturb

    def _open(self) -> None:
        import os

        import mujoco.viewer
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise ViewerError("the desktop viewer needs a display: set DISPLAY (e.g. run under "
                              "xvfb-run) or use the web viewer")
        mujoco.mj_forward(self.model, self.mirror)
        before = set(threading.enumerate())
        keys = {ord(str(h)): f"cap {h}" for h in range(1, 5)}
        keys.update({ord("P"): "pause", 259: "undo", ord("Q"): "save"})  # 259: GLFW Backspace

        glfw_keys = {265: "up", 264: "down", 263: "left", 262: "right", 266: "pageup",
                     267: "pagedown"}

        def key(code: int) -> None:  # a press or its autorepeat (the window reports no release)
            if code in keys:
                self.press(keys[code])
            elif code in glfw_keys:
                self.press(f"press {glfw_keys[code]}")

        self._handle = mujoco.viewer.launch_passive(self.model, self.mirror, key_callback=key,
                                                    show_left_ui=False, show_right_ui=False)
        # the window's own thread, joined on close (a window torn down at exit crashes)
        self._window_threads = [t for t in threading.enumerate() if t not in before]
        if not self._handle.is_running():
            raise ViewerError("the desktop viewer window did not open (no OpenGL on DISPLAY?)")
        self.url = ""

    def _sync(self) -> bool:
        h = self._handle
        if not h.is_running():
            return False
        if self._select is not None:
            with h.lock():
                p, d, i = h.perturb, self.mirror, self._select
                p.select, p.flexselect, p.skinselect = i, -1, -1
                p.localpos[:] = d.xmat[i].reshape(3, 3).T @ (d.xipos[i] - d.xpos[i])
            self._select = None
        if self._look is not None:
            (i, dist), self._look = self._look, None
            with h.lock():
                h.cam.type = int(mujoco.mjtCamera.mjCAMERA_FREE)
                h.cam.lookat[:] = self.mirror.xpos[i]
                h.cam.distance = dist
        overlay = self._take_overlay()
        if overlay is not None:
            geoms, text, buttons = overlay
            with h.lock():
                scn = h.user_scn
                n = min(len(geoms), scn.maxgeom)
                for j in range(n):
                    mujoco.mjv_initGeom(scn.geoms[j], geoms[j].type, geoms[j].size,
                                        geoms[j].pos, geoms[j].mat.ravel(), geoms[j].rgba)
                scn.ngeom = n
            keys = "   ".join(DESKTOP_KEYS[c] for c, _ in buttons if c in DESKTOP_KEYS)
            h.set_texts([(None, None, text, ""), (None, int(mujoco.mjtGridPos.mjGRID_BOTTOMLEFT),
                                                  keys, "")])
        with h.lock():  # the window's thread reads the mirror too
            self._take_state()
            # kinematics for the spring (mjv_applyPerturbForce reads xpos, xipos)
            mujoco.mj_forward(self.model, self.mirror)
        self.mirror.xfrc_applied[:] = 0.0
        h.sync()  # writes the drag into mirror.xfrc_applied
        return True

    def _shut(self) -> None:
        if self._handle is not None:
            self._handle.close()
            for t in getattr(self, "_window_threads", []):
                t.join(timeout=10.0)


# ====================================================================== factory
def open_viewer(kind: str, model: mujoco.MjModel, *, host: str = "127.0.0.1", port: int = 0,
                token: str | None = None, rate_hz: float = 60.0, select: str | None = None,
                quiet: bool = False, process: bool = False) -> Viewer:
    """A running viewer of ``kind`` ('web' or 'desktop') on ``model``; ``select`` preselects a body
    for Ctrl + drag (e.g. the master handle). ``host``, ``port`` and ``token`` apply to the web
    viewer (see :class:`WebViewer`). ``process``: run it in its own process (the same interface;
    see :mod:`liveteach.sim.viewer_process`)."""
    if process:
        from .viewer_process import ProcessViewer
        return ProcessViewer(kind, model, host=host, port=port, token=token, rate_hz=rate_hz,
                             select=select, quiet=quiet)
    if kind == "web":
        v: Viewer = WebViewer(model, host=host, port=port, token=token, rate_hz=rate_hz,
                              quiet=quiet)
    elif kind == "desktop":
        v = DesktopViewer(model, rate_hz=rate_hz)
    else:
        raise ViewerOptionError(f"viewer {kind!r}: give 'web' or 'desktop'")
    if select is not None:
        try:
            v.select(select)
        except BaseException:
            v.close()
            raise
    return v


def present(viewer: Viewer, stop: threading.Event, step, period: float = 0.05,
            who: str = "liveteach") -> None:
    """A teaching session's presenter loop (run it on its own thread): ``step(n)`` every
    ``period`` s (n = 0, 1, ...) until ``stop`` is set or the viewer has stopped.

    A step that raises (a viewer process slow to answer under load, a page gone mid-call) is
    reported on stderr, each new message once, and the next step is tried: the step also
    forwards the person's buttons, and one bad moment must not take them away for the rest of
    the session. Once the viewer itself has stopped, one line says so and the loop ends (the
    session goes on without a view)."""
    import sys
    last = None
    n = -1
    while not stop.wait(period):
        n += 1
        try:
            step(n)
            last = None
            continue
        except Exception as e:  # noqa: BLE001 - reported, then the next step
            msg = f"{type(e).__name__}: {e}"
        if msg != last:
            print(f"{who}: the view is not updated: {msg}", file=sys.stderr)
            last = msg
        try:
            running = viewer.is_running()
        except Exception:  # noqa: BLE001 - a viewer that cannot say is gone
            running = False
        if not running:
            print(f"{who}: the viewer has stopped; the session goes on without it",
                  file=sys.stderr)
            return


def new_token() -> str:
    """A fresh random token for a non-loopback viewer (32 URL-safe characters)."""
    return secrets.token_urlsafe(24)
