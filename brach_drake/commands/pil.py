"""Processor in the loop: one swing of the paper's robot with the firmware cross-compiled for a Cortex-M4F and
run by QEMU (MPS2 AN386, ``-icount``), in lockstep with the Drake swing plant through HardwareInterface,
compared with the host-build HIL run of the same plan (``brach-drake hil``).

    brach-drake pil [--spacing 0.4] [--alpha 0 | --tvlqr [--mpc] | --onboard] [--cpi 1.5] [--plot PNG]
        [--robot FILE] [--json]

--tvlqr uploads the plan's TVLQR schedule (Drake's finite-horizon LQR gains, TvlqrTracker's "lqr") as
knots: the MCU then runs u = u* + K (x_hat - x*) instead of the PID (+ alpha IOL). --mpc adds the laptop-side
MPC (brach_drake.hardware.link_mpc: re-plans at 20 Hz patching the knots' x*, u* over the 115200-baud link)
in both runs. --onboard uploads the same knots with the onboard MPC on (TRAJ_FLAG_MPC): the MCU re-plans by
itself at 20 Hz in its background loop (embedded/firmware/onboard_mpc.h), and the summary adds the re-plans'
instructions (per solve and per background slice), the main loop's worst iteration (a tick and the slice
after it) and the STM32F427 image's RAM.

Besides the swing, the emulated MCU measures per 1 kHz tick the instructions of everything its main loop
does (received bytes parsed, the control step, bytes sent), and the high water of its painted 8 KB stack.
The load at 180 MHz is an estimate: instructions x CPI / 180 MHz, with the CPI assumed (docs/hardware.md).

From an installed package the firmware is cross-compiled from the sources the wheel carries (in the user
cache directory, ``brach_drake.resources``); without QEMU or the ARM toolchain on PATH the command stops
before any work with one line naming the missing tool and its ``make -C embedded`` install target (exit 2).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from brach_drake import cli
from brach_drake.control.tvlqr import DEFAULT_TRACKING_WEIGHTS, lqr_gain_schedule
from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import SilFirmware
from brach_drake.hardware.in_the_loop import compare_runs, run_swing_in_the_loop
from brach_drake.hardware.link_mpc import LinkMpc
from brach_drake.hardware.pil import DEFAULT_CPI, QEMU, STACK_RESERVED_BYTES, PilFirmware, target_memory
from brach_drake.hardware.session import OnboardMpc
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing
from brach_drake.scripts import add_robot_argument


def run_pil_and_host(
    plan,
    alpha: float = 0.0,
    params=PAPER_ROBOT,
    settle_s: float = 0.1,
    tvlqr_schedule=None,
    mpc: bool = False,
) -> dict:
    """The swing on the emulated MCU and on the host build (with ``mpc`` each with its own LinkMpc of
    ``tvlqr_schedule``); returns both runs and the PIL measurements (whole session and swing: from swing
    time 0 to T + 0.2 s)."""
    kw = {"params": params, "settle_s": settle_s, "tvlqr_schedule": tvlqr_schedule}

    def link_mpc():
        return LinkMpc(plan, tvlqr_schedule) if mpc else None

    with PilFirmware() as pil:
        run = run_swing_in_the_loop(plan, pil, alpha, link_mpc=link_mpc(), **kw)
        session = pil.measurements()
        swing = pil.measurements(since_tick=run["swing_start_tick"])
    with SilFirmware() as sil:
        host = run_swing_in_the_loop(plan, sil, alpha, link_mpc=link_mpc(), **kw)
    return {"pil": run, "host": host, "session": session, "swing": swing}


def summarize(params, plan, res: dict, cpi: float) -> dict:
    run, host, swing, session = res["pil"], res["host"], res["swing"], res["session"]
    cmp = compare_runs(params, plan, run, host["t"], host["x"])
    host_cmp = compare_runs(params, plan, host, host["t"], host["x"])
    tx, rx = run["link_bytes"]
    return {
        "caught": cmp["caught"],
        "final_hand_error_m": cmp["final_hand_error_m"],
        "host_final_hand_error_m": host_cmp["final_hand_error_m"],
        "max_joint_difference_rad": cmp["max_joint_difference_rad"],
        "max_joint_difference_per_joint_rad": cmp["max_joint_difference_per_joint_rad"],
        "control_step_instructions": {
            "median": float(np.median(swing.tick_instructions)),
            "max": float(swing.tick_instructions.max()),
            "session_median": float(np.median(session.tick_instructions)),
            "session_max": float(session.tick_instructions.max()),
        },
        "cpu_load_percent_at_180mhz": swing.cpu_load_percent(180e6, cpi),
        "session_cpu_load_percent_at_180mhz": session.cpu_load_percent(180e6, cpi),
        "cpi_assumed": cpi,
        "stack_high_water_bytes": session.stack_high_water_bytes,
        "stack_reserved_bytes": STACK_RESERVED_BYTES,
        "link_bytes_per_s": (tx + rx) / run["sim_time_s"],
        "link_bytes_per_s_host_to_mcu": tx / run["sim_time_s"],
        "link_bytes_per_s_mcu_to_host": rx / run["sim_time_s"],
        "counts_per_instruction": swing.counts_per_instruction,
        "ticks": int(session.tick_instructions.size),
        "upload_time_s": run["upload_s"],
        **({"link_mpc": run["link_mpc"]} if "link_mpc" in run else {}),
        "mcu_mode_after": run["mode"],
        "faults": run["faults"],
        "retries": int(run["retries"]),
        "crc_errors": int(run["crc_errors"]),
        "swing_T_s": plan.duration_s,
        "spacing_m": plan.spacing_m,
        "sim_time_s": run["sim_time_s"],
        "pil_wall_time_s": run["wall_time_s"],
        "host_wall_time_s": host["wall_time_s"],
    }


def onboard_budget(res: dict, cpi: float) -> dict:
    """The onboard MPC's share of the emulated MCU over the swing: instructions per re-plan (its slices
    summed) and per slice, the worst main-loop iteration (a tick and the slice after it), RAM of the image."""
    swing = res["swing"]
    solves = swing.solves()
    if not solves:
        raise RuntimeError("the onboard MPC did not run on the emulated MCU (no background work in the "
                           "swing)")
    slices, total = (np.array(v, float) for v in zip(*solves, strict=True))
    return {
        "replan_instructions": {"median": float(np.median(total)), "max": float(total.max())},
        "replan_slices": {"median": float(np.median(slices)), "max": int(slices.max())},
        "replan_slice_instructions_max": float(swing.background_instructions.max()),
        "replans": len(solves),
        "loop_load_percent_at_180mhz": swing.loop_load_percent(180e6, cpi),
        **target_memory(),
    }


def plot_ticks(res: dict, path: Path, cpi: float) -> None:
    import matplotlib.pyplot as plt

    ins = res["session"].tick_instructions
    start = res["pil"]["swing_start_tick"]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(np.arange(ins.size) * 1e-3, ins, lw=0.6)
    ax.axvline(start * 1e-3, color="k", ls="--", lw=0.8, label="swing start")
    budget = 0.25 * 180e3 / cpi
    ax.axhline(budget, color="r", lw=0.8, label=f"25 % of 1 ms at 180 MHz (CPI {cpi})")
    ax.set_xlabel("MCU time [s]")
    ax.set_ylabel("instructions per 1 ms tick")
    ax.set_title("Emulated Cortex-M4F: work per tick (upload, homing, swing, hold)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


PIL_TOOLS = ((QEMU, "qemu"), ("arm-none-eabi-gcc", "toolchain"))
"""What a PIL run needs on PATH, each with the embedded/Makefile target that installs it."""


def missing_tool() -> str | None:
    """The first tool of :data:`PIL_TOOLS` not on PATH, said with how to install it; None if all are there."""
    for tool, target in PIL_TOOLS:
        if shutil.which(tool) is None:
            return f"{tool} is not on PATH: `make -C embedded {target}` installs it (root or sudo)"
    return None


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--spacing", type=cli.real(0.0, None, lo_open=True), default=0.4, help="distance to the next bar [m]"
    )
    ap.add_argument(
        "--alpha", type=cli.real(0.0, p.ALPHA_MAX), default=0.0, help="weight of the IOL task term on the MCU"
    )
    ap.add_argument("--tvlqr", action="store_true", help="run the MCU's TVLQR mode (LQR gains) instead")
    ap.add_argument("--mpc", action="store_true", help="with --tvlqr: the laptop-side MPC patches the knots")
    ap.add_argument("--onboard", action="store_true", help="TVLQR knots with the MCU's own re-planning (MPC)")
    ap.add_argument(
        "--cpi",
        type=cli.real(0.5, 10.0),
        default=DEFAULT_CPI,
        help="cycles per instruction assumed for the 180 MHz load estimate",
    )
    add_robot_argument(ap)
    ap.add_argument("--plot", type=Path, default=None, help="save the instructions per tick as a PNG")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    args = ap.parse_args(argv)
    if args.tvlqr and args.alpha > 0:
        ap.error("argument --alpha: the TVLQR mode has no IOL term (use --alpha 0 with --tvlqr)")
    if args.mpc and not args.tvlqr:
        ap.error("argument --mpc: the link MPC patches TVLQR knots (use it with --tvlqr)")
    if args.onboard and (args.mpc or args.alpha > 0):
        ap.error("argument --onboard: the MCU re-plans by itself (not with --mpc or --alpha)")
    missing = missing_tool()
    if missing is not None:  # a user error (cli.run: one line, exit 2), before any work, as for a bad flag
        raise ValueError(missing)
    params = args.robot
    plan = plan_swing(params, args.spacing, torque_limit_nm=params.motor.continuous_torque_nm)
    schedule = lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS) if args.tvlqr or args.onboard else None
    if args.onboard:
        schedule = OnboardMpc(schedule)
    res = run_pil_and_host(plan, args.alpha, params, tvlqr_schedule=schedule, mpc=args.mpc)
    summary = summarize(params, plan, res, args.cpi)
    if args.onboard:
        summary |= onboard_budget(res, args.cpi)
    summary["robot"] = params.name
    summary["alpha"] = args.alpha
    summary["controller"] = "onboard" if args.onboard else (
        ("tvlqr+mpc" if args.mpc else "tvlqr") if args.tvlqr else ("pid_iol" if args.alpha > 0 else "pid")
    )
    if args.plot is not None:
        plot_ticks(res, args.plot, args.cpi)
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:36s} {v}")
    return summary
