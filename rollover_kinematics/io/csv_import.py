"""Reader of IMU records in CSV: a time column and six channels chosen by name.

- Header: the first non-empty line names the columns. A unit may follow a name in brackets
  or parentheses (`accel_x [g]`, `time (ms)`); a column is chosen by its full header text
  or by its bare name, case-insensitively. A second line holding units instead of numbers
  (`s;g;g;g;deg/s;...`) is taken as a units row.
- Units given as options override the header's (acceleration g or m/s^2; rate deg/s or
  rad/s; time s, ms, us or ns).
- Delimiter detected from the header line (`,` `;` tab `|`) unless given; decimal mark
  detected from the data (`,` is possible only when the delimiter is not `,`) unless given.
- Rows lacking any chosen column (empty, NaN or not a number) are skipped and counted:
  interleaved records such as the MicroStrain one (raw rows and estimator rows in one file)
  read as their raw rows.
- Time is parsed exactly (decimal text -> integer nanoseconds), so epoch stamps in ns keep
  their last digit.

Encodings: UTF-8 (with or without BOM), else Windows-1252, else ISO-8859-1.
"""
from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Sequence

import numpy as np

from rollover_kinematics.io.axes import (ImportDataError, accel_factor, is_accel_unit,
                                         is_rate_unit, normalise_unit, rate_factor,
                                         time_factor_ns, TIME_UNITS)
from rollover_kinematics.io.iso_mme import decode_text

DELIMITERS = (',', ';', '\t', '|')
UNIT_SUFFIX = re.compile(r'^(.*?)\s*[\[(]\s*([^\])]*?)\s*[\])]\s*$')
NUMBER = re.compile(r'^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$')
NUMBER_ANY_MARK = re.compile(r'^[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?$')


@dataclass
class CsvImu:
    """The chosen columns in SI units, still in the file's axes."""

    file: str
    time_ns: list[int]             # time of each kept row in ns (the column's own origin)
    accel: np.ndarray              # m/s^2 (N, 3)
    gyro: np.ndarray               # rad/s (N, 3)
    columns: dict[str, str]        # role -> header text
    units: dict[str, str]          # 'time' | 'accel' | 'gyro' -> unit used
    skipped_rows: int              # rows lacking a chosen column
    first_skipped_lines: list[int] = field(default_factory=list)
    delimiter: str = ','
    decimal: str = '.'


def _split_unit(header: str) -> tuple[str, str | None]:
    match = UNIT_SUFFIX.match(header)
    if match and match.group(1):
        return match.group(1).strip(), match.group(2).strip() or None
    return header.strip(), None


def detect_delimiter(header_line: str) -> str:
    counts = {d: header_line.count(d) for d in DELIMITERS}
    best = max(counts, key=lambda d: counts[d])
    return best if counts[best] > 0 else ','


def detect_decimal(rows: list[list[str]], delimiter: str) -> str:
    if delimiter == ',':
        return '.'
    comma = dot = 0
    for row in rows[:200]:
        for item in row:
            item = item.strip()
            if NUMBER_ANY_MARK.match(item):
                comma += ',' in item
                dot += '.' in item
    return ',' if comma > dot else '.'


def _find_column(name: str, headers: list[str], file: str, option: str) -> int:
    wanted = name.strip()
    for pass_ in (lambda h: h == wanted, lambda h: h.lower() == wanted.lower(),
                  lambda h: _split_unit(h)[0].lower() == wanted.lower()):
        matches = [i for i, h in enumerate(headers) if pass_(h.strip())]
        if len(matches) == 1:
            return matches[0]
        if len(matches) > 1:
            raise ImportDataError(f'{file} line 1: column {name!r} ({option}) occurs '
                                  f'{len(matches)} times')
    shown = ', '.join(h for h in headers[:40]) + (' ...' if len(headers) > 40 else '')
    raise ImportDataError(f'{file} line 1: no column {name!r} ({option}); columns: {shown}')


INT64_LIMIT = 2**63 - 1


def _decimal_ns(text: str, factor_ns: int) -> int:
    """Exact ns from a decimal time text; InvalidOperation unless finite and in int64."""
    value = Decimal(text) * factor_ns
    if not value.is_finite() or abs(value) > INT64_LIMIT:
        raise InvalidOperation(text)
    return int(value.to_integral_value())


def read_csv_imu(path: Path | str, time_column: str, accel_columns: Sequence[str],
                 gyro_columns: Sequence[str], *, time_unit: str | None = None,
                 accel_unit: str | None = None, gyro_unit: str | None = None,
                 delimiter: str | None = None, decimal: str | None = None) -> CsvImu:
    """Read the time column and the accelerometer and rate columns of a CSV file."""
    path = Path(path)
    file = str(path)
    if len(accel_columns) != 3 or len(gyro_columns) != 3:
        raise ImportDataError(f'{file}: three accelerometer and three rate columns are needed '
                              f'(X,Y,Z), got {len(accel_columns)} and {len(gyro_columns)}')
    try:
        data = path.read_bytes()
    except OSError as error:
        raise ImportDataError(f'{file}: cannot read: {error.strerror or error}') from None
    text, _ = decode_text(data)
    text = text.lstrip('\ufeff')
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip()), None)
    if start is None:
        raise ImportDataError(f'{file}: empty file')
    delimiter = delimiter or detect_delimiter(lines[start])
    if delimiter == '\\t':
        delimiter = '\t'
    reader = csv.reader(io.StringIO('\n'.join(lines[start:])), delimiter=delimiter)
    try:
        rows = list(reader)
    except csv.Error as error:
        raise ImportDataError(f'{file} line {start + reader.line_num}: {error}') from None
    headers = [h.strip() for h in rows[0]]
    body = rows[1:]
    first_line = start + 2          # file line number (1-based) of body[0]
    roles = ['time'] + [f'accel_{a}' for a in 'xyz'] + [f'gyro_{a}' for a in 'xyz']
    names = [time_column, *accel_columns, *gyro_columns]
    options = ['--time-column'] + ['--accel-columns'] * 3 + ['--gyro-columns'] * 3
    index = [_find_column(n, headers, file, o) for n, o in zip(names, options)]
    header_units = [_split_unit(headers[i])[1] for i in index]

    # a units row: the chosen cells of the first body row are units, not numbers
    if body and all(c < len(body[0]) for c in index):
        cells = [body[0][c].strip() for c in index]
        if not any(NUMBER_ANY_MARK.match(c) for c in cells) and any(
                is_accel_unit(c) or is_rate_unit(c) or normalise_unit(c) in TIME_UNITS
                for c in cells if c):
            header_units = [c or u for c, u in zip(cells, header_units)]
            body = body[1:]
            first_line += 1
    decimal = decimal or detect_decimal(body, delimiter)
    if decimal not in ('.', ','):
        raise ImportDataError(f"{file}: decimal mark must be '.' or ',', got {decimal!r}")
    if decimal == ',' and delimiter == ',':
        raise ImportDataError(f"{file}: decimal ',' needs another delimiter than ','")

    def unit_of(roles_: list[int], given: str | None, kind: str) -> str:
        if given:
            return given
        found = {header_units[i] for i in roles_ if header_units[i]}
        if len(found) > 1:
            raise ImportDataError(f'{file} line 1: {kind} columns have different units '
                                  f"({', '.join(sorted(found))}); give --{kind}-unit")
        if not found:
            raise ImportDataError(f'{file}: no unit for the {kind} columns in the header; give '
                                  f'--{kind}-unit')
        return found.pop()

    units = {'time': unit_of([0], time_unit, 'time'),
             'accel': unit_of([1, 2, 3], accel_unit, 'accel'),
             'gyro': unit_of([4, 5, 6], gyro_unit, 'gyro')}
    time_ns_per_unit = time_factor_ns(units['time'], f'{file}: time column {names[0]!r}')
    accel_scale = accel_factor(units['accel'], f'{file}: accelerometer columns')
    gyro_scale = rate_factor(units['gyro'], f'{file}: rate columns')

    times: list[int] = []
    values: list[list[float]] = []
    skipped = 0
    skipped_lines: list[int] = []
    width = max(index) + 1
    for number, row in enumerate(body):
        if not row or not any(cell.strip() for cell in row):
            continue
        if len(row) < width:
            cells = None
        else:
            cells = [row[c].strip() for c in index]
            if decimal == ',':
                cells = [c.replace('.', '').replace(',', '.') if ',' in c else c for c in cells]
            if not all(NUMBER.match(c) for c in cells):
                cells = None
        if cells is None:
            skipped += 1
            if len(skipped_lines) < 5:
                skipped_lines.append(first_line + number)
            continue
        try:
            times.append(_decimal_ns(cells[0], time_ns_per_unit))
        except InvalidOperation:
            raise ImportDataError(f'{file} line {first_line + number}: time {cells[0]!r} is not '
                                  f'a number') from None
        values.append([float(c) for c in cells[1:]])
    if len(times) < 2:
        raise ImportDataError(f'{file}: fewer than two rows hold all chosen columns '
                              f"({', '.join(names)}); {skipped} rows lack some")
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        bad = int(np.argmax(~np.all(np.isfinite(array), axis=1)))
        raise ImportDataError(f'{file}: row {bad + 1} of the kept rows holds a non-finite value')
    steps = np.diff(np.asarray(times, dtype=np.int64))
    if np.any(steps <= 0):
        bad = int(np.argmax(steps <= 0))
        raise ImportDataError(f'{file}: time does not increase at kept row {bad + 2} '
                              f'({names[0]!r})')
    return CsvImu(file, times, array[:, :3] * accel_scale, array[:, 3:] * gyro_scale,
                  dict(zip(roles, names)), units, skipped, skipped_lines, delimiter, decimal)


__all__ = ['CsvImu', 'detect_decimal', 'detect_delimiter', 'read_csv_imu']
