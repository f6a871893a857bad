"""The study's NASA-TLX questionnaire in the browser (``liveteach.scenarios.study_web``,
``liveteach study answer --browser``), with the real parts: the server on a real socket, a real
headless Chromium (Debian's, through Selenium and Debian's chromedriver, launched as
``tests/test_viewer.py`` does) typing into the page, and the command in a subprocess. A browser
that cannot start FAILS these tests (``make browser`` installs what they need)."""
import json
import os
import re
import signal
import subprocess
import sys
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from liveteach.cli import main
from liveteach.models import tlx
from liveteach.scenarios import study
from liveteach.scenarios.study_web import (TOKEN_COOKIE, QuestionnaireServer, StudyWebError,
                                           pair_field, parse_form, rating_field)
from liveteach.sim.viewer import new_token

# The browser tests share one xdist group (a software-rendering browser and wall-clock waits).
pytestmark = pytest.mark.xdist_group("wall_clock_timing")

from browser import launch
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--window-size=800,1000",
                  "--disable-dev-shm-usage")
RATINGS = {"mental": 70, "physical": 20, "temporal": 55, "performance": 35, "effort": 60,
           "frustration": 5}
SRC = str(Path(study.__file__).resolve().parents[2])


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium for the module (``tests/browser.py``), without the software-WebGL
    flags a form does not need."""
    driver = launch(CHROMIUM_FLAGS)
    yield driver
    driver.quit()


# ---------------------------------------------------------------------- helpers
def _by_id(driver, element_id, timeout=15):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait
    return WebDriverWait(driver, timeout).until(
        ec.presence_of_element_located((By.ID, element_id)))


def _type_ratings(driver, ratings):
    for key, value in ratings.items():
        box = _by_id(driver, rating_field(key))
        box.clear()
        box.send_keys(str(value))


def _submit_and_wait(driver, element_id):
    """Click Submit and wait for the next page: a mark set on the old document is gone (a
    stale-element wait can hit chromedriver's "node does not belong to the document" during
    the navigation, hence the ignored errors)."""
    from selenium.common.exceptions import WebDriverException
    from selenium.webdriver.support.ui import WebDriverWait
    driver.execute_script("window.liveteachOldPage = true;")
    _by_id(driver, "submit").click()
    WebDriverWait(driver, 15, ignored_exceptions=(WebDriverException,)).until(
        lambda d: d.execute_script("return document.readyState === 'complete' && "
                                   "!window.liveteachOldPage;"))
    return _by_id(driver, element_id)


def _request(url, data=None, cookie=None, headers=None):
    """(status, body text, headers) of one GET (or POST of the dict ``data``)."""
    body = None if data is None else urllib.parse.urlencode(data, doseq=True).encode()
    req = urllib.request.Request(url, data=body, headers=dict(headers or {}))
    if cookie is not None:
        req.add_header("Cookie", f"{TOKEN_COOKIE}={cookie}")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read().decode(), r.headers
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode(), e.headers


def _nonce(page):
    return re.search(r"name=nonce value='([^']+)'", page).group(1)


def _form(nonce, condition, ratings, choices=None, **extra):
    d = {"nonce": nonce, "condition": condition,
         **{rating_field(k): str(v) for k, v in ratings.items()}}
    for k, chosen in (choices or {}).items():
        d[pair_field(*k.split("/"))] = chosen
    return {**d, **extra}


def _answer_files(folder, pid):
    return sorted(p.name for p in (Path(folder) / "study" / pid).glob("*-*.json"))


def _start_cli(folder, *argv, sigint_ignored=False):
    """The command in a subprocess; ``sigint_ignored``: started with SIGINT ignored, as a
    script's ``cmd &`` starts it (the child inherits the disposition)."""
    env = {**os.environ, "PYTHONPATH": SRC, "MPLBACKEND": "Agg"}
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if sigint_ignored else None
    try:
        proc = subprocess.Popen([sys.executable, "-m", "liveteach.cli", "study", "answer",
                                 str(folder), *argv], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    lines = []
    for _ in range(3):
        line = proc.stdout.readline()
        lines.append(line)
        if "open http" in line:
            return proc, line.split("open ", 1)[1].strip(), lines
    proc.kill()
    pytest.fail(f"the command printed no URL: {lines} {proc.stderr.read()}")


# ---------------------------------------------------------------------- the form's rules
def test_parse_form_names_every_bad_field():
    fields = {rating_field(k): [str(v)] for k, v in RATINGS.items()}
    answers, errors = parse_form(fields, weighted=False)
    assert errors == {} and answers == {"ratings": RATINGS}
    bad = {**fields, rating_field("physical"): ["130"], rating_field("effort"): [""],
           rating_field("temporal"): ["52"], "extra": ["1"]}
    del bad[rating_field("mental")]
    answers, errors = parse_form(bad, weighted=False)
    assert answers is None
    assert errors == {
        "": "unknown field 'extra' in the form: reload the page",
        "rating_mental": "mental (Mental demand) is missing: give a whole number from 0 to 100 "
                         "in steps of 5",
        "rating_physical": "physical (Physical demand) = 130 is out of range: give a whole "
                           "number from 0 to 100 in steps of 5",
        "rating_temporal": "temporal (Temporal demand) = 52 is not on the scale's marks: give a "
                           "whole number from 0 to 100 in steps of 5",
        "rating_effort": "effort (Effort) is missing: give a whole number from 0 to 100 in "
                         "steps of 5"}
    # weighted: every pair needed, each one of its two subscales; a field given twice is refused
    choices = {pair_field(a, b): [a] for a, b in tlx.PAIRS}
    answers, errors = parse_form({**fields, **choices}, weighted=True)
    assert errors == {} and tlx.TLXAnswer.from_dict(answers).weights == dict(
        zip(tlx.SUBSCALES, [5, 4, 3, 2, 1, 0]))
    answers, errors = parse_form({**fields, **choices, "pair_mental_physical": ["effort"],
                                  rating_field("mental"): ["50", "60"]}, weighted=True)
    del choices["pair_effort_frustration"]
    assert errors == {"rating_mental": "field 'rating_mental' is given 2 times: give it once",
                      "pair_mental_physical": "pair mental/physical: the choice 'effort' is not "
                                              "one of mental, physical"}
    _, errors = parse_form({**fields, **choices}, weighted=True)
    assert list(errors) == ["pair_effort_frustration"] and "is missing" in errors[
        "pair_effort_frustration"]
    _, errors = parse_form({**fields, **choices}, weighted=False)  # pairs on an unweighted page
    assert "unknown field 'pair_" in errors[""]


def test_options_are_checked_before_anything_is_bound(tmp_path, capsys):
    with pytest.raises(StudyWebError, match="questionnaire host '0.0.0.0' is reachable from "
                                            "other machines: give a token"):
        QuestionnaireServer(tmp_path, "P01", host="0.0.0.0")
    with pytest.raises(StudyWebError, match="token: give 16 or more"):
        QuestionnaireServer(tmp_path, "P01", token="short")
    with pytest.raises(StudyWebError, match="--all .* --again"):
        QuestionnaireServer(tmp_path, "P01", all_conditions=True, again=True)
    with pytest.raises(study.StudyError, match="nope is not a folder"):
        QuestionnaireServer(tmp_path / "nope", "P01")
    import socket
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(StudyWebError, match=f"--host 127.0.0.1 --port {port}: cannot listen "
                                                f"there .*give another --port"):
            QuestionnaireServer(tmp_path, "P01", port=port)
    cond = study.condition_order("P01")[0]
    study.record_answer(tmp_path, "P01", cond, {"ratings": RATINGS})
    with pytest.raises(study.AlreadyAnsweredError, match="--again"):
        QuestionnaireServer(tmp_path, "P01", condition=cond)
    # the command: one line each, no server started
    assert main(["study", "answer", str(tmp_path), "--participant", "P01", "--browser",
                 "--condition", cond]) == 2
    err = capsys.readouterr().err
    assert "P01 already answered" in err and err.count("\n") == 1
    assert main(["study", "answer", str(tmp_path), "--participant", "P01", "--host",
                 "0.0.0.0"]) == 2
    assert "--host is an option of the browser questionnaire: add --browser" in \
        capsys.readouterr().err
    assert main(["study", "answer", "--participant", "P01"]) == 2
    assert "give the session folder" in capsys.readouterr().err


# ---------------------------------------------------------------------- direct requests
def test_direct_requests_token_nonce_and_bad_answers(tmp_path):
    token = new_token()
    cond = study.condition_order("P02")[0]
    with QuestionnaireServer(tmp_path, "P02", token=token) as srv:
        base = f"http://127.0.0.1:{srv.port}/"
        assert srv.url == f"{base}?token={token}"
        # the token: missing, wrong, in a wrong cookie -> 403 and no page; right -> the cookie
        for cookie, query in ((None, ""), (None, "?token=" + "x" * 32), ("y" * 32, "")):
            status, body, _ = _request(base + query, cookie=cookie)
            assert status == 403 and "nonce" not in body
        status, page, headers = _request(srv.url)
        assert status == 200 and f"<b id=condition>{cond}</b>" in page
        assert headers["Set-Cookie"] == (f"{TOKEN_COOKIE}={token}; Path=/; HttpOnly; "
                                         f"SameSite=Strict")
        assert _request(base, cookie=token)[0] == 200
        status, _, _ = _request(base, cookie=token, headers={"Host": f"evil.example:{srv.port}"})
        assert status == 403  # a loopback server answers only to a loopback name
        nonce = _nonce(page)
        # a POST without the token is refused and stores nothing
        assert _request(base, _form(nonce, cond, RATINGS))[0] == 403
        # out of range: 400, the subscale named, what was typed kept, nothing stored
        status, page, _ = _request(base, _form(nonce, cond, {**RATINGS, "physical": 130}),
                                   cookie=token)
        assert status == 400
        assert "physical (Physical demand) = 130 is out of range" in page
        assert "name=rating_physical min=0 max=100 step=5 inputmode=numeric value='130'" in page
        assert "name=rating_mental min=0 max=100 step=5 inputmode=numeric value='70'" in page
        status, page, _ = _request(base, _form(nonce, cond, {**RATINGS, "effort": ""}),
                                   cookie=token)
        assert status == 400 and "effort (Effort) is missing" in page
        status, page, _ = _request(base, _form(nonce, cond, {**RATINGS, "mental": -5}),
                                   cookie=token)
        assert status == 400 and "mental (Mental demand) = -5 is out of range" in page
        status, page, _ = _request(base, _form(nonce, cond, RATINGS, note="x"), cookie=token)
        assert status == 400 and "unknown field &#x27;note&#x27;" in page
        # a form from no page of ours: 403, but refilled with a fresh nonce (nothing lost)
        status, page, _ = _request(base, _form("forged", cond, RATINGS), cookie=token)
        assert status == 403 and "value='55'" in page and _nonce(page) != "forged"
        # a POST from another site
        status, _, _ = _request(base, _form(nonce, cond, RATINGS), cookie=token,
                                headers={"Origin": "http://evil.example"})
        assert status == 403
        assert _answer_files(tmp_path, "P02") == [] and not srv.done.is_set()
        # finally a good one: stored, the thank-you shows it, the server is done
        status, page, _ = _request(base, _form(nonce, cond, RATINGS), cookie=token)
        assert status == 200 and "Stored, thank you" in page and "raw TLX 40.8" in page
        assert srv.wait(timeout=5)
        assert srv.refused[:4] == ["token", "token", "token", "host 'evil.example:%d'" % srv.port]
    rec = json.loads((tmp_path / "study" / "P02" / f"{cond}-1.json").read_text())
    assert rec["ratings"] == RATINGS and rec["source"] == "browser" and rec["choices"] is None
    assert rec["raw_tlx"] == pytest.approx(sum(RATINGS.values()) / 6)


# ---------------------------------------------------------------------- in the browser
def test_browser_weighted_through_the_command(tmp_path, browser):
    """``liveteach study answer FOLDER --browser --weighted`` in a subprocess, answered by
    typing into the page: the record holds the numbers typed and the choices clicked, and the
    command exits 0 after the thank-you page."""
    from selenium.webdriver.common.by import By
    proc, url, _ = _start_cli(tmp_path, "--participant", "P05", "--browser", "--weighted")
    try:
        assert url.startswith("http://127.0.0.1:") and "token" not in url
        browser.get(url)
        cond = study.condition_order("P05")[0]
        assert _by_id(browser, "condition").text == cond
        _type_ratings(browser, RATINGS)
        pairs = study.pair_order("P05", cond)
        # choose the subscale that comes later on the form: weights 0, 1, 2, 3, 4, 5
        shown = [el.get_attribute("name") for el in
                 browser.find_elements(By.CSS_SELECTOR, "input[type=radio]")][::2]
        assert shown == [pair_field(a, b) for a, b in pairs]  # the participant's card order
        for a, b in pairs:
            later = max(a, b, key=tlx.SUBSCALES.index)
            browser.find_element(By.ID, f"{pair_field(a, b)}_{later}").click()
        _submit_and_wait(browser, "stored")
        assert {k: int(browser.find_element(By.ID, f"stored_{k}").text)
                for k in tlx.SUBSCALES} == RATINGS
        out, err = proc.communicate(timeout=15)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    path = tmp_path / "study" / "P05" / f"{cond}-1.json"
    assert f"stored in {path}" in out and f"next for P05: {study.condition_order('P05')[1]}" in out
    rec = json.loads(path.read_text())
    assert rec["ratings"] == RATINGS and rec["source"] == "browser"
    assert [rec["weights"][k] for k in tlx.SUBSCALES] == [0, 1, 2, 3, 4, 5]
    assert rec["weighted_tlx"] == pytest.approx(sum(w * RATINGS[k] for w, k in
                                                    enumerate(tlx.SUBSCALES)) / 15)


def test_browser_out_of_range_refused_kept_then_stored_then_next(tmp_path, browser):
    """Token on the loopback (the explicit option): the page without it is refused; with it the
    cookie is HttpOnly and SameSite=Strict. 130 typed is refused naming the subscale, every
    value stays as typed, nothing is stored; corrected, it is stored; --all serves the next
    condition; the first condition's form sent again is refused by the AlreadyAnswered rule."""
    from selenium.webdriver.common.by import By
    token = new_token()
    order = study.condition_order("P04")
    with QuestionnaireServer(tmp_path, "P04", token=token, all_conditions=True) as srv:
        browser.delete_all_cookies()
        browser.get(f"http://127.0.0.1:{srv.port}/")
        assert "open the URL the command printed" in browser.find_element(By.TAG_NAME,
                                                                            "body").text
        browser.get(srv.url)
        assert _by_id(browser, "condition").text == order[0]
        cookie = browser.get_cookie(TOKEN_COOKIE)
        assert cookie["value"] == token and cookie["httpOnly"] and cookie["sameSite"] == "Strict"
        _type_ratings(browser, {**RATINGS, "physical": 130})
        _submit_and_wait(browser, "errors")
        assert ("physical (Physical demand) = 130 is out of range"
                in browser.find_element(By.ID, "rating_physical_error").text)
        assert {k: browser.find_element(By.ID, rating_field(k)).get_attribute("value")
                for k in tlx.SUBSCALES} == {**{k: str(v) for k, v in RATINGS.items()},
                                            "physical": "130"}
        assert _answer_files(tmp_path, "P04") == []
        first_nonce = browser.find_element(By.NAME, "nonce").get_attribute("value")
        _type_ratings(browser, {"physical": RATINGS["physical"]})
        _submit_and_wait(browser, "stored")
        assert _answer_files(tmp_path, "P04") == [f"{order[0]}-1.json"]
        assert not srv.done.is_set()  # --all: two conditions to go
        browser.find_element(By.ID, "next").click()
        assert _by_id(browser, "condition").text == order[1]
        # the first condition's form again (a resubmit): the AlreadyAnswered rule, nothing lost
        stored = (tmp_path / "study" / "P04" / f"{order[0]}-1.json").read_bytes()
        status, page, _ = _request(f"http://127.0.0.1:{srv.port}/",
                                   _form(first_nonce, order[0], {**RATINGS, "mental": 10}),
                                   cookie=token)
        assert status == 409 and f"P04 already answered {order[0]}" in page
        assert "<td>rating_mental</td><td>10</td>" in page  # what the form held, shown
        # the second condition answered in the terminal meanwhile: the page's submit is refused
        study.record_answer(tmp_path, "P04", order[1], {"ratings": RATINGS})
        _type_ratings(browser, RATINGS)
        _submit_and_wait(browser, "message")
        assert f"P04 already answered {order[1]}" in browser.find_element(By.ID, "message").text
    assert (tmp_path / "study" / "P04" / f"{order[0]}-1.json").read_bytes() == stored
    assert study.answered(tmp_path, "P04") == {order[0]: [1], order[1]: [1], order[2]: []}
    rec = json.loads((tmp_path / "study" / "P04" / f"{order[0]}-1.json").read_text())
    assert rec["ratings"] == RATINGS and rec["source"] == "browser"


# ---------------------------------------------------------------------- Ctrl+C
def test_cli_non_loopback_gets_a_token_and_ctrl_c_stores_nothing(tmp_path):
    """--host other than the loopback names (127.0.0.2 here: reachable only from this machine
    all the same) gets a fresh token in the printed URL; Ctrl+C stops with exit code 130 and a
    line saying nothing was stored."""
    proc, url, _ = _start_cli(tmp_path, "--participant", "P06", "--browser", "--host",
                              "127.0.0.2")
    try:
        m = re.fullmatch(r"http://127\.0\.0\.2:(\d+)/\?token=([A-Za-z0-9_-]{32})", url)
        assert m, url
        assert _request(f"http://127.0.0.2:{m.group(1)}/")[0] == 403
        assert _request(url)[0] == 200
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=15)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert out.endswith("interrupted: nothing was stored\n") and "Traceback" not in err
    assert _answer_files(tmp_path, "P06") == []


def test_ctrl_c_the_moment_the_url_is_printed_and_with_sigint_ignored(tmp_path):
    """SIGINT as soon as the URL line is read (before any request: the main thread is between
    printing and waiting), and SIGINT to a command started with SIGINT ignored: both stop at
    once with exit code 130 and the one line, no traceback, nothing stored."""
    for pid, ignored in (("P07", False), ("P08", True)):
        proc, url, _ = _start_cli(tmp_path, "--participant", pid, "--browser",
                                  sigint_ignored=ignored)
        try:
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=10)
        finally:
            proc.kill()
        assert proc.returncode == 130, (pid, err)
        assert out.endswith("interrupted: nothing was stored\n") and "Traceback" not in err
        assert _answer_files(tmp_path, pid) == []


def test_stop_ends_the_wait_and_close_releases_the_port(tmp_path):
    """stop() (what the command's SIGINT handler calls) makes wait() return False within a
    slice; close() after it, and close() of a server never started, return at once."""
    import socket
    import threading
    import time
    with QuestionnaireServer(tmp_path, "P09") as srv:
        assert _request(f"http://127.0.0.1:{srv.port}/")[0] == 200
        threading.Timer(0.2, srv.stop).start()
        t0 = time.monotonic()
        assert srv.wait(timeout=5) is False and srv.stopped and not srv.done.is_set()
        assert 0.2 <= time.monotonic() - t0 < 1.0
        port = srv.port
    with socket.socket() as s:  # nothing listens there any more (SO_REUSEADDR: the served
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # connection's TIME_WAIT)
        s.bind(("127.0.0.1", port))
        s.listen()
    t0 = time.monotonic()
    QuestionnaireServer(tmp_path, "P09").close()
    assert time.monotonic() - t0 < 1.0


def test_all_conditions_in_turn_then_done(tmp_path):
    """--all: after each stored answer the page serves the next unanswered condition in the
    participant's order; the server is done after the third."""
    order = study.condition_order("P03")
    stored = []
    with QuestionnaireServer(tmp_path, "P03", all_conditions=True, weighted=True,
                             on_stored=stored.append) as srv:
        base = f"http://127.0.0.1:{srv.port}/"
        choices = {tlx.pair_key(a, b): b for a, b in tlx.PAIRS}
        for i, cond in enumerate(order):
            assert not srv.done.is_set()
            status, page, _ = _request(base)
            assert status == 200 and f"condition {i + 1} of 3: <b id=condition>{cond}" in page
            status, page, _ = _request(base, _form(_nonce(page), cond, RATINGS, choices))
            assert status == 200 and "Stored, thank you" in page
        assert "P03 has answered all three conditions" in page and srv.wait(timeout=5)
    assert stored == [tmp_path / "study" / "P03" / f"{c}-1.json" for c in order]
    recs = [json.loads(p.read_text()) for p in stored]
    assert [r["position"] for r in recs] == [1, 2, 3]
    assert all(r["weights"] == dict(zip(tlx.SUBSCALES, range(6))) for r in recs)
