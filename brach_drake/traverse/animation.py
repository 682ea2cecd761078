"""Meshcat animations of a traverse that a person can read: the physical robot seen from the side.

The dynamics plant is rooted at the holding hand and relabels its arms after a catch
(:mod:`brach_drake.traverse.plant`), so drawing it directly would swap the arms' colours at each catch. The
animation draws a separate, kinematic copy of the robot and the bars (left-rooted, never relabelled) posed
from the physical ladder state, in its own SceneGraph.
"""

from __future__ import annotations

from pydrake.all import (
    DiagramBuilder,
    MeshcatVisualizer,
    MultibodyPlant,
    MultibodyPositionToGeometryPose,
    SceneGraph,
)

from .plant import LadderPlant, add_robot_and_bars

__all__ = ["add_traverse_visualizer"]


def add_traverse_visualizer(builder: DiagramBuilder, ladder_plant: LadderPlant, meshcat) -> MeshcatVisualizer:
    """Draw the physical robot and the bars of ``ladder_plant`` in ``meshcat`` (module docstring)."""
    scene_graph = builder.AddNamedSystem("animation_scene_graph", SceneGraph())
    plant = MultibodyPlant(time_step=0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    add_robot_and_bars(plant, ladder_plant.params, ladder_plant.ladder)
    plant.Finalize()
    to_pose = builder.AddNamedSystem(
        "animation_pose", MultibodyPositionToGeometryPose(plant, input_multibody_state=True)
    )
    builder.Connect(ladder_plant.ladder_state_port, to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    return MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
