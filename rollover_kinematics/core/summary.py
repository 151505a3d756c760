"""Figures a crash-test engineer reads first: errors against truth, rolls, peaks (arrays in,
numbers out; the commands format them)."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.pipeline import Kinematics, stamps_to_seconds
from rollover_kinematics.errors import DataError


class Truth(NamedTuple):
    """Ground truth of a simulated test, as recorded on /truth/odometry and /truth/accel."""

    stamps_ns: np.ndarray        # int64 (N,)
    position_world: np.ndarray   # m (N, 3), CG, world ENU
    q_world_base: np.ndarray     # (N, 4) scalar first
    velocity_base: np.ndarray    # m/s (N, 3), CG velocity in base_link
    gyro_base: np.ndarray        # rad/s (N, 3)
    accel_world: np.ndarray      # m/s^2 (N, 3), gravity-free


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
    x, y, z = kin.position_world[-1]
    return MotionSummary(
        duration_s=float(t[-1]),
        peak_roll_rate_deg_s=float(np.degrees(np.max(np.abs(kin.gyro_base[:, 0])))),
        rolls=float(abs(roll[-1] - roll[0]) / (2 * np.pi)),
        max_displacement_m=float(np.max(np.linalg.norm(kin.position_world, axis=1))),
        final_position_m=(float(x), float(y), float(z)))


def truth_errors(kin: Kinematics, truth: Truth,
                 at_s: tuple[float, ...] = (1.0, 2.0, 3.0)) -> TruthErrors:
    """Errors at the stamps both share; raises if they share none."""
    common, ours, theirs = np.intersect1d(kin.stamps_ns, truth.stamps_ns, return_indices=True)
    if common.size == 0:
        raise DataError('the reconstruction and the truth share no stamps')
    t = stamps_to_seconds(common, kin.stamps_ns[0])
    orientation = np.degrees(quat.angle_between(kin.q_world_base[ours], truth.q_world_base[theirs]))
    displacement = np.linalg.norm(kin.position_world[ours] - truth.position_world[theirs], axis=1)

    def max_until(values, limit):
        mask = t <= limit + 1e-9
        return float(values[mask].max()) if mask.any() else float('nan')
    return TruthErrors(at_s, tuple(max_until(orientation, s) for s in at_s),
                       tuple(max_until(displacement, s) for s in at_s),
                       float(orientation.max()), float(displacement.max()))
