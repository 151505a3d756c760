"""The viewer topics (/tf, /tf_static, /rollover/vehicle) and every message of the output
bags, read by decoders nobody here wrote.

* io/visual's numpy TFMessage encoder against rosbags' serialiser, byte for byte.
* /tf derived from odometry CDR rows (the recorder's and the bridge's way) equals the
  batch encoder's rows (the OUTPUTS row of `reconstruct`).
* The MarkerArray through rclpy's own (de)serialiser (visualization_msgs wheel).
* A `reconstruct` bag and `run` bags (every layout: imu_pipeline's in-process recording,
  bag_recorder): /tf (one transform per odometry message, its pose), /tf_static and
  /rollover/vehicle (once, transient-local), and every message of every topic through
  mcap-ros2-support (Python) and through Foxglove's TypeScript readers (@mcap/core,
  @foxglove/rosmsg, @foxglove/rosmsg2-serialization; skipped without node/npm).
"""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from ruamel.yaml import YAML

from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.errors import CdrError
from rollover_kinematics.io import cdr, outputs, visual
from rollover_kinematics.io.bag import list_topics, read_topic_raw
from rollover_kinematics.io.cdr import CdrBlock
from rollover_kinematics.io.mcap_writer import TopicArrays, write_rosbag2_mcap
from rollover_kinematics.io.params import load_params

REPO = Path(__file__).resolve().parents[1]
JS = REPO / 'test' / 'js'
PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
VISUAL_TOPICS = (visual.TF_TOPIC, visual.TF_STATIC_TOPIC, visual.VEHICLE_TOPIC)
STORE = cdr.jazzy_typestore()


def _tf_message(stamp_ns: int, frames, translation, rotation):
    types = STORE.types
    return types[visual.TF_MESSAGE](transforms=[
        types['geometry_msgs/msg/TransformStamped'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9,
                                                           nanosec=stamp_ns % 10**9),
                frame_id=parent),
            child_frame_id=child,
            transform=types['geometry_msgs/msg/Transform'](
                translation=types['geometry_msgs/msg/Vector3'](*t),
                rotation=types['geometry_msgs/msg/Quaternion'](*q)))
        for (parent, child), t, q in zip(frames, translation, rotation)])


@pytest.mark.parametrize('frames', [[('world', 'base_link')], [('map', 'b')],
                                    [('odom_frame', 'vehicle_base_link1'), ('w', 'x_y'),
                                     ('base_link', 'imu_link')]])
def test_tf_encoder_is_byte_identical_to_rosbags(frames):
    rng = np.random.default_rng(len(frames))
    stamps = np.array([-1, 0, 1, 1_767_225_600_000_000_123, 2**31 * 10**9 - 1], np.int64)
    translation = rng.normal(size=(stamps.size, len(frames), 3))
    rotation = rng.normal(size=(stamps.size, len(frames), 4))
    block = visual.encode_tf(stamps, frames, translation, rotation)
    assert block.size == visual.tf_layout(tuple(frames)).size
    for i, stamp in enumerate(stamps.tolist()):
        expected = STORE.serialize_cdr(_tf_message(stamp, frames, translation[i], rotation[i]),
                                       visual.TF_MESSAGE)
        assert bytes(expected) == block.message(i)


def test_tf_encoder_refuses_what_cdr_cannot_carry():
    with pytest.raises(CdrError, match='NUL'):
        visual.encode_tf(np.zeros(1, np.int64), [('a\x00', 'b')], np.zeros((1, 3)),
                         np.zeros((1, 4)))
    with pytest.raises(CdrError, match='out of range'):
        visual.encode_tf(np.array([2**31 * 10**9]), [('a', 'b')], np.zeros((1, 3)),
                         np.zeros((1, 4)))


def test_tf_from_odometry_equals_the_batch_encoder(direct):
    """The recorder's /tf (from the odometry it records, every k-th sample as the graph
    publishes it) is the batch bag's /tf, row for row."""
    from rollover_kinematics.core.pipeline import KinematicsChunk
    chunk = KinematicsChunk(direct.conditioned, direct.kinematics, direct.alpha_base,
                            direct.points)
    topics = {t.topic: t for t in outputs.chunk_topics(chunk)}
    odometry, tf = topics[outputs.ODOMETRY_TOPIC], topics[visual.TF_TOPIC]
    assert tf.msgtype == visual.TF_MESSAGE
    assert np.array_equal(tf.log_time_ns, odometry.log_time_ns)
    assert np.array_equal(visual.tf_from_odometry(odometry.payloads).rows, tf.payloads.rows)
    every_100th = CdrBlock(np.ascontiguousarray(odometry.payloads.rows[::100]))
    assert np.array_equal(visual.tf_from_odometry(every_100th.tolist()).rows,
                          tf.payloads.rows[::100])
    message = STORE.deserialize_cdr(tf.payloads.message(1234), visual.TF_MESSAGE)
    (transform,) = message.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ('world', 'base_link')
    q = direct.kinematics.q_world_base[1234]
    r = transform.transform.rotation
    assert [r.w, r.x, r.y, r.z] == q.tolist()
    p = transform.transform.translation
    assert [p.x, p.y, p.z] == direct.kinematics.position_world[1234].tolist()


def test_static_transforms_name_the_imu_and_the_body_points():
    params = ReconstructionParams(imu_position_base=(0.3, -0.2, 0.1),
                                  point_names=('head', 'knee'),
                                  point_positions_base=(0.0, 0.35, 0.6, 0.5, 0.3, -0.1))
    tf_static, vehicle = visual.static_topics(params, 1_767_225_600_000_000_000, 'world',
                                              'base_link')
    assert (tf_static.topic, tf_static.msgtype) == ('/tf_static', visual.TF_MESSAGE)
    assert (vehicle.topic, vehicle.msgtype) == ('/rollover/vehicle', visual.MARKER_ARRAY)
    assert tf_static.payloads.count == vehicle.payloads.count == 1
    message = STORE.deserialize_cdr(tf_static.payloads.message(0), visual.TF_MESSAGE)
    found = {t.child_frame_id: (t.header.frame_id, t.transform.translation,
                                t.transform.rotation) for t in message.transforms}
    assert list(found) == ['imu_link', 'head', 'knee']
    for child, at in (('imu_link', (0.3, -0.2, 0.1)), ('head', (0.0, 0.35, 0.6)),
                      ('knee', (0.5, 0.3, -0.1))):
        parent, t, q = found[child]
        assert parent == 'base_link' and (t.x, t.y, t.z) == at
        assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
    clash = ReconstructionParams(point_names=('world',), point_positions_base=(0, 0, 0))
    with pytest.raises(CdrError, match="'world'"):
        visual.static_topics(clash, 0, 'world', 'base_link')


def test_vehicle_model_reads_like_the_filmstrip():
    from rollover_kinematics.report.figures import FACE_COLOURS
    length, width, height = visual.DEFAULT_VEHICLE_DIMENSIONS_M
    block = visual.vehicle_markers(5, 'base_link', (length, width, height))
    markers = STORE.deserialize_cdr(block.message(0), visual.MARKER_ARRAY).markers
    parts = {m.text: m for m in markers}
    assert sorted(m.id for m in markers) == list(range(len(markers)))
    assert {m.ns for m in markers} == {'vehicle'} and all(m.frame_locked for m in markers)
    assert {m.header.frame_id for m in markers} == {'base_link'}
    body, roof, front, left = parts['body'], parts['roof'], parts['front'], parts['left']
    assert parts['rear'].pose.position.x < -length / 2
    assert body.type == front.type == 1 and (body.scale.x, body.scale.y) == (length, width)
    wheels = [m for m in markers if m.text.startswith('wheel')]
    assert len(wheels) == 4 and {w.type for w in wheels} == {3}        # CYLINDER
    ground = min(w.pose.position.z - w.scale.x / 2 for w in wheels)
    top = roof.pose.position.z + roof.scale.z / 2
    assert top - ground == pytest.approx(height)
    assert roof.pose.position.z > body.pose.position.z > ground          # roof up
    assert front.pose.position.x > length / 2 and left.pose.position.y > width / 2
    for name, marker in parts.items():     # the filmstrip's palette, so the two agree
        colour = FACE_COLOURS['wheel' if name.startswith('wheel') else
                              'right' if name == 'body' else name]
        assert colour == visual.FACE_COLOURS[name.split()[0].replace('body', 'right')]
        rgb = [int(colour[i:i + 2], 16) / 255 for i in (1, 3, 5)]
        assert [marker.color.r, marker.color.g, marker.color.b] == pytest.approx(rgb, abs=1e-6)
        assert marker.color.a == 1.0


@pytest.mark.ros
def test_vehicle_markers_round_trip_through_rclpy():
    serialization = pytest.importorskip('rclpy.serialization')
    msg = pytest.importorskip('visualization_msgs.msg',
                              reason='visualization_msgs wheel not installed')
    data = visual.vehicle_markers(1_767_225_600_000_000_001, 'base_link', (4.5, 1.8, 1.5))
    decoded = serialization.deserialize_message(data.message(0), msg.MarkerArray)
    assert [m.text for m in decoded.markers][:2] == ['body', 'roof']
    assert decoded.markers[0].header.stamp.nanosec == 1
    again = serialization.serialize_message(decoded)   # padding bytes: uninitialised
    assert len(again) == data.size
    assert bytes(STORE.serialize_cdr(STORE.deserialize_cdr(again, visual.MARKER_ARRAY),
                                     visual.MARKER_ARRAY)) == data.message(0)


# --------------------------------------------------------------------------- output bags
def with_visual_topics(bag: Path, out: Path) -> Path:
    """`bag` if it has the viewer topics, else a copy with them added the way reconstruct
    and the recorder add them (/tf from its odometry, /tf_static and /rollover/vehicle
    once), so that the readers below see every topic an output bag will have."""
    topics = list_topics(bag)
    if all(t in topics for t in VISUAL_TOPICS):
        return bag
    if out.exists():
        return out
    arrays = []
    for topic, (msgtype, _) in topics.items():
        log, payloads, _ = read_topic_raw(bag, topic)
        arrays.append(TopicArrays(topic, msgtype, log, payloads))
        if topic != outputs.ODOMETRY_TOPIC:
            continue
        if visual.TF_TOPIC not in topics:
            arrays.append(TopicArrays(visual.TF_TOPIC, visual.TF_MESSAGE, log,
                                      visual.tf_from_odometry(payloads)))
        first = int(cdr.decode_odometry(payloads[:1]).stamps_ns[0])
        arrays += [t for t in visual.static_topics(load_params(PARAMS)[0], first,
                                                   outputs.WORLD_FRAME, outputs.BASE_FRAME,
                                                   int(log[0]))
                   if t.topic not in topics]
    return write_rosbag2_mcap(out, arrays)


@pytest.fixture(scope='module')
def work(tmp_path_factory):
    return tmp_path_factory.mktemp('foxglove_bags')


@pytest.fixture(scope='module')
def batch_bag(rec_bag):
    return rec_bag                   # conftest: sim_bag reconstructed with PARAMS


def _run_bag(work: Path, sim: Path, layout: str) -> Path:
    """The `run` output of the simulated bag in `layout` (made once per module)."""
    pytest.importorskip('rclpy')
    from rollover_kinematics.graph.runner import run_graph
    out = work / f'run_{layout}'
    if not (out / 'metadata.yaml').is_file():
        run_graph(sim, out, PARAMS, 0.0, None, 0.0, layout, timeout_s=300, echo=False)
    return out


@pytest.fixture(scope='module', params=['composed', 'separate', 'single'])
def run_bag(request, work, sim_bag):
    return _run_bag(work, sim_bag, request.param)


RUN = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(params=['batch', pytest.param('composed', marks=RUN),
                        pytest.param('separate', marks=RUN), pytest.param('single', marks=RUN)])
def output_bag(request, work, sim_bag):
    if request.param == 'batch':
        bag = request.getfixturevalue('batch_bag')
    else:
        bag = _run_bag(work, sim_bag, request.param)
    return request.param, with_visual_topics(bag, work / f'{bag.name}_complete')


def _counts(bag: Path) -> dict[str, int]:
    return {topic: n for topic, (_, n) in list_topics(bag).items()}


def test_mcap_ros2_support_decodes_every_message(output_bag):
    from mcap_ros2.reader import read_ros2_messages
    _, bag = output_bag
    counts: dict[str, int] = {}
    last = {}
    for item in read_ros2_messages(next(bag.glob('*.mcap'))):
        counts[item.channel.topic] = counts.get(item.channel.topic, 0) + 1
        last[item.channel.topic] = item.ros_msg
    assert counts == _counts(bag)
    assert set(VISUAL_TOPICS) <= set(counts)
    assert counts[visual.TF_TOPIC] == counts[outputs.ODOMETRY_TOPIC]
    (transform,) = last[visual.TF_TOPIC].transforms
    pose = last[outputs.ODOMETRY_TOPIC].pose.pose
    assert transform.transform.translation.z == pose.position.z
    assert transform.transform.rotation.w == pose.orientation.w
    assert [t.child_frame_id for t in last[visual.TF_STATIC_TOPIC].transforms] == ['imu_link']
    assert last[visual.VEHICLE_TOPIC].markers[1].text == 'roof'


def decode_all(bag: Path) -> subprocess.CompletedProcess:
    """test/js/decode-all.mjs on `bag` (skip without node or the npm packages)."""
    node = shutil.which('node')
    if node is None:
        pytest.skip('node is not installed (the Foxglove TypeScript readers need Node.js >= 18)')
    if not (JS / 'node_modules' / '@mcap' / 'core').is_dir():
        pytest.skip(f'npm packages missing in {JS}: run `make test` (it runs `npm ci` there)')
    return subprocess.run([node, str(JS / 'decode-all.mjs'), str(bag)], cwd=JS,
                          capture_output=True, text=True, timeout=300)


def test_foxglove_readers_catch_a_payload_that_is_not_its_type(tmp_path):
    stamps = 5 * 10**9 + np.arange(3, dtype=np.int64)   # sec 5: read as 5 transforms
    wrong = cdr.encode_vector3_stamped(stamps, 'world', vector=np.ones((3, 3)))
    longer = visual.encode_tf(stamps, [('world', 'base_link')], np.ones((3, 3)),
                              np.ones((3, 4)))
    longer = CdrBlock(np.ascontiguousarray(np.pad(longer.rows, ((0, 0), (0, 4)),
                                                  constant_values=7)))
    bag = write_rosbag2_mcap(tmp_path / 'bad', [
        TopicArrays('/tf', visual.TF_MESSAGE, stamps, wrong),
        TopicArrays('/tf_longer', visual.TF_MESSAGE, stamps, longer)])
    proc = decode_all(bag)
    assert proc.returncode == 1
    assert '/tf: 3 messages do not decode' in proc.stderr
    assert '/tf_longer: 3 messages with bytes left over' in proc.stderr


def test_foxglove_readers_decode_every_message(output_bag):
    kind, bag = output_bag
    proc = decode_all(bag)
    assert proc.returncode == 0, proc.stderr[-3000:]
    found = json.loads(proc.stdout)
    counts = {t: e['count'] for t, e in found['topics'].items()}
    print(f'\n{kind}: Foxglove readers decoded {found["messages"]} messages: {counts}')
    assert found['profile'] == 'ros2' and found['errors'] == []
    assert counts == _counts(bag) and sum(counts.values()) == found['messages']
    assert set(VISUAL_TOPICS) <= set(counts)
    tf = found['topics'][visual.TF_TOPIC]['last']
    odometry = found['topics'][outputs.ODOMETRY_TOPIC]['last']
    assert tf['msg']['transforms'][0]['transform']['translation'] == \
        odometry['msg']['pose']['pose']['position']
    assert tf['msg']['transforms'][0]['header'] == odometry['msg']['header']
    vehicle = found['topics'][visual.VEHICLE_TOPIC]['first']['msg']['markers']
    assert [m['type'] for m in vehicle] == [1] * 6 + [3] * 4


# reconstruct and the graph's recordings write the viewer topics themselves
def test_reconstruct_writes_the_viewer_topics(batch_bag):
    _check_viewer_topics(batch_bag)


@pytest.mark.ros
@pytest.mark.slow
def test_run_writes_the_viewer_topics(run_bag):
    """Every layout: /tf once per recorded odometry message, equal to its pose and stamp."""
    _check_viewer_topics(run_bag)
    log, odometry, _ = read_topic_raw(run_bag, outputs.ODOMETRY_TOPIC)
    tf_log, tf, _ = read_topic_raw(run_bag, visual.TF_TOPIC)
    np.testing.assert_array_equal(tf_log, log)
    odo = cdr.decode_odometry(odometry)
    for k in range(0, len(tf), 97):          # rosbags' deserialiser, not the encoder's own
        (t,) = STORE.deserialize_cdr(bytes(tf[k]), visual.TF_MESSAGE).transforms
        assert (t.header.frame_id, t.child_frame_id) == (outputs.WORLD_FRAME,
                                                         outputs.BASE_FRAME)
        assert t.header.stamp.sec * 10**9 + t.header.stamp.nanosec == odo.stamps_ns[k]
        v, q = t.transform.translation, t.transform.rotation
        assert [v.x, v.y, v.z] == odo.position[k].tolist()
        assert [q.x, q.y, q.z, q.w] == odo.orientation[k].tolist()
    expected = visual.tf_from_odometry(odometry)
    assert [bytes(m) for m in tf] == [expected.message(i) for i in range(expected.count)]


def _check_viewer_topics(bag: Path) -> None:
    counts = _counts(bag)
    assert counts[visual.TF_TOPIC] == counts[outputs.ODOMETRY_TOPIC]
    assert counts[visual.TF_STATIC_TOPIC] == counts[visual.VEHICLE_TOPIC] == 1
    info = YAML(typ='safe').load((bag / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in info['topics_with_message_count']}
    for topic in (visual.TF_STATIC_TOPIC, visual.VEHICLE_TOPIC):
        assert [q['durability'] for q in qos[topic]] == ['transient_local'], qos[topic]
