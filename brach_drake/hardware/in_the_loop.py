"""One swing with a firmware in the loop (host build or emulated MCU), driven like the paper's GUI.

:func:`run_swing_in_the_loop` wires a :class:`~brach_drake.hardware.bridge.FirmwareBridge` between the Drake
swing plant and a lockstep firmware (:class:`~brach_drake.hardware.bridge.SilFirmware` or
:class:`~brach_drake.hardware.pil.PilFirmware`), and a
:class:`~brach_drake.hardware.interface.HardwareInterface` on its link, then connects, uploads the plan,
moves to the initial configuration and starts the swing. Until the firmware opens the swing hand, the
previous bar holds the robot at q0 (the plant is kept there); swing time 0 is the tick that opened it.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from ..kinematics import hand_position
from ..layout import SWING_STATE
from ..model import build_swing_diagram
from ..params import PAPER_ROBOT
from . import protocol as p
from .bridge import LockstepFirmware, add_firmware_in_the_loop
from .interface import Send
from .session import HardwareSession


def run_swing_in_the_loop(
    plan,
    firmware: LockstepFirmware,
    alpha: float = 0.0,
    catch_lead_s: float = 0.0,
    params=PAPER_ROBOT,
    settle_s: float = 0.3,
    allow_robot_mismatch: bool = False,
    tvlqr_schedule=None,
    disturb=None,
    link_mpc=None,
) -> dict:
    """The swing with ``firmware`` in the loop; returns a dict of arrays and link statistics.

    The MCU runs ``params``; the plan is uploaded as made for ``plan.params`` (so the MCU refuses it if those
    differ), or for ``params`` with ``allow_robot_mismatch``. With ``tvlqr_schedule`` (a
    :class:`~brach_drake.control.tvlqr.GainSchedule` along ``plan``) the MCU gets TVLQR knots instead of the
    plan's points and its swing runs u = u* + K (x_hat - x*) (``alpha`` is then unused). ``disturb``:
    optional ``callable(t_swing_s, x) -> new x or None``, called every tick of the swing (an impulsive push
    sets the plant's state). ``link_mpc``: optional :class:`~brach_drake.hardware.link_mpc.LinkMpc` of
    ``tvlqr_schedule`` ("tvlqr+mpc"): the laptop re-plans during the swing and patches the MCU's knots over
    the link (its summary under ``link_mpc``). ``swing_tx_bytes_per_s``: everything the host sent to the
    MCU during the swing (0 .. T), per second. Keys: ``t`` (s,
    swing time), ``x`` (plant states), ``swing_start_tick`` (the firmware tick of swing time 0),
    ``link_bytes`` (host->MCU, MCU->host over the whole session), link statistics, the MCU's final mode and
    faults, sim and wall time."""
    if link_mpc is not None and tvlqr_schedule is None:
        raise ValueError("run_swing_in_the_loop: link_mpc patches TVLQR knots: pass its tvlqr_schedule too")
    builder = DiagramBuilder()
    plant_diagram, plant, _ = build_swing_diagram(params)
    plant_sys = builder.AddSystem(plant_diagram)
    # The interface runs at the MCU's 1 kHz so the plant can be held still between the bars every tick
    # (at 5 ms the held plant jumps, which the IMU-based q1 estimate reads as accelerations).
    bridge, hw = add_firmware_in_the_loop(
        builder,
        plant_sys.GetOutputPort("state"),
        plant_sys.GetInputPort("u"),
        firmware,
        params,
        interface_period_s=1e-3,
    )
    diagram = builder.Build()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(root)
    x0 = SWING_STATE.zeros(q=SWING_STATE.read(plan.x[0], "q"))  # at rest in the plan's q0
    plant.SetPositionsAndVelocities(pc, x0)
    sim.Initialize()
    bctx = bridge.GetMyContextFromRoot(root)
    released = [False]  # the two bars hold the robot at q0 until the firmware lets the swing hand go

    def hold(_session):
        if not released[0]:
            if bridge.GetOutputPort("gripper_close").Eval(bctx)[p.Hand.RIGHT] < 0.5:
                released[0] = True  # opened in the step just simulated: the plant moved freely in it
            else:
                plant.SetPositionsAndVelocities(pc, x0)

    session = HardwareSession(sim, hw, on_step=hold)
    wall = time.perf_counter()
    session.connect(params=params)
    t_up = session.time
    robot = params if allow_robot_mismatch else plan.params
    if tvlqr_schedule is not None:
        session.upload_tvlqr(tvlqr_schedule, robot)
    else:
        session.upload(plan, robot)
    upload_s = session.time - t_up
    session.move_to_initial(0.2, p.Hand.RIGHT)
    rate_start = session.time
    session.run_for(settle_s)
    serial = session.submit(Send(p.StartSwing(alpha, catch_lead_s)))
    limit = session.time + 1.0
    while not released[0]:
        session.step(1e-3)
        if session.time > limit:
            session.wait(serial)  # raises the MCU's refusal, if that is why
            raise p.ProtocolError(f"the firmware did not release the swing hand: {session.status.telemetry}")
    t0 = session.time - 1e-3  # the firmware's swing time 0 is the tick that opened the gripper
    start_tick = firmware.tick - 1
    T = plan.duration_s
    ts, xs = [0.0], [x0]
    tx_start, tx_swing = firmware.link.tx_total, None
    started = None  # START_SWING's result, taken while the interface still keeps it (patches push it out)
    while session.time < t0 + T + 0.2 - 1e-9:
        started = started or session.status.result(serial)
        if link_mpc is not None:
            link_mpc.on_tick(session)
        if tx_swing is None and session.time >= t0 + T - 1e-9:
            tx_swing = firmware.link.tx_total - tx_start
        x = plant.GetPositionsAndVelocities(pc).copy()
        new_x = disturb(session.time - t0, x) if disturb is not None else None
        if new_x is not None:
            plant.SetPositionsAndVelocities(pc, new_x)
            x = np.asarray(new_x, float).copy()
        ts.append(session.time - t0)
        xs.append(x)
        session.step(1e-3)
    if started is None or not started.ok:
        session.wait(serial)  # raises the refusal (or the missing acknowledgement)
    status = session.status
    extra = {} if link_mpc is None else {"link_mpc": link_mpc.summary(t0, T)}
    return extra | {
        "swing_tx_bytes_per_s": tx_swing / T,
        "t": np.array(ts),
        "x": np.array(xs),
        "swing_start_tick": start_tick,
        "telemetry": session.swing_log(),
        "telemetry_rate_hz": session.telemetry_rate_hz(since_s=rate_start),
        "link_bytes": (firmware.link.tx_total, firmware.link.rx_total),
        "frames_dropped": status.frames_dropped,
        "crc_errors": status.crc_errors,
        "retries": status.retries,
        "upload_s": upload_s,
        "mode": p.Mode(status.telemetry.mode).name,
        "faults": [f.name for f in status.telemetry.faults],
        "sim_time_s": session.time,
        "wall_time_s": time.perf_counter() - wall,
    }


def compare_runs(params, plan, run: dict, ref_t: np.ndarray, ref_x: np.ndarray) -> dict:
    """Catch, final hand error (m) of ``run`` (from :func:`run_swing_in_the_loop`) and its largest joint
    difference (rad) to a reference run (times ``ref_t``, states ``ref_x``, interpolated) up to T."""
    T = plan.duration_s
    inside = run["t"] <= T + 1e-9
    q_ref = np.array([np.interp(run["t"][inside], ref_t, q) for q in SWING_STATE.read(ref_x, "q").T]).T
    diff = np.abs(SWING_STATE.read(run["x"][inside], "q") - q_ref)
    k_T = int(np.argmin(np.abs(run["t"] - T)))
    err = float(np.linalg.norm(hand_position(params, SWING_STATE.read(run["x"][k_T], "q")) - plan.target_bar))
    return {
        "caught": bool(err <= params.capture_radius_m and run["mode"] == "HOLD"),
        "final_hand_error_m": err,
        "max_joint_difference_rad": float(diff.max()),
        "max_joint_difference_per_joint_rad": diff.max(axis=0).tolist(),
    }
