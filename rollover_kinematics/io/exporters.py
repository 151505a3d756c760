"""Time histories of a reconstruction bag as CSV or as a MADYMO include file.

`read_results` reads the output topics of `reconstruct` (METHOD.md, "Handing results on")
back into arrays (one pass over the bag, only the fields exported); `to_j211` turns them
into SAE J211 axes; `write_csv` and `write_madymo` write them BLOCK_ROWS rows at a time
(`format_rows`). Conventions of the files:

- time: s from the test's time zero T0 when the bag's provenance record knows it (an imported
  test: pre-trigger samples are negative), else s from the first sample; the header says
  which, with the stamp (io/provenance.time_base);
- provenance: the bag's record (version, command, input and its SHA-256, T0, the
  parameters in full) in the header, or a line saying the bag has none;
- CG displacement: world, m, zero at the first sample;
- Euler parameters q0..q3: the paper's (Hu et al. 2006, eq. 1), the conjugate of
  q_world_base, so that M(q) of eq. 6 maps earth components to body components (on the
  23 deg dolly in REP-103 axes: q = (0.9799247, -0.1993679, 0, 0));
- Euler angles: ZYX roll, pitch, yaw of base_link in world (as /rollover/euler);
- velocity and gravity-free acceleration of the CG in world, acceleration also in the body
  frame; angular rate and angular acceleration in the body frame.

Axes: `rep103` (default): body x forward, y left, z up; world ENU, x along the initial
heading. `j211`: body x forward, y right, z down; world z down, x along the initial heading,
y to its right. The two are related by a 180 deg rotation r about x, r = (0, 1, 0, 0):
vectors v -> (vx, -vy, -vz) in both frames, q_world_base -> r (x) q (x) r* = (w, x, -y, -z).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple, TextIO, overload
from xml.sax.saxutils import quoteattr

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.pipeline import Kinematics
from rollover_kinematics.errors import ExportError
from rollover_kinematics.io.fsutil import atomic_text_file
from rollover_kinematics.io.provenance import TimeBase, header_lines, read_provenance, time_base

__all__ = ['ExportError', 'PointSeries', 'ResultSeries', 'decimation_indices', 'export_columns',
           'format_rows', 'kinematics_from_bag', 'read_results', 'series_rows', 'to_j211',
           'write_csv', 'write_madymo']

AXES = ('rep103', 'j211')
ANGLE_UNITS = ('deg', 'rad')
MADYMO_RELEASE = 'R2021.1'
_FLIP = np.array([1.0, -1.0, -1.0])          # 180 deg about x, on vectors
_R_X180 = np.array([0.0, 1.0, 0.0, 0.0])     # the same rotation as a quaternion
BLOCK_ROWS = 8192                            # rows computed and written at a time


class PointSeries(NamedTuple):
    """Kinematics of a body point from /rollover/points/<name>/{odometry,accel} (optional)."""

    name: str
    position_world: np.ndarray        # m (N, 3)
    velocity: np.ndarray | None       # m/s (N, 3) in velocity_frame
    velocity_frame: str
    accel: np.ndarray | None          # m/s^2 (N, 3) in accel_frame
    accel_frame: str


class ResultSeries(NamedTuple):
    """The time histories of one reconstruction bag, all at the same stamps."""

    source: str
    axes: str                         # 'rep103' or 'j211'
    stamps_ns: np.ndarray             # int64 (N,)
    t: np.ndarray                     # s from T0 when known, else from the first sample
    position_world: np.ndarray        # m (N, 3)
    q_world_base: np.ndarray          # (N, 4) scalar first, Hamilton
    rpy: np.ndarray                   # rad (N, 3), ZYX
    velocity_world: np.ndarray        # m/s (N, 3)
    velocity_base: np.ndarray         # m/s (N, 3)
    accel_world: np.ndarray           # m/s^2 (N, 3), gravity-free
    accel_base: np.ndarray            # m/s^2 (N, 3), gravity-free
    gyro_base: np.ndarray             # rad/s (N, 3)
    alpha_base: np.ndarray            # rad/s^2 (N, 3)
    alpha_world: np.ndarray           # rad/s^2 (N, 3)
    specific_force_base: np.ndarray | None   # m/s^2 (N, 3) of /rollover/imu_filtered
    points: tuple[PointSeries, ...]
    provenance: dict[str, str] | None = None   # the bag's record (io/provenance.py)
    time: TimeBase | None = None               # what `t` counts from (None: the first sample)

    @property
    def timing(self) -> TimeBase:
        """What `t` counts from (its label, a line for headers)."""
        return self.time or time_base(self.stamps_ns, None)

    @property
    def paper_euler_parameters(self) -> np.ndarray:
        """(N, 4) q0..q3 of the paper: the conjugate of q_world_base."""
        return quat.to_paper_euler_parameters(self.q_world_base)

    def kinematics(self) -> Kinematics:
        """The CG kinematics as the core computes them (REP-103 axes only)."""
        if self.axes != 'rep103':
            raise ExportError(f'{self.source}: core kinematics are in REP-103 axes, this '
                              f'series is in {self.axes}')
        return Kinematics(self.stamps_ns, self.q_world_base, self.rpy, self.position_world,
                          self.velocity_world, self.velocity_base, self.accel_world,
                          self.accel_base, self.gyro_base)


# --------------------------------------------------------------------------- reading
def _frame(value, expected: str, where: str) -> None:
    frames = set(value) if isinstance(value, list) else {value}
    if frames != {expected}:
        raise ExportError(f'{where}: frame {sorted(frames)} where {expected!r} is expected '
                          '(not an output of `reconstruct`?)')


def read_results(bag: Path | str, specific_force: bool = True) -> ResultSeries:
    """Read the output topics of `reconstruct` from a bag (directory or .mcap);
    /rollover/imu_filtered (`specific_force_base`) only with `specific_force`.

    Raises:
        ExportError: Not a reconstruction bag, a topic missing or inconsistent.
        BagError: The bag cannot be read.

    """
    from rollover_kinematics.io import cdr, outputs
    from rollover_kinematics.io.bag import list_topics, read_topics_fields

    topics = list_topics(bag)
    expected = {outputs.ODOMETRY_TOPIC: cdr.ODOMETRY, outputs.ACCEL_TOPIC: cdr.ACCEL_STAMPED,
                outputs.ACCEL_BODY_TOPIC: cdr.ACCEL_STAMPED,
                outputs.EULER_TOPIC: cdr.VECTOR3_STAMPED}
    present = ', '.join(sorted(topics)) or 'none'
    if outputs.ODOMETRY_TOPIC not in topics:
        raise ExportError(f'{bag} is not a reconstruction output bag: no topic '
                          f'{outputs.ODOMETRY_TOPIC} (topics present: {present}); run '
                          '`rollover-kinematics reconstruct` on it first')
    for topic, msgtype in expected.items():
        if topic not in topics:
            raise ExportError(f'{bag}: topic {topic} missing (topics present: {present})')
        if topics[topic][0] != msgtype:
            raise ExportError(f'{bag}: topic {topic} is {topics[topic][0]}, expected {msgtype}')

    try:   # in one pass, each topic's chosen fields into arrays allocated once
        found = {topic: fields.arrays() for topic, fields in
                 read_topics_fields(bag, _wanted_topics(bag, topics, specific_force)).items()}
    except cdr.CdrError as err:
        raise ExportError(f'{bag}: cannot decode the output topics: {err}') from None
    odom, acc, acc_b, euler = (found[t] for t in expected)
    imu = found.get(outputs.IMU_FILTERED_TOPIC)
    _frame(odom.frame_id, outputs.WORLD_FRAME, f'{bag} {outputs.ODOMETRY_TOPIC} header')
    _frame(odom.child_frame_id, outputs.BASE_FRAME, f'{bag} {outputs.ODOMETRY_TOPIC} child')
    _frame(acc.frame_id, outputs.WORLD_FRAME, f'{bag} {outputs.ACCEL_TOPIC}')
    _frame(acc_b.frame_id, outputs.BASE_FRAME, f'{bag} {outputs.ACCEL_BODY_TOPIC}')
    if odom.stamps_ns.size == 0:
        raise ExportError(f'{bag}: {outputs.ODOMETRY_TOPIC} has no messages')
    odom, acc, acc_b, euler = _common_stamps(bag, odom, acc, acc_b, euler)
    stamps = odom.stamps_ns
    if np.any(np.diff(stamps) <= 0):
        raise ExportError(f'{bag}: {outputs.ODOMETRY_TOPIC} stamps are not increasing')
    force = None
    if imu is not None and imu.stamps_ns.shape == stamps.shape and np.all(imu.stamps_ns == stamps):
        force = imu.linear_acceleration
    n = len(stamps)
    q = _by_blocks(n, 4, lambda rows: quat.normalize(outputs.wxyz(odom.orientation[rows])))
    velocity_world = _by_blocks(n, 3, lambda rows: quat.rotate(q[rows], odom.linear[rows]))
    points = _read_points(bag, found, stamps)
    record = read_provenance(bag)
    time = time_base(stamps, record)
    return ResultSeries(
        source=str(bag), axes='rep103', stamps_ns=stamps, t=time.seconds(stamps),
        provenance=record, time=time,
        position_world=odom.position, q_world_base=q, rpy=euler.vector,
        velocity_world=velocity_world, velocity_base=odom.linear,
        accel_world=acc.linear, accel_base=acc_b.linear, gyro_base=odom.angular,
        alpha_base=acc_b.angular, alpha_world=acc.angular,
        specific_force_base=force, points=points)


def _wanted_topics(bag: Path | str, topics: dict[str, tuple[str, int]],
                   specific_force: bool) -> dict[str, tuple[str, ...]]:
    """{topic: the fields read} of the output topics of `reconstruct` in the bag: the four
    CG topics, /rollover/imu_filtered (with `specific_force`), each body point's odometry
    and acceleration (a point odometry of another type refused)."""
    from rollover_kinematics.io import cdr, outputs

    wanted = {outputs.ODOMETRY_TOPIC: ('position', 'orientation', 'linear', 'angular'),
              outputs.ACCEL_TOPIC: ('linear', 'angular'),
              outputs.ACCEL_BODY_TOPIC: ('linear', 'angular'),
              outputs.EULER_TOPIC: ('vector',)}
    if specific_force and topics.get(outputs.IMU_FILTERED_TOPIC, ('',))[0] == cdr.IMU:
        wanted[outputs.IMU_FILTERED_TOPIC] = ('linear_acceleration',)
    for name in _point_names(topics):
        topic = outputs.POINT_ODOMETRY_TOPIC.format(point=name)
        if topics[topic][0] != cdr.ODOMETRY:
            raise ExportError(f'{bag}: topic {topic} is {topics[topic][0]}, expected '
                              f'{cdr.ODOMETRY}')
        wanted[topic] = ('position', 'linear')
        accel_topic = outputs.POINT_ACCEL_TOPIC.format(point=name)
        if topics.get(accel_topic, ('',))[0] == cdr.ACCEL_STAMPED:
            wanted[accel_topic] = ('linear',)
    return wanted


def _point_names(topics) -> list[str]:
    from rollover_kinematics.io.outputs import POINT_ODOMETRY_TOPIC, point_of_topic

    return sorted(filter(None, (point_of_topic(POINT_ODOMETRY_TOPIC, t) for t in topics)))


def _by_blocks(n: int, width: int, rows_of: Callable[[slice], np.ndarray]) -> np.ndarray:
    """(n, width) computed row by row, BLOCK_ROWS at a time (e.g. quat.rotate: its rotation
    matrices are 72 bytes a row)."""
    out = np.empty((n, width))
    for lo in range(0, n, BLOCK_ROWS):
        rows = slice(lo, lo + BLOCK_ROWS)
        out[rows] = rows_of(rows)
    return out


def kinematics_from_bag(bag: Path | str) -> Kinematics:
    """The CG kinematics recorded in a reconstruction output bag (`reconstruct` or `run`):
    `read_results(bag).kinematics()`."""
    return read_results(bag).kinematics()


def _common_stamps(bag, odom, acc, acc_b, euler):
    """The four CG topics reduced to the stamps they all have.

    A complete reconstruction has the same stamps on each; a bag recovered after its
    recorder was killed ends at different samples per topic (each topic's last chunk): it
    is cut to the samples every topic has, and that is said on stderr.
    """
    records = (odom, acc, acc_b, euler)
    if all(np.array_equal(r.stamps_ns, odom.stamps_ns) for r in records[1:]):
        return records
    common = records[0].stamps_ns
    for record in records[1:]:
        common = np.intersect1d(common, record.stamps_ns)
    if all(r.stamps_ns.size == common.size for r in records):
        return records
    if common.size == 0:
        raise ExportError(f'{bag}: the CG topics share no stamps')
    import sys
    counts = ', '.join(str(r.stamps_ns.size) for r in records)
    print(f'note: {bag}: the CG topics hold {counts} messages (odometry, accel, accel_body, '
          f'euler; a cut or recovered recording?): using the {common.size} stamps all of '
          f'them have', file=sys.stderr)
    return tuple(type(r)(*(field[np.isin(r.stamps_ns, common)]
                           if isinstance(field, np.ndarray) and field.shape[:1] == r.stamps_ns.shape
                           else field for field in r))
                 for r in records)


def _read_points(bag, found: dict, stamps: np.ndarray) -> tuple[PointSeries, ...]:
    """Optional /rollover/points/<name>/odometry (+ /accel) at the CG stamps (`found`: the
    decoded topics)."""
    from rollover_kinematics.io.outputs import POINT_ACCEL_TOPIC, POINT_ODOMETRY_TOPIC

    out = []
    for name in _point_names(found):
        topic = POINT_ODOMETRY_TOPIC.format(point=name)
        odom, acc = found[topic], found.get(POINT_ACCEL_TOPIC.format(point=name))
        odom = _at_stamps(odom, stamps)                   # a cut recording: as the CG's
        if acc is not None:
            acc = _at_stamps(acc, stamps)
        if odom.stamps_ns.shape != stamps.shape or np.any(odom.stamps_ns != stamps):
            raise ExportError(f'{bag}: the stamps of {topic} differ from those of the CG')
        _frame(odom.frame_id, 'world', f'{bag} {topic} header')
        vframe = odom.child_frame_id if isinstance(odom.child_frame_id, str) else '?'
        accel, aframe = None, ''
        if acc is not None and acc.stamps_ns.shape == stamps.shape and \
                np.all(acc.stamps_ns == stamps) and isinstance(acc.frame_id, str):
            accel, aframe = acc.linear, acc.frame_id
        out.append(PointSeries(name.replace('/', '_'), odom.position, odom.linear, vframe,
                               accel, aframe))
    return tuple(out)


def _at_stamps(record, stamps: np.ndarray):
    """The rows of a decoded record whose stamps are in `stamps` (all of them when the
    stamps are the same)."""
    if np.array_equal(record.stamps_ns, stamps):
        return record
    keep = np.isin(record.stamps_ns, stamps)
    return type(record)(*(f[keep] if isinstance(f, np.ndarray) and f.shape[:1] == keep.shape
                          else f for f in record))


# --------------------------------------------------------------------------- axes
@overload
def flip_vectors(v: np.ndarray) -> np.ndarray: ...
@overload
def flip_vectors(v: None) -> None: ...
def flip_vectors(v: np.ndarray | None) -> np.ndarray | None:
    """(vx, -vy, -vz): the 180 deg rotation about x between REP-103 and J211 axes."""
    return None if v is None else np.asarray(v, dtype=float) * _FLIP


def flip_quaternion(q_world_base: np.ndarray) -> np.ndarray:
    """r (x) q (x) r*, r = (0, 1, 0, 0): q_world_base between REP-103 and J211 frames."""
    r = np.broadcast_to(_R_X180, np.shape(q_world_base))
    return quat.multiply(quat.multiply(r, q_world_base), quat.conjugate(r))


def to_j211(series: ResultSeries) -> ResultSeries:
    """The same histories in the other axes (REP-103 <-> J211; the map is its own inverse)."""
    q = flip_quaternion(series.q_world_base)
    flip = flip_vectors
    points = tuple(p._replace(position_world=flip(p.position_world), velocity=flip(p.velocity),
                              accel=flip(p.accel)) for p in series.points)
    return series._replace(
        axes='j211' if series.axes == 'rep103' else 'rep103',
        position_world=flip(series.position_world), q_world_base=q,
        rpy=series.rpy * np.array([1.0, -1.0, -1.0]),   # = quat.to_rpy(q) (ZYX, same roll)
        velocity_world=flip(series.velocity_world), velocity_base=flip(series.velocity_base),
        accel_world=flip(series.accel_world), accel_base=flip(series.accel_base),
        gyro_base=flip(series.gyro_base), alpha_base=flip(series.alpha_base),
        alpha_world=flip(series.alpha_world),
        specific_force_base=flip(series.specific_force_base), points=points)


def in_axes(series: ResultSeries, axes: str) -> ResultSeries:
    if axes not in AXES:
        raise ExportError(f"axes must be one of {', '.join(AXES)}, got {axes!r}")
    return series if series.axes == axes else to_j211(series)


# --------------------------------------------------------------------------- decimation
def decimation_indices(t: np.ndarray, every: int | None = None,
                       rate_hz: float | None = None) -> np.ndarray:
    """Indices of every Nth sample (N from `every` or from the median step and `rate_hz`).

    The last sample is always kept, so that a table covers the whole record.
    """
    n = len(t)
    if every is not None and rate_hz is not None:
        raise ExportError('give --every or --rate, not both')
    if rate_hz is not None:
        if not rate_hz > 0 or not math.isfinite(rate_hz):
            raise ExportError(f'--rate must be a positive number of Hz, got {rate_hz}')
        step = float(np.median(np.diff(t))) if n > 1 else 1.0
        every = max(1, int(round(1.0 / (rate_hz * step)))) if step > 0 else 1
    every = 1 if every is None else every
    if every < 1:
        raise ExportError(f'--every must be a positive integer, got {every}')
    idx = np.arange(0, n, every)
    if n and idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


# --------------------------------------------------------------------------- columns
class Column(NamedTuple):
    name: str          # CSV column name, unit in the name
    unit: str
    description: str
    values: np.ndarray


def export_columns(series: ResultSeries, angles: str = 'deg',
                   roll_unwrapped: np.ndarray | None = None) -> list[Column]:
    """The exported columns of `series` (in its axes), in file order; `roll_unwrapped`
    (rad, (N,)): the roll made continuous over the whole record when `series` is a part of
    it (`series_rows`), else np.unwrap of its roll."""
    if angles not in ANGLE_UNITS:
        raise ExportError(f"angle unit must be deg or rad, got {angles!r}")
    ang = np.degrees if angles == 'deg' else (lambda a: np.asarray(a, dtype=float))
    rate_unit = 'deg/s' if angles == 'deg' else 'rad/s'
    au = 'deg' if angles == 'deg' else 'rad'
    tag = angles
    cols = [Column('t_s', 's', series.timing.label, series.t)]

    def xyz(prefix, unit, suffix, values, what):
        for i, axis in enumerate('xyz'):
            cols.append(Column(f'{prefix}{axis}_{suffix}', unit, f'{what}, {axis}', values[:, i]))

    xyz('', 'm', 'm', series.position_world, 'CG displacement, world')
    ep = series.paper_euler_parameters
    for i in range(4):
        cols.append(Column(f'q{i}', '1', f'Euler parameter q{i} (paper, conjugate of '
                                         'q_world_base)', ep[:, i]))
    for i, name in enumerate(('roll', 'pitch', 'yaw')):
        cols.append(Column(f'{name}_{tag}', au, f'ZYX {name}, base in world',
                           ang(series.rpy[:, i])))
    unwrapped = np.unwrap(series.rpy[:, 0]) if roll_unwrapped is None else roll_unwrapped
    cols.append(Column(f'roll_unwrapped_{tag}', au, 'roll unwrapped (continuous through rolls)',
                       ang(unwrapped)))
    xyz('v', 'm/s', 'm_s', series.velocity_world, 'CG velocity, world')
    xyz('a', 'm/s^2', 'world_m_s2', series.accel_world,
        'CG acceleration, gravity-free, world')
    xyz('a', 'm/s^2', 'body_m_s2', series.accel_base, 'CG acceleration, gravity-free, body')
    xyz('w', rate_unit, f'body_{tag}_s', ang(series.gyro_base), 'angular rate, body')
    xyz('alpha', f'{rate_unit}^2', f'body_{tag}_s2',
        ang(series.alpha_base), 'angular acceleration, body')
    for p in series.points:
        xyz(f'{p.name}_', 'm', 'm', p.position_world, f'point {p.name} position, world')
        if p.velocity is not None:
            xyz(f'{p.name}_v', 'm/s', f'{p.velocity_frame}_m_s', p.velocity,
                f'point {p.name} velocity, {p.velocity_frame}')
        if p.accel is not None:
            xyz(f'{p.name}_a', 'm/s^2', f'{p.accel_frame}_m_s2', p.accel,
                f'point {p.name} acceleration, {p.accel_frame}')
    return cols


def _frames_text(axes: str) -> list[str]:
    if axes == 'j211':
        return ['axes: SAE J211 (j211)',
                'body frame: x forward, y right, z down (base_link turned 180 deg about x)',
                'world frame: earth, z down, x along the initial heading, y to its right, '
                'origin at the CG at the first sample',
                'conversion from REP-103: vectors (x, y, z) -> (x, -y, -z); '
                'q_world_base -> r q r*, r = (0, 1, 0, 0): (w, x, y, z) -> (w, x, -y, -z)']
    return ['axes: REP-103 (rep103)',
            'body frame: base_link, x forward, y left, z up',
            'world frame: ENU, z up, x along the initial heading, origin at the CG at the '
            'first sample']


def _conventions_text(series: ResultSeries) -> list[str]:
    return [
        'Euler parameters q0..q3: the paper\'s (Hu, Neal-Sturgess & Hassan 2006, eq. 1): '
        'q = conjugate of q_world_base (Hamilton, scalar first); M(q) of eq. 6 maps world '
        'components to body components; |q| = 1',
        'Euler angles: ZYX roll, pitch, yaw of the body in the world frame '
        f'(axes {series.axes}); roll_unwrapped is roll made continuous',
        'accelerations: gravity removed (inertial CG acceleration); angular acceleration: '
        'central differences of the angular rate',
    ]


def format_rows(table: np.ndarray, sep: str) -> str:
    """Text rows of a (n, k) table, numbers as Python repr (the shortest string that reads
    back exactly), `sep` between them: the repr of the nested list in one call, its
    brackets and ', ' turned into line ends and `sep` (a float's repr has neither)."""
    if len(table) == 0:
        return ''
    text = repr(np.asarray(table, dtype=float).tolist())
    return text[2:-2].replace('], [', '\n').replace(', ', sep) + '\n'


def _write_rows(file: TextIO, cols: Sequence[np.ndarray], idx: np.ndarray, sep: str) -> None:
    """`format_rows` of the rows `idx` of the columns, BLOCK_ROWS at a time."""
    for lo in range(0, len(idx), BLOCK_ROWS):
        rows = idx[lo:lo + BLOCK_ROWS]
        file.write(format_rows(np.column_stack([np.asarray(c, dtype=float)[rows]
                                                for c in cols]), sep))


def series_rows(series: ResultSeries, rows: np.ndarray | slice) -> ResultSeries:
    """The samples `rows` of every per-sample array of `series` (points included)."""
    n = len(series.t)

    def take(value):
        return value[rows] if isinstance(value, np.ndarray) and value.shape[:1] == (n,) \
            else value
    points = tuple(type(p)(*(take(f) for f in p)) for p in series.points)
    return type(series)(*(take(f) for f in series))._replace(points=points)


# --------------------------------------------------------------------------- CSV
def write_csv(series: ResultSeries, path: Path | str, *, angles: str = 'deg',
              indices: np.ndarray | None = None, overwrite: bool = False) -> Path:
    """Write a CSV: `#` header lines, one column-name line, then one row per sample."""
    idx = np.arange(len(series.t)) if indices is None else np.asarray(indices)
    roll_unwrapped = np.unwrap(series.rpy[:, 0])
    cols = export_columns(series_rows(series, slice(0, 1)), angles, roll_unwrapped[:1])
    header = [
        'rollover_kinematics CSV export of a reconstruction (Hu, Neal-Sturgess & Hassan 2006)',
        f'source bag: {series.source}',
        f't_s: {series.timing.text}',
        f'first sample stamp: {int(series.stamps_ns[0])} ns (t_s = {float(series.t[0])!r})',
        *header_lines(series.provenance),
        f'samples: {len(idx)} of {len(series.t)}'
        + ('' if len(idx) == len(series.t) else ' (every Nth sample, the last one kept; '
           'no filtering before decimation)'),
        *_frames_text(series.axes), *_conventions_text(series),
        f'angles in {angles}; angular rates in {angles}/s, angular accelerations in '
        f'{angles}/s^2',
        'numbers: shortest decimal that reads back to the same float64',
        'columns (name: unit, description):',
        *[f'  {c.name}: {c.unit}, {c.description}' for c in cols],
    ]

    def write(file):
        file.write(''.join(f'# {line}\n' for line in header))
        file.write(','.join(c.name for c in cols) + '\n')
        for lo in range(0, len(idx), BLOCK_ROWS):       # the columns of BLOCK_ROWS rows
            rows = idx[lo:lo + BLOCK_ROWS]
            part = export_columns(series_rows(series, rows), angles, roll_unwrapped[rows])
            file.write(format_rows(np.column_stack([c.values for c in part]), ','))
    return atomic_text_file(path, overwrite, write)


def read_csv(path: Path | str) -> tuple[list[str], np.ndarray]:
    """Column names and (N, ncols) values of a CSV written by `write_csv`."""
    lines = [ln for ln in Path(path).read_text(encoding='utf-8').splitlines()
             if not ln.startswith('#')]
    names = lines[0].split(',')
    data = np.array([[float(v) for v in ln.split(',')] for ln in lines[1:]])
    return names, data.reshape(-1, len(names))


# --------------------------------------------------------------------------- MADYMO
def _comment(text: str) -> str:
    """An XML comment ('--' is not allowed inside one)."""
    while '--' in text:
        text = text.replace('--', '- -')
    return f'<!--\n{text}\n-->\n'


def madymo_functions(series: ResultSeries, with_angles: bool = False
                     ) -> list[tuple[str, str, np.ndarray]]:
    """(NAME, description, values) of each FUNCTION.XY, SI units (m, rad)."""
    ep = series.paper_euler_parameters
    funcs = [(f'CG_D{i + 1}_{axis.upper()}', f'CG displacement {axis}, world, m',
              series.position_world[:, i]) for i, axis in enumerate('xyz')]
    funcs += [(f'CG_EP{i}', f'Euler parameter q{i} (paper convention), 1', ep[:, i])
              for i in range(4)]
    if with_angles:
        funcs += [(f'CG_{name.upper()}', f'ZYX {name}, rad, unwrapped' if name == 'roll'
                   else f'ZYX {name}, rad', values) for name, values in
                  (('roll', np.unwrap(series.rpy[:, 0])), ('pitch', series.rpy[:, 1]),
                   ('yaw', series.rpy[:, 2]))]
    return funcs


def write_madymo(series: ResultSeries, path: Path | str, *, indices: np.ndarray | None = None,
                 with_angles: bool = False, first_id: int = 1, overwrite: bool = False,
                 release: str = MADYMO_RELEASE) -> Path:
    """Write a MADYMO XML include file: one FUNCTION.XY per coordinate of the free joint."""
    if first_id < 1:
        raise ExportError(f'--id-start must be a positive integer, got {first_id}')
    idx = np.arange(len(series.t)) if indices is None else np.asarray(indices)
    funcs = madymo_functions(series, with_angles)
    frames = _frames_text(series.axes)
    note = '\n'.join([
        'rollover_kinematics: prescribed CG motion of a rollover test (Hu, Neal-Sturgess &',
        'Hassan 2006): the 3 translations D1-D3 and the 4 Euler parameters of a free joint',
        'between the reference space and the vehicle body, as the paper fed MADYMO.',
        f'source bag: {series.source}',
        f'time: {series.timing.text}',
        f'first sample stamp: {int(series.stamps_ns[0])} ns = time {float(series.t[0])!r} s',
        *header_lines(series.provenance),
        f'samples: {len(idx)} of {len(series.t)}'
        + ('' if len(idx) == len(series.t) else ' (every Nth sample, last kept, no filtering)'),
        'units: SI (time s, displacement m, angles rad, Euler parameters dimensionless)',
        *frames,
        f'XI = time, {series.timing.label}; YI = the '
        'coordinate.',
        'Euler parameters EP0..EP3 = the paper\'s q0..q3 (eq. 1): the conjugate of the',
        'Hamilton quaternion q_world_base (scalar EP0 first); M(q) of the paper\'s eq. 6 with',
        'these maps reference-space (world) components to body components; EP0^2 + ... = 1.',
        'D1-D3: CG displacement in the world frame above, zero at time 0.',
        '',
        'TO BE CHECKED: the binding of these functions to the free joint (the MOTION.* element',
        'that prescribes joint coordinates, the order and sign convention of MADYMO\'s own',
        'Euler parameters, and whether D1-D3 are expressed in the reference space or in the',
        'joint\'s first coordinate system) is NOT confirmed here: check it against the',
        'installed mtd_3d.dtd and the MADYMO Reference Manual before use. The initial state',
        'of the joint (INITIAL.JOINT_POS) must match the first row of each function.',
        'Use from the main deck with <INCLUDE FILE="this file"/>; FUNC_MOD can rescale.',
        'XML comments cannot hold two hyphens in a row: "--" (as in --params) is written '
        '"- -" here.',
        'Functions (ID NAME: content):',
        *[f'  {first_id + k} {name}: {desc}' for k, (name, desc, _) in enumerate(funcs)],
    ])

    def write(file):
        file.write('<?xml version="1.0" encoding="UTF-8"?>\n')
        file.write(f'<MADYMO_INCLUDE RELEASE={quoteattr(release)}>\n')
        file.write(_comment(note))
        for k, (name, desc, values) in enumerate(funcs):
            file.write(_comment(desc))
            file.write(f'<FUNCTION.XY ID="{first_id + k}" NAME={quoteattr(name)}>\n')
            file.write('  <TABLE TYPE="XY_PAIR">\n<![CDATA[| XI YI |\n')
            _write_rows(file, [series.t, values], idx, ' ')
            file.write(']]>\n  </TABLE>\n</FUNCTION.XY>\n')
        file.write('</MADYMO_INCLUDE>\n')
    return atomic_text_file(path, overwrite, write)


def read_madymo(path: Path | str) -> dict[str, tuple[int, np.ndarray]]:
    """{NAME: (ID, (N, 2) time/value table)} of a MADYMO include file of FUNCTION.XY."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    out = {}
    for func in root.iter('FUNCTION.XY'):
        table_element = func.find('TABLE')
        text = table_element.text if table_element is not None else None
        lines = [ln.strip() for ln in (text or '').strip().splitlines()]
        if lines and lines[0].startswith('|'):
            lines = lines[1:]
        table = np.array([[float(v) for v in ln.split()] for ln in lines if ln])
        out[func.get('NAME', '')] = (int(func.get('ID', '0')), table.reshape(-1, 2))
    return out
