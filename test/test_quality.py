"""Data-quality rules: each bad input is a clear error or a documented, reported repair."""
import numpy as np
import pytest

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.offsets import OffsetError
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.core.quality import QualityError, inspect_and_repair
from rollover_kinematics.sim import simulate_dolly

STEP = 100_000  # ns, 10 kHz


def ramp(n=2000):
    stamps = 10**12 + np.arange(n, dtype=np.int64) * STEP
    values = np.stack([np.arange(n) * 0.5 + k for k in range(6)], axis=1).astype(float)
    return stamps, values


def test_clean_data_pass_unchanged():
    stamps, values = ramp()
    repaired = inspect_and_repair(stamps, values)
    np.testing.assert_array_equal(repaired.stamps_ns, stamps)
    np.testing.assert_array_equal(repaired.values, values)
    assert repaired.is_input.all() and repaired.report.lines() == []


def test_gap_is_bridged_linearly_and_reported():
    stamps, values = ramp()
    keep = np.ones(len(stamps), bool)
    keep[500:670] = False                                  # 17 ms missing
    repaired = inspect_and_repair(stamps[keep], values[keep])
    np.testing.assert_array_equal(repaired.stamps_ns, stamps)
    np.testing.assert_allclose(repaired.values, values, atol=1e-9)   # linear data: exact
    assert repaired.is_input.sum() == keep.sum()
    (gap,) = repaired.report.gaps
    assert gap.bridged_samples == 170
    assert gap.start_s == pytest.approx(499 * 1e-4) and gap.length_s == pytest.approx(171e-4)
    assert 'gap at 0.049900 s of 17.100 ms: bridged 170 samples' in repaired.report.lines()[0]


def test_gap_longer_than_limit_is_an_error():
    stamps, values = ramp()
    keep = np.r_[0:500, 1100:2000]
    with pytest.raises(QualityError, match=r'bag x: gap of 60.100 ms at 0.049900 s is longer '
                                           r'than max_gap_s = 50 ms'):
        inspect_and_repair(stamps[keep], values[keep], source='bag x')
    assert inspect_and_repair(stamps[keep], values[keep], max_gap_s=0.1).report.gaps


@pytest.mark.parametrize('kind', ['duplicate', 'out-of-order'])
def test_duplicate_and_out_of_order_stamps_are_errors(kind):
    stamps, values = ramp()
    stamps = stamps.copy()
    stamps[700] = stamps[699] if kind == 'duplicate' else stamps[699] - 1
    with pytest.raises(QualityError, match=f'{kind} stamp at sample 700'):
        inspect_and_repair(stamps, values)


def test_isolated_nan_is_interpolated_and_reported():
    stamps, values = ramp()
    broken = values.copy()
    broken[800:803, 4] = np.nan
    broken[900, 0] = np.inf
    repaired = inspect_and_repair(stamps, broken)
    np.testing.assert_allclose(repaired.values, values, atol=1e-9)
    assert repaired.is_input.all()
    assert [(n.channel, n.count) for n in repaired.report.non_finite] == [('gyro_x', 1),
                                                                         ('accel_y', 3)]


def test_nan_at_the_end_or_too_long_is_an_error():
    stamps, values = ramp()
    broken = values.copy()
    broken[-3:, 2] = np.nan
    with pytest.raises(QualityError, match='3 non-finite values in gyro_z'):
        inspect_and_repair(stamps, broken)
    broken = values.copy()
    broken[100:700, 1] = np.nan
    with pytest.raises(QualityError, match='600 non-finite values in gyro_y'):
        inspect_and_repair(stamps, broken)


def test_non_uniform_rate_is_an_error_small_jitter_is_not():
    stamps, values = ramp()
    jittered = stamps + np.random.default_rng(0).integers(-3000, 3000, len(stamps))
    assert inspect_and_repair(jittered, values).report.max_jitter < 0.07
    uneven = stamps.copy()
    uneven[1000:] += 40_000                                # one step 40 % long
    with pytest.raises(QualityError, match=r'non-uniform sample rate: step of 140\.000 us'):
        inspect_and_repair(uneven, values)


def test_saturated_channel_is_flagged_with_its_span():
    stamps, values = ramp()
    values = values.copy()
    values[1200:1260, 3] = values[:, 3].max() + 10.0       # flat at full scale
    report = inspect_and_repair(stamps, values).report
    (flag,) = report.saturation
    assert flag.channel == 'accel_x'
    assert (flag.start_s, flag.end_s) == pytest.approx((0.12, 0.1259))


def dolly_samples():
    sim = simulate_dolly()
    stamps = 10**18 + np.round(sim.t * 1e9).astype(np.int64)
    return sim, ImuSamples(stamps, sim.gyro_body, sim.accel_body)


DOLLY = ReconstructionParams(initial_orientation_rpy_deg=(23.0, 0.0, 0.0),
                             initial_velocity_world=(0.0, -13.408, 0.0), bias_window_s=(0.0, 0.3))


def test_reconstruction_across_a_dropped_stretch_stays_accurate():
    """10 ms dropped during the rolls: bridged, reported, outputs keep the input stamps."""
    sim, samples = dolly_samples()
    keep = np.ones(len(samples.stamps_ns), bool)
    keep[12_000:12_100] = False
    dropped = ImuSamples(*(a[keep] for a in samples))
    result = reconstruct(dropped, DOLLY)
    np.testing.assert_array_equal(result.kinematics.stamps_ns, dropped.stamps_ns)
    (gap,) = result.quality.gaps
    assert gap.bridged_samples == 100
    error = np.degrees(quat.angle_between(result.kinematics.q_world_base,
                                          sim.q_world_base[keep]))
    assert error[sim.t[keep] <= 3.0].max() < 0.05      # the bridge costs accuracy, boundedly
    position_error = np.linalg.norm(result.kinematics.position_world - sim.position_world[keep],
                                    axis=1)
    assert position_error[sim.t[keep] <= 3.0].max() < 0.06


def test_bias_window_with_motion_is_an_error():
    _, samples = dolly_samples()
    params = ReconstructionParams(initial_orientation_rpy_deg=(23.0, 0.0, 0.0),
                                  bias_window_s=(0.4, 0.8))     # the release is at 0.5 s
    with pytest.raises(OffsetError, match=r'bias_window_s \[0.4, 0.8\] contains motion'):
        reconstruct(samples, params)


def test_a_constant_start_is_not_saturation():
    """The quiet dolly ride of noise-free data is constant at the channel's maximum."""
    stamps, values = ramp()
    values = values.copy()
    values[:, 5] = 9.0
    values[1000:, 5] = np.linspace(8.9, 0.0, 1000)
    assert inspect_and_repair(stamps, values).report.saturation == ()


def stream_through(repair, stamps, values, sizes):
    pieces, i, k = [], 0, 0
    while i < len(stamps):
        size = sizes[k % len(sizes)]
        k += 1
        pieces.append(repair.push(stamps[i:i + size], values[i:i + size]))
        i += size
    repair.finish()
    return (np.concatenate([p.stamps_ns for p in pieces]),
            np.concatenate([p.values for p in pieces]),
            np.concatenate([p.is_input for p in pieces]))


@pytest.mark.parametrize('sizes', [[1], [3, 50], [400]])
def test_stream_repair_equals_offline_rules(sizes):
    from rollover_kinematics.core.quality import StreamRepair
    stamps, values = ramp()
    values = np.sin(values / 50.0)
    keep = np.ones(len(stamps), bool)
    keep[500:670] = False                    # a 17 ms gap
    keep[1500:1530] = False                  # a 3 ms gap
    stamps, values = stamps[keep], values[keep].copy()
    values[900:903, 2] = np.nan              # a short non-finite run
    values[1100, 5] = np.inf
    offline = inspect_and_repair(stamps, values)
    repair = StreamRepair()
    out_stamps, out_values, out_input = stream_through(repair, stamps, values, sizes)
    np.testing.assert_array_equal(out_stamps, offline.stamps_ns)
    np.testing.assert_allclose(out_values, offline.values, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out_input, offline.is_input)
    report = repair.report()
    assert ([g.bridged_samples for g in report.gaps]
            == [g.bridged_samples for g in offline.report.gaps])
    np.testing.assert_allclose([g.start_s for g in report.gaps],
                               [g.start_s for g in offline.report.gaps])
    assert sorted((n.channel, n.count) for n in report.non_finite) == \
        sorted((n.channel, n.count) for n in offline.report.non_finite)
    assert repair.problems == []


def test_stream_repair_reports_what_offline_rejects():
    from rollover_kinematics.core.quality import StreamRepair
    stamps, values = ramp()
    stamps = stamps.copy()
    stamps[700] = stamps[699]                              # duplicate: dropped
    keep = np.r_[0:1000, 1700:2000]                        # 70 ms gap: not bridged
    repair = StreamRepair()
    out_stamps, _, out_input = stream_through(repair, stamps[keep], values[keep], [256])
    assert out_input.sum() == len(keep) - 1          # the duplicate dropped ...
    assert (~out_input).sum() == 1                   # ... and the missing sample 700 bridged
    assert any('dropped 1 duplicate' in p for p in repair.problems)
    assert any('gap of 70.100 ms' in p and 'not bridged' in p for p in repair.problems)
    values = values.copy()
    values[-4:, 0] = np.nan
    repair = StreamRepair()
    out_stamps, _, _ = stream_through(repair, stamps[:699], values[-699:], [100])
    assert len(out_stamps) == 695
    assert any('non-finite values at the end of the stream: dropped' in p for p in repair.problems)


@pytest.mark.parametrize('sizes', [[1], [64], [2000]])
def test_stream_saturation_equals_offline(sizes):
    from rollover_kinematics.core.quality import StreamRepair
    stamps, values = ramp()
    values = np.sin(values / 40.0)
    values[:, 5] = 9.0                                   # constant start: not a clipped peak
    values[300:, 5] = np.linspace(8.9, -3.0, 1700)
    values[1200:1260, 3] = values[:, 3].max() + 10.0     # clipped at full scale
    values[1500:1503, 3] = values[:, 3].max()            # too short to count
    values[1800:1810, 1] = values[:, 1].min() - 1.0      # clipped at the negative end
    offline = inspect_and_repair(stamps, values).report.saturation
    repair = StreamRepair()
    stream_through(repair, stamps, values, sizes)
    assert sorted(repair.report().saturation) == sorted(offline)
    assert {s.channel for s in offline} == {'accel_x', 'gyro_y'}


def test_stream_repair_survives_a_chunk_that_is_all_out_of_order():
    """A chunk dropped whole (every stamp before the last one passed on): was an
    IndexError in the next push (issue 9: the conditioner crashed on such a stream)."""
    from rollover_kinematics.core.quality import StreamRepair
    repair = StreamRepair()
    stamps = 1_000_000_000 + np.arange(20, dtype=np.int64) * 100_000
    repair.push(stamps, np.ones((20, 6)))
    out = repair.push(stamps[:5], np.ones((5, 6)))      # all out of order: dropped
    assert out.stamps_ns.size == 0
    out = repair.push(stamps[-1] + 100_000 * np.arange(1, 4), np.ones((3, 6)))
    assert out.stamps_ns[-1] == stamps[-1] + 300_000
    assert any('out-of-order' in p for p in repair.problems)
