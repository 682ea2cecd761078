"""Passive (zero-torque) swing of the swing model from q0, with a Meshcat animation.

Builds the swing-model diagram with a Meshcat visualizer, releases the robot at rest from q0 (the swing hand
on the previous bar), records the animation, and writes into --out:

* ``free_swing_angles.png``: the joint angles q1, q2, q3 and the swing hand's height over time;
* ``free_swing.html``: a standalone Meshcat animation (open it in a browser, no server needed).

Prints T_freefall (paper: the time to the hand's lowest point with zero control), the energy drift of the
simulation and the lowest hand height; with --json, exactly one JSON object on stdout.

    brach-drake free-swing --spacing 0.4 --out out/ --json
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.all import Meshcat, Simulator  # noqa: E402

from brach_drake.kinematics import swing_configurations  # noqa: E402
from brach_drake.model import SwingModel, build_swing_diagram, free_fall_time  # noqa: E402
from brach_drake.scripts import free_swing_args  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    args = free_swing_args(argv, __doc__.split("\n\n")[0])
    params = args.robot
    model = SwingModel(params)
    q0, _ = swing_configurations(params, args.spacing)
    t_freefall = free_fall_time(params, args.spacing, model=model)
    duration = args.duration if args.duration is not None else 2.0 * t_freefall

    meshcat = Meshcat()
    diagram, plant, _ = build_swing_diagram(params, meshcat)
    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q0)
    diagram.GetInputPort("u").FixValue(context, np.zeros(2))
    simulator = Simulator(diagram, context)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)

    meshcat.StartRecording(set_visualizations_while_recording=False)
    simulator.Initialize()
    t = np.linspace(0.0, duration, int(np.ceil(duration / 2e-3)) + 1)
    x = np.empty((len(t), 6))
    for i, ti in enumerate(t):
        simulator.AdvanceTo(ti)
        x[i] = diagram.GetOutputPort("state").Eval(context)
    meshcat.StopRecording()
    meshcat.PublishRecording()

    energy = np.array([model.energy(xi) for xi in x])
    hand = np.array([model.hand_position(xi[:3]) for xi in x])
    i_low = int(np.argmin(hand[:, 1]))

    args.out.mkdir(parents=True, exist_ok=True)
    html_path = args.out / "free_swing.html"
    html_path.write_text(meshcat.StaticHtml())
    plot_path = args.out / "free_swing_angles.png"
    title = f"{params.name}, passive swing from q0, bars {args.spacing} m apart"
    _plot(t, x, hand, t_freefall, plot_path, title)

    summary = {
        "robot": params.name,
        "spacing_m": args.spacing,
        "duration_s": duration,
        "q0_rad": q0.tolist(),
        "t_freefall_s": t_freefall,
        "swing_time_s": 2.0 * t_freefall,
        "energy_initial_j": float(energy[0]),
        "energy_drift_j": float(np.abs(energy - energy[0]).max()),
        "min_hand_height_m": float(hand[i_low, 1]),
        "t_min_hand_height_s": float(t[i_low]),
        "plot": str(plot_path),
        "html": str(html_path),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{params.name}: passive swing from q0 = {np.round(q0, 4)} rad, bars {args.spacing} m apart")
        print(f"  T_freefall            {t_freefall:.4f} s  (T = 2 T_freefall = {2 * t_freefall:.3f} s)")
        print(f"  energy drift          {summary['energy_drift_j']:.2e} J of {energy[0]:.4f} J")
        print(f"  lowest hand height    {hand[i_low, 1]:.4f} m at t = {t[i_low]:.4f} s")
        print(f"  wrote {plot_path} and {html_path}")
    return 0


def _plot(t, x, hand, t_freefall, path: Path, title: str) -> None:
    fig, (ax_q, ax_z) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    for k in range(3):
        ax_q.plot(t, x[:, k], label=f"$q_{k + 1}$")
    ax_q.set_ylabel("joint angle (rad)")
    ax_q.legend(loc="best")
    ax_z.plot(t, hand[:, 1], color="k")
    ax_z.set_ylabel("swing hand height (m)")
    ax_z.set_xlabel("time (s)")
    for ax in (ax_q, ax_z):
        ax.axvline(t_freefall, color="0.5", ls="--", lw=1)
        ax.grid(alpha=0.3)
    ax_z.annotate(
        r"$T_{freefall}$", (t_freefall, hand[:, 1].max()), xytext=(4, -12), textcoords="offset points"
    )
    ax_q.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

