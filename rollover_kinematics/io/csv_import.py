"""Reader of IMU records in CSV: a time column and six channels chosen by name.

- Header: the first non-empty line names the columns. A unit may follow a name in brackets
  or parentheses (`accel_x [g]`, `time (ms)`); a column is chosen by its full header text
  or by its bare name, case-insensitively. A second line holding units instead of numbers
  (`s;g;g;g;deg/s;...`) is taken as a units row.
- Options (`CsvOptions`, one field per command-line flag): the columns (`--time-column`,
  default a column named time, t or timestamp; `--accel-columns X,Y,Z`, `--gyro-columns
  X,Y,Z`, or one column per role with `--channel ROLE=COLUMN`); units given as options
  override the header's (acceleration g or m/s^2; rate deg/s or rad/s; time s, ms, us or ns).
- Several files (`read_csv_files`: a data logger writes each sensor to its own file, with
  its own time column): each chosen column is looked for in every file, and must be in
  exactly one (the error names the column and the files searched). A column may be named
  with its file, `FILE=COLUMN`, FILE the source as given or its file name: in
  `--accel-columns` / `--gyro-columns` a FILE= in front of the list holds for all three
  (`--accel-columns acc.csv=x_g,y_g,z_g`), else each column takes its own
  (`a.csv=x,b.csv=y,b.csv=z`); `--channel accel_x=acc.csv=x_g`. A text whose part before an
  `=` names no source is a column name as it stands. Every file gives the roles it holds
  and its own time column: `--time-column COLUMN` for all of them, `--time-column
  FILE=COLUMN` (repeatable) for one; the same for `--time-unit [FILE=]UNIT`. A file that
  holds none of the chosen columns is an error (nothing is read and left unused).
- Compressed files: gzip (`.csv.gz`, recognised by its magic bytes) is read as its text.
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
import gzip
import io
import re
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import NamedTuple, cast

import numpy as np

from rollover_kinematics.io.axes import (ImportDataError, accel_factor, cli_option,
                                         is_accel_unit, is_rate_unit, normalise_unit,
                                         rate_factor, set_fields, time_factor_ns, TIME_UNITS)
from rollover_kinematics.io.iso_mme import ROLES, decode_text, parse_channels

DELIMITERS = (',', ';', '\t', '|')
UNIT_SUFFIX = re.compile(r'^(.*?)\s*[\[(]\s*([^\])]*?)\s*[\])]\s*$')
NUMBER = re.compile(r'^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$')
NUMBER_ANY_MARK = re.compile(r'^[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?$')
TIME_COLUMN_NAMES = ('time', 't', 'timestamp', 'time_s', 'zeit', 'temps')
INT64_LIMIT = 2**63 - 1


def _three(value: str | Sequence[str] | None, option: str) -> tuple[str, ...] | None:
    if value is None:
        return None
    names = [v.strip() for v in value.split(',')] if isinstance(value, str) else \
        [str(v).strip() for v in value]
    if len(names) != 3 or not all(names):
        raise ImportDataError(f'{option} {value!r}: give three column names X,Y,Z')
    return tuple(names)


def _texts(value: str | Sequence[str] | None, option: str) -> tuple[str, ...]:
    """The texts of a repeatable option (one string or several), stripped, none empty."""
    items = () if value is None else (value,) if isinstance(value, str) else tuple(value)
    texts = tuple(str(item).strip() for item in items)
    if not all(texts):
        raise ImportDataError(f"{option} '': give a name")
    return texts


def _time_units(value: str | Sequence[str] | None) -> tuple[tuple[str | None, str], ...]:
    """(FILE or None, unit) of each --time-unit [FILE=]UNIT, the units checked."""
    units = []
    for text in _texts(value, '--time-unit'):
        file, mark, unit = text.rpartition('=')
        if mark and not (file.strip() and unit.strip()):
            raise ImportDataError(f'--time-unit {text!r}: expected UNIT or FILE=UNIT')
        time_factor_ns(unit.strip(), f'--time-unit {text!r}' if mark else '--time-unit')
        units.append((file.strip() if mark else None, unit.strip()))
    if sum(file is None for file, _ in units) > 1:
        raise ImportDataError(f"--time-unit {', '.join(u for f, u in units if f is None)}: one "
                              f'unit for all sources; name the file of the others: '
                              f'--time-unit FILE=UNIT')
    return tuple(units)


@dataclass(frozen=True)
class CsvOptions:
    """Options of the CSV reader, checked when made (errors name the flag in the metadata).

    `channels` (role -> column) overrides single names of `accel_columns` /
    `gyro_columns`. `time_column` and `time_unit` may be given several times, as
    `FILE=VALUE` for one source (normalised to tuples: `time_unit` of (FILE or None, unit)).
    """

    channels: Mapping[str, str] | Sequence[str] | None = cli_option(
        None, '--channel', 'channel code (ISO-MME) or column (CSV) of a role', action='append',
        metavar='ROLE=NAME')
    time_column: str | Sequence[str] | None = cli_option(
        None, '--time-column', 'CSV time column (default: a column named time, t or timestamp); '
        'FILE=COLUMN for one of several sources; repeatable', action='append',
        metavar='[FILE=]COLUMN')
    accel_columns: str | Sequence[str] | None = cli_option(
        None, '--accel-columns', 'CSV accelerometer columns, in whichever source holds them '
        '(FILE=X,Y,Z: all three in FILE)', metavar='[FILE=]X,Y,Z')
    gyro_columns: str | Sequence[str] | None = cli_option(
        None, '--gyro-columns', 'CSV angular rate columns (as --accel-columns)',
        metavar='[FILE=]X,Y,Z')
    time_unit: str | Sequence[str] | None = cli_option(
        None, '--time-unit', 'CSV time unit: s, ms, us, ns (default: from the header); '
        'FILE=UNIT for one source; repeatable', action='append', metavar='[FILE=]UNIT')
    accel_unit: str | None = cli_option(
        None, '--accel-unit', 'g or m/s^2 (default: from the header)')
    gyro_unit: str | None = cli_option(
        None, '--gyro-unit', 'deg/s or rad/s (default: from the header)')
    delimiter: str | None = cli_option(
        None, '--delimiter', "CSV delimiter (default: detected; '\\t' for tab)")
    decimal: str | None = cli_option(
        None, '--decimal', 'CSV decimal mark (default: detected)', choices=('.', ','))

    def __post_init__(self) -> None:
        channels = parse_channels(self.channels)
        columns = {f'{kind}_columns': _three(getattr(self, f'{kind}_columns'),
                                             f'--{kind}-columns') for kind in ('accel', 'gyro')}
        for flag, unit, factor in (('--accel-unit', self.accel_unit, accel_factor),
                                   ('--gyro-unit', self.gyro_unit, rate_factor)):
            if unit is not None:
                factor(unit, flag)
        delimiter = '\t' if self.delimiter in ('\\t', 'tab') else self.delimiter
        if delimiter is not None and (len(delimiter) != 1 or delimiter in '"\r\n'):
            raise ImportDataError(f"--delimiter {self.delimiter!r}: one character ('\\t' for "
                                  f'tab), not a quote or a line break')
        if self.decimal not in (None, '.', ','):
            raise ImportDataError(f"--decimal must be '.' or ',', got {self.decimal!r}")
        if self.decimal == ',' and delimiter == ',':
            raise ImportDataError("--decimal ',' needs another --delimiter than ','")
        set_fields(self, channels=channels, delimiter=delimiter,
                   time_column=_texts(self.time_column, '--time-column'),
                   time_unit=_time_units(self.time_unit), **columns)


@dataclass
class CsvImu:
    """The chosen columns of one file in SI units, still in the file's axes."""

    file: str
    time_ns: list[int]             # time of each kept row in ns (the column's own origin)
    values: np.ndarray             # (N, len(roles)): m/s^2 (accel), rad/s (gyro)
    roles: tuple[str, ...]         # of ROLES, one per column of values, in ROLES order
    columns: dict[str, str]        # 'time' and each role -> header text
    units: dict[str, str]          # 'time' | 'accel' | 'gyro' (those read) -> unit used
    unit_from: dict[str, str]      # the same -> where the unit came from (flag or header)
    skipped_rows: int              # rows lacking a chosen column
    first_skipped_lines: list[int] = field(default_factory=list)
    delimiter: str = ','
    decimal: str = '.'
    time_from: str = '--time-column'   # or 'found by its name'

    def _kind(self, kind: str) -> np.ndarray:
        return self.values[:, [self.roles.index(f'{kind}_{axis}') for axis in 'xyz']]

    @property
    def accel(self) -> np.ndarray:
        """m/s^2 (N, 3), when the file holds the three accelerometer columns."""
        return self._kind('accel')

    @property
    def gyro(self) -> np.ndarray:
        """rad/s (N, 3), when the file holds the three rate columns."""
        return self._kind('gyro')


@dataclass
class _Table:
    """The cells of a CSV file: header, body rows and the file line of the first body row."""

    file: str
    headers: list[str]
    body: list[list[str]]
    first_line: int               # 1-based file line of body[0]
    delimiter: str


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


def _read_table(path: Path, delimiter: str | None) -> _Table:
    """Decode the file (gunzipped first if it is gzip) and split it into cells (delimiter
    detected from the header)."""
    file = str(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise ImportDataError(f'{file}: cannot read: {error.strerror or error}') from None
    if data[:2] == b'\x1f\x8b':
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as error:
            raise ImportDataError(f'{file}: not a readable gzip file: {error}') from None
    lines = decode_text(data)[0].lstrip('\ufeff').splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip()), None)
    if start is None:
        raise ImportDataError(f'{file}: empty file')
    delimiter = delimiter or detect_delimiter(lines[start])
    reader = csv.reader(io.StringIO('\n'.join(lines[start:])), delimiter=delimiter)
    try:
        rows = list(reader)
    except csv.Error as error:
        raise ImportDataError(f'{file} line {start + reader.line_num}: {error}') from None
    return _Table(file, [h.strip() for h in rows[0]], rows[1:], start + 2, delimiter)


def _match_column(name: str, table: _Table, option: str) -> int | None:
    """Index of the column `name` (full header text, else bare name, any case), or None."""
    wanted = name.strip()
    for pass_ in (lambda h: h == wanted, lambda h: h.lower() == wanted.lower(),
                  lambda h: _split_unit(h)[0].lower() == wanted.lower()):
        matches = [i for i, h in enumerate(table.headers) if pass_(h.strip())]
        if len(matches) == 1:
            return matches[0]
        if len(matches) > 1:
            raise ImportDataError(f'{table.file} line 1: column {name!r} ({option}) occurs '
                                  f'{len(matches)} times')
    return None


def _shown(table: _Table, most: int = 40) -> str:
    return ', '.join(table.headers[:most]) + (' ...' if len(table.headers) > most else '')


def _find_column(name: str, table: _Table, option: str) -> int:
    index = _match_column(name, table, option)
    if index is None:
        raise ImportDataError(f'{table.file} line 1: no column {name!r} ({option}); columns: '
                              f'{_shown(table)}')
    return index


# --------------------------------------------------------------------------- several files
class _Ref(NamedTuple):
    """A chosen column: the source a FILE= prefix names (None: any), its name, its flag."""

    source: int | None
    name: str
    option: str


def names_source(text: str, source: str) -> bool:
    """Does `text` name the source `source`: as given, by its file name or its path?"""
    text = text.strip()
    if text in (source, Path(source).name):
        return True
    try:
        return Path(text).resolve() == Path(source).resolve()
    except (OSError, RuntimeError, ValueError):
        return False


def split_source(text: str, sources: Sequence[str], option: str) -> tuple[int | None, str]:
    """(index of the source a `FILE=` prefix of `text` names, the rest); (None, text) when
    no part of `text` before an `=` names a source."""
    hits = []
    for i in (i for i, char in enumerate(text) if char == '='):
        named = [k for k, source in enumerate(sources) if names_source(text[:i], source)]
        if named:
            hits.append((i, named))
    if not hits:
        return None, text.strip()
    if len(hits) > 1 or len(hits[0][1]) > 1:
        several = sorted({sources[k] for _, ks in hits for k in ks})
        raise ImportDataError(f"{option} {text!r}: names several sources "
                              f"({', '.join(several)}); give the source as on the command line")
    at, (source,) = hits[0]
    rest = text[at + 1:].strip()
    if not rest:
        raise ImportDataError(f'{option} {text!r}: no column after {text[:at]}=')
    return source, rest


def _role_refs(options: CsvOptions, sources: Sequence[str]) -> dict[str, _Ref]:
    """Role -> chosen column; a FILE= in front of an X,Y,Z list holds for all three."""
    refs = {}
    channels: Mapping[str, str] = options.channels      # type: ignore[assignment]
    for kind in ('accel', 'gyro'):
        flag, listed = f'--{kind}-columns', getattr(options, f'{kind}_columns')
        parsed: list[tuple[int | None, str] | None] = (
            [split_source(text, sources, flag) for text in listed] if listed else [None] * 3)
        first = parsed[0]
        if first is not None and first[0] is not None \
                and all(item is not None and item[0] is None for item in parsed[1:]):
            parsed = [(first[0], item[1]) for item in parsed if item is not None]
        for axis, item in zip('xyz', parsed):
            role = f'{kind}_{axis}'
            if role in channels:
                refs[role] = _Ref(*split_source(channels[role], sources, '--channel'),
                                  '--channel')
            elif item is not None:
                refs[role] = _Ref(*item, flag)
    if len(refs) < len(ROLES):
        raise ImportDataError(f"{', '.join(sources)}: name the CSV columns with --accel-columns "
                              f'X,Y,Z and --gyro-columns X,Y,Z (or --channel ROLE=COLUMN)')
    return {role: refs[role] for role in ROLES}


def _locate(role: str, ref: _Ref, tables: Sequence[_Table]) -> tuple[int, int]:
    """(file, column) of a chosen column: it must be in exactly one of the files searched."""
    searched = [ref.source] if ref.source is not None else list(range(len(tables)))
    hits = [(k, column) for k in searched
            for column in [_match_column(ref.name, tables[k], ref.option)] if column is not None]
    if len(hits) == 1:
        return hits[0]
    if not hits and len(searched) == 1:
        _find_column(ref.name, tables[searched[0]], ref.option)
    if not hits:
        raise ImportDataError(
            f"no column {ref.name!r} ({ref.option}, {role}) in any of "
            f"{', '.join(tables[k].file for k in searched)}; columns: "
            + '; '.join(f'{tables[k].file}: {_shown(tables[k], 12)}' for k in searched))
    hint = (f'--channel {role}=FILE={ref.name}' if ref.option == '--channel'
            else f'{ref.option} FILE=X,Y,Z')
    raise ImportDataError(f"column {ref.name!r} ({ref.option}, {role}) is in several sources: "
                          f"{', '.join(tables[k].file for k, _ in hits)}; name its file: {hint}")


def _time_choices(options: CsvOptions, sources: Sequence[str]
                  ) -> tuple[list[str | None], list[str | None]]:
    """The time column and the time unit given for each source (None: not given)."""
    columns: list[str | None] = [None] * len(sources)
    units: list[str | None] = [None] * len(sources)
    shared = None
    given_units = cast('tuple[tuple[str | None, str], ...]', options.time_unit)
    for text in cast('tuple[str, ...]', options.time_column):
        k, name = split_source(text, sources, '--time-column')
        if k is None and shared is not None:
            raise ImportDataError(f'--time-column {shared!r} and {name!r}: one column for all '
                                  f'sources; name the file of the others: --time-column '
                                  f'FILE=COLUMN')
        if k is not None and columns[k] is not None:
            raise ImportDataError(f'--time-column {text!r}: a second time column for '
                                  f'{sources[k]}')
        if k is None:
            shared = name
        else:
            columns[k] = name
    shared_unit = next((unit for file, unit in given_units if file is None), None)
    for file, unit in given_units:
        if file is None:
            continue
        named = [k for k, source in enumerate(sources) if names_source(file, source)]
        if len(named) != 1:
            raise ImportDataError(f"--time-unit {file}={unit}: {file!r} names "
                                  f"{'several' if named else 'none'} of the sources "
                                  f"({', '.join(sources)})")
        if units[named[0]] is not None:
            raise ImportDataError(f'--time-unit {file}={unit}: a second time unit for '
                                  f'{sources[named[0]]}')
        units[named[0]] = unit
    return ([column or shared for column in columns],
            [unit or shared_unit for unit in units])


def _time_column(table: _Table, given: str | None) -> tuple[int, str]:
    """(index, where it came from) of the time column: the one given, else by its name."""
    if given is not None:
        return _find_column(given, table, '--time-column'), '--time-column'
    found = next((i for i, name in enumerate(table.headers)
                  if _split_unit(name)[0].lower() in TIME_COLUMN_NAMES), None)
    if found is None:
        raise ImportDataError(f"{table.file} line 1: no time column among "
                              f"{', '.join(table.headers[:20])}; give --time-column")
    return found, 'found by its name'


def _take_units_row(table: _Table, index: list[int], units: list[str | None]) -> list:
    """Units of the chosen columns; a units row (units instead of numbers in the chosen
    cells of the first body row) is taken from the table."""
    if not table.body or any(c >= len(table.body[0]) for c in index):
        return units
    cells = [table.body[0][c].strip() for c in index]
    if any(NUMBER_ANY_MARK.match(c) for c in cells) or not any(
            is_accel_unit(c) or is_rate_unit(c) or normalise_unit(c) in TIME_UNITS
            for c in cells if c):
        return units
    table.body = table.body[1:]
    table.first_line += 1
    return [c or u for c, u in zip(cells, units)]


def _units(header_units: list[str | None], roles: Sequence[str], given: dict[str, str | None],
           file: str, from_row: bool) -> tuple[dict[str, str], dict[str, str]]:
    """({'time' | 'accel' | 'gyro' read: unit}, {the same: where it came from}): the option's
    unit, else the header's (`header_units`: time first, then one per role)."""
    units, origins = {}, {}
    for kind in ('time', 'accel', 'gyro'):
        columns = [0] if kind == 'time' else [1 + i for i, role in enumerate(roles)
                                              if role.startswith(kind)]
        if not columns:
            continue
        found = {unit for i in columns if (unit := header_units[i])}
        if not given[kind] and len(found) > 1:
            raise ImportDataError(f'{file} line 1: {kind} columns have different units '
                                  f"({', '.join(sorted(found))}); give --{kind}-unit")
        if not given[kind] and not found:
            raise ImportDataError(f'{file}: no unit for the {kind} columns in the header; give '
                                  f'--{kind}-unit')
        units[kind] = given[kind] or found.pop()
        origins[kind] = (f'--{kind}-unit' if given[kind] else
                         'the units row' if from_row else 'the header')
    return units, origins


def _decimal_ns(text: str, factor_ns: int) -> int:
    """Exact ns from a decimal time text; InvalidOperation unless finite and in int64."""
    value = Decimal(text) * factor_ns
    if not value.is_finite() or abs(value) > INT64_LIMIT:
        raise InvalidOperation(text)
    return int(value.to_integral_value())


def _parse_rows(table: _Table, index: list[int], decimal: str, time_ns_per_unit: int
                ) -> tuple[list[int], list[list[float]], int, list[int]]:
    """(time ns, values, rows skipped, first five skipped lines) of the rows holding every
    chosen column as a number; a time that is a number but not an exact one is an error."""
    times: list[int] = []
    values: list[list[float]] = []
    skipped = 0
    skipped_lines: list[int] = []
    width = max(index) + 1
    for number, row in enumerate(table.body):
        if not row or not any(cell.strip() for cell in row):
            continue
        cells = [row[c].strip() for c in index] if len(row) >= width else None
        if cells is not None and decimal == ',':
            cells = [c.replace('.', '').replace(',', '.') if ',' in c else c for c in cells]
        if cells is None or not all(NUMBER.match(c) for c in cells):
            skipped += 1
            if len(skipped_lines) < 5:
                skipped_lines.append(table.first_line + number)
            continue
        try:
            times.append(_decimal_ns(cells[0], time_ns_per_unit))
        except InvalidOperation:
            raise ImportDataError(f'{table.file} line {table.first_line + number}: time '
                                  f'{cells[0]!r} is not a number') from None
        values.append([float(c) for c in cells[1:]])
    return times, values, skipped, skipped_lines


def _checked(times: list[int], values: list[list[float]], names: list[str], skipped: int,
             file: str) -> np.ndarray:
    """The kept values as an array: at least two rows, finite, increasing time."""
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
    return array


def _read_file(table: _Table, roles: dict[str, int], time_column: str | None,
               time_unit: str | None, options: CsvOptions) -> CsvImu:
    """The time column and the chosen columns (role -> column index) of one file."""
    file = table.file
    time_index, time_from = _time_column(table, time_column)
    chosen = [role for role in ROLES if role in roles]
    index = [time_index] + [roles[role] for role in chosen]
    names = [table.headers[i] for i in index]
    first_line = table.first_line
    header_units = _take_units_row(table, index, [_split_unit(name)[1] for name in names])
    decimal = options.decimal or detect_decimal(table.body, table.delimiter)
    if decimal == ',' and table.delimiter == ',':
        raise ImportDataError(f"{file}: decimal ',' needs another delimiter than ','")
    units, origins = _units(header_units, chosen, {'time': time_unit, 'accel': options.accel_unit,
                                                   'gyro': options.gyro_unit},
                            file, table.first_line != first_line)
    time_ns_per_unit = time_factor_ns(units['time'], f'{file}: time column {names[0]!r}')
    scale = {kind: factor(units[kind], f'{file}: {what} columns') for kind, factor, what in
             (('accel', accel_factor, 'accelerometer'), ('gyro', rate_factor, 'rate'))
             if kind in units}
    times, values, skipped, skipped_lines = _parse_rows(table, index, decimal, time_ns_per_unit)
    array = _checked(times, values, names, skipped, file)
    array *= np.array([scale[role.split('_')[0]] for role in chosen])
    return CsvImu(file, times, array, tuple(chosen), dict(zip(('time', *chosen), names)), units,
                  origins, skipped, skipped_lines, table.delimiter, decimal, time_from)


def read_csv_files(paths: Sequence[Path | str], options: CsvOptions | None = None
                   ) -> list[CsvImu]:
    """Read the chosen columns from several CSV files (each in exactly one of them), and
    each file's own time column (see the module doc); one CsvImu per file, in order."""
    options = options or CsvOptions()
    sources = [str(path) for path in paths]
    tables = [_read_table(Path(path), options.delimiter) for path in paths]
    located = {role: _locate(role, ref, tables)
               for role, ref in _role_refs(options, sources).items()}
    held: list[dict[str, int]] = [{} for _ in tables]
    for role, (k, column) in located.items():
        held[k][role] = column
    for k, roles in enumerate(held):
        if not roles:
            taken = ', '.join(f'{role} from {tables[j].file}' for role, (j, _) in located.items())
            raise ImportDataError(f'{sources[k]}: holds none of the chosen columns ({taken}); '
                                  f'leave it out of the sources')
    time_columns, time_units = _time_choices(options, sources)
    return [_read_file(table, roles, column, unit, options)
            for table, roles, column, unit in zip(tables, held, time_columns, time_units)]


def read_csv_imu(path: Path | str, options: CsvOptions | None = None) -> CsvImu:
    """Read the time column and the accelerometer and rate columns of one CSV file."""
    return read_csv_files([path], options)[0]


__all__ = ['CsvImu', 'CsvOptions', 'detect_decimal', 'detect_delimiter', 'names_source',
           'read_csv_files', 'read_csv_imu', 'split_source']
