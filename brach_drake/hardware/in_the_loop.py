"""One swing with a firmware in the loop (host build or emulated MCU), driven like the paper's GUI.

:func:`run_swing_in_the_loop` wires a :class:`~brach_drake.hardware.bridge.FirmwareBridge` between the Drake
swing plant and a lockstep firmware (:class:`~brach_drake.hardware.bridge.SilFirmware` or
:class:`~brach_drake.hardware.pil.PilFirmware`), and a
:class:`~brach_drake.hardware.interface.HardwareInterface` on its link, then connects, uploads the plan,
moves to the initial configuration and starts the swing. Until the firmware opens the swing hand, the
previous bar holds the robot at q0 (the plant is kept there); swing time 0 is the tick that opened it.

The plant may be another robot than the MCU's (a mass/inertia mismatch), be pushed by
:class:`~brach_drake.disturbance.Push` forces timed from the release (on its applied spatial force input,
as in the simulated campaign), read its shoulder encoders in whole counts and get the torque with a
transport delay (:func:`~brach_drake.disturbance.add_actuator_delay`: the bridge itself applies each tick's
torque from that tick's sensors, with no delay).
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from ..control.reference import NO_SWING, SWING_CLOCK
from ..disturbance import SwingPushes, add_actuator_delay
from ..kinematics import hand_position
from ..layout import SWING_STATE
from ..model import add_swing_robot, check_swing_coordinates
from ..params import PAPER_ROBOT
from . import protocol as p
from .bridge import DEFAULT_IMU, SIL_SENSORS, TICK_S, FirmwareBridge, LockstepFirmware
from .interface import HardwareInterface, Send
from .session import HardwareSession


class EncoderBridge(FirmwareBridge):
    """A :class:`~brach_drake.hardware.bridge.FirmwareBridge` whose shoulder encoder angles come in whole
    counts of ``counts_per_rev`` (None: exact), as the GM6020 reports them.

    Input ports:
        ``state`` (6): the swing plant's x = [q1, q2, q3, v1, v2, v3].
        ``sensor_status`` (1, optional): HAL status bits to inject; 0 when unconnected.

    Output ports:
        ``torque`` (2): [tau2, tau3] joint torques (N m) the firmware commands.
        ``gripper_close`` (2): left, right (1 closed, 0 open).
        ``motor_enable`` (1): 1 while the firmware enables the motors.
    """

    def __init__(self, sil: LockstepFirmware, params, counts_per_rev: int | None = None, **kw):
        super().__init__(sil, params, **kw)
        self.counts_per_rev = counts_per_rev

    def sensors(self, x, v_imu_prev, valid, tick: int = 0):
        readings, v_imu = super().sensors(x, v_imu_prev, valid, tick)
        if self.counts_per_rev is not None:
            count = 2.0 * np.pi / self.counts_per_rev
            s = SIL_SENSORS.slice("motor_angle")
            readings[s] = np.round(readings[s] / count) * count
        return readings, v_imu


class ReleaseClock(LeafSystem):
    """The swing clock of an in-the-loop run: the release time is the numeric parameter ``release_s`` (inf
    until ``set_release`` sets it).

    Output ports:
        ``swing_clock`` (2): [0, t - release_s] from the release on, [NO_SWING, 0] before.
    """

    def __init__(self):
        super().__init__()
        self._release = self.DeclareNumericParameter(BasicVector([np.inf]))
        self.DeclareVectorOutputPort(
            "swing_clock",
            BasicVector(SWING_CLOCK.size),
            self._calc,
            prerequisites_of_calc={self.time_ticket(), self.all_parameters_ticket()},
        )

    def set_release(self, context, release_s: float) -> None:
        context.get_mutable_numeric_parameter(self._release).SetAtIndex(0, release_s)

    def _calc(self, context, output) -> None:
        tau = context.get_time() - context.get_numeric_parameter(self._release).GetAtIndex(0)
        output.SetFromVector(
            SWING_CLOCK.zeros(swing_index=0.0, time_s=tau)
            if tau >= 0
            else SWING_CLOCK.zeros(swing_index=NO_SWING)
        )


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
    plant_params=None,
    pushes=(),
    counts_per_rev: int | None = None,
    actuator_delay_s: float = 0.0,
    tail_s: float = 0.2,
    imu=DEFAULT_IMU,
    plant_motors=None,
    after_swing_s: float | None = None,
) -> dict:
    """The swing with ``firmware`` in the loop; returns a dict of arrays and link statistics.

    The MCU runs ``params``; the plan is uploaded as made for ``plan.params`` (so the MCU refuses it if those
    differ), or for ``params`` with ``allow_robot_mismatch``. With ``tvlqr_schedule`` (a
    :class:`~brach_drake.control.tvlqr.GainSchedule` along ``plan``) the MCU gets TVLQR knots instead of the
    plan's points and its swing runs u = u* + K (x_hat - x*) (``alpha`` is then unused). ``disturb``:
    optional ``callable(t_swing_s, x) -> new x or None``, called every tick of the swing (an impulsive push
    sets the plant's state). ``link_mpc``: optional :class:`~brach_drake.hardware.link_mpc.LinkMpc` of
    ``tvlqr_schedule`` ("tvlqr+mpc"): the laptop re-plans during the swing and patches the MCU's knots over
    the link (its summary under ``link_mpc``). ``plant_params``: the plant's robot (default ``params``, the
    MCU's); ``pushes``: :class:`~brach_drake.disturbance.Push` forces on the plant, their ``start_s`` counted
    from the release; ``counts_per_rev``: the shoulder encoders' resolution (None: exact angles);
    ``actuator_delay_s``: the torque's transport delay (whole ms); ``tail_s``: how long the run goes on
    after T (s), or, with ``after_swing_s``, this long after the firmware's swing ended (a catch, or its
    last attempt missed: an onboard-MPC swing retries past T), ``tail_s`` after T at the latest; ``imu``: the
    bridge's IMU model; ``plant_motors``: optional ``callable(builder, plant) -> InputPort``, the port the
    firmware's (delayed) torque drives instead of the plant's actuation input (a motor model, e.g.
    :func:`brach_drake.identify.firmware.add_true_motors`). ``swing_tx_bytes_per_s``: everything the host sent
    to the MCU during the swing (0 .. T), per second. Keys: ``t`` (s, swing time), ``x`` (plant states),
    ``gripper_close`` (the swing hand's command, per row of ``x``), ``swing_start_tick`` (the firmware tick of
    swing time 0), ``events`` (the MCU's EVENTs of the swing: (swing time s,
    :class:`~brach_drake.hardware.protocol.codes.EventCode` or fault number, value)),
    ``link_bytes`` (host->MCU, MCU->host over the whole session), link statistics, the MCU's final mode and
    faults, sim and wall time."""
    if link_mpc is not None and tvlqr_schedule is None:
        raise ValueError("run_swing_in_the_loop: link_mpc patches TVLQR knots: pass its tvlqr_schedule too")
    if not tail_s > 0:
        raise ValueError(f"run_swing_in_the_loop: tail_s = {tail_s!r}: must be > 0 s")
    plant_params = params if plant_params is None else plant_params
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    add_swing_robot(plant, plant_params, with_bar=True)
    plant.Finalize()
    check_swing_coordinates(plant)
    clock = None
    if pushes:
        clock = builder.AddNamedSystem("release_clock", ReleaseClock())
        forces = builder.AddNamedSystem("pushes", SwingPushes(plant, [pushes]))
        builder.Connect(clock.get_output_port(), forces.GetInputPort("swing_clock"))
        builder.Connect(forces.get_output_port(), plant.get_applied_spatial_force_input_port())
    bridge = builder.AddSystem(EncoderBridge(firmware, plant_params, counts_per_rev, imu=imu))
    # The interface runs at the MCU's 1 kHz so the plant can be held still between the bars every tick
    # (at 5 ms the held plant jumps, which the IMU-based q1 estimate reads as accelerations).
    hw = builder.AddSystem(HardwareInterface(firmware.link, TICK_S))
    builder.Connect(plant.get_state_output_port(), bridge.GetInputPort("state"))
    drive = plant.get_actuation_input_port() if plant_motors is None else plant_motors(builder, plant)
    u_in = add_actuator_delay(builder, drive, actuator_delay_s, period_s=TICK_S)
    builder.Connect(bridge.GetOutputPort("torque"), u_in)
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
                if clock is not None:
                    clock.set_release(clock.GetMyMutableContextFromRoot(root), _session.time - TICK_S)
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
    ts, xs, grips = [0.0], [x0], [0.0]
    tx_start, tx_swing = firmware.link.tx_total, None
    started = None  # START_SWING's result, taken while the interface still keeps it (patches push it out)
    ended = None  # the session time the firmware's swing ended (its mode left SWING)
    events = {}  # the swing's EVENTs, kept as they come (the interface keeps only the latest few)
    while session.time < t0 + T + tail_s - 1e-9:
        if after_swing_s is not None:
            for t_rx, msg in session.status.events:
                if t_rx >= t0:
                    events[(msg.time_ms, msg.code)] = msg
            if ended is None and session.status.telemetry.mode != p.Mode.SWING and session.time > t0 + 0.05:
                ended = session.time
            if ended is not None and session.time >= ended + after_swing_s - 1e-9:
                break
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
        grips.append(float(bridge.GetOutputPort("gripper_close").Eval(bctx)[p.Hand.RIGHT]))
        session.step(1e-3)
    if started is None or not started.ok:
        session.wait(serial)  # raises the refusal (or the missing acknowledgement)
    status = session.status
    extra = {} if link_mpc is None else {"link_mpc": link_mpc.summary(t0, T)}
    for t_rx, msg in status.events:
        if t_rx >= t0:
            events[(msg.time_ms, msg.code)] = msg
    swing_events = [
        ((msg.time_ms - start_tick) * TICK_S, int(msg.code), float(msg.value))
        for _, msg in sorted(events.items())
    ]
    return extra | {
        "events": swing_events,
        "swing_tx_bytes_per_s": (tx_swing if tx_swing is not None else firmware.link.tx_total - tx_start) / T,
        "t": np.array(ts),
        "x": np.array(xs),
        "gripper_close": np.array(grips),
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


def draw_push(seed: int) -> tuple[float, np.ndarray]:
    """The impulsive push of the in-the-loop push campaign (:mod:`brach_drake.campaign.hil_pushes`) for
    ``seed``: (swing time s, uniform in [0.1, 0.4]; the joint velocities' jump dv, rad/s, normal with std 0.5
    per joint)."""
    rng = np.random.default_rng(seed)
    return float(rng.uniform(0.1, 0.4)), rng.normal(0.0, 0.5, 3)


def push_disturbance(seed: int):
    """``disturb(t_swing_s, x)`` for :func:`run_swing_in_the_loop`: :func:`draw_push`'s push of ``seed`` on
    the 1 ms grid (the plant's velocities jump by dv at the tick nearest its time)."""
    t_push, dv = draw_push(seed)
    t_k = round(t_push / TICK_S) * TICK_S
    v = SWING_STATE.slice("v")

    def disturb(t, x):
        if abs(t - t_k) < 0.5 * TICK_S:
            x = np.array(x, float)
            x[v] += dv
            return x
        return None

    return disturb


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


def gripper_catch(plant_params, target_bar, run: dict, closing_time_s: float) -> dict:
    """The catch of ``run`` (from :func:`run_swing_in_the_loop`) judged as the simulated campaign's
    :class:`~brach_drake.control.catch.SwingGripper` does: each close command of the swing hand (a rising
    edge) closes the jaws ``closing_time_s`` later, and they have the bar if the gripper centre is then within
    the capture radius of the bar's axis. The attempts are the firmware's: an attempt ends at a closing or at
    a ``CATCH_MISSED`` event (a miss predicted without closing) in ``run["events"]`` (if any).

    Returns ``caught`` (some closing had the bar), ``caught_first_attempt``, ``attempts`` (up to the catch,
    or all the firmware made), ``final_distance_m`` (the first attempt's gap when its closing ended; its
    nearest approach if it was missed without closing, never closed, or the run ended before the jaws
    closed), ``gaps_m`` (per closing that ended), ``close_command_s`` (the first close command, swing time;
    -1 if none) and ``close_commands_s``."""
    from .protocol import EventCode

    t, x = run["t"], run["x"]
    dist = np.linalg.norm(
        hand_position(plant_params, SWING_STATE.read(x, "q").T).T - np.asarray(target_bar), axis=1
    )
    close = np.asarray(run["gripper_close"]) >= 0.5
    rising = np.flatnonzero(close & ~np.concatenate([[False], close[:-1]]))
    closings = []  # (command time, gap when the jaws closed or None if the run ended first)
    for k in rising:
        ended = np.flatnonzero(t >= t[k] + closing_time_s - 0.5 * TICK_S)
        closings.append((float(t[k]), float(dist[ended[0]]) if ended.size else None))
    missed = [ts for ts, code, _ in run.get("events", ()) if code == EventCode.CATCH_MISSED]
    predicted = [
        ts for ts in missed if not any(abs(ts - (c + closing_time_s)) <= 2 * TICK_S for c, _ in closings)
    ]
    # the attempts in time order: ("close", time, gap) or ("predicted", time, None)
    attempts = sorted(
        [("close", c, g) for c, g in closings] + [("predicted", ts, None) for ts in predicted],
        key=lambda a: a[1],
    )
    radius = plant_params.capture_radius_m
    caught_at = next((i for i, (kind, _, g) in enumerate(attempts)
                      if kind == "close" and g is not None and g <= radius), None)
    first = attempts[0] if attempts else None
    if first is not None and first[0] == "close" and first[2] is not None:
        final = first[2]
    elif first is not None and first[0] == "predicted":
        final = float(dist[t <= first[1] + closing_time_s].min())
    else:
        final = float(dist.min())
    return {
        "caught": caught_at is not None,
        "caught_first_attempt": caught_at == 0,
        "attempts": caught_at + 1 if caught_at is not None else max(len(attempts), 1),
        "final_distance_m": final,
        "gaps_m": [g for _, g in closings if g is not None],
        "close_command_s": closings[0][0] if closings else -1.0,
        "close_commands_s": [c for c, _ in closings],
    }


def onboard_catch_swing(
    plan,
    schedule,
    plant_params,
    pushes=(),
    seed: int = 0,
    counts_per_rev: int | None = None,
    actuator_delay_s: float = 0.0,
    closing_time_s: float = 0.1,
    tail_s: float = 3.0,
    params=PAPER_ROBOT,
    board: str = "sil",
) -> tuple[dict, dict]:
    """One swing of the MCU alone (the robustness campaign's ``mcu``): the host-built firmware with its
    onboard EKF, MPC, time-adaptive catch and swing-back retry along ``schedule`` (TVLQR knots of ``plan``,
    uploaded with the onboard MPC on) in the loop with the ``plant_params`` robot under ``pushes``, encoder
    counts and the actuator delay, its IMU the ICM-20602 model seeded by ``seed``; ``params``: the
    controllers' robot (the plan's, and HELLO's); ``board``: ``"sil"`` the host build
    (:class:`~.bridge.SilFirmware`), ``"pil"`` the ARM build on the emulated Cortex-M4F
    (:class:`~.pil.PilFirmware`, QEMU). The run goes on until
    0.05 s after the firmware's swing ended (``tail_s`` after T at the latest). Returns (the run of
    :func:`run_swing_in_the_loop`, its catch judged by :func:`gripper_catch`)."""
    from ..imu import ImuModel
    from .bridge import SilFirmware
    from .pil import PilFirmware
    from .session import OnboardMpc

    boards = {"sil": SilFirmware, "pil": PilFirmware}
    if board not in boards:
        raise ValueError(f"onboard_catch_swing: board = {board!r}; choose one of {sorted(boards)}")
    with boards[board]() as sil:
        run = run_swing_in_the_loop(
            plan,
            sil,
            params=params,
            settle_s=0.05,
            tvlqr_schedule=OnboardMpc(schedule),
            plant_params=plant_params,
            pushes=pushes,
            counts_per_rev=counts_per_rev,
            actuator_delay_s=actuator_delay_s,
            tail_s=tail_s,
            imu=ImuModel(seed=seed),
            after_swing_s=0.05,
        )
    return run, gripper_catch(plant_params, plan.target_bar, run, closing_time_s)
