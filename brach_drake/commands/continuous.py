"""Continuous brachiation along the demo ladder: every swing planned as one problem, no stop at the bars.

    brach-drake continuous [--spacings 0.3,0.3,0.4,0.35,0.3] [--time-step 2.5e-4] [--max-iterations N]
                           [--no-compare] [--out DIR] [--json] [--no-html]

The ``--continuous`` variant of ``diagrams/ladder.py`` (a script of its own). The swings' torques and
durations are decisions of one multi-phase problem with the plastic-impact reset map and the role swap at
each catch (``brach_drake.hybrid.continuous``); the trailing hand lets go at the catch. The plan is simulated
in the Drake ladder plant (TVLQR through the catches); each catch engages if the hand is within the capture
radius. Unless ``--no-compare``, the stop-and-go traverse of ``diagrams/ladder.py`` (catch, reposition with
both hands, release from rest) runs on the same ladder for comparison. Prints per swing the catch error and
speed, then the progression speed (m/s: distance from the first holding bar to the last bar over the time
from the first release to the last catch) and the motors' energy per metre (int |tau qdot|) of both.
With ``--json``, also their cost of transport E / (m g d), ``plan_solve_time_s`` (the planner alone, wall)
and ``min_bar_clearance_m`` (the smallest gap of a link and a bar it must clear, simulated;
``plan_min_bar_clearance_m`` over the plan's knots; a contact fails the traverse, ``bar_contact``). Writes
DIR/continuous.{png,json,html}. Exits 1 if a catch was missed or a link touched a bar.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.geometry import Meshcat  # noqa: E402

from brach_drake.hybrid.continuous import ContinuousOptions, plan_continuous  # noqa: E402
from brach_drake.hybrid.simulate import HybridSimResult, simulate_hybrid  # noqa: E402
from brach_drake.params import GRAVITY_MPS2, PAPER_ROBOT, Ladder  # noqa: E402
from brach_drake.scripts import continuous_args  # noqa: E402
from brach_drake.traverse import LADDER_STATE, simulate_traverse  # noqa: E402
from brach_drake.traverse.plant import hand_positions  # noqa: E402

from ..provenance import with_provenance


def _work(t, x, u, t0, t1) -> float:
    inside = (t >= t0) & (t <= t1)
    power = np.abs(np.sum(u[inside] * x[inside][:, LADDER_STATE.slice("shoulder_velocities")], axis=1))
    return float(np.sum(power[:-1] * np.diff(t[inside])))


def stop_and_go(ladder: Ladder) -> dict:
    """The traverse of ``diagrams/ladder.py`` (library defaults) on ``ladder``: time and energy."""
    r = simulate_traverse(PAPER_ROBOT, ladder)
    t0, t1 = r.swings[0].t_release_s, r.swings[-1].t_catch_s
    distance = float(ladder.bar_positions[-1, 0] - ladder.bar_positions[1, 0])
    energy = _work(r.t, r.x, r.u, t0, t1)
    return {
        "all_caught": bool(r.all_caught),
        "hand_errors_m": [s.hand_error_m for s in r.swings],
        "total_time_s": t1 - t0,
        "progression_speed_mps": distance / (t1 - t0),
        "energy_j": energy,
        "swing_energy_j": float(sum(s.energy_j for s in r.swings)),
        "energy_per_m_j": energy / distance,
        "cost_of_transport": energy / (PAPER_ROBOT.total_mass_kg * GRAVITY_MPS2 * distance),
    }


def plot_run(result: HybridSimResult, path: Path) -> None:
    params = PAPER_ROBOT
    fig, ax = plt.subplots(2, 1, figsize=(10, 8), constrained_layout=True)
    hands = np.array([hand_positions(params, x) for x in result.x])
    ax[0].plot(hands[:, 0, 0], hands[:, 0, 1], label="left hand")
    ax[0].plot(hands[:, 1, 0], hands[:, 1, 1], label="right hand")
    bars = result.ladder.bar_positions
    ax[0].plot(bars[:, 0], bars[:, 1], "ko", ms=8, label="bars")
    ax[0].set_aspect("equal")
    ax[0].set_xlabel("x (m)")
    ax[0].set_ylabel("z (m)")
    ax[0].legend(loc="lower right", fontsize=8)
    ax[1].plot(result.t, result.u[:, 0], label="left shoulder")
    ax[1].plot(result.t, result.u[:, 1], label="right shoulder")
    for c in result.catches:
        ax[1].axvline(c.time_s, color="k" if c.caught else "r", ls=":")
    ax[1].set_xlabel("time (s)")
    ax[1].set_ylabel("torque (N m)")
    ax[1].legend(loc="upper right", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = continuous_args(argv, __doc__)
    ladder = Ladder(args.spacings)
    plan = plan_continuous(PAPER_ROBOT, ladder, ContinuousOptions(max_iterations=args.max_iterations))
    meshcat = None if args.no_html else Meshcat()
    result = simulate_hybrid(plan, ladder, 1, time_step_s=args.time_step, meshcat=meshcat)
    swings = ladder.num_bars - 2
    caught = [c.caught for c in result.catches] + [False] * (swings - len(result.catches))
    t_end = result.catches[-1].time_s
    distance = float(ladder.bar_positions[-1, 0] - ladder.bar_positions[1, 0])
    energy = result.motor_work_j(t_end)
    summary = {
        "caught": caught,
        "all_caught": all(caught),
        "catches_per_swing": sum(caught) / swings,
        "hand_errors_m": [c.gap_m for c in result.catches],
        "catch_speeds_mps": [c.speed_mps for c in result.catches],
        "swing_durations_s": [float(d) for d in plan.durations_s],
        "plan_hand_errors_m": [float(e) for e in plan.catch_errors_m],
        "plan_solve_time_s": plan.solve_time_s,
        "plan_min_bar_clearance_m": plan.min_bar_clearance_m,
        "min_bar_clearance_m": result.min_bar_clearance_m,
        "bar_contact": None if result.contact is None else vars(result.contact),
        "total_time_s": t_end,
        "progression_speed_mps": distance / t_end,
        "max_abs_torque_nm": result.max_abs_torque_nm,
        "energy_j": energy,
        "energy_per_m_j": energy / distance,
        "cost_of_transport": energy / (PAPER_ROBOT.total_mass_kg * GRAVITY_MPS2 * distance),
        "time_step_s": args.time_step,
    }
    if not args.no_compare:
        ref = stop_and_go(ladder)
        summary["stop_and_go"] = ref
        summary["speedup"] = summary["progression_speed_mps"] / ref["progression_speed_mps"]
        summary["energy_ratio"] = summary["energy_per_m_j"] / ref["energy_per_m_j"]
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "continuous.json").write_text(json.dumps(with_provenance(summary), indent=2))
    plot_run(result, out / "continuous.png")
    if meshcat is not None:
        (out / "continuous.html").write_text(meshcat.StaticHtml())
    if args.json:
        print(json.dumps(summary))
    else:
        for k, c in enumerate(result.catches):
            print(f"swing {k}: {'caught' if c.caught else 'MISSED'} bar {c.bar}: hand error "
                  f"{1e3 * c.gap_m:.1f} mm, speed {c.speed_mps:.2f} m/s, "
                  f"duration {plan.durations_s[k]:.3f} s")
        print(f"continuous: {sum(caught)}/{swings} caught, {summary['progression_speed_mps']:.3f} m/s, "
              f"{summary['energy_per_m_j']:.2f} J/m")
        if "stop_and_go" in summary:
            ref = summary["stop_and_go"]
            print(f"stop-and-go: {ref['progression_speed_mps']:.3f} m/s, {ref['energy_per_m_j']:.2f} J/m; "
                  f"continuous is {summary['speedup']:.2f}x as fast with {summary['energy_ratio']:.2f}x "
                  "the energy per metre")
    return 0 if all(caught) and result.contact is None else 1

