"""The traverse diagram: ladder plant, grippers, sequencer, swing and hold controllers, torque map, logs.

Signal flow (physical quantities between the plant's interface and the rest; swing coordinates of the
current role between the sequencer and the controllers)::

    ladder plant --ladder_state--> grippers, sequencer --swing_state, swing_clock--> swing controller --+
         ^                             |  |  ^  \\--hold references--> hold PID -------------------------+
         |                             |  |  +--predicted catch time, gap-- swing controller            |
         |                             |  +--attempt (retrying controllers)--> swing controller         |
         |                             +--gripper_command--> grippers --jaw_forces--> ladder plant      |
         +---- shoulder torques <-- torque map (swing_active selects, holding_hand maps) <-------------+

The swing controller sits in the one controller chain
(:func:`~brach_drake.control.chain.add_controller_chain`): with ``TraverseOptions.sensing`` the MCU's
sensors (:data:`~brach_drake.control.chain.MCU_SENSING`) it and the hold PID read the estimate x_hat of the
swing state (the estimator starts afresh at every role swap, when the swing coordinates change) and the
swing torque reaches the plant through the actuator delay (the hold PID's, while both hands hold, without);
the default :data:`~brach_drake.control.chain.TRUE_STATE` gives them the true swing state. The controller
may have its own nominal model (``TraverseOptions.controller_params``: model mismatch).

On the default path (controller ``pid`` on the true state, ``TraverseOptions.runs_fused``) the sequencer,
the grippers, both PIDs and the torque map are one system, :class:`~brach_drake.traverse.core.TraverseCore`
(one Python update per sample, the same numbers to the last bit); ``TraverseOptions(fused=False)`` builds
the composition above for it too.

Built by :func:`build_traverse_diagram`; simulated by
:class:`~brach_drake.traverse.simulator.TraverseSimulator`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.all import BasicVector, ConstantVectorSource, DiagramBuilder, LeafSystem, LogVectorOutput

from ..control.chain import TRUE_STATE, ControllerChain, SensingOptions, add_controller_chain
from ..control.pid import CascadedPid, CascadedPidParams
from ..control.wiring import (
    CONTROLLERS,
    DEFAULT_CONTROLLER,
    RETRYING_CONTROLLERS,
    SwingController,
    SwingControllerOptions,
    check_alpha,
)
from ..disturbance import Push, SwingPushes
from ..model import SwingModel
from ..params import Ladder, RobotParams, check_positive
from .animation import add_traverse_visualizer
from .core import TraverseCore
from .gripper import GripperParams, Grippers
from .plans import initial_ladder_state
from .plant import (
    DEFAULT_TIME_STEP_S,
    LADDER_STATE,
    LEFT,
    RIGHT,
    LadderPlant,
    add_ladder_plant,
    swing_torque_to_actuation,
)
from .sequencer import Sequencer, SequencerParams, add_signal_demultiplexer

__all__ = ["SwingTorqueMap", "TraverseOptions", "TraverseParts", "build_traverse_diagram", "INITIAL_HOLDS"]

INITIAL_HOLDS = (1, 0)
"""The bars held at the start (left hand, right hand): swing 0's holding and trailing bars."""


class SwingTorqueMap(LeafSystem):
    """Physical shoulder torques from the active controller's swing-coordinate [tau2, tau3].

    Inputs ``u_swing`` (2: the swing controller's), ``u_hold`` (2: the hold controller's),
    ``swing_active`` (1: > 0.5 selects ``u_swing``), ``holding_hand`` (1); output ``u`` (2: left, right
    shoulder, :func:`~brach_drake.traverse.plant.swing_torque_to_actuation`). Direct feedthrough.

    Input ports:
        ``u_swing``: the swing controller's [tau2, tau3] (N m)
        ``u_hold``: the hold controller's [tau2, tau3] (N m)
        ``swing_active``: > 0.5 selects u_swing
        ``holding_hand``: the holding hand (LEFT or RIGHT)

    Output ports:
        ``u``: left, right shoulder torques (N m)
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
        hand = LEFT if self._h.Eval(context)[0] < 0.5 else RIGHT
        output.SetFromVector(swing_torque_to_actuation(source.Eval(context), hand))


@dataclass(frozen=True)
class TraverseOptions:
    """Controller and simulation settings of a traverse.

    Attributes:
        controller: the swing controller's name (:data:`~brach_drake.control.wiring.CONTROLLERS`).
        controller_options: its parameters (default: the firmware's PID with the plan's u* fed forward).
        hold_pid: the cascaded PID that moves and holds the shoulders while both hands hold (and after a
            miss), with :func:`~brach_drake.traverse.sequencer.hold_torque` fed forward.
        controller_params: the swing controller's (and the hold torque's) nominal model; None: the plant's
            robot (no model mismatch).
        zero_torque: apply no torque at all (the passive robot; for the miss test).
        time_step_s: the discrete plant's step (s).
        sequencer, gripper: sequencing and gripper parameters (``sequencer.max_attempts`` applies to the
            controllers that retry, :data:`~brach_drake.control.wiring.RETRYING_CONTROLLERS`; 1 for the
            others).
        log_period_s: sampling of the logs (s).
        sensing: what stands between the swing state and the controllers (sensors, estimator, delay).
        fused: run the 1 kHz path in one system (:class:`~brach_drake.traverse.core.TraverseCore`) where
            it applies: controller ``pid`` on the true state with no delay, torque on, one sample period
            for the sequencer, grippers, PIDs, the plant's step and the logs. False: the reference
            composition of systems (the same results, about a dozen Python calls per sample more).
        pushes: per swing, the pushes on the robot during that swing, each Push's ``start_s`` counted from
            the swing's release (:class:`~brach_drake.disturbance.SwingPushes`; body ``arm_right`` /
            frame ``hand_right`` is the swing hand, whichever physical hand swings).
    """

    controller: str = DEFAULT_CONTROLLER
    controller_options: SwingControllerOptions = field(
        default_factory=lambda: SwingControllerOptions(pid=CascadedPidParams(feedforward=True))
    )
    hold_pid: CascadedPidParams = field(default_factory=lambda: CascadedPidParams(feedforward=True))
    controller_params: RobotParams | None = None
    zero_torque: bool = False
    time_step_s: float = DEFAULT_TIME_STEP_S
    sequencer: SequencerParams = field(default_factory=SequencerParams)
    gripper: GripperParams = field(default_factory=GripperParams)
    log_period_s: float = 1e-3
    pushes: tuple[tuple[Push, ...], ...] = ()
    sensing: SensingOptions = TRUE_STATE
    fused: bool = True

    def __post_init__(self) -> None:
        owner = "TraverseOptions"
        if not isinstance(self.sensing, SensingOptions):
            raise ValueError(f"{owner}.sensing = {self.sensing!r}: must be a SensingOptions")
        try:
            pushes = tuple(tuple(swing) for swing in self.pushes)
        except TypeError:
            raise ValueError(
                f"{owner}.pushes = {self.pushes!r}: must be one sequence of Push per swing"
            ) from None
        for k, swing in enumerate(pushes):
            for push in swing:
                if not isinstance(push, Push):
                    raise ValueError(f"{owner}.pushes[{k}]: {push!r} is not a Push")
        object.__setattr__(self, "pushes", pushes)
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"{owner}.controller = {self.controller!r}: unknown controller; choose one of "
                f"{', '.join(CONTROLLERS)}"
            )
        if not isinstance(self.controller_options, SwingControllerOptions):
            raise ValueError(
                f"{owner}.controller_options = {self.controller_options!r}: must be a SwingControllerOptions"
            )
        check_alpha(self.controller, self.controller_options.alpha, owner)
        if not isinstance(self.hold_pid, CascadedPidParams) or not self.hold_pid.feedforward:
            raise ValueError(
                f"{owner}.hold_pid = {self.hold_pid!r}: must be a CascadedPidParams with feedforward=True "
                "(the hold torque is fed forward)"
            )
        if self.controller_params is not None and not isinstance(self.controller_params, RobotParams):
            raise ValueError(
                f"{owner}.controller_params = {self.controller_params!r}: must be RobotParams or None "
                "(the plant's robot)"
            )
        for name in ("zero_torque", "fused"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{owner}.{name} = {getattr(self, name)!r}: must be True or False")
        check_positive(owner, "time_step_s", self.time_step_s, "s")
        check_positive(owner, "log_period_s", self.log_period_s, "s")
        if not isinstance(self.sequencer, SequencerParams):
            raise ValueError(f"{owner}.sequencer = {self.sequencer!r}: must be a SequencerParams")
        if not isinstance(self.gripper, GripperParams):
            raise ValueError(f"{owner}.gripper = {self.gripper!r}: must be a GripperParams")

    @property
    def runs_fused(self) -> bool:
        """The 1 kHz path runs in one :class:`~brach_drake.traverse.core.TraverseCore` (``fused``)."""
        period = self.sequencer.period_s
        return (
            self.fused
            and self.controller == "pid"
            and not self.zero_torque
            and self.sensing.true_state
            and self.sensing.actuator_delay_s == 0.0
            and self.controller_options.pid.feedforward
            and self.gripper.period_s == period
            and self.controller_options.pid.period_s == period
            and self.hold_pid.period_s == period
            and self.time_step_s == period  # the plant steps once per sample (the core's torque and
            and self.log_period_s == period  # ladder state hold from one sample to the next)
        )


@dataclass
class TraverseParts:
    """Named subsystems of the traverse diagram (``controller``, ``hold_pid`` and ``chain`` None with zero
    torque). On the fused path (``TraverseOptions.runs_fused``) ``core`` is the
    :class:`~brach_drake.traverse.core.TraverseCore`, which is also the ``grippers`` (its ``holds``) and the
    ``sequencer`` (its state, records and phase); ``controller``, ``hold_pid``, ``torque_map`` and
    ``chain`` are None.

    ``logs``: name -> VectorLogSink of ``ladder_state``, ``torque`` (physical shoulder torques),
    ``gripper_state`` and ``sequencer_state``.
    """

    ladder_plant: LadderPlant
    grippers: Grippers | TraverseCore
    sequencer: Sequencer | TraverseCore
    controller: SwingController | None
    hold_pid: CascadedPid | None
    torque_map: SwingTorqueMap | None
    logs: dict
    chain: ControllerChain | None = None
    core: TraverseCore | None = None


def build_traverse_diagram(
    params: RobotParams,
    ladder: Ladder,
    plans,
    options: TraverseOptions | None = None,
    meshcat=None,
):
    """The ladder plant, grippers, sequencer and controllers of a traverse (module docstring).

    The plant's default state is the robot at rest in swing 0's q0 on bars 1 (left hand) and 0 (right);
    the grippers' initial holds are :data:`INITIAL_HOLDS`. With ``meshcat`` the robot is drawn there
    (:func:`~brach_drake.traverse.animation.add_traverse_visualizer`). Returns (diagram, TraverseParts).
    """
    opts = options or TraverseOptions()
    if not isinstance(opts, TraverseOptions):
        raise ValueError(f"build_traverse_diagram: options = {opts!r}: must be a TraverseOptions")
    builder = DiagramBuilder()
    pushed = any(opts.pushes)
    lp = add_ladder_plant(
        builder, params, ladder, opts.time_step_s, external_forces=pushed,
        interface_actuates=not opts.runs_fused,
    )  # fmt: skip
    retries = not opts.zero_torque and opts.controller in RETRYING_CONTROLLERS
    seq_params = opts.sequencer if retries else replace(opts.sequencer, max_attempts=1)
    nominal = opts.controller_params or params
    if opts.runs_fused:
        return _build_fused(builder, lp, params, ladder, plans, opts, seq_params, nominal, meshcat)
    sequencer = builder.AddNamedSystem(
        "sequencer", Sequencer(params, ladder, plans, seq_params, model_params=nominal)
    )
    _set_default_positions(lp, params, ladder, sequencer.plans[0])
    grippers = builder.AddNamedSystem("grippers", Grippers(lp, opts.gripper, INITIAL_HOLDS))
    tmap = builder.AddNamedSystem("torque_map", SwingTorqueMap())
    signals = add_signal_demultiplexer(builder, sequencer)  # the sequencer's signal ports, split in C++
    builder.Connect(lp.ladder_state_port, grippers.GetInputPort("ladder_state"))
    builder.Connect(grippers.GetOutputPort("jaw_forces"), lp.jaw_forces_port)
    if pushed:
        pushes = builder.AddNamedSystem("pushes", SwingPushes(lp.plant, opts.pushes))
        builder.Connect(signals["swing_clock"], pushes.GetInputPort("swing_clock"))
        builder.Connect(pushes.GetOutputPort("spatial_forces"), lp.external_forces_port)
    builder.Connect(lp.ladder_state_port, sequencer.GetInputPort("ladder_state"))
    builder.Connect(grippers.GetOutputPort("gripper_state"), sequencer.GetInputPort("gripper_state"))
    builder.Connect(signals["gripper_command"], grippers.GetInputPort("command"))
    builder.Connect(signals["holding_hand"], tmap.GetInputPort("holding_hand"))
    builder.Connect(signals["swing_active"], tmap.GetInputPort("swing_active"))
    controller = hold = chain = None
    prediction = None  # the swing controller's predicted catch time, if it has one
    if opts.zero_torque:
        zero = builder.AddNamedSystem("zero_torque", ConstantVectorSource(np.zeros(2)))
        for port in ("u_swing", "u_hold"):
            builder.Connect(zero.get_output_port(), tmap.GetInputPort(port))
    else:
        chain = add_controller_chain(
            builder,
            opts.controller,
            sequencer.plans,
            sequencer.GetOutputPort("swing_state"),
            tmap.GetInputPort("u_swing"),
            signals["swing_clock"],
            SwingModel(nominal),
            opts.controller_options,
            opts.sensing,
            role=signals["holding_hand"],
            name_prefix="swing_",
        )
        controller = chain.controller
        if retries != (controller.attempt is not None):
            raise RuntimeError(  # the registry and the controllers' ports disagree: a programming error
                f"build_traverse_diagram: controller {opts.controller!r} "
                f"{'has no' if retries else 'has an'} 'attempt' input, against RETRYING_CONTROLLERS"
            )
        prediction = controller.predicted_catch_time_s
        if controller.attempt is not None:
            builder.Connect(signals["attempt"], controller.attempt)
        if controller.predicted_catch_gap_m is not None:
            builder.Connect(controller.predicted_catch_gap_m, sequencer.GetInputPort("predicted_catch_gap_m"))
        hold = builder.AddNamedSystem("hold_pid", CascadedPid(opts.hold_pid, gated=True))
        builder.Connect(chain.x_hat, hold.GetInputPort("state"))
        for port in ("q_desired", "v_desired"):
            builder.Connect(signals[port], hold.GetInputPort(port))
        builder.Connect(signals["u_feedforward"], hold.GetInputPort("u_feedforward"))
        builder.Connect(signals["hold_active"], hold.GetInputPort("active"))
        builder.Connect(hold.GetOutputPort("torque"), tmap.GetInputPort("u_hold"))
    if prediction is None:  # close at the plan's T
        nan = builder.AddNamedSystem("plan_catch_time", ConstantVectorSource([np.nan]))
        prediction = nan.get_output_port()
    builder.Connect(prediction, sequencer.GetInputPort("predicted_catch_time_s"))
    builder.Connect(tmap.GetOutputPort("u"), lp.torque_port)
    torque = tmap.GetOutputPort("u")
    logs = _add_logs(builder, lp.ladder_state_port, torque, grippers, sequencer, opts.log_period_s)
    if meshcat is not None:
        add_traverse_visualizer(builder, lp, meshcat)
    diagram = builder.Build()
    return diagram, TraverseParts(lp, grippers, sequencer, controller, hold, tmap, logs, chain)


def _set_default_positions(lp: LadderPlant, params: RobotParams, ladder: Ladder, plan) -> None:
    """The plant's default state: at rest in swing 0's q0 on bars 1 (left hand) and 0 (right)."""
    x0 = initial_ladder_state(params, ladder, plan)
    lp.plant.SetDefaultPositions(x0[: LADDER_STATE.slice("q_swing").stop])  # the positions: hand, q_swing


def _add_logs(builder: DiagramBuilder, ladder_state, torque, grippers, sequencer, dt: float) -> dict:
    """The traverse's logs (TraverseParts.logs), sampled every ``dt`` s."""
    return {
        "ladder_state": LogVectorOutput(ladder_state, builder, dt),
        "torque": LogVectorOutput(torque, builder, dt),
        "gripper_state": LogVectorOutput(grippers.GetOutputPort("gripper_state"), builder, dt),
        "sequencer_state": LogVectorOutput(sequencer.GetOutputPort("sequencer_state"), builder, dt),
    }


def _build_fused(builder, lp, params, ladder, plans, opts: TraverseOptions, seq_params, nominal, meshcat):
    """The diagram of :func:`build_traverse_diagram` with its 1 kHz path in one
    :class:`~brach_drake.traverse.core.TraverseCore`."""
    core = builder.AddNamedSystem(
        "traverse_core",
        TraverseCore(
            params, ladder, plans, seq_params, opts.gripper, INITIAL_HOLDS, opts.controller_options.pid,
            opts.hold_pid, model_params=nominal,
        ),
    )  # fmt: skip
    _set_default_positions(lp, params, ladder, core.plans[0])
    builder.Connect(lp.plant.get_state_output_port(), core.GetInputPort("plant_state"))
    builder.Connect(core.GetOutputPort("jaw_forces"), lp.jaw_forces_port)
    builder.Connect(core.GetOutputPort("u"), lp.torque_port)  # for the interface's (unused) actuation
    builder.Connect(core.GetOutputPort("actuation"), lp.plant_actuation_port)
    builder.Connect(lp.interface.GetOutputPort("root"), core.GetInputPort("root"))
    if any(opts.pushes):
        pushes = builder.AddNamedSystem("pushes", SwingPushes(lp.plant, opts.pushes))
        builder.Connect(core.GetOutputPort("swing_clock"), pushes.GetInputPort("swing_clock"))
        builder.Connect(pushes.GetOutputPort("spatial_forces"), lp.external_forces_port)
    state, torque = core.GetOutputPort("ladder_state"), core.GetOutputPort("u")
    logs = _add_logs(builder, state, torque, core, core, opts.log_period_s)
    if meshcat is not None:
        add_traverse_visualizer(builder, lp, meshcat)
    diagram = builder.Build()
    return diagram, TraverseParts(lp, core, core, None, None, None, logs, None, core)
