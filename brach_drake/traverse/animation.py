"""Meshcat animations of a traverse that a person can read: the physical robot seen from the side.

The dynamics plant is rooted at the holding hand and relabels its arms after a catch
(:mod:`brach_drake.traverse.plant`), so drawing it directly would swap the arms' colours at each catch. The
animation draws a separate, kinematic copy of the robot and the bars (left-rooted, never relabelled) posed
from the physical ladder state, in its own SceneGraph.
"""

from __future__ import annotations

import numpy as np
from pydrake.all import (
    DiagramBuilder,
    MeshcatVisualizer,
    MultibodyPlant,
    MultibodyPositionToGeometryPose,
    SceneGraph,
)

from ..params import Ladder, RobotParams
from .plant import LadderPlant, add_robot_and_bars

__all__ = ["add_traverse_visualizer", "side_view_bounds", "set_side_view"]

DRAWN_BAR_LENGTH_M = 0.06
"""Length of the drawn bars (m): short, so that seen end-on in perspective they stay small discs."""
MARGIN_M = 0.05
"""Space left around the robot's reach in the side view (m)."""
MESHCAT_FOV_DEG = 75.0
"""Vertical field of view of Meshcat's default perspective camera (three.js), degrees."""
MIN_ASPECT = 4.0 / 3.0
"""The side view fits the ladder into any window at least this wide for its height."""


def side_view_bounds(params: RobotParams, ladder: Ladder) -> tuple[float, float, float, float]:
    """(x_min, x_max, z_min, z_max) in m of the world x-z plane the robot can reach along the whole ladder:
    the bars, an arm's length beyond the end bars and above the highest bar, and two arms and the body
    below the lowest."""
    bars = ladder.bar_positions
    reach = 2 * params.arm_length_m + params.body_length_m
    return (
        float(bars[:, 0].min()) - params.arm_length_m - MARGIN_M,
        float(bars[:, 0].max()) + params.arm_length_m + MARGIN_M,
        float(bars[:, 1].min()) - reach - MARGIN_M,
        float(bars[:, 1].max()) + params.arm_length_m + MARGIN_M,
    )


def set_side_view(meshcat, params: RobotParams, ladder: Ladder) -> None:
    """Look at the x-z plane square-on from the -Y side (world x to the right, z up), far enough to frame
    :func:`side_view_bounds` in a window of aspect >= ``MIN_ASPECT``; hide the floor grid and the axes
    (the robot hangs below z = 0, so a grid would cut through it and the bars)."""
    x0, x1, z0, z1 = side_view_bounds(params, ladder)
    xc, zc = 0.5 * (x0 + x1), 0.5 * (z0 + z1)
    half_height = max(0.5 * (z1 - z0), 0.5 * (x1 - x0) / MIN_ASPECT)
    distance = half_height / np.tan(np.radians(MESHCAT_FOV_DEG) / 2)
    meshcat.SetCameraPose([xc, -distance, zc], [xc, 0.0, zc])
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)


def add_traverse_visualizer(builder: DiagramBuilder, ladder_plant: LadderPlant, meshcat) -> MeshcatVisualizer:
    """Draw the physical robot and the bars of ``ladder_plant`` in ``meshcat`` (module docstring), seen
    from the side (:func:`set_side_view`)."""
    set_side_view(meshcat, ladder_plant.params, ladder_plant.ladder)
    scene_graph = builder.AddNamedSystem("animation_scene_graph", SceneGraph())
    plant = MultibodyPlant(time_step=0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    add_robot_and_bars(plant, ladder_plant.params, ladder_plant.ladder, DRAWN_BAR_LENGTH_M)
    plant.Finalize()
    to_pose = builder.AddNamedSystem(
        "animation_pose", MultibodyPositionToGeometryPose(plant, input_multibody_state=True)
    )
    builder.Connect(ladder_plant.ladder_state_port, to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    return MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
