"""Multi-swing brachiation along a ladder: the supervisor that sequences the swings, and the traverse diagram.

Swing k goes from bar k (trailing hand) over bar k + 1 (holding hand) to bar k + 2; the robot starts
hanging from bars 0 and 1 in swing 0's initial configuration q0, the left hand holding bar 1. Each swing:

1. PREPARE (both hands hold). The body is moved with the shoulders to the swing's q0 along a quintic joint
   trajectory (``reposition_s``), then held (``hold_s``). After a catch the robot is at [-theta, 2 theta, 0]
   in the new role while the plan starts at q0 = [-theta, 0, 2 theta - 2 pi]: the same hand positions (the
   closed chain leaves only the body angle free), so the target keeps q2 + q3 (and q1) and sets q2 = q0[1].
   The static torque that holds the closed chain still against gravity (:func:`hold_torque`) is fed
   forward along the move, so the P-only position loop has no steady error and the robot is released at
   q0 (without it the body sags by ~10 mrad).
2. SWING. The trailing hand releases; the plan's references (clamped after T) drive the tracking
   controller; the swing hand's gripper starts closing at T - ``close_lead_s`` (the servo's 0.1 s, so that
   it finishes closing as the hand arrives, paper Sec. VI-C).
3. When the swing hand's gripper is CLOSED on bar k + 2 the roles swap (:func:`kinematics.swap_roles`) and
   the next swing's PREPARE begins; if it closed on nothing (MISSED), on another bar, or did not close in
   time, the traverse FAILS: the holding hand keeps holding and the shoulders hold still.

Plans are per distinct (spacing, height, previous bar) and reused for repeats (:func:`plan_ladder`).
Torque: the controller works in the current role's swing coordinates; :class:`SwingTorqueMap` maps its
[tau2, tau3] to the two shoulder motors.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from pydrake.all import (
    AbstractValue,
    BasicVector,
    DiagramBuilder,
    LeafSystem,
    LogVectorOutput,
    Simulator,
    ValueProducer,
)

from .control.pid import CascadedPid, CascadedPidParams
from .control.reference import NO_SWING, ReferenceTrajectories
from .control.wiring import (
    CONTROLLERS,
    DEFAULT_CONTROLLER,
    SwingController,
    SwingControllerOptions,
    add_swing_controller,
)
from .gripper import GripperMode, GripperParams, Grippers, HoldSwitcher
from .ladder import (
    DEFAULT_TIME_STEP_S,
    NUM_STATES,
    LadderPlant,
    add_ladder_plant,
    hand_positions,
    ladder_to_swing,
    swing_to_ladder,
    swing_torque_to_actuation,
)
from .model import B_ACTUATION, SwingModel
from .params import Ladder, RobotParams


class Phase(IntEnum):
    PREPARE = 0
    SWING = 1
    DONE = 2
    FAILED = 3


class SwingStatus(IntEnum):
    PENDING = 0
    CAUGHT = 1
    MISSED = 2


@dataclass(frozen=True)
class SupervisorParams:
    """Timing of the sequence (s).

    Attributes:
        reposition_s: duration of the quintic joint move to the next swing's q0 (both hands holding).
        hold_s: time held at q0 before releasing the trailing hand.
        close_lead_s: the swing hand's gripper starts closing this long before the plan's end T.
        catch_timeout_s: after T + this, a swing hand that is not holding a bar counts as missed.
        period_s: sample period of the sequencing logic.
        hold_gravity_compensation: feed forward :func:`hold_torque` while both hands hold (PREPARE, DONE).
    """

    reposition_s: float = 0.5
    hold_s: float = 0.2
    close_lead_s: float = 0.1
    catch_timeout_s: float = 0.15
    period_s: float = 1e-3
    hold_gravity_compensation: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.hold_gravity_compensation, bool):
            raise ValueError(
                f"SupervisorParams.hold_gravity_compensation = {self.hold_gravity_compensation!r}: "
                "must be True or False"
            )
        for name in ("reposition_s", "hold_s", "close_lead_s", "catch_timeout_s", "period_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SupervisorParams.{name} = {v!r}: must be a finite number > 0 (s)")


def hold_torque(model: SwingModel, q) -> np.ndarray:
    """The minimum-norm shoulder torques [tau2, tau3] (N m) holding the closed chain at rest in ``q``.

    Both hands hold: the trailing hand (the swing model's swing hand) is pinned to its bar, so at rest
    G(q) = B tau + J^T lambda (eq. 1 with the trailing hand's constraint force lambda, J its 2x3 Jacobian).
    Only the free direction n of the chain (J n = 0, the body angle) needs torque: n^T G = n^T B tau, and
    the minimum-norm solution is tau = B^T n (n^T G) / |B^T n|^2.
    """
    q = np.asarray(q, float)
    J = model.hand_jacobian(q)
    n = np.cross(J[0], J[1])  # spans the null space of the 2x3 J (rank 2 away from singular poses)
    b = B_ACTUATION.T @ n
    bb = float(b @ b)
    if bb < 1e-12 * float(n @ n):
        return np.zeros(2)  # the shoulders cannot move the chain's free direction (singular pose)
    return b * float(n @ model.gravity(q)) / bb


def swing_geometry(ladder: Ladder, k: int) -> tuple[float, float, tuple[float, float]]:
    """(spacing, height, previous_bar) of swing k (bar k over bar k + 1 to bar k + 2), swing coordinates."""
    n = ladder.num_bars - 2
    if not 0 <= k < n:
        raise ValueError(f"swing {k}: a ladder of {ladder.num_bars} bars has swings 0..{n - 1}")
    s, h = ladder.spacings_m, ladder.heights_m
    return float(s[k + 1]), float(h[k + 1]), (-float(s[k]), -float(h[k]))


def plan_ladder(params: RobotParams, ladder: Ladder, planner=None, **plan_options) -> list:
    """One plan per swing, solved once per distinct (spacing, height, previous bar) and reused for repeats.

    ``planner`` defaults to :func:`brach_drake.planning.plan_swing`; ``plan_options`` go to it.
    """
    if ladder.num_bars < 3:
        raise ValueError(f"a traverse needs at least 3 bars (one swing); the ladder has {ladder.num_bars}")
    if planner is None:
        from .planning import plan_swing as planner
    cache: dict = {}
    plans = []
    for k in range(ladder.num_bars - 2):
        spacing, height, prev = swing_geometry(ladder, k)
        key = (round(spacing, 9), round(height, 9), round(prev[0], 9), round(prev[1], 9))
        if key not in cache:
            cache[key] = planner(params, spacing, height, prev, **plan_options)
        plans.append(cache[key])
    return plans


# Supervisor discrete-state layout.
_PHASE, _K, _HOLD, _T0, _QS, _QT, _TREL = 0, 1, 2, 3, slice(4, 7), slice(7, 10), 10
_HEAD = 11
# Layout of the references vector (cache entry): key -> slice.
_REF_KEYS = ("q", "v", "u", "clock", "active", "hold", "cmd")
_REF_SIZES = (3, 3, 2, 2, 1, 1, 2)
_REF_SLICES = {}
_o = 0
for _k, _n in zip(_REF_KEYS, _REF_SIZES, strict=True):
    _REF_SLICES[_k] = slice(_o, _o + _n)
    _o += _n
_NREF = _o
_REF_SLICES["q2"] = slice(_REF_SLICES["q"].start + 1, _REF_SLICES["q"].stop)
_REF_SLICES["v2"] = slice(_REF_SLICES["v"].start + 1, _REF_SLICES["v"].stop)
_REF_SLICES["x"] = slice(0, 6)
_EPS_S = 1e-9  # tolerance of time comparisons (s)
_REC = 6  # per swing: status, t_release, t_catch (end of closing), hand error (m), hand speed (m/s), jaw work


@dataclass(frozen=True)
class SwingRecord:
    """What happened in one swing (times in s from the start of the traverse)."""

    index: int
    status: SwingStatus
    t_release_s: float
    t_catch_s: float
    hand_error_m: float
    hand_speed_mps: float

    @property
    def caught(self) -> bool:
        return self.status == SwingStatus.CAUGHT


class Supervisor(LeafSystem):
    """Sequencing of the swings along a ladder (see the module docstring).

    Input ports: ``ladder_state`` (10), ``gripper_state`` (12, :class:`~brach_drake.gripper.Grippers`).
    Output ports (swing coordinates of the current role): ``gripper_command`` (2, left/right),
    ``swing_state`` (6, wrapped to the reference's branch), ``q_desired``, ``v_desired`` (2 each: q2, q3),
    ``u_feedforward`` (2) (the hold controller's references: the reposition move and hold torque while both
    hands hold, the plan's during a swing), ``swing_clock`` (2: [swing index, time since its release], index
    -1 outside swings), ``swing_active`` (1: selects the swing controller's torque), ``holding_hand`` (1),
    ``x_desired`` (6),
    ``supervisor_state`` (the discrete state, for logs).
    """

    def __init__(
        self, params: RobotParams, ladder: Ladder, plans, supervisor_params: SupervisorParams | None = None
    ):
        super().__init__()
        self.robot, self.ladder = params, ladder
        self.sp = supervisor_params or SupervisorParams()
        self._model = SwingModel(params) if self.sp.hold_gravity_compensation else None
        n = ladder.num_bars - 2
        if n < 1:
            raise ValueError(
                f"Supervisor: a traverse needs at least 3 bars; the ladder has {ladder.num_bars}"
            )
        plans = list(plans)
        if len(plans) != n:
            raise ValueError(
                f"Supervisor: {len(plans)} plans for {n} swings; need one per swing (plan_ladder)"
            )
        self.plans = plans
        self.refs = [ReferenceTrajectories.from_plan(p) for p in plans]
        self.num_swings = n
        self.bars = ladder.bar_positions
        self._x = self.DeclareVectorInputPort("ladder_state", NUM_STATES)
        self._g = self.DeclareVectorInputPort("gripper_state", 12)
        init = np.zeros(_HEAD + _REC * n)
        init[_PHASE], init[_K], init[_HOLD] = Phase.PREPARE, 0, 0
        q0 = self.refs[0].x0[:3]
        init[_QS], init[_QT] = q0, q0
        self._xd = self.DeclareDiscreteState(init)
        self.DeclarePeriodicDiscreteUpdateEvent(self.sp.period_s, 0.0, self._update)
        deps = {self.xd_ticket(), self.time_ticket()}
        # The references are computed once per context change (a cache entry) and shared by the ports.
        self._ref_cache = self.DeclareCacheEntry(
            "references",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(_NREF)), calc=self._calc_ref_cache),
            deps,
        )
        deps = {self._ref_cache.ticket()}
        for name, size, key in (
            ("q_desired", 2, "q2"),
            ("v_desired", 2, "v2"),
            ("u_feedforward", 2, "u"),
            ("x_desired", 6, "x"),
            ("swing_clock", 2, "clock"),
            ("swing_active", 1, "active"),
            ("holding_hand", 1, "hold"),
            ("gripper_command", 2, "cmd"),
        ):
            self.DeclareVectorOutputPort(
                name, BasicVector(size), self._make_calc(key), prerequisites_of_calc=deps
            )
        self.DeclareVectorOutputPort(
            "swing_state",
            BasicVector(6),
            self._calc_swing_state,
            prerequisites_of_calc={self.xd_ticket(), self._ref_cache.ticket(), self._x.ticket()},
        )
        self.DeclareVectorOutputPort(
            "supervisor_state",
            BasicVector(len(init)),
            self._calc_state,
            prerequisites_of_calc={self.xd_ticket()},
        )

    # -- reference ---------------------------------------------------------------------------------
    def reference_at(self, xd, t: float) -> dict[str, np.ndarray]:
        """All desired signals at time ``t`` for discrete state ``xd`` (swing coordinates of the role)."""
        phase, k = int(xd[_PHASE]), min(int(xd[_K]), self.num_swings - 1)
        hold = int(xd[_HOLD])
        swing_hand = 1 - hold
        cmd = np.ones(2)
        clock, active = np.array([NO_SWING, 0.0]), 0.0
        if phase == Phase.SWING:
            ref = self.refs[k]
            tau = t - xd[_TREL]
            r = ref.at(tau)
            clock = np.array([float(k), tau])
            # the swing controller's first sample after the release is one period later (it reads the
            # swing clock before this system's update); until then the hold controller's torque applies
            active = 1.0 if tau >= self.sp.period_s - _EPS_S else 0.0
            cmd[swing_hand] = 1.0 if tau >= ref.duration_s - self.sp.close_lead_s else 0.0
            q, v, u = r["q"], r["v"], r["u"]
        else:
            qs, qt = xd[_QS], xd[_QT]
            if phase in (Phase.PREPARE, Phase.DONE):
                s = min(max((t - xd[_T0]) / self.sp.reposition_s, 0.0), 1.0)
                blend = 10 * s**3 - 15 * s**4 + 6 * s**5
                rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / self.sp.reposition_s
            else:  # FAILED: hold the shoulders where they were
                blend, rate = 1.0, 0.0
                cmd[swing_hand] = 0.0
            q = qs + (qt - qs) * blend
            v = (qt - qs) * rate
            both_hold = phase != Phase.FAILED
            u = hold_torque(self._model, q) if both_hold and self._model is not None else np.zeros(2)
        return {
            "q": q,
            "v": v,
            "u": u,
            "clock": clock,
            "active": np.array([active]),
            "hold": np.array([float(hold)]),
            "cmd": cmd,
        }

    def _calc_ref_cache(self, context, value) -> None:
        r = self.reference_at(context.get_discrete_state(self._xd).get_value(), context.get_time())
        value.set_value(np.concatenate([r[k] for k in _REF_KEYS]))

    def _make_calc(self, key):
        sl = _REF_SLICES[key]

        def calc(context, output):
            output.SetFromVector(self._ref_cache.Eval(context)[sl])

        return calc

    def _calc_swing_state(self, context, output) -> None:
        xd = context.get_discrete_state(self._xd).get_value()
        q_ref = self._ref_cache.Eval(context)[_REF_SLICES["x"]][:3]
        x_sw, _ = ladder_to_swing(self.robot, self._x.Eval(context), int(xd[_HOLD]), branch=q_ref)
        output.SetFromVector(x_sw)

    def _calc_state(self, context, output) -> None:
        output.SetFromVector(context.get_discrete_state(self._xd).get_value())

    # -- sequencing --------------------------------------------------------------------------------
    def _begin_prepare(self, xd, t: float, x_ladder, k: int, hold: int) -> None:
        q0 = self.refs[k].x0[:3]
        x_sw, _ = ladder_to_swing(self.robot, x_ladder, hold, branch=q0)
        qs = x_sw[:3]
        # Both hands hold: q1 and q1 + q2 + q3 are fixed by the bars; only the body angle moves.
        qt = np.array([qs[0], q0[1], qs[1] + qs[2] - q0[1]])
        xd[_PHASE], xd[_K], xd[_HOLD], xd[_T0] = Phase.PREPARE, k, hold, t
        xd[_QS], xd[_QT] = qs, qt

    def _update(self, context, discrete_state) -> None:
        t = context.get_time()
        xd = context.get_discrete_state(self._xd).get_value().copy()
        x = self._x.Eval(context)
        g = self._g.Eval(context)
        phase, k, hold = int(xd[_PHASE]), int(xd[_K]), int(xd[_HOLD])
        sp = self.sp
        if phase == Phase.PREPARE:
            if t == 0.0 and k == 0:
                self._begin_prepare(xd, t, x, 0, hold)
            elif t - xd[_T0] >= sp.reposition_s + sp.hold_s - 1e-9:
                xd[_PHASE], xd[_TREL] = Phase.SWING, t
                xd[_HEAD + _REC * k + 1] = t
        elif phase == Phase.SWING:
            swing_hand = 1 - hold
            reading = Grippers.reading(g, swing_hand)
            target = k + 2
            rec = _HEAD + _REC * k
            tau = t - xd[_TREL]
            T = self.refs[k].duration_s
            # Only what the gripper did after this swing's release counts (it still holds bar k at first).
            fresh = reading.mode_start_s > xd[_TREL] + 1e-9
            finished_closing = fresh and reading.mode in (
                GripperMode.SEATING,
                GripperMode.CLOSED,
                GripperMode.MISSED,
            )
            if finished_closing and xd[rec + 2] == 0.0:
                xd[rec + 2] = reading.mode_start_s
                xd[rec + 4] = reading.speed_at_close_mps
                xd[rec + 3] = (
                    reading.gap_at_close_m
                    if reading.bar == target
                    else float(np.hypot(*(hand_positions(self.robot, x)[swing_hand] - self.bars[target])))
                )
            if fresh and reading.mode == GripperMode.CLOSED and reading.bar == target:
                xd[rec] = SwingStatus.CAUGHT
                xd[rec + 5] = reading.jaw_work_j
                if k + 1 < self.num_swings:
                    self._begin_prepare(xd, t, x, k + 1, swing_hand)
                else:
                    xd[_PHASE], xd[_K], xd[_HOLD], xd[_T0] = Phase.DONE, k + 1, swing_hand, t
                    x_sw, _ = ladder_to_swing(self.robot, x, swing_hand)
                    xd[_QS] = xd[_QT] = x_sw[:3]
            elif (
                fresh
                and (
                    reading.mode == GripperMode.MISSED
                    or (reading.mode == GripperMode.CLOSED and reading.bar != target)
                )
            ) or tau > T + sp.catch_timeout_s:
                xd[rec] = SwingStatus.MISSED
                if xd[rec + 2] == 0.0:
                    xd[rec + 2] = t
                    xd[rec + 3] = float(
                        np.hypot(*(hand_positions(self.robot, x)[swing_hand] - self.bars[target]))
                    )
                xd[_PHASE], xd[_T0] = Phase.FAILED, t
                r = self.reference_at(context.get_discrete_state(self._xd).get_value(), t)
                x_sw, _ = ladder_to_swing(self.robot, x, hold, branch=r["q"])
                xd[_QS] = xd[_QT] = x_sw[:3]
        discrete_state.get_mutable_vector(self._xd).SetFromVector(xd)

    # -- decoding ----------------------------------------------------------------------------------
    def records(self, xd) -> list[SwingRecord]:
        out = []
        for k in range(self.num_swings):
            r = np.asarray(xd)[_HEAD + _REC * k : _HEAD + _REC * (k + 1)]
            out.append(
                SwingRecord(k, SwingStatus(int(r[0])), float(r[1]), float(r[2]), float(r[3]), float(r[4]))
            )
        return out

    @staticmethod
    def phase_of(xd) -> Phase:
        return Phase(int(np.asarray(xd)[_PHASE]))


class SwingTorqueMap(LeafSystem):
    """Shoulder-motor torques from the active controller's swing-coordinate [tau2, tau3] and the holding hand.

    Inputs ``u_swing`` (2: the swing controller's), ``u_hold`` (2: the hold controller's),
    ``swing_active`` (1: > 0.5 selects ``u_swing``), ``holding_hand`` (1); output ``u`` (2: left, right
    shoulder, :func:`~brach_drake.ladder.swing_torque_to_actuation`). Direct feedthrough.
    """

    def __init__(self):
        super().__init__()
        self._u_swing = self.DeclareVectorInputPort("u_swing", 2)
        self._u_hold = self.DeclareVectorInputPort("u_hold", 2)
        self._active = self.DeclareVectorInputPort("swing_active", 1)
        self._h = self.DeclareVectorInputPort("holding_hand", 1)
        self.DeclareVectorOutputPort("u", BasicVector(2), self._calc)

    def _calc(self, context, output) -> None:
        source = self._u_swing if self._active.Eval(context)[0] > 0.5 else self._u_hold
        output.SetFromVector(
            swing_torque_to_actuation(source.Eval(context), int(round(self._h.Eval(context)[0])))
        )


@dataclass(frozen=True)
class TraverseOptions:
    """Controller and simulation settings of a traverse.

    Attributes:
        controller: the swing controller's name (:data:`~brach_drake.control.wiring.CONTROLLERS`).
        controller_options: its parameters (default: the firmware's PID with the plan's u* fed forward).
        hold_pid: the cascaded PID that moves and holds the shoulders while both hands hold (and after a
            miss), with :func:`hold_torque` fed forward.
        zero_torque: apply no torque at all (the passive robot; for the miss test).
        time_step_s: the discrete plant's step.
        supervisor, gripper: sequencing and gripper parameters.
        log_period_s: sampling of the logs.
    """

    controller: str = DEFAULT_CONTROLLER
    controller_options: SwingControllerOptions = field(
        default_factory=lambda: SwingControllerOptions(pid=CascadedPidParams(feedforward=True))
    )
    hold_pid: CascadedPidParams = field(default_factory=lambda: CascadedPidParams(feedforward=True))
    zero_torque: bool = False
    time_step_s: float = DEFAULT_TIME_STEP_S
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)
    gripper: GripperParams = field(default_factory=GripperParams)
    log_period_s: float = 1e-3

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"TraverseOptions.controller = {self.controller!r}: unknown controller; choose one of "
                f"{', '.join(CONTROLLERS)}"
            )
        if not isinstance(self.controller_options, SwingControllerOptions):
            raise ValueError(
                f"TraverseOptions.controller_options = {self.controller_options!r}: must be a "
                "SwingControllerOptions"
            )
        if not isinstance(self.hold_pid, CascadedPidParams) or not self.hold_pid.feedforward:
            raise ValueError(
                f"TraverseOptions.hold_pid = {self.hold_pid!r}: must be a CascadedPidParams with "
                "feedforward=True (the hold torque is fed forward)"
            )
        if not isinstance(self.zero_torque, bool):
            raise ValueError(f"TraverseOptions.zero_torque = {self.zero_torque!r}: must be True or False")
        for name in ("time_step_s", "log_period_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"TraverseOptions.{name} = {v!r}: must be a finite number > 0 (s)")
        if not isinstance(self.supervisor, SupervisorParams):
            raise ValueError(f"TraverseOptions.supervisor = {self.supervisor!r}: must be a SupervisorParams")
        if not isinstance(self.gripper, GripperParams):
            raise ValueError(f"TraverseOptions.gripper = {self.gripper!r}: must be a GripperParams")


@dataclass
class TraverseParts:
    """Named subsystems of the traverse diagram (``controller`` and ``hold_pid`` None with zero torque)."""

    ladder_plant: LadderPlant
    grippers: Grippers
    supervisor: Supervisor
    controller: SwingController | None
    hold_pid: CascadedPid | None
    torque_map: SwingTorqueMap
    logs: dict


def build_traverse_diagram(
    params: RobotParams,
    ladder: Ladder,
    plans,
    options: TraverseOptions | None = None,
    meshcat=None,
):
    """The ladder plant, grippers, supervisor and tracking controller (see the module docstring).

    Returns (diagram, TraverseParts).
    """
    from pydrake.all import ConstantVectorSource

    opts = options or TraverseOptions()
    builder = DiagramBuilder()
    lp = add_ladder_plant(builder, params, ladder, opts.time_step_s)
    plant = lp.plant
    grippers = builder.AddNamedSystem("grippers", Grippers(lp, opts.gripper))
    sup = builder.AddNamedSystem("supervisor", Supervisor(params, ladder, plans, opts.supervisor))
    tmap = builder.AddNamedSystem("torque_map", SwingTorqueMap())
    builder.Connect(plant.get_state_output_port(), grippers.GetInputPort("ladder_state"))
    builder.Connect(grippers.GetOutputPort("jaw_forces"), plant.get_applied_spatial_force_input_port())
    builder.Connect(plant.get_state_output_port(), sup.GetInputPort("ladder_state"))
    builder.Connect(grippers.GetOutputPort("gripper_state"), sup.GetInputPort("gripper_state"))
    builder.Connect(sup.GetOutputPort("gripper_command"), grippers.GetInputPort("command"))
    builder.Connect(sup.GetOutputPort("holding_hand"), tmap.GetInputPort("holding_hand"))
    controller = hold = None
    if opts.zero_torque:
        zero = builder.AddNamedSystem("zero_torque", ConstantVectorSource(np.zeros(2)))
        for port in ("u_swing", "u_hold"):
            builder.Connect(zero.get_output_port(), tmap.GetInputPort(port))
    else:
        controller = add_swing_controller(
            builder,
            opts.controller,
            plans,
            sup.GetOutputPort("swing_state"),
            sup.GetOutputPort("swing_clock"),
            SwingModel(params),
            opts.controller_options,
            name_prefix="swing_",
        )
        builder.Connect(controller.u, tmap.GetInputPort("u_swing"))
        hold = builder.AddNamedSystem("hold_pid", CascadedPid(opts.hold_pid))
        builder.Connect(sup.GetOutputPort("swing_state"), hold.GetInputPort("state"))
        builder.Connect(sup.GetOutputPort("q_desired"), hold.GetInputPort("q_desired"))
        builder.Connect(sup.GetOutputPort("v_desired"), hold.GetInputPort("v_desired"))
        builder.Connect(sup.GetOutputPort("u_feedforward"), hold.GetInputPort("u_feedforward"))
        builder.Connect(hold.GetOutputPort("torque"), tmap.GetInputPort("u_hold"))
    builder.Connect(sup.GetOutputPort("swing_active"), tmap.GetInputPort("swing_active"))
    builder.Connect(tmap.GetOutputPort("u"), plant.get_actuation_input_port())
    dt = opts.log_period_s
    logs = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder, dt),
        "torque": LogVectorOutput(tmap.GetOutputPort("u"), builder, dt),
        "gripper": LogVectorOutput(grippers.GetOutputPort("gripper_state"), builder, dt),
        "supervisor": LogVectorOutput(sup.GetOutputPort("supervisor_state"), builder, dt),
        "x_desired": LogVectorOutput(sup.GetOutputPort("x_desired"), builder, dt),
        "swing_state": LogVectorOutput(sup.GetOutputPort("swing_state"), builder, dt),
    }
    if meshcat is not None:
        from pydrake.all import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(builder, lp.scene_graph, meshcat)
    diagram = builder.Build()
    return diagram, TraverseParts(lp, grippers, sup, controller, hold, tmap, logs)


@dataclass(frozen=True)
class SwingSummary:
    """One swing of a traverse (SI units). ``energy_j`` = integral of |tau qdot| over both shoulders from
    release to catch (the motors' absolute mechanical work: braking counts as spent, as in motors without
    regeneration); ``positive_work_j`` = integral of max(tau qdot, 0)."""

    index: int
    caught: bool
    hand_error_m: float
    hand_speed_mps: float
    duration_s: float
    energy_j: float
    positive_work_j: float
    spacing_m: float
    height_m: float
    t_release_s: float
    t_catch_s: float

    def to_dict(self) -> dict:
        return {
            "index": self.index,
            "caught": bool(self.caught),
            "hand_error_m": self.hand_error_m,
            "hand_speed_mps": self.hand_speed_mps,
            "duration_s": self.duration_s,
            "energy_j": self.energy_j,
            "positive_work_j": self.positive_work_j,
            "spacing_m": self.spacing_m,
            "height_m": self.height_m,
            "t_release_s": self.t_release_s,
            "t_catch_s": self.t_catch_s,
        }


@dataclass(frozen=True)
class TraverseResult:
    """A simulated traverse: per-swing summaries and the logs (sampled every log period)."""

    params: RobotParams
    ladder: Ladder
    swings: list[SwingSummary]
    phase_final: Phase
    t: np.ndarray
    x: np.ndarray  # (n, 10) ladder states
    u: np.ndarray  # (n, 2) shoulder torques (left, right), N m
    gripper: np.ndarray  # (n, 12) gripper state (see Grippers)
    supervisor: np.ndarray  # (n, m) supervisor state
    hands: np.ndarray  # (n, 2, 2) world (x, z) of left and right hand
    energy: np.ndarray  # (n,) total mechanical energy (J)
    hold_switches: list
    wall_time_s: float
    sim_time_s: float

    @property
    def all_caught(self) -> bool:
        return all(s.caught for s in self.swings)

    @property
    def wall_per_sim_s(self) -> float:
        return self.wall_time_s / self.sim_time_s

    def to_dict(self) -> dict:
        return {
            "all_caught": self.all_caught,
            "swings": [s.to_dict() for s in self.swings],
            "final_phase": self.phase_final.name,
            "wall_time_s": self.wall_time_s,
            "sim_time_s": self.sim_time_s,
        }


def initial_ladder_state(params: RobotParams, ladder: Ladder, plan) -> np.ndarray:
    """The ladder state at rest in swing 0's q0: left hand on bar 1, right hand on bar 0."""
    return swing_to_ladder(params, np.concatenate([plan.q0, np.zeros(3)]), 0, ladder.bar_positions[1])


def simulate_traverse(
    params: RobotParams,
    ladder: Ladder,
    plans=None,
    options: TraverseOptions | None = None,
    meshcat=None,
    extra_time_s: float = 0.3,
    plan_options: dict | None = None,
) -> TraverseResult:
    """Plan (unless ``plans`` are given), build and simulate a traverse until it is done or failed.

    The simulation runs swing by swing and stops ``extra_time_s`` after the last catch or the miss.
    """
    opts = options or TraverseOptions()
    if plans is None:
        plans = plan_ladder(params, ladder, **(plan_options or {}))
    diagram, parts = build_traverse_diagram(params, ladder, plans, opts, meshcat)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    lp, gr, sup = parts.ladder_plant, parts.grippers, parts.supervisor
    plant_context = lp.plant.GetMyMutableContextFromRoot(context)
    lp.plant.SetPositionsAndVelocities(plant_context, initial_ladder_state(params, ladder, plans[0]))
    gr.set_holds(gr.GetMyMutableContextFromRoot(context), (1, 0))
    switcher = HoldSwitcher(diagram, lp, gr)
    switcher.install(simulator)
    sup_context = sup.GetMyContextFromRoot(context)
    sp = opts.supervisor
    # An upper bound on the traverse's duration; the loop stops early when done or failed.
    budget = (
        sum(sp.reposition_s + sp.hold_s + p.duration_s + sp.catch_timeout_s for p in plans) + extra_time_s
    )
    if meshcat is not None:
        meshcat.StartRecording()
    start = time.perf_counter()
    simulator.Initialize()
    t, t_end = 0.0, budget
    chunk = 0.05
    while t < t_end - 1e-12:
        t = min(t + chunk, t_end)
        switcher.advance_to(simulator, t)
        phase = Supervisor.phase_of(sup_context.get_discrete_state(0).get_value())
        if phase in (Phase.DONE, Phase.FAILED) and t_end == budget:
            t_end = min(budget, t + extra_time_s)
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    return _collect(params, ladder, plans, parts, context, switcher, wall, t)


def _collect(params, ladder, plans, parts, context, switcher, wall, sim_time) -> TraverseResult:
    logs = {k: v.FindLog(context) for k, v in parts.logs.items()}
    t = logs["state"].sample_times()
    x = logs["state"].data().T
    u = logs["torque"].data().T
    n = min(len(t), len(u))
    t, x, u = t[:n], x[:n], u[:n]
    g = logs["gripper"].data().T[:n]
    s = logs["supervisor"].data().T[:n]
    hands = np.array([hand_positions(params, xi) for xi in x])
    plant = parts.ladder_plant.plant
    scratch = plant.CreateDefaultContext()
    energy = np.empty(n)
    for i, xi in enumerate(x):
        plant.SetPositionsAndVelocities(scratch, xi)
        energy[i] = plant.CalcKineticEnergy(scratch) + plant.CalcPotentialEnergy(scratch)
    sup_xd = parts.supervisor.GetMyContextFromRoot(context).get_discrete_state(0).get_value()
    power = u * x[:, 8:10]  # tau * qdot per shoulder (ladder velocities 8, 9 are the shoulders)
    dt = np.diff(t, prepend=t[0])
    summaries = []
    for rec in parts.supervisor.records(sup_xd):
        k = rec.index
        spacing, height, _ = swing_geometry(ladder, k)
        if rec.status == SwingStatus.PENDING and rec.t_release_s == 0.0 and k > 0:
            continue  # never started
        t1 = rec.t_catch_s if rec.t_catch_s > 0 else t[-1]
        window = (t > rec.t_release_s) & (t <= t1)
        energy_j = float(np.sum(np.abs(power[window]).sum(axis=1) * dt[window]))
        positive = float(np.sum(np.clip(power[window], 0, None).sum(axis=1) * dt[window]))
        summaries.append(
            SwingSummary(
                k,
                rec.caught,
                rec.hand_error_m,
                rec.hand_speed_mps,
                t1 - rec.t_release_s,
                energy_j,
                positive,
                spacing,
                height,
                rec.t_release_s,
                rec.t_catch_s,
            )
        )
    return TraverseResult(
        params,
        ladder,
        summaries,
        Supervisor.phase_of(sup_xd),
        t,
        x,
        u,
        g,
        s,
        hands,
        energy,
        list(switcher.switch_times),
        wall,
        sim_time,
    )


__all__ = [
    "Phase",
    "SwingStatus",
    "SupervisorParams",
    "Supervisor",
    "SwingRecord",
    "SwingTorqueMap",
    "TraverseOptions",
    "TraverseParts",
    "TraverseResult",
    "SwingSummary",
    "build_traverse_diagram",
    "simulate_traverse",
    "plan_ladder",
    "swing_geometry",
    "hold_torque",
    "initial_ladder_state",
]
