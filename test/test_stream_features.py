"""The streaming graph has the batch command's data-quality rules, lever arm and body points.

Real multi-process graphs (loopback DDS, private domain) against `reconstruct`.
"""
import numpy as np
import pytest

from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.graph.runner import run_graph
from rollover_kinematics.io import cdr, outputs
from rollover_kinematics.io.bag import list_topics, read_topic_raw
from rollover_kinematics.io.cdr import jazzy_typestore
from rollover_kinematics.io.mcap_writer import write_rosbag2_mcap
from rollover_kinematics.sim import DollyScenario, simulate_dolly

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)

PARAMS = """/**:
  ros__parameters:
    initial_orientation_rpy_deg: [23.0, 0.0, 0.0]
    initial_velocity_world: [0.0, -13.408, 0.0]
    bias_window_s: [0.0, 0.3]
"""


def sim_bag(tmp_path, duration_s=0.6, rate_hz=10000.0, extra_params=''):
    """A simulated rollover's IMU topic as a bag, the dolly params file; (sim, bag, params)."""
    sim = simulate_dolly(DollyScenario(rate_hz=rate_hz, duration_s=duration_s))
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    bag = tmp_path / 'in'
    write_rosbag2_mcap(bag, [outputs.imu_topic(outputs.IMU_RAW_TOPIC,
                                               ImuSamples(stamps, sim.gyro_body, sim.accel_body))])
    params = tmp_path / 'params.yaml'
    params.write_text(PARAMS + extra_params)
    return sim, bag, params
    return sim, bag, params


@pytest.fixture(scope='module')
def damaged_bag(tmp_path_factory):
    """1 s of the simulated rollover with 8 ms dropped during the roll and a NaN."""
    sim = simulate_dolly(DollyScenario(duration_s=1.0))
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    keep = np.ones(stamps.size, bool)
    keep[7000:7080] = False
    accel = sim.accel_body.copy()
    accel[8000, 1] = np.nan
    samples = ImuSamples(stamps[keep], sim.gyro_body[keep], accel[keep])
    bag = tmp_path_factory.mktemp('damaged') / 'in'
    write_rosbag2_mcap(bag, [outputs.imu_topic(outputs.IMU_RAW_TOPIC, samples)])
    return bag


def odometry(bag):
    return cdr.decode_odometry(read_topic_raw(bag, outputs.ODOMETRY_TOPIC)[1])


def assert_same_odometry(streamed, batch):
    np.testing.assert_array_equal(streamed.stamps_ns, batch.stamps_ns)
    np.testing.assert_allclose(streamed.position, batch.position, rtol=0, atol=1e-6)
    angle = quat.angle_between(outputs.wxyz(streamed.orientation), outputs.wxyz(batch.orientation))
    assert angle.max() < 1e-6


@pytest.mark.parametrize('layout', ['composed', 'separate', 'single'])
def test_gap_and_nan_are_bridged_as_offline(tmp_path, damaged_bag, layout):
    params = tmp_path / 'params.yaml'
    params.write_text(PARAMS)
    result = reconstruct_bag(damaged_bag, tmp_path / 'batch', params, outputs.IMU_RAW_TOPIC,
                             quiet=True)
    assert [g.bridged_samples for g in result.quality.gaps] == [80]
    out = run_graph(damaged_bag, tmp_path / 'stream', params, layout=layout, echo=False)
    assert_same_odometry(odometry(out), odometry(tmp_path / 'batch'))
    # the bridged samples travel on imu_filtered flagged as no measurement
    imu = cdr.decode_imu(read_topic_raw(out, outputs.IMU_FILTERED_TOPIC)[1])
    bridged = imu.angular_velocity_covariance[:, 0] == -1
    assert bridged.sum() == 80
    assert not np.isin(imu.stamps_ns[bridged], odometry(out).stamps_ns).any()
    # the data-quality summary is stored in the bag
    assert list_topics(out)['/rollover/data_quality'][1] == 1
    raw = read_topic_raw(out, '/rollover/data_quality')[1][0]
    array = jazzy_typestore().deserialize_cdr(raw, 'diagnostic_msgs/msg/DiagnosticArray')
    text = ' '.join(kv.value for kv in array.status[0].values)
    assert 'bridged 80 samples' in text and 'non-finite values in accel_y' in text


def test_lever_arm_and_body_points_stream_as_offline(tmp_path):
    _, bag, params = sim_bag(tmp_path, duration_s=1.0,
                             extra_params='    imu_position_base: [0.3, -0.2, 0.1]\n'
                                          '    point_names: [head]\n'
                                          '    point_positions_base: [0.4, -0.35, 0.6]\n')
    reconstruct_bag(bag, tmp_path / 'batch', params, outputs.IMU_RAW_TOPIC, quiet=True)
    point_topics = ['/rollover/points/head/odometry:nav_msgs/msg/Odometry',
                    '/rollover/points/head/accel:geometry_msgs/msg/AccelStamped']
    recorder_topics = [outputs.ODOMETRY_TOPIC, outputs.ACCEL_TOPIC] + point_topics
    out = run_graph(bag, tmp_path / 'stream', params, layout='separate', echo=False,
                    extra={'bag_recorder': ['-p', f"topics:={recorder_topics}".replace("'", '"')]})
    assert_same_odometry(odometry(out), odometry(tmp_path / 'batch'))
    streamed = cdr.decode_odometry(read_topic_raw(out, '/rollover/points/head/odometry')[1])
    batch = cdr.decode_odometry(read_topic_raw(tmp_path / 'batch',
                                               '/rollover/points/head/odometry')[1])
    np.testing.assert_array_equal(streamed.stamps_ns, batch.stamps_ns)
    np.testing.assert_allclose(streamed.position, batch.position, rtol=0, atol=1e-6)
    accel = cdr.decode_accel_stamped(read_topic_raw(out, '/rollover/points/head/accel')[1])
    accel_batch = cdr.decode_accel_stamped(read_topic_raw(tmp_path / 'batch',
                                                          '/rollover/points/head/accel')[1])
    np.testing.assert_allclose(accel.linear, accel_batch.linear, rtol=0, atol=1e-6)


def test_cfc_too_high_for_the_rate_is_a_clear_failure(tmp_path):
    """1 kHz data with gyro_cfc 1000: run fails naming the node and the reason, no traceback."""
    from rollover_kinematics.graph.runner import RunError
    _, bag, params = sim_bag(tmp_path, rate_hz=1000.0, duration_s=1.0)
    with pytest.raises(RunError) as info:
        run_graph(bag, tmp_path / 'out', params, echo=False, timeout_s=120)
    text = str(info.value)
    assert 'imu_pipeline' in text or 'imu_conditioner' in text
    assert 'CFC 1000 needs a sample rate of at least 10000 Hz' in text
    assert 'Traceback' not in text
    assert not (tmp_path / 'out').exists()


def test_topics_are_remapped_the_ros_way(tmp_path):
    """-r on the player and the conditioner moves the input to /my_imu/data, -r on the
    integrator moves /rollover/odometry; counts follow the resolved names."""
    sim, bag, params = sim_bag(tmp_path, duration_s=0.6)
    remap_in = ['-r', '/imu/data_raw:=/my_imu/data']
    record = ['-p', 'topics:=["/vehicle/odometry:nav_msgs/msg/Odometry", "/my_imu/data:'
                    'sensor_msgs/msg/Imu", "/rollover/euler"]']
    out = run_graph(bag, tmp_path / 'out', params, layout='separate', echo=False,
                    extra={'bag_player': remap_in, 'imu_conditioner': remap_in,
                           'kinematics_integrator': ['-r', '/rollover/odometry:=/vehicle/odometry'],
                           'bag_recorder': record})
    topics = list_topics(out)
    assert topics['/vehicle/odometry'] == (cdr.ODOMETRY, sim.t.size)
    assert topics['/my_imu/data'] == (cdr.IMU, sim.t.size)      # the player's remapped output
    assert topics['/rollover/euler'][1] == sim.t.size


def test_a_failed_forced_run_keeps_the_previous_output(tmp_path):
    from rollover_kinematics.graph.runner import RunError
    sim, bag, params = sim_bag(tmp_path, duration_s=0.6)
    out = run_graph(bag, tmp_path / 'out', params, echo=False)
    before = (out / 'metadata.yaml').read_bytes()
    with pytest.raises(RunError, match='/imu/nope'):
        run_graph(bag, out, params, imu_topic='/imu/nope', overwrite=True, echo=False,
                  timeout_s=120)
    assert (out / 'metadata.yaml').read_bytes() == before
    assert list_topics(out)[outputs.ODOMETRY_TOPIC][1] == sim.t.size
