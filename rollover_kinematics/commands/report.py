"""`rollover-kinematics report`: PNG figures and index.html of a reconstruction bag.

matplotlib is needed here only and imported when the command runs.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from rollover_kinematics.commands.resources import REPORT_BYTES_PER_SAMPLE, check_results_memory
from rollover_kinematics.core.impacts import IMPACT_MIN_SEPARATION_S, IMPACT_THRESHOLD_G
from rollover_kinematics.errors import CommandError
from rollover_kinematics.io.fsutil import check_output


def run(args: argparse.Namespace) -> int:
    from rollover_kinematics.report import write_report  # matplotlib

    check_output(args.output, [args.input, args.truth], args.force)
    check_results_memory(f'report {args.input}', args.input, REPORT_BYTES_PER_SAMPLE)
    try:
        index = write_report(args.input, args.output, truth_bag=args.truth,
                             overwrite=args.force, filmstrip_step_s=args.filmstrip_step,
                             frame=args.frame, impact_threshold_g=args.impact_threshold,
                             impact_separation_s=args.impact_separation)
    except OSError as error:
        raise CommandError(f'{args.output}: {error.strerror or error}') from None
    print(index)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """The `report` subcommand on the `rollover-kinematics` subparsers."""
    rep = sub.add_parser(
        'report', help='PNG figures and index.html of a reconstruction bag',
        description='Figures in the spirit of Hu et al. (2006): Euler parameters, CG '
                    'displacement, Euler angles, velocities, vertical acceleration and velocity '
                    'with and without gravity removal, an attitude filmstrip; errors against '
                    'truth when the bag or --truth holds /truth/odometry and /truth/accel; '
                    'an index.html with a summary table, the detected impacts and the '
                    'data-quality flags; the time-series figures shade the bias window and '
                    'mark the impacts. '
                    'Needs matplotlib.')
    rep.add_argument('input', type=Path, help='reconstruction output bag (directory or .mcap)')
    rep.add_argument('-o', '--output', type=Path, required=True, help='output directory')
    rep.add_argument('--truth', type=Path, help='bag with /truth/odometry and /truth/accel '
                                                '(e.g. the simulated input bag)')
    rep.add_argument('--filmstrip-step', type=float, default=0.25, metavar='S',
                     help='time between filmstrip frames, s (0.25; widened to keep at most '
                          '24 frames)')
    rep.add_argument('--frame', choices=('rep103', 'flu', 'j211'), default='rep103',
                     help='axes of the figures: rep103 (= flu, the bag\'s: body x fwd / y left '
                          '/ z up, world ENU) or j211 (SAE J211: body x fwd / y right / z down, '
                          'world z down; vectors (x, -y, -z), Euler angles (roll, -pitch, -yaw))')
    rep.add_argument('--impact-threshold', type=float, default=IMPACT_THRESHOLD_G, metavar='G',
                     help='an impact is a peak of the CFC 60 |specific force| more than G above '
                          f'the 1 g of rest, g ({IMPACT_THRESHOLD_G:g})')
    rep.add_argument('--impact-separation', type=float, default=IMPACT_MIN_SEPARATION_S,
                     metavar='S', help='shortest time between two impacts, s '
                                       f'({IMPACT_MIN_SEPARATION_S:g})')
    rep.add_argument('--force', action='store_true', help='replace an existing report directory')
    rep.set_defaults(func=run)
    return rep
