"""`rollover-kinematics report`: PNG figures and an index.html of a reconstruction bag.

`write_report(bag, out_dir)` reads the output topics of `reconstruct` (and truth from the bag
or a second bag when present), draws the figures into a temporary directory next to
`out_dir` and renames it into place when complete. matplotlib (Agg) is imported lazily.

The page shows the warnings of /rollover/data_quality first (offsets no calibrated sensor
has, stuck channels, at-rest attitude, ...), then the summary, the bag's provenance record
(io/provenance.py: version, command, input and SHA-256, T0, and every parameter) and the
figures, whose time axes count from T0 when the record knows it and whose titles name the
recorded filter classes. The time-series figures shade the bias window and mark the impacts
(report/marks.py, core/impacts.py), which a table lists; `frame='j211'` draws them in SAE J211
axes (z down, report/data.py) instead of the bag's REP-103.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from rollover_kinematics.core.constants import STANDARD_GRAVITY
from rollover_kinematics.core.impacts import (
    IMPACT_MIN_SEPARATION_S,
    IMPACT_THRESHOLD_G,
    check_impact_options,
)
from rollover_kinematics.core.params import PARAM_NAMES
from rollover_kinematics.errors import ReportError
from rollover_kinematics.io.exporters import ResultSeries, read_results
from rollover_kinematics.io.fsutil import check_output, publish_dir

__all__ = ['ReportError', 'impact_table', 'marks_rows', 'provenance_rows', 'read_quality',
           'rest_rows', 'summary_rows', 'write_report']

_LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


def read_quality(bag):
    """Statuses of /rollover/data_quality (DiagnosticArray), or None without the topic or
    without its message (a cut bag: reconstruct writes it last)."""
    from rollover_kinematics.io.bag import list_topics, read_topic_raw
    from rollover_kinematics.io.cdr import jazzy_typestore
    from rollover_kinematics.io.outputs import DATA_QUALITY_TOPIC, DIAGNOSTIC_ARRAY
    from rollover_kinematics.report.html import QualityStatus

    topics = list_topics(bag)
    if DATA_QUALITY_TOPIC not in topics or not topics[DATA_QUALITY_TOPIC][1]:
        return None
    store = jazzy_typestore()
    out = []
    for raw in read_topic_raw(bag, DATA_QUALITY_TOPIC)[1]:
        try:
            msg = store.deserialize_cdr(bytes(raw), DIAGNOSTIC_ARRAY)
        except Exception as err:  # noqa: BLE001 - rosbags parses untrusted bytes
            raise ReportError(f'{bag} {DATA_QUALITY_TOPIC}: cannot decode a '
                              f'{DIAGNOSTIC_ARRAY}: {type(err).__name__}: {err}') from None
        for st in msg.status:    # type: ignore[attr-defined]  # rosbags' dynamic class
            level = int(st.level[0] if isinstance(st.level, (bytes, bytearray)) else st.level)
            out.append(QualityStatus(_LEVELS.get(level, str(level)), st.name, st.message,
                                     tuple((kv.key, kv.value) for kv in st.values)))
    return out


def _truth_series(series: ResultSeries, truth_bag):
    from rollover_kinematics.core import quaternion as quat
    from rollover_kinematics.io.outputs import read_truth
    from rollover_kinematics.report.figures import TruthSeries

    truth = read_truth(Path(truth_bag))
    if truth is None:
        return None
    if np.array_equal(series.stamps_ns, truth.stamps_ns):     # the simulated input bag
        common = ours = theirs = np.arange(len(series.stamps_ns))
    else:
        common, ours, theirs = np.intersect1d(series.stamps_ns, truth.stamps_ns,
                                              return_indices=True)
    if common.size == 0:
        raise ReportError(f'truth bag {truth_bag} shares no stamps with {series.source}')
    q = quat.normalize(truth.q_world_base[theirs])
    return TruthSeries(str(truth_bag), ours, series.t[ours], truth.position_world[theirs], q,
                       quat.to_rpy(q), quat.rotate(q, truth.velocity_base[theirs]),
                       truth.accel_world[theirs])


def gravity_used(series: ResultSeries, quality=None) -> float:
    """g of the reconstruction: as recorded in /rollover/data_quality (the end-condition
    status of the batch command), else specific force minus gravity-free acceleration, world z
    (which an end-condition correction would shift)."""
    from rollover_kinematics.core import quaternion as quat
    from rollover_kinematics.io.diagnostics import END_CONDITION_STATUS
    for status in quality or ():
        recorded = dict(status.values).get('gravity_m_s2')
        if status.name == END_CONDITION_STATUS and recorded is not None:
            return float(recorded)
    if series.specific_force_base is None:
        return STANDARD_GRAVITY
    f_z = quat.rotate(series.q_world_base, series.specific_force_base)[:, 2]
    g = float(np.median(f_z - series.accel_world[:, 2]))
    return g if 9.0 < g < 10.5 else STANDARD_GRAVITY


def summary_rows(series: ResultSeries, truth, gravity: float, truth_bag=None):
    """(label, value) rows of the summary table; the numbers also appear in index.html."""
    from rollover_kinematics.core.summary import motion_summary, truth_errors

    motion = motion_summary(series.kinematics())
    step = float(np.median(np.diff(series.t))) if len(series.t) > 1 else float('nan')
    peak_a = float(np.max(np.linalg.norm(series.accel_world, axis=1)))
    rows = [('source bag', series.source),
            ('samples', f'{len(series.t)}'),
            ('sample rate', f'{1.0 / step:.6g} Hz' if step > 0 else 'n/a'),
            ('duration', f'{motion.duration_s:.3f} s'),
            ('peak roll rate', f'{motion.peak_roll_rate_deg_s:.1f} deg/s'),
            ('number of rolls (net roll / 360 deg)', f'{motion.rolls:.2f}'),
            ('maximum CG displacement', f'{motion.max_displacement_m:.3f} m'),
            ('final CG position (x, y, z, world ENU)',
             ', '.join(f'{v:.3f}' for v in motion.final_position_m) + ' m'),
            ('peak CG acceleration (gravity removed)', f'{peak_a / gravity:.2f} g'),
            ('initial Euler parameters q0..q3 (paper)',
             ', '.join(f'{round(v, 7) + 0.0:.7f}' for v in series.paper_euler_parameters[0])),
            ('gravity used by the reconstruction', f'{gravity:.5f} m/s^2')]
    if truth is not None:
        from rollover_kinematics.core.summary import Truth
        full = Truth(series.stamps_ns[truth.rows], truth.position_world, truth.q_world_base,
                     np.zeros_like(truth.position_world), np.zeros_like(truth.position_world),
                     truth.accel_world)
        first, last = ((series.stamps_ns[truth.rows[[0, -1]]] - series.stamps_ns[0])
                       * 1e-9).tolist()
        at = tuple(s for s in (1.0, 2.0, 3.0) if s < min(motion.duration_s, last))
        err = truth_errors(series.kinematics(), full, at)
        rows.append(('truth', str(truth.source)))
        for s, o, d in zip(err.at_s, err.orientation_deg, err.displacement_m):
            rows.append((f'max error up to t = {s:.1f} s', f'{o:.3g} deg, {d:.3g} m'))
        span = ('max error, whole record' if len(truth.rows) == len(series.stamps_ns) else
                f"max error over the truth's {first:g} to {last:g} s")
        rows.append((span, f'{err.orientation_full_deg:.3g} deg, {err.displacement_full_m:.3g} m'))
    elif truth_bag is None:
        rows.append(('truth', 'none in the bag (give --truth SIM_BAG to compare)'))
    return rows


def _numbers(text: str) -> list[float]:
    return [float(v) for v in text.split()]


def _end_condition_row(status) -> tuple[str, str]:
    values = dict(status.values)
    if values.get('end_condition') != 'rest':
        return ('end condition (drift control)', f"{values.get('end_condition', 'none')}: "
                'velocity and displacement as integrated')
    t1, t2 = _numbers(values['end_window_s'])
    bias, bias_g = _numbers(values['accel_bias_m_s2']), _numbers(values['accel_bias_g'])
    text = (f"rest in [{t1:.3f}, {t2:.3f}] s "
            f"({'detected' if values['end_window_detected'] == 'true' else 'end_window_s'}); "
            'velocity correction ' + ', '.join(f'{v:.4f}' for v in
                                              _numbers(values['velocity_correction_m_s']))
            + ' m/s; acceleration bias ' + ', '.join(f'{v:.5f}' for v in bias) + ' m/s^2 = '
            + ', '.join(f'{v * 1e3:.3f}' for v in bias_g) + ' mg; peak correction '
            f"{float(values['peak_accel_correction_m_s2']):.3g} m/s^2 (plausible up to "
            f"{values['plausible_accel_bias_m_s2']} m/s^2)")
    return ('end condition (drift control)', f'{status.level}: {text}')


def rest_rows(quality) -> list[tuple[str, str]]:
    """Summary rows of the end condition, the surveyed final position and the at-rest
    attitude checks, from the /rollover/data_quality statuses (io/diagnostics.py)."""
    from rollover_kinematics.io.diagnostics import END_CONDITION_STATUS, REST_ATTITUDE_STATUS

    statuses = {status.name: status for status in quality or ()}
    missing = 'not recorded in /rollover/data_quality'
    rows = []
    end = statuses.get(END_CONDITION_STATUS)
    rows.append(_end_condition_row(end) if end is not None
                else ('end condition (drift control)', missing))
    values = dict(end.values) if end is not None else {}
    if 'final_position_world_m' in values:
        before = _numbers(values['residual_before_correction_m'])
        rows.append(('final position: survey, residual before correction',
                     ', '.join(f'{v:.3f}' for v in _numbers(values['final_position_world_m']))
                     + ' m; ' + ', '.join(f'{v:.4f}' for v in before)
                     + f' m (|{float(np.linalg.norm(before)):.4f}| m)'))
    for window in ('bias window', 'end window'):
        status = statuses.get(REST_ATTITUDE_STATUS.format(window=window))
        label = f'at-rest attitude check, {window}'
        if status is None:
            rows.append((label, missing))
            continue
        check = dict(status.values)
        if 'angle_deg' not in check:
            rows.append((label, status.message))
            continue
        a, b = _numbers(check['window_s'])
        rows.append((label, f"{status.level}: {float(check['angle_deg']):.3f} deg between "
                            f'measured specific force and reconstructed gravity in '
                            f"[{a:.3f}, {b:.3f}] s (warn above {check['warn_deg']} deg)"))
    return rows


def provenance_rows(series: ResultSeries) -> tuple[list[tuple[str, str]],
                                                   list[tuple[str, str]]]:
    """(record rows, parameter rows) of the bag's provenance record for index.html."""
    from rollover_kinematics.io.provenance import params_of, summary_lines

    record = series.provenance
    rows = [('time axis', series.timing.text)]
    for line in summary_lines(record):
        label, _, value = line.partition(': ')
        rows.append((label.strip(), value) if value else ('', line.strip()))
    params = params_of(record, f'{series.source}: its provenance record')
    if params is None:
        return rows, []
    return rows, [(name, _value_text(getattr(params, name))) for name in PARAM_NAMES]


def _value_text(value) -> str:
    if isinstance(value, tuple):
        return '[' + ', '.join(f'{v:g}' if isinstance(v, float) else str(v) for v in value) + ']'
    if isinstance(value, bool):
        return str(value).lower()
    return f'{value:g}' if isinstance(value, float) else str(value)


def _notes(series: ResultSeries) -> list[str]:
    notes = []
    if series.timing.from_t0 and series.t[0] != 0.0:
        notes.append(f'the figures count time from T0; the times in the data-quality statuses '
                     f'count from the first sample, t = {series.t[0]:.6g} s from T0')
    if series.specific_force_base is None:
        notes.append('no /rollover/imu_filtered at the result stamps: the figure with and '
                     'without gravity removal is left out')
    return notes


def _not_a_report_dir(out_dir: Path) -> str | None:
    """Why an existing `out_dir` may not be replaced by a report (None: it may)."""
    if not out_dir.is_dir() or out_dir.is_symlink():
        return f'refusing to replace {out_dir}: not a directory'
    if not (out_dir / 'index.html').exists() and any(out_dir.iterdir()):
        return (f'refusing to replace {out_dir}: not a report directory (no index.html) '
                'and not empty')
    return None


def _figures(data, as_read, out_dir: Path, bag, filmstrip_step_s: float) -> list:
    """Draw every figure into `out_dir` (`data` in the report's frame, `as_read` REP-103 for
    the filmstrip, whose box is drawn in ENU); (file, caption) of each drawn."""
    from rollover_kinematics.report import figures as fg
    from rollover_kinematics.report.html import Figure

    text = data.text
    world = 'world ENU' if data.frame == 'rep103' else 'SAE J211 world (z down)'
    marked = ('; shaded: bias window, dotted: detected impacts'
              if data.marks.bias_window is not None or data.marks.impacts is not None else '')
    drawn = [
        (fg.euler_parameters(data, out_dir), "Euler parameters q0..q3 against time (the "
         "paper's convention, conjugate of q_world_base)"),
        (fg.cg_displacement(data, out_dir), f'CG displacement X, Y, Z, {world}'),
        (fg.euler_angles(data, out_dir), 'ZYX Euler angles roll, pitch, yaw (deg'
         f"{'' if data.frame == 'rep103' else ', SAE J211'})"),
        (fg.velocity(data, out_dir), f'CG velocity, {world} (m/s)'),
        (fg.acceleration(data, out_dir), f'CG acceleration, gravity removed, {text.world} '
         f"(g, {fg.cfc_text(data, 'accel')})"),
        (fg.angular_rate(data, out_dir), f"angular rates, {text.body} (deg/s, "
         f"{fg.cfc_text(data, 'gyro')})"),
        (fg.gravity_removal(data, out_dir), 'vertical acceleration, velocity and displacement '
         'with and without gravity removal (without: /rollover/imu_filtered specific force '
         f'rotated to world; {world})'),
        (fg.filmstrip(as_read, out_dir, filmstrip_step_s), 'attitude filmstrip: the vehicle '
         'as a box at key times, seen from behind the initial heading; roof red, floor and '
         'wheels dark, sides blue (drawn in REP-103 world, z up, whatever --frame)'),
        (fg.truth_errors(data, out_dir), 'errors against truth: attitude (deg) and CG '
         'displacement (m)'),
        (fg.validation(data, out_dir, bag), "validation as in the paper (section 4.1): the "
         "second accelerometer integrated on its own against the rigid-body prediction "
         "of its point"),
    ]
    return [Figure(name, caption + (marked if name != 'attitude_filmstrip.png' else ''))
            for name, caption in drawn if name is not None]


def marks_rows(data) -> list[tuple[str, str]]:
    """Summary rows: the figures' frame, the bias window drawn and the impacts found."""
    from rollover_kinematics.report.data import FRAME_TEXT
    marks = data.marks
    window = ('not drawn: ' + marks.bias_source if marks.bias_window is None else
              f'[{marks.bias_window[0]:.3f}, {marks.bias_window[1]:.3f}] s '
              f'({marks.bias_source}), shaded in the time-series figures')
    count = 'none' if marks.impacts is None else f'{marks.impacts.times_s.size}'
    return [('frame of the figures', f'{data.frame}: {FRAME_TEXT[data.frame].axes}'),
            ('bias window', window),
            ('impacts detected', f'{count}: {marks.impact_text}')]


def impact_table(data):
    """The impact table of index.html (report/html.py ImpactTable)."""
    from rollover_kinematics.report.html import ImpactTable
    from rollover_kinematics.report.marks import impact_rows
    return ImpactTable(data.marks.impact_text, data.time_label,
                       impact_rows(data.marks, data.gravity))


def write_report(bag, out_dir, *, truth_bag=None, overwrite: bool = False,
                 filmstrip_step_s: float = 0.25, frame: str = 'rep103',
                 impact_threshold_g: float = IMPACT_THRESHOLD_G,
                 impact_separation_s: float = IMPACT_MIN_SEPARATION_S) -> Path:
    """Write the figures and index.html into `out_dir`; returns the index.html path.

    `frame`: 'rep103' (the bag's, FLU / ENU) or 'j211' (z down) for the figures (report/
    data.py); impacts (core/impacts.py): |specific force| peaks above (1 + threshold) g,
    at least `impact_separation_s` (s) apart.

    Raises:
        ExportError: Not a reconstruction bag (see exporters.read_results).
        OutputError: Output exists without `overwrite` (or appeared meanwhile), is not a
            report directory, or is (inside) an input bag.
        ReportError: Truth bag without truth, a bad --frame ...
        ParamError: A bad impact threshold or separation.
        BagError: A bag cannot be read.

    """
    from rollover_kinematics.io.provenance import params_of
    from rollover_kinematics.report import figures as fg
    from rollover_kinematics.report.data import frame_name, in_frame
    from rollover_kinematics.report.html import render_index
    from rollover_kinematics.report.marks import report_marks

    out_dir = Path(out_dir)
    if not filmstrip_step_s > 0:
        raise ReportError(f'--filmstrip-step must be positive, got {filmstrip_step_s}')
    frame = frame_name(frame)
    check_impact_options(impact_threshold_g, impact_separation_s,
                         ('--impact-threshold', '--impact-separation'))
    check_output(out_dir, (bag, truth_bag), overwrite, _not_a_report_dir)
    parent = out_dir.parent
    if not parent.is_dir():
        raise ReportError(f'{out_dir}: directory {parent} does not exist')
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ReportError('report needs matplotlib: pip install matplotlib') from None
    series = read_results(bag)
    truth = _truth_series(series, truth_bag if truth_bag is not None else bag)
    if truth_bag is not None and truth is None:
        raise ReportError(f'truth bag {truth_bag} has no /truth/odometry and /truth/accel')
    quality = read_quality(bag)
    gravity = gravity_used(series, quality)
    record_rows, parameter_rows = provenance_rows(series)
    params = params_of(series.provenance, f'{bag}: its provenance record')
    marks = report_marks(series, params, quality, gravity, impact_threshold_g,
                         impact_separation_s)
    as_read = fg.ReportData(series, truth, gravity, params, marks)
    data = in_frame(as_read, frame)

    tmp = Path(tempfile.mkdtemp(prefix=f'.{out_dir.name}.partial-', dir=parent))
    try:
        figures = _figures(data, as_read, tmp, bag, filmstrip_step_s)
        rows = (summary_rows(series, truth, gravity, truth_bag) + rest_rows(quality)
                + marks_rows(data))
        html = render_index(f'Rollover reconstruction report: {Path(series.source).name}',
                            rows, quality, figures, _notes(series), record_rows, parameter_rows,
                            impact_table(data))
        (tmp / 'index.html').write_text(html, encoding='utf-8')
        tmp.chmod(0o755)
        publish_dir(tmp, out_dir, overwrite, _not_a_report_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir / 'index.html'

