"""Parameters of the reconstruction (one record shared by the batch command and the nodes)."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields

import numpy as np

from rollover_kinematics.core.attitude import INTEGRATORS
from rollover_kinematics.core.constants import STANDARD_GRAVITY
from rollover_kinematics.core.drift import END_CONDITIONS
from rollover_kinematics.core.offsets import OFFSET_POLICIES, ORIENTATION_MODES
from rollover_kinematics.core.plausibility import ACCEL_OFFSET_WARN_M_S2, GYRO_OFFSET_WARN_DEG_S
from rollover_kinematics.errors import ParamError


@dataclass(frozen=True)
class ReconstructionParams:
    """What the method needs besides the data (METHOD.md). Units are SI unless named."""

    gravity: float = STANDARD_GRAVITY                          # m/s^2
    initial_orientation_mode: str = 'fixed'                    # 'fixed' | 'level'
    initial_orientation_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ZYX, deg
    initial_velocity_world: tuple[float, float, float] = (0.0, 0.0, 0.0)      # m/s, world ENU
    bias_window_s: tuple[float, float] = (0.0, 0.1)            # s from the first sample
    accel_cfc: float = 60.0                                    # SAE J211 class, accelerations
    gyro_cfc: float = 1000.0                                   # SAE J211 class, angular rates
    integrator: str = 'rk4'                                    # 'rk4' | 'exp'
    max_gap_s: float = 0.05                                    # longest gap bridged, s
    imu_position_base: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, IMU rel. to CG
    point_names: tuple[str, ...] = ()                          # body points to output
    point_positions_base: tuple[float, ...] = ()               # m, 3 per point, rel. to CG
    validation_accel_topic: str = ''                           # second accelerometer (Imu)
    validation_accel_position_base: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m
    vehicle_dimensions_m: tuple[float, float, float] = (4.8, 1.85, 1.45)  # length, width, height
    end_condition: str = 'none'                                # 'none' | 'rest' (core/drift.py)
    end_window_s: tuple[float, ...] = ()                       # () detect, or (start, end), s
    final_position_world: tuple[float, ...] = ()               # () or surveyed (x, y, z), m
    rest_attitude_warn_deg: float = 3.0                        # at-rest attitude check, deg
    accel_offset: str = 'window'                               # 'window' | 'none'
    gyro_offset: str = 'window'                                # 'window' | 'none'
    accel_offset_warn_m_s2: float = ACCEL_OFFSET_WARN_M_S2     # warn above, m/s^2 per axis
    gyro_offset_warn_deg_s: float = GYRO_OFFSET_WARN_DEG_S     # warn above, deg/s per axis
    allow_stuck: bool = False                                  # stuck channel: warn, not fail
    allow_out_of_range: bool = False                           # beyond range: warn, not fail

    def __post_init__(self) -> None:
        if self.initial_orientation_mode not in ORIENTATION_MODES:
            raise ParamError(f"initial_orientation_mode must be one of "
                             f"{', '.join(ORIENTATION_MODES)}, "
                             f"got {self.initial_orientation_mode!r}")
        if self.integrator not in INTEGRATORS:
            raise ParamError(f"integrator must be one of {', '.join(INTEGRATORS)}, "
                             f'got {self.integrator!r}')
        if not self.gravity > 0:
            raise ParamError(f'gravity must be positive, got {self.gravity!r}')
        for name in ('accel_cfc', 'gyro_cfc'):
            if not getattr(self, name) > 0:
                raise ParamError(f'{name} must be positive, got {getattr(self, name)!r}')
        if not self.max_gap_s >= 0:
            raise ParamError(f'max_gap_s must be >= 0, got {self.max_gap_s!r}')
        if len(self.point_positions_base) != 3 * len(self.point_names):
            raise ParamError(f'point_positions_base must hold 3 numbers per name of point_names '
                             f'({len(self.point_names)} names, '
                             f'{len(self.point_positions_base)} numbers)')
        for name in self.point_names:
            if not re.fullmatch(r'[A-Za-z][A-Za-z0-9_]*', name):
                raise ParamError(f'point name {name!r} must be a letter followed by letters, '
                                 f'digits or _ (it becomes a topic name)')
        if len(set(self.point_names)) != len(self.point_names):
            raise ParamError(f'point_names repeats a name: {list(self.point_names)}')
        if len(self.vehicle_dimensions_m) != 3 or not all(
                0 < v < math.inf for v in self.vehicle_dimensions_m):
            raise ParamError(f'vehicle_dimensions_m must be 3 positive lengths [length, width, '
                             f'height] in m, got {list(self.vehicle_dimensions_m)}')
        start, end = self.bias_window_s
        if not (0 <= start < end):
            raise ParamError(f'bias_window_s must be [start, end] with 0 <= start < end, '
                             f'got {list(self.bias_window_s)}')
        self._check_end_condition()
        self._check_offsets()

    def _check_offsets(self) -> None:
        for name in ('accel_offset', 'gyro_offset'):
            if getattr(self, name) not in OFFSET_POLICIES:
                raise ParamError(f"{name} must be one of {', '.join(OFFSET_POLICIES)}, got "
                                 f'{getattr(self, name)!r}')
        for name in ('accel_offset_warn_m_s2', 'gyro_offset_warn_deg_s'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not 0 < value < math.inf:
                raise ParamError(f'{name} must be a positive number, got {value!r}')
        for name in ('allow_stuck', 'allow_out_of_range'):
            if not isinstance(getattr(self, name), bool):
                raise ParamError(f'{name} must be true or false, got {getattr(self, name)!r}')

    def _check_end_condition(self) -> None:
        if self.end_condition not in END_CONDITIONS:
            raise ParamError(f"end_condition must be one of {', '.join(END_CONDITIONS)}, "
                             f'got {self.end_condition!r}')
        window = self.end_window_s
        if window and not (len(window) == 2 and self.bias_window_s[1] <= window[0] < window[1]):
            raise ParamError(f'end_window_s must be [] (detect) or [start, end] in s from the '
                             f'first sample with bias window end ({self.bias_window_s[1]:g}) '
                             f'<= start < end, got {list(window)}')
        if self.final_position_world:
            if len(self.final_position_world) != 3:
                raise ParamError(f'final_position_world must be [] or [x, y, z] in m, got '
                                 f'{list(self.final_position_world)}')
            if self.end_condition != 'rest':
                raise ParamError('final_position_world needs end_condition: rest (the surveyed '
                                 'position is matched with the final velocity held at zero)')
        if not 0 < self.rest_attitude_warn_deg < 180:
            raise ParamError(f'rest_attitude_warn_deg must be in (0, 180) deg, got '
                             f'{self.rest_attitude_warn_deg!r}')


PARAM_DESCRIPTIONS: dict[str, str] = {
    'gravity': 'gravitational acceleration, m/s^2',
    'initial_orientation_mode': "initial attitude: 'fixed' (initial_orientation_rpy_deg) or "
                                "'level' (roll/pitch from the bias-window accelerometer mean)",
    'initial_orientation_rpy_deg': 'initial ZYX roll, pitch, yaw in deg (fixed mode)',
    'initial_velocity_world': 'initial CG velocity [x, y, z] in m/s, world ENU',
    'bias_window_s': 'quiet window [start, end] in s from the first sample, for offsets',
    'accel_cfc': 'SAE J211 channel frequency class of the accelerations',
    'gyro_cfc': 'SAE J211 channel frequency class of the angular rates',
    'integrator': "attitude integrator: 'rk4' (the paper's) or 'exp' (rotation vector)",
    'max_gap_s': 'longest gap (or run of non-finite values) bridged by linear interpolation, s',
    'imu_position_base': 'IMU position [x, y, z] relative to the CG in m, base_link; its '
                         'accelerations are moved to the CG',
    'point_names': 'names of body points whose kinematics are output '
                   '(/rollover/points/<name>/...)',
    'point_positions_base': 'their positions relative to the CG, m, base_link: '
                            '[x1, y1, z1, x2, y2, z2, ...]',
    'validation_accel_topic': 'sensor_msgs/Imu topic of a second accelerometer for the '
                              "paper's validation ('' = none; offline only)",
    'validation_accel_position_base': 'its position relative to the CG, m, base_link',
    'vehicle_dimensions_m': 'vehicle length, width, height in m, for the viewer model on '
                            '/rollover/vehicle (CG at mid length and width, 40 % of the '
                            'height above the ground); nothing else depends on it',
    'end_condition': "'none', or 'rest': the vehicle is at rest in the end window, so the "
                     'velocity drift is removed (final velocity zero; a constant world '
                     'acceleration bias over the event, core/drift.py) and the displacement '
                     're-integrated. Offline only: it needs the end of the record, so the '
                     'streaming nodes refuse it with filter_mode causal and with zero_phase '
                     'publish uncorrected kinematics (run the batch reconstruct command on the '
                     'recording; core/drift.streaming_end_condition)',
    'end_window_s': 'at-rest window [start, end] in s from the first sample for end_condition '
                    'and the at-rest attitude check; [] = detect the longest quiet run (the '
                    "bias window's motion thresholds) that ends at the record's end, >= 0.2 s",
    'final_position_world': 'surveyed rest position of the CG [x, y, z] in m, world ENU (from '
                            'the CG at the first sample); [] = none. With end_condition rest '
                            'the displacement drift is removed too so that the final position '
                            'equals it (offline only)',
    'rest_attitude_warn_deg': 'warn when, at rest (bias window, end window), the measured '
                              'specific force and the reconstructed gravity direction differ by '
                              'more than this, deg (wrong axes, initial attitude or gyro scale); '
                              'a stream reports the bias window when it closes and the end '
                              'window (of its last 2 s) at its end, in the log and on '
                              '/diagnostics',
    'accel_offset': "accelerometer offsets: 'window' (the bias-window mean minus the gravity "
                    "reading of the initial attitude is removed) or 'none' (a calibrated "
                    'sensor: nothing removed, the accelerometer taken as it reads, gravity '
                    'included; level mode removes none anyway and still takes roll and pitch '
                    'from the window mean)',
    'gyro_offset': "angular-rate offsets: 'window' (the bias-window mean rate is removed) or "
                   "'none' (a calibrated sensor: nothing removed, the window's rates are "
                   'motion; for a unit that is never still, e.g. hand-held). The window is '
                   'still used for the level attitude and must pass its motion check',
    'accel_offset_warn_m_s2': 'warn about an accelerometer offset removed beyond this on an '
                              'axis, m/s^2 (no calibrated accelerometer has one: wrong axes, '
                              'initial attitude or parameter file, or motion in the window)',
    'gyro_offset_warn_deg_s': 'warn about an angular-rate offset removed beyond this on an axis, '
                              'deg/s (motion in the window, or an offset the lab did not remove)',
    'allow_stuck': 'a channel stuck at one value over the whole record is an error unless true '
                   '(then a warning); runs at an end of the record are warnings either way. '
                   'Offline only (reconstruct; `reconstruct --allow-stuck` sets it)',
    'allow_out_of_range': 'a sample beyond any crash sensor (2000 g, 50 000 deg/s) is an error '
                          'unless true (then a warning). Offline only (reconstruct; '
                          '`reconstruct --allow-out-of-range` sets it)',
}

PARAM_NAMES = tuple(f.name for f in fields(ReconstructionParams))


def point_positions(params: ReconstructionParams) -> dict[str, np.ndarray]:
    """{point name: position (3,) in m, base_link, relative to the CG}."""
    flat = np.asarray(params.point_positions_base, dtype=float).reshape(-1, 3)
    return {name: flat[i] for i, name in enumerate(params.point_names)}
