"""Operator console in the browser: the paper's GUI (connect, upload the swing, move to the initial
configuration, start the swing, stop, grippers; desired against actual joints) on Drake's Meshcat.

    python diagrams/console.py --sil [--http-port 7080] [--out out/console]
    python diagrams/console.py --port /dev/rfcomm0 [--baud 115200] [--http-port 7080] [--out DIR]

Open the printed address (the console page; Meshcat itself listens on the next port). Every action and its
result is appended to DIR/session.jsonl. With --sil the host-built firmware and the Drake swing plant stand
in for the robot; with --port the console talks to the MCU. It listens on 127.0.0.1 only unless --host names
another interface (a warning is printed): for a remote laptop use an SSH tunnel (docs/console.md).
Ctrl-C ends the session (the firmware process, if any, is closed).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import signal
from pathlib import Path

from brach_drake import cli
from brach_drake.console.driver import SerialDriver, SilDriver
from brach_drake.console.logic import OperatorConsole, SessionLog
from brach_drake.console.web import ConsoleServer
from brach_drake.hardware.link import DEFAULT_BAUD
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing

TORQUE_LIMIT_NM = 1.2  # the MCU's |u_ff| limit and the motors' torque


def make_planner(params, plan_file: Path | None):
    """spacing -> SwingPlan: the saved plan for its own spacing, iLQR (torque-limited) for any other."""
    from brach_drake.planning import SwingPlan

    saved = SwingPlan.load(plan_file) if plan_file is not None else None

    def planner(spacing_m: float):
        if saved is not None and abs(saved.spacing_m - spacing_m) < 1e-9:
            return saved
        plan = plan_swing(params, spacing_m, torque_limit_nm=TORQUE_LIMIT_NM)
        if not plan.reaches_bar:
            raise ValueError(f"the {spacing_m} m plan misses the bar ({plan.reason})")
        return plan

    return planner, saved


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    robot = ap.add_mutually_exclusive_group(required=True)
    robot.add_argument("--sil", action="store_true", help="software in the loop: firmware host build + plant")
    robot.add_argument("--port", help="serial device of the MCU, e.g. /dev/rfcomm0")
    ap.add_argument("--baud", type=cli.integer(1200, 4_000_000), default=DEFAULT_BAUD,
                    help=f"serial rate (default {DEFAULT_BAUD})")
    ap.add_argument("--http-port", type=cli.integer(0, 65534), default=7080,
                    help="port of the console page (Meshcat uses the next one); 0: any free port")
    ap.add_argument("--host", default="127.0.0.1",
                    help="interface to listen on (default 127.0.0.1; another one prints a warning)")
    ap.add_argument("--out", type=cli.out_dir, default=Path("out/console"), help="directory of session.jsonl")
    ap.add_argument("--spacing", type=cli.real(0.3, 0.5), default=0.4,
                    help="initial bar spacing (m), 0.3..0.5")
    ap.add_argument("--alpha", type=cli.real(0.0, 1.0), default=0.0,
                    help="initial weight of u_task, 0..1 (0: the pid controller, > 0: pid_iol)")
    ap.add_argument("--plan", type=cli.existing_file, default=None, help="a saved SwingPlan (.npz)")
    ap.add_argument("--swing-hand", choices=("left", "right"), default="right",
                    help="the hand that swings (software in the loop: right only)")
    ap.add_argument("--realtime-rate", type=cli.real(0.0, 10.0, lo_open=True), default=1.0,
                    help="software in the loop: simulated seconds per wall-clock second (default 1)")
    ap.add_argument("--max-seconds", type=cli.real(0.0, None, lo_open=True), default=None,
                    help="end the session after this many seconds (wall clock)")
    args = ap.parse_args(argv)
    if args.sil and args.swing_hand != "right":
        ap.error("argument --swing-hand: software in the loop swings the right hand only")
    if not args.sil and args.realtime_rate != 1.0:
        ap.error("argument --realtime-rate: only with --sil (the robot runs at real time)")
    params = PAPER_ROBOT
    planner, saved = make_planner(params, args.plan)
    spacing = saved.spacing_m if saved is not None else args.spacing
    print(f"planning the {spacing} m swing ...", flush=True)
    first = planner(spacing)
    if args.sil:
        driver = SilDriver(params, q0=first.x[0, :3], realtime_rate=args.realtime_rate)
    else:
        driver = SerialDriver(args.port, args.baud)
    log = SessionLog(args.out / "session.jsonl")
    executor = concurrent.futures.ThreadPoolExecutor(max_workers=1)
    console = OperatorConsole(
        driver, log, planner, executor, params, spacing_m=spacing, alpha=args.alpha,
        swing_hand=0 if args.swing_hand == "left" else 1, known_plans={spacing: first},
    )
    log.write("start", 0.0, robot="sil" if args.sil else args.port, baud=args.baud, spacing_m=spacing)
    server = ConsoleServer(console, params, host=args.host, http_port=args.http_port)
    signal.signal(signal.SIGTERM, lambda *_: server.stop_event.set())
    print(f"console: {server.url}  (Meshcat: port {server.meshcat.port()}; log: {log.path})", flush=True)
    try:
        server.run(driver.advance, max_wall_s=args.max_seconds)
    finally:
        server.close()
        driver.close()
        executor.shutdown(wait=False, cancel_futures=True)
        log.write("end", console.time_s)
        log.close()
    return 0


if __name__ == "__main__":
    cli.run(main)
