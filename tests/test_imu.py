"""The MEMS IMU model (brach_drake.imu): its statistics against the closed forms of white noise of a given
density, a uniform turn-on offset and a random walk."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from brach_drake.imu import ICM20602, ImuModel
from brach_drake.params import GRAVITY_MPS2

DEG = math.pi / 180.0
STILL = replace(ICM20602, gyro_bias_walk_dps_per_sqrt_s=0.0, accel_bias_walk_mg_per_sqrt_s=0.0)


def _noise(model: ImuModel, n: int):
    s = model.sample(np.zeros(n), np.zeros((n, 2)))
    return s.gyro_radps - s.gyro_bias_radps, s.force_mps2 - s.accel_bias_mps2


@pytest.mark.parametrize("rate_hz", [1000.0, 250.0])
def test_white_noise_std_is_density_times_sqrt_half_the_rate(rate_hz):
    n = 200_000
    model = ImuModel(spec=STILL, rate_hz=rate_hz, seed=3, quantize=False)
    gyro, force = _noise(model, n)
    gyro_std = 0.004 * DEG * math.sqrt(rate_hz / 2)  # ICM-20602: 0.004 dps/sqrt(Hz)
    accel_std = 100e-6 * GRAVITY_MPS2 * math.sqrt(rate_hz / 2)  # 100 ug/sqrt(Hz)
    assert model.gyro_noise_std_radps == pytest.approx(gyro_std, rel=1e-12)
    assert np.std(gyro) == pytest.approx(gyro_std, rel=0.01)  # standard error of the std: 0.16 %
    assert np.std(force, axis=0) == pytest.approx([accel_std] * 2, rel=0.01)
    # white: the one-sided spectral density (Welch-free estimate from the mean periodogram) is density^2
    seg = gyro[: n // 1000 * 1000].reshape(1000, -1)
    psd = (np.abs(np.fft.rfft(seg, axis=1)) ** 2).mean(axis=0)[1:-1] * 2.0 / (rate_hz * seg.shape[1])
    assert np.mean(psd) == pytest.approx((0.004 * DEG) ** 2, rel=0.02)
    assert abs(np.corrcoef(gyro[:-1], gyro[1:])[0, 1]) < 0.01


def test_bias_random_walk_grows_as_sqrt_time():
    seeds, n, rate = 400, 2000, 1000.0
    spec = replace(ICM20602, gyro_bias_walk_dps_per_sqrt_s=0.5, accel_bias_walk_mg_per_sqrt_s=2.0)
    drift_g, drift_a = [], []
    for s in range(seeds):
        g, a = ImuModel(spec=spec, rate_hz=rate, seed=s).biases(n)
        drift_g.append(g[[499, 1999]] - g[0])
        drift_a.append(a[1999] - a[0])
    drift_g, drift_a = np.array(drift_g), np.array(drift_a)
    for k, steps in ((0, 499), (1, 1999)):  # std = walk sqrt(t), t = steps / rate
        assert np.std(drift_g[:, k]) == pytest.approx(0.5 * DEG * math.sqrt(steps / rate), rel=0.1)
    walk_a = 2e-3 * GRAVITY_MPS2 * math.sqrt(1999 / rate)
    assert np.std(drift_a, axis=0) == pytest.approx([walk_a] * 2, rel=0.1)


def test_turn_on_offsets_are_uniform_within_the_datasheet_tolerance():
    g0 = np.array([ImuModel(spec=STILL, seed=s, accel_offset_mg=None).biases(1)[0][0] for s in range(2000)])
    a0 = np.array([ImuModel(spec=STILL, seed=s, accel_offset_mg=None).biases(1)[1][0] for s in range(2000)])
    tol_g, tol_a = 1.0 * DEG, 25e-3 * GRAVITY_MPS2  # ICM-20602: +-1 dps, +-25 mg
    assert np.abs(g0).max() <= tol_g and np.std(g0) == pytest.approx(tol_g / math.sqrt(3), rel=0.05)
    assert np.abs(a0).max() <= tol_a and np.std(a0) == pytest.approx(tol_a / math.sqrt(3), rel=0.05)
    # calibrated: the residual offset's tolerance (default 2 mg)
    a_cal = np.array([ImuModel(spec=STILL, seed=s).biases(1)[1][0] for s in range(500)])
    assert np.abs(a_cal).max() <= 2e-3 * GRAVITY_MPS2


def test_readings_are_whole_lsbs_within_full_scale_and_seeded():
    n = 1000
    truth_g = np.linspace(-50.0, 50.0, n)  # beyond +-2000 dps = 34.9 rad/s
    truth_f = np.column_stack([np.linspace(-100.0, 100.0, n), np.full(n, GRAVITY_MPS2)])
    s = ImuModel(seed=5).sample(truth_g, truth_f)
    lsb_g, lsb_a = DEG / 16.4, GRAVITY_MPS2 / 4096.0
    assert np.allclose(s.gyro_radps / lsb_g, np.round(s.gyro_radps / lsb_g), atol=1e-6)
    assert np.abs(s.gyro_radps).max() == pytest.approx(2000.0 * DEG)
    assert np.abs(s.force_mps2).max() == pytest.approx(8.0 * GRAVITY_MPS2)
    assert np.allclose(s.force_mps2 / lsb_a, np.round(s.force_mps2 / lsb_a), atol=1e-6)
    again, other = ImuModel(seed=5).sample(truth_g, truth_f), ImuModel(seed=6).sample(truth_g, truth_f)
    assert np.array_equal(again.gyro_radps, s.gyro_radps)
    assert not np.array_equal(other.gyro_radps, s.gyro_radps)


def test_wrong_parameters_fail_clearly():
    with pytest.raises(ValueError, match="rate_hz"):
        ImuModel(rate_hz=0.0)
    with pytest.raises(ValueError, match="seed"):
        ImuModel(seed=-1)
    with pytest.raises(ValueError, match="accel_offset_mg"):
        ImuModel(accel_offset_mg=-2.0)
    with pytest.raises(ValueError, match="gyro_noise_density"):
        replace(ICM20602, gyro_noise_density_dps_per_sqrt_hz=float("nan"))
    with pytest.raises(ValueError, match="force samples"):
        ImuModel().sample(np.zeros(3), np.zeros((2, 2)))
