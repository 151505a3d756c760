"""The streaming state objects reproduce the offline reconstruction."""
import numpy as np
import pytest

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.pipeline import Conditioner, ImuSamples, KinematicsIntegrator
from rollover_kinematics.core.record import condition, reconstruct
from rollover_kinematics.errors import CfcError, DataError

RATE = 10_000


def wobbling_samples(seconds=1.5, seed=0):
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    t = np.arange(n) / RATE
    moving = t > 0.3
    gyro = np.stack([6 * np.sin(4 * t), np.cos(7 * t), 0.3 * np.sin(13 * t)], 1) * moving[:, None]
    accel = (np.stack([2 * np.sin(5 * t), 3 * np.cos(3 * t), 9.8 + np.sin(9 * t)], 1)
             * moving[:, None])
    accel[~moving] = [0.0, 0.0, 9.80665]
    gyro = gyro + 0.01 * rng.normal(size=gyro.shape)
    accel = accel + 0.05 * rng.normal(size=accel.shape)
    stamps = 5_000_000_000 + np.arange(n, dtype=np.int64) * 100_000
    return ImuSamples(stamps, gyro, accel)


def stream(samples, params, chunk_sizes, filter_mode='zero_phase', rate_hz=RATE):
    conditioner = Conditioner(params, rate_hz, filter_mode)
    integrator = None
    outputs = []
    i = 0
    k = 0
    while i < len(samples.stamps_ns):
        size = chunk_sizes[k % len(chunk_sizes)]
        k += 1
        chunk = ImuSamples(*(a[i:i + size] for a in samples))
        i += size
        ready = conditioner.push(chunk)
        if len(ready.stamps_ns):
            if integrator is None:
                integrator = KinematicsIntegrator(params, conditioner.offsets.q_world_base0,
                                                  samples.stamps_ns[0])
            outputs.append(integrator.push(ready))
    outputs.append(integrator.push(conditioner.finish()))
    return [np.concatenate(field) for field in zip(*outputs)]


@pytest.mark.parametrize('rate_hz', [RATE, None])
@pytest.mark.parametrize('integrator', ['rk4', 'exp'])
def test_streaming_zero_phase_equals_offline(integrator, rate_hz):
    samples = wobbling_samples()
    params = ReconstructionParams(bias_window_s=(0.0, 0.25), integrator=integrator)
    offline = reconstruct(samples, params).kinematics
    streamed = stream(samples, params, [1, 7, 100, 333, 1000], rate_hz=rate_hz)
    np.testing.assert_array_equal(streamed[0], offline.stamps_ns)
    assert np.degrees(quat.angle_between(streamed[1], offline.q_world_base)).max() < 1e-6
    np.testing.assert_allclose(streamed[3], offline.position_world, rtol=0, atol=1e-7)
    np.testing.assert_allclose(streamed[4], offline.velocity_world, rtol=0, atol=1e-7)


def test_causal_mode_lags_and_differs_from_offline():
    samples = wobbling_samples()
    params = ReconstructionParams(bias_window_s=(0.0, 0.25))
    offline = reconstruct(samples, params).kinematics
    streamed = stream(samples, params, [250], filter_mode='causal')
    assert len(streamed[0]) == len(offline.stamps_ns)
    error_deg = np.degrees(quat.angle_between(streamed[1], offline.q_world_base)).max()
    assert 1e-4 < error_deg < 1.0     # the causal filter's phase lag, small but real


@pytest.mark.parametrize('sizes', [[1], [2, 5], [1000], [7, 1, 333]])
def test_kinematics_stream_equals_whole_record_with_lever_arm_and_points(sizes):
    """One-sample hold: chunked central differences equal the whole record's."""
    from rollover_kinematics.core.pipeline import KinematicsStream
    samples = wobbling_samples(seconds=0.4)
    params = ReconstructionParams(bias_window_s=(0.0, 0.25), imu_position_base=(0.5, -0.2, 0.1),
                                  point_names=('head',), point_positions_base=(0.3, 0.4, 0.6))
    whole = reconstruct(samples, params)
    stream = KinematicsStream(params, whole.offsets.q_world_base0, samples.stamps_ns[0])
    conditioned = whole.conditioned
    pieces, i, k = [], 0, 0
    n = len(conditioned.stamps_ns)
    while i < n:
        size = sizes[k % len(sizes)]
        k += 1
        pieces.append(stream.push(ImuSamples(*(a[i:i + size] for a in conditioned))))
        i += size
    pieces.append(stream.finish())
    pieces = [p for p in pieces if p is not None]
    alpha = np.concatenate([p.alpha_base for p in pieces])
    position = np.concatenate([p.kinematics.position_world for p in pieces])
    head = np.concatenate([p.points['head'].position_world for p in pieces])
    np.testing.assert_allclose(alpha, whole.alpha_base, rtol=0, atol=1e-9)
    np.testing.assert_allclose(position, whole.kinematics.position_world, rtol=0, atol=1e-9)
    np.testing.assert_allclose(head, whole.points['head'].position_world, rtol=0, atol=1e-9)
    assert len(alpha) == n


@pytest.mark.parametrize('filter_mode', ['zero_phase', 'causal'])
def test_a_stream_that_ends_with_the_bias_window_is_conditioned_whole(filter_mode):
    """The offsets are estimated at the end of the stream: every sample comes out."""
    params = ReconstructionParams(bias_window_s=(0.0, 0.2))
    samples = ImuSamples(*(a[:2001] for a in wobbling_samples(seconds=0.3)))   # 0 to 0.2 s
    conditioner = Conditioner(params, RATE, filter_mode)
    assert len(conditioner.push(samples).stamps_ns) == 0
    out = conditioner.finish()
    np.testing.assert_array_equal(out.stamps_ns, samples.stamps_ns)
    if filter_mode == 'zero_phase':
        offline, _ = condition(samples, params, RATE)
        np.testing.assert_allclose(out.gyro, offline.gyro, rtol=0, atol=1e-6)
        np.testing.assert_allclose(out.accel, offline.accel, rtol=0, atol=1e-6)



def _condition_in_chunks(conditioner, samples, sizes):
    out, i, k = [], 0, 0
    while i < len(samples.stamps_ns):
        out.append(conditioner.push(ImuSamples(*(a[i:i + sizes[k % len(sizes)]]
                                                 for a in samples))))
        i += sizes[k % len(sizes)]
        k += 1
    out.append(conditioner.finish())
    return [np.concatenate(field) for field in zip(*out)]


@pytest.mark.parametrize('filter_mode', ['zero_phase', 'causal'])
@pytest.mark.parametrize('sizes', [[1000], [7, 1, 333], [100_000]])
def test_conditioner_without_rate_equals_the_one_given_the_rate(filter_mode, sizes):
    """Started without the sample rate, the core buffers the bias window, takes the nominal
    rate from the buffered stamps and then gives exactly what it gives with the rate."""
    samples = wobbling_samples(seconds=0.6)
    params = ReconstructionParams(bias_window_s=(0.0, 0.25))
    given = Conditioner(params, RATE, filter_mode)
    found = Conditioner(params, None, filter_mode)
    assert found.rate_hz is None and found.lag_samples is None
    a = _condition_in_chunks(given, samples, sizes)
    b = _condition_in_chunks(found, samples, sizes)
    assert found.rate_hz == RATE and found.lag_samples == given.lag_samples
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(found.offsets.q_world_base0, given.offsets.q_world_base0)


def test_conditioner_without_rate_takes_the_look_ahead_in_seconds():
    params = ReconstructionParams(bias_window_s=(0.0, 0.25))
    samples = wobbling_samples(seconds=0.4)
    found = Conditioner(params, None, lag_s=0.0123)
    _condition_in_chunks(found, samples, [500])
    assert found.lag_samples == 123 == Conditioner(params, RATE, lag_samples=123).lag_samples


def test_conditioner_without_rate_refuses_a_cfc_too_high_once_the_window_has_passed():
    """1 kHz with gyro CFC 1000: nothing is refused before the rate is known, then push
    raises CfcError (and keeps raising)."""
    params = ReconstructionParams(bias_window_s=(0.0, 0.25))
    n = 1000
    stamps = 5_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    samples = ImuSamples(stamps, np.zeros((n, 3)), np.tile([0.0, 0.0, 9.80665], (n, 1)))
    conditioner = Conditioner(params)
    assert len(conditioner.push(ImuSamples(*(a[:200] for a in samples))).stamps_ns) == 0
    with pytest.raises(CfcError, match='CFC 1000 needs a sample rate of at least 10000 Hz'):
        conditioner.push(ImuSamples(*(a[200:400] for a in samples)))
    with pytest.raises(CfcError):
        conditioner.push(ImuSamples(*(a[400:] for a in samples)))
    with pytest.raises(CfcError, match='CFC 1000'):     # with the rate: at once
        Conditioner(params, 1000.0)


def test_conditioner_without_rate_at_the_end_of_a_short_stream():
    """A stream that ends with the bias window: finish takes the rate and the offsets from
    what came (as with the rate); fewer than two samples cannot tell the rate."""
    params = ReconstructionParams(bias_window_s=(0.0, 0.2))
    samples = ImuSamples(*(a[:2001] for a in wobbling_samples(seconds=0.3)))   # 0 to 0.2 s
    found = Conditioner(params)
    assert len(found.push(samples).stamps_ns) == 0 and found.rate_hz is None
    b = found.finish()
    a = _condition_in_chunks(Conditioner(params, RATE), samples, [300])
    assert found.rate_hz == RATE and len(b.stamps_ns) == 2001
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert len(Conditioner(params).finish().stamps_ns) == 0
    empty = Conditioner(params)
    assert len(empty.push(ImuSamples(*(a[:0] for a in samples))).stamps_ns) == 0
    assert len(empty.finish().stamps_ns) == 0
    lonely = Conditioner(params)
    lonely.push(ImuSamples(*(a[:1] for a in samples)))
    with pytest.raises(DataError, match='cannot tell the sample rate'):
        lonely.finish()
