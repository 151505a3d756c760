"""Causal mode aligned in time (core/causal.py, issue 9).

Measured on the simulated dolly (10 kHz, config/j2114_dolly.yaml; bench/causal.py prints
the full table): max CG displacement / attitude error over 3 s, realistic (seed 0):
zero-phase 0.0098 m / 0.0063 deg, causal as it was 0.304 m / 0.042 deg, causal aligned and
predicted 0.0098 m / 0.0064 deg; clean: 2.5e-6 m, 1.9e-5 m (predicted).
"""
import dataclasses
import math

import numpy as np
import pytest
import scipy.signal

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.attitude import AttitudeIntegrator
from rollover_kinematics.core.causal import (
    ALIGNMENTS,
    History,
    causal_delays,
    dc_group_delay_samples,
)
from rollover_kinematics.core.cfc import CausalCfcFilter, biquad_run, cfc_coefficients
from rollover_kinematics.core.navigation import TrapezoidIntegrator, remove_gravity
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.pipeline import (
    Conditioner,
    ImuSamples,
    KinematicsStream,
    stamps_to_seconds,
)
from rollover_kinematics.core.points import relative_acceleration_base
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.errors import ParamError
from rollover_kinematics.io.params import default_config_path, load_params
from rollover_kinematics.sim import (
    DollyScenario,
    SensorNoise,
    add_sensor_noise,
    dolly_truth_at,
    impact_times_s,
    simulate_dolly,
)

RATE = 10_000.0
STAMP0 = 5_000_000_000


def stamps_for(n):
    return STAMP0 + np.arange(n, dtype=np.int64) * int(1e9 / RATE)


def run_stream(stream, samples, sizes):
    """Kinematics (and the chunks) of `samples` pushed in chunks of `sizes` (cycled)."""
    chunks, i, k = [], 0, 0
    n = len(samples.stamps_ns)
    while i < n:
        size = sizes[k % len(sizes)]
        k += 1
        chunks.append(stream.push(ImuSamples(*(a[i:i + size] for a in samples))))
        i += size
    chunks.append(stream.finish())
    return [c for c in chunks if c is not None]


def joined(chunks, field='kinematics'):
    parts = [getattr(c, field) for c in chunks]
    return type(parts[0])(*(np.concatenate(f) for f in zip(*parts)))


# --------------------------------------------------------------------------- delays
@pytest.mark.parametrize('cfc, rate', [(60, 10_000), (60, 20_000), (180, 10_000),
                                       (600, 8_000), (1000, 10_000), (1000, 20_000)])
def test_dc_group_delay_analytic_scipy_and_impulse_response(cfc, rate):
    section = cfc_coefficients(cfc, rate)
    tau = dc_group_delay_samples(section)
    _, scipy_tau = scipy.signal.group_delay((section.b, section.a), w=[0.0], fs=rate)
    assert tau == pytest.approx(scipy_tau[0], rel=1e-9)
    # closed form of the J211 section: 1 / (sqrt(2) tan(pi 2.0775 CFC / rate))
    assert tau == pytest.approx(1.0 / (math.sqrt(2.0) * math.tan(math.pi * 2.0775 * cfc / rate)),
                                rel=1e-9)
    # the impulse response: mean = tau, second central moment 0 (a pure delay to 2nd order)
    impulse = np.zeros((200_000, 1))
    impulse[0] = 1.0
    h = biquad_run(section, impulse, np.zeros((2, 1)), np.zeros((2, 1)))[:, 0]
    k = np.arange(h.size)
    mean = (k * h).sum() / h.sum()
    assert mean == pytest.approx(tau, rel=1e-9)
    assert abs(((k - mean) ** 2 * h).sum() / h.sum()) < 1e-6 * tau ** 2


def test_delays_of_the_dolly_config():
    params, _ = load_params(default_config_path())
    delays = causal_delays(params, RATE)
    assert delays.accel_s == pytest.approx(1.8048e-3, abs=1e-7)      # CFC 60: 18.05 samples
    assert delays.gyro_s == pytest.approx(0.0925e-3, abs=1e-7)       # CFC 1000: 0.925
    assert delays.gravity_s == pytest.approx(delays.accel_s - delays.gyro_s)


# --------------------------------------------------------------------------- analytic
OMEGA = 2.0 * math.pi          # rad/s, constant roll rate about body x
G = 9.80665
T_END = 3.0


def constant_roll():
    """A body rolling at OMEGA about x at a fixed point (also before t = 0), causally
    filtered as the conditioner does (no offsets): gravity only in the specific force."""
    n = int(T_END * RATE) + 1
    t = np.arange(n) / RATE
    q = quat.from_rpy(OMEGA * t, np.zeros(n), np.zeros(n))
    specific_force = quat.rotate_inverse(q, np.tile([0.0, 0.0, G], (n, 1)))
    gyro = np.tile([OMEGA, 0.0, 0.0], (n, 1))
    filtered = ImuSamples(stamps_for(n), CausalCfcFilter(1000.0, RATE, 3).push(gyro),
                          CausalCfcFilter(60.0, RATE, 3).push(specific_force))
    return t, q, filtered


def roll_kinematics(mode):
    t, q, filtered = constant_roll()
    params = ReconstructionParams(gravity=G)
    stream = KinematicsStream(params, q[0], filtered.stamps_ns[0], 'causal', RATE, mode)
    return t, q, joined(run_stream(stream, filtered, [len(t)]))


def test_constant_roll_uncorrected_error_is_the_computed_one():
    """Gravity removed with the exact attitude q(t) from a specific force that the CFC 60
    section delays by its phase phi at OMEGA: the world acceleration is off by the constant
    |H| Rx(phi) g_up - g_up, so the displacement error at T is that times T^2 / 2."""
    _, q, kin = roll_kinematics('none')
    assert np.degrees(quat.angle_between(kin.q_world_base, q)).max() < 1e-6  # rate exact
    section = cfc_coefficients(60.0, RATE)
    _, response = scipy.signal.freqz(section.b, section.a, worN=[OMEGA / (2 * math.pi)], fs=RATE)
    gain, phi = abs(response[0]), -np.angle(response[0])
    assert phi / OMEGA == pytest.approx(causal_delays(ReconstructionParams(), RATE).accel_s,
                                        rel=1e-4)
    error_accel = np.array([0.0, -gain * G * math.sin(phi), G * (gain * math.cos(phi) - 1.0)])
    expected = error_accel * T_END ** 2 / 2
    assert np.linalg.norm(expected) == pytest.approx(0.50, abs=0.01)   # 2 g sin(phi/2) T^2/2
    np.testing.assert_allclose(kin.position_world[-1], expected, rtol=0,
                               atol=0.01 * np.linalg.norm(expected))


@pytest.mark.parametrize('mode', ['gravity', 'predict'])
def test_constant_roll_aligned_has_no_such_error(mode):
    t, q, kin = roll_kinematics(mode)
    delays = causal_delays(ReconstructionParams(), RATE)
    if mode == 'gravity':      # the attitude describes t - tau_g
        q = quat.from_rpy(OMEGA * (t - delays.gyro_s), np.zeros(t.size), np.zeros(t.size))
    assert np.degrees(quat.angle_between(kin.q_world_base, q)).max() < 1e-6
    # the CG does not move: what is left is the filters' start (steady at the first sample)
    assert np.abs(kin.position_world).max() < 5e-4       # against 0.50 m uncorrected
    assert np.abs(kin.velocity_world[t > 0.1]).max() < 5e-4


# --------------------------------------------------------------------------- streaming
def moving_samples(seconds=0.6, seed=1):
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    t = np.arange(n) / RATE
    moving = (t > 0.3)[:, None]
    gyro = np.stack([6 * np.sin(9 * t), 2 * np.cos(7 * t), 0.8 * np.sin(13 * t)], 1) * moving
    accel = np.stack([20 * np.sin(25 * t), 30 * np.cos(17 * t), 9.8 + 5 * np.sin(9 * t)], 1)
    accel = np.where(moving, accel, [0.0, 0.0, 9.80665])
    gyro = gyro + 0.01 * rng.normal(size=gyro.shape)
    accel = accel + 0.05 * rng.normal(size=accel.shape)
    return ImuSamples(stamps_for(n), gyro, accel)


LEVER_PARAMS = ReconstructionParams(bias_window_s=(0.0, 0.25), imu_position_base=(0.5, -0.2, 0.1),
                                    initial_velocity_world=(1.0, -3.0, 0.0),
                                    point_names=('head',), point_positions_base=(0.3, 0.4, 0.6))


def causal_stream_kinematics(samples, params, sizes, mode='predict'):
    """Conditioner (causal) + KinematicsStream, both fed in chunks of `sizes`."""
    conditioner = Conditioner(params, RATE, 'causal')
    stream, chunks, i, k = None, [], 0, 0
    n = len(samples.stamps_ns)
    while i < n:
        size = sizes[k % len(sizes)]
        k += 1
        ready = conditioner.push(ImuSamples(*(a[i:i + size] for a in samples)))
        i += size
        if len(ready.stamps_ns):
            if stream is None:
                stream = KinematicsStream(params, conditioner.offsets.q_world_base0,
                                          samples.stamps_ns[0], 'causal', RATE, mode)
            chunks.append(stream.push(ready))
    chunks.append(stream.finish())
    return [c for c in chunks if c is not None]


@pytest.mark.parametrize('mode', ['gravity', 'predict'])
@pytest.mark.parametrize('sizes', [[1], [7], [1000], [7, 1, 333]])
def test_causal_aligned_is_chunk_size_independent(mode, sizes):
    samples = moving_samples()
    whole = causal_stream_kinematics(samples, LEVER_PARAMS, [len(samples.stamps_ns)], mode)
    pieces = causal_stream_kinematics(samples, LEVER_PARAMS, sizes, mode)
    a, b = joined(whole), joined(pieces)
    np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
    assert len(b.stamps_ns) == len(samples.stamps_ns)
    assert np.degrees(quat.angle_between(a.q_world_base, b.q_world_base)).max() < 1e-9
    for field in ('position_world', 'velocity_world', 'accel_world', 'accel_base'):
        np.testing.assert_allclose(getattr(b, field), getattr(a, field), rtol=0, atol=1e-9)
    head_whole = np.concatenate([c.points['head'].position_world for c in whole])
    head_pieces = np.concatenate([c.points['head'].position_world for c in pieces])
    np.testing.assert_allclose(head_pieces, head_whole, rtol=0, atol=1e-9)


def test_causal_aligned_uses_no_later_sample():
    """Results up to a sample do not change when the samples after it change (with a lever
    arm the central difference of the rates looks one sample ahead, as before)."""
    samples = moving_samples()
    n = len(samples.stamps_ns)
    cut = n - 1200
    changed = ImuSamples(samples.stamps_ns, samples.gyro.copy(), samples.accel.copy())
    changed.gyro[cut:] += 3.0
    changed.accel[cut:] -= 40.0
    a = joined(causal_stream_kinematics(samples, LEVER_PARAMS, [n]))
    b = joined(causal_stream_kinematics(changed, LEVER_PARAMS, [n]))
    before = slice(0, cut - 1)
    angle = quat.angle_between(a.q_world_base[before], b.q_world_base[before])
    assert np.degrees(angle).max() < 1e-10
    np.testing.assert_allclose(b.position_world[before], a.position_world[before], rtol=0,
                               atol=1e-12)
    assert np.abs(b.position_world[cut + 10:] - a.position_world[cut + 10:]).max() > 1e-3


def test_aligned_modes_hold_back_no_more_than_before():
    samples = moving_samples(seconds=0.4)
    conditioner = Conditioner(LEVER_PARAMS, RATE, 'causal')
    ready = conditioner.push(samples)
    for filter_mode, mode in [('zero_phase', 'predict')] + [('causal', m) for m in ALIGNMENTS]:
        stream = KinematicsStream(LEVER_PARAMS, conditioner.offsets.q_world_base0,
                                  samples.stamps_ns[0], filter_mode, RATE, mode)
        first = stream.push(ImuSamples(*(a[:500] for a in ready)))
        second = stream.push(ImuSamples(*(a[500:] for a in ready)))
        assert len(first.kinematics.stamps_ns) == 499
        assert len(second.kinematics.stamps_ns) == len(ready.stamps_ns) - 500
        assert len(stream.finish().kinematics.stamps_ns) == 1


def plain_integration(params, q0, origin_ns, conditioned):
    """The integration as it was before the causal alignment (reference, no lever arm), in
    the stream's two pieces (all samples but the newest, then the newest)."""
    attitude = AttitudeIntegrator(q0, params.integrator)
    velocity = TrapezoidIntegrator(np.asarray(params.initial_velocity_world, float))
    position = TrapezoidIntegrator(np.zeros(3))
    out = []
    for piece in (slice(0, -1), slice(-1, None)):
        t_s = stamps_to_seconds(conditioned.stamps_ns[piece], origin_ns)
        q = attitude.push(t_s, conditioned.gyro[piece])
        inertial = remove_gravity(q, conditioned.accel[piece], params.gravity,
                                  quat.to_rotation_matrix(q))
        v = velocity.push(t_s, inertial.accel_world)
        out.append((q, position.push(t_s, v), v, inertial.accel_world))
    return [np.concatenate(f) for f in zip(*out)]


@pytest.mark.parametrize('filter_mode, rate, mode', [
    ('zero_phase', None, 'predict'), ('zero_phase', RATE, 'gravity'), ('causal', RATE, 'none')])
def test_zero_phase_and_alignment_none_are_the_plain_integration_bit_for_bit(filter_mode, rate,
                                                                             mode):
    params = ReconstructionParams(bias_window_s=(0.0, 0.25),
                                  initial_velocity_world=(1.0, -3.0, 0.0))
    samples = moving_samples(seconds=0.5)
    conditioner = Conditioner(params, RATE, 'zero_phase' if filter_mode == 'zero_phase' else
                              'causal')
    ready = conditioner.push(samples)
    ready = ImuSamples(*(np.concatenate([a, b]) for a, b in zip(ready, conditioner.finish())))
    q0 = conditioner.offsets.q_world_base0
    stream = KinematicsStream(params, q0, samples.stamps_ns[0], filter_mode, rate, mode)
    kin = joined(run_stream(stream, ready, [len(ready.stamps_ns)]))
    q, position, velocity, accel = plain_integration(params, q0, samples.stamps_ns[0], ready)
    np.testing.assert_array_equal(kin.q_world_base, q)
    np.testing.assert_array_equal(kin.position_world, position)
    np.testing.assert_array_equal(kin.velocity_world, velocity)
    np.testing.assert_array_equal(kin.accel_world, accel)


def test_reconstruct_is_unchanged_by_the_causal_path():
    """reconstruct (zero-phase) equals the default KinematicsStream on its conditioned data."""
    params = ReconstructionParams(bias_window_s=(0.0, 0.25))
    samples = moving_samples(seconds=0.5)
    whole = reconstruct(samples, params)
    stream = KinematicsStream(params, whole.offsets.q_world_base0, samples.stamps_ns[0],
                              'zero_phase', RATE)
    kin = joined(run_stream(stream, whole.conditioned, [len(samples.stamps_ns)]))
    for a, b in zip(kin, whole.kinematics):
        np.testing.assert_array_equal(a, b)


def test_invalid_arguments():
    params = ReconstructionParams()
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ParamError, match='sample rate'):
        KinematicsStream(params, q0, 0, 'causal')
    with pytest.raises(ParamError, match='alignment'):
        KinematicsStream(params, q0, 0, 'causal', RATE, 'delay')
    with pytest.raises(ParamError, match='filter_mode'):
        KinematicsStream(params, q0, 0, 'forward')


def test_history_reads_between_rows_and_trims_what_is_not_needed():
    history = History(np.array([0.0, 1.0]), np.array([[0.0], [10.0]]))
    history.append(np.array([2.0, 3.0]), np.array([[30.0], [0.0]]))
    np.testing.assert_allclose(history.read(np.array([0.5, 1.0, 2.25, 3.0]))[:, 0],
                               [5.0, 10.0, 22.5, 0.0])
    history.trim(2.5)
    np.testing.assert_array_equal(history.t_s, [2.0, 3.0])


# --------------------------------------------------------------------------- the dolly
@pytest.fixture(scope='module')
def dolly():
    params, _ = load_params(default_config_path())
    scenario = DollyScenario(rate_hz=RATE, duration_s=6.0)
    sim = simulate_dolly(scenario)
    return params, scenario, sim, stamps_for(sim.t.size)


def errors_3s(kin, sim, truth_q=None, truth_p=None):
    truth_q = sim.q_world_base if truth_q is None else truth_q
    truth_p = sim.position_world if truth_p is None else truth_p
    within = sim.t <= 3.0 + 1e-9
    pos = np.linalg.norm(kin.position_world - truth_p, axis=1)[within].max()
    att = np.degrees(quat.angle_between(kin.q_world_base, truth_q))[within].max()
    return pos, att


def test_realistic_dolly_causal_within_target(dolly):
    params, scenario, sim, stamps = dolly
    gyro, accel = add_sensor_noise(sim, SensorNoise(), 0, impact_times_s(scenario))
    samples = ImuSamples(stamps, gyro, accel)
    zp_pos, zp_att = errors_3s(reconstruct(samples, params).kinematics, sim)
    pos, att = errors_3s(reconstruct(samples, params, filter_mode='causal').kinematics,
                         sim)
    print(f'\nrealistic, 3 s: zero-phase {zp_pos:.4f} m {zp_att:.4f} deg; causal predict '
          f'{pos:.4f} m {att:.4f} deg')
    assert pos <= 0.08 and att <= 0.05
    assert pos <= 2 * zp_pos and att <= 2 * zp_att
    old_pos, _ = errors_3s(reconstruct(samples, params, filter_mode='causal',
                                       alignment='none').kinematics, sim)
    assert old_pos > 0.2                 # the issue: the delays not aligned


def test_clean_dolly_causal_residual_and_described_instants(dolly):
    params, scenario, sim, stamps = dolly
    samples = ImuSamples(stamps, sim.gyro_body, sim.accel_body)
    pos, att = errors_3s(reconstruct(samples, params, filter_mode='causal').kinematics,
                         sim)
    assert pos < 1e-4 and att < 1e-4                 # measured 1.9e-5 m, 1.2e-5 deg
    # 'gravity': each result is that of the instant the model says it describes
    delays = causal_delays(params, RATE)
    late = reconstruct(samples, params, filter_mode='causal', alignment='gravity').kinematics
    at_g = dolly_truth_at(scenario, sim.t - delays.gyro_s)
    at_a = dolly_truth_at(scenario, sim.t - delays.accel_s)
    pos, att = errors_3s(late, sim, at_g.q_world_base, at_a.position_world)
    assert pos < 1e-4 and att < 1e-5


def test_clean_dolly_causal_with_a_lever_arm(dolly):
    params, _, sim, stamps = dolly
    r = np.array([0.8, -0.4, 0.3])
    params = dataclasses.replace(params, imu_position_base=tuple(r))
    accel = sim.accel_body + relative_acceleration_base(sim.gyro_body, sim.angular_accel_body, r)
    pos, att = errors_3s(reconstruct(ImuSamples(stamps, sim.gyro_body, accel), params,
                                     filter_mode='causal').kinematics, sim)
    assert pos < 1e-4 and att < 1e-4   # 0.07 m if the lever-arm rates were not delayed
