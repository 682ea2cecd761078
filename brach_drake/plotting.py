"""Figures shared by the diagram scripts and the notebooks (matplotlib; no pyplot state is kept)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .planning import SwingPlan


def plot_plan(plan: SwingPlan) -> Figure:
    """Joint angles, rates, torques, the hand path over the bars and the cost per iteration of a plan."""
    fig = Figure(figsize=(12, 7), layout="constrained")
    ax = fig.subplots(2, 3)
    t = plan.t
    for i in range(3):
        ax[0, 0].plot(t, plan.x[:, i], label=f"$q_{i + 1}$")
        ax[0, 1].plot(t, plan.x[:, 3 + i], label=rf"$\dot q_{i + 1}$")
    ax[0, 0].set(xlabel="t [s]", ylabel="angle [rad]", title="joint angles")
    ax[0, 1].set(xlabel="t [s]", ylabel="rate [rad/s]", title="joint rates")
    for j, name in enumerate((r"$\tau_2$", r"$\tau_3$")):
        ax[0, 2].step(t[:-1], plan.u[:, j], where="post", label=name)
    if plan.options.torque_limit_nm is not None:
        for s in (-1, 1):
            ax[0, 2].axhline(s * plan.options.torque_limit_nm, color="k", ls="--", lw=0.8)
    ax[0, 2].set(xlabel="t [s]", ylabel="torque [N m]", title="shoulder torques")
    hand = plan.hand_path
    ax[1, 0].plot(hand[:, 0], hand[:, 1], label="swing hand")
    bars = np.array([plan.previous_bar, (0.0, 0.0), (plan.spacing_m, plan.height_m)])
    ax[1, 0].plot(bars[:, 0], bars[:, 1], "ko", ms=8, label="bars")
    ax[1, 0].set(xlabel="x [m]", ylabel="z [m]", title="hand path", aspect="equal")
    ax[1, 1].semilogy(np.arange(len(plan.cost_history)), plan.cost_history, "o-")
    ax[1, 1].set(xlabel="iteration", ylabel="J", title=f"cost per iteration (final {plan.final_cost:.3g})")
    L = plan.params.arm_length_m
    for k in np.linspace(0, len(t) - 1, 7).astype(int):
        q = plan.x[k, :3]
        s = L * np.array([np.sin(q[0]), -np.cos(q[0])])
        h = hand[k]
        ax[1, 2].plot([0, s[0], h[0]], [0, s[1], h[1]], "-", color=(k / len(t), 0.3, 1 - k / len(t)))
    ax[1, 2].plot(bars[:, 0], bars[:, 1], "ko", ms=8)
    ax[1, 2].set(xlabel="x [m]", ylabel="z [m]", title="arms (snapshots)", aspect="equal")
    for a in ax.flat[:3]:
        a.legend(fontsize=8)
    ax[1, 0].legend(fontsize=8)
    return fig
