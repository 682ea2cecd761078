"""Brachiation along a ladder: plan each distinct swing, simulate the whole traverse with grippers and roles.

    brach-drake ladder [--spacings 0.3,0.3,0.4,0.35,0.3] [--heights ...] [--out DIR] [--json]
                       [--terminal-velocity-weight W] [--controller NAME] [--alpha A]
                       [--time-step DT] [--no-html] [--continuous] [--robot FILE]
                       [--pushes K [--seed S] [--push-force LO HI]]

Writes DIR/ladder.html (a standalone Meshcat animation), DIR/ladder.png (joint angles, torques, gripper
modes, hand paths over the bars) and DIR/ladder.json, and prints one line per swing: caught or missed,
hand error at the end of closing, hand speed there, duration (release to catch) and the motors' energy,
the integral of |tau qdot| over both shoulders (``positive_work_j``: of max(tau qdot, 0)).
Exits with status 1 if a swing was missed.

``--pushes K`` applies K random pushes (``--push-force`` N, 50-100 ms, random in-plane direction, reproducible
from ``--seed``) on the swing hand during each swing, timed from that swing's release; the summary lists
them per swing and says which swings were caught, and on which attempt: after a miss the MPC swings back
and tries again (at most 3 attempts; the other controllers' miss ends the traverse). ``--json`` has per
swing ``attempts`` and ``caught_on_attempt``, and ``max_attempts``.

``--continuous`` brachiates without stopping at the bars: all swings are planned as one problem with the
plastic-impact reset map at each catch (``brach_drake.hybrid``), the trailing hand lets go at the catch,
and the plan is simulated in the same ladder plant with the same grippers (``brach-drake continuous``
compares it with this stop-and-go traverse).

``--robot FILE`` (an identified robot's parameter file) is the robot planned for, simulated and modelled by
the controllers; the default is the paper's robot.

The plant's step is the library's default (1 ms): holds do not depend on it (the plant is rooted at the
holding hand, ``docs/ladder.md``).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.geometry import Meshcat  # noqa: E402

from brach_drake import cli  # noqa: E402
from brach_drake.control.wiring import CONTROLLERS, DEFAULT_CONTROLLER  # noqa: E402
from brach_drake.disturbance import random_swing_pushes  # noqa: E402
from brach_drake.hybrid.continuous import ContinuousOptions, plan_continuous  # noqa: E402
from brach_drake.hybrid.simulate import simulate_hybrid  # noqa: E402
from brach_drake.params import Ladder, RobotParams  # noqa: E402
from brach_drake.provenance import with_provenance  # noqa: E402
from brach_drake.scripts import add_robot_argument  # noqa: E402
from brach_drake.traverse import (  # noqa: E402
    LADDER_STATE,
    GripperMode,
    TraverseOptions,
    TraverseResult,
    TraverseSimulator,
    plan_ladder,
)
from brach_drake.traverse.plant import DEFAULT_TIME_STEP_S  # noqa: E402

MAX_TIME_STEP_S = 0.01
"""The largest plant step the script accepts (s): the controllers sample at 1 kHz."""
DEFAULT_SPACINGS_M = (0.3, 0.3, 0.4, 0.35, 0.3)
"""The demo ladder: six bars, four swings; each swing has its own (spacing, previous bar), so four plans."""


def plot_traverse(result: TraverseResult, path: Path) -> None:
    t, x, u = result.t, result.x, result.u
    fig, ax = plt.subplots(4, 1, figsize=(10, 12), constrained_layout=True)
    shoulders = LADDER_STATE.read(x, "shoulders")
    ax[0].plot(t, LADDER_STATE.read(x, "q1_left"), label="q1 left wrist")
    ax[0].plot(t, shoulders[:, 0], label="left shoulder")
    ax[0].plot(t, shoulders[:, 1], label="right shoulder")
    ax[0].set_ylabel("angle (rad)")
    ax[0].legend(loc="upper left")
    ax[1].plot(t, u[:, 0], label="left shoulder")
    ax[1].plot(t, u[:, 1], label="right shoulder")
    ax[1].set_ylabel("torque (N m)")
    ax[1].legend(loc="upper left")
    modes = result.gripper_modes()
    ax[2].step(t, modes[:, 0], where="post", label="left gripper")
    ax[2].step(t, modes[:, 1] + 0.05, where="post", label="right gripper")
    ax[2].set_yticks([m.value for m in GripperMode], [m.name.lower() for m in GripperMode])
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper left")
    for s in result.swings:
        for a in ax[:3]:
            a.axvspan(s.t_release_s, s.t_catch_s, color="0.9" if s.caught else "mistyrose", zorder=0)
    bars = result.ladder.bar_positions
    ax[3].plot(result.hands[:, 0, 0], result.hands[:, 0, 1], label="left hand")
    ax[3].plot(result.hands[:, 1, 0], result.hands[:, 1, 1], label="right hand")
    ax[3].plot(bars[:, 0], bars[:, 1], "ko", ms=8, label="bars")
    circle = np.linspace(0, 2 * np.pi, 60)
    r = result.params.capture_radius_m
    for b in bars:
        ax[3].plot(b[0] + r * np.cos(circle), b[1] + r * np.sin(circle), "k:", lw=0.7)
    ax[3].set_aspect("equal")
    ax[3].set_xlabel("x (m)")
    ax[3].set_ylabel("z (m)")
    ax[3].legend(loc="lower right")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_continuous(
    robot: RobotParams, ladder: Ladder, time_step_s: float, out: Path, as_json: bool, no_html: bool
) -> dict:
    """Plan every swing as one problem, simulate it in the ladder plant; the summary has the traverse keys."""
    plan = plan_continuous(robot, ladder, ContinuousOptions())
    meshcat = None if no_html else Meshcat()
    wall0 = time.perf_counter()
    result = simulate_hybrid(plan, ladder, 1, time_step_s=time_step_s, meshcat=meshcat)
    wall = time.perf_counter() - wall0
    if meshcat is not None:
        (out / "ladder.html").write_text(meshcat.StaticHtml())
    n_swings = ladder.num_bars - 2
    swings = [
        {"index": k, "caught": bool(c.caught), "bar": int(c.bar), "hand_error_m": float(c.gap_m),
         "hand_speed_mps": float(c.speed_mps), "duration_s": float(plan.durations_s[k])}
        for k, c in enumerate(result.catches)
    ]
    summary = {
        "mode": "continuous",
        "robot": robot.name,
        "all_caught": len(swings) == n_swings and all(s["caught"] for s in swings) and result.contact is None,
        "swings": swings,
        "plan_solve_time_s": plan.solve_time_s,
        "min_bar_clearance_m": result.min_bar_clearance_m,
        "bar_contact": None if result.contact is None else vars(result.contact),
        "sim_time_s": float(result.t[-1]),
        "wall_per_sim_s": wall / float(result.t[-1]),
        "energy_j": result.motor_work_j(),
        "time_step_s": time_step_s,
    }
    (out / "ladder.json").write_text(json.dumps(with_provenance(summary), indent=2))
    if as_json:
        print(json.dumps(summary))
    else:
        for s in swings:
            print(f"swing {s['index']}: {'caught' if s['caught'] else 'MISSED'} bar {s['bar']}: hand error "
                  f"{1e3 * s['hand_error_m']:.1f} mm, speed {s['hand_speed_mps']:.2f} m/s, "
                  f"duration {s['duration_s']:.3f} s")
        print(f"{'all swings caught' if summary['all_caught'] else 'traverse failed'} (continuous); "
              f"wrote {out}/ladder.json")
    return summary


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--spacings", type=cli.real_list(0.0, None, lo_open=True), default=DEFAULT_SPACINGS_M,
        help="gaps between bars (m)",
    )
    ap.add_argument(
        "--heights", type=cli.real_list(), default=None, help="rise to each next bar (m), default 0"
    )
    ap.add_argument(
        "--out", type=cli.out_dir, default=Path("out/ladder"),
        help="directory for ladder.html, ladder.png, ladder.json",
    )
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    ap.add_argument(
        "--terminal-velocity-weight",
        type=cli.real(0.0, None),
        default=None,
        help="planner Qf weight on the final joint rates (default: the paper's 1e-5)",
    )
    ap.add_argument(
        "--discretization",
        choices=("explicit_euler", "semi_implicit_euler"),
        default="explicit_euler",
        help="planner discretization (default: the paper's explicit Euler)",
    )
    ap.add_argument(
        "--controller", choices=CONTROLLERS, default=DEFAULT_CONTROLLER, help="the swing controller"
    )
    ap.add_argument(
        "--alpha", type=cli.real(0.0, None, lo_open=True), default=None,
        help="weight of u_task for --controller pid_iol (default 1)",
    )
    ap.add_argument(
        "--time-step",
        type=cli.real(0.0, MAX_TIME_STEP_S, lo_open=True),
        default=DEFAULT_TIME_STEP_S,
        help=f"the discrete plant's step (s), default {DEFAULT_TIME_STEP_S:g}",
    )
    ap.add_argument("--no-html", action="store_true", help="skip the Meshcat animation")
    ap.add_argument("--pushes", type=cli.integer(0, 10), default=0,
                    help="random pushes on the swing hand during each swing (0-10, default 0)")
    ap.add_argument("--seed", type=cli.integer(0, None), default=0, help="seed of the pushes (default 0)")
    ap.add_argument("--push-force", type=cli.real(0.0, 50.0), nargs=2, default=(2.0, 6.0),
                    metavar=("LO", "HI"), help="push magnitude range (N), default 2 6")
    ap.add_argument("--continuous", action="store_true",
                    help="continuous brachiation: no stop at the bars (one multi-phase plan)")
    add_robot_argument(ap)
    args = ap.parse_args(argv)
    if args.push_force[0] > args.push_force[1]:
        ap.error(f"argument --push-force: LO {args.push_force[0]:g} > HI {args.push_force[1]:g}")
    if args.continuous and args.pushes:
        ap.error("argument --pushes: pushes apply to the stop-and-go traverse, not --continuous")
    if args.continuous and (args.alpha is not None or args.controller != DEFAULT_CONTROLLER):
        ap.error("argument --continuous: the continuous plan is tracked by its own TVLQR; "
                 "--controller/--alpha apply to the stop-and-go traverse")
    if args.alpha is not None and args.controller != "pid_iol":
        ap.error("argument --alpha: the weight of u_task needs --controller pid_iol")
    return args


def traverse(args: argparse.Namespace) -> dict:
    """Plan, simulate, write DIR/ladder.{html,png,json} and print the traverse; returns its summary."""
    robot = args.robot
    ladder = Ladder(args.spacings, args.heights)
    ctrl = TraverseOptions().controller_options
    if args.alpha is not None:
        ctrl = replace(ctrl, alpha=args.alpha)
    options = TraverseOptions(controller=args.controller, controller_options=ctrl, time_step_s=args.time_step)
    plan_options = {"discretization": args.discretization}
    if args.terminal_velocity_weight is not None:
        plan_options["terminal_velocity_weight"] = args.terminal_velocity_weight
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    if args.continuous:
        return run_continuous(robot, ladder, args.time_step, out, args.json, args.no_html)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the planner's line search may overflow a trial
        plans = plan_ladder(robot, ladder, **plan_options)
    if args.pushes:
        durations = [p.duration_s for p in plans]
        pushes = random_swing_pushes(args.seed, durations, args.pushes, tuple(args.push_force))
        options = replace(options, pushes=pushes)
    meshcat = None if args.no_html else Meshcat()
    result = TraverseSimulator(robot, ladder, plans, options, meshcat=meshcat).run()
    if meshcat is not None:
        (out / "ladder.html").write_text(meshcat.StaticHtml())
    plot_traverse(result, out / "ladder.png")
    summary = {"robot": robot.name, **result.to_dict()}
    summary["distinct_plans"] = len({id(p) for p in plans})
    summary["time_step_s"] = options.time_step_s
    if args.pushes:
        summary["pushes"] = [
            [{"start_s": p.start_s, "duration_s": p.duration_s, "force_n": [p.force_n[0], p.force_n[2]]}
             for p in swing]
            for swing in options.pushes
        ]
        summary["seed"] = args.seed
    (out / "ladder.json").write_text(json.dumps(with_provenance(summary), indent=2))
    if args.json:
        print(json.dumps(summary))
    else:
        for s in result.swings:
            tries = f"on attempt {s.attempts}" if s.caught else f"after {s.attempts} attempt(s)"
            print(
                f"swing {s.index}: {'caught' if s.caught else 'MISSED'} bar {s.index + 2} {tries} "
                f"(spacing {s.spacing_m:.3f} m, height {s.height_m:+.3f} m): "
                f"hand error {1e3 * s.hand_error_m:.1f} mm, "
                f"speed {s.hand_speed_mps:.2f} m/s, duration {s.duration_s:.3f} s, energy {s.energy_j:.3f} J "
                f"(positive work {s.positive_work_j:.3f} J)"
            )
        caught = [f"{s.index} (attempt {s.attempts})" for s in result.swings if s.caught]
        print(
            f"caught swings: {', '.join(caught) or 'none'} of {len(result.ladder.bar_positions) - 2}; "
            f"at most {result.max_attempts} attempt(s) per swing ({options.controller})"
        )
        print(
            f"{'all swings caught' if result.all_caught else 'traverse failed'} ({result.phase_final.name}); "
            f"{summary['distinct_plans']} distinct plans; simulated {result.sim_time_s:.2f} s in "
            f"{result.wall_time_s:.1f} s wall; wrote {out}/ladder.{{html,png,json}}"
        )
    return summary


def main(argv: list[str] | None = None) -> int:
    """The traverse; exit 1 if a swing was missed."""
    return 0 if traverse(parse_args(argv))["all_caught"] else 1
