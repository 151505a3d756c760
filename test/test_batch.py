"""The batch reconstruction chunk by chunk (core/batch.py, issue 10) gives today's results.

Bit for bit: the carried integrals, the end condition's corrections, the end window's
attitude check and the validation accelerometer against their whole-record functions; the
reconstruction in one chunk against the default chunks. Within 1e-9 of each field's range:
`core.record.reconstruct` and the bag the `reconstruct` command writes chunk by chunk
against `whole_record`, the reconstruction of before the chunks (the whole-record functions
over whole arrays). Chunking the integration itself changes rounding only.
"""
import dataclasses
from typing import NamedTuple

import numpy as np
import pytest

from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.core import batch, pipeline, record
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.core.drift import EndCorrection, correct_drift
from rollover_kinematics.core.navigation import trapezoid_integral
from rollover_kinematics.core.params import point_positions
from rollover_kinematics.core.pipeline import ImuSamples, Kinematics
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.core.points import (
    PointKinematics,
    point_kinematics,
    relative_acceleration_base,
)
from rollover_kinematics.core.rest import (
    EndWindow,
    RestAttitude,
    detect_end_window,
    end_rest_attitude,
)
from rollover_kinematics.core.validation import PointValidation, validate_point_accelerometer
from rollover_kinematics.io import cdr
from rollover_kinematics.io.bag import read_imu, read_topic_raw
from rollover_kinematics.io.exporters import read_results
from rollover_kinematics.io.outputs import VALIDATION_TOPIC
from rollover_kinematics.io.params import default_config_path, load_params
from rollover_kinematics.sim import DollyScenario, SensorNoise, add_sensor_noise, simulate_dolly

LEVER = (0.3, -0.2, 0.1)                   # m: the IMU away from the CG
SECOND = (-0.4, 0.3, 0.2)                  # m: the validation accelerometer


def chunks(n, sizes):
    """Slices covering range(n) with the sizes repeated."""
    out, start, k = [], 0, 0
    while start < n:
        out.append(slice(start, min(n, start + sizes[k % len(sizes)])))
        start, k = out[-1].stop, k + 1
    return out


@pytest.fixture(scope='module')
def dolly():
    """The realistic dolly, 6 s: IMU at a lever arm, a body point, end_condition rest with
    the surveyed final position, a second accelerometer."""
    sim = simulate_dolly(DollyScenario(duration_s=6.0))
    gyro, accel = add_sensor_noise(sim, SensorNoise(), 0)
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    at_imu = accel + relative_acceleration_base(sim.gyro_body, sim.angular_accel_body,
                                                np.array(LEVER))
    second = sim._replace(accel_body=sim.accel_body + relative_acceleration_base(
        sim.gyro_body, sim.angular_accel_body, np.array(SECOND)))
    params = dataclasses.replace(
        load_params(default_config_path('j2114_dolly.yaml'))[0], end_condition='rest',
        final_position_world=tuple(sim.position_world[-1] - sim.position_world[0]),
        imu_position_base=LEVER, point_names=('head',), point_positions_base=(-0.3, 0.35, 0.45),
        validation_accel_position_base=SECOND)
    return ImuSamples(stamps, gyro, at_imu), params, add_sensor_noise(second, SensorNoise(), 1)[1]


@pytest.mark.parametrize('sizes', [[1], [2, 7], [1000], [4096, 1, 33]])
def test_cumulative_trapezoid_is_the_whole_integral(sizes):
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.5, 1.5, 3001)) * 1e-4
    rate = rng.normal(size=(t.size, 3)) * 50
    whole = trapezoid_integral(t, rate, np.array([0.5, -2.0, 13.0]))
    integral = batch.CumulativeTrapezoid()
    parts = [integral.push(t[s], rate[s], np.array([0.5, -2.0, 13.0])) for s in chunks(t.size,
                                                                                    sizes)]
    np.testing.assert_array_equal(np.concatenate(parts), whole)


@pytest.mark.parametrize('survey', [(), (1.5, -20.0, 0.2)])
@pytest.mark.parametrize('window', [EndWindow(2000, 3001, (0.2, 0.3), True),
                                    EndWindow(1500, 2500, (0.15, 0.25), False)])
def test_drift_plan_in_chunks_is_correct_drift(survey, window):
    rng = np.random.default_rng(2)
    t = np.arange(3001) * 1e-4
    a = rng.normal(size=(t.size, 3))
    v = trapezoid_integral(t, a, np.array([0.0, -13.4, 0.0]))
    p = trapezoid_integral(t, v, np.zeros(3))
    whole = correct_drift(t, a, v, p, 0.03, window, survey)
    plan = batch.drift_plan(t, *batch.event_indices(t, 0.03, window), v[window.start],
                            v[window.stop - 1])
    if survey:
        step_one = v.copy()
        plan.correct(0, t, step_one, a.copy())
        plan, _ = plan.with_survey(t, np.asarray(survey),
                                   trapezoid_integral(t, step_one, p[0])[window.stop - 1])
    position = batch.CumulativeTrapezoid()
    velocity, accel, positions = [], [], []
    for s in chunks(t.size, [700, 1, 999]):
        vs, as_ = v[s].copy(), a[s].copy()
        plan.correct(s.start, t[s], vs, as_)
        velocity.append(vs)
        accel.append(as_)
        positions.append(position.push(t[s], vs, p[0]))
    np.testing.assert_array_equal(np.concatenate(velocity), whole.velocity_world)
    np.testing.assert_array_equal(np.concatenate(accel), whole.accel_world)
    np.testing.assert_array_equal(np.concatenate(positions), whole.position_world)


def test_end_attitude_and_validation_in_chunks_are_the_whole_record_checks(dolly):
    samples, params, second = dolly
    result = reconstruct(samples, params)
    kin, n = result.kinematics, len(samples.stamps_ns)
    window = EndWindow(n - 2000, n, (5.8, 6.0), True)
    whole = end_rest_attitude(window, samples.accel, result.offsets.accel_bias,
                              kin.q_world_base, params.gravity, 3.0)
    measured = np.mean(samples.accel[window.start:], axis=0) - result.offsets.accel_bias
    attitude = batch.EndAttitude(window, measured, params.gravity, 3.0)
    stream = batch.PointValidationStream(params, result.offsets.q_world_base0,
                                         result.sample_rate_hz, kin.stamps_ns, samples.stamps_ns,
                                         second)
    parts = []
    for s in chunks(n, [5000, 3, 8192]):
        attitude.push(s.start, kin.q_world_base[s])
        parts.append(stream.push(pipeline._take(kin, s.start, s.stop), result.alpha_base[s]))
    check = attitude.check()
    assert (check.window, check.window_s, check.angle_deg) == (whole.window, whole.window_s,
                                                               whole.angle_deg)
    np.testing.assert_array_equal(check.gravity_base, whole.gravity_base)
    np.testing.assert_array_equal(check.specific_force_base, whole.specific_force_base)
    reference = validate_point_accelerometer(kin, result.alpha_base, result.offsets.q_world_base0,
                                             params, result.sample_rate_hz, samples.stamps_ns,
                                             second, np.array(SECOND))
    for name in ('stamps_ns', 'integrated_world', 'predicted_world', 'difference_m'):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]),
                                      getattr(reference, name), err_msg=name)
    assert stream.difference_at() == reference.difference_at((1.0, 2.0, 3.0))


def test_chunking_the_integration_changes_rounding_only(dolly, monkeypatch):
    """One chunk is the whole-record path of before (KinematicsStream over the record, then
    the end condition and the body points over whole arrays): the default chunks give the
    same filtered record, stamps and angular accelerations, and kinematics equal to
    rounding."""
    samples, params, _ = dolly
    chunked = reconstruct(samples, params)
    monkeypatch.setattr(record, 'SWEEP_SAMPLES', 10**9)
    whole = reconstruct(samples, params)
    for name in ('stamps_ns', 'gyro', 'accel'):
        np.testing.assert_array_equal(getattr(chunked.conditioned, name),
                                      getattr(whole.conditioned, name))
    np.testing.assert_array_equal(chunked.alpha_base, whole.alpha_base)
    np.testing.assert_array_equal(chunked.kinematics.gyro_base, whole.kinematics.gyro_base)
    for name, scale in (('q_world_base', 1.0), ('position_world', 20.0),
                        ('velocity_world', 15.0), ('accel_world', 200.0)):
        np.testing.assert_allclose(getattr(chunked.kinematics, name),
                                   getattr(whole.kinematics, name), rtol=0,
                                   atol=scale * 1e-13, err_msg=name)
    np.testing.assert_allclose(chunked.points['head'].position_world,
                               whole.points['head'].position_world, rtol=0, atol=2e-12)
    np.testing.assert_allclose(chunked.end_correction.velocity_m_s,
                               whole.end_correction.velocity_m_s, rtol=0, atol=1e-13)
    assert chunked.rest_attitude[0].angle_deg == whole.rest_attitude[0].angle_deg   # offsets


class WholeRecord(NamedTuple):
    """`whole_record`'s results."""

    kinematics: Kinematics
    alpha_base: np.ndarray
    points: dict[str, PointKinematics]
    end_correction: EndCorrection
    end_attitude: RestAttitude
    validation: PointValidation


def whole_record(samples, params, second) -> WholeRecord:
    """The reconstruction as it was before the chunks (a record without gaps, zero phase,
    end_condition rest with a detected end window): conditioning, one KinematicsStream over
    the whole record, the end window's check, correct_drift, the rotation back to base_link,
    the body points and the validation accelerometer, each over whole arrays."""
    conditioned, offsets = record.condition(samples, params)
    stream = pipeline.KinematicsStream(params, offsets.q_world_base0, samples.stamps_ns[0])
    parts = [c for c in (stream.push(conditioned), stream.finish()) if c is not None]
    kin = Kinematics(*(np.concatenate(f) for f in zip(*(c.kinematics for c in parts))))
    alpha = np.concatenate([c.alpha_base for c in parts])
    t_s = pipeline.stamps_to_seconds(samples.stamps_ns, samples.stamps_ns[0])
    window = detect_end_window(t_s, samples.gyro, samples.accel, offsets, params.gravity, True,
                               params.bias_window_s[1])
    attitude = end_rest_attitude(window, samples.accel, offsets.accel_bias, kin.q_world_base,
                                 params.gravity, params.rest_attitude_warn_deg)
    fixed = correct_drift(t_s, kin.accel_world, kin.velocity_world, kin.position_world,
                          params.bias_window_s[1], window, params.final_position_world,
                          params.gravity)
    rotation = quat.to_rotation_matrix(kin.q_world_base)
    kin = kin._replace(position_world=fixed.position_world, velocity_world=fixed.velocity_world,
                       velocity_base=np.einsum('nji,nj->ni', rotation, fixed.velocity_world),
                       accel_world=fixed.accel_world,
                       accel_base=kin.accel_base - np.einsum('nji,nj->ni', rotation,
                                                             fixed.accel_removed))
    points = {name: point_kinematics(rotation, kin.position_world, kin.velocity_world,
                                     kin.accel_base, kin.gyro_base, alpha, r)
              for name, r in point_positions(params).items()}
    validation = validate_point_accelerometer(
        kin, alpha, offsets.q_world_base0, params, pipeline.nominal_rate_hz(samples.stamps_ns),
        samples.stamps_ns, second, np.array(params.validation_accel_position_base))
    return WholeRecord(kin, alpha, points, fixed.correction, attitude, validation)


def assert_close(actual, expected, name):
    """Equal within 1e-9 of the field's range (relative)."""
    expected = np.asarray(expected, dtype=float)
    scale = float(np.max(np.abs(expected))) or 1.0
    np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-9 * scale, err_msg=name)


CG_FIELDS = ('q_world_base', 'rpy', 'position_world', 'velocity_world', 'velocity_base',
             'accel_world', 'accel_base', 'gyro_base')


def test_reconstruct_in_chunks_is_the_whole_record_reconstruction(dolly):
    samples, params, second = dolly
    ref = whole_record(samples, params, second)
    found = reconstruct(samples, params)
    assert len(found.kinematics.stamps_ns) > 5 * batch.SWEEP_SAMPLES       # several chunks
    np.testing.assert_array_equal(found.kinematics.stamps_ns, samples.stamps_ns)
    for name in CG_FIELDS:
        assert_close(getattr(found.kinematics, name), getattr(ref.kinematics, name), name)
    assert_close(found.alpha_base, ref.alpha_base, 'alpha_base')
    for name in PointKinematics._fields:
        assert_close(getattr(found.points['head'], name), getattr(ref.points['head'], name),
                     f'head {name}')
    for name in ('velocity_m_s', 'accel_bias_m_s2', 'window_drift_m_s'):
        assert_close(getattr(found.end_correction, name), getattr(ref.end_correction, name),
                     name)
    assert found.end_correction.survey is not None
    for name in ('residual_before_m', 'residual_m', 'position_accel_m_s2'):
        assert_close(getattr(found.end_correction.survey, name),
                     getattr(ref.end_correction.survey, name), f'survey {name}')
    end = found.rest_attitude[-1]
    assert (end.window, end.window_s) == (ref.end_attitude.window, ref.end_attitude.window_s)
    assert_close(end.angle_deg, ref.end_attitude.angle_deg, 'end attitude angle')


@pytest.fixture(scope='module')
def written(tmp_path_factory):
    """The `reconstruct` command over a simulated bag with every pass and output topic."""
    work = tmp_path_factory.mktemp('batch-bag')
    simulate_bag(work / 'sim', 10_000.0, 6.0, 'realistic', seed=3, validation_position=SECOND)
    params_file = work / 'full.yaml'
    params_file.write_text(default_config_path('j2114_dolly.yaml').read_text() + f"""---
/**:
  ros__parameters:
    end_condition: rest
    imu_position_base: {list(LEVER)}
    point_names: [head]
    point_positions_base: [-0.3, 0.35, 0.45]
    validation_accel_topic: /imu/validation
    validation_accel_position_base: {list(SECOND)}
""")
    done = reconstruct_bag(work / 'sim', work / 'out', params_file, '/imu/data_raw', quiet=True)
    return work, params_file, done


def test_the_written_bag_is_the_whole_record_reconstruction(written):
    work, params_file, done = written
    params = load_params(params_file)[0]
    raw = read_imu(work / 'sim', '/imu/data_raw')
    second = read_imu(work / 'sim', '/imu/validation').linear_acceleration
    samples = ImuSamples(raw.stamps_ns, raw.angular_velocity, raw.linear_acceleration)
    ref = whole_record(samples, params, second)
    series = read_results(work / 'out')
    np.testing.assert_array_equal(series.stamps_ns, samples.stamps_ns)
    bag = series.kinematics()
    for name in CG_FIELDS:
        assert_close(getattr(bag, name), getattr(ref.kinematics, name), name)
    assert_close(series.alpha_base, ref.alpha_base, 'alpha_base')
    head, = series.points
    assert_close(head.position_world, ref.points['head'].position_world, 'head position')
    assert (head.velocity_frame, head.accel_frame) == ('base_link', 'world')
    assert_close(quat.rotate(bag.q_world_base, head.velocity),
                 ref.points['head'].velocity_world, 'head velocity')
    assert_close(head.accel, ref.points['head'].accel_world, 'head accel')
    for kind, expected in (('integrated', ref.validation.integrated_world),
                           ('predicted', ref.validation.predicted_world)):
        decoded = cdr.decode_vector3_stamped(
            read_topic_raw(work / 'out', VALIDATION_TOPIC.format(kind=kind))[1])
        np.testing.assert_array_equal(decoded.stamps_ns, samples.stamps_ns)
        assert_close(decoded.vector, expected, kind)
    assert done.samples == len(samples.stamps_ns)
    assert_close(done.end_correction.velocity_m_s, ref.end_correction.velocity_m_s, 'drift')
