"""SAE J211-1 CFC filter: coefficients, an independent implementation, corridor, streaming."""
import math

import numpy as np
import pytest
import scipy.signal
from pyavia.data import J211_4pole

from rollover_kinematics.core import cfc


def test_coefficients_match_method_example_and_scipy_butter():
    section = cfc.cfc_coefficients(60, 10_000)
    # METHOD.md: CFC 60 at 10 kHz
    assert section.b[0] == pytest.approx(1.4523674736e-3, abs=1e-13)
    assert -section.a[1] == pytest.approx(1.8893432242, abs=1e-10)
    assert -section.a[2] == pytest.approx(-0.8951526941, abs=1e-10)
    for cls in (60, 180, 600, 1000):
        for rate in (10_000, 20_000):
            b, a = scipy.signal.butter(2, 2.0775 * cls, fs=rate)
            ours = cfc.cfc_coefficients(cls, rate)
            np.testing.assert_allclose(ours.b, b, rtol=1e-12)
            np.testing.assert_allclose(ours.a, a, rtol=1e-12, atol=1e-15)


def test_rate_too_low_for_class_is_an_error():
    with pytest.raises(cfc.CfcError, match='CFC 1000 needs a sample rate of at least 10000 Hz'):
        cfc.cfc_coefficients(1000, 8_000)
    with pytest.raises(cfc.CfcError, match='positive'):
        cfc.cfc_coefficients(-60, 10_000)


def test_biquad_run_equals_scipy_lfilter_with_state():
    rng = np.random.default_rng(1)
    section = cfc.cfc_coefficients(180, 10_000)
    x = rng.normal(size=(5000, 3))
    x_hist, y_hist = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
    # lfilter's zi for direct form II transposed from past inputs and outputs
    zi = np.stack([scipy.signal.lfiltic(section.b, section.a, y_hist[::-1, c], x_hist[::-1, c])
                   for c in range(3)], axis=1)
    expected, _ = scipy.signal.lfilter(section.b, section.a, x, axis=0, zi=zi)
    np.testing.assert_allclose(cfc.biquad_run(section, x, x_hist, y_hist), expected,
                               rtol=0, atol=1e-12)


def reference_iso6487(x, cls, rate):
    """ISO 6487 Annex A with scipy.signal.lfilter (independent of our recursion)."""
    b, a = scipy.signal.butter(2, 2.0775 * cls, fs=rate)
    n_pad = max(round(0.01 * rate), 100)
    padded = np.concatenate([2 * x[0] - x[n_pad:0:-1], x, 2 * x[-1] - x[-2:-n_pad - 2:-1]])
    zi = scipy.signal.lfilter_zi(b, a)
    forward = scipy.signal.lfilter(b, a, padded, zi=zi * padded[:10].mean())[0]
    reverse = forward[::-1]
    backward = scipy.signal.lfilter(b, a, reverse, zi=zi * reverse[:10].mean())[0][::-1]
    return backward[n_pad:-n_pad]


@pytest.mark.parametrize('cls,rate', [(60, 10_000), (1000, 10_000), (180, 20_000), (600, 20_000)])
def test_filter_equals_lfilter_reference_everywhere(cls, rate):
    rng = np.random.default_rng(cls)
    x = np.cumsum(rng.normal(size=8000))
    np.testing.assert_allclose(cfc.cfc_filter(x, cls, rate), reference_iso6487(x, cls, rate),
                               rtol=0, atol=1e-11 * np.ptp(x))


@pytest.mark.parametrize('block', [1, 7, 150, 4096, 1 << 20])
def test_filter_in_blocks_equals_the_reference_whatever_the_block(block):
    """Both passes run block by block with the state carried (memory: the result and a
    block): the same recurrence as one run, so equal to scipy's lfilter over the whole
    padded record to rounding, per column, for blocks shorter than the end padding too."""
    rng = np.random.default_rng(block)
    x = np.cumsum(rng.normal(size=(3001, 3)), axis=0) + [0.0, 50.0, -9.81]
    ours = cfc.cfc_filter(x, 60, 10_000, block=block)
    for j in range(3):
        np.testing.assert_allclose(ours[:, j], reference_iso6487(x[:, j], 60, 10_000),
                                   rtol=0, atol=1e-11 * np.ptp(x[:, j]))
    np.testing.assert_allclose(ours, cfc.cfc_filter(x, 60, 10_000), rtol=0,
                               atol=1e-12 * np.ptp(x))
    for j in range(3):      # a channel filtered alone (the batch command's way): bit for bit
        np.testing.assert_array_equal(cfc.cfc_filter(x[:, j], 60, 10_000, block=block),
                                      ours[:, j])


@pytest.mark.parametrize('cls', [60, 180, 600, 1000])
def test_interior_matches_pyavia_j211_4pole(cls):
    """pyavia starts each pass by copying two samples; away from the ends we agree to 1e-9."""
    rate = 10_000
    rng = np.random.default_rng(7)
    t = np.arange(30_000) / rate
    x = 50 * np.sin(2 * np.pi * 3 * t) + np.cumsum(rng.normal(size=t.size))
    full_scale = np.max(np.abs(x))
    ours = cfc.cfc_filter(x, cls, rate)
    theirs = J211_4pole(x, 1 / rate, cls)
    margin = cfc.settling_samples(cfc.cfc_coefficients(cls, rate), 1e-12)
    interior = slice(margin, -margin)
    assert np.max(np.abs(ours[interior] - theirs[interior])) <= 1e-9 * full_scale
    # At the ends the start-up rules differ (Annex A padding vs copying two samples).
    end_difference = np.max(np.abs(ours[:margin] - theirs[:margin])) / full_scale
    assert end_difference > 1e-9


def test_ends_keep_a_constant_exactly_and_a_ramp_closely():
    """Annex A: mirror padding plus a steady start keep a constant exact at both ends; a ramp
    is kept to a small start-up error (the 10-sample mean lags the ramp by 4.5 samples)."""
    np.testing.assert_allclose(cfc.cfc_filter(np.full(3000, 7.5), 60, 10_000), 7.5,
                               rtol=0, atol=1e-12)
    t = np.arange(3000) / 10_000
    line = 3.0 + 40.0 * t
    error = np.abs(cfc.cfc_filter(line, 60, 10_000) - line)
    assert error.max() < 3e-4          # 40 units/s: under 1e-5 of the record's range of 12
    assert error[300:-300].max() < 1e-9


def corridor_db(freq, cls):
    """SAE J211-1 corridor (lower, upper) in dB at `freq` (METHOD.md)."""
    fh, fn = cls, 5.0 * cls / 3.0
    floor = -30.0 if cls <= 180 else -40.0
    lower = np.where(freq <= fh, -0.5, np.nan)
    upper = np.full_like(freq, 0.5)
    between = (freq > fh) & (freq <= fn)
    frac = np.log2(freq[between] / fh) / np.log2(fn / fh)
    lower[between] = -1.0 + frac * (-4.0 + 1.0)
    lower[np.isclose(freq, fh)] = -1.0
    above = freq > fn
    octaves = np.log2(freq[above] / fn)
    lower[above] = -4.0 - 24.0 * octaves
    upper[above] = np.maximum(0.5 - 9.0 * octaves, floor)
    lower[lower < floor] = -np.inf   # below the floor the corridor sets no lower limit
    return lower, upper


def measured_response_db(cls, rate):
    """Gain in dB of the implementation, from an impulse through cfc_filter."""
    n = 2 ** 16
    impulse = np.zeros(n)
    impulse[n // 2] = 1.0
    spectrum = np.abs(np.fft.rfft(cfc.cfc_filter(impulse, cls, rate)))
    freq = np.fft.rfftfreq(n, 1 / rate)
    keep = freq >= 0.1
    return freq[keep], 20 * np.log10(np.maximum(spectrum[keep], 1e-300))


@pytest.mark.parametrize('cls', [60, 180, 600, 1000])
@pytest.mark.parametrize('rate', [10_000, 20_000])
def test_frequency_response_within_j211_corridor(cls, rate):
    freq, gain_db = measured_response_db(cls, rate)
    lower, upper = corridor_db(freq, cls)
    assert np.all(gain_db <= upper + 1e-9)
    if (cls, rate) == (1000, 10_000):
        # Known limit: at 10 kHz the bilinear warping makes CFC 1000 fall faster than the
        # corridor's -24 dB/octave lower limit between about 3.28 and 4.7 kHz (above FN,
        # gain under -27 dB). Everywhere else it is inside; 20 kHz is fully inside.
        outside = freq[gain_db < lower - 1e-9]
        assert outside.min() > 3250 and outside.max() < 4750
        assert np.all(gain_db[freq < 3250] >= lower[freq < 3250] - 1e-9)
    else:
        assert np.all(gain_db >= lower - 1e-9)
    at = lambda f: np.interp(f, freq, gain_db)
    if (cls, rate) == (60, 10_000):  # METHOD.md: -0.45 dB at FH, -3.0 dB at FN
        assert at(60) == pytest.approx(-0.45, abs=0.02)
        assert at(100) == pytest.approx(-3.0, abs=0.05)


def test_too_short_record_is_an_error():
    with pytest.raises(cfc.CfcError, match='too few'):
        cfc.cfc_filter(np.zeros(50), 60, 10_000)


@pytest.mark.parametrize('cls', [60, 1000])
def test_zero_phase_stream_equals_offline_filter(cls):
    rate = 10_000
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=(12_000, 3)), axis=0) + 5 * rng.normal(size=(12_000, 3))
    offline = cfc.cfc_filter(x, cls, rate)
    stream = cfc.ZeroPhaseCfcStream(cls, rate, 3)
    pieces, i = [], 0
    while i < len(x):
        size = int(rng.integers(1, 700))
        pieces.append(stream.push(x[i:i + size]))
        i += size
    pieces.append(stream.finish())
    streamed = np.concatenate(pieces)
    assert streamed.shape == x.shape
    full_scale = np.max(np.abs(x))
    assert np.max(np.abs(streamed - offline)) <= 1e-6 * full_scale
    # the tail after finish() is exact
    tail = pieces[-1].shape[0]
    np.testing.assert_allclose(streamed[-tail:], offline[-tail:], rtol=0, atol=1e-10 * full_scale)


def test_zero_phase_stream_with_too_short_lag_is_worse():
    """The look-ahead is what makes the stream match; a lag of 5 samples does not."""
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.normal(size=(5000, 1)), axis=0)
    offline = cfc.cfc_filter(x, 60, 10_000)
    stream = cfc.ZeroPhaseCfcStream(60, 10_000, 1, lag_samples=5)
    out = np.concatenate([stream.push(x[i:i + 100]) for i in range(0, 5000, 100)]
                         + [stream.finish()])
    assert np.max(np.abs(out - offline)) > 1e-4 * np.max(np.abs(x))


def test_causal_filter_equals_lfilter_and_lags():
    rate = 10_000
    section = cfc.cfc_coefficients(60, rate)
    t = np.arange(4000) / rate
    x = np.sin(2 * np.pi * 10 * t)[:, None]
    causal = cfc.CausalCfcFilter(60, rate, 1)
    out = np.concatenate([causal.push(x[i:i + 333]) for i in range(0, len(x), 333)])
    zi = scipy.signal.lfilter_zi(section.b, section.a) * x[0, 0]
    expected = scipy.signal.lfilter(section.b, section.a, x[:, 0], zi=zi)[0]
    np.testing.assert_allclose(out[:, 0], expected, rtol=0, atol=1e-12)
    # group delay at 10 Hz: the phase of one section, -angle(H)/w, about 1.3 ms for CFC 60
    w = 2 * np.pi * 10 / rate
    _, h = scipy.signal.freqz(section.b, section.a, worN=[w])
    delay_s = -np.angle(h[0]) / (2 * np.pi * 10)
    assert 1.0e-3 < delay_s < 2.0e-3
    lagged = np.interp(t[2000:] - delay_s, t, x[:, 0])
    assert np.max(np.abs(out[2000:, 0] - lagged)) < 2e-3
    assert math.isclose(cfc.pole_radius(section), math.sqrt(0.8951526941), rel_tol=1e-9)
