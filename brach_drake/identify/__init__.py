"""System identification of the swing model: regressor, base parameters, excitation, physically consistent
fit and identified-robot files (``docs/identification.md``)."""

from .estimate import FilterOptions, FitResult, IdentificationError, fit
from .excitation import FourierExcitation, design_excitation
from .offsets import EncoderOffsets
from .regressor import (
    COULOMB_SMOOTHING_RAD_S,
    LINKS,
    MOTORS,
    THETA,
    BaseParameters,
    Regressor,
    base_parameters,
    nominal_theta,
    swing_regressor,
)
from .robot_file import load_encoder_offsets, load_robot, save_robot

__all__ = [
    "COULOMB_SMOOTHING_RAD_S",
    "LINKS",
    "MOTORS",
    "THETA",
    "BaseParameters",
    "EncoderOffsets",
    "FilterOptions",
    "FitResult",
    "FourierExcitation",
    "IdentificationError",
    "Regressor",
    "base_parameters",
    "design_excitation",
    "fit",
    "load_encoder_offsets",
    "load_robot",
    "nominal_theta",
    "save_robot",
    "swing_regressor",
]
