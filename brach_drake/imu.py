"""A MEMS IMU's errors: white noise from the datasheet's noise densities, a turn-on bias and its random walk,
the ADC's resolution and full scale.

The numbers are those of the TDK InvenSense ICM-20602 (datasheet DS-000176, revision 1.0, 2016):

* gyroscope (section 3.1, "Gyroscope specifications"): rate noise spectral density 0.004 dps/sqrt(Hz);
  initial zero-rate-output tolerance +-1 dps (the turn-on bias before calibration); full scale +-2000 dps
  (FS_SEL = 3, 16.4 LSB/dps).
* accelerometer (section 3.2, "Accelerometer specifications"): noise spectral density 100 ug/sqrt(Hz);
  initial zero-g tolerance +-25 mg (x, y); full scale +-8 g (ACCEL_FS_SEL = 2, 4096 LSB/g).

The datasheet gives no bias instability or bias random walk; the random walks below are this model's
assumption (``ImuSpec.gyro_bias_walk_dps_per_sqrt_s``, ``ImuSpec.accel_bias_walk_mg_per_sqrt_s``),
chosen so that the bias wanders by a small fraction of its turn-on value over a swing. The accelerometer's
zero-g offset of +-25 mg would tilt the body angle read at rest by up to 25 mrad; a six-position
calibration on the robot leaves :attr:`ImuModel.accel_offset_mg` (default 2 mg, an assumption; None: the
datasheet's uncalibrated tolerance).

Sampling: the IMU is read at ``rate_hz`` (1 kHz, the control rate) and the noise is white up to the Nyquist
frequency, so a sample's standard deviation is density * sqrt(rate_hz / 2). Turn-on biases are drawn
uniformly within +-tolerance; the random walk adds N(0, walk^2 / rate_hz) per sample; everything is seeded
(``seed``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import GRAVITY_MPS2

__all__ = ["ImuSpec", "ICM20602", "ImuModel", "ImuSamples"]

DEG = math.pi / 180.0


@dataclass(frozen=True)
class ImuSpec:
    """A MEMS IMU's datasheet numbers (units in the field names; the datasheet's units)."""

    name: str
    gyro_noise_density_dps_per_sqrt_hz: float
    gyro_initial_offset_dps: float
    gyro_full_scale_dps: float
    gyro_lsb_per_dps: float
    accel_noise_density_ug_per_sqrt_hz: float
    accel_initial_offset_mg: float
    accel_full_scale_g: float
    accel_lsb_per_g: float
    gyro_bias_walk_dps_per_sqrt_s: float
    accel_bias_walk_mg_per_sqrt_s: float

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            finite = isinstance(value, (int, float)) and math.isfinite(value) and value >= 0
            if name != "name" and not finite:
                raise ValueError(f"ImuSpec.{name} = {value!r}: must be a finite number >= 0")


ICM20602 = ImuSpec(
    name="ICM-20602",
    gyro_noise_density_dps_per_sqrt_hz=0.004,  # DS-000176 sec. 3.1: rate noise spectral density
    gyro_initial_offset_dps=1.0,  # sec. 3.1: initial ZRO tolerance
    gyro_full_scale_dps=2000.0,  # FS_SEL = 3
    gyro_lsb_per_dps=16.4,
    accel_noise_density_ug_per_sqrt_hz=100.0,  # sec. 3.2: noise spectral density
    accel_initial_offset_mg=25.0,  # sec. 3.2: initial tolerance (x, y)
    accel_full_scale_g=8.0,  # ACCEL_FS_SEL = 2
    accel_lsb_per_g=4096.0,
    gyro_bias_walk_dps_per_sqrt_s=0.002,  # assumption (not in the datasheet)
    accel_bias_walk_mg_per_sqrt_s=0.05,  # assumption (not in the datasheet)
)
"""The TDK InvenSense ICM-20602 (DS-000176 rev. 1.0)."""


@dataclass(frozen=True)
class ImuSamples:
    """Sampled readings and the errors in them: gyro (N,) rad/s, specific force (N, 2) m/s^2 (f_x, f_z in
    the IMU frame), and the biases at each sample (gyro_bias (N,), accel_bias (N, 2))."""

    gyro_radps: np.ndarray
    force_mps2: np.ndarray
    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray


@dataclass(frozen=True)
class ImuModel:
    """The planar IMU of the robot's body: its gyro about the joint axis and its accelerometer's x and z.

    Attributes:
        spec: the datasheet (default the ICM-20602).
        rate_hz: sample rate (Hz); seed: the noise and bias seed.
        accel_offset_mg: the zero-g offset tolerance left after calibration (mg); None: the datasheet's.
        gyro_offset_dps: the turn-on gyro bias tolerance (dps); None: the datasheet's (uncalibrated).
        quantize: round to the ADC's LSB and clip at full scale.
    """

    spec: ImuSpec = ICM20602
    rate_hz: float = 1000.0
    seed: int = 0
    accel_offset_mg: float | None = 2.0
    gyro_offset_dps: float | None = None
    quantize: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.rate_hz, (int, float)) and math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"ImuModel.rate_hz = {self.rate_hz!r}: must be a finite rate > 0 (Hz)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"ImuModel.seed = {self.seed!r}: must be an integer >= 0")
        for name in ("accel_offset_mg", "gyro_offset_dps"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"ImuModel.{name} = {v!r}: must be a finite number >= 0 or None")

    # -- per-sample standard deviations (SI) ----------------------------------------------------------
    @property
    def gyro_noise_std_radps(self) -> float:
        """density * sqrt(rate / 2): white noise up to the Nyquist frequency."""
        return self.spec.gyro_noise_density_dps_per_sqrt_hz * DEG * math.sqrt(0.5 * self.rate_hz)

    @property
    def accel_noise_std_mps2(self) -> float:
        density = self.spec.accel_noise_density_ug_per_sqrt_hz * 1e-6 * GRAVITY_MPS2
        return density * math.sqrt(0.5 * self.rate_hz)

    @property
    def gyro_walk_std_radps(self) -> float:
        """The bias random walk's step per sample (rad/s)."""
        return self.spec.gyro_bias_walk_dps_per_sqrt_s * DEG / math.sqrt(self.rate_hz)

    @property
    def accel_walk_std_mps2(self) -> float:
        return self.spec.accel_bias_walk_mg_per_sqrt_s * 1e-3 * GRAVITY_MPS2 / math.sqrt(self.rate_hz)

    def biases(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(gyro bias (n,), accel bias (n, 2)) at the first n samples: turn-on offset plus random walk."""
        rng = np.random.default_rng([self.seed, 1])
        g0 = self.spec.gyro_initial_offset_dps if self.gyro_offset_dps is None else self.gyro_offset_dps
        a0 = self.spec.accel_initial_offset_mg if self.accel_offset_mg is None else self.accel_offset_mg
        walk = np.cumsum(self.gyro_walk_std_radps * rng.standard_normal(n))
        gyro = g0 * DEG * rng.uniform(-1.0, 1.0) + walk
        accel = a0 * 1e-3 * GRAVITY_MPS2 * rng.uniform(-1.0, 1.0, 2) + np.cumsum(
            self.accel_walk_std_mps2 * rng.standard_normal((n, 2)), axis=0
        )
        return gyro, accel

    def errors(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(gyro error (n,) rad/s, specific-force error (n, 2) m/s^2) of the first n samples: the biases plus
        the white noise, before quantization (what :meth:`sample` adds to the truth)."""
        bg, ba = self.biases(n)
        rng = np.random.default_rng([self.seed, 2])
        return (bg + self.gyro_noise_std_radps * rng.standard_normal(n),
                ba + self.accel_noise_std_mps2 * rng.standard_normal((n, 2)))

    def quantized(self, gyro_radps, force_mps2) -> tuple[np.ndarray, np.ndarray]:
        """Readings rounded to the ADC's LSB and clipped at full scale (unchanged without ``quantize``)."""
        gyro, force = np.asarray(gyro_radps, float), np.asarray(force_mps2, float)
        if not self.quantize:
            return gyro, force
        s = self.spec
        lsb_g, fs_g = DEG / s.gyro_lsb_per_dps, s.gyro_full_scale_dps * DEG
        lsb_a, fs_a = GRAVITY_MPS2 / s.accel_lsb_per_g, s.accel_full_scale_g * GRAVITY_MPS2
        return (np.clip(lsb_g * np.round(gyro / lsb_g), -fs_g, fs_g),
                np.clip(lsb_a * np.round(force / lsb_a), -fs_a, fs_a))

    def sample(self, gyro_true_radps, force_true_mps2) -> ImuSamples:
        """The readings of the true body rate (N,) and specific force (N, 2), one per sample."""
        gyro_true = np.asarray(gyro_true_radps, float).ravel()
        force_true = np.asarray(force_true_mps2, float).reshape(-1, 2)
        n = gyro_true.size
        if force_true.shape[0] != n:
            raise ValueError(f"ImuModel.sample: {n} gyro samples but {force_true.shape[0]} force samples")
        bg, ba = self.biases(n)
        eg, ea = self.errors(n)
        gyro, force = self.quantized(gyro_true + eg, force_true + ea)
        return ImuSamples(gyro, force, bg, ba)
