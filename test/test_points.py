"""Point kinematics: analytic rigid-body motions and the simulated rollover."""
import numpy as np
import pytest

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.errors import RolloverError
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.core.points import (accel_at_cg, angular_acceleration,
                                             point_kinematics, relative_acceleration_base)
from rollover_kinematics.sim import simulate_dolly


def test_spin_up_about_z_gives_centripetal_and_tangential_acceleration():
    """w = alpha t about z, CG at rest, point at r = (1, 0, 0) m."""
    alpha = 4.0
    t = np.linspace(0, 1, 1001)
    angle = 0.5 * alpha * t ** 2
    q = quat.from_rpy(np.zeros_like(t), np.zeros_like(t), angle)
    gyro = np.stack([np.zeros_like(t), np.zeros_like(t), alpha * t], 1)
    alpha_base = angular_acceleration(t, gyro)
    np.testing.assert_allclose(alpha_base[:, 2], alpha, atol=1e-9)
    zeros = np.zeros((t.size, 3))
    point = point_kinematics(quat.to_rotation_matrix(q), zeros, zeros, zeros, gyro, alpha_base,
                             np.array([1.0, 0, 0]))
    np.testing.assert_allclose(point.position_world[:, :2],
                               np.stack([np.cos(angle), np.sin(angle)], 1),
                               atol=1e-12)
    speed = alpha * t
    np.testing.assert_allclose(point.velocity_world[:, :2],
                               np.stack([-speed * np.sin(angle), speed * np.cos(angle)], 1),
                               atol=1e-12)
    # in body axes: radial -w^2 r, tangential alpha r
    np.testing.assert_allclose(point.accel_base[:, 0], -(alpha * t) ** 2, atol=1e-9)
    np.testing.assert_allclose(point.accel_base[:, 1], alpha, atol=1e-9)


def test_point_on_the_simulated_rollover_matches_differentiated_truth():
    """Rigid-body formula from CG truth vs finite differences of p_CG + M r."""
    sim = simulate_dolly()
    r = np.array([0.4, -0.35, 0.6])                     # a driver's head, roughly
    rotation = quat.to_rotation_matrix(sim.q_world_base)
    accel_base = quat.rotate_inverse(sim.q_world_base, sim.accel_world)
    point = point_kinematics(rotation, sim.position_world, sim.velocity_world, accel_base,
                             sim.gyro_body, sim.angular_accel_body, r)
    position = sim.position_world + rotation @ r
    np.testing.assert_allclose(point.position_world, position, atol=1e-12)
    velocity = np.gradient(position, sim.t, axis=0)
    accel = np.gradient(velocity, sim.t, axis=0)
    inner = slice(10, -10)
    np.testing.assert_allclose(point.velocity_world[inner], velocity[inner], atol=2e-4)
    np.testing.assert_allclose(point.accel_world[inner], accel[inner], atol=0.05)
    assert np.abs(point.accel_world).max() > 100       # not trivially small


def dolly_params(**extra):
    return ReconstructionParams(initial_orientation_rpy_deg=(23.0, 0.0, 0.0),
                                initial_velocity_world=(0.0, -13.408, 0.0),
                                bias_window_s=(0.0, 0.3), **extra)


def test_imu_away_from_the_cg_is_corrected_to_the_cg():
    sim = simulate_dolly()
    r_imu = np.array([-0.5, 0.3, 0.2])
    at_imu = sim.accel_body + relative_acceleration_base(sim.gyro_body, sim.angular_accel_body,
                                                         r_imu)
    np.testing.assert_allclose(accel_at_cg(at_imu, sim.gyro_body, sim.angular_accel_body, r_imu),
                               sim.accel_body, atol=1e-9)
    stamps = 10**18 + np.round(sim.t * 1e9).astype(np.int64)
    samples = ImuSamples(stamps, sim.gyro_body, at_imu)
    corrected = reconstruct(samples, dolly_params(imu_position_base=tuple(r_imu))).kinematics
    uncorrected = reconstruct(samples, dolly_params()).kinematics
    first_3s = sim.t <= 3.0
    error = np.linalg.norm(corrected.position_world - sim.position_world, axis=1)[first_3s].max()
    error_without = np.linalg.norm(uncorrected.position_world - sim.position_world,
                                   axis=1)[first_3s].max()
    assert error < 0.005
    assert error_without > 20 * error


def test_reconstruct_outputs_named_points():
    sim = simulate_dolly()
    stamps = 10**18 + np.round(sim.t * 1e9).astype(np.int64)
    result = reconstruct(ImuSamples(stamps, sim.gyro_body, sim.accel_body),
                         dolly_params(point_names=('head', 'sensor2'),
                                      point_positions_base=(0.4, -0.35, 0.6, 1.2, 0.0, -0.1)))
    assert set(result.points) == {'head', 'sensor2'}
    rotation = quat.to_rotation_matrix(sim.q_world_base)
    truth = sim.position_world + rotation @ np.array([1.2, 0.0, -0.1])
    first_3s = sim.t <= 3.0
    assert np.abs(result.points['sensor2'].position_world - truth)[first_3s].max() < 0.005


def test_bad_point_parameters():
    with pytest.raises(RolloverError, match='3 numbers per name'):
        dolly_params(point_names=('head',), point_positions_base=(1.0, 2.0))
    with pytest.raises(RolloverError, match="point name 'my head'"):
        dolly_params(point_names=('my head',), point_positions_base=(1.0, 2.0, 3.0))


def test_validation_accelerometer_agrees_with_rigid_body_prediction():
    """The paper's check: a second accelerometer integrated on its own lands on p_CG + M r;
    placed wrongly in the parameters it does not."""
    from rollover_kinematics.core.validation import validate_point_accelerometer
    sim = simulate_dolly()
    r = np.array([1.2, 0.0, -0.1])
    at_point = sim.accel_body + relative_acceleration_base(sim.gyro_body, sim.angular_accel_body, r)
    stamps = 10**18 + np.round(sim.t * 1e9).astype(np.int64)
    params = dolly_params()
    result = reconstruct(ImuSamples(stamps, sim.gyro_body, sim.accel_body), params)
    args = (result.kinematics, result.alpha_base, result.offsets.q_world_base0, params,
            result.sample_rate_hz, stamps, at_point)
    good = validate_point_accelerometer(*args, r)
    assert max(good.difference_at((3.0,))) < 0.005
    truth = sim.position_world + quat.to_rotation_matrix(sim.q_world_base) @ r
    assert np.abs(good.integrated_world - truth)[sim.t <= 3.0].max() < 0.005
    wrong = validate_point_accelerometer(*args, r + np.array([0.0, 0.2, 0.0]))
    assert max(wrong.difference_at((3.0,))) > 0.2     # 0.2 m off: about 0.4 m by 3 s
    with pytest.raises(RolloverError, match='stamps of the CG IMU'):
        validate_point_accelerometer(*args[:5], stamps + 1, at_point, r)
