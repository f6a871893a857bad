"""The study's NASA-TLX questionnaire as a web form (``liveteach study answer --browser``).

A small HTTP server (the standard library's ``ThreadingHTTPServer``) serves one page: the
condition the participant has just run, the six subscales as number inputs 0-100 in steps of 5
(the NASA form's 21 marks) with their questions and anchors, optionally the weighted version's 15
pairwise comparisons in the participant's :func:`liveteach.scenarios.study.pair_order`, and a
submit button. On submit the server validates the form with the same rules as the terminal
(:func:`liveteach.models.tlx.check_rating`, :func:`liveteach.models.tlx.check_choices`) and
stores it through :func:`liveteach.scenarios.study.record_answer` (``source="browser"``), so a
browser answer is the same record as a terminal one.

Rules of the page
    Nothing a person typed is lost: a refused form (400: a rating missing, out of range, off the
    marks or not a number; a comparison missing; an unknown or repeated field) comes back with
    every value as it was typed and each bad field named in the validation's own words
    (``physical (Physical demand) = 130 is out of range: ...``); a form whose nonce the server
    does not know (403, e.g. from before a restart) comes back filled in too, with a fresh nonce,
    to be checked and sent again; an answer to a condition already answered (409,
    :class:`liveteach.scenarios.study.AlreadyAnsweredError`) shows what the form held beside the
    message. The page sets ``novalidate`` so that the server's one rule speaks (the inputs still
    carry ``min``/``max``/``step`` for the spinner and the keypad).
Access
    Bound to ``127.0.0.1`` by default. Any other address requires a ``token`` (the viewer's rule,
    :func:`liveteach.sim.viewer._check_host`); given, it is required on every request: in the URL
    (``?token=...``) on the first load, which sets an HttpOnly ``SameSite=Strict`` cookie, and in
    that cookie afterwards, compared with :func:`hmac.compare_digest`; 403 otherwise. On a
    loopback address the ``Host`` header must name the loopback too (no DNS rebinding). Every
    page carries a fresh nonce that a POST must return (CSRF), and a POST whose ``Origin`` is
    another site is refused.
End
    Without ``all_conditions`` the server is done after one stored answer; with it, after each
    stored answer the page offers the participant's next unanswered condition, and the server is
    done when all three are answered. :meth:`QuestionnaireServer.wait` returns then.
"""
from __future__ import annotations

import hmac
import html
import json
import secrets
import socket
import threading
import time
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Callable

from liveteach.models import tlx
from liveteach.scenarios import study
from liveteach.sim import viewer

#: the cookie that carries the token after the first page load (the viewer's name)
TOKEN_COOKIE = viewer.TOKEN_COOKIE
#: the longest form body accepted (bytes); a full weighted form is about 1 kB
MAX_BODY = 64 * 1024
#: how many pages' nonces are remembered (older pages get the refilled 403 form)
MAX_NONCES = 256

HEADERS = {
    "Cache-Control": "no-store",
    "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'; "
                               "form-action 'self'; frame-ancestors 'none'; base-uri 'none'",
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}

CSS = """
body { font-family: sans-serif; max-width: 46em; margin: 1em auto; padding: 0 1em; }
.scale { border: 1px solid #ccc; border-radius: 6px; padding: .5em 1em; margin: .6em 0; }
.scale.bad, .pair.bad { border-color: #c00; background: #fff4f4; }
.anchors { color: #555; font-size: 90%; }
.err { color: #c00; }
input[type=number] { width: 5em; font-size: 110%; }
.pair { border: 1px solid #ddd; padding: .3em .6em; margin: .3em 0; }
.pair label { margin-right: 2em; }
button { font-size: 120%; padding: .3em 1.5em; margin: 1em 0; }
table { border-collapse: collapse; } td, th { padding: .2em .8em; text-align: left; }
"""


class StudyWebError(study.StudyError):
    """A bad option of the browser questionnaire (host, token, port, combination): one line."""


def rating_field(key: str) -> str:
    """The form field of a subscale's rating (``"rating_mental"``)."""
    return f"rating_{key}"


def pair_field(a: str, b: str) -> str:
    """The form field of a pairwise comparison, sides as :data:`liveteach.models.tlx.PAIRS`
    orders them (``"pair_mental_physical"``; subscale keys hold no underscore)."""
    a, b = tlx.pair_key(a, b).split("/")
    return f"pair_{a}_{b}"


def parse_form(fields: dict[str, list[str]], weighted: bool,
               pairs: list[tuple[str, str]] | None = None) -> tuple[dict | None, dict]:
    """Check a submitted form (``urllib.parse.parse_qs`` output, with blank values kept);
    ``pairs``: the order the page shows the comparisons in (default
    :data:`liveteach.models.tlx.PAIRS`), the order of their messages.

    Returns ``(answers, errors)``: ``answers`` is the dict :func:`study.record_answer` takes
    (``{"ratings": {key: int}, "choices": {"a/b": chosen}}``, choices only when ``weighted``) or
    None; ``errors`` maps each bad field (``""`` for the form as a whole) to its one-line
    message. Every field is checked, so the page can mark them all at once.
    """
    errors: dict[str, str] = {}
    known = {"nonce", "condition", *(rating_field(k) for k in tlx.SUBSCALES)}
    if weighted:
        known |= {pair_field(a, b) for a, b in tlx.PAIRS}
    for name, values in fields.items():
        if name not in known:
            errors.setdefault("", f"unknown field {name!r} in the form: reload the page")
        elif len(values) > 1:
            errors[name] = f"field {name!r} is given {len(values)} times: give it once"
    ratings: dict[str, int] = {}
    for key in tlx.SUBSCALES:
        name = rating_field(key)
        if name in errors:
            continue
        try:
            ratings[key] = tlx.check_rating(key, fields.get(name, [None])[0])
        except tlx.TLXError as e:
            errors[name] = str(e)
    choices: dict[str, str] = {}
    if weighted:
        for a, b in (tlx.PAIRS if pairs is None else pairs):
            a, b = tlx.pair_key(a, b).split("/")
            name = pair_field(a, b)
            if name in errors:
                continue
            chosen = fields.get(name, [""])[0]
            if not chosen:
                errors[name] = (f"pair {a}/{b} ({tlx.subscale_name(a)} or "
                                f"{tlx.subscale_name(b)}) is missing: choose the one that "
                                f"contributed more to the workload")
            elif chosen not in (a, b):
                errors[name] = f"pair {a}/{b}: the choice {chosen!r} is not one of {a}, {b}"
            else:
                choices[tlx.pair_key(a, b)] = chosen
    if errors:
        return None, errors
    return {"ratings": ratings, **({"choices": choices} if weighted else {})}, {}


# ---------------------------------------------------------------------- pages
def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _page(title: str, body: str) -> bytes:
    return (f"<!doctype html><html lang=en><head><meta charset=utf-8>"
            f"<meta name=viewport content='width=device-width, initial-scale=1'>"
            f"<title>{_e(title)}</title><style>{CSS}</style></head><body>{body}</body></html>"
            ).encode("utf-8")


def _typed(fields: dict[str, list[str]], name: str) -> str:
    return fields.get(name, [""])[0]


def render_form(participant: str, condition: str, order: tuple[str, ...], nonce: str, *,
                weighted: bool, pairs: list[tuple[str, str]], fields=None,
                errors=None, note: str = "") -> bytes:
    """The questionnaire page for one condition, filled with ``fields`` (what was typed) and
    marking ``errors`` (field -> message) if given."""
    fields, errors = fields or {}, errors or {}
    parts = [f"<h1>NASA-TLX</h1><p>Participant <b>{_e(participant)}</b>, condition "
             f"{order.index(condition) + 1} of {len(order)}: <b id=condition>{_e(condition)}"
             f"</b><br>({_e(study.CONDITION_INFO[condition])})</p>"]
    if note:
        parts.append(f"<p class=err id=note>{_e(note)}</p>")
    if errors:
        parts.append("<div class=err id=errors role=alert><p>Nothing was stored yet; please "
                     "correct:</p><ul>" + "".join(f"<li>{_e(m)}</li>" for m in errors.values())
                     + "</ul></div>")
    parts.append(f"<form method=post action='/' novalidate>"
                 f"<input type=hidden name=nonce value='{_e(nonce)}'>"
                 f"<input type=hidden name=condition value='{_e(condition)}'>"
                 f"<p>Rate the task you have just done on six scales, from {tlx.LOW} to "
                 f"{tlx.HIGH} in steps of {tlx.STEP}.</p>")
    for i, key in enumerate(tlx.SUBSCALES, 1):
        name_, question, low, high = tlx.SUBSCALE_INFO[key]
        field = rating_field(key)
        bad = field in errors
        parts.append(
            f"<div class='scale{' bad' if bad else ''}'><label for={field}><b>{i}. "
            f"{_e(name_)}</b>: {_e(question)}</label><br>"
            f"<input type=number id={field} name={field} min={tlx.LOW} max={tlx.HIGH} "
            f"step={tlx.STEP} inputmode=numeric value='{_e(_typed(fields, field))}'"
            f"{' aria-invalid=true' if bad else ''}> "
            f"<span class=anchors>{tlx.LOW} = {_e(low)} &hellip; {tlx.HIGH} = {_e(high)}</span>"
            + (f"<div class=err id={field}_error>{_e(errors[field])}</div>" if bad else "")
            + "</div>")
    if weighted:
        parts.append(f"<h2>Which of the two contributed more to the workload of this task?</h2>"
                     f"<p>{len(pairs)} pairs: choose one of each.</p>")
        for i, (a, b) in enumerate(pairs, 1):
            field = pair_field(a, b)
            bad = field in errors
            typed = _typed(fields, field)
            opts = "".join(
                f"<label><input type=radio name={field} id={field}_{s} value={s}"
                f"{' checked' if typed == s else ''}> {_e(tlx.subscale_name(s))}</label>"
                for s in (a, b))
            parts.append(f"<div class='pair{' bad' if bad else ''}'>{i:d}. {opts}"
                         + (f"<div class=err>{_e(errors[field])}</div>" if bad else "")
                         + "</div>")
    parts.append("<button type=submit id=submit>Submit</button></form>")
    return _page(f"NASA-TLX {participant} {condition}", "".join(parts))


def render_stored(participant: str, condition: str, path: Path, record: dict,
                  nxt: str | None, serving_next: bool) -> bytes:
    """The thank-you page: what was stored, where, and what comes next."""
    rows = "".join(f"<tr><td>{_e(tlx.subscale_name(k))}</td><td id=stored_{k}>"
                   f"{record['ratings'][k]}</td>"
                   + (f"<td>{record['weights'][k]}</td>" if record.get("weights") else "")
                   + "</tr>" for k in tlx.SUBSCALES)
    head = "<tr><th>subscale</th><th>rating</th>" + ("<th>weight</th>" if record.get("weights")
                                                     else "") + "</tr>"
    scores = f"raw TLX {record['raw_tlx']:.1f}" + (
        f", weighted TLX {record['weighted_tlx']:.1f}" if record.get("weighted_tlx") is not None
        else "")
    if nxt is None:
        after = (f"<p>{_e(participant)} has answered all three conditions. You can close "
                 f"this page.</p>")
    elif serving_next:
        after = (f"<p>Next for {_e(participant)}: <b>{_e(nxt)}</b>. When it has been run, "
                 f"<a id=next href='/'>answer it here</a>.</p>")
    else:
        after = (f"<p>Next for {_e(participant)}: {_e(nxt)}. You can close this page.</p>")
    body = (f"<h1 id=stored>Stored, thank you</h1><p>Participant <b>{_e(participant)}</b>, "
            f"condition <b>{_e(condition)}</b>, attempt {record['attempt']}, stored in "
            f"<code>{_e(path)}</code>.</p><table>{head}{rows}</table>"
            f"<p id=scores>{_e(scores)}</p>{after}")
    return _page(f"Stored: {participant} {condition}", body)


def render_message(title: str, message: str, fields=None) -> bytes:
    """A page with one message and, if given, what the refused form held (nothing is lost)."""
    held = ""
    if fields:
        items = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v[0])}</td></tr>"
                        for k, v in fields.items() if k not in ("nonce",))
        held = f"<p>What the form held (not stored):</p><table id=held>{items}</table>"
    return _page(title, f"<h1>{_e(title)}</h1><p class=err id=message>{_e(message)}</p>{held}")


# ---------------------------------------------------------------------- the server
class QuestionnaireServer:
    """The questionnaire for one participant, served over HTTP until answered.

    Parameters
    ----------
    folder : the session folder (must exist; the answers go to ``FOLDER/study/<participant>/``)
    participant : the participant's code (:func:`study.check_participant`)
    condition : the condition to rate (default: the participant's next unanswered one)
    weighted : also ask the 15 pairwise comparisons
    all_conditions : after each answer offer the next unanswered condition, until all three are
        answered (not with ``again``)
    again : store a new attempt for a condition already answered (one per page: a page's form
        stores at most one record)
    seed : the study's seed, for the order if none is recorded yet
    host, port : where to listen (``port=0``: a free port; :attr:`port` tells which)
    token : required on every request if given; required to be given for a non-loopback host
    on_stored : called with the path of each stored record (on the server's thread)

    Raises :class:`StudyWebError` / :class:`study.StudyError` (bad options, condition already
    answered, nothing left to answer, an address that cannot be bound) before serving.
    """

    def __init__(self, folder, participant: str, *, condition: str | None = None,
                 weighted: bool = False, all_conditions: bool = False, again: bool = False,
                 seed: int = 0, host: str = "127.0.0.1", port: int = 0,
                 token: str | None = None,
                 on_stored: Callable[[Path], None] | None = None):
        try:
            viewer._check_host(host, token)
        except viewer.ViewerOptionError as e:
            raise StudyWebError(str(e).replace("viewer ", "questionnaire ", 1)) from None
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise StudyWebError(f"--port {port!r}: give a port from 0 (any free one) to 65535")
        if all_conditions and again:
            raise StudyWebError("--all answers the conditions not answered yet; --again stores a "
                                "new attempt of one --condition: give one of them")
        self.folder, self.pid = Path(folder), study.check_participant(participant)
        self.weighted, self.all_conditions, self.again = bool(weighted), all_conditions, again
        self.seed, self.host, self.token, self.on_stored = int(seed), host, token, on_stored
        self.order, _ = study.record_order(self.folder, self.pid, self.seed)  # checks the folder
        if condition is None:
            condition = study.next_condition(self.folder, self.pid, self.seed)
            if condition is None:
                raise study.StudyError(f"{self.pid} has answered all three conditions; to "
                                       f"answer one again, give --condition and --again")
        study._check_condition(condition)
        done = study.answered(self.folder, self.pid)[condition]
        if done and not again:  # refuse before serving, as the terminal refuses before asking
            raise study.AlreadyAnsweredError(
                f"{self.pid} already answered {condition} (attempt {done[-1]}); pass --again to "
                f"store a new attempt beside it (nothing is overwritten)")
        self.condition = condition
        self.stored: list[Path] = []
        self.refused: list[str] = []  # why requests were refused ('token /', 'host /', ...)
        self.done = threading.Event()
        self.stopped = False  # set by stop(): wait() returns False, nothing more is stored
        self._nonces: dict[str, dict] = {}  # nonce -> {"condition": c, "stored": Path | None}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        server_cls = type("_Server", (ThreadingHTTPServer,), {"address_family": family,
                                                              "daemon_threads": True})
        try:
            self._httpd = server_cls((host, port), _Handler)
        except OSError as e:
            raise StudyWebError(f"--host {host} --port {port}: cannot listen there "
                                f"({e.strerror or e}); give another --port (0: any free one) "
                                f"or --host") from None
        self._httpd.app = self
        self.port = int(self._httpd.server_address[1])
        shown = host
        if shown in ("0.0.0.0", "::"):
            shown = socket.getfqdn()
        if ":" in shown:
            shown = f"[{shown}]"
        #: the address to open (with the token, if any)
        self.url = f"http://{shown}:{self.port}/" + (f"?token={token}" if token else "")

    # ---------------------------------------------------------------- life
    def start(self) -> "QuestionnaireServer":
        """Serve on a background thread; returns self."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._httpd.serve_forever,
                                            kwargs={"poll_interval": 0.1}, daemon=True,
                                            name="liveteach-questionnaire")
            self._thread.start()
        return self

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the questionnaire is done (True), or :meth:`stop` was called or
        ``timeout`` s passed (False). Waits in slices of 0.1 s, so a stop is seen at once."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self.done.wait(0.1):
            if self.stopped or (end is not None and time.monotonic() >= end):
                return False
        return True

    def stop(self) -> None:
        """Make :meth:`wait` return False within 0.1 s. Safe to call from a signal handler
        (Ctrl+C): it only sets a flag, it takes no lock (a handler runs between two bytecodes
        of the main thread, possibly inside a lock that thread holds). Serving ends with
        :meth:`close`."""
        self.stopped = True

    def close(self) -> None:
        """Stop serving and release the port (a request being answered finishes first)."""
        if self._thread is not None:
            if self._thread.is_alive():  # shutdown() waits for serve_forever: only if it runs
                self._httpd.shutdown()
            self._thread.join(timeout=5)
            self._thread = None
        self._httpd.server_close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    # ---------------------------------------------------------------- requests
    def _new_nonce(self, condition: str) -> str:
        nonce = secrets.token_urlsafe(16)
        with self._lock:
            self._nonces[nonce] = {"condition": condition, "stored": None}
            while len(self._nonces) > MAX_NONCES:
                self._nonces.pop(next(iter(self._nonces)))
        return nonce

    def form_page(self, condition: str, fields=None, errors=None, note="") -> bytes:
        """A fresh page (new nonce) for ``condition``, refilled with ``fields`` if given."""
        return render_form(self.pid, condition, self.order, self._new_nonce(condition),
                           weighted=self.weighted, pairs=study.pair_order(self.pid, condition),
                           fields=fields, errors=errors, note=note)

    def submit(self, fields: dict[str, list[str]]) -> tuple[int, bytes]:
        """Handle one posted form: (HTTP status, page)."""
        nonce = fields.get("nonce", [""])[0]
        with self._lock:
            issued = self._nonces.get(nonce)
        if issued is None:
            self.refused.append("nonce /")
            cond = fields.get("condition", [""])[0]
            cond = cond if cond in study.CONDITIONS else self.condition
            keep = {k: v for k, v in fields.items() if k not in ("nonce", "condition")}
            return 403, self.form_page(
                cond, keep, note="This form did not come from this server's current page (it "
                                 "may be older than the server): check the values below and "
                                 "submit again; nothing was stored.")
        cond = issued["condition"]
        if fields.get("condition", [cond]) != [cond]:
            return 400, self.form_page(cond, fields, {"": "the form's condition does not match "
                                                          "its page: reload the page"})
        answers, errors = parse_form(fields, self.weighted, study.pair_order(self.pid, cond))
        if errors:
            return 400, self.form_page(cond, fields, errors)
        with self._lock:  # one store at a time; a page's form stores at most one record
            if issued["stored"] is not None and self.again:  # (without again: the rule below)
                return 409, render_message(
                    "Already stored", f"this form was already stored, in {issued['stored']}; "
                                      f"nothing more was stored", fields)
            try:
                path = study.record_answer(self.folder, self.pid, cond, answers,
                                           source="browser", again=self.again, seed=self.seed)
            except study.AlreadyAnsweredError as e:
                return 409, render_message("Already answered", str(e), fields)
            except tlx.TLXError as e:  # parse_form checks the same rules; kept as a backstop
                return 400, self.form_page(cond, fields, {"": str(e)})
            issued["stored"] = path
            self.stored.append(path)
            nxt = study.next_condition(self.folder, self.pid, self.seed)
            serving_next = self.all_conditions and nxt is not None
            if serving_next:
                self.condition = nxt
        rec = json.loads(path.read_text(encoding="utf-8"))  # shows what the file holds
        page = render_stored(self.pid, cond, path, rec, nxt, serving_next)
        if self.on_stored is not None:
            self.on_stored(path)
        return 200, page

    def finish_if_done(self) -> None:
        """Mark the questionnaire done once the page that stored the last answer is sent."""
        if self.stored and (not self.all_conditions
                            or study.next_condition(self.folder, self.pid, self.seed) is None):
            self.done.set()

    def check_access(self, handler: "_Handler", query: str) -> tuple[bool, bool]:
        """(allowed, the token came in the URL) for one request."""
        host = handler.headers.get("Host", "")
        if self.host in viewer.LOOPBACK:
            name = urllib.parse.urlsplit(f"//{host}").hostname or ""
            if name not in viewer.LOOPBACK:
                self.refused.append(f"host {host!r}")
                return False, False
        if self.token is None:
            return True, False
        given = urllib.parse.parse_qs(query).get("token", [""])[0]
        if given and hmac.compare_digest(given.encode(), self.token.encode()):
            return True, True
        for cookie in handler.headers.get_all("Cookie") or []:
            for part in cookie.split(";"):
                k, _, v = part.strip().partition("=")
                if k == TOKEN_COOKIE and hmac.compare_digest(v.encode(), self.token.encode()):
                    return True, False
        self.refused.append("token")
        return False, False


class _Handler(BaseHTTPRequestHandler):
    server_version = "liveteach-questionnaire"
    sys_version = ""

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass  # the request line holds the token; the CLI prints what matters

    @property
    def app(self) -> QuestionnaireServer:
        return self.server.app

    def _send(self, status: int, body: bytes, cookie: bool = False,
              ctype: str = "text/html; charset=utf-8") -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        for k, v in HEADERS.items():
            self.send_header(k, v)
        if cookie:
            self.send_header("Set-Cookie", f"{TOKEN_COOKIE}={self.app.token}; Path=/; HttpOnly; "
                                           f"SameSite=Strict")
        self.end_headers()
        self.wfile.write(body)
        self.wfile.flush()

    def _access(self) -> tuple[str, bool] | None:
        path, _, query = self.path.partition("?")
        ok, in_url = self.app.check_access(self, query)
        if not ok:
            self._send(403, b"liveteach questionnaire: open the URL the command printed (with "
                            b"its ?token=...)\n", ctype="text/plain; charset=utf-8")
            return None
        return path, in_url

    def do_GET(self):  # noqa: N802 - http.server's name
        got = self._access()
        if got is None:
            return
        path, in_url = got
        if path != "/":
            self._send(404, b"not found\n", ctype="text/plain; charset=utf-8")
            return
        app = self.app
        with app._lock:
            cond = app.condition
        self._send(200, app.form_page(cond), cookie=in_url)

    def do_POST(self):  # noqa: N802
        got = self._access()
        if got is None:
            return
        path, in_url = got
        app = self.app
        origin = self.headers.get("Origin")
        if origin not in (None, "null") and urllib.parse.urlsplit(origin).netloc != \
                self.headers.get("Host", ""):
            app.refused.append(f"origin {origin!r}")
            self._send(403, b"liveteach questionnaire: a form from another site\n",
                       ctype="text/plain; charset=utf-8")
            return
        if path != "/":
            self._send(404, b"not found\n", ctype="text/plain; charset=utf-8")
            return
        try:
            n = int(self.headers.get("Content-Length", ""))
        except ValueError:
            self._send(411, b"give a Content-Length\n", ctype="text/plain; charset=utf-8")
            return
        if not 0 <= n <= MAX_BODY:
            self._send(413, b"the form is too long\n", ctype="text/plain; charset=utf-8")
            self.close_connection = True
            return
        body = self.rfile.read(n)
        try:
            fields = urllib.parse.parse_qs(body.decode("utf-8"), keep_blank_values=True,
                                           strict_parsing=False, max_num_fields=200)
        except (UnicodeDecodeError, ValueError) as e:
            self._send(400, render_message("Refused", f"the form cannot be read ({e})"))
            return
        status, page = app.submit(fields)
        self._send(status, page, cookie=in_url)
        app.finish_if_done()
