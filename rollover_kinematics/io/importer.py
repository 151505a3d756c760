"""Crash-test data (ISO-MME, CSV) -> rosbag2 MCAP IMU topic (`rollover-kinematics import`).

The output is what `reconstruct` reads: `/imu/data_raw` sensor_msgs/Imu, frame base_link,
REP-103 body axes (x forward, y left, z up), angular_velocity in rad/s,
linear_acceleration the specific force in m/s^2 (orientation_covariance[0] = -1).

Options are records, checked when made (their errors name the command-line flag):
`ImportOptions` (format, axes, time zero, time window, stamp base, gaps, rate) and one record
per format (`MmeOptions` in io/iso_mme.py, `CsvOptions` in io/csv_import.py).
`import_imu(source, *records)` takes any of them; a record of another format than the
source's that differs from its defaults is an error naming its flag. `source` is one path,
or several: CSV files of one logger run, each holding some of the chosen columns with its
own time column (io/csv_import.py: `FILE=COLUMN` names a column's file).

Formats: `FORMATS` maps a format name to its option record, its reader `(source, options) ->
RawImu` (io/raw_imu.py), the test `--format auto` applies (in table order; the last, csv,
takes any file) and, for formats that take several files, a reader of several sources.
A new format goes in two files: its own module (the parser and a frozen dataclass of options
whose fields are made with `io.axes.cli_option`, so that `rollover-kinematics import` gets
its flags without a change), and here a reader returning a `RawImu` and one FORMATS entry.

Rules (details in `rollover_kinematics.io.axes` and `rollover_kinematics.io.import_time`):
- axes: `j211` (default; x forward, y right, z down: crash labs, ISO 6487, most IMUs)
  -> y -> -y, z -> -z for accelerations and rates alike; `rep103` data are taken as they are;
- values: accelerometers are taken as specific force with the sign of their axis (what an
  accelerometer measures; in J211 axes a level body at rest reads z = -1 g, which becomes
  +1 g on REP-103 z). Only the axes and the units are converted: no gravity is added or
  removed. A record whose lab zeroed the accelerometers (reads ~0 at rest) imports as it is;
  reconstruct it with `initial_orientation_mode: fixed`, whose offset step restores gravity
  from the given initial attitude (`level` needs gravity in the record);
- time: stamps = stamp base + (sample time - T0). T0 is the test's time zero: for ISO-MME
  the channels' time origin (Time of first sample is kept, negative for pre-trigger data);
  for CSV 0 of the time columns, or the earliest first kept row when they hold absolute
  (epoch) times, or `--t0`; one T0 for all sources. Note that `bias_window_s` of the
  reconstruction counts from the first sample of the bag, not from T0. The stamps must fit
  builtin_interfaces/Time (int32 seconds) and a bag (no negative times): 1970-01-01T00:00:00Z
  to 2038-01-19T03:14:07Z;
- rows lacking a chosen column (CSV) or holding NOVALUE (ISO-MME) are dropped and counted;
  more than 1 % of them is a warning (printed even with --quiet);
- one time axis whose stamps `reconstruct` accepts (steps within 25 % of the median) is
  written as recorded: gaps (steps over 1.5 x the median step) are reported; with
  `resample_gaps` those up to `max_gap_s` (0.05 s) are bridged by linear interpolation onto
  the nominal grid (the rule `reconstruct` itself applies to gaps up to its `max_gap_s`, see
  core/quality.py), longer ones are an error;
- channels on several time axes (files, ISO-MME sampling intervals), stamps that jitter
  more, or `--rate HZ`: every channel is resampled onto one uniform grid (core/resample.py;
  default rate the accelerometers' nominal rate), over the common time of the sources (too
  little of it is an error naming the sources and their spans from T0). What was
  resampled, from which rates, and the largest jitter are in the summary and in
  `ImportResult.resampling` and `.description` (the provenance record, io/import_report.py).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import numpy as np

from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS, STANDARD_GRAVITY
from rollover_kinematics.core.quality import Gap
from rollover_kinematics.core.resample import ResampleReport
from rollover_kinematics.io.axes import (AXES, ImportDataError, cli_option, set_fields,
                                         time_factor_ns)
from rollover_kinematics.io.csv_import import CsvOptions
from rollover_kinematics.io.import_report import Value, describe, summary_lines
from rollover_kinematics.io.import_time import (STAMP_MAX_NS, STAMP_RANGE, Timed, TimeOptions,
                                                bridge_gaps, on_bag_time, onto_grid, time_zero,
                                                utc_text)
from rollover_kinematics.io.iso_mme import MmeOptions
from rollover_kinematics.io.raw_imu import ROLES, RawGroup, RawImu

if TYPE_CHECKING:
    from rollover_kinematics.core.pipeline import ImuSamples
    from rollover_kinematics.io.iso_mme_imu import MmeGroup, MmeImu

__all__ = ['DEFAULT_STAMP_BASE_NS', 'FORMATS', 'CsvOptions', 'Format', 'Gap',
           'ImportDataError', 'ImportOptions', 'ImportResult', 'MmeOptions', 'RawGroup',
           'RawImu', 'bridge_gaps', 'detect_format', 'import_imu', 'import_to_bag',
           'parse_stamp_base']

DEFAULT_MAX_GAP_S = 0.05
SKIPPED_WARNING = 0.01         # more than this fraction of rows skipped: a warning


def _mme_group(source: Path, imu: MmeImu, group: MmeGroup, several: bool) -> RawGroup:
    """The ISO-MME channels of one sampling interval, complete samples only."""
    n = group.values.shape[0]
    time_ns = (np.int64(round(group.first_time_s * 1e9))
               + np.round(np.arange(n) * (group.interval_s * 1e9)).astype(np.int64))
    valid = np.all(np.isfinite(group.values), axis=1)
    codes = {role: imu.codes[role] for role in group.roles}
    label = f"{source} [{', '.join(codes.values())}]" if several else str(source)
    if valid.sum() < 2:
        raise ImportDataError(f'{label}: fewer than two complete samples')
    first = int(np.argmax(~valid))
    why = (f'hold NOVALUE in a chosen channel and are dropped (first at sample {first}, '
           f't = {time_ns[first] * 1e-9:.6g} s)')
    return RawGroup(label, time_ns[valid], group.roles, group.values[valid], codes,
                    {role: imu.units[role] for role in group.roles}, n, int(n - valid.sum()),
                    why, 'samples', time_name="the channels' time")


def _read_mme(source: Path, options: MmeOptions) -> RawImu:
    from rollover_kinematics.io.iso_mme_imu import read_mme_imu

    imu = read_mme_imu(source, options.channels)           # type: ignore[arg-type]
    groups = [_mme_group(source, imu, group, len(imu.groups) > 1) for group in imu.groups]
    return RawImu(channels=dict(imu.codes), notes=list(imu.notes), warnings=list(imu.warnings),
                  groups=groups, files=list(imu.files_read))


def _read_csv_files(sources: Sequence[Path], options: CsvOptions) -> RawImu:
    from rollover_kinematics.io.csv_import import read_csv_files

    groups = []
    for imu in read_csv_files(sources, options):
        lines = ', '.join(str(n) for n in imu.first_skipped_lines)
        why = (f'lack a chosen column and are skipped (lines {lines}'
               f'{" ..." if imu.skipped_rows > 5 else ""})')
        units = {role: (imu.units[role.split('_')[0]], imu.unit_from[role.split('_')[0]])
                 for role in ('time', *imu.roles)}
        groups.append(RawGroup(imu.file, np.asarray(imu.time_ns, dtype=np.int64), imu.roles,
                               imu.values, dict(imu.columns), units,
                               len(imu.time_ns) + imu.skipped_rows, imu.skipped_rows, why,
                               'rows', time_factor_ns(imu.units['time']),
                               f'the time column {imu.columns["time"]!r}'))
    return RawImu(groups=groups, files=[str(source) for source in sources])


def _read_csv(source: Path, options: CsvOptions) -> RawImu:
    return _read_csv_files([source], options)


def _is_mme(path: Path) -> bool:
    """A directory, .zip, .mme, .chn or .NNN file."""
    suffix = path.suffix.lower()
    return path.is_dir() or suffix in ('.mme', '.chn', '.zip') or (
        len(suffix) > 1 and suffix[1:].isdigit())


class Format(NamedTuple):
    """An importer: its option record, its reader and the test of `--format auto`."""

    options: type                                  # a frozen dataclass of cli_option fields
    read: Callable[[Path, Any], RawImu]            # (source, options) -> the raw record
    claims: Callable[[Path], bool]                 # is the source of this format (auto)?
    read_several: Callable[[Sequence[Path], Any], RawImu] | None = None   # several sources


FORMATS: dict[str, Format] = {
    'iso-mme': Format(MmeOptions, _read_mme, _is_mme),
    'csv': Format(CsvOptions, _read_csv, lambda path: True, _read_csv_files),   # last: any file
}


def detect_format(path: Path) -> str:
    """The first format of FORMATS that claims the path (iso-mme: a directory, .zip, .mme,
    .chn or .NNN file; csv: any other file)."""
    path = Path(path)
    if not path.exists():
        raise ImportDataError(f'{path}: no such file or directory')
    return next(name for name, spec in FORMATS.items() if spec.claims(path))


def parse_stamp_base(text: str | int) -> int:
    """Stamp base in ns from an ISO 8601 time (UTC unless it says otherwise) or epoch seconds
    (an int is taken as ns already)."""
    if isinstance(text, (int, np.integer)):
        return int(text)
    value = str(text).strip()
    try:
        seconds = Decimal(value)
    except InvalidOperation:
        seconds = None
    if seconds is not None:
        if not seconds.is_finite():
            raise ImportDataError(f'--stamp-base {value!r}: not a finite number of seconds')
        if seconds.adjusted() > 12:          # far outside, and too large to scale exactly
            raise ImportDataError(f'--stamp-base {value}: outside {STAMP_RANGE}')
        return int((seconds * 1_000_000_000).to_integral_value())
    try:
        moment = datetime.fromisoformat(value.replace('Z', '+00:00').replace('z', '+00:00'))
    except ValueError:
        raise ImportDataError(f'--stamp-base: {value!r} is neither an ISO 8601 time nor epoch '
                              f'seconds') from None
    if moment.tzinfo is None:
        moment = moment.replace(tzinfo=timezone.utc)
    delta = moment - datetime(1970, 1, 1, tzinfo=timezone.utc)
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1_000


def _number(value: Any, flag: str, unit: str = 'seconds') -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ImportDataError(f'{flag} must be a finite number of {unit}, got {value!r}')
    return float(value)


@dataclass(frozen=True)
class ImportOptions:
    """Options of every import, checked when made (errors name the flag in the metadata).

    `stamp_base_ns`: ns, or the text of --stamp-base (ISO 8601 or epoch seconds); `t0`:
    'auto', 'first' or a number (s for ISO-MME, the time column's unit for CSV);
    `start_s` / `end_s`: keep samples with start <= t - T0 <= end; `rate_hz`: resample
    every channel onto one uniform grid at this rate (None: only when needed).
    """

    format: str = cli_option('auto', '--format', 'input format (auto: directory/.zip/.mme/.chn '
                             '-> iso-mme, else csv)', choices=lambda: ('auto', *FORMATS))
    axes: str = cli_option('j211', '--axes', 'axes of the data: j211 (x fwd, y right, z down; '
                           'default) or rep103 (x fwd, y left, z up)', choices=AXES)
    t0: str | float = cli_option(
        'auto', '--t0', "the test's time zero: auto (ISO-MME: the channels' origin; CSV: 0, or "
        "the first row for absolute times), first, or a time (s for ISO-MME, the time column's "
        'unit for CSV)')
    start_s: float | None = cli_option(None, '--start', 'keep samples from this time, s from '
                                       'T0 (every source)', type=float)
    end_s: float | None = cli_option(None, '--end', 'keep samples up to this time, s from T0',
                                     type=float)
    stamp_base_ns: int | str = cli_option(
        DEFAULT_STAMP_BASE_NS, '--stamp-base', 'header stamp of T0: ISO 8601 time or epoch '
        'seconds (2026-01-01T00:00:00Z)')
    resample_gaps: bool = cli_option(False, '--resample-gaps', 'bridge gaps by linear '
                                     'interpolation onto the nominal grid', action='store_true')
    max_gap_s: float = cli_option(DEFAULT_MAX_GAP_S, '--max-gap', 'longest gap --resample-gaps '
                                  '(or resampling) bridges, s (0.05)', type=float)
    rate_hz: float | None = cli_option(
        None, '--rate', 'resample every channel onto one uniform grid at this rate (default: '
        "only for channels at different rates or with jittering stamps, at the accelerometers' "
        'nominal rate)', type=float, metavar='HZ')

    def __post_init__(self) -> None:
        if self.format not in ('auto', *FORMATS):
            raise ImportDataError(f"--format must be one of auto, {', '.join(FORMATS)}, got "
                                  f'{self.format!r}')
        if self.axes not in AXES:
            raise ImportDataError(f"--axes must be one of {', '.join(AXES)}, got {self.axes!r}")
        t0 = self.t0
        if not (t0 in ('auto', 'first') or (isinstance(t0, (int, float))
                and not isinstance(t0, bool))):
            try:
                t0 = float(t0)
            except (TypeError, ValueError):
                raise ImportDataError(f"--t0 must be 'auto', 'first' or a number, got "
                                      f'{self.t0!r}') from None
        if isinstance(t0, float) and not math.isfinite(t0):
            raise ImportDataError(f'--t0 must be a finite number, got {self.t0!r}')
        start, end = _number(self.start_s, '--start'), _number(self.end_s, '--end')
        if start is not None and end is not None and start > end:
            raise ImportDataError(f'--start {start:g} s is after --end {end:g} s')
        if not (_number(self.max_gap_s, '--max-gap') > 0):       # type: ignore[operator]
            raise ImportDataError(f'--max-gap must be positive, got {self.max_gap_s!r}')
        rate = _number(self.rate_hz, '--rate', 'Hz')
        if rate is not None and not rate > 0:
            raise ImportDataError(f'--rate must be a positive number of Hz, got {self.rate_hz!r}')
        base = parse_stamp_base(self.stamp_base_ns)
        if not 0 <= base <= STAMP_MAX_NS:
            shown = self.stamp_base_ns if isinstance(self.stamp_base_ns, str) else utc_text(base)
            raise ImportDataError(f'--stamp-base {shown}: outside {STAMP_RANGE}')
        set_fields(self, t0=t0, start_s=start, end_s=end, stamp_base_ns=base, rate_hz=rate)


class ImportResult(NamedTuple):
    """What `import_imu` produced."""

    samples: ImuSamples            # REP-103, SI, stamps = base + (t - T0)
    source: str                    # the sources, ', '-separated
    format: str                    # a FORMATS name
    channels: dict[str, str]       # role -> channel code or column ('time' -> time column)
    first_time_s: float            # first sample's time relative to T0
    rate_hz: float                 # from the median step
    skipped_rows: int              # rows / samples dropped (lacking a value)
    gaps: list[Gap]                # start_s relative to T0; bridged_samples 0 unless bridged
    notes: list[str]
    warnings: list[str]            # to be shown even when the summary is not
    sources: tuple[str, ...]       # each source as given
    t0_stamp_ns: int               # the header stamp of T0 (the stamp base)
    t0: str                        # where T0 came from
    resampling: ResampleReport | None   # what was resampled, from which rates (None: not)
    summary: tuple[str, ...]       # what `import` prints before the notes
    description: dict[str, Value]  # the provenance record (io/import_report.py)


def _sort_records(records: tuple[Any, ...]) -> dict[type, Any]:
    known = (ImportOptions, *(spec.options for spec in FORMATS.values()))
    by_type: dict[type, Any] = {}
    for record in records:
        if type(record) not in known or type(record) in by_type:
            raise TypeError(f'import options: {type(record).__name__} is not one of '
                            f"{', '.join(t.__name__ for t in known)} or is given twice")
        by_type[type(record)] = record
    return by_type


def _format_options(fmt: str, records: dict[type, Any], source: str) -> Any:
    """The record of format `fmt`; another format's record that differs from its defaults
    is an error naming the flag."""
    chosen = FORMATS[fmt].options
    flags = {f.metadata['flag'] for f in dataclasses.fields(chosen)}
    for name, spec in FORMATS.items():
        record = records.get(spec.options)
        if record is None or spec.options is chosen:
            continue
        default = spec.options()
        for item in dataclasses.fields(record):
            if item.metadata['flag'] not in flags \
                    and getattr(record, item.name) != getattr(default, item.name):
                raise ImportDataError(f"{item.metadata['flag']} is an option of {name} input; "
                                      f'{source} is read as {fmt}')
    return records.get(chosen) or chosen()


def _sources(source: Path | str | Sequence[Path | str]) -> list[Path]:
    """The sources as paths; one given twice is an error."""
    items = [source] if isinstance(source, (str, Path)) else list(source)
    if not items:
        raise ImportDataError('no source given')
    paths = [Path(item) for item in items]
    seen: dict[Path, Path] = {}
    for path in paths:
        key = path.resolve()
        if key in seen:
            raise ImportDataError(f'{path}: given twice as a source ({seen[key]})')
        seen[key] = path
    return paths


def _format_of(sources: list[Path], options: ImportOptions) -> str:
    """The format of the sources: one for all; several sources need a reader of several."""
    if options.format != 'auto':
        fmt = options.format
    else:
        found = {path: detect_format(path) for path in sources}
        if len(set(found.values())) > 1:
            shown = ', '.join(f'{path} ({fmt})' for path, fmt in found.items())
            raise ImportDataError(f'the sources are of different formats: {shown}; several '
                                  f'sources must be of one format')
        fmt = found[sources[0]]
    if len(sources) > 1 and FORMATS[fmt].read_several is None:
        several = ', '.join(name for name, spec in FORMATS.items() if spec.read_several)
        raise ImportDataError(f"{fmt} input is one source, {len(sources)} given "
                              f"({', '.join(map(str, sources))}); several sources: {several} "
                              f'files only')
    return fmt


def _findings(raw: RawImu, timed: list[Timed], samples: ImuSamples) -> tuple[list[str], list[str]]:
    """(notes, warnings) on the rows skipped and on zeroed accelerometers."""
    notes, warnings = list(raw.notes), list(raw.warnings)
    for item in timed:
        group = item.group
        where = f'{group.label}: ' if len(timed) > 1 else ''
        if group.skipped > SKIPPED_WARNING * group.read:
            warnings.append(f'{group.label}: {group.skipped} of {group.read} {group.unit} '
                            f'({100.0 * group.skipped / group.read:.3g} %) {group.skipped_why}')
        elif group.skipped:
            notes.append(f'{where}{group.skipped} {group.unit} {group.skipped_why}')
    head = samples.accel[: min(100, len(samples.accel))]
    reading = float(np.linalg.norm(head.mean(axis=0))) / STANDARD_GRAVITY
    if reading < 0.3:
        notes.append(f'the accelerometers read {reading:.3f} g at the start: offsets probably '
                     f'removed by the lab (no gravity in the record); reconstruct with '
                     f'initial_orientation_mode fixed, not level')
    return notes, warnings


def _channels(raw: RawImu, groups: list[RawGroup]) -> dict[str, str]:
    """Role -> column or code ('time' -> the time column(s), CSV)."""
    if not raw.groups:
        return dict(raw.channels)
    channels = {}
    if all('time' in group.names for group in groups):
        times = [group.names['time'] for group in groups]
        channels['time'] = times[0] if len(set(times)) == 1 else '; '.join(
            f'{group.label}: {name}' for group, name in zip(groups, times))
    channels.update({role: next(g.names[role] for g in groups if role in g.roles)
                     for role in ROLES})
    return channels


def import_imu(source: Path | str | Sequence[Path | str], *records: Any) -> ImportResult:
    """Read an ISO-MME test, or one or several CSV files, as REP-103 IMU samples on one time
    axis (see the module doc).

    `records`: an ImportOptions and the option records of the formats (CsvOptions,
    MmeOptions), each at most once; those not given take their defaults.
    """
    sources = _sources(source)
    by_type = _sort_records(records)
    options = by_type.get(ImportOptions) or ImportOptions()
    fmt = _format_of(sources, options)
    shown = ', '.join(map(str, sources))
    spec = FORMATS[fmt]
    fmt_options = _format_options(fmt, by_type, shown)
    raw = (spec.read(sources[0], fmt_options) if len(sources) == 1
           else spec.read_several(sources, fmt_options))           # type: ignore[misc]
    groups = raw.as_groups(shown)
    timing = cast(TimeOptions, options)        # stamp_base_ns is an int once checked
    t0 = time_zero(groups, options.t0)
    timed = on_bag_time(groups, timing, t0)
    placed = onto_grid(timed, timing)
    notes, warnings = _findings(raw, timed, placed.samples)
    skipped = sum(item.group.skipped for item in timed)
    files = raw.files or [str(path) for path in sources if path.is_file()]
    stamps, base = placed.samples.stamps_ns, timing.stamp_base_ns
    return ImportResult(
        placed.samples, shown, fmt, _channels(raw, groups), (int(stamps[0]) - base) * 1e-9,
        1e9 / float(np.median(np.diff(stamps))), skipped, placed.gaps, notes + placed.notes,
        warnings, tuple(map(str, sources)), base, t0.how, placed.resampling,
        tuple(summary_lines(fmt, timed, t0, timing, placed)),
        describe(fmt, files, timed, t0, timing, placed, skipped))


def import_to_bag(source: Path | str | Sequence[Path | str], out: Path | str, *records: Any,
                  imu_topic: str = '/imu/data_raw', overwrite: bool = False) -> ImportResult:
    """`import_imu` and write the samples as `imu_topic` of a rosbag2 MCAP at `out`."""
    from rollover_kinematics.io.mcap_writer import write_rosbag2_mcap
    from rollover_kinematics.io.outputs import imu_topic as make_imu_topic
    from rollover_kinematics.io.outputs import offered_qos

    result = import_imu(source, *records)
    write_rosbag2_mcap(Path(out), [make_imu_topic(imu_topic, result.samples)],
                       overwrite=overwrite, qos=offered_qos)
    return result


def format_result(result: ImportResult) -> list[str]:
    """Summary lines of an import (the warnings are not among them)."""
    return list(result.summary) + [f'note: {note}' for note in result.notes]
