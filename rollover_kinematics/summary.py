"""Figures a crash-test engineer reads first: errors against truth, rolls, peaks."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.pipeline import Kinematics, stamps_to_seconds
from rollover_kinematics.io.outputs import Truth


class TruthErrors(NamedTuple):
    """Errors of the reconstruction against truth at chosen times (and their maxima)."""

    at_s: tuple[float, ...]
    orientation_deg: tuple[float, ...]     # max attitude error up to each time, deg
    displacement_m: tuple[float, ...]      # max |position error| up to each time, m
    orientation_full_deg: float            # over the whole record
    displacement_full_m: float


class MotionSummary(NamedTuple):
    duration_s: float
    peak_roll_rate_deg_s: float
    rolls: float                           # net roll angle / 360 deg
    max_displacement_m: float              # max |CG displacement|
    final_position_m: tuple[float, float, float]


def motion_summary(kin: Kinematics) -> MotionSummary:
    t = stamps_to_seconds(kin.stamps_ns, kin.stamps_ns[0])
    roll = np.unwrap(kin.rpy[:, 0])
    return MotionSummary(
        duration_s=float(t[-1]),
        peak_roll_rate_deg_s=float(np.degrees(np.max(np.abs(kin.gyro_base[:, 0])))),
        rolls=float(abs(roll[-1] - roll[0]) / (2 * np.pi)),
        max_displacement_m=float(np.max(np.linalg.norm(kin.position_world, axis=1))),
        final_position_m=tuple(float(v) for v in kin.position_world[-1]))


def truth_errors(kin: Kinematics, truth: Truth,
                 at_s: tuple[float, ...] = (1.0, 2.0, 3.0)) -> TruthErrors:
    """Errors at the stamps both share; raises if they share none."""
    common, ours, theirs = np.intersect1d(kin.stamps_ns, truth.stamps_ns, return_indices=True)
    if common.size == 0:
        raise ValueError('the reconstruction and the truth share no stamps')
    t = stamps_to_seconds(common, kin.stamps_ns[0])
    orientation = np.degrees(quat.angle_between(kin.q_world_base[ours], truth.q_world_base[theirs]))
    displacement = np.linalg.norm(kin.position_world[ours] - truth.position_world[theirs], axis=1)

    def max_until(values, limit):
        mask = t <= limit + 1e-9
        return float(values[mask].max()) if mask.any() else float('nan')
    return TruthErrors(at_s, tuple(max_until(orientation, s) for s in at_s),
                       tuple(max_until(displacement, s) for s in at_s),
                       float(orientation.max()), float(displacement.max()))


def format_summary(motion: MotionSummary, errors: TruthErrors | None) -> str:
    lines = [f'duration                 {motion.duration_s:8.3f} s',
             f'peak roll rate           {motion.peak_roll_rate_deg_s:8.1f} deg/s',
             f'rolls                    {motion.rolls:8.2f}',
             f'max CG displacement      {motion.max_displacement_m:8.3f} m',
             'final CG position        ' + ', '.join(f'{v:.3f}' for v in motion.final_position_m)
             + ' m (world ENU)']
    if errors is not None:
        lines.append('errors against truth (max from the first sample up to t):')
        for s, o, d in zip(errors.at_s, errors.orientation_deg, errors.displacement_m):
            lines.append(f'  t <= {s:4.1f} s   orientation {o:10.6f} deg   displacement {d:9.6f} m')
        lines.append(f'  full record   orientation {errors.orientation_full_deg:10.6f} deg   '
                     f'displacement {errors.displacement_full_m:9.6f} m')
    return '\n'.join(lines)
