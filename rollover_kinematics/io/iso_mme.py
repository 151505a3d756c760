"""Reader of ISO/TS 13499 (ISO-MME) test data: the CG accelerometer and angular-rate channels.

A test is a directory (or a .zip of one) holding `<test>.mme` (test information),
`Channel/<test>.chn` (the channel list: `Name of channel 001 :10VEHCCG0000ACXA / name`) and
one file per channel, `Channel/<test>.001`, ... Every file is text: header lines
`Name   :value`, and in channel files then one sample per line (`NOVALUE` = missing).
Header fields read here: Channel code, Unit, Sampling interval (s), Time of first sample (s,
relative to the test's time zero T0; negative for pre-trigger data), Number of samples,
Reference channel (only `implicit` time is supported), Name of the channel, Direction,
Channel frequency class, Data status.

Encodings: files carry no declaration; a byte-order mark is honoured, then UTF-8 is tried
(it validates itself), then Windows-1252 (a superset of the printable ISO-8859-1), then
ISO-8859-1 (which decodes any byte).

Channel codes (16 characters): [0] test object, [1] position, [2:6] main location (VEHC
vehicle), [6:8] fine location 1 (CG), [8:12] fine locations 2 and 3, [12:14] physical
dimension (AC acceleration, AV angular velocity), [14] direction (X, Y, Z), [15] filter
class (0 unfiltered, A CFC 1000, B 600, C 180, D 60). Which channels are the CG
accelerometers and rates, their units and sampling: io/iso_mme_imu.py.

A channel list whose 'Number of channels' or list of names disagrees with the channel
files in Channel/ is read all the same, with a warning naming both counts
(`MmeTest.warnings`). The importer's options for this format: `MmeOptions` (--channel).

Only numpy and the standard library (zipfile) are used; the PyPI package pyisomme reads the
same format and the tests check this reader against it.
"""
from __future__ import annotations

import math
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from collections.abc import Mapping, Sequence

import numpy as np

from rollover_kinematics.io.axes import ImportDataError, cli_option, set_fields
from rollover_kinematics.io.raw_imu import ROLES

HEADER_LINE = re.compile(r'\s*([^:]*[^:\s])\s*:(.*)')
NOVALUE = 'NOVALUE'


def parse_channels(items: Sequence[str] | Mapping[str, str] | None,
                   option: str = '--channel') -> dict[str, str]:
    """Role -> name from 'ROLE=NAME' strings (or a mapping), roles checked against ROLES."""
    pairs = [(f'{role}={name}', str(role), str(name)) for role, name in items.items()] \
        if isinstance(items, Mapping) else [(item, *item.partition('=')[::2])
                                            for item in map(str, items or ())]
    mapping = {}
    for shown, role, name in pairs:
        role, name = role.strip().lower(), name.strip()
        if not name:
            raise ImportDataError(f'{option} {shown!r}: expected ROLE=NAME, roles '
                                  f"{', '.join(ROLES)}")
        if role not in ROLES:
            raise ImportDataError(f"{option} {shown!r}: unknown role {role!r}; roles are "
                                  f"{', '.join(ROLES)}")
        mapping[role] = name
    return mapping


@dataclass(frozen=True)
class MmeOptions:
    """Options of the ISO-MME reader (the flag of each field in its metadata)."""

    channels: Mapping[str, str] | Sequence[str] | None = cli_option(
        None, '--channel', f"channel code (ISO-MME) or column (CSV: [FILE=]COLUMN) of a role "
        f"({', '.join(ROLES)}); repeatable; ISO-MME default: the CG AC and AV channels by code",
        action='append', metavar='ROLE=NAME')

    def __post_init__(self) -> None:
        set_fields(self, channels=parse_channels(self.channels))


def decode_text(data: bytes) -> tuple[str, str]:
    """(text, encoding) of an ISO-MME file: BOM, else UTF-8, else cp1252, else latin-1."""
    if data.startswith((b'\xff\xfe', b'\xfe\xff')):
        return data.decode('utf-16'), 'utf-16'
    if data.startswith(b'\xef\xbb\xbf'):
        return data[3:].decode('utf-8', errors='replace'), 'utf-8-sig'
    for codec in ('utf-8', 'cp1252'):
        try:
            return data.decode(codec), codec
        except UnicodeDecodeError:
            continue
    return data.decode('iso-8859-1'), 'iso-8859-1'


def split_lines(text: str) -> list[str]:
    """Lines split on CR/LF only (not on U+0085 and the other str.splitlines breaks)."""
    return text.replace('\r\n', '\n').replace('\r', '\n').split('\n')


@dataclass
class Header:
    """Header fields of one file, with the line (1-based) each came from."""

    file: str
    fields: dict[str, str] = field(default_factory=dict)
    lines: dict[str, int] = field(default_factory=dict)
    end_line: int = 0         # index (0-based) of the first line after the header

    def get(self, name: str, default: str | None = None) -> str | None:
        value = self.fields.get(name.lower())
        if value is None or value.strip().upper() == NOVALUE or not value.strip():
            return default
        return value.strip()

    def where(self, name: str) -> str:
        line = self.lines.get(name.lower())
        return f'{self.file} line {line}: {name!r}' if line else f'{self.file}: {name!r}'

    def require(self, name: str) -> str:
        value = self.get(name)
        if value is None:
            raise ImportDataError(f'{self.file}: header field {name!r} is missing')
        return value

    def number(self, name: str, default: float | None = None) -> float:
        value = self.get(name)
        if value is None:
            if default is not None:
                return default
            raise ImportDataError(f'{self.file}: header field {name!r} is missing')
        number = _to_float(value)
        if number is None or not math.isfinite(number):
            raise ImportDataError(f'{self.where(name)}: not a number: {value!r}')
        return number

    def integer(self, name: str) -> int:
        value = self.require(name)
        try:
            return int(value)
        except ValueError:
            number = _to_float(value)
            if number is None or number != int(number):
                raise ImportDataError(f'{self.where(name)}: not an integer: {value!r}') from None
            return int(number)


def _to_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        try:
            return float(text.replace(',', '.'))
        except ValueError:
            return None


def parse_header(lines: list[str], file: str, whole_file: bool = False) -> Header:
    """`Name :value` lines up to the first line that is not one (or to the end)."""
    header = Header(file)
    for index, line in enumerate(lines):
        if not line.strip():
            continue
        match = HEADER_LINE.fullmatch(line)
        if match is None:
            if whole_file:
                raise ImportDataError(f'{file} line {index + 1}: not a "Name :value" line: '
                                      f'{line.strip()[:60]!r}')
            header.end_line = index
            return header
        key = match.group(1).strip().lower()
        if key not in header.fields:       # first occurrence wins (comments may repeat)
            header.fields[key] = match.group(2)
            header.lines[key] = index + 1
    header.end_line = len(lines)
    return header


@dataclass
class MmeChannel:
    """One channel file: header and samples (NaN where NOVALUE)."""

    number: str
    code: str
    header: Header
    values: np.ndarray
    encoding: str

    @property
    def file(self) -> str:
        return self.header.file

    @property
    def unit(self) -> str:
        return self.header.require('Unit')

    @property
    def interval_s(self) -> float:
        return self.header.number('Sampling interval')

    @property
    def first_time_s(self) -> float:
        return self.header.number('Time of first sample', 0.0)

    @property
    def name(self) -> str:
        return self.header.get('Name of the channel', '') or ''


class _Source:
    """Files of a test directory or of a zip archive, by POSIX member name."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._zip: zipfile.ZipFile | None
        if zipfile.is_zipfile(path) if path.is_file() else False:
            self._zip = zipfile.ZipFile(path)
            self.names = [n for n in self._zip.namelist() if not n.endswith('/')]
        else:
            self._zip = None
            self.names = sorted(p.relative_to(path).as_posix() for p in path.rglob('*')
                                if p.is_file())

    @property
    def is_zip(self) -> bool:
        return self._zip is not None

    def read(self, name: str) -> bytes:
        if self._zip is not None:
            return self._zip.read(name)
        return (self.path / name).read_bytes()

    def display(self, name: str) -> str:
        return f'{self.path}:{name}' if self._zip is not None else str(self.path / name)

    def find(self, name: PurePosixPath) -> str | None:
        wanted = name.as_posix().casefold()
        for candidate in self.names:
            if candidate.casefold() == wanted:
                return candidate
        return None

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()


@dataclass
class MmeTest:
    """An ISO-MME test: test information and the channel list (channels read on demand)."""

    path: Path
    test_number: str
    info: Header
    channel_list: dict[str, tuple[str, str]]   # number -> (code, name) from the .chn
    _source: _Source
    _root: PurePosixPath
    _cache: dict[str, MmeChannel] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)   # channel counts that disagree
    chn_file: str | None = None                          # the channel list read, if any

    def files_read(self, channels: Sequence[MmeChannel] = ()) -> list[str]:
        """Files on disk that were read: the zip archive, or the .mme, the .chn and the
        files of `channels`."""
        if self._source.is_zip:
            return [str(self.path)]
        return [self.info.file, *([self.chn_file] if self.chn_file else []),
                *(channel.file for channel in channels)]

    @property
    def codes(self) -> list[str]:
        return [code for code, _ in self.channel_list.values()]

    def number_of(self, code: str) -> str:
        matches = [n for n, (c, _) in self.channel_list.items() if c.upper() == code.upper()]
        if not matches:
            raise ImportDataError(f'{self.path}: no channel {code!r} in the channel list '
                                  f'({len(self.channel_list)} channels)')
        if len(matches) > 1:
            raise ImportDataError(f'{self.path}: channel code {code!r} occurs '
                                  f"{len(matches)} times (files {', '.join(matches)})")
        return matches[0]

    def channel(self, code: str) -> MmeChannel:
        number = self.number_of(code)
        if number not in self._cache:
            self._cache[number] = self._read_channel(number, code)
        return self._cache[number]

    def _read_channel(self, number: str, code: str) -> MmeChannel:
        member = self._source.find(self._root / 'Channel' / f'{self.test_number}.{number}')
        if member is None:
            raise ImportDataError(f'{self.path}: channel {code} (number {number}): file '
                                  f'Channel/{self.test_number}.{number} not found')
        file = self._source.display(member)
        text, encoding = decode_text(self._source.read(member))
        return parse_channel_text(text, file, number, code, encoding)

    def close(self) -> None:
        self._source.close()


def parse_channel_text(text: str, file: str, number: str = '', expected_code: str | None = None,
                       encoding: str = 'utf-8') -> MmeChannel:
    """Header and samples of one channel file's text."""
    lines = split_lines(text)
    header = parse_header(lines, file)
    code = header.require('Channel code')
    if expected_code is not None and code.upper() != expected_code.upper():
        raise ImportDataError(f"{header.where('Channel code')}: {code!r}, but the channel list "
                              f'names this file {expected_code!r}')
    reference = (header.get('Reference channel', 'implicit') or 'implicit').lower()
    if reference != 'implicit':
        raise ImportDataError(f"{header.where('Reference channel')}: {reference!r} time "
                              f'(a separate time channel) is not supported, only implicit')
    count = header.integer('Number of samples')
    values = []
    for index in range(header.end_line, len(lines)):
        item = lines[index].strip()
        if not item:
            continue
        if item.upper() == NOVALUE:
            values.append(math.nan)
            continue
        number_value = _to_float(item)
        if number_value is None:
            raise ImportDataError(f'{file} line {index + 1}: channel {code}: not a sample value: '
                                  f'{item[:60]!r}')
        values.append(number_value)
    if len(values) != count:
        raise ImportDataError(f"{header.where('Number of samples')}: channel {code}: the header "
                              f'says {count} samples, the file holds {len(values)}')
    interval = header.number('Sampling interval')
    if not interval > 0:
        raise ImportDataError(f"{header.where('Sampling interval')}: must be positive, got "
                              f'{interval!r}')
    return MmeChannel(number, code, header, np.asarray(values, dtype=float), encoding)


def _locate_mme(path: Path) -> tuple[Path, _Source, str]:
    """(source root, source, .mme member) for a directory, zip, .mme, .chn or channel file."""
    if not path.exists():
        raise ImportDataError(f'{path}: no such file or directory')
    if path.is_file() and not zipfile.is_zipfile(path):
        suffix = path.suffix.lower()
        if suffix == '.mme':
            root = path.parent
        elif suffix == '.chn' or re.fullmatch(r'\.\d+', suffix):
            root = path.parent.parent
        else:
            raise ImportDataError(f'{path}: not an ISO-MME test (a directory, .zip, .mme, .chn '
                                  f'or channel file)')
        path = root
    source = _Source(path)
    mmes = [n for n in source.names if n.lower().endswith('.mme')]
    if not mmes:
        source.close()
        raise ImportDataError(f'{path}: no .mme file (not an ISO-MME test)')
    if len(mmes) > 1:
        source.close()
        raise ImportDataError(f"{path}: several .mme files ({', '.join(mmes)}): give one of them")
    return path, source, mmes[0]


def read_iso_mme(path: Path | str) -> MmeTest:
    """Open an ISO-MME test (directory, .zip, or its .mme / .chn / channel file)."""
    path, source, mme_name = _locate_mme(Path(path))
    mme = PurePosixPath(mme_name)
    root, test_number = mme.parent, mme.stem
    info_text, _ = decode_text(source.read(mme_name))
    info = parse_header(split_lines(info_text), source.display(mme_name), whole_file=False)
    chn = source.find(root / 'Channel' / f'{test_number}.chn')
    if chn is None:
        others = [n for n in source.names if n.lower().endswith('.chn')
                  and PurePosixPath(n).parent == root / 'Channel']
        chn = others[0] if len(others) == 1 else None
    channels: dict[str, tuple[str, str]] = {}
    if chn is not None:
        chn_text, _ = decode_text(source.read(chn))
        chn_header = parse_header(split_lines(chn_text), source.display(chn), whole_file=True)
        for key, value in chn_header.fields.items():
            match = re.fullmatch(r'name of channel\s+(\d+)', key)
            if match is None:
                continue
            code = value.strip().split('/')[0].strip().split()
            if not code:
                raise ImportDataError(f'{chn_header.file} line {chn_header.lines[key]}: '
                                      f'{key!r} names no channel code')
            name = value.split('/', 1)[1].strip() if '/' in value else ''
            channels[match.group(1)] = (code[0], name)
    else:   # no channel list: take the codes from the channel files' headers
        pattern = re.compile(re.escape(f'{test_number}.') + r'(\d+)', re.IGNORECASE)
        for member in source.names:
            member_path = PurePosixPath(member)
            match = pattern.fullmatch(member_path.name)
            if member_path.parent != root / 'Channel' or match is None:
                continue
            text, _ = decode_text(source.read(member))
            header = parse_header(split_lines(text)[:200], source.display(member))
            channels[match.group(1)] = (header.require('Channel code'),
                                        header.get('Name of the channel', '') or '')
    if not channels:
        source.close()
        raise ImportDataError(f'{path}: test {test_number} lists no channels')
    test = MmeTest(path, test_number, info, channels, source, root,
                   chn_file=None if chn is None else source.display(chn))
    if chn is not None:
        test.warnings += _count_warnings(source, chn, chn_header, root, test_number, channels)
    return test


def _count_warnings(source: _Source, chn: str, chn_header: Header, root: PurePosixPath,
                    test_number: str, channels: dict[str, tuple[str, str]]) -> list[str]:
    """Channel counts of the .chn ('Number of channels', the names it lists) against the
    channel files in Channel/ that do not agree (warnings: the test is still read)."""
    pattern = re.compile(re.escape(f'{test_number}.') + r'\d+', re.IGNORECASE)
    files = [n for n in source.names if PurePosixPath(n).parent == root / 'Channel'
             and pattern.fullmatch(PurePosixPath(n).name)]
    where, warnings = source.display(chn), []
    declared = chn_header.get('Number of channels')
    if declared is not None and not (declared.isdigit() and int(declared) == len(channels)):
        warnings.append(f"{chn_header.where('Number of channels')}: {declared}, but the "
                        f'channel list names {len(channels)} channels')
    if len(files) != len(channels):
        warnings.append(f'{where}: the channel list names {len(channels)} channels, but '
                        f'Channel/ holds {len(files)} channel files ({test_number}.NNN)')
    return warnings


__all__ = ['NOVALUE', 'ROLES', 'Header', 'MmeChannel', 'MmeOptions', 'MmeTest', 'decode_text',
           'parse_channel_text', 'parse_channels', 'parse_header', 'read_iso_mme', 'split_lines']
