"""Brachiation along a ladder: the ladder plant, grippers, sequencing, the traverse diagram, its simulator
and results (``docs/ladder.md``). Users need ``TraverseSimulator`` (or ``simulate_traverse()``)."""

from .diagram import INITIAL_HOLDS, SwingTorqueMap, TraverseOptions, TraverseParts, build_traverse_diagram
from .gripper import (
    GRIPPER,
    GRIPPER_STATE,
    HOLDS_CHANGED,
    GripperMode,
    GripperParams,
    GripperReading,
    Grippers,
)
from .plans import initial_ladder_state, plan_ladder, swing_geometry
from .plant import (
    LADDER_STATE,
    LEFT,
    RIGHT,
    LadderPlant,
    add_ladder_plant,
    build_ladder_diagram,
    hand_positions,
    hand_velocities,
    ladder_to_swing,
    reroot_state,
    swing_to_ladder,
    swing_torque_to_actuation,
)
from .results import SwingSummary, TraverseResult
from .sequencer import Phase, Sequencer, SequencerParams, SwingRecord, SwingStatus, hold_torque
from .simulator import LadderSimulator, TraverseSimulator, simulate_traverse

__all__ = [
    "INITIAL_HOLDS",
    "SwingTorqueMap",
    "TraverseOptions",
    "TraverseParts",
    "build_traverse_diagram",
    "GRIPPER",
    "GRIPPER_STATE",
    "HOLDS_CHANGED",
    "GripperMode",
    "GripperParams",
    "GripperReading",
    "Grippers",
    "initial_ladder_state",
    "plan_ladder",
    "swing_geometry",
    "LADDER_STATE",
    "LEFT",
    "RIGHT",
    "LadderPlant",
    "add_ladder_plant",
    "build_ladder_diagram",
    "hand_positions",
    "hand_velocities",
    "ladder_to_swing",
    "reroot_state",
    "swing_to_ladder",
    "swing_torque_to_actuation",
    "SwingSummary",
    "TraverseResult",
    "Phase",
    "Sequencer",
    "SequencerParams",
    "SwingRecord",
    "SwingStatus",
    "hold_torque",
    "LadderSimulator",
    "TraverseSimulator",
    "simulate_traverse",
]
