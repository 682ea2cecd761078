"""Identification held to a hidden robot, in simulation: excite, log, fit, compare with the truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..disturbance import GM6020_COUNTS_PER_REV
from ..imu import ImuModel
from ..params import RobotParams
from .estimate import DEFAULT_FILTER, FilterOptions, FitResult, fit, with_motor_terms
from .excitation import FourierExcitation, check, response
from .offsets import NO_OFFSETS, EncoderOffsets
from .regressor import base_parameters, nominal_theta
from .robot_file import robot_document
from .simulate import ACTUATOR_DELAY_S, BODY_IMU, ExcitationLog, simulate_excitation

DEFAULT_EXCITATION = Path(__file__).with_name("excitation.json")
"""The paper robot's excitation, designed once by ``diagrams/identify.py --design``
(:func:`~brach_drake.identify.excitation.design_excitation` with its defaults); ``tests/test_identify_fit.py``
checks that it meets the design's criteria."""

DEFAULT_SPACING_M = 0.4
"""Bars either side of the holding bar (the paper's 0.4 m) that the excitation keeps clear of."""


DEFAULT_OFFSET_SPREAD_RAD = 0.02
"""Hidden robots' encoder offsets (:func:`hidden_encoder_offsets`): up to 0.02 rad (1.1 degrees) per joint."""

OFFSET_STREAM = 1
"""The offsets' random stream beside the robot's (``numpy.random.default_rng([seed, OFFSET_STREAM])``)."""


def load_excitation(path: str | Path = DEFAULT_EXCITATION) -> FourierExcitation:
    """The excitation stored at ``path`` (``FourierExcitation.to_dict()`` as JSON)."""
    d = json.loads(Path(path).read_text())
    return FourierExcitation(
        float(d["period_s"]),
        tuple(d["offsets_rad"]),
        np.array(d["sine"]),
        np.array(d["cosine"]),
        int(d["cycles"]),
    )


def hidden_robot(
    nominal: RobotParams,
    seed: int,
    spread: float = 0.2,
    viscous_nms: tuple[float, float] = (0.02, 0.05),
    coulomb_nm: tuple[float, float] = (0.005, 0.02),
    torque_scale_spread: float = 0.05,
) -> RobotParams:
    """A robot unlike ``nominal``: masses and in-plane inertias scaled by U(1 - spread, 1 + spread) each,
    viscous and Coulomb friction drawn from the ranges, shoulder_right's torque scale by
    U(1 -+ torque_scale_spread) (shoulder_left's is the unit: see ``estimate``)."""
    rng = np.random.default_rng(seed)
    f = rng.uniform(1.0 - spread, 1.0 + spread, 4)
    motor = with_motor_terms(
        nominal.motor,
        rng.uniform(*viscous_nms, 2),
        rng.uniform(*coulomb_nm, 2),
        (nominal.motor.torque_scale_left, rng.uniform(1 - torque_scale_spread, 1 + torque_scale_spread)),
    )
    return nominal.replace(
        arm_mass_kg=nominal.arm_mass_kg * f[0],
        arm_inertia_inplane_kgm2=nominal.arm_inertia_inplane_kgm2 * f[1],
        arm_inertia_axial_kgm2=nominal.arm_inertia_axial_kgm2 * f[1],
        body_mass_kg=nominal.body_mass_kg * f[2],
        body_inertia_inplane_kgm2=nominal.body_inertia_inplane_kgm2 * f[3],
        body_inertia_axial_kgm2=nominal.body_inertia_axial_kgm2 * f[3],
        motor=motor,
        name=f"hidden_{seed}",
    )


def hidden_encoder_offsets(seed: int, spread_rad: float = DEFAULT_OFFSET_SPREAD_RAD) -> EncoderOffsets:
    """Encoder offsets of hidden robot ``seed``: each joint's U(-spread_rad, spread_rad), from a random
    stream of its own (``hidden_robot(seed)`` draws the same robot with or without them)."""
    return EncoderOffsets(*np.random.default_rng([seed, OFFSET_STREAM]).uniform(-spread_rad, spread_rad, 3))


def true_base(nominal: RobotParams, true_robot: RobotParams) -> np.ndarray:
    """The true robot's base parameters in the fit's order (base parameters, then shoulder_right's scale)."""
    return np.concatenate(
        [base_parameters(nominal).of(nominal_theta(true_robot)), [true_robot.motor.torque_scale[1]]]
    )


def compare(result: FitResult, truth: np.ndarray) -> dict:
    """Per base parameter: true, identified, std, and the relative error (absolute error where the true value
    is zero: a first moment of a link whose COM is on its axis)."""
    rows = {}
    for name, t, x, s in zip(result.base_names, truth, result.base, result.base_std, strict=True):
        entry = {"true": float(t), "identified": float(x), "std": float(s)}
        if abs(t) > 1e-12:
            entry["relative_error"] = float(abs(x - t) / abs(t))
        else:
            entry["absolute_error"] = float(abs(x - t))
        rows[name] = entry
    return rows


def identify_hidden(
    true_robot: RobotParams,
    nominal: RobotParams,
    excitation: FourierExcitation,
    counts_per_rev: int | None = GM6020_COUNTS_PER_REV,
    filter_options: FilterOptions = DEFAULT_FILTER,
    spacing_m: float = DEFAULT_SPACING_M,
    imu: ImuModel | None = BODY_IMU,
    encoder_offsets: EncoderOffsets = NO_OFFSETS,
    wrist_output_error: bool = False,
) -> tuple[dict, ExcitationLog, FitResult]:
    """Run ``excitation`` on ``true_robot`` in simulation, fit with ``nominal`` as prior; the summary
    (``identified``: the robot file's content, ``relative_error`` per base parameter, the comparison, the
    excitation's check), the log and the fit. ``imu``: the body gyro logged (None: none, and the fit takes
    the wrist's rate from its angle). ``encoder_offsets``: the true robot's (measured = true + offset); the
    summary's ``encoder_offsets`` compares the fit's with them. ``wrist_output_error``: the fit's
    (:func:`~brach_drake.identify.estimate.fit`)."""
    plan = response(nominal, excitation)
    log = simulate_excitation(
        true_robot, nominal, plan, counts_per_rev, ACTUATOR_DELAY_S, imu, encoder_offsets
    )
    result = fit(
        nominal, log.t, log.q, log.u, filter_options, actuator_delay_s=ACTUATOR_DELAY_S, gyro=log.gyro,
        wrist_output_error=wrist_output_error,
    )
    rows = compare(result, true_base(nominal, true_robot))
    summary = {
        "true_robot": true_robot.to_dict(),
        "identified": robot_document(result.robot, result),
        "relative_error": {k: v["relative_error"] for k, v in rows.items() if "relative_error" in v},
        "absolute_error": {k: v["absolute_error"] for k, v in rows.items() if "absolute_error" in v},
        "parameters": rows,
        "encoder_offsets": {
            "true_rad": encoder_offsets.to_dict(),
            "identified_rad": result.encoder_offsets.to_dict(),
            "std_rad": None
            if result.encoder_offsets_std_rad is None
            else dict(zip(encoder_offsets.to_dict(), result.encoder_offsets_std_rad, strict=True)),
        },
        "excitation": {**excitation.to_dict(), **check(nominal, plan, spacing_m).__dict__},
        "log": {
            "samples": int(len(log.t)),
            "duration_s": float(log.t[-1] - log.t[0]),
            "encoder_counts_per_rev": counts_per_rev,
            "actuator_delay_s": ACTUATOR_DELAY_S,
            "gyro": None if imu is None else imu.spec.name,
        },
        "fit": {
            "rows": result.rows,
            "condition_number": result.condition_number,
            "residual_rms_nm": result.residual_rms_nm,
            "cutoff_hz": filter_options.cutoff_hz,
            "wrist_rate_source": result.wrist_rate_source,
            "wrist_output_error": None
            if result.wrist_refinement is None
            else result.wrist_refinement.__dict__,
            "gyro_bias_radps": result.gyro_bias_radps,
            "gyro_bias_true_radps": None if imu is None else float(np.mean(imu.biases(len(log.t))[0])),
        },
    }
    return summary, log, result


__all__ = [
    "DEFAULT_EXCITATION",
    "compare",
    "hidden_encoder_offsets",
    "hidden_robot",
    "identify_hidden",
    "load_excitation",
    "true_base",
]
