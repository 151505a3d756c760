"""Writers of ISO-MME test directories and CSV files for the import tests, and stamps as an
enDAQ logger writes them (`endaq_stamps`).

The simulated dolly rollover (REP-103, SI) is written as a crash lab would: SAE J211 axes
(x forward, y right, z down: y and z negated), accelerations in g, rates in deg/s, with
`digits` significant digits (12 by default: a relative rounding of 5e-13, far below the
1e-6 deg / 1e-6 m tolerances of the round trip).
"""
from __future__ import annotations

import math
import zipfile
from pathlib import Path
from collections.abc import Sequence

import numpy as np

G = 9.80665
J211 = np.array([1.0, -1.0, -1.0])
CODES = {'accel_x': '10VEHCCG0000ACX0', 'accel_y': '10VEHCCG0000ACY0',
         'accel_z': '10VEHCCG0000ACZ0', 'gyro_x': '10VEHCCG0000AVX0',
         'gyro_y': '10VEHCCG0000AVY0', 'gyro_z': '10VEHCCG0000AVZ0'}
NAMES = {'accel_x': 'Vehicle CG acceleration X', 'accel_y': 'Vehicle CG acceleration Y',
         'accel_z': 'Vehicle CG acceleration Z', 'gyro_x': 'Vehicle CG angular velocity X',
         'gyro_y': 'Vehicle CG angular velocity Y', 'gyro_z': 'Vehicle CG angular velocity Z'}


def header_lines(fields: Sequence[tuple[str, object]]) -> list[str]:
    return [f'{name:<28}:{value}' for name, value in fields]


def channel_text(code: str, name: str, unit: str, values: np.ndarray, interval_s: float,
                 first_time_s: float = 0.0, digits: int = 12, count: int | None = None,
                 extra: Sequence[tuple[str, object]] = ()) -> str:
    fields = [('Data format edition number', '1.6'), ('Name of the channel', name),
              ('Laboratory channel code', 'NOVALUE'), ('Customer channel code', 'NOVALUE'),
              ('Channel code', code), ('Location', code[6:8]), ('Direction', code[14]),
              ('Channel frequency class', 'NOVALUE'), ('Unit', unit),
              ('Reference system', 'Vehicle'), ('Transducer type', 'NOVALUE'),
              ('Pre-filter type', 'NOVALUE'), ('Channel amplitude class', 'NOVALUE'),
              ('Sampling interval', repr(float(interval_s))),
              ('Bit resolution', 'NOVALUE'),
              ('Time of first sample', repr(float(first_time_s))),
              ('Number of samples', len(values) if count is None else count),
              ('Reference channel', 'implicit'), ('Data source', 'simulation'),
              ('Data status', 'ok'), *extra]
    samples = ['NOVALUE' if not math.isfinite(v) else f'{v:.{digits}g}' for v in values]
    return '\n'.join(header_lines(fields) + samples) + '\n'


def write_iso_mme(directory: Path, test_number: str, channels: dict[str, dict],
                  comment: str = 'simulated test', encoding: str = 'ascii',
                  chn: bool = True) -> Path:
    """Write `<directory>/<test>.mme`, `Channel/<test>.chn`, `Channel/<test>.001` ...

    `channels`: code -> dict(name, unit, values, interval_s, first_time_s, digits, count).
    """
    directory = Path(directory)
    (directory / 'Channel').mkdir(parents=True, exist_ok=True)
    mme = header_lines([('Data format edition number', '1.6'),
                        ('Laboratory name', 'Import test laboratory'),
                        ('Laboratory test ref. number', test_number),
                        ('Title', 'Simulated SAE J2114 dolly rollover'),
                        ('Comments', comment), ('Date of the test', '2026-01-01'),
                        ('Type of the test', 'Rollover'), ('Subtype of the test', 'J2114'),
                        ('Number of test objects', 1)])
    (directory / f'{test_number}.mme').write_bytes(('\r\n'.join(mme) + '\r\n').encode(encoding))
    listing = [('Instrumentation standard', 'ISO 6487'), ('Number of channels', len(channels))]
    for number, (code, spec) in enumerate(channels.items(), 1):
        listing.append((f'Name of channel {number:03d}', f"{code} / {spec.get('name', '')}"))
        text = channel_text(code, spec.get('name', ''), spec['unit'], spec['values'],
                            spec['interval_s'], spec.get('first_time_s', 0.0),
                            spec.get('digits', 12), spec.get('count'),
                            spec.get('extra', ()))
        (directory / 'Channel' / f'{test_number}.{number:03d}').write_bytes(
            text.encode(encoding))
    if chn:
        (directory / 'Channel' / f'{test_number}.chn').write_bytes(
            ('\n'.join(header_lines(listing)) + '\n').encode(encoding))
    return directory


def dolly_channels(sim, first_time_s: float = 0.0, digits: int = 12,
                   accel_unit: str = 'g', gyro_unit: str = 'deg/s') -> dict[str, dict]:
    """The six CG channels of a simulated test in J211 axes (g and deg/s by default)."""
    interval = float(sim.t[1] - sim.t[0])
    accel = sim.accel_body * J211 / (G if accel_unit == 'g' else 1.0)
    gyro = sim.gyro_body * J211 * (180.0 / math.pi if gyro_unit == 'deg/s' else 1.0)
    channels = {}
    for k, axis in enumerate('xyz'):
        channels[CODES[f'accel_{axis}']] = dict(name=NAMES[f'accel_{axis}'], unit=accel_unit,
                                                values=accel[:, k], interval_s=interval,
                                                first_time_s=first_time_s, digits=digits)
    for k, axis in enumerate('xyz'):
        channels[CODES[f'gyro_{axis}']] = dict(name=NAMES[f'gyro_{axis}'], unit=gyro_unit,
                                               values=gyro[:, k], interval_s=interval,
                                               first_time_s=first_time_s, digits=digits)
    return channels


def zip_directory(directory: Path, archive: Path, prefix: str | None = None) -> Path:
    """Zip a test directory (members under `prefix/`, the directory's name by default)."""
    directory = Path(directory)
    prefix = directory.name if prefix is None else prefix
    with zipfile.ZipFile(archive, 'w', zipfile.ZIP_DEFLATED) as out:
        for path in sorted(directory.rglob('*')):
            if path.is_file():
                name = path.relative_to(directory).as_posix()
                out.write(path, f'{prefix}/{name}' if prefix else name)
    return archive


def write_csv(path: Path, columns: dict[str, Sequence], delimiter: str = ',',
              decimal: str = '.', digits: int = 12, units_row: Sequence[str] | None = None,
              encoding: str = 'utf-8') -> Path:
    """Write columns (header -> values; None or NaN cells written empty)."""
    names = list(columns)
    length = len(next(iter(columns.values())))

    def cell(value) -> str:
        if isinstance(value, str):
            return value
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return ''
        if isinstance(value, (int, np.integer)):
            return str(int(value))
        text = f'{float(value):.{digits}g}'
        return text.replace('.', ',') if decimal == ',' else text

    lines = [delimiter.join(names)]
    if units_row is not None:
        lines.append(delimiter.join(units_row))
    for i in range(length):
        lines.append(delimiter.join(cell(columns[n][i]) for n in names))
    Path(path).write_bytes(('\n'.join(lines) + '\n').encode(encoding))
    return Path(path)


def dolly_csv_columns(sim, time_unit: str = 's') -> dict[str, np.ndarray]:
    """Time and the six CG channels in J211 axes, g and deg/s, units in the headers."""
    scale = {'s': 1.0, 'ms': 1e3, 'us': 1e6}[time_unit]
    accel = sim.accel_body * J211 / G
    gyro = np.degrees(sim.gyro_body * J211)
    return {f'time [{time_unit}]': sim.t * scale,
            'ax [g]': accel[:, 0], 'ay [g]': accel[:, 1], 'az [g]': accel[:, 2],
            'wx [deg/s]': gyro[:, 0], 'wy [deg/s]': gyro[:, 1], 'wz [deg/s]': gyro[:, 2]}


BASE_NS = 2_000_000_000          # device time 2 s at the first accelerometer sample (ns)
JUMPS_NS = (-20_000, 12_000)     # enDAQ: a 50 us step is now and then 30 or 62 us long


def endaq_instants_ns(rate_hz, duration_s, seed, start_ns=0, fraction=1.5e-4, min_jumps=4,
                      clock_ppm=25.0):
    """The sample instants (float ns from BASE_NS) of `endaq_stamps`, before printing."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    period_ns = 1e9 / rate_hz * (1.0 + clock_ppm * 1e-6)
    jumps = np.zeros(n + 1)
    where = rng.choice(np.arange(1, n + 1), max(min_jumps, round(fraction * n)), replace=False)
    jumps[where] = rng.choice(JUMPS_NS, where.size)
    return start_ns + np.arange(n + 1) * period_ns + np.cumsum(jumps)


def endaq_stamps(rate_hz, duration_s, seed, start_ns=0, fraction=1.5e-4, min_jumps=4,
                 clock_ppm=25.0):
    """Stamps as an enDAQ logger writes them: a clock `clock_ppm` slow, printed to 1 us
    (steps of 49, 50 or 51 us at 20 kHz), and a fraction of the steps shortened by 20 us or
    lengthened by 12 us (at least `min_jumps` of them)."""
    exact = endaq_instants_ns(rate_hz, duration_s, seed, start_ns, fraction, min_jumps,
                              clock_ppm)
    return BASE_NS + (np.round(exact / 1000) * 1000).astype(np.int64)
