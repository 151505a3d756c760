"""`rollover-kinematics export`: the time histories of a reconstruction bag as CSV or MADYMO.

Refuses an existing output unless --force, writes under a temporary name and renames when
complete; bad input is one line naming the file or topic (exit status 2).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from rollover_kinematics.commands.resources import EXPORT_BYTES_PER_SAMPLE, check_results_memory
from rollover_kinematics.errors import CommandError
from rollover_kinematics.io import exporters as ex
from rollover_kinematics.io.fsutil import check_output


def run(args: argparse.Namespace) -> int:
    check_output(args.output, [args.input], args.force)
    check_results_memory(f'export {args.input}', args.input, EXPORT_BYTES_PER_SAMPLE)
    try:
        series = ex.in_axes(ex.read_results(args.input, specific_force=False), args.axes)
        idx = ex.decimation_indices(series.t, args.every, args.rate)
        if args.format == 'csv':
            ex.write_csv(series, args.output, angles=args.angles, indices=idx,
                         overwrite=args.force)
        else:
            ex.write_madymo(series, args.output, indices=idx, with_angles=args.with_angles,
                            first_id=args.id_start, overwrite=args.force)
    except OSError as error:
        raise CommandError(f'{args.output}: {error.strerror or error}') from None
    print(args.output)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """The `export` subcommand on the `rollover-kinematics` subparsers."""
    exp = sub.add_parser(
        'export', help='write the time histories of a reconstruction bag (CSV, MADYMO)',
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Read the output bag of `reconstruct` (/rollover/odometry, accel, '
                    'accel_body, euler; optional /rollover/points/<name>/...) and write '
                    'time (s from the first sample), CG displacement, the paper\'s Euler '
                    'parameters q0..q3 (conjugate of q_world_base), Euler angles, CG velocity '
                    'and gravity-free acceleration, angular rate and acceleration.',
        epilog='csv: "#" header lines (source, frames, conventions, units), one line of column '
               'names with units (t_s, x_m, ..., q0..q3, roll_deg, ...), then the rows.\n'
               'madymo: an XML include file <MADYMO_INCLUDE> of FUNCTION.XY tables (XY_PAIR, '
               'time value) for D1-D3 and the four Euler parameters of a free joint, SI units; '
               'the binding to the joint is to be checked against the installed mtd_3d.dtd.\n'
               'j211 axes: body x forward, y right, z down; world z down, x initial heading.')
    exp.add_argument('input', type=Path, help='reconstruction output bag (directory or .mcap)')
    exp.add_argument('--format', choices=('csv', 'madymo'), required=True, help='file format')
    exp.add_argument('-o', '--output', type=Path, required=True, help='output file')
    exp.add_argument('--axes', choices=('rep103', 'j211'), default='rep103',
                     help='rep103 (x fwd, y left, z up; world ENU; default) or j211 (x fwd, '
                          'y right, z down; world z down)')
    exp.add_argument('--angles', choices=('deg', 'rad'), default='deg',
                     help='CSV angle unit (deg); MADYMO files are always SI (rad)')
    rate = exp.add_mutually_exclusive_group()
    rate.add_argument('--every', type=int, metavar='N', help='keep every Nth sample (and the '
                                                            'last)')
    rate.add_argument('--rate', type=float, metavar='HZ', help='keep about HZ samples per '
                                                              'second (and the last)')
    exp.add_argument('--with-angles', action='store_true',
                     help='madymo: also roll (unwrapped), pitch, yaw functions, rad')
    exp.add_argument('--id-start', type=int, default=1, metavar='ID',
                     help='madymo: ID of the first FUNCTION.XY (1), the others follow')
    exp.add_argument('--force', action='store_true', help='replace an existing output')
    exp.set_defaults(func=run)
    return exp
