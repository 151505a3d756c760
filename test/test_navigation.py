"""Offsets, gravity removal and integration: analytic cases with known answers."""
import numpy as np
import pytest

from rollover_kinematics.core import navigation, offsets
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct

G = 9.80665
RATE = 10_000


def static_tilt_samples(roll_deg=23.0, seconds=3.0, gyro_bias=(0.01, -0.02, 0.005),
                        accel_bias=(0.3, -0.2, 0.1)):
    n = int(seconds * RATE) + 1
    stamps = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 100_000
    q0 = quat.from_rpy(np.radians(roll_deg), 0.0, 0.0)
    reading = quat.rotate_inverse(q0, np.array([0.0, 0.0, G]))
    return ImuSamples(stamps, np.tile(gyro_bias, (n, 1)), np.tile(reading + accel_bias, (n, 1)))


def test_dolly_tilt_reads_g_cos_23_on_the_vertical_axis():
    q0 = quat.from_rpy(np.radians(23.0), 0.0, 0.0)
    reading = quat.rotate_inverse(q0, np.array([0.0, 0.0, G]))
    np.testing.assert_allclose(reading,
                               [0.0, G * np.sin(np.radians(23)), G * np.cos(np.radians(23))],
                               atol=1e-12)


def test_static_23_degree_tilt_gives_zero_inertial_acceleration_and_no_drift():
    samples = static_tilt_samples()
    params = ReconstructionParams(initial_orientation_rpy_deg=(23.0, 0.0, 0.0),
                                  initial_velocity_world=(0.0, -13.408, 0.0),
                                  bias_window_s=(0.0, 0.3))
    result = reconstruct(samples, params)
    kin = result.kinematics
    np.testing.assert_allclose(result.offsets.gyro_bias, [0.01, -0.02, 0.005], atol=1e-12)
    np.testing.assert_allclose(result.offsets.accel_bias, [0.3, -0.2, 0.1], atol=1e-12)
    np.testing.assert_allclose(kin.accel_world, 0.0, atol=1e-9)
    np.testing.assert_allclose(kin.accel_base, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.degrees(kin.rpy), np.tile([23.0, 0, 0], (len(kin.rpy), 1)),
                               atol=1e-9)
    t = (samples.stamps_ns - samples.stamps_ns[0]) * 1e-9
    np.testing.assert_allclose(kin.velocity_world, np.tile([0, -13.408, 0], (len(t), 1)), atol=1e-9)
    np.testing.assert_allclose(kin.position_world[:, 1], -13.408 * t, atol=1e-8)
    np.testing.assert_allclose(kin.position_world[:, [0, 2]], 0.0, atol=1e-8)


def test_level_mode_finds_the_tilt_from_the_accelerometer():
    samples = static_tilt_samples(roll_deg=-12.0, accel_bias=(0, 0, 0))
    params = ReconstructionParams(initial_orientation_mode='level', bias_window_s=(0.0, 0.2))
    result = reconstruct(samples, params)
    np.testing.assert_allclose(np.degrees(result.kinematics.rpy[0]), [-12.0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(result.offsets.accel_bias, 0.0)


def test_leaving_gravity_in_would_grow_quadratically():
    """The 1 g shift the method warns about: without removal z falls as g t^2 / 2."""
    samples = static_tilt_samples(roll_deg=0.0, gyro_bias=(0, 0, 0), accel_bias=(0, 0, 0))
    q = np.tile([1.0, 0, 0, 0], (len(samples.stamps_ns), 1))
    inertial = navigation.remove_gravity(q, samples.accel, G)
    np.testing.assert_allclose(inertial.accel_world, 0.0, atol=1e-12)
    t = (samples.stamps_ns - samples.stamps_ns[0]) * 1e-9
    with_gravity = navigation.trapezoid_integral(
        t, navigation.trapezoid_integral(t, samples.accel, np.zeros(3)), np.zeros(3))
    assert with_gravity[-1, 2] == pytest.approx(0.5 * G * t[-1] ** 2, rel=1e-9)


def test_trapezoid_is_exact_for_linear_rates_and_streams():
    t = np.sort(np.random.default_rng(0).uniform(0, 2, 500))
    rate = np.stack([3 * t, -t + 1], axis=1)
    integral = navigation.trapezoid_integral(t, rate, np.array([1.0, 2.0]))
    expected = np.stack([1 + 1.5 * (t ** 2 - t[0] ** 2),
                         2 + (t - t[0]) - 0.5 * (t ** 2 - t[0] ** 2)], 1)
    np.testing.assert_allclose(integral, expected, atol=1e-12)
    stream = navigation.TrapezoidIntegrator(np.array([1.0, 2.0]))
    pieces = [stream.push(t[a:b], rate[a:b]) for a, b in [(0, 1), (1, 100), (100, 500)]]
    np.testing.assert_allclose(np.concatenate(pieces), integral, atol=1e-12)


def test_bias_window_outside_the_data_is_an_error():
    samples = static_tilt_samples(seconds=0.5)
    t = (samples.stamps_ns - samples.stamps_ns[0]) * 1e-9
    with pytest.raises(offsets.OffsetError, match=r'outside the data, which span 0 to 0.5 s'):
        offsets.estimate_offsets(t, samples.gyro, samples.accel, (0.2, 0.9))
    with pytest.raises(offsets.OffsetError, match='holds 5 samples'):
        offsets.estimate_offsets(t, samples.gyro, samples.accel, (0.1, 0.1004))


def test_a_turn_before_a_later_bias_window_is_an_error():
    """The initial attitude is the first sample's: a window after a turn would misplace it."""
    samples = static_tilt_samples(roll_deg=0.0, gyro_bias=(0, 0, 0), accel_bias=(0, 0, 0))
    t = (samples.stamps_ns - samples.stamps_ns[0]) * 1e-9
    gyro = samples.gyro.astype(float)
    gyro[(t > 0.1) & (t < 0.2), 0] = np.radians(30.0)      # 3 deg of roll before 0.5 s
    with pytest.raises(offsets.OffsetError, match=r'turns by up to 3 deg between the first '
                                                  r'sample and the bias window \[0.5, 0.8\]'):
        offsets.estimate_offsets(t, gyro, samples.accel, (0.5, 0.8))
    gyro[(t > 0.1) & (t < 0.2), 0] = np.radians(5.0)       # 0.5 deg: accepted
    offsets.estimate_offsets(t, gyro, samples.accel, (0.5, 0.8))
