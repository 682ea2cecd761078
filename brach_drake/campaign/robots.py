"""The campaigns' two robots: the controllers' model (``--robot FILE``) and the plant's nominal robot
(``--plant FILE``, default the model), before each seed's mass/inertia mismatch.

A task carries a robot as its ``RobotParams.to_dict()`` under ``robot`` / ``plant`` only when the flag was
given, so a default run's task keys are those of the runs before the flags existed (their results resume).
"""

from __future__ import annotations

import argparse

from ..identify.robot_file import robot_from_dict
from ..params import PAPER_ROBOT, RobotParams
from ..scripts import robot_file


def add_robot_arguments(ap: argparse.ArgumentParser) -> None:
    """``--robot FILE`` and ``--plant FILE`` (the commands' shared :func:`~brach_drake.scripts.robot_file`
    type); None when not given."""
    ap.add_argument("--robot", type=robot_file, default=None, metavar="FILE",
                    help="robot file: the controllers' model (default the paper's robot)")
    ap.add_argument("--plant", type=robot_file, default=None, metavar="FILE",
                    help="robot file: the plant before each seed's mismatch (default the --robot robot)")


def robot_fields(args: argparse.Namespace, summary: bool = False) -> dict:
    """A task's robot fields (only the flags given), or with ``summary`` both robots for the summary."""
    if summary:
        model = args.robot or PAPER_ROBOT
        return {"controller_robot": model.to_dict(), "plant_robot": (args.plant or model).to_dict()}
    return {k: v.to_dict() for k, v in (("robot", args.robot), ("plant", args.plant)) if v is not None}


def controller_robot(task: dict) -> RobotParams:
    """The controllers' model of ``task``."""
    return robot_from_dict(task["robot"], "task robot") if "robot" in task else PAPER_ROBOT


def plant_robot(task: dict) -> RobotParams:
    """The plant's nominal robot of ``task`` (before the seed's mismatch)."""
    return robot_from_dict(task["plant"], "task plant") if "plant" in task else controller_robot(task)


__all__ = ["add_robot_arguments", "controller_robot", "plant_robot", "robot_fields"]
