"""Bad input to `rollover-kinematics reconstruct`: one clear line, exit 2, no output left."""
import numpy as np
import pytest

from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.io import cdr, outputs
from rollover_kinematics.io.mcap_writer import TopicArrays, write_rosbag2_mcap

G = 9.80665


def quiet_samples(n=5000, step_ns=100_000):
    stamps = 10**18 + np.arange(n, dtype=np.int64) * step_ns
    accel = np.tile([0.0, 0.0, G], (n, 1))
    return ImuSamples(stamps, np.zeros((n, 3)), accel)


def write_imu_bag(path, samples, topic='/imu/data_raw'):
    write_rosbag2_mcap(path, [outputs.imu_topic(topic, samples)])
    return path


def run(tmp_path, source, *extra, params=None):
    out = tmp_path / 'out'
    args = ['reconstruct', str(source), '-o', str(out), '--quiet']
    if params is not None:
        args += ['--params', str(params)]
    code = main(args + list(extra))
    return code, out


def assert_clean_failure(capsys, code, out, *fragments):
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith('rollover-kinematics reconstruct: error: ')
    assert err.count('\n') == 1, err
    for fragment in fragments:
        assert fragment in err, err
    assert not out.exists()
    assert not list(out.parent.glob(out.name + '.partial-*'))


def test_not_a_bag(tmp_path, capsys):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'this is not an mcap file at all')
    assert_clean_failure(capsys, *run(tmp_path, junk), str(junk))


def test_missing_input(tmp_path, capsys):
    assert_clean_failure(capsys, *run(tmp_path, tmp_path / 'nothing'), 'nothing')


def test_truncated_mcap_mid_chunk(tmp_path, capsys):
    bag = tmp_path / 'sim'
    simulate_bag(bag, 10_000.0, 1.0, 'none', 0)
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    assert_clean_failure(capsys, *run(tmp_path, bag), str(bag))


def test_empty_topic_and_missing_topic(tmp_path, capsys):
    bag = tmp_path / 'empty'
    write_rosbag2_mcap(bag, [TopicArrays('/imu/data_raw', cdr.IMU, np.empty(0, np.int64),
                                         cdr.encode_imu(np.empty(0, np.int64), 'base_link'))])
    assert_clean_failure(capsys, *run(tmp_path, bag), '/imu/data_raw')
    bag2 = write_imu_bag(tmp_path / 'other', quiet_samples(), topic='/imu/other')
    assert_clean_failure(capsys, *run(tmp_path, bag2), '/imu/data_raw', '/imu/other')


def test_wrong_message_type_on_the_topic(tmp_path, capsys):
    stamps = np.arange(10, dtype=np.int64)
    bag = tmp_path / 'wrongtype'
    write_rosbag2_mcap(bag, [TopicArrays('/imu/data_raw', cdr.VECTOR3_STAMPED, stamps,
                                         cdr.encode_vector3_stamped(stamps, 'x'))])
    assert_clean_failure(capsys, *run(tmp_path, bag), 'geometry_msgs/msg/Vector3Stamped')


def test_nan_samples_at_the_end_are_fatal(tmp_path, capsys):
    samples = quiet_samples()
    samples.accel[-5:, 1] = np.nan
    bag = write_imu_bag(tmp_path / 'nan', samples)
    assert_clean_failure(capsys, *run(tmp_path, bag), 'non-finite values in accel_y',
                         '/imu/data_raw')


def test_isolated_nan_is_bridged_and_reported(tmp_path, capsys):
    samples = quiet_samples()
    samples.gyro[3000, 0] = np.nan
    bag = write_imu_bag(tmp_path / 'nan1', samples)
    code, out = run(tmp_path, bag)
    assert code == 0 and out.exists()
    assert '1 non-finite values in gyro_x' in capsys.readouterr().err


def test_duplicate_stamps(tmp_path, capsys):
    samples = quiet_samples()
    samples.stamps_ns[2000] = samples.stamps_ns[1999]
    bag = write_imu_bag(tmp_path / 'dup', samples)
    assert_clean_failure(capsys, *run(tmp_path, bag), 'duplicate stamp at sample 2000')


def test_long_gap_is_fatal_unless_allowed(tmp_path, capsys):
    samples = quiet_samples()
    keep = np.r_[0:3000, 4000:5000]                      # 100 ms missing
    bag = write_imu_bag(tmp_path / 'gap', ImuSamples(*(a[keep] for a in samples)))
    assert_clean_failure(capsys, *run(tmp_path, bag), 'gap of 100.100 ms at 0.299900 s')
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    max_gap_s: 0.2\n')
    code, out = run(tmp_path, bag, params=params)
    assert code == 0 and out.exists()
    assert 'bridged 1000 samples' in capsys.readouterr().err


def test_non_uniform_rate(tmp_path, capsys):
    samples = quiet_samples()
    samples.stamps_ns[2500:] += 50_000
    bag = write_imu_bag(tmp_path / 'uneven', samples)
    assert_clean_failure(capsys, *run(tmp_path, bag), 'non-uniform sample rate')


def test_saturation_is_flagged(tmp_path, capsys):
    samples = quiet_samples()
    rng = np.random.default_rng(0)             # a sensor's noise: without it, the channels that
    samples.gyro[:] += rng.normal(0.0, 1e-3, samples.gyro.shape)   # stay constant while
    samples.accel[:] += rng.normal(0.0, 1e-2, samples.accel.shape)  # accel_x moves are stuck
    samples.accel[3000:3050, 0] = 980.0
    bag = write_imu_bag(tmp_path / 'sat', samples)
    code, _ = run(tmp_path, bag)
    assert code == 0
    assert 'accel_x saturated at 980 from 0.300000 to 0.304900 s' in capsys.readouterr().err


def test_bias_window_outside_the_data_and_with_motion(tmp_path, capsys):
    bag = write_imu_bag(tmp_path / 'short', quiet_samples(n=2000))
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    bias_window_s: [0.0, 0.5]\n')
    assert_clean_failure(capsys, *run(tmp_path, bag, params=params), 'lies outside the data')
    simulate_bag(tmp_path / 'sim', 10_000.0, 1.0, 'none', 0)
    params.write_text('/**:\n  ros__parameters:\n    bias_window_s: [0.3, 0.7]\n'
                      '    initial_orientation_rpy_deg: [23.0, 0.0, 0.0]\n')
    assert_clean_failure(capsys, *run(tmp_path, tmp_path / 'sim', params=params), 'contains motion')


@pytest.mark.parametrize('body,fragment', [
    ('gravty: 9.8', "unknown parameter 'gravty'"),
    ('accel_cfc: sixty', "'accel_cfc' must be a number"),
    ('gyro_cfc: 2000', 'CFC 2000 needs a sample rate of at least 20000 Hz'),
])
def test_bad_parameters(tmp_path, capsys, body, fragment):
    bag = write_imu_bag(tmp_path / 'ok', quiet_samples())
    params = tmp_path / 'p.yaml'
    params.write_text(f'/**:\n  ros__parameters:\n    {body}\n')
    assert_clean_failure(capsys, *run(tmp_path, bag, params=params), fragment)


def test_existing_output_refused_and_kept(tmp_path, capsys):
    bag = write_imu_bag(tmp_path / 'ok', quiet_samples())
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'precious.txt').write_text('keep me')
    code = main(['reconstruct', str(bag), '-o', str(out), '--quiet'])
    err = capsys.readouterr().err
    assert code == 2 and str(out) in err and 'exists' in err
    assert (out / 'precious.txt').read_text() == 'keep me'


def test_unwritable_destination(tmp_path, capsys):
    bag = write_imu_bag(tmp_path / 'ok', quiet_samples())
    blocker = tmp_path / 'file'
    blocker.write_text('a file, not a directory')
    code = main(['reconstruct', str(bag), '-o', str(blocker / 'out'), '--quiet'])
    err = capsys.readouterr().err
    assert code == 2 and str(blocker / 'out') in err
