"""One way to plug a swing controller into a diagram, chosen by name: single swings and traverses alike.

The contract every swing controller meets (a LeafSystem, or a few wired together):

* input ``x_hat`` (6): the state estimate in the swing coordinates of the current swing,
  [q1, q2, q3, v1, v2, v3] (rad, rad/s), the holding hand at the origin;
* input ``swing_clock`` (2): [swing_index, time since that swing started (s)], swing_index = -1
  (:data:`~brach_drake.control.reference.NO_SWING`) while no swing is active. A single swing gets it from
  :class:`~brach_drake.control.reference.SwingClock`, a traverse from its sequencer;
* output ``u`` (2): the saturated shoulder torques [tau2, tau3] (N m) of the swing model;
* optionally an output ``predicted_catch_time_s`` (1): when the controller expects the swing hand to be
  nearest the target bar (s since the swing started), for a time-adaptive catch, and
  ``predicted_catch_gap_m`` (1): the distance there (m), for an early miss report;
* optionally an input ``attempt`` (1): the catch attempt (1 first); an increase makes the controller re-plan
  to a later catch after a miss. Only these controllers (:data:`RETRYING_CONTROLLERS`) retry.

:func:`add_swing_controller` adds the controller named ``name`` (one of :data:`CONTROLLERS`) to a builder,
connects ``x_hat`` and ``swing_clock``, and returns a :class:`SwingController` whose ``u`` port the caller
connects to the actuation (the swing model's, a delay's, or the traverse's torque map).

* ``pid``: the paper's u_config, a :class:`~brach_drake.control.pid.CascadedPid` on the active swing's
  references (:class:`~brach_drake.control.reference.SwingReference`), idle while no swing is active;
* ``pid_iol``: u_config + alpha u_task (paper, Sec. V-A), the task-space term
  (:class:`~brach_drake.control.iol.TaskSpaceIol`) added before the PID's saturation, so the sum is
  saturated once and the PID's anti-windup sees the saturation of the total torque, exactly like the
  firmware's law (``embedded/firmware/controller_defaults.h``);
* ``tvlqr``: :class:`~brach_drake.control.tvlqr.TvlqrTracker`, u = u*(t) + K(t) (x_hat - x*(t)) with
  finite-horizon LQR tracking gains;
* ``mpc``: :class:`~brach_drake.control.mpc.SwingMpc`, shrinking-horizon iLQR re-plans from x_hat, which
  also exports its predicted catch time and gap for the time-adaptive close, and takes the ``attempt``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort, PortDataType, System
from pydrake.systems.primitives import Gain

from ..model import SwingModel
from ..params import check_positive
from ..planning import SwingPlan
from .controller import SwingController
from .iol import IolParams, TaskSpaceIol
from .mpc import MpcOptions, add_mpc_controller
from .pid import CascadedPid, CascadedPidParams
from .reference import SWING_CLOCK, ReferenceTrajectories, SwingReference, as_references
from .tvlqr import DEFAULT_TRACKING_WEIGHTS, GAIN_SOURCES, TrackingWeights, add_tvlqr_controller

__all__ = [
    "CONTROLLERS",
    "RETRYING_CONTROLLERS",
    "DEFAULT_CONTROLLER",
    "DEFAULT_ALPHA",
    "SwingController",
    "SwingControllerOptions",
    "add_swing_controller",
    "check_actuation_port",
    "check_alpha",
    "check_port",
]

CONTROLLERS = ("pid", "pid_iol", "tvlqr", "mpc")
"""The swing controllers, by name."""

RETRYING_CONTROLLERS = ("mpc",)
"""The controllers with an ``attempt`` input: they re-plan after a miss (the others' miss ends the swing)."""

DEFAULT_CONTROLLER = "pid"
"""The paper's baseline and the firmware's default (``BD_IOL_ALPHA`` 0: u_config alone)."""

X_HAT_SIZE, SWING_CLOCK_SIZE, U_SIZE = 6, SWING_CLOCK.size, 2
_LAYOUT = {
    X_HAT_SIZE: "x_hat = [q1, q2, q3, v1, v2, v3]",
    SWING_CLOCK_SIZE: "swing_clock = [swing_index, time since the swing started]",
}


DEFAULT_ALPHA = 1.0
"""The weight of u_task in ``pid_iol`` when none is given (the paper's disturbance experiment)."""


@dataclass(frozen=True)
class SwingControllerOptions:
    """Parameters of the swing controllers (each controller reads its own).

    Attributes:
        pid: the cascaded PID of ``pid`` and ``pid_iol`` (default: the firmware's); its torque limit
            (``pid.tau_max``, by default the robot's motor) saturates every controller.
        iol: the task-space term's gains (``pid_iol``).
        alpha: weight of u_task in ``pid_iol`` (> 0); None: :data:`DEFAULT_ALPHA`. Only ``pid_iol`` has a
            u_task term: :func:`add_swing_controller` refuses an alpha for any other controller.
        tvlqr_gains, tvlqr_weights: ``tvlqr``'s gain source (``lqr`` or ``ilqr``) and LQR weights.
        mpc: ``mpc``'s options (its torque limit is replaced by ``pid.tau_max``).
    """

    pid: CascadedPidParams = field(default_factory=CascadedPidParams)
    iol: IolParams = field(default_factory=IolParams)
    alpha: float | None = None
    tvlqr_gains: str = "lqr"
    tvlqr_weights: TrackingWeights = DEFAULT_TRACKING_WEIGHTS
    mpc: MpcOptions = field(default_factory=MpcOptions)

    def __post_init__(self) -> None:
        owner = "SwingControllerOptions"
        for name, kind in (("pid", CascadedPidParams), ("iol", IolParams), ("tvlqr_weights", TrackingWeights),
                           ("mpc", MpcOptions)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"{owner}.{name} = {getattr(self, name)!r}: must be a {kind.__name__}")
        if self.alpha is not None:
            check_positive(owner, "alpha", self.alpha, "the weight of u_task in 'pid_iol'")
        if self.tvlqr_gains not in GAIN_SOURCES:
            raise ValueError(
                f"{owner}.tvlqr_gains = {self.tvlqr_gains!r}: choose one of {', '.join(GAIN_SOURCES)}"
            )

    @property
    def iol_alpha(self) -> float:
        """The weight of u_task of ``pid_iol``."""
        return DEFAULT_ALPHA if self.alpha is None else float(self.alpha)

    @property
    def torque_limit_nm(self) -> float:
        """|u| <= this for every controller (inf: no limit)."""
        return self.pid.tau_max


def _describe(port) -> str:
    return f"'{port.get_system().get_name()}.{port.get_name()}'"


def check_port(builder: DiagramBuilder, port, kind, size: int, what: str, owner: str) -> None:
    """Raise ValueError unless ``port`` is a vector ``kind`` port of ``size`` of a system in ``builder``."""
    if not isinstance(port, kind):
        raise ValueError(f"{owner}: {what} must be a pydrake {kind.__name__}, got {type(port).__name__}")
    if port.get_data_type() != PortDataType.kVectorValued or port.size() != size:
        layout = f" ({_LAYOUT[size]})" if size in _LAYOUT else ""
        raise ValueError(
            f"{owner}: {what} {_describe(port)} has size {port.size()}; expected a vector port of size "
            f"{size}{layout}"
        )
    system = port.get_system()
    if not any(s is system for s in builder.GetSystems()):
        raise ValueError(f"{owner}: {what} {_describe(port)} belongs to a system that is not in this builder")


# factory(builder, plans, x_hat, swing_clock, controller_model, options, name_prefix): plans as given
# (SwingPlan or ReferenceTrajectories each), ports already checked.
_Factory = Callable[
    [DiagramBuilder, list, OutputPort, OutputPort, SwingModel, SwingControllerOptions, str],
    SwingController,
]


def _add_pid_family(with_iol: bool) -> _Factory:
    def add(builder, plans, x_hat, swing_clock, model, options, prefix) -> SwingController:
        name = "pid_iol" if with_iol else "pid"
        ref = builder.AddNamedSystem(f"{prefix}reference", SwingReference(plans))
        pid = builder.AddNamedSystem(
            f"{prefix}cascaded_pid", CascadedPid(options.pid, u_add_input=with_iol, gated=True)
        )
        builder.Connect(swing_clock, ref.GetInputPort("swing_clock"))
        builder.Connect(ref.GetOutputPort("active"), pid.GetInputPort("active"))
        builder.Connect(x_hat, pid.GetInputPort("state"))
        builder.Connect(ref.GetOutputPort("q_desired"), pid.GetInputPort("q_desired"))
        builder.Connect(ref.GetOutputPort("v_desired"), pid.GetInputPort("v_desired"))
        if options.pid.feedforward:
            builder.Connect(ref.GetOutputPort("u_desired"), pid.GetInputPort("u_feedforward"))
        systems: dict[str, System] = {"reference": ref, "pid": pid}
        if with_iol:
            iol = builder.AddNamedSystem(f"{prefix}task_space_iol", TaskSpaceIol(model, options.iol))
            builder.Connect(x_hat, iol.GetInputPort("state"))
            for port in ("p_desired", "pdot_desired", "pddot_desired"):
                builder.Connect(ref.GetOutputPort(port), iol.GetInputPort(port))
            gain = builder.AddNamedSystem(f"{prefix}alpha", Gain(options.iol_alpha, U_SIZE))
            builder.Connect(iol.GetOutputPort("u_task"), gain.get_input_port())
            builder.Connect(gain.get_output_port(), pid.GetInputPort("u_add"))
            systems.update(iol=iol, alpha=gain)
        return SwingController(name, systems, pid.GetOutputPort("torque"), options.pid.tau_max)

    return add


# name -> factory (the same signature for every controller)
_FACTORIES: dict[str, _Factory] = {
    "pid": _add_pid_family(with_iol=False),
    "pid_iol": _add_pid_family(with_iol=True),
    "tvlqr": add_tvlqr_controller,
    "mpc": add_mpc_controller,
}


def add_swing_controller(
    builder: DiagramBuilder,
    name: str,
    plans: Sequence | object,
    x_hat: OutputPort,
    swing_clock: OutputPort,
    controller_model: SwingModel,
    options: SwingControllerOptions | None = None,
    name_prefix: str = "",
) -> SwingController:
    """Add the swing controller ``name`` (one of :data:`CONTROLLERS`) for ``plans`` and connect its inputs.

    Args:
        builder: the diagram under construction.
        name: the controller's name.
        plans: the swings' plans (SwingPlan or ReferenceTrajectories), indexed by ``swing_clock[0]``;
            one plan for a single swing.
        x_hat: output port (6) of the state estimate in swing coordinates (module docstring).
        swing_clock: output port (2) of [swing_index, time since the swing started].
        controller_model: the controller's own SwingModel (may differ from the simulated plant).
        options: the controllers' parameters (default :class:`SwingControllerOptions`).
        name_prefix: prefix of the added systems' names.

    Returns the :class:`SwingController`; connect its ``u`` to the actuation. Raises ValueError at build
    time for an unknown or unavailable name, wrong port types or sizes, foreign ports, a wrong model type
    or wrong options.
    """
    owner = "add_swing_controller"
    if not isinstance(builder, DiagramBuilder):
        raise ValueError(f"{owner}: builder must be a DiagramBuilder, got {type(builder).__name__}")
    if name not in _FACTORIES:
        raise ValueError(f"{owner}: unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    check_port(builder, x_hat, OutputPort, X_HAT_SIZE, "x_hat", owner)
    check_port(builder, swing_clock, OutputPort, SWING_CLOCK_SIZE, "swing_clock", owner)
    if not isinstance(controller_model, SwingModel):
        raise ValueError(
            f"{owner}: controller_model must be a SwingModel, got {type(controller_model).__name__}"
        )
    options = SwingControllerOptions() if options is None else options
    if not isinstance(options, SwingControllerOptions):
        raise ValueError(f"{owner}: options must be a SwingControllerOptions, got {options!r}")
    check_alpha(name, options.alpha, owner)
    plans = [plans] if isinstance(plans, (SwingPlan, ReferenceTrajectories)) else list(plans)
    as_references(plans)  # validates: each a SwingPlan or ReferenceTrajectories, at least one
    return _FACTORIES[name](builder, plans, x_hat, swing_clock, controller_model, options, name_prefix)


def check_alpha(name: str, alpha, owner: str) -> None:
    """Raise ValueError if ``alpha`` (not None) is given for a controller other than ``pid_iol``."""
    if alpha is not None and name != "pid_iol":
        raise ValueError(
            f"{owner}: alpha = {alpha!r} is the weight of u_task, which only controller 'pid_iol' has; "
            f"controller {name!r} does not use it (leave alpha unset, or choose 'pid_iol')"
        )


def check_actuation_port(builder: DiagramBuilder, port, owner: str) -> None:
    """Raise ValueError unless ``port`` is an unconnected 2-vector input port of a system in ``builder``."""
    check_port(builder, port, InputPort, U_SIZE, "actuation_port", owner)
    if builder.IsConnectedOrExported(port):
        raise ValueError(
            f"{owner}: actuation_port {_describe(port)} is already connected or exported; the controller "
            "must be its only driver"
        )
