"""`rollover-kinematics report`: figures and index.html of a short simulated rollover."""
import re

import numpy as np
import pytest

from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.io.exporters import read_results
from rollover_kinematics.io.params import default_config_path

pytest.importorskip('matplotlib')

FIGURES = ('euler_parameters.png', 'cg_displacement.png', 'euler_angles.png', 'velocity.png',
           'cg_acceleration.png', 'angular_rate.png', 'gravity_removal.png',
           'attitude_filmstrip.png')
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def bags(sim_bag, rec_bag):
    return sim_bag, rec_bag          # conftest: 1 s at 10 kHz, reconstructed with j2114_dolly


def _check_png(path):
    import matplotlib.image as mpimg
    assert path.read_bytes()[:8] == PNG_MAGIC, path
    img = mpimg.imread(path)[..., :3]
    assert img.shape[0] > 300 and img.shape[1] > 500, path
    assert img.std() > 0.05, path                          # not a blank canvas
    not_white = np.any(img < 0.95, axis=-1).mean()
    assert 0.01 < not_white < 0.9, (path, not_white)       # drawn lines/faces, not a fill
    return img


@pytest.mark.slow
def test_report_with_truth(bags, tmp_path):
    from rollover_kinematics.core.pipeline import Kinematics
    from rollover_kinematics.core.summary import motion_summary

    sim, rec = bags
    out = tmp_path / 'report'
    assert main(['report', str(rec), '-o', str(out), '--truth', str(sim)]) == 0
    pngs = sorted(p.name for p in out.glob('*.png'))
    assert sorted((*FIGURES, 'truth_errors.png')) == pngs
    for name in pngs:
        _check_png(out / name)
    # the filmstrip draws the red roof
    film = _check_png(out / 'attitude_filmstrip.png')
    red = (film[..., 0] > 0.7) & (film[..., 1] < 0.3) & (film[..., 2] < 0.3)
    assert red.mean() > 0.002
    html = (out / 'index.html').read_text()
    for name in pngs:
        assert f'src="{name}"' in html and f'href="{name}"' in html
    s = read_results(rec)
    motion = motion_summary(Kinematics(s.stamps_ns, s.q_world_base, s.rpy, s.position_world,
                                       s.velocity_world, s.velocity_base, s.accel_world,
                                       s.accel_base, s.gyro_base))
    assert f'{motion.peak_roll_rate_deg_s:.1f} deg/s' in html
    assert f'{motion.rolls:.2f}' in html
    assert f'{motion.max_displacement_m:.3f} m' in html
    assert '0.9799247, -0.1993679' in html                    # initial Euler parameters
    assert 'data quality' in html and 'id="quality"' in html  # the DiagnosticArray's statuses
    assert re.search(r'max error, whole record</th><td class="num">[0-9.e-]+ deg', html)
    assert not list(tmp_path.glob('.report.*'))               # no temporary directory left


def test_a_truth_shorter_than_the_record_says_which_span_it_covers(bags, tmp_path):
    """Issue 14: the error over a truth that ends before the record is not 'whole record'."""
    from rollover_kinematics.io.bag import read_topic_raw
    from rollover_kinematics.io.cdr import CdrBlock
    from rollover_kinematics.io.mcap_writer import TopicArrays, write_rosbag2_mcap
    from rollover_kinematics.report import _truth_series, summary_rows

    sim, rec = bags
    topics = []
    for topic, msgtype in (('/truth/odometry', 'nav_msgs/msg/Odometry'),
                           ('/truth/accel', 'geometry_msgs/msg/AccelStamped')):
        log, payloads, _ = read_topic_raw(sim, topic)
        topics.append(TopicArrays(topic, msgtype, log[:6001],
                                  CdrBlock.from_messages(payloads[:6001])))
    write_rosbag2_mcap(tmp_path / 'short', topics)            # 0 to 0.6 s of a 1 s record
    series = read_results(rec)
    rows = dict(summary_rows(series, _truth_series(series, tmp_path / 'short'), 9.80665))
    assert "max error over the truth's 0 to 0.6 s" in rows and 'max error, whole record' \
        not in rows
    whole = dict(summary_rows(series, _truth_series(series, sim), 9.80665))
    assert 'max error, whole record' in whole        # the session bag: 1 s, truth throughout
    assert not any(label.startswith('max error over the truth') for label in whole)


@pytest.mark.slow
def test_report_without_truth_and_overwrite(bags, tmp_path, capsys):
    sim, rec = bags
    out = tmp_path / 'r'
    assert main(['report', str(rec), '-o', str(out)]) == 0
    assert not (out / 'truth_errors.png').exists()
    assert sorted(p.name for p in out.glob('*.png')) == sorted(FIGURES)
    assert 'give --truth' in (out / 'index.html').read_text()
    assert main(['report', str(rec), '-o', str(out)]) == 2
    assert 'exists already' in capsys.readouterr().err
    stamp = (out / 'index.html').stat().st_mtime_ns
    assert main(['report', str(rec), '-o', str(out), '--force', '--truth', str(sim)]) == 0
    assert (out / 'truth_errors.png').exists()
    assert (out / 'index.html').stat().st_mtime_ns >= stamp
    # errors: not a reconstruction bag, truth bag without truth, a non-report directory
    assert main(['report', str(sim), '-o', str(tmp_path / 'x')]) == 2
    assert '/rollover/odometry' in capsys.readouterr().err
    assert main(['report', str(rec), '-o', str(tmp_path / 'y'), '--truth', str(rec)]) == 2
    assert 'no /truth/odometry' in capsys.readouterr().err
    other = tmp_path / 'other'
    other.mkdir()
    (other / 'keep.txt').write_text('x')
    assert main(['report', str(rec), '-o', str(other), '--force']) == 2
    assert 'not a report directory' in capsys.readouterr().err
    assert (other / 'keep.txt').exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['other', 'r']


@pytest.mark.slow
def test_report_plots_the_validation_accelerometer(tmp_path):
    """The paper's validation: with a second accelerometer the report adds its figure."""
    sim, rec = tmp_path / 'sim', tmp_path / 'rec'
    simulate_bag(sim, 10000.0, 1.5, 'none', 0, validation_position=(1.2, 0.0, -0.1))
    params = tmp_path / 'params.yaml'
    params.write_text(default_config_path('j2114_dolly.yaml').read_text()
                      + '    validation_accel_topic: /imu/validation\n'
                        '    validation_accel_position_base: [1.2, 0.0, -0.1]\n')
    reconstruct_bag(sim, rec, params, '/imu/data_raw', quiet=True)
    index = main(['report', str(rec), '-o', str(tmp_path / 'report')])
    assert index == 0
    _check_png(tmp_path / 'report' / 'validation.png')
    assert 'validation.png' in (tmp_path / 'report' / 'index.html').read_text()


def _png_title(path):
    from PIL import Image
    with Image.open(path) as image:
        return image.text['Title']


def test_figure_titles_and_time_axes_come_from_the_bags_record(tmp_path):
    """A run made with CFC 100 on the rates (the drop test's class) says CFC 100, not the
    default 1000; the page shows the record and every parameter; a bag whose input knows T0
    has its time axes from T0."""
    from rollover_kinematics.io.provenance import time_base
    from rollover_kinematics.report import figures as fg
    from rollover_kinematics.report import provenance_rows

    sim, rec = tmp_path / 'sim', tmp_path / 'rec'
    simulate_bag(sim, 10000.0, 1.0, 'none', 0)
    params = tmp_path / 'cfc100.yaml'
    params.write_text(default_config_path('j2114_dolly.yaml').read_text()
                      + 'later:\n  ros__parameters:\n    gyro_cfc: 100.0\n    accel_cfc: 180.0\n')
    assert main(['reconstruct', str(sim), '-o', str(rec), '--params', str(params),
                 '--quiet']) == 0
    assert main(['report', str(rec), '-o', str(tmp_path / 'report')]) == 0
    assert _png_title(tmp_path / 'report' / 'angular_rate.png').startswith(
        'Angular rate, body frame (CFC 100) ')
    assert _png_title(tmp_path / 'report' / 'cg_acceleration.png').startswith(
        'CG acceleration, gravity removed, world frame (CFC 180) ')
    html = (tmp_path / 'report' / 'index.html').read_text()
    assert 'angular rates, body frame (deg/s, CFC 100)' in html and 'CFC 1000' not in html
    assert 'id="provenance"' in html and '<th>gyro_cfc</th><td class="num">100</td>' in html
    assert f'<th>command</th><td class="num">rollover-kinematics reconstruct {sim}' in html
    series = read_results(rec)
    assert fg.ReportData(series, None, 9.8).time_label == \
        'time (s from the first sample (2026-01-01T00:00:00Z))'
    record = dict(series.provenance, t0_stamp_ns=str(series.stamps_ns[0] - 250_000_000))
    timing = time_base(series.stamps_ns, record)
    with_t0 = series._replace(provenance=record, time=timing,
                              t=timing.seconds(series.stamps_ns))
    assert fg.ReportData(with_t0, None, 9.8).time_label == \
        'time (s from T0 (2025-12-31T23:59:59.75Z))'
    assert with_t0.t[0] == 0.25
    rows, parameters = provenance_rows(with_t0)
    assert rows[0] == ('time axis', with_t0.timing.text) and len(parameters) == 25
    # without a record: no class is claimed
    bare = fg.ReportData(series._replace(provenance=None), None, 9.8)
    assert fg.angular_rate_title(bare) == 'Angular rate, body frame (CFC not recorded in the bag)'
