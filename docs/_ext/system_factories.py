"""How the API reference builds one instance of every LeafSystem in brach_drake, to read its ports.

Each factory builds the system from the project's own defaults (the paper's robot, a short swing plan, a
three-bar ladder), with every optional port declared, so the reference lists the full set. A factory
takes the shared :class:`Fixtures` and returns the system.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

SPACING_M = 0.4  # the swing of the reference's examples (the paper's 0.4 m bar spacing)
NUM_STEPS = 30  # a short plan: its ports do not depend on the grid


class Fixtures:
    """Lazily built inputs that several factories share (each built once per docs build)."""

    @functools.cached_property
    def robot(self):
        from brach_drake.params import PAPER_ROBOT

        return PAPER_ROBOT

    @functools.cached_property
    def plan(self):
        from brach_drake.planning import plan_swing

        return plan_swing(self.robot, SPACING_M, num_steps=NUM_STEPS)

    @functools.cached_property
    def ladder(self):
        from brach_drake.params import Ladder

        return Ladder((SPACING_M, SPACING_M))

    @functools.cached_property
    def ladder_plant(self):
        from brach_drake.traverse.plant import build_ladder_diagram

        _, lp = build_ladder_diagram(self.robot, self.ladder)
        return lp

    @functools.cached_property
    def swing_plant(self):
        from brach_drake.model import make_swing_plant

        return make_swing_plant(self.robot)

    @functools.cached_property
    def hybrid_plan(self):
        # a real (unconverged) leap: the ports do not depend on the solution
        from brach_drake.hybrid.ricochetal import RicochetalOptions, plan_ricochetal

        options = RicochetalOptions(swing_steps=20, flight_steps=10, max_iterations=1, first_guess="zero")
        return plan_ricochetal(self.robot, SPACING_M, options)


class _NoFirmware:
    """A LockstepFirmware stand-in for reading FirmwareBridge's ports: the bridge talks to its firmware
    only in its update events, which the reference never runs."""

    link = None


class _NoLink:
    """A link stand-in for reading HardwareInterface's ports (it reads and writes only in events)."""

    def write(self, data: bytes) -> None:
        raise RuntimeError("the API reference never runs a HardwareInterface")

    def read_available(self) -> bytes:
        raise RuntimeError("the API reference never runs a HardwareInterface")


def _catch_timer(f: Fixtures):
    from brach_drake.control.catch import CatchTimer

    return CatchTimer(f.robot, f.plan.target_bar, f.plan.duration_s)


def _swing_gripper(f: Fixtures):
    from brach_drake.control.catch import SwingGripper

    return SwingGripper(f.robot, f.plan.target_bar)


def _imu_encoder_sensors(f: Fixtures):
    from brach_drake.control.estimator import ImuEncoderSensors

    return ImuEncoderSensors()


def _swing_state_estimator(f: Fixtures):
    from brach_drake.control.estimator import SwingStateEstimator

    return SwingStateEstimator(model_params=f.robot)


def _task_space_iol(f: Fixtures):
    from brach_drake.control.iol import TaskSpaceIol
    from brach_drake.model import SwingModel

    return TaskSpaceIol(SwingModel(f.robot))


def _swing_mpc(f: Fixtures):
    from brach_drake.control.mpc import SwingMpc

    return SwingMpc([f.plan], f.robot)


def _cascaded_pid(f: Fixtures):
    import dataclasses

    from brach_drake.control.pid import CascadedPid, CascadedPidParams

    params = dataclasses.replace(CascadedPidParams(), feedforward=True)
    return CascadedPid(params, u_add_input=True, gated=True)


def _swing_clock(f: Fixtures):
    from brach_drake.control.reference import SwingClock

    return SwingClock()


def _swing_reference(f: Fixtures):
    from brach_drake.control.reference import SwingReference

    return SwingReference([f.plan])


def _tvlqr_tracker(f: Fixtures):
    from brach_drake.control.tvlqr import TvlqrTracker

    return TvlqrTracker([f.plan], gains="ilqr")


def _spatial_force_disturbance(f: Fixtures):
    from brach_drake.disturbance import SpatialForceDisturbance

    return SpatialForceDisturbance(f.swing_plant, [])


def _swing_pushes(f: Fixtures):
    from brach_drake.disturbance import SwingPushes

    return SwingPushes(f.ladder_plant.plant, [])


def _encoder_quantizer(f: Fixtures):
    from brach_drake.disturbance import EncoderQuantizer

    return EncoderQuantizer()


def _sensor_noise(f: Fixtures):
    from brach_drake.disturbance import SensorNoise

    return SensorNoise([0.0, 0.0], seed=0)


def _firmware_bridge(f: Fixtures):
    from brach_drake.hardware.bridge import FirmwareBridge

    return FirmwareBridge(_NoFirmware(), f.robot)


def _encoder_bridge(f: Fixtures):
    from brach_drake.disturbance import GM6020_COUNTS_PER_REV
    from brach_drake.hardware.in_the_loop import EncoderBridge

    return EncoderBridge(_NoFirmware(), f.robot, GM6020_COUNTS_PER_REV)


def _release_clock(f: Fixtures):
    from brach_drake.hardware.in_the_loop import ReleaseClock

    return ReleaseClock()


def _hardware_interface(f: Fixtures):
    from brach_drake.hardware.interface import HardwareInterface

    return HardwareInterface(_NoLink())


def _firmware_estimate_twin(f: Fixtures):
    from brach_drake.hardware.twin import FirmwareEstimateTwin

    return FirmwareEstimateTwin(f.robot)


def _hybrid_tracker(f: Fixtures):
    from brach_drake.hybrid.simulate import HybridTracker, TrackingGains

    return HybridTracker(f.hybrid_plan, TrackingGains())


def _hybrid_mpc(f: Fixtures):
    from brach_drake.hybrid.closed_loop import HybridMpc
    from brach_drake.hybrid.ricochetal import RicochetalOptions, ricochetal_problem
    from brach_drake.params import Ladder

    options = RicochetalOptions(swing_steps=20, flight_steps=10, max_iterations=1)
    problem = ricochetal_problem(f.robot, SPACING_M, options)
    return HybridMpc(problem, f.hybrid_plan, Ladder((options.previous_spacing_m, SPACING_M)), (0.0, 0.0))


def _gripper_schedule(f: Fixtures):
    from brach_drake.hybrid.simulate import GripperSchedule
    from brach_drake.traverse.gripper import GripperParams

    return GripperSchedule(f.hybrid_plan, GripperParams().closing_time_s)


def _shoulder_motors(f: Fixtures):
    from brach_drake.hybrid.motors import ShoulderMotors

    return ShoulderMotors(f.robot)


def _swing_torque_map(f: Fixtures):
    from brach_drake.traverse.diagram import SwingTorqueMap

    return SwingTorqueMap()


def _grippers(f: Fixtures):
    from brach_drake.traverse.gripper import Grippers

    return Grippers(f.ladder_plant)


def _ladder_interface(f: Fixtures):
    return f.ladder_plant.interface


def _sequencer(f: Fixtures):
    from brach_drake.traverse.plans import plan_ladder
    from brach_drake.traverse.sequencer import Sequencer

    return Sequencer(f.robot, f.ladder, plan_ladder(f.robot, f.ladder, num_steps=NUM_STEPS))


def _traverse_core(f: Fixtures):
    from brach_drake.traverse.core import TraverseCore
    from brach_drake.traverse.diagram import INITIAL_HOLDS, TraverseOptions
    from brach_drake.traverse.plans import plan_ladder
    from brach_drake.traverse.sequencer import SequencerParams

    o = TraverseOptions()
    plans = plan_ladder(f.robot, f.ladder, num_steps=NUM_STEPS)
    return TraverseCore(f.robot, f.ladder, plans, SequencerParams(), o.gripper, INITIAL_HOLDS,
                        o.controller_options.pid, o.hold_pid)


def _swing_motors(f: Fixtures):
    from brach_drake.identify.simulate import SwingMotors

    return SwingMotors(f.robot)


def _excitation_tracker(f: Fixtures):
    from brach_drake.identify.excitation import response
    from brach_drake.identify.hidden import load_excitation
    from brach_drake.identify.simulate import ExcitationTracker

    return ExcitationTracker(f.robot, response(f.robot, load_excitation()))


def _motor_compensation(f: Fixtures):
    from brach_drake.control.chain import MCU_SENSING
    from brach_drake.identify.catch import MotorCompensation

    return MotorCompensation(f.robot, MCU_SENSING.period_s)


FACTORIES: dict[str, Callable[[Fixtures], object]] = {
    "brach_drake.control.catch.CatchTimer": _catch_timer,
    "brach_drake.control.catch.SwingGripper": _swing_gripper,
    "brach_drake.control.estimator.ImuEncoderSensors": _imu_encoder_sensors,
    "brach_drake.control.estimator.SwingStateEstimator": _swing_state_estimator,
    "brach_drake.control.iol.TaskSpaceIol": _task_space_iol,
    "brach_drake.control.mpc.SwingMpc": _swing_mpc,
    "brach_drake.control.pid.CascadedPid": _cascaded_pid,
    "brach_drake.control.reference.SwingClock": _swing_clock,
    "brach_drake.control.reference.SwingReference": _swing_reference,
    "brach_drake.control.tvlqr.TvlqrTracker": _tvlqr_tracker,
    "brach_drake.disturbance.SpatialForceDisturbance": _spatial_force_disturbance,
    "brach_drake.disturbance.SwingPushes": _swing_pushes,
    "brach_drake.disturbance.EncoderQuantizer": _encoder_quantizer,
    "brach_drake.disturbance.SensorNoise": _sensor_noise,
    "brach_drake.hardware.bridge.FirmwareBridge": _firmware_bridge,
    "brach_drake.hardware.in_the_loop.EncoderBridge": _encoder_bridge,
    "brach_drake.hardware.in_the_loop.ReleaseClock": _release_clock,
    "brach_drake.hardware.interface.HardwareInterface": _hardware_interface,
    "brach_drake.hardware.twin.FirmwareEstimateTwin": _firmware_estimate_twin,
    "brach_drake.hybrid.simulate.HybridTracker": _hybrid_tracker,
    "brach_drake.hybrid.closed_loop.HybridMpc": _hybrid_mpc,
    "brach_drake.hybrid.simulate.GripperSchedule": _gripper_schedule,
    "brach_drake.hybrid.motors.ShoulderMotors": _shoulder_motors,
    "brach_drake.traverse.diagram.SwingTorqueMap": _swing_torque_map,
    "brach_drake.traverse.gripper.Grippers": _grippers,
    "brach_drake.traverse.plant.LadderInterface": _ladder_interface,
    "brach_drake.traverse.sequencer.Sequencer": _sequencer,
    "brach_drake.traverse.core.TraverseCore": _traverse_core,
    "brach_drake.identify.simulate.SwingMotors": _swing_motors,
    "brach_drake.identify.simulate.ExcitationTracker": _excitation_tracker,
    "brach_drake.identify.catch.MotorCompensation": _motor_compensation,
}
