"""What a simulated traverse produced: per-swing summaries and the logs, decoded by name."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import Ladder, RobotParams
from .gripper import GRIPPER, GRIPPER_STATE, GripperMode
from .plans import swing_geometry
from .plant import LADDER_STATE, hand_positions
from .sequencer import Phase, SwingStatus

__all__ = ["SwingSummary", "TraverseResult", "collect_result"]


@dataclass(frozen=True)
class SwingSummary:
    """One swing of a traverse (SI units). ``energy_j`` = integral of |tau qdot| over both shoulders from
    release to catch (the motors' absolute mechanical work: braking counts as spent, as in motors without
    regeneration); ``positive_work_j`` = integral of max(tau qdot, 0); ``jaw_work_j``: the catching jaws'.
    ``attempts``: catch attempts begun (the swing was caught on the last one if ``caught``);
    ``early_misses``: attempts reported missed before closing; the hand error, speed and ``t_catch_s`` are
    those of the last closing."""

    index: int
    caught: bool
    hand_error_m: float
    hand_speed_mps: float
    duration_s: float
    energy_j: float
    positive_work_j: float
    jaw_work_j: float
    spacing_m: float
    height_m: float
    t_release_s: float
    t_catch_s: float
    attempts: int = 1
    early_misses: int = 0

    @property
    def caught_on_attempt(self) -> int | None:
        """The attempt that caught the bar (1 first), None if missed."""
        return self.attempts if self.caught else None

    def to_dict(self) -> dict:
        return {
            "index": self.index,
            "caught": bool(self.caught),
            "hand_error_m": self.hand_error_m,
            "hand_speed_mps": self.hand_speed_mps,
            "duration_s": self.duration_s,
            "energy_j": self.energy_j,
            "positive_work_j": self.positive_work_j,
            "jaw_work_j": self.jaw_work_j,
            "spacing_m": self.spacing_m,
            "height_m": self.height_m,
            "t_release_s": self.t_release_s,
            "t_catch_s": self.t_catch_s,
            "attempts": self.attempts,
            "caught_on_attempt": self.caught_on_attempt,
            "early_misses": self.early_misses,
        }


@dataclass(frozen=True)
class TraverseResult:
    """A simulated traverse: per-swing summaries and the logs (sampled every log period).

    Logs: ``t`` (n,); ``x`` (n, 10) physical ladder states (:data:`~.plant.LADDER_STATE`); ``u`` (n, 2)
    shoulder torques (left, right), N m; ``gripper`` (n, m) gripper states (:data:`~.gripper.GRIPPER_STATE`);
    ``sequencer`` (n, m) sequencer states; ``hands`` (n, 2, 2) world (x, z) of the left and right hand;
    ``energy`` (n,) total mechanical energy (J); ``hold_switches``: (time, (bar left, bar right)) at
    each change of the grippers' holds. ``max_attempts``: catch attempts allowed per swing (1: the
    controller does not retry).
    """

    params: RobotParams
    ladder: Ladder
    swings: list[SwingSummary]
    phase_final: Phase
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    gripper: np.ndarray
    sequencer: np.ndarray
    hands: np.ndarray
    energy: np.ndarray
    hold_switches: list
    wall_time_s: float
    sim_time_s: float
    max_attempts: int = 1

    @property
    def all_caught(self) -> bool:
        return bool(self.swings) and all(s.caught for s in self.swings)

    @property
    def wall_per_sim_s(self) -> float:
        return self.wall_time_s / self.sim_time_s if self.sim_time_s > 0 else float("nan")

    def gripper_modes(self) -> np.ndarray:
        """(n, 2) the ``GripperMode`` of the left and right gripper at each sample."""
        return np.column_stack(
            [GRIPPER.read(GRIPPER_STATE.read(self.gripper, hand), "mode") for hand in GRIPPER_STATE.fields]
        )

    def gripper_field(self, field: str) -> np.ndarray:
        """(n, 2) one field of :data:`~.gripper.GRIPPER` for the left and right gripper at each sample."""
        return np.column_stack(
            [GRIPPER.read(GRIPPER_STATE.read(self.gripper, hand), field) for hand in GRIPPER_STATE.fields]
        )

    def to_dict(self) -> dict:
        return {
            "all_caught": self.all_caught,
            "swings": [s.to_dict() for s in self.swings],
            "final_phase": self.phase_final.name,
            "max_attempts": self.max_attempts,
            "wall_time_s": self.wall_time_s,
            "sim_time_s": self.sim_time_s,
            "wall_per_sim_s": self.wall_per_sim_s,
        }


def _holds_log(gripper: np.ndarray) -> np.ndarray:
    modes = np.column_stack(
        [GRIPPER.read(GRIPPER_STATE.read(gripper, h), "mode") for h in GRIPPER_STATE.fields]
    )
    bars = np.column_stack(
        [GRIPPER.read(GRIPPER_STATE.read(gripper, h), "bar") for h in GRIPPER_STATE.fields]
    )
    return np.where(np.round(modes) == GripperMode.CLOSED, np.round(bars), -1).astype(int)


def collect_result(params, ladder, parts, context, wall_time_s: float, sim_time_s: float) -> TraverseResult:
    """Decode the logs and the sequencer's records in ``context`` (the traverse diagram's root context)."""
    logs = {k: v.FindLog(context) for k, v in parts.logs.items()}
    t = logs["ladder_state"].sample_times()
    n = min(len(t), logs["torque"].num_samples())
    t = t[:n]
    x = logs["ladder_state"].data().T[:n]
    u = logs["torque"].data().T[:n]
    g = logs["gripper_state"].data().T[:n]
    s = logs["sequencer_state"].data().T[:n]
    hands = np.array([hand_positions(params, xi) for xi in x]).reshape(n, 2, 2)
    plant = parts.ladder_plant.plant
    scratch = plant.CreateDefaultContext()  # left-rooted: the physical state is its own state
    energy = np.empty(n)
    for i, xi in enumerate(x):
        plant.SetPositionsAndVelocities(scratch, xi)
        energy[i] = plant.CalcKineticEnergy(scratch) + plant.CalcPotentialEnergy(scratch)
    seq = parts.sequencer
    seq_xd = seq.state(seq.GetMyContextFromRoot(context))
    power = (
        u * LADDER_STATE.read(x, "shoulder_velocities") if n else np.zeros((0, 2))
    )  # tau qdot per shoulder
    dt = np.diff(t, prepend=t[0]) if n else t
    summaries = []
    for rec in seq.records(seq_xd):
        k = rec.index
        spacing, height, _ = swing_geometry(ladder, k)
        if rec.status == SwingStatus.PENDING and rec.t_release_s == 0.0 and k > 0:
            continue  # never started
        t1 = rec.t_catch_s if rec.t_catch_s > 0 else (t[-1] if n else 0.0)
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
                rec.jaw_work_j,
                spacing,
                height,
                rec.t_release_s,
                rec.t_catch_s,
                rec.attempts,
                rec.early_misses,
            )
        )
    holds = _holds_log(g) if n else np.zeros((0, 2), int)
    changes = np.flatnonzero(np.any(np.diff(holds, axis=0) != 0, axis=1)) + 1 if n > 1 else []
    switches = [(float(t[i]), (int(holds[i, 0]), int(holds[i, 1]))) for i in changes]
    return TraverseResult(
        params,
        ladder,
        summaries,
        seq.phase_of(seq_xd),
        t,
        x,
        u,
        g,
        s,
        hands,
        energy,
        switches,
        wall_time_s,
        sim_time_s,
        seq.sp.max_attempts,
    )
