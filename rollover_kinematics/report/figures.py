"""The report's figures (matplotlib, Agg backend), in the spirit of Hu et al. (2006).

Every function takes a `ReportData` and the output directory, saves one PNG and returns its
file name. matplotlib is imported here only (a dependency of `report` alone). Time axes count
from the test's T0 when the bag's provenance knows it (else from the first sample; the axis
label says which); the filter classes in the titles are those of the bag's recorded
parameters (io/provenance.py). Each PNG carries its title as its 'Title' text chunk.
Every time-series figure shades the bias window and marks the detected impacts
(report/marks.py); the stacked histories are built as data first (`*_panels`: values,
truth, labels) in the frame of `ReportData.frame` (report/data.py: rep103 or j211), then
drawn; the filmstrip is always drawn in REP-103 (its box is FLU, the view z up).
"""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.io.visual import FACE_COLOURS
from rollover_kinematics.report.data import ReportData, TruthSeries
from rollover_kinematics.report.marks import draw_marks

__all__ = ['Panels', 'ReportData', 'TruthSeries', 'acceleration_panels', 'angular_rate_panels',
           'displacement_panels', 'euler_angle_panels', 'velocity_panels']

MAX_PLOT_POINTS = 6000
DPI = 110
TRUTH_STYLE = dict(color='k', linestyle=(0, (4, 4)), linewidth=0.9, label='truth')
AXIS_COLOURS = ('tab:red', 'tab:green', 'tab:blue', 'tab:purple')


class Panels(NamedTuple):
    """One figure of stacked time histories: what it draws, in the report's frame."""

    name: str                          # PNG file name
    title: str
    ylabels: tuple[str, ...]           # one per panel, frame and unit included
    values: np.ndarray                 # (N, panels) at data.series.t
    truth: np.ndarray | None           # (M, panels) at data.truth.t


def cfc_text(data: ReportData, group: str) -> str:
    """'CFC 60' of the 'accel' or 'gyro' channels as the bag records them."""
    if data.params is None:
        return 'CFC not recorded in the bag'
    return f"CFC {getattr(data.params, f'{group}_cfc'):g}"


def acceleration_title(data: ReportData) -> str:
    return (f"CG acceleration, gravity removed, {data.text.world} "
            f"({cfc_text(data, 'accel')})")


def angular_rate_title(data: ReportData) -> str:
    return f"Angular rate, {data.text.body} ({cfc_text(data, 'gyro')})"


def pyplot():
    """matplotlib.pyplot on the Agg backend (imported on first use)."""
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    plt.rcParams.update({'figure.dpi': DPI, 'axes.grid': True, 'grid.alpha': 0.35,
                         'font.size': 9, 'axes.titlesize': 10, 'legend.fontsize': 8,
                         'legend.framealpha': 0.85})
    return plt


def _stride(n: int) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / MAX_PLOT_POINTS))))


def _tstride(t: np.ndarray):
    s = _stride(len(t))
    return t[s], s


def _save(fig, out_dir: Path, name: str) -> str:
    title = fig.get_suptitle().replace('\n', ' ')
    fig.savefig(out_dir / name, dpi=DPI, metadata={'Title': title,
                                                   'Software': 'rollover_kinematics'})
    import matplotlib.pyplot as plt
    plt.close(fig)
    return name


def _title(fig, data: ReportData, text: str, width: int = 110) -> None:
    import textwrap
    lines = textwrap.wrap(text, width) + textwrap.wrap(
        f'{Path(data.series.source).name}  ({data.text.axes})', width)
    fig.suptitle('\n'.join(lines), fontsize=10)


def _truth_sub(truth: TruthSeries | None):
    if truth is None:
        return None, None
    s = _stride(len(truth.t))
    return truth, s


# --------------------------------------------------------------------------- time histories
def euler_parameters(data: ReportData, out_dir: Path) -> str:
    plt = pyplot()
    s = data.series
    t, k = _tstride(s.t)
    ep = s.paper_euler_parameters
    fig, ax = plt.subplots(figsize=(9, 4.6), layout='constrained')
    draw_marks(ax, data.marks, label=True)
    for i in range(4):
        ax.plot(t, ep[k, i], color=AXIS_COLOURS[i], lw=1.3, label=f'q{i}')
    truth, ts = _truth_sub(data.truth)
    if truth is not None:
        tep = quat.to_paper_euler_parameters(truth.q_world_base)
        for i in range(4):
            ax.plot(truth.t[ts], tep[ts, i], **{**TRUTH_STYLE, 'label': 'truth' if i == 0
                                                 else None})
    ax.set_xlabel(data.time_label)
    ax.set_ylabel(f'Euler parameter, {data.text.body_tag} in {data.text.world_tag} (-)')
    ax.set_ylim(-1.05, 1.05)
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0))
    _title(fig, data, "Euler parameters q0..q3 (paper's convention: conjugate of q_world_base"
                      f"{'' if data.frame == 'rep103' else ', SAE J211 frames'})")
    return _save(fig, out_dir, 'euler_parameters.png')


def draw_panels(data: ReportData, out_dir: Path, panels: Panels) -> str:
    """One axis per column of `panels.values` (3 or 4), truth dashed when known, the bias
    window and impacts marked."""
    plt = pyplot()
    t, k = _tstride(data.series.t)
    rows = len(panels.ylabels)
    fig, axs = plt.subplots(rows, 1, figsize=(9, 2.4 * rows), sharex=True,
                            layout='constrained')
    truth, ts = _truth_sub(data.truth)
    for i, ax in enumerate(axs):
        draw_marks(ax, data.marks, label=i == 0)
        ax.plot(t, panels.values[k, i], color=AXIS_COLOURS[i], lw=1.3, label='reconstruction')
        if truth is not None and panels.truth is not None:
            ax.plot(truth.t[ts], panels.truth[ts, i], **TRUTH_STYLE)
        ax.set_ylabel(panels.ylabels[i])
        ax.legend(loc='best')
    axs[-1].set_xlabel(data.time_label)
    fig.align_ylabels(axs)
    _title(fig, data, panels.title)
    return _save(fig, out_dir, panels.name)


def _labels(names: str | tuple[str, ...], tag: str, unit: str) -> tuple[str, ...]:
    return tuple(f'{name}, {tag} ({unit})' for name in names)


def displacement_panels(data: ReportData) -> Panels:
    """CG displacement X, Y, Z (m) in the report's world frame."""
    tv = data.truth.position_world if data.truth is not None else None
    return Panels('cg_displacement.png', f'CG displacement, {data.text.world}',
                  _labels('XYZ', data.text.world_tag, 'm'), data.series.position_world, tv)


def euler_angle_panels(data: ReportData) -> Panels:
    """ZYX roll, pitch, yaw (deg; roll and yaw unwrapped) of the body in the world, in the
    report's frames."""
    s = data.series
    ang = np.degrees(np.column_stack([np.unwrap(s.rpy[:, 0]), s.rpy[:, 1],
                                      np.unwrap(s.rpy[:, 2])]))
    tv = None
    if data.truth is not None:
        r = data.truth.rpy
        tv = np.degrees(np.column_stack([np.unwrap(r[:, 0]), r[:, 1], np.unwrap(r[:, 2])]))
        # unwrap from the same branch as the reconstruction at the first shared sample
        first = data.truth.rows[0]
        tv -= np.round((tv[0] - ang[first]) / 360.0) * 360.0 * np.array([1, 0, 1])
    frames = '' if data.frame == 'rep103' else ', SAE J211 body in J211 world'
    return Panels('euler_angles.png', f'Euler angles, ZYX (roll and yaw unwrapped{frames})',
                  _labels(('roll', 'pitch', 'yaw'), data.text.tag, 'deg'), ang, tv)


def velocity_panels(data: ReportData) -> Panels:
    """CG velocity Vx, Vy, Vz and speed (m/s) in the report's world frame."""
    def with_speed(v):
        return np.column_stack([v, np.linalg.norm(v, axis=1)])
    tv = with_speed(data.truth.velocity_world) if data.truth is not None else None
    return Panels('velocity.png', f'CG velocity, {data.text.world}',
                  _labels(('Vx', 'Vy', 'Vz', 'speed |V|'), data.text.world_tag, 'm/s'),
                  with_speed(data.series.velocity_world), tv)


def acceleration_panels(data: ReportData) -> Panels:
    """Gravity-free CG acceleration Ax, Ay, Az (g) in the report's world frame."""
    tv = data.truth.accel_world / data.gravity if data.truth is not None else None
    return Panels('cg_acceleration.png', acceleration_title(data),
                  _labels(('Ax', 'Ay', 'Az'), data.text.world_tag, 'g'),
                  data.series.accel_world / data.gravity, tv)


def angular_rate_panels(data: ReportData) -> Panels:
    """Body angular rates wx, wy, wz (deg/s) in the report's body frame."""
    return Panels('angular_rate.png', angular_rate_title(data),
                  _labels(('wx (roll)', 'wy (pitch)', 'wz (yaw)'), data.text.body_tag,
                          'deg/s'), np.degrees(data.series.gyro_base), None)


def cg_displacement(data: ReportData, out_dir: Path) -> str:
    return draw_panels(data, out_dir, displacement_panels(data))


def euler_angles(data: ReportData, out_dir: Path) -> str:
    return draw_panels(data, out_dir, euler_angle_panels(data))


def velocity(data: ReportData, out_dir: Path) -> str:
    return draw_panels(data, out_dir, velocity_panels(data))


def acceleration(data: ReportData, out_dir: Path) -> str:
    return draw_panels(data, out_dir, acceleration_panels(data))


def angular_rate(data: ReportData, out_dir: Path) -> str:
    return draw_panels(data, out_dir, angular_rate_panels(data))


def _cumtrapz(t: np.ndarray, y: np.ndarray, y0: float) -> np.ndarray:
    out = np.empty_like(y)
    out[0] = y0
    out[1:] = y0 + np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def gravity_removal(data: ReportData, out_dir: Path) -> str | None:
    """Vertical acceleration, velocity, displacement with and without gravity removal (world
    z of the report's frame: up in REP-103, down in J211)."""
    s = data.series
    if s.specific_force_base is None:
        return None
    plt = pyplot()
    f_world_z = quat.rotate(s.q_world_base, s.specific_force_base)[:, 2]
    v_without = _cumtrapz(s.t, f_world_z, float(s.velocity_world[0, 2]))
    z_without = _cumtrapz(s.t, v_without, float(s.position_world[0, 2]))
    t, k = _tstride(s.t)
    fig, axs = plt.subplots(3, 1, figsize=(9, 7.2), sharex=True, layout='constrained')
    g, up, tag = data.gravity, data.text.up, data.text.world_tag
    rows = ((axs[0], s.accel_world[:, 2] / g, f_world_z / g, f'Az, {tag} (g)'),
            (axs[1], s.velocity_world[:, 2], v_without, f'Vz, {tag} (m/s)'),
            (axs[2], s.position_world[:, 2], z_without, f'Z, {tag} (m)'))
    for i, (ax, with_g, without_g, label) in enumerate(rows):
        draw_marks(ax, data.marks, label=i == 0)
        ax.plot(t, without_g[k], color='tab:orange', lw=1.3, label='gravity left in')
        ax.plot(t, with_g[k], color='tab:blue', lw=1.3, label='gravity removed')
        ax.set_ylabel(label)
        ax.legend(loc='best')
    sign = '+' if up > 0 else '-'
    axs[1].plot(t, s.velocity_world[0, 2] + up * g * t, color='0.5', lw=0.9, ls=':',
                label=f'v0 {sign} g t')
    axs[1].legend(loc='best')
    axs[-1].set_xlabel(data.time_label)
    fig.align_ylabels(axs)
    _title(fig, data, f'Vertical CG motion with and without gravity removal (left in: '
                      f'{sign}1 g, velocity grows by {sign}g t, displacement by {sign}g t^2 / 2)')
    return _save(fig, out_dir, 'gravity_removal.png')


def truth_errors(data: ReportData, out_dir: Path) -> str | None:
    truth = data.truth
    if truth is None:
        return None
    plt = pyplot()
    s = data.series
    att = np.degrees(quat.angle_between(s.q_world_base[truth.rows], truth.q_world_base))
    dpos = s.position_world[truth.rows] - truth.position_world
    ts = _stride(len(truth.t))
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True, layout='constrained')
    for i, ax in enumerate(axs):
        draw_marks(ax, data.marks, label=i == 0)
    axs[0].plot(truth.t[ts], att[ts], color='tab:red', lw=1.3,
                label=f'attitude error (max {att.max():.3g} deg)')
    axs[0].set_ylabel('attitude error (deg)')
    axs[0].legend(loc='upper left')
    norm = np.linalg.norm(dpos, axis=1)
    for i, axis in enumerate('XYZ'):
        axs[1].plot(truth.t[ts], dpos[ts, i], color=AXIS_COLOURS[i], lw=1.0,
                    label=f'{axis} error, {data.text.world_tag}')
    axs[1].plot(truth.t[ts], norm[ts], color='k', lw=1.4,
                label=f'|error| (max {norm.max():.3g} m)')
    axs[1].set_ylabel('displacement error (m)')
    axs[1].set_xlabel(data.time_label)
    axs[1].legend(loc='upper left', ncol=2)
    for ax in axs:
        ax.ticklabel_format(axis='y', style='sci', scilimits=(-3, 3))
    _title(fig, data, f'Errors against truth ({Path(truth.source).name})')
    return _save(fig, out_dir, 'truth_errors.png')


def validation(data: ReportData, out_dir: Path, bag) -> str | None:
    """The paper's validation (section 4.1), when the bag holds it: the second
    accelerometer's own double integral against the rigid-body prediction of its point."""
    from rollover_kinematics.io.bag import list_topics, read_topics_fields
    topics = list_topics(bag)
    names = ('/rollover/validation/integrated_position', '/rollover/validation/predicted_position')
    if not all(name in topics for name in names):
        return None
    found = read_topics_fields(bag, dict.fromkeys(names, ('vector',)))   # in one pass
    first, second = (found[name].arrays() for name in names)
    integrated, predicted = data.vectors(first.vector), data.vectors(second.vector)
    t = data.series.timing.seconds(first.stamps_ns)
    difference = integrated - predicted
    plt = pyplot()
    ts = _stride(len(t))
    fig, axs = plt.subplots(4, 1, figsize=(9, 9), sharex=True, layout='constrained')
    for i, ax in enumerate(axs):
        draw_marks(ax, data.marks, label=i == 0)
    for i, axis in enumerate('XYZ'):
        axs[i].plot(t[ts], predicted[ts, i], color=AXIS_COLOURS[i], lw=1.4,
                    label='rigid-body prediction from the CG solution')
        axs[i].plot(t[ts], integrated[ts, i], color='k', lw=0.9, linestyle=(0, (4, 3)),
                    label="second accelerometer's own double integral")
        axs[i].set_ylabel(f'{axis}, {data.text.world_tag} (m)')
        axs[i].legend(loc='upper left', fontsize='small')
    norm = np.linalg.norm(difference, axis=1)
    axs[3].plot(t[ts], norm[ts], color='tab:red', lw=1.3,
                label=f'|difference| (max {norm.max():.3g} m)')
    axs[3].set_ylabel('difference (m)')
    axs[3].set_xlabel(data.time_label)
    axs[3].legend(loc='upper left')
    _title(fig, data, "Validation as in the paper: displacement of the second accelerometer's "
                      f'point, {data.text.world}')
    return _save(fig, out_dir, 'validation.png')


# --------------------------------------------------------------------------- filmstrip
# Vehicle drawn as a box about the CG, body frame (m): x forward, y left, z up.
BODY_X, BODY_Y, BODY_Z = (-2.4, 2.4), (-0.9, 0.9), (-0.3, 0.9)
WHEEL_HALF = (0.33, 0.12, 0.15)           # half length, half width, half height
WHEEL_CENTRES = [(x, y, -0.45) for x in (-1.45, 1.45) for y in (-0.72, 0.72)]
VIEW_ELEV_DEG = 6.0


def _box_faces(xr, yr, zr):
    """Six faces (name, 4x3 corners) of an axis-aligned box."""
    (x0, x1), (y0, y1), (z0, z1) = xr, yr, zr
    return [
        ('roof', [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]),
        ('floor', [(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)]),
        ('front', [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)]),
        ('rear', [(x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0)]),
        ('left', [(x0, y1, z0), (x0, y1, z1), (x1, y1, z1), (x1, y1, z0)]),
        ('right', [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)]),
    ]


def vehicle_faces() -> list[tuple[str, np.ndarray]]:
    faces = [(n, np.array(c, float)) for n, c in _box_faces(BODY_X, BODY_Y, BODY_Z)]
    for cx, cy, cz in WHEEL_CENTRES:
        hx, hy, hz = WHEEL_HALF
        faces += [('wheel', np.array(c, float)) for _, c in
                  _box_faces((cx - hx, cx + hx), (cy - hy, cy + hy), (cz - hz, cz + hz))]
    return faces


def filmstrip_times(t: np.ndarray, gyro_base: np.ndarray, step_s: float = 0.25,
                    max_frames: int = 24) -> np.ndarray:
    """Frame times: every `step_s` through the motion (rates above 5 % of their peak)."""
    rate = np.linalg.norm(gyro_base, axis=1)
    active = np.flatnonzero(rate > 0.05 * rate.max()) if rate.max() > 0 else np.array([], int)
    if active.size:
        start = max(t[0], np.floor((t[active[0]] - step_s) / step_s) * step_s)
        stop = min(t[-1], t[active[-1]] + step_s)
    else:
        start, stop = t[0], t[-1]
    step = step_s
    while (stop - start) / step + 1 > max_frames:
        step += step_s
    times = np.arange(start, stop + 1e-9, step)
    return np.unique(np.concatenate([[t[0]], times]))[:max_frames]


def filmstrip(data: ReportData, out_dir: Path, step_s: float = 0.25) -> str:
    """Attitude of the vehicle at key times: a box seen from behind, roof red, front amber."""
    plt = pyplot()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    s = data.series
    times = filmstrip_times(s.t, s.gyro_base, step_s)
    idx = np.clip(np.searchsorted(s.t, times), 0, len(s.t) - 1)
    faces = vehicle_faces()
    corners = np.stack([c for _, c in faces])                  # (F, 4, 3)
    colours = [FACE_COLOURS[n] for n, _ in faces]
    ncols = min(6, len(idx))
    nrows = int(np.ceil(len(idx) / ncols))
    fig = plt.figure(figsize=(2.3 * ncols, 2.5 * nrows + 0.9), layout='constrained')
    half, xhalf = 1.8, 2.7
    zc = s.position_world[:, 2]
    zmid = 0.5 * (zc.min() + zc.max())
    zhalf = max(half, 0.5 * (zc.max() - zc.min()) + 1.4)
    for j, i in enumerate(idx):
        ax = fig.add_subplot(nrows, ncols, j + 1, projection='3d', proj_type='ortho')
        m = quat.to_rotation_matrix(s.q_world_base[i])
        p = s.position_world[i]
        world = np.einsum('ij,fkj->fki', m, corners) + p
        ax.add_collection3d(Poly3DCollection(world, facecolors=colours, edgecolors='k',
                                             linewidths=0.4, alpha=1.0))
        # horizontal reference: the CG height at the first sample
        level = s.position_world[0, 2]
        ax.plot([p[0], p[0]], [p[1] - half, p[1] + half], [level, level], color='0.45',
                lw=1.0, ls='--')
        ax.set_xlim(p[0] - xhalf, p[0] + xhalf)
        ax.set_ylim(p[1] - half, p[1] + half)
        ax.set_zlim(zmid - zhalf, zmid + zhalf)
        ax.set_box_aspect((xhalf, half, zhalf), zoom=1.35)
        # camera behind the vehicle (-x world), a little above: world y left in the image
        ax.view_init(elev=VIEW_ELEV_DEG, azim=180.0)
        ax.set_axis_off()
        roll = np.degrees(np.unwrap(s.rpy[: i + 1, 0])[-1])
        pitch, yaw = np.degrees(s.rpy[i, 1:])
        ax.set_title(f't = {s.t[i]:.2f} s, z {p[2]:+.2f} m\nroll {roll:.0f}, pitch {pitch:.0f}, '
                     f'yaw {yaw:.0f} deg', fontsize=8)
    _title(fig, data, 'Attitude filmstrip, seen from behind the initial heading: rear grey, '
                      'roof red, floor and wheels dark, right side blue, left side light blue, '
                      'front amber; dashed: horizontal at the CG height of t = 0',
           width=26 * ncols)
    return _save(fig, out_dir, 'attitude_filmstrip.png')
