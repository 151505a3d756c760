"""The report's markers (bias window, detected impacts, the impact table), its J211 frame
option, and the report on a bag repaired by `recover` (issues 9 and 13)."""
from __future__ import annotations

import re
import shutil

import numpy as np
import pytest

from rollover_kinematics.commands.main import main
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.constants import STANDARD_GRAVITY as G
from rollover_kinematics.io.exporters import read_results

pytest.importorskip('matplotlib')

# curb_trip, 1.5 s: two impacts in the record, the first pulse of each doublet the highest
# (sim/scenarios.py: release 0.5 s; impacts (0, 0.08 s) and (0.55, 0.09 s), pulses 60 % of
# the window wide): peaks at 0.5 + 0.024 s and 1.05 + 0.027 s.
CURB_PEAKS_S = (0.524, 1.077)
CURB_BIAS_WINDOW_S = (0.0, 0.3)


@pytest.fixture(scope='module')
def curb(tmp_path_factory):
    """(sim bag, reconstruction bag) of a 1.5 s curb trip with realistic sensor errors."""
    root = tmp_path_factory.mktemp('marks')
    sim, rec, params = root / 'sim', root / 'rec', root / 'curb.yaml'
    assert main(['simulate', '--scenario', 'curb_trip', '--duration', '1.5', '--noise',
                 'realistic', '-o', str(sim), '--params-out', str(params)]) == 0
    assert main(['reconstruct', str(sim), '-o', str(rec), '--params', str(params),
                 '--quiet']) == 0
    return sim, rec


def _data(bag, truth_bag=None):
    """ReportData of a bag as write_report builds it, REP-103."""
    from rollover_kinematics.io.provenance import params_of
    from rollover_kinematics.report import _truth_series, gravity_used, read_quality
    from rollover_kinematics.report.data import ReportData
    from rollover_kinematics.report.marks import report_marks

    series = read_results(bag)
    quality = read_quality(bag)
    gravity = gravity_used(series, quality)
    params = params_of(series.provenance)
    truth = _truth_series(series, truth_bag) if truth_bag is not None else None
    return ReportData(series, truth, gravity, params,
                      report_marks(series, params, quality, gravity, 2.0, 0.05))


def test_marks_of_a_reconstruction_are_its_bias_window_and_impacts(curb):
    _sim, rec = curb
    marks = _data(rec).marks
    assert marks.bias_window == pytest.approx(CURB_BIAS_WINDOW_S)
    assert 'provenance record' in marks.bias_source
    assert marks.impacts is not None
    np.testing.assert_allclose(marks.impacts.times_s, CURB_PEAKS_S, atol=0.002)
    assert np.all(marks.impacts.peaks_m_s2 > 10 * G) and np.all(marks.impacts.peaks_m_s2 < 20 * G)
    assert marks.impact_text.startswith('peaks of |specific force| above 3 g (2 g above')
    assert '/rollover/imu_filtered, CFC 60 as recorded' in marks.impact_text


def test_draw_marks_shades_the_window_and_draws_a_line_per_impact(curb):
    from rollover_kinematics.report.figures import pyplot
    from rollover_kinematics.report.marks import draw_marks

    marks = _data(curb[1]).marks
    plt = pyplot()
    fig, ax = plt.subplots()
    draw_marks(ax, marks, label=True)
    (span,) = ax.patches
    x0, x1 = span.get_x(), span.get_x() + span.get_width()          # a Rectangle
    assert (x0, x1) == pytest.approx(CURB_BIAS_WINDOW_S)
    lines = [line.get_xdata()[0] for line in ax.lines]
    np.testing.assert_allclose(lines, marks.impacts.times_s)
    labels = ax.get_legend_handles_labels()[1]
    assert labels == ['bias window', 'impact']
    plt.close(fig)


def test_the_report_lists_the_impacts_and_says_the_window(curb, tmp_path):
    _sim, rec = curb
    out = tmp_path / 'report'
    assert main(['report', str(rec), '-o', str(out)]) == 0
    html = (out / 'index.html').read_text()
    assert '<h2>Impacts</h2>' in html and 'id="impacts"' in html
    rows = re.findall(r'<tr><td class="num">(\d+)</td><td class="num">([0-9.]+)</td>'
                      r'<td class="num">([0-9.]+)</td></tr>', html)
    assert [int(n) for n, _, _ in rows] == [1, 2]
    np.testing.assert_allclose([float(t) for _, t, _ in rows], CURB_PEAKS_S, atol=0.002)
    marks = _data(rec).marks
    assert [float(g) for _, _, g in rows] == pytest.approx(
        list(np.round(marks.impacts.peaks_m_s2 / G, 2)), abs=0.006)
    assert ('<tr><th>bias window</th><td class="num">[0.000, 0.300] s (bias_window_s of the '
            'bag&#x27;s provenance record), shaded in the time-series figures') in html
    assert '<th>impacts detected</th><td class="num">2: peaks of' in html
    assert 'shaded: bias window, dotted: detected impacts' in html
    # a higher threshold leaves only the second (16 g); a wider separation than the record
    # keeps the highest only, too
    for option in (['--impact-threshold', '14'], ['--impact-separation', '2']):
        other = tmp_path / option[0].strip('-')
        assert main(['report', str(rec), '-o', str(other), *option]) == 0
        found = re.findall(r'<tr><td class="num">\d+</td><td class="num">([0-9.]+)</td>',
                           (other / 'index.html').read_text())
        assert [float(t) for t in found] == pytest.approx([CURB_PEAKS_S[1]], abs=0.002)


@pytest.mark.parametrize('args, word', [
    (['--impact-threshold', '0'], '--impact-threshold must be a positive number of g'),
    (['--impact-threshold', 'nan'], '--impact-threshold must be a positive number of g'),
    (['--impact-separation', '-0.1'], '--impact-separation must be a finite number of s')])
def test_bad_impact_options_are_one_line_exit_2(curb, tmp_path, capsys, args, word):
    assert main(['report', str(curb[1]), '-o', str(tmp_path / 'r'), *args]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and word in err
    assert not (tmp_path / 'r').exists()


def test_a_bad_frame_is_refused_by_the_parser(curb, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(['report', str(curb[1]), '-o', str(tmp_path / 'r'), '--frame', 'ned'])
    assert exit_.value.code == 2
    assert "argument --frame: invalid choice: 'ned'" in capsys.readouterr().err


def test_j211_data_are_the_rep103_data_with_y_and_z_negated(curb):
    """A value known in REP-103 (FLU / ENU) appears with y and z negated in J211, in every
    figure's data; Euler angles are those of the J211 quaternion; labels say J211."""
    from rollover_kinematics.report import figures as fg
    from rollover_kinematics.report.data import in_frame

    sim, rec = curb
    flu = _data(rec, sim)
    j211 = in_frame(flu, 'j211')
    assert (flu.frame, j211.frame) == ('rep103', 'j211')
    flip = np.array([1.0, -1.0, -1.0])
    # known values: the initial velocity (0, -6, 0) m/s ENU (sliding to the right), and the
    # specific force at rest, (0, 0, +1 g) FLU
    v0_flu = fg.velocity_panels(flu).values[0, :3]
    v0_j211 = fg.velocity_panels(j211).values[0, :3]
    np.testing.assert_allclose(v0_flu, [0.0, -6.0, 0.0], atol=0.01)
    np.testing.assert_allclose(v0_j211, [0.0, 6.0, 0.0], atol=0.01)
    f0 = j211.series.specific_force_base[:1000].mean(axis=0)
    np.testing.assert_allclose(f0, [0.0, 0.0, -G], atol=0.05)
    for panels in (fg.displacement_panels, fg.acceleration_panels, fg.angular_rate_panels):
        a, b = panels(flu), panels(j211)
        np.testing.assert_array_equal(b.values, a.values * flip)
        assert a.name == b.name
        if a.truth is not None:
            np.testing.assert_array_equal(b.truth, a.truth * flip)
        assert all('J211' in label for label in b.ylabels), b.ylabels
        assert not any('J211' in label for label in a.ylabels), a.ylabels
        assert 'SAE J211' in b.title and 'J211' not in a.title
    speed = fg.velocity_panels(j211)
    np.testing.assert_array_equal(speed.values[:, 3], fg.velocity_panels(flu).values[:, 3])
    # Euler angles: roll kept, pitch and yaw negated, = ZYX of the J211 quaternion
    ang_flu, ang_j211 = fg.euler_angle_panels(flu), fg.euler_angle_panels(j211)
    np.testing.assert_allclose(ang_j211.values, ang_flu.values * flip, atol=1e-9)
    np.testing.assert_allclose(ang_j211.truth, ang_flu.truth * flip, atol=1e-9)
    rpy = quat.to_rpy(j211.series.q_world_base)
    np.testing.assert_allclose(np.sin(rpy - j211.series.rpy), 0.0, atol=1e-6)
    # q_world_base (w, x, y, z) -> (w, x, -y, -z)
    np.testing.assert_allclose(j211.series.q_world_base,
                               flu.series.q_world_base * np.array([1, 1, -1, -1]), atol=1e-12)
    assert j211.text.axes.startswith('SAE J211') and j211.text.up == -1.0
    assert j211.marks is flu.marks                      # times do not depend on the frame


def test_the_j211_report_says_its_frame(curb, tmp_path):
    from PIL import Image

    sim, rec = curb
    out = tmp_path / 'j211'
    assert main(['report', str(rec), '-o', str(out), '--frame', 'j211', '--truth', str(sim)]) == 0
    for name in ('cg_displacement.png', 'velocity.png', 'cg_acceleration.png', 'angular_rate.png',
                 'euler_angles.png', 'gravity_removal.png', 'truth_errors.png'):
        with Image.open(out / name) as image:
            title = image.text['Title']
        assert '(SAE J211: world x initial heading / y right / z down, body x fwd / y right / ' \
               'z down)' in title, (name, title)
    with Image.open(out / 'attitude_filmstrip.png') as image:     # drawn in REP-103 always
        assert '(REP-103: world ENU' in image.text['Title']
    html = (out / 'index.html').read_text()
    assert '<th>frame of the figures</th><td class="num">j211: SAE J211' in html
    assert 'CG displacement X, Y, Z, SAE J211 world (z down)' in html
    assert main(['report', str(rec), '-o', str(tmp_path / 'flu'), '--frame', 'flu']) == 0
    assert '<th>frame of the figures</th><td class="num">rep103: REP-103' in \
        (tmp_path / 'flu' / 'index.html').read_text()


# --------------------------------------------------------------------------- recovered bags
def _cut_partial(bag, tmp_path, name: str, share: float):
    """A copy of `bag`'s MCAP as a killed recorder leaves it (no metadata.yaml), cut to
    `share` of its length."""
    partial = tmp_path / f'{name}.partial-1'
    partial.mkdir()
    (mcap,) = bag.glob('*.mcap')
    target = partial / mcap.name
    shutil.copyfile(mcap, target)
    with target.open('r+b') as f:
        f.truncate(int(mcap.stat().st_size * share))
    return partial


def test_report_on_a_cut_and_recovered_reconstruction(curb, tmp_path, capsys):
    """The output of `reconstruct` cut half-way (its provenance record and
    /rollover/data_quality, written at the end, are lost), recovered: the report builds, says
    that the bias window is not known, and finds the impacts before the cut."""
    _sim, rec = curb
    partial = _cut_partial(rec, tmp_path, 'cut', 0.5)
    assert main(['recover', str(partial)]) == 0
    bag = tmp_path / 'cut'
    capsys.readouterr()
    assert main(['report', str(bag), '-o', str(tmp_path / 'report')]) == 0
    html = (tmp_path / 'report' / 'index.html').read_text()
    series = read_results(bag)
    assert 0.2 < series.t[-1] < 1.4                         # a part of the 1.5 s only
    assert 'none recorded in the bag' in html              # no provenance record
    assert ('<tr><th>bias window</th><td class="num">not drawn: not recorded in the bag (no '
            'provenance record, no bias-window status)') in html
    kept = [t for t in CURB_PEAKS_S if t < series.t[-1] - 0.05]
    found = re.findall(r'<tr><td class="num">\d+</td><td class="num">([0-9.]+)</td>', html)
    assert [float(t) for t in found] == pytest.approx(kept, abs=0.002) and kept
    assert len(list((tmp_path / 'report').glob('*.png'))) == 8


def _killed_recording(rec, tmp_path):
    """What `run`'s recorder leaves when killed: the CG topics written as they stream (many
    small chunks), no /rollover/data_quality (the graph writes it at the end), no record."""
    from rollover_kinematics.io.bag import list_topics, read_topic_raw
    from rollover_kinematics.io.mcap_writer import Rosbag2McapWriter

    topics = {t: read_topic_raw(rec, t) for t in list_topics(rec)
              if t.startswith('/rollover/') and t not in ('/rollover/data_quality',
                                                          '/rollover/vehicle')}
    writer = Rosbag2McapWriter(tmp_path / 'killed', chunk_size=256 * 1024)
    writer.open()
    for topic, (_, _, msgtype) in topics.items():
        writer.add_topic(topic, msgtype)
    n = min(len(stamps) for stamps, _, _ in topics.values())
    for k in range(0, n, 1000):
        for topic, (stamps, payloads, _) in topics.items():
            writer.write_batch(topic, stamps[k:k + 1000], payloads[k:k + 1000])
        writer.flush()
    partial = writer.partial
    writer.file.close()                                     # killed: no summary
    writer.file = writer.partial = None
    (mcap,) = partial.glob('*.mcap')
    with mcap.open('r+b') as f:
        f.truncate(int(mcap.stat().st_size * 0.6))
    return partial


def test_report_on_a_recovered_recording_without_data_quality(curb, tmp_path, capsys):
    _sim, rec = curb
    partial = _killed_recording(rec, tmp_path)
    assert main(['recover', str(partial), '-o', str(tmp_path / 'bag')]) == 0
    bag = tmp_path / 'bag'
    kept = int(re.search(r'/rollover/odometry (\d+)', capsys.readouterr().out).group(1))
    assert 1000 <= kept < len(read_results(rec).t)
    assert main(['report', str(bag), '-o', str(tmp_path / 'report')]) == 0
    html = (tmp_path / 'report' / 'index.html').read_text()
    assert 'The bag has no /rollover/data_quality topic.' in html
    assert ('<tr><th>bias window</th><td class="num">not drawn: not recorded in the bag (no '
            'provenance record, no bias-window status)') in html
    assert '<th>end condition (drift control)</th><td class="num">not recorded' in html
    assert re.search(r'<th>impacts detected</th><td class="num">[12]: ', html)
    assert 'its class not recorded in the bag' in html
    assert main(['report', str(bag), '-o', str(tmp_path / 'j211'), '--frame', 'j211']) == 0


def test_report_on_a_recovered_bag_without_results_is_one_line_exit_2(curb, tmp_path, capsys):
    """Cut before the first complete chunk of results: recover keeps the topics but no
    messages; report refuses in one line naming what is missing."""
    partial = _cut_partial(curb[1], tmp_path, 'early', 0.01)
    assert main(['recover', str(partial)]) == 0
    capsys.readouterr()
    assert main(['report', str(tmp_path / 'early'), '-o', str(tmp_path / 'report')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and '/rollover/odometry' in err and 'no messages' in err
    assert 'Traceback' not in err and not (tmp_path / 'report').exists()
