"""System identification of the swing model: regressor, base parameters, excitation, physically consistent
fit and identified-robot files (``docs/identification.md``)."""

from .regressor import (
    COULOMB_SMOOTHING_RAD_S,
    LINKS,
    MOTORS,
    THETA,
    Regressor,
    nominal_theta,
    swing_regressor,
)

__all__ = ["COULOMB_SMOOTHING_RAD_S", "LINKS", "MOTORS", "THETA", "Regressor", "nominal_theta",
           "swing_regressor"]
