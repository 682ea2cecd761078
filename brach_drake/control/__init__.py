"""Tracking control of a swing (paper, Sec. V): u = u_config + alpha u_task."""

from .iol import IolParams, IolTerms, TaskSpaceIol, damped_inverse, iol_law
from .pid import CascadedPid, CascadedPidParams, PidGains, PidLawState, cascaded_pid_law
from .reference import ReferenceTrajectories, SwingClock, SwingReference
from .tracking import (
    DisturbanceExperiment,
    TrackedSwingOptions,
    TrackedSwingParts,
    TrackingResult,
    build_tracked_swing_diagram,
    run_disturbance_experiment,
    scaled_pid_params,
    simulate_tracked_swing,
)
from .wiring import (
    CONTROLLERS,
    DEFAULT_ALPHA,
    DEFAULT_CONTROLLER,
    SwingController,
    SwingControllerOptions,
    add_swing_controller,
)

__all__ = [
    "CascadedPid",
    "CascadedPidParams",
    "PidGains",
    "PidLawState",
    "cascaded_pid_law",
    "IolParams",
    "IolTerms",
    "TaskSpaceIol",
    "damped_inverse",
    "iol_law",
    "ReferenceTrajectories",
    "SwingReference",
    "TrackedSwingOptions",
    "TrackedSwingParts",
    "TrackingResult",
    "CONTROLLERS",
    "DEFAULT_ALPHA",
    "DEFAULT_CONTROLLER",
    "SwingClock",
    "SwingController",
    "SwingControllerOptions",
    "add_swing_controller",
    "build_tracked_swing_diagram",
    "scaled_pid_params",
    "simulate_tracked_swing",
    "DisturbanceExperiment",
    "run_disturbance_experiment",
]
