"""The workload study of the teleoperation paper's Fig. 5, with people: protocol and records.

Every participant runs the paper's three conditions (:data:`CONDITIONS`) on the modified
peg-in-hole task, within subject, each followed by the NASA-TLX questionnaire
(:mod:`liveteach.models.tlx`); ``fig5.png`` shows the answers per condition and subscale.

Participants
    Known by a code only, never a name (:func:`check_participant`): up to three letters and a
    number, ``P07``, ``S12`` or ``7`` (letters are upper-cased: ``p07`` is ``P07``). A word
    without a number (``Anna``) is refused; nothing else about a name can be checked, so the
    person running the study keeps the list that maps codes to people, outside liveteach.
Order of the conditions (:func:`condition_order`)
    Counterbalanced over participant numbers with a Williams design: the six orders of the three
    conditions, which are the two 3 x 3 Latin squares (the cyclic one and its mirror). The
    participants numbered 1-6 get the six orders, 7-12 again, and so on; within each block of six
    the first three numbers get one square's rows and the next three the other's, the square and
    its rows shuffled with a seed (the study's seed, the id's letters, the block). So the
    participants 1-3, 4-6, ... see each condition once in each position, and 1-6, 7-12, ... see
    each condition directly after each other one twice (first-order carry-over balanced). The
    order is recorded (``order.json``) at its first use and the record wins afterwards.
Records (in a session folder ``FOLDER``)
    ``FOLDER/study/<participant>/order.json`` and one file per answer,
    ``FOLDER/study/<participant>/<condition>-<attempt>.json`` (:func:`record_answer`): the
    answer (:meth:`liveteach.models.tlx.TLXAnswer.to_dict`), the participant, condition,
    attempt, position in the order, the time (UTC) and where it was answered. A file is never
    overwritten (created under a temporary name and hard-linked to its final name, which fails if
    that exists): a second answer to the same condition is refused unless asked for as a new
    attempt (``again=True``), stored beside the first; the figure uses each participant's latest
    attempt per condition.

A browser form writes the same records: it calls :func:`record_answer` with the dict it collected
(``{"ratings": {...}, "choices": {...}}``), validated exactly as the terminal's answers are.
"""
from __future__ import annotations

import errno
import json
import os
import random
import re
import time
from pathlib import Path
from typing import Any, Callable, Mapping, TextIO

from liveteach.models import tlx
from liveteach.storage.files import json_bytes

#: The paper's three conditions (Fig. 5), keys as in the peg-in-hole run's ``workload``.
CONDITIONS: tuple[str, ...] = ("shared_teleoperation", "incremental_no_coupling",
                               "incremental_coupling")
CONDITION_INFO = {
    "shared_teleoperation": "shared teleoperation without incremental learning (DAD and "
                            "kinesthetic coupling; you correct the blocked hole in every cycle)",
    "incremental_no_coupling": "incremental learning without kinesthetic coupling (the agent "
                               "learns your correction; the handle gives no hint of its motion)",
    "incremental_coupling": "incremental learning with kinesthetic coupling (the paper's "
                            "approach: the agent learns your correction and you feel its "
                            "intended motion in the handle)",
}
ORDER_SCHEME = "williams-3"
ANSWER_FORMAT, ORDER_FORMAT, FORMAT_VERSION = "liveteach-tlx-answer", "liveteach-study-order", 1
#: A participant id: up to three letters and a number of up to four digits, 1 or more.
PARTICIPANT_PATTERN = re.compile(r"([A-Z]{0,3})([0-9]{1,4})")


class StudyError(ValueError):
    """Bad input to the study (a participant id, a condition, a folder, a record): one line."""


class AlreadyAnsweredError(StudyError):
    """The participant already answered this condition (and no new attempt was asked for)."""


# ---------------------------------------------------------------------- participants, order
def check_participant(participant: str) -> str:
    """The participant id, upper-cased, or :class:`StudyError` (a name, an empty id, ...)."""
    if not isinstance(participant, str):
        raise StudyError(f"participant id must be a string such as P07, not "
                         f"{type(participant).__name__}")
    pid = participant.strip().upper()
    m = PARTICIPANT_PATTERN.fullmatch(pid)
    if not m or int(m.group(2)) < 1:
        looks = (" looks like a name" if re.fullmatch(r"[A-Za-z][A-Za-z .'-]*", participant.strip())
                 else " is not a participant code")
        raise StudyError(f"participant id {participant!r}{looks}: use a code of up to three "
                         f"letters and a number from 1, such as P07 (no names are stored)")
    return pid


def participant_number(participant: str) -> int:
    """The number of a participant id (``"P07"`` -> 7)."""
    return int(PARTICIPANT_PATTERN.fullmatch(check_participant(participant)).group(2))


def _shuffle(items: list, rng: random.Random) -> list:
    """Fisher-Yates on ``rng.random()`` (whose sequence for a seed Python keeps stable across
    versions; ``random.shuffle``'s algorithm is not promised to stay)."""
    items = list(items)
    for i in range(len(items) - 1, 0, -1):
        j = int(rng.random() * (i + 1))
        items[i], items[j] = items[j], items[i]
    return items


def _squares(conditions) -> tuple[list[tuple], list[tuple]]:
    """The two Latin squares of three conditions: the cyclic rows and their mirror images."""
    a = list(conditions)
    cyclic = [tuple(a[(i + k) % 3] for k in range(3)) for i in range(3)]
    return cyclic, [tuple(reversed(r)) for r in cyclic]


def condition_order(participant: str, seed: int = 0,
                    conditions: tuple[str, ...] = CONDITIONS) -> tuple[str, ...]:
    """The order of the three conditions for ``participant`` (Williams design, see the module).

    Deterministic in (seed, the id's letters, its number); the participants numbered
    6b + 1 ... 6b + 6 together get all six orders.
    """
    pid = check_participant(participant)
    letters, number = PARTICIPANT_PATTERN.fullmatch(pid).groups()
    block, pos = divmod(int(number) - 1, 6)
    rng = random.Random(f"liveteach-study/{int(seed)}/{letters}/{block}")
    first, second = _squares(conditions)
    if rng.random() < 0.5:
        first, second = second, first
    rows = _shuffle(first, rng) + _shuffle(second, rng)
    return rows[pos]


def pair_order(participant: str, condition: str) -> list[tuple[str, str]]:
    """The 15 pairs of the weighted TLX in the order and with the sides the terminal asks them
    for this participant and condition: shuffled (seeded by both), as the NASA form shuffles its
    cards, so that no subscale is always asked first or always on the left."""
    rng = random.Random(f"liveteach-tlx-pairs/{check_participant(participant)}/{condition}")
    pairs = _shuffle(list(tlx.PAIRS), rng)
    return [(b, a) if rng.random() < 0.5 else (a, b) for a, b in pairs]


# ---------------------------------------------------------------------- records
def _check_condition(condition: str) -> str:
    if condition not in CONDITIONS:
        raise StudyError(f"condition {condition!r} is not one of {', '.join(CONDITIONS)}")
    return condition


def _check_folder(folder) -> Path:
    folder = Path(folder)
    if not folder.is_dir():
        raise StudyError(f"{folder} is not a folder: give the session folder the study's "
                         f"answers go with (it must exist)")
    return folder


def participant_dir(folder, participant: str) -> Path:
    """``FOLDER/study/<participant>``, where the participant's records are."""
    return Path(folder) / "study" / check_participant(participant)


def _utc(now: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(now))


def create_new_file(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` only if ``path`` does not exist (:class:`FileExistsError`
    otherwise), never leaving a partial file under that name.

    Written and fsynced under a temporary name in the same folder, then hard-linked to ``path``
    (``link`` fails on an existing name, where ``rename`` would replace it). On a filesystem
    without hard links the file is created exclusively (``open(path, "xb")``).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, path)
        except FileExistsError:
            raise
        except OSError as e:
            if e.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK):
                raise
            with open(path, "xb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
    finally:
        os.unlink(tmp)
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
    return path


def _read_json(path: Path, fmt: str) -> dict:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise StudyError(f"{path}: cannot read it as JSON ({e})") from None
    if not isinstance(d, dict) or d.get("format") != fmt:
        raise StudyError(f"{path}: not a {fmt} record")
    if d.get("format_version") != FORMAT_VERSION:
        raise StudyError(f"{path}: format_version {d.get('format_version')!r}, this liveteach "
                         f"reads {FORMAT_VERSION}")
    return d


def recorded_order(folder, participant: str) -> tuple[str, ...] | None:
    """The order recorded for the participant in ``folder``, or None if none is."""
    path = participant_dir(folder, participant) / "order.json"
    if not path.exists():
        return None
    d = _read_json(path, ORDER_FORMAT)
    order = d.get("order")
    if not isinstance(order, list) or sorted(order) != sorted(CONDITIONS):
        raise StudyError(f"{path}: 'order' must list each of {', '.join(CONDITIONS)} once")
    return tuple(order)


def record_order(folder, participant: str, seed: int = 0,
                 now: Callable[[], float] = time.time) -> tuple[tuple[str, ...], bool]:
    """The participant's order, recorded in ``FOLDER/study/<participant>/order.json`` if it is
    not yet; returns (order, whether it was already recorded). A recorded order is kept as it
    is, whatever ``seed`` is now."""
    folder = _check_folder(folder)
    pid = check_participant(participant)
    old = recorded_order(folder, pid)
    if old is not None:
        return old, True
    order = condition_order(pid, seed)
    d = participant_dir(folder, pid)
    d.mkdir(parents=True, exist_ok=True)
    rec = {"format": ORDER_FORMAT, "format_version": FORMAT_VERSION, "participant": pid,
           "order": list(order), "scheme": ORDER_SCHEME, "seed": int(seed),
           "participant_number": participant_number(pid), "recorded_utc": _utc(now())}
    try:
        create_new_file(d / "order.json", json_bytes(rec))
    except FileExistsError:  # recorded meanwhile by another process: that one wins
        return recorded_order(folder, pid), True
    return order, False


def _attempts(pdir: Path, condition: str) -> list[int]:
    out = []
    for p in pdir.glob(f"{condition}-*.json"):
        tail = p.stem[len(condition) + 1:]
        if tail.isdigit():
            out.append(int(tail))
    return sorted(out)


def answered(folder, participant: str) -> dict[str, list[int]]:
    """Condition -> the attempts stored for the participant (empty list: not answered)."""
    pdir = participant_dir(folder, participant)
    return {c: _attempts(pdir, c) for c in CONDITIONS}


def next_condition(folder, participant: str, seed: int = 0) -> str | None:
    """The first condition of the participant's order without an answer, or None."""
    order = recorded_order(folder, participant) or condition_order(participant, seed)
    done = answered(folder, participant)
    return next((c for c in order if not done[c]), None)


def record_answer(folder, participant: str, condition: str, answers: Mapping[str, Any], *,
                  source: str = "terminal", again: bool = False, seed: int = 0,
                  now: Callable[[], float] = time.time) -> Path:
    """Validate and store one answer; returns the path of its record.

    Parameters
    ----------
    folder : the session folder (must exist)
    participant : the participant's code (:func:`check_participant`)
    condition : one of :data:`CONDITIONS`
    answers : ``{"ratings": {subscale: 0-100 in steps of 5}, "choices": {"a/b": a or b}}``
        (choices optional), as :meth:`liveteach.models.tlx.TLXAnswer.from_dict` reads it;
        :class:`liveteach.models.tlx.TLXError` (nothing stored) if it is not valid.
    source : where it was answered ("terminal", "browser", ...), recorded
    again : store a new attempt if the condition was answered before (otherwise
        :class:`AlreadyAnsweredError`); earlier attempts stay as they are
    seed : the study's seed, for the order if none is recorded yet
    """
    folder = _check_folder(folder)
    pid = check_participant(participant)
    _check_condition(condition)
    answer = tlx.TLXAnswer.from_dict(answers)  # validated before anything is written
    order, _ = record_order(folder, pid, seed, now=now)
    pdir = participant_dir(folder, pid)
    previous = _attempts(pdir, condition)
    if previous and not again:
        raise AlreadyAnsweredError(
            f"{pid} already answered {condition} ({pdir / f'{condition}-{previous[-1]}.json'}); "
            f"to store a new attempt beside it, ask for one (--again); nothing is overwritten")
    attempt = (previous[-1] if previous else 0) + 1
    while True:
        rec = {"format": ANSWER_FORMAT, "format_version": FORMAT_VERSION, "participant": pid,
               "condition": condition, "attempt": attempt,
               "position": order.index(condition) + 1, "order": list(order),
               "answered_utc": _utc(now()), "source": str(source), **answer.to_dict()}
        try:
            return create_new_file(pdir / f"{condition}-{attempt}.json", json_bytes(rec))
        except FileExistsError:  # another process stored this attempt meanwhile
            if not again:
                raise AlreadyAnsweredError(f"{pid} already answered {condition} (just now, "
                                           f"elsewhere); nothing is overwritten") from None
            attempt += 1


def load_answers(folder) -> list[dict]:
    """Every answer record under ``FOLDER/study``, validated again (a record that does not
    validate is a :class:`StudyError` naming its file), sorted by participant, condition and
    attempt."""
    root = Path(folder) / "study"
    out = []
    paths = [p for c in CONDITIONS for p in root.glob(f"*/{c}-*.json")
             if p.stem[len(c) + 1:].isdigit()]
    for path in sorted(paths):
        d = _read_json(path, ANSWER_FORMAT)
        try:
            pid = check_participant(d.get("participant", ""))
            _check_condition(d.get("condition"))
            answer = tlx.TLXAnswer.from_dict(d)
        except ValueError as e:
            raise StudyError(f"{path}: {e}") from None
        attempt = path.stem.rsplit("-", 1)[1]
        if (path.parent.name != pid or path.stem != f"{d['condition']}-{attempt}"
                or d.get("attempt") != int(attempt)):
            raise StudyError(f"{path}: holds {pid}'s {d['condition']} attempt "
                             f"{d.get('attempt')!r}, not what its name says")
        out.append({**d, **answer.to_dict(), "participant": pid, "path": str(path)})
    return sorted(out, key=lambda r: (r["participant"], CONDITIONS.index(r["condition"]),
                                      r["attempt"]))


def latest_answers(records: list[dict]) -> list[dict]:
    """Each participant's latest attempt per condition (the records :func:`load_answers`
    returns)."""
    best: dict[tuple[str, str], dict] = {}
    for r in records:
        k = (r["participant"], r["condition"])
        if k not in best or r["attempt"] > best[k]["attempt"]:
            best[k] = r
    return [best[k] for k in sorted(best, key=lambda k: (k[0], CONDITIONS.index(k[1])))]


def scores_by_condition(records: list[dict]) -> dict[str, dict[str, list[float]]]:
    """Condition -> measure -> one value per participant (their latest attempt): the six
    subscales, ``raw_tlx`` and ``weighted_tlx`` (only the answers with comparisons). Conditions
    nobody answered are left out; the order is :data:`CONDITIONS`."""
    out: dict[str, dict[str, list[float]]] = {}
    for r in latest_answers(records):
        m = out.setdefault(r["condition"], {k: [] for k in
                                            (*tlx.SUBSCALES, "raw_tlx", "weighted_tlx")})
        for k in tlx.SUBSCALES:
            m[k].append(float(r["ratings"][k]))
        m["raw_tlx"].append(float(r["raw_tlx"]))
        if r["weighted_tlx"] is not None:
            m["weighted_tlx"].append(float(r["weighted_tlx"]))
    return {c: out[c] for c in CONDITIONS if c in out}


def _is_workload(w) -> bool:
    """Whether ``w`` has the shape of a peg-in-hole run's ``workload``."""
    def number(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool)
    return isinstance(w, dict) and bool(w) and all(
        isinstance(m, dict) and all(isinstance(v, dict) and all(number(v.get(k)) for k in
                                                                 ("mean", "min", "max"))
                                    for v in m.values()) for m in w.values())


def write_figure(folder, out=None) -> Path:
    """Draw ``fig5.png`` from the answers in ``folder`` (default ``FOLDER/study/fig5.png``, next
    to them, so the simulated run's own ``FOLDER/fig5.png`` stays), beside the physical
    measures of ``FOLDER/summary.json``'s ``workload`` if it has them; returns the path."""
    from liveteach.plots import study as splots

    folder = _check_folder(folder)
    records = load_answers(folder)
    if not records:
        raise StudyError(f"{folder / 'study'} holds no answers: record some with "
                         f"'liveteach study answer --folder {folder}'")
    physical = None
    summary = folder / "summary.json"
    if summary.exists():
        try:
            physical = json.loads(summary.read_text(encoding="utf-8")).get("workload")
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError) as e:
            raise StudyError(f"{summary}: cannot read its workload ({e})") from None
        if physical is not None and not _is_workload(physical):
            raise StudyError(f"{summary}: its 'workload' is not a peg-in-hole run's (condition ->"
                             f" measure -> mean, min, max); move the file aside to draw the "
                             f"answers alone")
    n = len({r["participant"] for r in latest_answers(records)})
    path = Path(out) if out is not None else folder / "study" / "fig5.png"
    splots.fig5(path, scores_by_condition(records), n_participants=n, physical=physical)
    return path


# ---------------------------------------------------------------------- the terminal dialogue
def _ask(inp: TextIO, out: TextIO, prompt: str) -> str:
    out.write(prompt)
    out.flush()
    line = inp.readline()
    if not line:
        raise StudyError("the input ended before the questionnaire was complete; nothing was "
                         "stored")
    if not getattr(inp, "isatty", lambda: False)():  # a script: show what it answered
        out.write(line if line.endswith("\n") else line + "\n")
    return line.strip()


def ask_questionnaire(inp: TextIO, out: TextIO, *, weighted: bool = False,
                      pairs: list[tuple[str, str]] | None = None) -> dict:
    """Ask the NASA-TLX in a terminal (or any text streams); returns the answers dict
    (``{"ratings": ..., "choices": ...}``) for :func:`record_answer`.

    Each of the six ratings is asked until it is valid (the validation's one-line message is
    printed, and the question asked again). With ``weighted`` the 15 pairwise comparisons follow,
    in ``pairs`` order and sides (default :data:`liveteach.models.tlx.PAIRS`); a choice is
    ``1`` or ``2`` (or the subscale's key). The input ending early is a :class:`StudyError`.
    """
    out.write(f"NASA-TLX: rate the task you have just done on six scales, from {tlx.LOW} to "
              f"{tlx.HIGH} in steps of {tlx.STEP}.\n")
    ratings = {}
    for i, key in enumerate(tlx.SUBSCALES, 1):
        name, question, low, high = tlx.SUBSCALE_INFO[key]
        out.write(f"\n{i}/{len(tlx.SUBSCALES)} {name}: {question}\n"
                  f"    {tlx.LOW} = {low} ... {tlx.HIGH} = {high}\n")
        while True:
            text = _ask(inp, out, f"    {key} (0-100, steps of 5): ")
            try:
                ratings[key] = tlx.check_rating(key, text)
                break
            except tlx.TLXError as e:
                out.write(f"    {e}\n")
    choices = None
    if weighted:
        pairs = list(tlx.PAIRS) if pairs is None else list(pairs)
        out.write(f"\nWhich of the two contributed more to the workload of this task? "
                  f"({len(pairs)} pairs; answer 1 or 2)\n")
        choices = {}
        for i, (a, b) in enumerate(pairs, 1):
            while True:
                text = _ask(inp, out, f"  {i:2d}/{len(pairs)}  1 = {tlx.subscale_name(a)}   "
                                      f"2 = {tlx.subscale_name(b)}: ")
                pick = {"1": a, "2": b, a: a, b: b}.get(text.lower())
                if pick is not None:
                    choices[tlx.pair_key(a, b)] = pick
                    break
                out.write(f"    answer 1 ({tlx.subscale_name(a)}) or 2 "
                          f"({tlx.subscale_name(b)})\n")
    answers = {"ratings": ratings, **({"choices": choices} if choices is not None else {})}
    a = tlx.TLXAnswer.from_dict(answers)
    out.write(f"\nraw TLX {a.raw:.1f}" + (f", weighted TLX {a.weighted_score:.1f}"
                                          if a.weighted else "") + "\n")
    return answers
