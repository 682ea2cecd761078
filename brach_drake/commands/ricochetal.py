"""Ricochetal brachiation: swing, let go, fly and catch a bar beyond the arms' reach (2 L = 0.62 m).

    brach-drake ricochetal --spacing 0.75 [--previous-spacing 0.4] [--torque-limit N_M]
                           [--max-catch-speed 2] [--time-step 2.5e-4] [--out DIR] [--json] [--no-html]

Plans the swing and the flight as one problem (release time and flight time are decisions,
``brach_drake.hybrid.ricochetal``), then simulates it in the Drake ladder plant: the holding hand's lock is
released at the planned release time and the catching hand's hold constraint engages at the planned catch
if the hand is within the capture radius. Prints (or with ``--json`` prints as JSON) ``caught``,
``release_time_s``, ``flight_time_s``, ``hand_error_m`` and ``catch_speed_mps`` (simulated, at the catch),
``max_abs_torque_nm``, ``energy_j`` (the motors' int |tau qdot| from the start to the catch),
``cost_of_transport`` (energy_j / (m g spacing)), ``plan_solve_time_s`` (the planner alone, wall;
``plan_cpu_time_s`` the process's CPU time over the planner call) and
``min_bar_clearance_m`` (the smallest gap of a link and a bar it must clear, simulated;
``plan_min_bar_clearance_m`` over the plan's knots; a contact fails the leap, ``bar_contact``). The planner
keeps the motors' torque-speed line and a 1 cm bar clearance; it starts from the leap library's solution of
this very problem if there is one (``plan_from_library``, ``brach_drake.hybrid.leap_library``), else from
the pumping guesses (``brach_drake.hybrid.pumping``). ``plan_motor_work_j`` and ``plan_energy_change_j``
audit the plan's energy (the motors' work and the change of mechanical energy, equal to the integration's
accuracy). Writes DIR/ricochetal.{png,json,html}. Exits 1 if the bar was missed.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.geometry import Meshcat  # noqa: E402

from brach_drake.hybrid.leap_library import stored_leap  # noqa: E402
from brach_drake.hybrid.pumping import energy_audit  # noqa: E402
from brach_drake.hybrid.ricochetal import RicochetalOptions, plan_ricochetal  # noqa: E402
from brach_drake.hybrid.simulate import HybridSimResult, TrackingGains, simulate_hybrid  # noqa: E402
from brach_drake.params import GRAVITY_MPS2, PAPER_ROBOT, Ladder  # noqa: E402
from brach_drake.scripts import ricochetal_args  # noqa: E402
from brach_drake.traverse.plant import hand_positions  # noqa: E402

from ..provenance import with_provenance


def plot_leap(result: HybridSimResult, plan, release_s: float, path: Path) -> None:
    params = plan.params
    fig, ax = plt.subplots(2, 1, figsize=(9, 9), constrained_layout=True)
    hands = np.array([hand_positions(params, x) for x in result.x])
    origin = result.ladder.bar_positions[1]
    for phase in plan.phases:
        planned = np.array([hand_positions(params, x) for x in phase.x])
        ax[0].plot(planned[:, 1, 0] + origin[0], planned[:, 1, 1] + origin[1], "k--", lw=0.8)
    ax[0].plot(hands[:, 0, 0], hands[:, 0, 1], label="left hand (holding, then released)")
    ax[0].plot(hands[:, 1, 0], hands[:, 1, 1], label="right hand (catching)")
    ax[0].plot([], [], "k--", lw=0.8, label="right hand, plan")
    bars = result.ladder.bar_positions
    ax[0].plot(bars[:, 0], bars[:, 1], "ko", ms=8, label="bars")
    circle = np.linspace(0, 2 * np.pi, 60)
    r = params.capture_radius_m
    for b in bars:
        ax[0].plot(b[0] + r * np.cos(circle), b[1] + r * np.sin(circle), "k:", lw=0.7)
    ax[0].set_aspect("equal")
    ax[0].set_xlabel("x (m)")
    ax[0].set_ylabel("z (m)")
    ax[0].legend(loc="lower right", fontsize=8)
    ax[1].plot(result.t, result.u[:, 0], label="left shoulder")
    ax[1].plot(result.t, result.u[:, 1], label="right shoulder")
    ax[1].axvline(release_s, color="0.5", ls=":", label="release")
    if result.catches:
        ax[1].axvline(result.catches[0].time_s, color="k", ls=":", label="catch")
    ax[1].set_xlabel("time (s)")
    ax[1].set_ylabel("torque (N m)")
    ax[1].legend(loc="upper right", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = ricochetal_args(argv, __doc__)
    options = RicochetalOptions(previous_spacing_m=args.previous_spacing, torque_limit_nm=args.torque_limit,
                                max_catch_speed_mps=args.max_catch_speed)
    from_library = stored_leap(PAPER_ROBOT, args.spacing, options) is not None
    cpu_start = time.process_time()
    plan = plan_ricochetal(PAPER_ROBOT, args.spacing, options)
    plan_cpu_s = time.process_time() - cpu_start
    motor_work_j, energy_change_j = energy_audit(PAPER_ROBOT, plan.phases)
    ladder = Ladder((args.previous_spacing, args.spacing))
    meshcat = None if args.no_html else Meshcat()
    gains = TrackingGains(torque_limit_nm=args.torque_limit)
    result = simulate_hybrid(plan, ladder, 1, gains, args.time_step, meshcat=meshcat)
    catch = result.catches[0]
    release_s, flight_s = (float(d) for d in plan.durations_s)
    summary = {
        "caught": bool(catch.caught),
        "release_time_s": release_s,
        "flight_time_s": flight_s,
        "hand_error_m": catch.gap_m,
        "catch_speed_mps": catch.speed_mps,
        "max_abs_torque_nm": result.max_abs_torque_nm,
        "energy_j": result.motor_work_j(catch.time_s),
        "cost_of_transport": result.motor_work_j(catch.time_s) / (
            PAPER_ROBOT.total_mass_kg * GRAVITY_MPS2 * args.spacing),
        "spacing_m": args.spacing,
        "previous_spacing_m": args.previous_spacing,
        "torque_limit_nm": args.torque_limit,
        "plan_converged": plan.success,
        "plan_hand_error_m": float(plan.catch_errors_m[0]),
        "plan_catch_speed_mps": float(plan.catch_speeds_mps[0]),
        "plan_solve_time_s": plan.solve_time_s,
        "plan_cpu_time_s": plan_cpu_s,
        "plan_iterations": plan.iterations,
        "plan_from_library": from_library,
        "plan_motor_work_j": motor_work_j,
        "plan_energy_change_j": energy_change_j,
        "plan_min_bar_clearance_m": plan.min_bar_clearance_m,
        "min_bar_clearance_m": result.min_bar_clearance_m,
        "bar_contact": None if result.contact is None else vars(result.contact),
        "time_step_s": args.time_step,
    }
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "ricochetal.json").write_text(json.dumps(with_provenance(summary), indent=2))
    plot_leap(result, plan, release_s, out / "ricochetal.png")
    if meshcat is not None:
        (out / "ricochetal.html").write_text(meshcat.StaticHtml())
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{'caught' if catch.caught else 'MISSED'} the bar {args.spacing:.3f} m ahead: release at "
            f"{release_s:.3f} s, flight {flight_s:.3f} s, hand error {1e3 * catch.gap_m:.1f} mm, speed "
            f"{catch.speed_mps:.2f} m/s, max |torque| {summary['max_abs_torque_nm']:.2f} N m, energy "
            f"{summary['energy_j']:.2f} J (plan: {'converged' if plan.success else plan.message}, "
            f"{plan.solve_time_s:.1f} s); wrote {out}/ricochetal."
            f"{{png,json{'' if args.no_html else ',html'}}}"
        )
    return 0 if result.caught_all else 1

