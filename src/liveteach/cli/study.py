"""``liveteach study``: the workload study of the teleoperation paper's Fig. 5 with people (the
order of the conditions, the NASA-TLX questionnaire in the terminal or the browser, the
figure)."""
from __future__ import annotations

import argparse
import signal
import sys
import threading


def register(subparsers) -> None:
    """Add ``study`` and its subcommands ``order``, ``answer``, ``status``, ``figure``."""
    from liveteach.scenarios.study import CONDITIONS
    p = subparsers.add_parser(
        "study", help="the workload study with people: condition order, NASA-TLX, Fig. 5",
        description="Every participant (a code such as P07, never a name) runs the three "
                    "conditions of the paper's Fig. 5 in the order 'study order' gives, and "
                    "answers the NASA-TLX after each ('study answer'); 'study figure' draws "
                    "fig5.png from the answers.")
    sub = p.add_subparsers(dest="study_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    o = sub.add_parser("order", help="print a participant's order of the three conditions",
                       description="The order of the three conditions for the participant: a "
                                   "Williams design over participant numbers (1-6, 7-12, ... "
                                   "get the six orders), shuffled by --seed. "
                                   "With --folder the order is recorded there (once; a recorded "
                                   "order is kept).")
    _participant(o)
    o.add_argument("--folder", default=None, help="session folder to record the order in")
    o.add_argument("--seed", type=int, default=0, help="the study's seed (0)")
    o.set_defaults(func=order)

    a = sub.add_parser("answer", help="answer the NASA-TLX in the terminal or the browser",
                       description="Asks the six NASA-TLX ratings (0-100 in steps of 5; a bad "
                                   "answer is asked again) and, with --weighted, the 15 pairwise "
                                   "comparisons, then stores the answer in FOLDER/study/"
                                   "<participant>/ (never overwriting one). With --browser the "
                                   "questionnaire is a web page instead: the command prints its "
                                   "URL and exits once the answer is stored.")
    a.add_argument("folder_arg", nargs="?", metavar="FOLDER", default=None,
                   help="session folder the answers go with (or --folder)")
    _participant(a)
    a.add_argument("--condition", choices=CONDITIONS, default=None,
                   help="the condition just run (default: the participant's next unanswered "
                        "one in their order)")
    a.add_argument("--folder", default=None, help="session folder the answers go with")
    a.add_argument("--weighted", action="store_true",
                   help="also ask the 15 pairwise comparisons (weighted TLX)")
    a.add_argument("--again", action="store_true",
                   help="store a new attempt for a condition already answered (the earlier one "
                        "is kept)")
    a.add_argument("--seed", type=int, default=0,
                   help="the study's seed, for the order if none is recorded yet (0)")
    w = a.add_argument_group("in the browser")
    w.add_argument("--browser", action="store_true",
                   help="serve the questionnaire as a web page (print its URL) instead of "
                        "asking in the terminal")
    w.add_argument("--all", action="store_true", dest="all_conditions",
                   help="after each answer serve the participant's next unanswered condition, "
                        "until all three are answered")
    w.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (127.0.0.1: this machine only; any other needs a "
                        "token)")
    w.add_argument("--port", type=int, default=0, help="port to listen on (0: a free one)")
    w.add_argument("--token", default=None,
                   help="require this token (16+ URL-safe characters) on every request; default"
                        ": none on 127.0.0.1, a fresh random one on any other --host")
    a.set_defaults(func=answer)

    s = sub.add_parser("status", help="which conditions each participant has answered",
                       description="One line per participant in FOLDER/study: the order and "
                                   "the attempts stored per condition.")
    s.add_argument("folder", metavar="FOLDER", help="session folder")
    s.set_defaults(func=status)

    f = sub.add_parser("figure", help="draw fig5.png from the answers in FOLDER",
                       description="Mean and min/max per condition per subscale of the "
                                   "participants' latest answers, with every answer as a point; "
                                   "beside them the physical measures of FOLDER/summary.json's "
                                   "workload if it has them. Writes FOLDER/study/fig5.png "
                                   "unless --out says otherwise.")
    f.add_argument("folder", metavar="FOLDER", help="session folder holding study/")
    f.add_argument("--out", default=None, help="PNG to write (default FOLDER/study/fig5.png)")
    f.set_defaults(func=figure)


def _participant(p) -> None:
    p.add_argument("--participant", required=True,
                   help="participant code: up to three letters and a number, e.g. P07 "
                        "(never a name)")


def _participant_code(value: str) -> str:
    from liveteach.scenarios.study import check_participant
    try:
        return check_participant(value)
    except ValueError as e:
        raise ValueError(f"--participant: {e}") from None


def order(args: argparse.Namespace) -> int:
    """Print the order (recording it with --folder); returns 0."""
    from liveteach.scenarios import study
    pid = _participant_code(args.participant)
    if args.folder is None:
        seq, note = study.condition_order(pid, args.seed), ""
    else:
        seq, old = study.record_order(args.folder, pid, args.seed)
        where = study.participant_dir(args.folder, pid) / "order.json"
        note = f"  (recorded earlier in {where})" if old else f"  (recorded in {where})"
    print(f"{pid}: " + " -> ".join(seq) + note)
    for i, c in enumerate(seq, 1):
        print(f"  {i}. {c}: {study.CONDITION_INFO[c]}")
    return 0


def answer(args: argparse.Namespace, inp=None, out=None) -> int:
    """Ask the questionnaire on ``inp``/``out`` (stdin/stdout) and store it; returns 0 (130 if
    interrupted, nothing stored)."""
    from liveteach.scenarios import study
    inp = sys.stdin if inp is None else inp
    out = sys.stdout if out is None else out
    _answer_folder(args)
    if getattr(args, "browser", False):
        return answer_browser(args, out)
    for opt, dest, default in (("--all", "all_conditions", False), ("--host", "host", "127.0.0.1"),
                               ("--port", "port", 0), ("--token", "token", None)):
        if getattr(args, dest, default) != default:
            raise ValueError(f"{opt} is an option of the browser questionnaire: add --browser")
    pid = _participant_code(args.participant)
    study.record_order(args.folder, pid, args.seed)  # checks the folder; fixes the order
    cond = args.condition
    if cond is None:
        cond = study.next_condition(args.folder, pid, args.seed)
        if cond is None:
            raise ValueError(f"{pid} has answered all three conditions; to answer one again, "
                             f"give --condition and --again")
    done = study.answered(args.folder, pid)[cond]
    if done and not args.again:  # refuse before asking, not after
        raise study.AlreadyAnsweredError(
            f"{pid} already answered {cond} (attempt {done[-1]}); pass --again to store a new "
            f"attempt beside it (nothing is overwritten)")
    seq = study.recorded_order(args.folder, pid)
    out.write(f"Participant {pid}, condition {seq.index(cond) + 1} of {len(seq)}: {cond}\n"
              f"({study.CONDITION_INFO[cond]})\n")
    try:
        answers = study.ask_questionnaire(inp, out, weighted=args.weighted,
                                          pairs=study.pair_order(pid, cond))
    except KeyboardInterrupt:
        out.write("\ninterrupted: nothing was stored\n")
        return 130
    path = study.record_answer(args.folder, pid, cond, answers, source="terminal",
                               again=args.again, seed=args.seed)
    out.write(f"stored in {path}\n")
    nxt = study.next_condition(args.folder, pid, args.seed)
    out.write(f"next for {pid}: {nxt}\n" if nxt else f"{pid} has answered all three "
                                                     f"conditions\n")
    return 0


def _answer_folder(args: argparse.Namespace) -> None:
    """args.folder from FOLDER or --folder (one of them, or both the same)."""
    pos = getattr(args, "folder_arg", None)
    if pos is not None and args.folder is not None and pos != args.folder:
        raise ValueError(f"FOLDER {pos} and --folder {args.folder} differ: give one of them")
    args.folder = args.folder if args.folder is not None else pos
    if args.folder is None:
        raise ValueError("give the session folder the answers go with: FOLDER or --folder")


def answer_browser(args: argparse.Namespace, out) -> int:
    """Serve the questionnaire as a web page until it is answered (all three conditions with
    --all); returns 0 (130 if interrupted: what was not submitted is not stored)."""
    from liveteach.scenarios import study, study_web
    from liveteach.sim.viewer import LOOPBACK, new_token
    pid = _participant_code(args.participant)
    token = args.token
    if token is None and args.host not in LOOPBACK:
        token = new_token()
    server = study_web.QuestionnaireServer(
        args.folder, pid, condition=args.condition, weighted=args.weighted,
        all_conditions=args.all_conditions, again=args.again, seed=args.seed, host=args.host,
        port=args.port, token=token,
        on_stored=lambda path: (out.write(f"stored in {path}\n"), out.flush()))
    cond = server.condition
    restore = _stop_on_sigint(server)
    try:
        out.write(f"Participant {pid}, condition {server.order.index(cond) + 1} of "
                  f"{len(server.order)}: {cond}\n"
                  f"NASA-TLX in the browser: open {server.url}\n"
                  f"(Ctrl+C stops; an answer is stored only when the page is submitted)\n")
        out.flush()
        with server:
            server.wait()
    except KeyboardInterrupt:  # no handler of ours (not the main thread): Python's own
        server.stop()
    finally:
        restore()
    if server.stopped and not server.done.is_set():
        out.write("\ninterrupted: " + (f"the {len(server.stored)} answer(s) above are stored;"
                                        f" the open page was not submitted, nothing more was "
                                        f"stored\n" if server.stored else
                                        "nothing was stored\n"))
        return 130
    nxt = study.next_condition(args.folder, pid, args.seed)
    out.write(f"next for {pid}: {nxt}\n" if nxt else f"{pid} has answered all three "
                                                     f"conditions\n")
    return 0


def _stop_on_sigint(server):
    """Make SIGINT (Ctrl+C) call ``server.stop()`` instead of raising KeyboardInterrupt, from
    before the URL is printed until the server is closed; returns the function that puts the
    previous handler back (off the main thread nothing changes: Python's KeyboardInterrupt).

    Why not KeyboardInterrupt: Python raises it wherever the main thread is between two
    bytecodes, e.g. inside ``threading`` while it waits for the server (an exception there can
    leave a lock in the wrong state), or before the ``try`` that catches it (a traceback
    instead of the line saying nothing was stored). A handler that only sets a flag cannot
    land badly. It is installed even where SIGINT was ignored (a process started with ``&``
    from a script inherits an ignored SIGINT): the page says Ctrl+C stops, so it does."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.signal(signal.SIGINT, lambda signum, frame: server.stop())
    if previous is None:  # installed outside Python: nothing to put back but the default
        previous = signal.SIG_DFL
    return lambda: signal.signal(signal.SIGINT, previous)


def status(args: argparse.Namespace) -> int:
    """Print the attempts per participant and condition; returns 0."""
    from pathlib import Path

    from liveteach.scenarios import study
    root = Path(args.folder) / "study"
    pids = sorted(p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    if not pids:
        print(f"{root}: no participants yet")
        return 0
    for pid in pids:
        seq = study.recorded_order(args.folder, pid) or study.condition_order(pid)
        done = study.answered(args.folder, pid)
        print(f"{pid}: " + ", ".join(f"{c} {'x' + str(len(done[c])) if done[c] else '-'}"
                                     for c in seq))
    return 0


def figure(args: argparse.Namespace) -> int:
    """Write the figure; returns 0."""
    from liveteach.scenarios import study
    path = study.write_figure(args.folder, args.out)
    print(f"wrote {path}")
    return 0
