"""`export` and `report`: the results-out side of `rollover-kinematics`.

`export OUT_BAG --format csv|madymo -o FILE` writes the time histories of a reconstruction
bag; `report OUT_BAG -o DIR` writes PNG figures and an index.html. Both refuse an existing
output unless --force, write under a temporary name and rename when complete, and turn bad
input into one line naming the file or topic (exit status 2, through cli.CommandError).
matplotlib is needed by `report` only and imported there.
"""
from __future__ import annotations

import argparse
from pathlib import Path


def _command_error(error: BaseException):
    from rollover_kinematics.cli import CommandError
    return CommandError(str(error))


def cmd_export(args: argparse.Namespace) -> int:
    from rollover_kinematics.io import exporters as ex

    try:
        series = ex.in_axes(ex.read_results(args.input), args.axes)
        idx = ex.decimation_indices(series.t, args.every, args.rate)
        if args.format == 'csv':
            ex.write_csv(series, args.output, angles=args.angles, indices=idx,
                         overwrite=args.force)
        else:
            ex.write_madymo(series, args.output, indices=idx, with_angles=args.with_angles,
                            first_id=args.id_start, overwrite=args.force)
    except ex.ExportError as error:
        raise _command_error(error) from None
    except OSError as error:
        raise _command_error(f'{args.output}: {error.strerror or error}') from None
    print(args.output)
    return 0


def add_export_parser(sub) -> argparse.ArgumentParser:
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
    exp.set_defaults(func=cmd_export)
    return exp


def cmd_report(args: argparse.Namespace) -> int:
    from rollover_kinematics.io.exporters import ExportError
    from rollover_kinematics.report import ReportError, write_report

    try:
        index = write_report(args.input, args.output, truth_bag=args.truth,
                             overwrite=args.force, filmstrip_step_s=args.filmstrip_step)
    except (ExportError, ReportError) as error:
        raise _command_error(error) from None
    except OSError as error:
        raise _command_error(f'{args.output}: {error.strerror or error}') from None
    print(index)
    return 0


def add_report_parser(sub) -> argparse.ArgumentParser:
    """The `report` subcommand on the `rollover-kinematics` subparsers."""
    rep = sub.add_parser(
        'report', help='PNG figures and index.html of a reconstruction bag',
        description='Figures in the spirit of Hu et al. (2006): Euler parameters, CG '
                    'displacement, Euler angles, velocities, vertical acceleration and velocity '
                    'with and without gravity removal, an attitude filmstrip; errors against '
                    'truth when the bag or --truth holds /truth/odometry and /truth/accel; '
                    'an index.html with a summary table and the data-quality flags. '
                    'Needs matplotlib.')
    rep.add_argument('input', type=Path, help='reconstruction output bag (directory or .mcap)')
    rep.add_argument('-o', '--output', type=Path, required=True, help='output directory')
    rep.add_argument('--truth', type=Path, help='bag with /truth/odometry and /truth/accel '
                                                '(e.g. the simulated input bag)')
    rep.add_argument('--filmstrip-step', type=float, default=0.25, metavar='S',
                     help='time between filmstrip frames, s (0.25; widened to keep at most '
                          '24 frames)')
    rep.add_argument('--force', action='store_true', help='replace an existing report directory')
    rep.set_defaults(func=cmd_report)
    return rep
