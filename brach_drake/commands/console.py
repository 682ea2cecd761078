"""Operator console in the browser: the paper's GUI (connect, upload the swing, move to the initial
configuration, start the swing, stop, grippers; desired against actual joints) on Drake's Meshcat.

    brach-drake console --sil [--http-port 7080] [--out out/console] [--robot FILE]
    brach-drake console --port /dev/rfcomm0 [--baud 115200] [--http-port 7080] [--out DIR] [--robot FILE]

Open the printed address (the console's page, with this session's token: only its holder drives the robot;
the 3D view is Meshcat behind the console's server). Every action and its result is appended to
DIR/session.jsonl. With --sil the host-built firmware and the Drake swing plant stand
in for the robot; with --port the console talks to the MCU. It listens on 127.0.0.1 only unless --host names
another interface (a warning is printed): for a remote laptop use an SSH tunnel (docs/console.md).
Ctrl-C or SIGTERM ends the session (the firmware process, if any, is closed) and prints its summary (swings,
caught, missed, refusals, NACKs, link drops; --json: one JSON object).

``--robot FILE`` (an identified robot's parameter file) is the robot the swings are planned for, the one
HELLO gives the MCU and, with --sil, the simulated plant's; a --plan must be made for it.
"""

from __future__ import annotations

import argparse
import json
import signal
from pathlib import Path

from brach_drake import cli
from brach_drake.console.app import ConsoleApp
from brach_drake.console.logic import ALPHA_RANGE
from brach_drake.console.web import SPACING_RANGE_M
from brach_drake.hardware.link import DEFAULT_BAUD
from brach_drake.planning import SwingPlan
from brach_drake.scripts import add_robot_argument


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    robot = ap.add_mutually_exclusive_group(required=True)
    robot.add_argument("--sil", action="store_true", help="software in the loop: firmware host build + plant")
    robot.add_argument("--port", help="serial device of the MCU, e.g. /dev/rfcomm0")
    ap.add_argument("--baud", type=cli.integer(1200, 4_000_000), default=DEFAULT_BAUD,
                    help=f"serial rate (default {DEFAULT_BAUD})")
    ap.add_argument("--http-port", type=cli.integer(0, 65534), default=7080,
                    help="port of the console's page; 0: any free port")
    ap.add_argument("--host", default="127.0.0.1",
                    help="interface to listen on (default 127.0.0.1; another one prints a warning)")
    ap.add_argument("--out", type=cli.out_dir, default=Path("out/console"), help="directory of session.jsonl")
    lo, hi, _ = SPACING_RANGE_M
    ap.add_argument("--spacing", type=cli.real(lo, hi), default=0.4,
                    help=f"initial bar spacing (m), {lo}..{hi} (the page's slider changes it)")
    alo, ahi, _ = ALPHA_RANGE
    ap.add_argument("--alpha", type=cli.real(alo, ahi), default=alo,
                    help=f"initial weight of u_task, {alo}..{ahi} (0: the pid controller, > 0: pid_iol)")
    ap.add_argument("--plan", type=cli.existing_file, default=None,
                    help="a saved SwingPlan (.npz), made for the robot (--robot)")
    add_robot_argument(ap)
    ap.add_argument("--swing-hand", choices=("left", "right"), default="right",
                    help="the hand that swings (software in the loop: right only)")
    ap.add_argument("--realtime-rate", type=cli.real(0.0, 10.0, lo_open=True), default=1.0,
                    help="software in the loop: simulated seconds per wall-clock second (default 1)")
    ap.add_argument("--json", action="store_true", help="at the end, print the session summary as JSON")
    ap.add_argument("--max-seconds", type=cli.real(0.0, None, lo_open=True), default=None,
                    help="end the session after this many seconds (wall clock)")
    args = ap.parse_args(argv)
    if args.sil and args.swing_hand != "right":
        ap.error("argument --swing-hand: software in the loop swings the right hand only")
    if not args.sil and args.realtime_rate != 1.0:
        ap.error("argument --realtime-rate: only with --sil (the robot runs at real time)")
    # the plan must be for the robot the session runs (its HELLO): another robot's plan is refused
    if args.plan is not None:
        try:
            plan = SwingPlan.load(args.plan, params=args.robot)
        except ValueError as e:
            ap.error(f"argument --plan: {e}")
    else:
        plan = None
    spacing = plan.spacing_m if plan is not None else args.spacing
    print(f"planning the {spacing} m swing ...", flush=True)
    common = dict(spacing_m=spacing, plan=plan, alpha=args.alpha, host=args.host, http_port=args.http_port,
                  swing_hand=0 if args.swing_hand == "left" else 1, params=args.robot)
    if args.sil:
        app = ConsoleApp.sil(args.out, realtime_rate=args.realtime_rate, **common)
    else:
        app = ConsoleApp.serial(args.port, args.out, baudrate=args.baud, **common)
    with app:
        signal.signal(signal.SIGTERM, lambda *_: app.stop())
        print(f"console: {app.url}  (log: {app.log.path})", flush=True)
        try:
            app.run(max_wall_s=args.max_seconds)
        except KeyboardInterrupt:  # Ctrl-C is how an operator ends the session
            pass
    summary = app.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:12s} {v}")
    return 0

