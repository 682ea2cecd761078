"""Encoder offsets: constant errors of the logged angles, measured q = true q + offset (rad).

What one swing about a bar can see of them (``docs/identification.md``):

* q1's (the holding arm against gravity) is identifiable: it turns the whole robot against gravity, which the
  body's and the swing arm's first moments cannot absorb without also turning their inertial coupling to
  the holding arm (that depends on q2 and q3 only). :func:`~brach_drake.identify.estimate.fit` estimates
  it by variable projection.
* q2's and q3's are not: the body and the swing arm hang from the shoulder axis, their frames' origin, so an
  offset on q2 is exactly a rotation of the body's and the swing arm's first moments (mx, mz) in their
  frames, and one on q3 of the swing arm's (:func:`rotate_first_moment`; the regressor identity is in
  ``tests/test_identify.py``). The fit names them by the robot model's convention instead, that every
  link's centre of mass lies on its axis (mx = 0, as ``RobotParams`` and the SDF place it):
  :func:`offset_from_first_moment`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .regressor import THETA

MAX_ENCODER_OFFSET_RAD = 0.2
"""The largest offset the fit searches (rad; about 11 degrees): beyond it the encoders need re-homing."""


@dataclass(frozen=True)
class EncoderOffsets:
    """Measured angle = true angle + offset, per joint (rad): the wrist q1, the shoulders q2 and q3."""

    q1_rad: float = 0.0
    q2_rad: float = 0.0
    q3_rad: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"EncoderOffsets.{f.name} = {value!r}: must be a finite number (rad)")
            if abs(value) > MAX_ENCODER_OFFSET_RAD:
                raise ValueError(
                    f"EncoderOffsets.{f.name} = {value!r}: must be within +-{MAX_ENCODER_OFFSET_RAD} rad "
                    "(re-home the encoders beyond that)"
                )
            object.__setattr__(self, f.name, float(value))

    @property
    def vector(self) -> np.ndarray:
        """[q1, q2, q3] offsets (rad), in ``SWING_STATE``'s q order."""
        return np.array([self.q1_rad, self.q2_rad, self.q3_rad])

    def to_dict(self) -> dict:
        """{field name: offset (rad)}, the robot file's ``encoder_offsets_rad``."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data, where: str = "encoder_offsets_rad") -> EncoderOffsets:
        """From :meth:`EncoderOffsets.to_dict`'s form; errors name ``where``, the field and the value."""
        if not isinstance(data, dict):
            raise ValueError(f"{where}: must be an object of {', '.join(f.name for f in fields(cls))}")
        allowed = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(
                f"{where}: unknown field(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}"
            )
        try:
            return cls(**data)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None


NO_OFFSETS = EncoderOffsets()


def rotate_first_moment(theta: np.ndarray, link: str, angle_rad: float) -> np.ndarray:
    """theta with ``link``'s first moment (mx, mz) turned by ``angle_rad`` = a in its frame:
    (mx, mz) -> (mx cos a + mz sin a, mz cos a - mx sin a). An offset a on q3 (measured = true + a) is
    exactly this turn of the swing arm's first moment, Y(q + a e3) theta' = Y(q) theta; one on q2 the same
    turn of the body's and the swing arm's."""
    out = np.array(theta, float)
    i, j = THETA.index(f"mx_{link}"), THETA.index(f"mz_{link}")
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    out[i], out[j] = theta[i] * c + theta[j] * s, theta[j] * c - theta[i] * s
    return out


def offset_from_first_moment(mx: float, mz: float) -> float:
    """The angle a by which a first moment (mx, mz) is turned from the link's axis (mx = 0):
    :func:`rotate_first_moment` of (0, mz) by a gives (mz sin a, mz cos a)."""
    if mz == 0.0:
        raise ValueError("offset_from_first_moment: mz = 0: the link's centre of mass is at its axis' origin")
    return math.atan(mx / mz)


__all__ = [
    "MAX_ENCODER_OFFSET_RAD",
    "NO_OFFSETS",
    "EncoderOffsets",
    "offset_from_first_moment",
    "rotate_first_moment",
]
