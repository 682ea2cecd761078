"""The paper's disturbance experiment (Sec. V-B, Figs. 3 and 5): u_config alone vs u_config + alpha u_task.

The 9 kg robot (2 kg arms) swings over DISTURBANCE_SPACING_M in T = 2 T_freefall (1.195 s); a 20 N force
along +z pushes the swing hand from 0.078 s to 0.178 s. Prints max_error_m, final_error_m, final_error_x_m,
final_error_z_m for each controller (--json: one object keyed config_only and config_plus_task).
``--controller tvlqr|mpc`` adds that controller on the same swing and push (true state, the same motor
limit), keyed by its name; its final error is the gap when the gripper, closed at the predicted nearest
approach, has closed. ``pid`` and ``pid_iol`` are the paper's pair, always run.

    python diagrams/disturbance_rejection.py [--controller tvlqr|mpc] [--alpha 1.0] [--out out/disturbance]
        [--json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from brach_drake import cli  # noqa: E402
from brach_drake.control import (  # noqa: E402
    DisturbanceExperiment,
    IolParams,
    PidGains,
    SwingControllerOptions,
    run_disturbance_experiment,
    scaled_pid_params,
)
from brach_drake.control.chain import TRUE_STATE  # noqa: E402
from brach_drake.control.robust_swing import (  # noqa: E402
    SWING_CONTROLLERS,
    RobustSwingOptions,
    simulate_robust_swing,
)
from brach_drake.model import SwingModel  # noqa: E402
from brach_drake.params import DISTURBANCE_ROBOT  # noqa: E402

KEYS = ("max_error_m", "final_error_m", "final_error_x_m", "final_error_z_m")
LABELS = {"config_only": "u_config", "config_plus_task": "u_config + alpha u_task"}


def plot_errors(results: dict, path: Path) -> None:
    """Fig. 3: the hand's x and z error over time for both controllers."""
    fig, axes = plt.subplots(2, 1, sharex=True, sharey=True, figsize=(7, 5))
    for ax, key in zip(axes, LABELS, strict=True):
        r = results[key]
        ax.plot(r.t, r.hand_error[:, 0], label="x error")
        ax.plot(r.t, r.hand_error[:, 1], label="z error")
        ax.axvspan(0.078, 0.178, color="0.85", label="push")
        ax.set_title(f"{LABELS[key]}: final error {100 * r.final_error_m:.1f} cm")
        ax.set_ylabel("p_d - p (m)")
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_joints(results: dict, path: Path) -> None:
    """Fig. 5: desired against actual joint angles and velocities."""
    fig, axes = plt.subplots(2, 3, sharex=True, figsize=(11, 5))
    for j in range(3):
        for row, off, unit in ((0, 0, "rad"), (1, 3, "rad/s")):
            ax = axes[row, j]
            r0 = results["config_only"]
            ax.plot(r0.t, r0.x_desired[:, off + j], "k--", label="desired")
            for key, style in (("config_only", "-"), ("config_plus_task", "-")):
                r = results[key]
                ax.plot(r.t, r.x[:, off + j], style, label=LABELS[key])
            ax.set_title(f"{'q' if row == 0 else 'v'}{j + 1} ({unit})")
    axes[0, 0].legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


MAX_TORQUE_NM = 100.0


def robust_summary(results: dict, controller: str) -> dict:
    """TVLQR or MPC on the experiment's swing and push (true state, no delay, the PID's motor limit)."""
    exp, plan = results["experiment"], results["plan"]
    limit = exp.pid_params.torque_limit_nm
    if limit is None:
        raise ValueError(f"--controller {controller} needs a motor limit: give --torque-limit > 0")
    opts = RobustSwingOptions(
        controller=controller, controller_options=SwingControllerOptions(exp.pid_params), sensing=TRUE_STATE
    )
    r = simulate_robust_swing(exp.robot, plan, exp.pushes, opts)
    model = SwingModel(exp.robot)
    ref = [
        np.array(model.hand_position(q)) for q in np.array([plan.q_desired().value(t).ravel() for t in r.t])
    ]
    hand = np.array([model.hand_position(x[:3]) for x in r.x])
    err = np.array(ref) - hand
    final = np.asarray(plan.target_bar) - hand[-1]  # at the catch (the log ends there), like final_error_m
    return {
        "max_error_m": float(np.linalg.norm(err, axis=1).max()),
        "final_error_m": r.final_distance_m,
        "final_error_x_m": float(final[0]),
        "final_error_z_m": float(final[1]),
        "peak_torque_nm": float(np.abs(r.u).max()),
        "caught": r.caught,
        "attempts": r.attempts,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--alpha", type=cli.real(0.0, 1.0), default=1.0, help="weight of u_task in [0, 1]")
    ap.add_argument("--iol-kp", type=cli.real(0.0), default=400.0, help="IOL Kp (1/s^2), >= 0")
    ap.add_argument("--iol-kd", type=cli.real(0.0), default=40.0, help="IOL Kd (1/s), >= 0")
    ap.add_argument("--pid-kp-pos", type=cli.real(0.0), default=None, help="outer loop Kp (1/s); default 20")
    ap.add_argument(
        "--pid-kp-vel",
        type=cli.real(0.0),
        default=None,
        help="inner loop Kp (N m s/rad); default the GM6020 defaults scaled to this robot (x34.5)",
    )
    ap.add_argument(
        "--torque-limit",
        type=cli.real(0.0, MAX_TORQUE_NM),
        default=None,
        help=f"torque limit (N m) in [0, {MAX_TORQUE_NM:g}], 0: none; default a GM6020 scaled x10.1 (12.1)",
    )
    ap.add_argument(
        "--out", type=cli.out_dir, default=Path("out/disturbance_rejection"), help="folder for the plots"
    )
    ap.add_argument(
        "--controller",
        choices=SWING_CONTROLLERS,
        default="pid_iol",
        help="also run tvlqr or mpc on the same push (default: the paper's pair only)",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    pid = scaled_pid_params(DISTURBANCE_ROBOT)
    if args.pid_kp_pos is not None:
        pid = pid.replace(position=PidGains(args.pid_kp_pos))
    if args.pid_kp_vel is not None:
        pid = pid.replace(velocity=PidGains(args.pid_kp_vel))
    if args.torque_limit is not None:
        pid = pid.replace(torque_limit_nm=args.torque_limit if args.torque_limit > 0 else None)
    exp = DisturbanceExperiment(
        alpha=args.alpha, pid_params=pid, iol_params=IolParams(args.iol_kp, args.iol_kd)
    )
    results = run_disturbance_experiment(exp)

    args.out.mkdir(parents=True, exist_ok=True)
    plot_errors(results, args.out / "hand_error.png")
    plot_joints(results, args.out / "joints.png")
    summary = {key: {k: results[key].summary()[k] for k in KEYS + ("peak_torque_nm",)} for key in LABELS}
    if args.controller in ("tvlqr", "mpc"):
        summary[args.controller] = robust_summary(results, args.controller)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        p = results["experiment"].pid_params
        print(
            f"plan T = {results['plan'].duration_s:.3f} s, alpha = {args.alpha}, "
            f"PID Kp_pos {p.position.kp:.3g}, "
            f"Kp_vel {p.velocity.kp:.3g}, tau_max {p.torque_limit_nm}"
        )
        for key, s in summary.items():
            print(f"{key:17s} " + "  ".join(f"{k} {v:+.4f}" for k, v in s.items()))
        print(f"plots in {args.out}/")
    return 0


if __name__ == "__main__":
    cli.run(main)
