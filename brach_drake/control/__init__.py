"""Tracking control of a swing (paper, Sec. V): u = u_config + alpha u_task."""

from .iol import IolParams, IolTerms, TaskSpaceIol, damped_inverse, iol_law
from .pid import CascadedPid, CascadedPidParams, PidGains, PidLawState, cascaded_pid_law
from .reference import ReferenceTrajectories, SwingReference
from .tracking import (
    DisturbanceExperiment,
    TrackedSwingParts,
    TrackingResult,
    TrackingSubsystems,
    add_tracking_controller,
    build_tracked_swing_diagram,
    run_disturbance_experiment,
    scaled_pid_params,
    simulate_tracked_swing,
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
    "TrackedSwingParts",
    "TrackingResult",
    "TrackingSubsystems",
    "add_tracking_controller",
    "build_tracked_swing_diagram",
    "scaled_pid_params",
    "simulate_tracked_swing",
    "DisturbanceExperiment",
    "run_disturbance_experiment",
]
