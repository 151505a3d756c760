"""Data-quality checks and the documented repairs (before offset correction and filtering).

Rules (each repair is reported, nothing is changed silently):
- stamps must increase: a duplicate or out-of-order stamp is an error naming the sample;
- the nominal step is the median stamp step; a step over 1.5 x nominal is a gap, a step
  differing from nominal by more than 25 % otherwise is a non-uniform rate (an error: the
  CFC filter assumes uniform sampling); smaller jitter is accepted and reported;
- non-finite values (NaN, Inf) are replaced by linear interpolation in time within their
  channel, if the run spans at most `max_gap_s` and does not touch an end of the record;
- gaps (missing samples) up to `max_gap_s` (default 50 ms) are bridged by linear
  interpolation of every channel onto the nominal grid; the bridged samples are used for
  filtering and integration but are not output (outputs keep the input stamps); a longer
  gap is an error naming its start and length;
- saturation: a channel that sits at its extreme value for 5 or more consecutive samples
  inside the record (a clipped peak) is flagged with the channel and the time span (not
  repaired).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core.store import ColumnStore
from rollover_kinematics.errors import QualityError

GAP_FACTOR = 1.5
JITTER_LIMIT = 0.25
SATURATION_RUN = 5
CHANNELS = ('gyro_x', 'gyro_y', 'gyro_z', 'accel_x', 'accel_y', 'accel_z')


class Gap(NamedTuple):
    """A gap in the samples (the one Gap type: the importer reports these too)."""

    start_s: float        # time of the last sample before the gap: s from the first sample
                          # (from the test's time zero T0 in io.importer.ImportResult.gaps)
    length_s: float       # time between the samples on either side
    bridged_samples: int  # samples inserted by interpolation


class Saturation(NamedTuple):
    channel: str
    value: float
    start_s: float
    end_s: float


class NonFinite(NamedTuple):
    channel: str
    count: int   # type: ignore[assignment]  # shadows tuple.count: readers use n.count
    first_s: float


class QualityReport(NamedTuple):
    samples_in: int
    nominal_step_s: float
    max_jitter: float                 # max |step / nominal - 1| outside gaps
    gaps: tuple[Gap, ...]
    non_finite: tuple[NonFinite, ...]
    saturation: tuple[Saturation, ...]

    def lines(self) -> list[str]:
        """Human-readable findings, one per line (empty when the data are clean)."""
        out = [f'gap at {g.start_s:.6f} s of {g.length_s * 1e3:.3f} ms: bridged '
               f'{g.bridged_samples} samples by linear interpolation' for g in self.gaps]
        out += [f'{n.count} non-finite values in {n.channel} (first at {n.first_s:.6f} s): '
                f'replaced by linear interpolation' for n in self.non_finite]
        out += [f'{s.channel} saturated at {s.value:g} from {s.start_s:.6f} to {s.end_s:.6f} s'
                for s in self.saturation]
        return out


class Repaired(NamedTuple):
    stamps_ns: np.ndarray      # int64 (M,), uniform apart from jitter
    values: np.ndarray         # (M, k)
    is_input: np.ndarray       # bool (M,): True for input samples, False for bridged ones
    report: QualityReport


def check_order(stamps_ns: np.ndarray, source: str) -> np.ndarray:
    steps = np.diff(stamps_ns)
    bad = np.nonzero(steps <= 0)[0]
    if bad.size:
        i = int(bad[0])
        kind = 'duplicate' if steps[i] == 0 else 'out-of-order'
        raise QualityError(f'{source}: {kind} stamp at sample {i + 1} ({int(stamps_ns[i + 1])} ns '
                           f'after {int(stamps_ns[i])} ns); {bad.size} such samples in all')
    return steps


def _saturation(t_s: np.ndarray, channel: np.ndarray, name: str) -> list[Saturation]:
    """Clipped peaks of one channel: runs of SATURATION_RUN or more samples at its extreme
    value, inside the record (a constant stretch at the start or end, such as a quiet
    ride, is not a clipped peak)."""
    found = []
    for extreme in (channel.max(), channel.min()):
        at = np.concatenate([[False], channel == extreme, [False]])
        edges = np.flatnonzero(np.diff(at.astype(np.int8)))
        for start, stop in zip(edges[::2], edges[1::2]):
            inside = start > 0 and stop < channel.size
            if stop - start >= SATURATION_RUN and extreme != 0 and inside:
                found.append(Saturation(name, float(extreme), float(t_s[start]),
                                        float(t_s[stop - 1])))
    return found


class Bridged(NamedTuple):
    stamps_ns: np.ndarray     # int64 (M,)
    values: np.ndarray        # (M, k)
    is_input: np.ndarray      # bool (M,): False for the inserted samples
    gaps: tuple[Gap, ...]


def gap_steps(stamps_ns: np.ndarray, nominal_ns: float | None = None
              ) -> tuple[np.ndarray, float, np.ndarray]:
    """(steps ns, nominal step ns = median unless given, bool mask of steps that are gaps)."""
    steps = np.diff(np.asarray(stamps_ns, dtype=np.int64))
    nominal = float(np.median(steps)) if nominal_ns is None else float(nominal_ns)
    return steps, nominal, np.greater(steps, GAP_FACTOR * nominal)


class GapPlan(NamedTuple):
    """Where `bridge_gaps` inserts samples: stamps and flags of the bridged record."""

    stamps_ns: np.ndarray                   # int64 (M,)
    is_input: np.ndarray                    # bool (M,): False for the inserted samples
    gaps: tuple[Gap, ...]
    at: tuple[tuple[int, np.ndarray], ...]  # (index of the sample before each gap, the
                                            # inserted samples' fractions of its step)

    def apply(self, values: np.ndarray) -> np.ndarray:
        """Input values (N,) or (N, k) onto the bridged stamps (M, ...): linear in time."""
        if not self.at:
            return values
        pieces, last = [], 0
        for i, fraction in self.at:
            fraction = fraction.reshape(-1, *([1] * (values.ndim - 1)))
            pieces += [values[last:i + 1], values[i] + fraction * (values[i + 1] - values[i])]
            last = i + 1
        pieces.append(values[last:])
        return np.concatenate(pieces)


def plan_gaps(stamps_ns: np.ndarray, max_gap_s: float, source: str = 'samples',
              nominal_ns: float | None = None) -> GapPlan:
    """Gaps up to `max_gap_s` to be filled by linear interpolation onto the nominal grid.

    A gap of step S gets round(S / nominal) - 1 samples, evenly spaced across it. A longer
    gap is a QualityError naming its start and length.
    """
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    steps, nominal, is_gap = gap_steps(stamps_ns, nominal_ns)
    origin = stamps_ns[0]
    gaps, pieces_t, pieces_in, at = [], [], [], []
    last = 0
    for i in np.flatnonzero(is_gap):
        length_s = steps[i] * 1e-9
        start_s = (stamps_ns[i] - origin) * 1e-9
        if length_s > max_gap_s:
            raise QualityError(f'{source}: gap of {length_s * 1e3:.3f} ms at {start_s:.6f} s is '
                               f'longer than max_gap_s = {max_gap_s * 1e3:g} ms')
        inserted = int(round(steps[i] / nominal)) - 1
        fraction = np.arange(1, inserted + 1) / (inserted + 1)
        pieces_t += [stamps_ns[last:i + 1],
                     stamps_ns[i] + np.round(fraction * steps[i]).astype(np.int64)]
        pieces_in += [np.ones(i + 1 - last, bool), np.zeros(inserted, bool)]
        gaps.append(Gap(float(start_s), float(length_s), inserted))
        at.append((int(i), fraction))
        last = int(i) + 1
    if not at:
        return GapPlan(stamps_ns, np.ones(stamps_ns.size, bool), (), ())
    pieces_t.append(stamps_ns[last:])
    pieces_in.append(np.ones(stamps_ns.size - last, bool))
    return GapPlan(np.concatenate(pieces_t), np.concatenate(pieces_in), tuple(gaps), tuple(at))


def bridge_gaps(stamps_ns: np.ndarray, values: np.ndarray, max_gap_s: float,
                source: str = 'samples', nominal_ns: float | None = None) -> Bridged:
    """`plan_gaps` applied to samples (N, k)."""
    plan = plan_gaps(stamps_ns, max_gap_s, source, nominal_ns)
    return Bridged(plan.stamps_ns, plan.apply(values), plan.is_input, plan.gaps)


def _repair_non_finite(t_s: np.ndarray, channel: np.ndarray, max_gap_s: float, source: str,
                       name: str) -> tuple[np.ndarray, NonFinite | None]:
    """Non-finite values of one channel replaced by linear interpolation in time (the
    channel itself when it has none)."""
    bad = ~np.isfinite(channel)
    if not bad.any():
        return channel, None
    good = ~bad
    if good.sum() < 2:
        raise QualityError(f'{source}: channel {name} has fewer than 2 finite values')
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2]):
        before = t_s[start - 1] if start > 0 else t_s[start]
        after = t_s[stop] if stop < t_s.size else t_s[stop - 1]
        if start == 0 or stop == t_s.size or after - before > max_gap_s:
            raise QualityError(
                f'{source}: {stop - start} non-finite values in {name} from '
                f'{t_s[start]:.6f} s cannot be bridged (at an end of the record, or '
                f'spanning more than max_gap_s = {max_gap_s * 1e3:g} ms)')
    repaired = channel.copy()
    repaired[bad] = np.interp(t_s[bad], t_s[good], channel[good])
    return repaired, NonFinite(name, int(bad.sum()), float(t_s[np.argmax(bad)]))


def inspect_and_repair(stamps_ns: np.ndarray, values: np.ndarray, max_gap_s: float = 0.05,
                       source: str = 'samples',
                       channel_names: tuple[str, ...] = CHANNELS) -> Repaired:
    """Apply the rules above to samples (N, k) with int64 stamps; raises QualityError."""
    store = ColumnStore.of(np.asarray(values, dtype=float).reshape(len(stamps_ns), -1))
    stamps, is_input, report = repair_store(stamps_ns, store, max_gap_s, source, channel_names)
    return Repaired(stamps, np.column_stack(store.columns()), is_input, report)


def repair_store(stamps_ns: np.ndarray, store: ColumnStore, max_gap_s: float = 0.05,
                 source: str = 'samples', channel_names: tuple[str, ...] = CHANNELS
                 ) -> tuple[np.ndarray, np.ndarray, QualityReport]:
    """The rules above over a record whose channels are in `store` (one channel in memory
    at a time), repaired and bridged in place: (stamps, is_input, report) of the result."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    if stamps_ns.size < 2:
        raise QualityError(f'{source}: {stamps_ns.size} samples: at least 2 are needed')
    check_order(stamps_ns, source)
    origin = stamps_ns[0]
    t_s = (stamps_ns - origin) * 1e-9
    non_finite = []
    for j, name in enumerate(channel_names):
        channel = store.column(j)
        repaired, found = _repair_non_finite(t_s, channel, max_gap_s, source, name)
        if found is not None:
            store.set_column(j, repaired)
            non_finite.append(found)
    del t_s
    steps, nominal, is_gap = gap_steps(stamps_ns)
    ratio = steps / nominal
    jitter = np.abs(ratio[~is_gap] - 1.0)
    max_jitter = float(jitter.max()) if jitter.size else 0.0
    if max_jitter > JITTER_LIMIT:
        i = int(np.flatnonzero(~is_gap)[np.argmax(jitter)])
        raise QualityError(f'{source}: non-uniform sample rate: '
                           f'step of {steps[i] * 1e-3:.3f} us at '
                           f'{(stamps_ns[i] - origin) * 1e-9:.6f} s against a nominal '
                           f'{nominal * 1e-3:.3f} us (more than {JITTER_LIMIT:.0%} off); '
                           f'the CFC filter needs uniform sampling: re-import with '
                           f'`rollover-kinematics import ... --rate HZ` to resample onto a '
                           f'uniform grid')
    del steps, ratio, jitter, is_gap
    plan = plan_gaps(stamps_ns, max_gap_s, source, nominal)
    t_s = (stamps_ns - origin) * 1e-9
    saturation = []
    for j, name in enumerate(channel_names):
        channel = store.column(j)
        saturation += _saturation(t_s, channel, name)
        if plan.at:
            store.set_column(j, plan.apply(channel))
    report = QualityReport(int(stamps_ns.size), nominal * 1e-9, max_jitter, plan.gaps,
                           tuple(non_finite), tuple(saturation))
    return plan.stamps_ns, plan.is_input, report


NOMINAL_STEPS = 100   # steps at the start of a stream that set its nominal step


class _ExtremeRuns:
    """Runs of equal samples at the running maximum (or minimum) of one channel, so that
    at the end of a stream the runs at the record's extreme are known (as `_saturation`)."""

    def __init__(self, sign: float) -> None:
        self.sign = sign                  # +1 tracks the maximum, -1 the minimum
        self.extreme = -np.inf
        self.runs: list[list[float]] = []   # [start_s, end_s, count] at the extreme
        self.open = False                 # the last sample seen sits at the extreme
        self.first = True                 # no sample seen yet

    def push(self, t_s: np.ndarray, values: np.ndarray) -> None:
        signed = self.sign * values
        for t, value in zip(t_s.tolist(), signed.tolist()):   # only on new extremes below
            if value > self.extreme:
                self.extreme, self.runs, self.open = value, [], False
            if value == self.extreme:
                if self.open:
                    self.runs[-1][1] = t
                    self.runs[-1][2] += 1
                else:
                    self.runs.append([t, t, 1, self.first])
                    self.open = True
            else:
                self.open = False
            self.first = False

    def found(self, name: str) -> list[Saturation]:
        """Runs at the extreme of SATURATION_RUN or more samples, not touching an end."""
        value = self.sign * self.extreme
        return [Saturation(name, float(value), start, end)
                for i, (start, end, count, at_start) in enumerate(self.runs)
                if count >= SATURATION_RUN and value != 0 and not at_start
                and not (self.open and i == len(self.runs) - 1)]


class StreamRepair:
    """The rules above for a stream, chunk by chunk (the conditioner node's first step).

    The nominal step is the median of the first NOMINAL_STEPS steps; gaps up to `max_gap_s`
    are bridged as offline; runs of non-finite values
    are held back until the next finite sample and interpolated as offline. What offline
    is an error cannot stop a live stream: a duplicate or out-of-order sample is dropped, a
    gap too long or a non-finite run too long is passed on unbridged (dropped, for
    non-finite samples), and each is kept in `problems`. `report()` gives the findings.
    """

    def __init__(self, max_gap_s: float = 0.05, source: str = 'stream',
                 channel_names: tuple[str, ...] = CHANNELS) -> None:
        self.max_gap_s = max_gap_s
        self.source = source
        self.names = channel_names
        self.nominal_ns: float | None = None
        self._first_steps: list[int] = []
        self._stream_last: int | None = None
        self.origin_ns: int | None = None
        self._last: tuple[int, np.ndarray] | None = None     # last finite sample passed on
        self._pending_t: list[np.ndarray] = []               # non-finite run, held back
        self._pending_v: list[np.ndarray] = []
        self.samples_in = 0
        self.max_jitter = 0.0
        self.gaps: list[Gap] = []
        self.non_finite: dict[str, tuple[int, float]] = {}
        self.problems: list[str] = []
        self._extremes = [(_ExtremeRuns(1.0), _ExtremeRuns(-1.0)) for _ in channel_names]

    def push(self, stamps_ns: np.ndarray, values: np.ndarray) -> Bridged:
        """Samples (n, k) in; repaired samples out (bridged ones flagged False)."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        values = np.asarray(values, dtype=float)
        self.samples_in += stamps_ns.size
        if stamps_ns.size == 0:
            return _no_samples(values.shape[1] if values.ndim == 2 else len(self.names))
        if self.origin_ns is None:
            self.origin_ns = int(stamps_ns[0])
        stamps_ns, values = self._drop_disorder(stamps_ns, values)
        if stamps_ns.size == 0:                        # all of them out of order: dropped
            return _no_samples(values.shape[1])
        self._learn_nominal(stamps_ns)
        # prepend the held-back run and the last sample passed on (the gap/interp anchor)
        times = [t for t in self._pending_t] + [stamps_ns]
        vals = [v for v in self._pending_v] + [values]
        self._pending_t, self._pending_v = [], []
        stamps_ns, values = np.concatenate(times), np.concatenate(vals)
        finite = np.all(np.isfinite(values), axis=1)
        if not finite.any():
            self._pending_t, self._pending_v = [stamps_ns], [values]
            return _no_samples(values.shape[1])
        last_good = int(np.flatnonzero(finite)[-1])
        if last_good < stamps_ns.size - 1:             # a non-finite run at the end: hold it
            self._pending_t = [stamps_ns[last_good + 1:]]
            self._pending_v = [values[last_good + 1:]]
            stamps_ns, values = stamps_ns[:last_good + 1], values[:last_good + 1]
        anchor = self._last
        if anchor is not None:
            stamps_ns = np.concatenate([[anchor[0]], stamps_ns])
            values = np.concatenate([anchor[1][None, :], values])
        values = self._interpolate_non_finite(stamps_ns, values)
        out = self._bridge(stamps_ns, values)
        self._last = (int(out.stamps_ns[-1]), out.values[-1].copy())
        if anchor is not None:                         # the anchor was passed on before
            out = Bridged(out.stamps_ns[1:], out.values[1:], out.is_input[1:], out.gaps)
        self._track_extremes(out)
        return out

    def _track_extremes(self, out: Bridged) -> None:
        """Saturation is judged on the input samples (as offline, before bridging)."""
        t_s = (out.stamps_ns[out.is_input] - self.origin_ns) * 1e-9
        values = out.values[out.is_input]
        for column, trackers in enumerate(self._extremes):
            channel = values[:, column]
            for tracker in trackers:
                # fast path: only samples reaching the running extreme matter
                if tracker.open or (tracker.sign * channel >= tracker.extreme).any():
                    tracker.push(t_s, channel)
                elif channel.size:
                    tracker.first = False

    def finish(self) -> list[str]:
        """End of stream: a non-finite run still held back cannot be bridged."""
        if self._pending_t:
            count = int(sum(t.size for t in self._pending_t))
            self.problems.append(f'{self.source}: {count} samples with non-finite values at the '
                                 f'end of the stream: dropped')
            self._pending_t, self._pending_v = [], []
        return self.problems

    def report(self) -> QualityReport:
        non_finite = tuple(NonFinite(name, count, first)
                           for name, (count, first) in self.non_finite.items())
        saturation = tuple(flag for name, trackers in zip(self.names, self._extremes)
                           for tracker in trackers for flag in tracker.found(name))
        return QualityReport(self.samples_in, (self.nominal_ns or 0.0) * 1e-9, self.max_jitter,
                             tuple(self.gaps), non_finite, saturation)

    def _learn_nominal(self, stamps_ns: np.ndarray) -> None:
        """Nominal step: the median of the first NOMINAL_STEPS steps of the stream."""
        if self.nominal_ns is not None and len(self._first_steps) >= NOMINAL_STEPS:
            return
        previous = self._stream_last
        times = stamps_ns if previous is None else np.concatenate([[previous], stamps_ns])
        if stamps_ns.size:
            self._stream_last = int(stamps_ns[-1])
        self._first_steps += np.diff(times).tolist()[:NOMINAL_STEPS - len(self._first_steps)]
        if self._first_steps:
            self.nominal_ns = float(np.median(self._first_steps))

    def _drop_disorder(self, stamps_ns: np.ndarray, values: np.ndarray):
        previous = self._last[0] if self._last is not None else None
        if self._pending_t:
            previous = int(self._pending_t[-1][-1])
        keep = np.ones(stamps_ns.size, bool)
        latest = previous
        for i, stamp in enumerate(stamps_ns.tolist()):    # cheap: checks only, no math
            if latest is not None and stamp <= latest:
                keep[i] = False
            else:
                latest = stamp
        if not keep.all():
            self.problems.append(f'{self.source}: dropped {int((~keep).sum())} duplicate or '
                                 f'out-of-order samples')
        return stamps_ns[keep], values[keep]

    def _interpolate_non_finite(self, stamps_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
        bad = ~np.isfinite(values)
        if not bad.any():
            return values
        t_s = (stamps_ns - self.origin_ns) * 1e-9
        out = values.copy()
        for column, name in enumerate(self.names):
            rows = bad[:, column]
            if not rows.any():
                continue
            good = ~rows
            out[rows, column] = np.interp(t_s[rows], t_s[good], values[good, column])
            count, first = self.non_finite.get(name, (0, float(t_s[np.argmax(rows)])))
            self.non_finite[name] = (count + int(rows.sum()), first)
            span = np.ptp(t_s[np.flatnonzero(rows).min() - 1: np.flatnonzero(rows).max() + 2])
            if span > self.max_gap_s:
                self.problems.append(f'{self.source}: non-finite values in {name} span '
                                     f'{span * 1e3:.3f} ms, more than max_gap_s: interpolated '
                                     f'anyway')
        return out

    def _bridge(self, stamps_ns: np.ndarray, values: np.ndarray) -> Bridged:
        if self.nominal_ns is None or stamps_ns.size < 2:
            return Bridged(stamps_ns, values, np.ones(stamps_ns.size, bool), ())
        steps = np.diff(stamps_ns)
        ratio = steps / self.nominal_ns
        is_gap = ratio > GAP_FACTOR
        if (~is_gap).any():
            jitter = float(np.abs(ratio[~is_gap] - 1.0).max())
            if jitter > JITTER_LIMIT and self.max_jitter <= JITTER_LIMIT:
                self.problems.append(f'{self.source}: non-uniform sample rate (a step '
                                     f'{jitter:.0%} off the nominal)')
            self.max_jitter = max(self.max_jitter, jitter)
        too_long = is_gap & (steps * 1e-9 > self.max_gap_s)
        for i in np.flatnonzero(too_long):
            self.problems.append(f'{self.source}: gap of {steps[i] * 1e-6:.3f} ms at '
                                 f'{(stamps_ns[i] - self.origin_ns) * 1e-9:.6f} s is longer than '
                                 f'max_gap_s: not bridged')
        if not (is_gap & ~too_long).any():
            return Bridged(stamps_ns, values, np.ones(stamps_ns.size, bool), ())
        # bridge the short gaps piecewise, leave the long ones as they are
        pieces_t, pieces_v, pieces_in, gaps = [], [], [], []
        last = 0
        for i in np.flatnonzero(is_gap & ~too_long):
            pieces_t.append(stamps_ns[last:i])
            pieces_v.append(values[last:i])
            pieces_in.append(np.ones(i - last, bool))
            part = bridge_gaps(stamps_ns[i:i + 2], values[i:i + 2], self.max_gap_s,
                               self.source, self.nominal_ns)   # the two samples around it
            pieces_t.append(part.stamps_ns[:-1])
            pieces_v.append(part.values[:-1])
            pieces_in.append(part.is_input[:-1])
            gaps.append(part.gaps[0]._replace(start_s=(stamps_ns[i] - self.origin_ns) * 1e-9))
            last = int(i) + 1
        pieces_t.append(stamps_ns[last:])
        pieces_v.append(values[last:])
        pieces_in.append(np.ones(stamps_ns.size - last, bool))
        self.gaps += gaps
        return Bridged(np.concatenate(pieces_t), np.concatenate(pieces_v),
                       np.concatenate(pieces_in), tuple(gaps))


def _no_samples(width: int) -> Bridged:
    return Bridged(np.empty(0, np.int64), np.empty((0, width)), np.empty(0, bool), ())
