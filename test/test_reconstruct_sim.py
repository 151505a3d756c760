"""End to end on the simulated dolly rollover: simulate -> bag -> reconstruct -> bag -> truth.

Issue targets over the first 3 s: no noise <= 0.001 deg and <= 5 mm; realistic noise
<= 0.05 deg and <= 0.06 m. The full-record figures are printed (pytest -s shows them).
"""
import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.io.outputs import read_truth
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.io import cdr, outputs
from rollover_kinematics.io.bag import read_topic_raw
from rollover_kinematics.io.params import default_config_path
from rollover_kinematics.core.summary import truth_errors

OUTPUT_TOPICS = {
    outputs.IMU_FILTERED_TOPIC: cdr.IMU, outputs.ODOMETRY_TOPIC: cdr.ODOMETRY,
    outputs.ACCEL_TOPIC: cdr.ACCEL_STAMPED, outputs.ACCEL_BODY_TOPIC: cdr.ACCEL_STAMPED,
    outputs.EULER_TOPIC: cdr.VECTOR3_STAMPED,
    '/rollover/data_quality': 'diagnostic_msgs/msg/DiagnosticArray',
    '/tf': 'tf2_msgs/msg/TFMessage',          # io/visual: world -> base_link per sample
    '/tf_static': 'tf2_msgs/msg/TFMessage',
    '/rollover/vehicle': 'visualization_msgs/msg/MarkerArray',
}


@pytest.fixture(scope='module', params=['none', 'realistic'])
def reconstructed(request, tmp_path_factory):
    work = tmp_path_factory.mktemp(f'sim-{request.param}')
    simulate_bag(work / 'sim', 10_000.0, 6.0, request.param, seed=0)
    result = reconstruct_bag(work / 'sim', work / 'out', default_config_path(), '/imu/data_raw',
                             quiet=True)
    return request.param, work, result


def test_errors_against_truth_within_targets(reconstructed):
    noise, work, result = reconstructed
    truth = read_truth(work / 'sim')
    errors = truth_errors(result.kinematics, truth, at_s=(1.0, 2.0, 3.0))
    print(f'\n{noise}: errors up to 1/2/3 s: {errors.orientation_deg} deg, '
          f'{errors.displacement_m} m; full record {errors.orientation_full_deg:.6f} deg, '
          f'{errors.displacement_full_m:.6f} m')
    limit_deg, limit_m = (0.001, 0.005) if noise == 'none' else (0.05, 0.06)
    assert errors.orientation_deg[2] <= limit_deg
    assert errors.displacement_m[2] <= limit_m
    # the truth really is a rollover: the comparison is not trivial
    roll = np.unwrap(quat.to_rpy(truth.q_world_base)[:, 0])
    assert roll[-1] - roll[0] > np.radians(900)


def test_output_bag_topics_stamps_and_frames(reconstructed):
    _, work, result = reconstructed
    stamps = result.kinematics.stamps_ns
    with AnyReader([work / 'out']) as reader:
        found = {c.topic: c.msgtype for c in reader.connections}
        assert found == OUTPUT_TOPICS
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts.pop('/rollover/data_quality') == 1
        assert counts.pop('/tf_static') == counts.pop('/rollover/vehicle') == 1
        assert set(counts.values()) == {len(stamps)}
        quality = [c for c in reader.connections if c.topic == '/rollover/data_quality']
        (_, _, raw), = reader.messages(connections=quality)
        array = reader.deserialize(raw, 'diagnostic_msgs/msg/DiagnosticArray')
        offsets = {kv.key: kv.value for kv in array.status[1].values}
        np.testing.assert_allclose([float(v) for v in offsets['gyro_bias_rad_s'].split()],
                                   result.offsets.gyro_bias, rtol=1e-8, atol=1e-15)
        odom = [c for c in reader.connections if c.topic == outputs.ODOMETRY_TOPIC]
        for index, (_, timestamp, raw) in enumerate(reader.messages(connections=odom)):
            msg = reader.deserialize(raw, cdr.ODOMETRY)
            if index in (0, 12_345):
                assert timestamp == stamps[index]
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamps[index]
                assert (msg.header.frame_id, msg.child_frame_id) == ('world', 'base_link')
                q = result.kinematics.q_world_base[index]
                o = msg.pose.pose.orientation
                np.testing.assert_allclose([o.w, o.x, o.y, o.z], q, atol=1e-15)
            if index > 12_345:
                break
    with open(next((work / 'out').glob('*.mcap')), 'rb') as stream:
        summary = make_reader(stream).get_summary()
        assert summary.statistics.message_count == 6 * len(stamps) + 3  # + 3 single messages


def test_odometry_twist_is_in_base_link_and_position_starts_at_zero(reconstructed):
    _, work, result = reconstructed
    odom = cdr.decode_odometry(read_topic_raw(work / 'out', outputs.ODOMETRY_TOPIC)[1])
    np.testing.assert_allclose(odom.position[0], 0.0, atol=1e-12)
    velocity_world = quat.rotate(outputs.wxyz(odom.orientation), odom.linear)
    np.testing.assert_allclose(velocity_world, result.kinematics.velocity_world, atol=1e-9)
    np.testing.assert_allclose(velocity_world[0], [0.0, -13.408, 0.0], atol=1e-9)


def test_cli_reconstruct_refuses_existing_output_and_names_missing_topic(tmp_path, capsys):
    simulate_bag(tmp_path / 'sim', 10_000.0, 0.5, 'none', 0)
    args = ['reconstruct', str(tmp_path / 'sim'), '-o', str(tmp_path / 'out'), '--quiet',
            '--params', str(default_config_path())]
    assert main(args) == 0
    assert main(args) == 2
    assert 'exists' in capsys.readouterr().err
    assert main(args + ['--force']) == 0
    assert main(args + ['--force', '--imu-topic', '/imu/nope']) == 2
    err = capsys.readouterr().err
    assert '/imu/nope' in err and '/imu/data_raw' in err


def test_cli_help_on_every_subcommand(capsys):
    from rollover_kinematics.commands.main import build_parser
    commands = build_parser()._subparsers._group_actions[0].choices
    assert {'simulate', 'reconstruct', 'demo', 'import', 'export', 'report', 'run'} <= set(commands)
    for command in commands:
        with pytest.raises(SystemExit) as info:
            main([command, '--help'])
        assert info.value.code == 0
        assert 'usage: rollover-kinematics ' + command in capsys.readouterr().out
