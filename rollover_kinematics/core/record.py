"""The batch reconstruction's whole-record steps, over a record kept channel by channel.

`prepare_store` runs what must see the whole record (METHOD.md procedure): the data-quality
rules (core/quality.repair_store), the plausibility checks (core/plausibility
.check_channels), the offsets (over the bias window's rows), the at-rest end window (over
the raw rows, a segment at a time) and the phaseless SAE J211 filter (core/cfc.cfc_filter,
block by block), with the record's channels in a core/store.ColumnStore: in memory, or in
files (the `reconstruct` command), so the process holds one channel and its filtered
copy (16 bytes a sample), the stamps and a few per-sample temporaries (about 50 bytes a
sample at the peak in all), never the record (issue 10). The filtered channels replace the
raw ones in the store; `Prepared.sweep` reads them back a chunk of rows at a time for
core/batch.py's passes. `reconstruct` joins those passes into whole arrays (for tests and
small records).

Exactness: every step is the same computation per channel and per sample as over whole
(N, 6) arrays; the filter's blocks and the chunks carry their state, so results differ
from one call over the whole record by rounding only (tests: test_batch.py, test_cfc.py).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import NamedTuple

import numpy as np

from rollover_kinematics.core.batch import (
    SWEEP_SAMPLES,
    EndPlan,
    final_chunks,
    plan_end,
)
from rollover_kinematics.core.causal import DEFAULT_ALIGNMENT
from rollover_kinematics.core.cfc import cfc_filter, check_cfc_length, check_cfc_rate
from rollover_kinematics.core.drift import streaming_end_condition
from rollover_kinematics.core.offsets import Offsets, offsets_from_params
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.pipeline import (
    FILTER_MODES,
    Conditioner,
    ImuSamples,
    Kinematics,
    KinematicsChunk,
    KinematicsStream,
    Reconstruction,
    nominal_rate_hz,
    stamps_to_seconds,
)
from rollover_kinematics.core.plausibility import ALLOW, Finding, check_channels, judge
from rollover_kinematics.core.points import PointKinematics
from rollover_kinematics.core.quality import QualityReport, repair_store
from rollover_kinematics.core.rest import EndWindow, Rows, detect_end_window, given_end_window
from rollover_kinematics.core.store import Channels, ColumnStore, RowSlices
from rollover_kinematics.errors import ParamError

GYRO, ACCEL = (0, 1, 2), (3, 4, 5)     # the store's channels: rates, then specific force
SEGMENT_SAMPLES = 1 << 16             # rows per read of the causal conditioner's input


class StoredSamples(NamedTuple):
    """IMU samples whose channels are in a store: gyro x, y, z (rad/s), specific force
    x, y, z (m/s^2), base_link."""

    stamps_ns: np.ndarray   # int64 (N,), header stamps
    store: ColumnStore      # 6 channels of N samples

    def rows(self, start: int, stop: int | None = None) -> ImuSamples:
        """Samples start..stop in memory."""
        stop = len(self.stamps_ns) if stop is None else min(stop, len(self.stamps_ns))
        values = self.store.rows(start, stop)
        return ImuSamples(self.stamps_ns[start:stop], values[:, :3], values[:, 3:])

    def whole(self) -> ImuSamples:
        """Every sample in memory (small records, tests)."""
        return self.rows(0)


class Prepared(NamedTuple):
    """The batch reconstruction after its whole-record steps (`prepare_store`): what the
    chunked passes of core/batch.py run over."""

    params: ReconstructionParams
    conditioned: StoredSamples        # offset-corrected and filtered, bridged samples included
    keep: np.ndarray | None           # bool (M,): the input samples (None: all are)
    offsets: Offsets
    rate_hz: float
    quality: QualityReport
    findings: tuple[Finding, ...]     # plausibility, then implausible offsets
    window: EndWindow | None          # the at-rest end window (core/rest.py)
    window_accel: np.ndarray | None   # its offset-corrected mean specific force, base_link
    filter_mode: str = 'zero_phase'
    alignment: str = DEFAULT_ALIGNMENT

    def seconds(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """s from the first sample of samples start..stop (bridged ones included)."""
        stamps = self.conditioned.stamps_ns
        return stamps_to_seconds(stamps[start:stop], stamps[0])

    @property
    def output_stamps_ns(self) -> np.ndarray:
        """The stamps of the results: the input's."""
        stamps = self.conditioned.stamps_ns
        return stamps if self.keep is None else stamps[self.keep]

    def sweep(self, samples: int | None = None) -> Iterator[tuple[int, KinematicsChunk]]:
        """One pass of a new KinematicsStream over the conditioned record, `samples`
        (default SWEEP_SAMPLES) at a time: (index of the chunk's first sample, its results
        without body points)."""
        samples = samples or SWEEP_SAMPLES
        params = dataclasses.replace(self.params, point_names=(), point_positions_base=())
        stamps = self.conditioned.stamps_ns
        q0 = self.offsets.q_world_base0
        stream = (KinematicsStream(params, q0, stamps[0]) if self.filter_mode == 'zero_phase'
                  else KinematicsStream(params, q0, stamps[0], 'causal', self.rate_hz,
                                        self.alignment))
        done = 0
        for start in range(0, len(stamps), samples):
            found = stream.push(self.conditioned.rows(start, start + samples))
            if found is not None:
                yield done, found
                done += len(found.kinematics.stamps_ns)
        found = stream.finish()
        if found is not None:
            yield done, found


def prepare_record(stamps_ns: np.ndarray, values: np.ndarray, params: ReconstructionParams,
                   source: str = 'samples', filter_mode: str = 'zero_phase',
                   alignment: str = DEFAULT_ALIGNMENT) -> Prepared:
    """`prepare_store` of samples in memory: `values` (N, 6) rates and specific force."""
    return prepare_store(stamps_ns, ColumnStore.of(values), params, source, filter_mode,
                         alignment)


def prepare_store(stamps_ns: np.ndarray, store: ColumnStore, params: ReconstructionParams,
                  source: str = 'samples', filter_mode: str = 'zero_phase',
                  alignment: str = DEFAULT_ALIGNMENT) -> Prepared:
    """The whole-record steps of the batch reconstruction over the six channels in `store`
    (rates rad/s, specific force m/s^2, base_link): the data-quality rules of
    core/quality.py, the plausibility checks of core/plausibility.py (a stuck channel or a
    sample out of range is a DataError unless `allow_stuck` / `allow_out_of_range`), the
    offsets and the filters, the at-rest end window. The store ends up holding the
    conditioned record (zero_phase) or the repaired input (causal: the conditioned record
    is then in a store of its own beside it).
    """
    if filter_mode not in FILTER_MODES:
        raise ParamError(f"filter_mode must be one of {', '.join(FILTER_MODES)}, "
                         f'got {filter_mode!r}')
    stamps, is_input, report = repair_store(stamps_ns, store, params.max_gap_s, source)
    allowed = [kind for kind, (name, _) in ALLOW.items() if getattr(params, name)]
    keep = None if is_input.all() else is_input
    plausibility = judge(check_channels(stamps if keep is None else stamps[keep],
                                        Channels(store, keep), gravity=params.gravity),
                         source, allowed)
    rate = 1.0 / report.nominal_step_s
    raw = RowSlices(store, GYRO), RowSlices(store, ACCEL)
    if filter_mode == 'zero_phase':
        offsets = _offsets(stamps, raw, params, rate)
        window, window_accel = end_window(stamps, raw, offsets, params)
        conditioned = StoredSamples(stamps, store)
        for j in range(6):
            bias, cfc = ((offsets.gyro_bias[j], params.gyro_cfc) if j < 3 else
                         (offsets.accel_bias[j - 3], params.accel_cfc))
            channel = store.column(j)
            channel -= bias
            store.set_column(j, cfc_filter(channel, cfc, rate))
    else:
        streaming_end_condition(params.end_condition, filter_mode)
        conditioned, offsets = _causal(stamps, store, params, rate)
        window, window_accel = end_window(stamps, raw, offsets, params)
    return Prepared(params, conditioned, keep, offsets, rate, report,
                    (*plausibility, *offsets.findings), window, window_accel, filter_mode,
                    alignment)


def _offsets(stamps_ns: np.ndarray, raw: tuple[Rows, Rows],
             params: ReconstructionParams, rate_hz: float) -> Offsets:
    """The offsets of the rows up to just past the bias window (all `estimate_offsets`
    reads: the window and the samples before it), between the filters' rate checks and
    their length check (the order of the errors of the whole-array filtering before)."""
    check_cfc_rate(params.accel_cfc, rate_hz)
    check_cfc_rate(params.gyro_cfc, rate_hz)
    t_s = stamps_to_seconds(stamps_ns, stamps_ns[0])
    stop = min(int(np.searchsorted(t_s, params.bias_window_s[1] + 1e-12, side='right')) + 1,
               len(t_s))
    offsets = offsets_from_params(t_s[:stop], raw[0][0:stop], raw[1][0:stop], params)
    check_cfc_length(len(stamps_ns), rate_hz)
    return offsets


def _causal(stamps_ns: np.ndarray, store: ColumnStore, params: ReconstructionParams,
            rate_hz: float) -> tuple[StoredSamples, Offsets]:
    """The streaming Conditioner in causal mode over the record, a segment at a time, into
    a store of its own."""
    conditioner = Conditioner(params, rate_hz, 'causal')
    out = ColumnStore(6, store.directory, 'causal')
    stamps = []
    for start in range(0, len(stamps_ns), SEGMENT_SAMPLES):
        values = store.rows(start, start + SEGMENT_SAMPLES)
        stamps_chunk = stamps_ns[start:start + SEGMENT_SAMPLES]
        ready = conditioner.push(ImuSamples(stamps_chunk, values[:, :3], values[:, 3:]))
        stamps.append(ready.stamps_ns)
        out.append(np.hstack([ready.gyro, ready.accel]))
    ready = conditioner.finish()
    stamps.append(ready.stamps_ns)
    out.append(np.hstack([ready.gyro, ready.accel]))
    assert conditioner.offsets is not None
    return StoredSamples(np.concatenate(stamps), out), conditioner.offsets


def end_window(stamps_ns: np.ndarray, raw: tuple[Rows, Rows], offsets: Offsets,
               params: ReconstructionParams) -> tuple[EndWindow | None, np.ndarray | None]:
    """The at-rest end window of the raw samples (rates, specific force: rows read from
    `raw` as needed; `end_window_s`, or detected: required with `end_condition: rest`) and
    its offset-corrected mean specific force (the measured side of rest.end_rest_attitude)."""
    t_s = stamps_to_seconds(stamps_ns, stamps_ns[0])
    gyro, accel = raw
    window: EndWindow | None
    if params.end_window_s:
        window = given_end_window(t_s, gyro, accel, offsets, params.gravity,
                                  params.end_window_s)
    else:
        window = detect_end_window(t_s, gyro, accel, offsets, params.gravity,
                                   params.end_condition == 'rest', params.bias_window_s[1])
    if window is None:
        return None, None
    return window, np.mean(accel[window.start:window.stop], axis=0) - offsets.accel_bias


def condition(samples: ImuSamples, params: ReconstructionParams,
              rate_hz: float | None = None) -> tuple[ImuSamples, Offsets]:
    """Offset correction and phaseless CFC filtering of whole records in memory."""
    rate = nominal_rate_hz(samples.stamps_ns) if rate_hz is None else rate_hz
    offsets = _offsets(samples.stamps_ns, (samples.gyro, samples.accel), params, rate)
    gyro = cfc_filter(samples.gyro - offsets.gyro_bias, params.gyro_cfc, rate)
    accel = cfc_filter(samples.accel - offsets.accel_bias, params.accel_cfc, rate)
    return ImuSamples(samples.stamps_ns, gyro, accel), offsets


def reconstruct(samples: ImuSamples, params: ReconstructionParams, source: str = 'samples',
                filter_mode: str = 'zero_phase', alignment: str = DEFAULT_ALIGNMENT
                ) -> Reconstruction:
    """The paper's three steps over whole records, after the data-quality rules of
    core/quality.py (bridged samples are used inside but not returned) and the plausibility
    checks of core/plausibility.py (a stuck channel or a sample out of range is a DataError
    unless `allow_stuck` / `allow_out_of_range`; the rest, and the implausible offsets the
    offset step finds, are `findings`): `prepare_record`, then core/batch.py's passes, their
    chunks joined (the `reconstruct` command writes them instead).

    `filter_mode` 'causal' gives the causal graph's results without ROS: the streaming
    `Conditioner` in causal mode and `KinematicsStream` with `alignment` (core/causal.py);
    `end_condition: rest` needs the end of the record and is refused there.
    """
    prepared = prepare_record(samples.stamps_ns, np.hstack([samples.gyro, samples.accel]),
                              params, source, filter_mode, alignment)
    end: EndPlan = plan_end(prepared)
    chunks = list(final_chunks(prepared, end))
    kinematics = Kinematics(*(np.concatenate(f) for f in zip(*(c.kinematics for c in chunks))))
    points = {name: PointKinematics(*(np.concatenate(f) for f in
                                      zip(*(c.points[name] for c in chunks))))
              for name in params.point_names}
    joined = [c.conditioned for c in chunks]
    return Reconstruction(ImuSamples(*(np.concatenate(f) for f in zip(*joined))), kinematics,
                          prepared.offsets, prepared.rate_hz, prepared.quality,
                          np.concatenate([c.alpha_base for c in chunks]), points,
                          end.correction, end.rest_attitude(), prepared.findings)
