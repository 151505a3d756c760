"""`rollover-kinematics import`: crash-test data (ISO-MME, CSV) as an IMU bag (io/importer.py).

The options are the fields of the importer's option records (`ImportOptions` and one record
per format in `io.importer.FORMATS`): each field's metadata names its flag, so a new format's
options appear here without a change. A flag shared by two formats (--channel) is added once.
Several sources (CSV files of one logger run) are given one after another: `import SRC
[SRC ...] -o BAG`. The bag carries the provenance record (io/provenance.py): the options,
the sources and their SHA-256, the import's description and T0.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from rollover_kinematics.io import importer
from rollover_kinematics.io.fsutil import check_output
from rollover_kinematics.io.importer import ImportOptions, format_result, import_imu
from rollover_kinematics.io.mcap_writer import write_rosbag2_mcap
from rollover_kinematics.io.outputs import imu_topic, offered_qos
from rollover_kinematics.io.provenance import METADATA_NAME, import_record


def record_types() -> tuple[type, ...]:
    """ImportOptions and the option record of every format in io.importer.FORMATS."""
    return (ImportOptions, *dict.fromkeys(spec.options for spec in importer.FORMATS.values()))


def option_records(args: argparse.Namespace) -> list[Any]:
    """The option records from the parsed arguments (flags not given keep the defaults)."""
    records = []
    for record in record_types():
        given = {item.name: getattr(args, item.name) for item in dataclasses.fields(record)
                 if getattr(args, item.name, None) is not None}
        records.append(record(**given))
    return records


def run(args: argparse.Namespace) -> int:
    check_output(args.output, args.sources, args.force)
    records = option_records(args)
    result = import_imu(args.sources, *records)
    kinds = (ImportOptions, importer.FORMATS[result.format].options)
    used = [record for record in records if type(record) in kinds]
    record = import_record(result.description, used, args.sources)
    write_rosbag2_mcap(args.output, [imu_topic(args.imu_topic, result.samples)],
                       overwrite=args.force, metadata={METADATA_NAME: record},
                       qos=offered_qos)
    for line in result.warnings:
        print(f'rollover-kinematics import: warning: {line}', file=sys.stderr)
    if not args.quiet:
        for line in format_result(result):
            print(line, file=sys.stderr)
        print(args.output)
    return 0


def _add_record_options(parser: argparse.ArgumentParser) -> None:
    seen = set()
    for record in record_types():
        for item in dataclasses.fields(record):
            flag = item.metadata['flag']
            if flag in seen:
                continue
            seen.add(flag)
            extra = dict(item.metadata['argparse'])
            if callable(extra.get('choices')):
                extra['choices'] = extra['choices']()
            if not {'action', 'choices', 'metavar'} & set(extra):
                extra['metavar'] = flag.lstrip('-').upper().replace('-', '_')
            parser.add_argument(flag, dest=item.name, default=None, help=item.metadata['help'],
                                **extra)


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """The `import` subcommand on the `rollover-kinematics` subparsers."""
    imp = sub.add_parser(
        'import', help='import crash-test data (ISO-MME, CSV) as an IMU bag',
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Read the CG accelerometers and angular rate sensors of an ISO/TS 13499 '
                    '(ISO-MME) test (directory, .zip, .mme) or of CSV files and write a '
                    'rosbag2 MCAP with /imu/data_raw (sensor_msgs/Imu, base_link, REP-103 '
                    'axes, rad/s, m/s^2 specific force) for `reconstruct`. Channels on '
                    'several time axes (files, sampling intervals) or with jittering stamps '
                    'are resampled onto one uniform grid (--rate).',
        epilog='Axes: j211 data (x forward, y right, z down) get y -> -y, z -> -z; values are '
               'taken as specific force (a body at rest reads -1 g on J211 z, +9.81 m/s^2 on '
               'REP-103 z); no gravity is added or removed. Stamps: stamp base + (t - T0), '
               'between 1970-01-01T00:00:00Z and 2038-01-19T03:14:07Z.\n'
               'Warnings (more than 1 % of the rows skipped, channel counts that disagree) '
               'are printed even with --quiet.\n'
               'Example (MicroStrain CSV): import drop.csv -o bag --time-column timestamp '
               '--time-unit ns --accel-columns scaledAccelX,scaledAccelY,scaledAccelZ '
               '--accel-unit g --gyro-columns scaledGyroX,scaledGyroY,scaledGyroZ '
               '--gyro-unit rad/s\n'
               'Several CSV files (each chosen column is looked for in every file; FILE=COLUMN '
               'names its file, FILE= in front of X,Y,Z holds for all three; --time-column '
               'and --time-unit apply to every file, or FILE=VALUE to one): import acc.csv.gz '
               'gyro.csv.gz -o bag --time-column t_s --time-unit s --accel-columns '
               'acc.csv.gz=x_g,y_g,z_g --accel-unit g --gyro-columns x_deg_s,y_deg_s,z_deg_s '
               '--gyro-unit deg/s')
    imp.add_argument('sources', nargs='+', type=Path, metavar='SRC',
                     help='ISO-MME test directory / .zip / .mme, or CSV files (.csv.gz too)')
    imp.add_argument('-o', '--output', type=Path, required=True, help='output bag directory')
    _add_record_options(imp)
    imp.add_argument('--imu-topic', default='/imu/data_raw', help='output topic (/imu/data_raw)')
    imp.add_argument('--force', action='store_true', help='replace an existing output')
    imp.add_argument('--quiet', action='store_true', help='no summary (warnings still shown)')
    imp.set_defaults(func=run)
    return imp
