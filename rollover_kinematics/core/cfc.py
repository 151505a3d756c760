"""SAE J211-1 channel frequency class (CFC) filters (METHOD.md, "SAE J211-1 CFC filters").

The J211-1 Appendix C filter is a 2-pole Butterworth low-pass section

    y[n] = a0 x[n] + a1 x[n-1] + a2 x[n-2] + b1 y[n-1] + b2 y[n-2]

run forward and then backward over the data (phaseless, 4-pole magnitude). The recursion
is solved as a banded lower-triangular system with LAPACK ``dtbtrs`` (the same forward
substitution as ``scipy.signal.lfilter``, tested against it), which avoids importing
``scipy.signal`` (over a second on this machine) in the batch command.

End handling (default, ISO 6487 Annex A): each end is padded with max(0.01 s / T, 100)
samples of point-symmetric mirror (pre[i] = 2 x[0] - x[i+1], likewise at the end); each pass
starts in the steady state of the mean of its first 10 input samples (x[-1] = x[-2] =
y[-1] = y[-2] = that mean); the padding is cropped after the backward pass.

Streaming: `CausalCfcFilter` runs the forward section only (for live use; it lags the
signal by the section's group delay, about 1/(2.4 CFC) s at low frequency);
`ZeroPhaseCfcStream` runs the forward pass causally and the backward pass over a sliding
look-ahead, and finishes the end of the stream with the same Annex A rule as the offline
filter.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dtbtrs

from rollover_kinematics.errors import CfcError

SAE_DESIGN_FACTOR = 2.0775       # J211-1: -3 dB of the phaseless pair at FN = 5/3 CFC
ISO_DESIGN_FACTOR = 25.0 / 12.0  # ISO 6487 variant (an option, not the default)
MIN_RATE_PER_CFC = 10.0          # sample rate must be >= 10 x CFC (CFC 1000 needs 10 kHz)
START_MEAN_SAMPLES = 10          # Annex A: initial state from the mean of 10 samples
FILTER_BLOCK = 1 << 16           # samples per block of `cfc_filter`'s passes


class Biquad(NamedTuple):
    """One 2-pole section in scipy's convention: b = numerator, a = [1, a1, a2]."""

    b: np.ndarray
    a: np.ndarray


def cfc_coefficients(cfc: float, sample_rate_hz: float,
                     design_factor: float = SAE_DESIGN_FACTOR) -> Biquad:
    """Coefficients of the J211-1 Appendix C section for class `cfc` at `sample_rate_hz`.

    wd = 2 pi CFC 2.0775, wa = tan(wd T / 2), D = 1 + sqrt(2) wa + wa^2,
    a0 = wa^2 / D, a1 = 2 a0, a2 = a0, b1 = -2 (wa^2 - 1) / D, b2 = (-1 + sqrt(2) wa - wa^2) / D.
    Returned as scipy-style (b, a) with b = [a0, a1, a2], a = [1, -b1, -b2].
    """
    check_cfc_rate(cfc, sample_rate_hz)
    period_s = 1.0 / sample_rate_hz
    wd = 2.0 * math.pi * cfc * design_factor
    wa = math.tan(wd * period_s / 2.0)
    denom = 1.0 + math.sqrt(2.0) * wa + wa * wa
    a0 = wa * wa / denom
    b1 = -2.0 * (wa * wa - 1.0) / denom
    b2 = (-1.0 + math.sqrt(2.0) * wa - wa * wa) / denom
    return Biquad(b=np.array([a0, 2.0 * a0, a0]), a=np.array([1.0, -b1, -b2]))


def check_cfc_rate(cfc: float, sample_rate_hz: float) -> None:
    """Raise CfcError unless `sample_rate_hz` >= MIN_RATE_PER_CFC x `cfc` (both > 0)."""
    if not (cfc > 0 and math.isfinite(cfc)):
        raise CfcError(f'CFC must be a positive number, got {cfc!r}')
    if not (sample_rate_hz > 0 and math.isfinite(sample_rate_hz)):
        raise CfcError(f'sample rate must be a positive number, got {sample_rate_hz!r}')
    if sample_rate_hz < MIN_RATE_PER_CFC * cfc:
        raise CfcError(
            f'CFC {cfc:g} needs a sample rate of at least {MIN_RATE_PER_CFC * cfc:g} Hz '
            f'({MIN_RATE_PER_CFC:g} x CFC); the data are sampled at {sample_rate_hz:g} Hz: '
            f'choose a lower class')


def check_cfc_length(samples: int, sample_rate_hz: float) -> None:
    """Raise CfcError if a record of `samples` is too short for the end padding."""
    n_pad = pad_length(sample_rate_hz)
    if samples < n_pad + 2:
        raise CfcError(f'{samples} samples are too few for the CFC filter end '
                       f'padding ({n_pad} samples at each end, ISO 6487 Annex A)')


def pad_length(sample_rate_hz: float) -> int:
    """ISO 6487 Annex A padding: max(0.01 s / T, 100) samples at each end."""
    return max(int(round(0.01 * sample_rate_hz)), 100)


def biquad_run(section: Biquad, x: np.ndarray, x_hist: np.ndarray,
               y_hist: np.ndarray) -> np.ndarray:
    """Run one section forward over `x` (n, k) given the two previous inputs and outputs.

    `x_hist`, `y_hist`: (2, k) as [value at n-2, value at n-1]. Returns y (n, k).
    """
    b, a = section
    n = x.shape[0]
    x = np.asfortranarray(x)      # column-major: LAPACK then solves in place (2x faster)
    u = b[0] * x
    if n == 0:
        return u
    u[1:] += b[1] * x[:-1]
    u[0] += b[1] * x_hist[1]
    if n > 1:
        u[2:] += b[2] * x[:-2]
        u[1] += b[2] * x_hist[1]
    u[0] += b[2] * x_hist[0]
    u[0] -= a[1] * y_hist[1] + a[2] * y_hist[0]
    if n > 1:
        u[1] -= a[2] * y_hist[1]
    banded = np.empty((3, n), order='F')
    banded[0] = 1.0
    banded[1] = a[1]
    banded[2] = a[2]
    y, info = dtbtrs(banded, u, uplo='L', overwrite_b=1)
    if info != 0:  # pragma: no cover - unit diagonal, cannot be singular
        raise CfcError(f'LAPACK dtbtrs failed with info={info}')
    return y


def _steady(value: np.ndarray) -> np.ndarray:
    """Two-sample history equal to `value` (k,): the section's steady state."""
    return np.stack([value, value])


def _mirror_start(x: np.ndarray, n_pad: int) -> np.ndarray:
    """Point-symmetric mirror before x[0]: [2x0 - x[n_pad], ..., 2x0 - x[1]]."""
    return 2.0 * x[0] - x[n_pad:0:-1]


def _mirror_end(x: np.ndarray, n_pad: int) -> np.ndarray:
    """Point-symmetric mirror after x[-1]: [2x[-1] - x[-2], ..., 2x[-1] - x[-1-n_pad]]."""
    return 2.0 * x[-1] - x[-2:-n_pad - 2:-1]


def _start_mean(x: np.ndarray) -> np.ndarray:
    """Mean of the first 10 samples of each column (k,), summed column by column, so that
    a column filtered alone gives the same result as beside others, bit for bit."""
    return np.ascontiguousarray(x[:START_MEAN_SAMPLES].T).mean(axis=1)


def _pass_with_start_mean(section: Biquad, x: np.ndarray) -> np.ndarray:
    """One pass started in the steady state of the mean of the first 10 samples."""
    start = _steady(_start_mean(x))
    return biquad_run(section, x, start, start)


def cfc_filter(x: np.ndarray, cfc: float, sample_rate_hz: float,
               design_factor: float = SAE_DESIGN_FACTOR,
               block: int = FILTER_BLOCK) -> np.ndarray:
    """Phaseless J211-1 CFC filter of `x` (n,) or (n, k) along axis 0, ISO 6487 Annex A ends.

    Units are those of `x`. Both passes run `block` samples at a time with the section's
    state carried (the same recurrence as one run over the padded record, rounding aside):
    the working memory is the result (n, k) and a few blocks, whatever n. Raises CfcError
    if the rate is too low for the class or the record is shorter than the end padding
    needs.
    """
    section = cfc_coefficients(cfc, sample_rate_hz, design_factor)
    data = np.asarray(x, dtype=float)
    squeeze = data.ndim == 1
    if squeeze:
        data = data[:, None]
    n_pad, n = pad_length(sample_rate_hz), data.shape[0]
    check_cfc_length(n, sample_rate_hz)
    out = np.empty(data.shape)
    # forward over [start mirror, data, end mirror]; the start mirror's output is not needed
    forward = _Pass(section, _mirror_start(data, n_pad))
    for start in range(0, n, block):
        out[start:start + block] = forward.run(data[start:start + block])
    forward_end = forward.run(_mirror_end(data, n_pad))
    # backward from the end mirror's last sample to the first data sample, in place
    backward = _Pass(section, forward_end[::-1])
    for stop in range(n, 0, -block):
        start = max(stop - block, 0)
        out[start:stop] = backward.run(out[start:stop][::-1])[::-1]
    return out[:, 0] if squeeze else out


class _Pass:
    """One pass of the section over consecutive blocks, started as `_pass_with_start_mean`
    (the steady state of the mean of the first 10 samples of `first`, which it runs)."""

    def __init__(self, section: Biquad, first: np.ndarray) -> None:
        self.section = section
        self.x_hist = self.y_hist = _steady(_start_mean(first))
        self.run(first)

    def run(self, x: np.ndarray) -> np.ndarray:
        y = biquad_run(self.section, x, self.x_hist, self.y_hist)
        self.x_hist, self.y_hist = _history(self.x_hist, x), _history(self.y_hist, y)
        return y


def pole_radius(section: Biquad) -> float:
    """Largest pole magnitude of the section (< 1: stable)."""
    return float(np.max(np.abs(np.roots(section.a))))


def settling_samples(section: Biquad, tolerance: float = 1e-9) -> int:
    """Samples after which a unit error of the section's state has decayed below `tolerance`.

    Measured on the section itself: the zero-input response from the worst of the unit
    initial states, plus a margin for its oscillation.
    """
    horizon = 100_000
    worst = np.zeros(horizon)
    for y_hist in ([1.0, 1.0], [1.0, -1.0], [0.0, 1.0], [1.0, 0.0]):
        response = biquad_run(section, np.zeros((horizon, 1)), np.zeros((2, 1)),
                              np.array(y_hist)[:, None])[:, 0]
        worst = np.maximum(worst, np.abs(response))
    above = np.nonzero(worst > tolerance)[0]
    return int(above[-1] + 1) if above.size else 0


class CausalCfcFilter:
    """Forward-only J211 section with carried state, for live streams (not phaseless).

    Starts in the steady state of its first input sample. Units are those of the input.
    """

    def __init__(self, cfc: float, sample_rate_hz: float, channels: int,
                 design_factor: float = SAE_DESIGN_FACTOR) -> None:
        self.section = cfc_coefficients(cfc, sample_rate_hz, design_factor)
        self.channels = channels
        self._x_hist: np.ndarray | None = None
        self._y_hist: np.ndarray | None = None

    def push(self, x: np.ndarray) -> np.ndarray:
        """Filter the next chunk (n, channels); returns (n, channels)."""
        data = np.asarray(x, dtype=float).reshape(-1, self.channels)
        if data.shape[0] == 0:
            return data.copy()
        if self._x_hist is None:
            self._x_hist = _steady(data[0])
            self._y_hist = _steady(data[0])
        assert self._y_hist is not None   # set with _x_hist
        y = biquad_run(self.section, data, self._x_hist, self._y_hist)
        self._x_hist = _history(self._x_hist, data)
        self._y_hist = _history(self._y_hist, y)
        return y


def _history(previous: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Last two samples of `previous` followed by `values`."""
    return np.concatenate([previous, values])[-2:]


class ZeroPhaseCfcStream:
    """Phaseless J211 filter of a stream, equal to `cfc_filter` of the whole record.

    The forward pass runs causally (started like the offline filter once the first
    pad_length + 1 samples are known); the backward pass of each chunk starts `lag_samples`
    ahead of the newest sample in the steady state of that sample, so its output is
    emitted `lag_samples` late and differs from the offline filter by less than
    `tolerance` x (the signal's range). `finish()` pads the end as the offline filter does
    and returns the rest exactly.
    """

    def __init__(self, cfc: float, sample_rate_hz: float, channels: int,
                 lag_samples: int | None = None, tolerance: float = 1e-9,
                 design_factor: float = SAE_DESIGN_FACTOR) -> None:
        self.section = cfc_coefficients(cfc, sample_rate_hz, design_factor)
        self.channels = channels
        self.n_pad = pad_length(sample_rate_hz)
        self.lag_samples = (settling_samples(self.section, tolerance)
                            if lag_samples is None else int(lag_samples))
        self._raw_head: list[np.ndarray] = []   # raw samples before the forward pass starts
        self._raw_tail = np.empty((0, channels))  # last n_pad + 1 raw samples (end padding)
        self._forward = np.empty((0, channels))   # forward output not yet emitted
        self._x_hist: np.ndarray | None = None
        self._y_hist: np.ndarray | None = None
        self.samples_in = 0
        self.samples_out = 0

    def push(self, x: np.ndarray) -> np.ndarray:
        """Feed the next chunk (n, channels); returns the samples now final (m, channels)."""
        data = np.asarray(x, dtype=float).reshape(-1, self.channels)
        self.samples_in += data.shape[0]
        self._raw_tail = np.concatenate([self._raw_tail, data])[-(self.n_pad + 1):]
        if self._x_hist is None:
            self._raw_head.append(data)
            head = np.concatenate(self._raw_head)
            if head.shape[0] < self.n_pad + 1:
                return np.empty((0, self.channels))
            self._raw_head = []
            self._start_forward(head)
        else:
            self._forward_run(data)
        ready = self._forward.shape[0] - self.lag_samples
        if ready <= 0:
            return np.empty((0, self.channels))
        newest = self._forward[-1]
        backward = biquad_run(self.section, self._forward[::-1].copy(),
                              _steady(newest), _steady(newest))[::-1]
        out = backward[:ready]
        self._forward = self._forward[ready:]
        self.samples_out += ready
        return out

    def finish(self) -> np.ndarray:
        """End of stream: pad the end (Annex A) and return every remaining sample."""
        if self._x_hist is None:
            head = (np.concatenate(self._raw_head) if self._raw_head
                    else np.empty((0, self.channels)))
            if head.shape[0] == 0:
                return head
            raise CfcError(f'{head.shape[0]} samples are too few for the CFC filter end '
                           f'padding ({self.n_pad} samples at each end, ISO 6487 Annex A)')
        assert self._y_hist is not None   # set with _x_hist
        tail = _mirror_end(self._raw_tail, self.n_pad)
        forward_tail = biquad_run(self.section, tail, self._x_hist, self._y_hist)
        forward = np.concatenate([self._forward, forward_tail])
        backward = _pass_with_start_mean(self.section, forward[::-1])[::-1]
        out = backward[:self._forward.shape[0]]
        self._forward = np.empty((0, self.channels))
        self.samples_out += out.shape[0]
        return out

    def _start_forward(self, head: np.ndarray) -> None:
        pre = _mirror_start(head, self.n_pad)
        start = _steady(_start_mean(pre))
        self._x_hist, self._y_hist = start, start
        self._forward_run(pre)
        self._forward = np.empty((0, self.channels))  # the padding itself is never emitted
        self._forward_run(head)

    def _forward_run(self, data: np.ndarray) -> None:
        assert self._x_hist is not None and self._y_hist is not None   # _start_forward set them
        y = biquad_run(self.section, data, self._x_hist, self._y_hist)
        self._x_hist = _history(self._x_hist, data)
        self._y_hist = _history(self._y_hist, y)
        self._forward = np.concatenate([self._forward, y])
