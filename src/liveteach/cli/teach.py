"""``liveteach teach``: a person teaches the running robot in a viewer (parses and calls the
scenario)."""
from __future__ import annotations

import argparse
import json
import sys

from liveteach.models.partial import INPUT_MARGINAL


def register(subparsers) -> None:
    """Add the ``teach`` subcommand."""
    p = subparsers.add_parser(
        "teach", help="a person corrects the running skill in a browser or a desktop window",
        description="Runs the learned peg-in-hole skill on the simulated rig at 1 kHz in real "
                    "time. Open the printed URL (web viewer) and correct the agent by dragging "
                    "the yellow master handle (Ctrl + right drag): the robot learns the corrected "
                    "part on the fly. The panel's buttons place or remove caps, pause, undo the "
                    "last correction and save. The session (history, log, summary.json, "
                    "fig3.png, fig4.png) is written to --out like an experiment's.")
    p.add_argument("task", choices=("peg-in-hole", "goal-refinement", "nullspace"),
                   help="what to teach: peg-in-hole (teleoperation with DAD and coupling: drag "
                        "the master handle), goal-refinement (kinesthetic: push the arm's "
                        "last link; the arm learns the guided path when the motion ends) or "
                        "nullspace (push the elbow gently away from the red ball while the hand "
                        "keeps its path; after 3 pushed executions the arm learns the elbow's "
                        "motion)")
    p.add_argument("--out", required=True, help="session folder")
    p.add_argument("--force", action="store_true",
                   help="if --out holds a session, move it aside (nothing is deleted)")
    p.add_argument("--resume", action="store_true",
                   help="peg-in-hole: continue the teaching session in --out from its current "
                        "versions (no new demonstration; --cycles more cycles; its summary and "
                        "figures go to resume_NN.json and resume_NN_fig3/4.png)")
    p.add_argument("--viewer", choices=("web", "desktop", "none"), default="web",
                   help="web: a page served on --host (default); desktop: a window (needs a "
                        "display); none: no viewer (an input device or a script teaches)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the web viewer binds (127.0.0.1: this machine only); any other "
                        "needs --token")
    p.add_argument("--port", type=int, default=0, help="web viewer port (0: first free from 8080)")
    p.add_argument("--token", default=None,
                   help="the web page's access token (16+ URL-safe characters; required for a "
                        "--host other than 127.0.0.1; 'new' makes one)")
    p.add_argument("--device", default="mouse",
                   help="input device added to the mouse: mouse (none), keyboard, spacemouse, "
                        "omni (see the README's 'Teaching with a device')")
    p.add_argument("--blocked", default="",
                   help="holes capped from the start, comma separated (default none; the page's "
                        "buttons add caps while it runs)")
    p.add_argument("--cycles", type=int, default=20,
                   help="peg-in-hole: cycles at most (default 20; 'save and quit' ends earlier)")
    p.add_argument("--executions", type=int, default=20,
                   help="goal-refinement, nullspace: executions at most (default 20)")
    p.add_argument("--gain", type=float, default=None,
                   help="peg-in-hole: hand force per newton of the viewer's drag spring "
                        "(default 5); the arm: N per m of the spring's stretch (goal-refinement "
                        "200, nullspace 90)")
    p.add_argument("--input-marginal", choices=("seed", "keep", "local"),
                   default=INPUT_MARGINAL,
                   help="the learner's partial update: local (default: the rest of the skill "
                        "stays), seed (the paper's M-step) or keep")
    p.add_argument("--no-coupling", action="store_true", help="no kinesthetic coupling")
    p.add_argument("--seed", type=int, default=0, help="seed of the demonstration (0)")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="scale the task's durations (default 1)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="run the 1 kHz loop under SCHED_FIFO at priority N (1-99; "
                        "default 10 where Linux allows it: as root or with an rtprio limit, "
                        "else normal priority with a note; 0: normal priority): far fewer "
                        "missed ticks with a browser on the same machine")
    p.set_defaults(func=run)


def _open_viewer(args, model, select: str, look: tuple, what: str):
    """The viewer the options ask for (its own process), or None for ``--viewer none``."""
    if args.viewer == "none":
        return None
    from liveteach.sim.viewer import new_token, open_viewer
    token = new_token() if args.token == "new" else args.token
    viewer = open_viewer(args.viewer, model, host=args.host, port=args.port, token=token,
                         select=select, process=True, quiet=True)
    viewer.look_at(*look)
    if args.viewer == "web":
        print(f"liveteach teach: open {viewer.url} , press 'pause' to start, and {what} with "
              "Ctrl + right mouse button", file=sys.stderr, flush=True)
    return viewer


def _run_session(args, viewer, session):
    """``session()``'s result; the viewer closed in any case; None after Ctrl + C."""
    try:
        return session()
    except KeyboardInterrupt:
        print("liveteach teach: interrupted; the session so far is in " + args.out,
              file=sys.stderr)
        return None
    finally:
        if viewer is not None:
            viewer.close()


def _rt_priority(args: argparse.Namespace) -> int | None:
    """``--rt-priority``: unset is the default priority, 0 normal priority, 1-99 SCHED_FIFO."""
    from liveteach.runtime.loop import RT_PRIORITY
    if args.rt_priority is not None and not 0 <= args.rt_priority <= 99:
        raise ValueError(f"rt_priority must be 0 (normal priority) or 1-99 (SCHED_FIFO), got "
                         f"{args.rt_priority}")
    return RT_PRIORITY if args.rt_priority is None else args.rt_priority or None


def run(args: argparse.Namespace) -> int:
    if args.task in ("goal-refinement", "nullspace"):
        if args.resume:
            raise ValueError(f"--resume continues a peg-in-hole teaching session; a {args.task} "
                             "session starts anew (its models are in --out/models)")
        return run_arm(args)
    from liveteach.scenarios.peg_in_hole.teach import DRAG_GAIN, TeachOptions, run_teach
    from liveteach.sim.rig_view import RigView

    opt = TeachOptions(seed=args.seed, cycles=args.cycles, time_scale=args.time_scale,
                       blocked=args.blocked, gain=DRAG_GAIN if args.gain is None else args.gain,
                       coupling=not args.no_coupling, input_marginal=args.input_marginal,
                       start_paused=args.viewer != "none",
                       rt_priority=_rt_priority(args))
    hand = None
    if args.device != "mouse":
        from liveteach.devices.hands import open_hand
        hand = open_hand(args.device)
    viewer = _open_viewer(args, RigView().model, "master", ("upright", 0.4),
                          "drag the yellow handle")
    result = _run_session(args, viewer, lambda: run_teach(args.out, opt, viewer=viewer,
                                                          hand=hand, force=args.force,
                                                          resume=args.resume))
    if result is None:
        return 130
    s = result.summary
    print(json.dumps({"out": args.out, "updates": s.get("updates"),
                      "updates_kept": s.get("updates_kept"),
                      "undos": len(s["person"]["undos"]), "cycles_run": s.get("cycles_run"),
                      "locality_rms_mm": s.get("locality_rms_mm"),
                      "stopped": s.get("stopped")}, indent=1))
    return 3 if s.get("stopped") else 0


def run_arm(args: argparse.Namespace) -> int:
    """``liveteach teach goal-refinement`` and ``liveteach teach nullspace``."""
    from liveteach.scenarios.arm.teach import ARM_DRAG_GAIN, ArmTeachOptions, run_arm_teach
    from liveteach.scenarios.arm.teach_nullspace import (ELBOW_LINK, NS_DRAG_GAIN,
                                                         NullspaceTeachOptions,
                                                         run_nullspace_teach)
    from liveteach.scenarios.arm.teaching import START_Q
    from liveteach.sim.arm import LWR4Arm

    if args.device != "mouse":
        raise ValueError(f"--device {args.device}: {args.task} is taught with the mouse "
                         "(input devices drive the peg-in-hole master handle)")
    nullspace = args.task == "nullspace"
    options, run_session, link, what = (
        (NullspaceTeachOptions, run_nullspace_teach, ELBOW_LINK, "push the elbow") if nullspace
        else (ArmTeachOptions, run_arm_teach, "link7", "push the arm's last link"))
    default_gain = NS_DRAG_GAIN if nullspace else ARM_DRAG_GAIN
    opt = options(seed=args.seed, executions=args.executions,
                  gain=default_gain if args.gain is None else args.gain,
                  start_paused=args.viewer != "none", rt_priority=_rt_priority(args))
    viewer = _open_viewer(args, LWR4Arm(q0=START_Q).model, link, ("link4", 1.6), what)
    s = _run_session(args, viewer, lambda: run_session(args.out, opt, viewer=viewer,
                                                       force=args.force))
    if s is None:
        return 130
    if nullspace:
        c = s["obstacle_clearance_mm"]
        print(json.dumps({"out": args.out, "executions": len(s["executions"]),
                          "elbow_demos_kept": s["elbow_demos_kept"],
                          "current_elbow_model_file": s["current_elbow_model_file"],
                          "clearance_mm_before_learning": c["before_learning"],
                          "clearance_mm_after_learning": c["after_learning"]}, indent=1))
    else:
        print(json.dumps({"out": args.out, "executions": len(s["executions"]),
                          "refinements_kept": s["refinements_kept"],
                          "current_model_file": s["current_model_file"]}, indent=1))
    return 0
