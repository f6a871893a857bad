"""The workload study (``liveteach.scenarios.study``, ``liveteach study``): the order of the
conditions, the records that are never overwritten, the terminal dialogue and the command."""
import io
import json
import os
import subprocess
import sys
from collections import Counter
from itertools import permutations
from pathlib import Path

import pytest

from liveteach.cli import main
from liveteach.models import tlx
from liveteach.scenarios import study

RATINGS = {"mental": 70, "physical": 20, "temporal": 50, "performance": 30, "effort": 60,
           "frustration": 40}
C = study.CONDITIONS


def test_conditions_are_the_peg_in_hole_runs():
    from liveteach.scenarios import peg_in_hole
    assert study.CONDITIONS == tuple(peg_in_hole.CONDITIONS)
    assert set(study.CONDITION_INFO) == set(C)


# ---------------------------------------------------------------------- participants
@pytest.mark.parametrize("pid, code", [("P07", "P07"), ("p07", "P07"), (" S12 ", "S12"),
                                       ("7", "7"), ("SUB123", "SUB123"), ("SUBJ1", None),
                                       ("abc1234", "ABC1234")])
def test_participant_codes(pid, code):
    if code is None:
        with pytest.raises(study.StudyError):
            study.check_participant(pid)
    else:
        assert study.check_participant(pid) == code


@pytest.mark.parametrize("pid, words", [
    ("Anna", "'Anna' looks like a name"), ("John Smith", "'John Smith' looks like a name"),
    ("", "'' is not a participant code"), ("P0", "'P0' is not a participant code"),
    ("P-07", "'P-07' is not a participant code"), ("P12345", "is not a participant code")])
def test_names_and_bad_codes_refused(pid, words):
    with pytest.raises(study.StudyError) as e:
        study.check_participant(pid)
    assert words in str(e.value) and "no names are stored" in str(e.value)
    assert "\n" not in str(e.value)


# ---------------------------------------------------------------------- the order
def _orders(numbers, seed=0, letters="P"):
    return [study.condition_order(f"{letters}{n:02d}", seed) for n in numbers]


@pytest.mark.parametrize("seed", [0, 1, 7])
@pytest.mark.parametrize("letters", ["P", ""])
def test_order_is_a_williams_design_over_participant_numbers(seed, letters):
    for block in range(3):
        six = _orders(range(6 * block + 1, 6 * block + 7), seed, letters)
        assert sorted(six) == sorted(permutations(C))  # every order once
        for three in (six[:3], six[3:]):  # a Latin square: each condition once per position
            for pos in range(3):
                assert sorted(o[pos] for o in three) == sorted(C)
        pairs = Counter((o[i], o[i + 1]) for o in six for i in range(2))
        assert set(pairs.values()) == {2} and len(pairs) == 6  # each carry-over twice


def test_order_is_seeded_and_recorded_order_pinned():
    assert _orders(range(1, 7)) == _orders(range(1, 7))
    assert study.condition_order("p03") == study.condition_order("P03")
    assert len({tuple(_orders(range(1, 7), s)) for s in range(6)}) > 1  # the seed shuffles
    # seed 0, P01-P06: pinned (orders in recorded folders stay the truth; this guards the scheme)
    sh, nc, co = C
    assert _orders(range(1, 7)) == [(sh, nc, co), (co, sh, nc), (nc, co, sh),
                                    (co, nc, sh), (sh, co, nc), (nc, sh, co)]


def test_pair_order_shuffles_the_cards_and_keeps_every_pair():
    p = study.pair_order("P07", "incremental_coupling")
    assert sorted(tlx.pair_key(a, b) for a, b in p) == sorted(f"{a}/{b}" for a, b in tlx.PAIRS)
    assert p == study.pair_order("p07", "incremental_coupling")
    assert p != list(tlx.PAIRS)
    assert p != study.pair_order("P07", "shared_teleoperation")


# ---------------------------------------------------------------------- records
def test_record_answer_writes_the_record(tmp_path):
    t = 1_800_000_000.0
    path = study.record_answer(tmp_path, "p02", "incremental_coupling", {"ratings": RATINGS},
                               now=lambda: t)
    assert path == tmp_path / "study" / "P02" / "incremental_coupling-1.json"
    rec = json.loads(path.read_text())
    order = study.condition_order("P02")
    assert rec == {"format": "liveteach-tlx-answer", "format_version": 1, "participant": "P02",
                   "condition": "incremental_coupling", "attempt": 1,
                   "position": order.index("incremental_coupling") + 1, "order": list(order),
                   "answered_utc": "2027-01-15T08:00:00Z", "source": "terminal",
                   "ratings": RATINGS, "choices": None, "weights": None, "raw_tlx": 45.0,
                   "weighted_tlx": None}
    o = json.loads((tmp_path / "study" / "P02" / "order.json").read_text())
    assert o["order"] == list(order) and o["scheme"] == "williams-3" and o["seed"] == 0
    assert sorted(p.name for p in path.parent.iterdir()) == ["incremental_coupling-1.json",
                                                             "order.json"]  # no temporary left


def test_a_second_answer_is_refused_or_a_new_attempt_nothing_lost(tmp_path):
    first = study.record_answer(tmp_path, "P01", C[0], {"ratings": RATINGS})
    before = first.read_bytes()
    with pytest.raises(study.AlreadyAnsweredError, match="P01 already answered "
                                                         "shared_teleoperation .*--again"):
        study.record_answer(tmp_path, "P01", C[0], {"ratings": {**RATINGS, "effort": 5}})
    assert first.read_bytes() == before
    second = study.record_answer(tmp_path, "P01", C[0], {"ratings": {**RATINGS, "effort": 5}},
                                 again=True, source="browser")
    assert second.name == "shared_teleoperation-2.json" and first.read_bytes() == before
    recs = study.load_answers(tmp_path)
    assert [(r["attempt"], r["ratings"]["effort"], r["source"]) for r in recs] == [
        (1, 60, "terminal"), (2, 5, "browser")]
    (first.parent / "notes-1.json").write_text("{}")  # not an answer's name: not read
    assert len(study.load_answers(tmp_path)) == 2
    (latest,) = study.latest_answers(recs)
    assert latest["attempt"] == 2
    assert study.answered(tmp_path, "P01") == {C[0]: [1, 2], C[1]: [], C[2]: []}


def test_a_bad_answer_stores_nothing(tmp_path):
    with pytest.raises(tlx.TLXError, match=r"^frustration \(Frustration\) = 101 is out of "
                                           r"range"):
        study.record_answer(tmp_path, "P01", C[0], {"ratings": {**RATINGS, "frustration": 101}})
    assert not (tmp_path / "study").exists()
    with pytest.raises(study.StudyError, match="condition 'teleop' is not one of"):
        study.record_answer(tmp_path, "P01", "teleop", {"ratings": RATINGS})
    with pytest.raises(study.StudyError, match="is not a folder"):
        study.record_answer(tmp_path / "nope", "P01", C[0], {"ratings": RATINGS})
    with pytest.raises(study.StudyError, match="looks like a name"):
        study.record_answer(tmp_path, "Maria", C[0], {"ratings": RATINGS})
    assert not (tmp_path / "study").exists()


def test_a_browser_form_writes_the_same_record(tmp_path):
    """Form fields arrive as strings; the record holds the same ints as the terminal's."""
    choices = {f"{a}/{b}": a for a, b in tlx.PAIRS}
    form = {"ratings": {k: str(v) for k, v in RATINGS.items()}, "choices": choices}
    p1 = study.record_answer(tmp_path, "P03", C[1], form, source="browser")
    p2 = study.record_answer(tmp_path, "P04", C[1], {"ratings": RATINGS, "choices": choices})
    r1, r2 = json.loads(p1.read_text()), json.loads(p2.read_text())
    for k in ("ratings", "choices", "weights", "raw_tlx", "weighted_tlx"):
        assert r1[k] == r2[k]
    assert r1["weighted_tlx"] == pytest.approx(700 / 15)


def test_the_recorded_order_wins(tmp_path):
    order, old = study.record_order(tmp_path, "P05", seed=0)
    assert not old and order == study.condition_order("P05", 0)
    again, old = study.record_order(tmp_path, "P05", seed=3)
    assert old and again == order
    path = study.record_answer(tmp_path, "P05", C[2], {"ratings": RATINGS}, seed=3)
    assert json.loads(path.read_text())["order"] == list(order)
    assert study.next_condition(tmp_path, "P05") == next(c for c in order if c != C[2])


def test_create_new_file_never_replaces(tmp_path):
    p = tmp_path / "a.json"
    study.create_new_file(p, b"one")
    with pytest.raises(FileExistsError):
        study.create_new_file(p, b"two")
    assert p.read_bytes() == b"one" and os.listdir(tmp_path) == ["a.json"]


def test_a_tampered_record_is_refused_naming_the_file(tmp_path):
    path = study.record_answer(tmp_path, "P01", C[0], {"ratings": RATINGS})
    rec = json.loads(path.read_text())
    rec["ratings"]["effort"] = 120
    path.write_text(json.dumps(rec))
    with pytest.raises(study.StudyError, match=r"shared_teleoperation-1.json: effort "
                                               r"\(Effort\) = 120 is out of range"):
        study.load_answers(tmp_path)
    rec["ratings"]["effort"] = 60
    rec["attempt"] = 2  # says attempt 2 in the file of attempt 1
    path.write_text(json.dumps(rec))
    with pytest.raises(study.StudyError, match="shared_teleoperation-1.json: holds P01's "
                                               "shared_teleoperation attempt 2, not what"):
        study.load_answers(tmp_path)
    path.write_text("{")
    with pytest.raises(study.StudyError, match="cannot read it as JSON"):
        study.load_answers(tmp_path)


def test_scores_by_condition_one_value_per_participant(tmp_path):
    for n, base in ((1, 10), (2, 30), (3, 50)):
        for j, c in enumerate(C):
            r = {k: base + 5 * j for k in tlx.SUBSCALES}
            study.record_answer(tmp_path, f"P{n:02d}", c, {"ratings": r})
    study.record_answer(tmp_path, "P01", C[0], {"ratings": dict.fromkeys(tlx.SUBSCALES, 100)},
                        again=True)  # the latest attempt counts
    s = study.scores_by_condition(study.load_answers(tmp_path))
    assert list(s) == list(C)
    assert s[C[0]]["mental"] == [100.0, 30.0, 50.0]
    assert s[C[2]]["raw_tlx"] == [20.0, 40.0, 60.0]
    assert s[C[1]]["weighted_tlx"] == []


# ---------------------------------------------------------------------- the terminal dialogue
def test_dialogue_asks_again_on_a_bad_answer():
    inp = io.StringIO("70\n105\n\n23\n20\n50\n30\nsixty\n60\n40\n")
    out = io.StringIO()
    answers = study.ask_questionnaire(inp, out)
    assert answers == {"ratings": RATINGS}
    text = out.getvalue()
    assert "physical (Physical demand) = 105 is out of range" in text
    # a scripted input is echoed, so a transcript reads as a terminal session
    assert ("    physical (0-100, steps of 5): 105\n    physical (Physical demand) = 105 is out "
            "of range") in text
    assert "physical (Physical demand) is missing" in text
    assert "physical (Physical demand) = 23 is not on the scale's marks" in text
    assert "effort (Effort) = 'sixty' is not a number" in text
    assert "0 = perfect ... 100 = failure" in text
    assert text.rstrip().endswith("raw TLX 45.0")


def test_dialogue_weighted_in_the_given_order_and_sides():
    pairs = study.pair_order("P07", C[2])
    # choose the subscale earlier in RANKING: tallies mental 5, effort 4, ... physical 0
    ranking = ("mental", "effort", "temporal", "frustration", "performance", "physical")
    picks = ["1" if ranking.index(a) < ranking.index(b) else "2" for a, b in pairs]
    picks[0] = "3\n" + picks[0]  # one bad choice, asked again
    inp = io.StringIO("".join(f"{RATINGS[k]}\n" for k in tlx.SUBSCALES) + "\n".join(picks)
                      + "\n")
    out = io.StringIO()
    answers = study.ask_questionnaire(inp, out, weighted=True, pairs=pairs)
    a = tlx.TLXAnswer.from_dict(answers)
    assert a.weights == {"mental": 5, "effort": 4, "temporal": 3, "frustration": 2,
                         "performance": 1, "physical": 0}
    assert "answer 1 (" in out.getvalue()
    assert out.getvalue().rstrip().endswith(f"weighted TLX {850 / 15:.1f}")


def test_dialogue_input_ending_early_stores_nothing():
    with pytest.raises(study.StudyError, match="input ended before the questionnaire was "
                                               "complete; nothing was stored"):
        study.ask_questionnaire(io.StringIO("50\n50\n"), io.StringIO())


# ---------------------------------------------------------------------- the command
def test_cli_order_prints_and_records(tmp_path, capsys):
    assert main(["study", "order", "--participant", "p02"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "P02: " + " -> ".join(study.condition_order("P02"))
    assert not (tmp_path / "study").exists()
    assert main(["study", "order", "--participant", "P02", "--folder", str(tmp_path)]) == 0
    assert "(recorded in" in capsys.readouterr().out
    assert (tmp_path / "study" / "P02" / "order.json").exists()


def test_cli_refuses_a_name_in_one_line(capsys):
    assert main(["study", "order", "--participant", "Anna"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("liveteach study: error: --participant: participant id 'Anna' looks "
                          "like a name") and err.count("\n") == 1


def test_cli_answer_next_condition_then_refuses_a_second(tmp_path, capsys, monkeypatch):
    order = study.condition_order("P01")
    monkeypatch.setattr(sys, "stdin", io.StringIO("".join(f"{v}\n" for v in RATINGS.values())))
    assert main(["study", "answer", "--participant", "P01", "--folder", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert f"condition 1 of 3: {order[0]}" in out and f"next for P01: {order[1]}" in out
    assert (tmp_path / "study" / "P01" / f"{order[0]}-1.json").exists()
    # answering that condition again is refused before a single question is asked
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    assert main(["study", "answer", "--participant", "P01", "--folder", str(tmp_path),
                 "--condition", order[0]]) == 2
    cap = capsys.readouterr()
    assert "NASA-TLX" not in cap.out
    assert "P01 already answered" in cap.err and "--again" in cap.err
    assert main(["study", "status", str(tmp_path)]) == 0
    assert capsys.readouterr().out.strip() == (f"P01: {order[0]} x1, {order[1]} -, "
                                               f"{order[2]} -")


def test_cli_answer_missing_folder_is_one_line(tmp_path, capsys):
    assert main(["study", "answer", "--participant", "P01", "--folder",
                 str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert "nope is not a folder" in err and err.count("\n") == 1


def test_cli_answer_weighted_with_a_scripted_stdin_in_a_subprocess(tmp_path):
    """The real command, its prompts answered by a script on stdin (a bad answer included)."""
    cond = "incremental_no_coupling"
    pairs = study.pair_order("P09", cond)
    script = ("50\n" * 2 + "150\n" + "50\n" * 4
              + "".join("1\n" if tlx.SUBSCALES.index(a) < tlx.SUBSCALES.index(b) else "2\n"
                        for a, b in pairs))
    src = str(Path(study.__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": src, "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, "-m", "liveteach.cli", "study", "answer",
                        "--participant", "P09", "--condition", cond, "--folder", str(tmp_path),
                        "--weighted"], input=script, capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "temporal (Temporal demand) = 150 is out of range" in r.stdout
    rec = json.loads((tmp_path / "study" / "P09" / f"{cond}-1.json").read_text())
    assert rec["ratings"] == dict.fromkeys(tlx.SUBSCALES, 50)
    assert [rec["weights"][k] for k in tlx.SUBSCALES] == [5, 4, 3, 2, 1, 0]
    assert rec["weighted_tlx"] == 50.0 and rec["source"] == "terminal"


def test_cli_figure(tmp_path, capsys):
    for n in (1, 2):
        for c in C:
            study.record_answer(tmp_path, f"P{n:02d}", c, {"ratings": RATINGS})
    assert main(["study", "figure", str(tmp_path)]) == 0
    assert (tmp_path / "study" / "fig5.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"wrote {tmp_path / 'study' / 'fig5.png'}" in capsys.readouterr().out
    (tmp_path / "summary.json").write_text(json.dumps({"workload": {"x": {"m": 3}}}))
    assert main(["study", "figure", str(tmp_path)]) == 2
    assert "its 'workload' is not a peg-in-hole run's" in capsys.readouterr().err
    (tmp_path / "summary.json").write_text(json.dumps({"workload": None}))  # --no-workload
    assert main(["study", "figure", str(tmp_path)]) == 0
    capsys.readouterr()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["study", "figure", str(empty)]) == 2
    assert "holds no answers" in capsys.readouterr().err


def test_the_readme_commands_run_as_written(tmp_path, monkeypatch, capsys):
    """The commands of the README's "A workload study", on a folder of our own."""
    import shlex
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("## A workload study", 1)[1].split("\n## ", 1)[0]
    block = section.split("```sh\n", 1)[1].split("```", 1)[0]
    lines = [shlex.split(line, comments=True) for line in block.splitlines() if line.strip()]
    assert [a[:3] for a in lines] == [["liveteach", "study", w] for w in
                                      ("order", "answer", "answer", "status", "figure")]
    folder = tmp_path / "peg"
    folder.mkdir()
    for argv in lines:
        argv = [str(folder) if a == "out/peg" else a for a in argv[1:]]
        n = 6 + (15 if "--weighted" in argv else 0)
        monkeypatch.setattr(sys, "stdin", io.StringIO("50\n" * 6 + "1\n" * (n - 6)))
        assert main(argv) == 0, capsys.readouterr().err
    order = study.condition_order("P07")
    assert study.answered(folder, "P07") == {order[0]: [1], order[1]: [1], order[2]: []}
    assert (folder / "study" / "fig5.png").exists()


def test_cli_answer_interrupted_stores_nothing(tmp_path):
    """Ctrl-C during the questionnaire: exit code 130, a line saying so, no answer file."""
    import argparse

    from liveteach.cli import study as cli_study

    class Interrupting(io.StringIO):
        def readline(self, *a):
            if self.tell() >= 6:  # after two answers
                raise KeyboardInterrupt
            return super().readline(*a)

    args = argparse.Namespace(participant="P03", condition=None, folder=str(tmp_path),
                              weighted=False, again=False, seed=0)
    out = io.StringIO()
    assert cli_study.answer(args, Interrupting("50\n50\n50\n"), out) == 130
    assert out.getvalue().endswith("interrupted: nothing was stored\n")
    assert study.answered(tmp_path, "P03") == dict.fromkeys(C, [])
