"""nodes/ack_window.AckWindow: flow control by a consumer's stamped results, on a fake node
and subscriptions (no DDS): how many may be sent, per stamp acknowledged, with one and two
ack topics, a topic that loses its publisher and comes back, the stamp read from CDR of
either byte order (against rosbags' serializer), and the types refused."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rollover_kinematics.errors import NodeError
from rollover_kinematics.nodes import ack_window
from rollover_kinematics.io.cdr import header_stamp_ns
from rollover_kinematics.nodes.ack_window import NO_LIMIT, AckWindow

ACCEL = 'geometry_msgs/msg/AccelStamped'


def _cdr(stamp_ns: int, little_endian: bool = True) -> bytes:
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    m = ts.types
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    vec = m['geometry_msgs/msg/Vector3'](x=1.0, y=2.0, z=3.0)
    msg = m[ACCEL](header=m['std_msgs/msg/Header'](
        stamp=m['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id='world'),
        accel=m['geometry_msgs/msg/Accel'](linear=vec, angular=vec))
    return bytes(ts.serialize_cdr(msg, ACCEL, little_endian=little_endian))


class _Logger:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, text: str) -> None:
        self.lines.append(text)


class _Node:
    def __init__(self, types: dict[str, list[str]]) -> None:
        self.types = types
        self.logger = _Logger()
        self.subs: dict[str, _Sub] = {}

    def resolve_topic_name(self, name: str) -> str:
        return name

    def get_topic_names_and_types(self):
        return list(self.types.items())

    def get_logger(self) -> _Logger:
        return self.logger

    def subscription(self, node, msg_type, topic, qos) -> _Sub:
        assert qos.depth == ack_window.ACK_DEPTH
        self.subs[topic] = _Sub()
        return self.subs[topic]


class _Sub:
    def __init__(self) -> None:
        self.publishers = 1
        self.waiting: list[bytes] = []
        self.handle = self

    def get_publisher_count(self) -> int:
        return self.publishers

    def take(self, limit: int, messages: list[bytes]) -> int:
        got, self.waiting = self.waiting[:limit], self.waiting[limit:]
        messages.extend(got)
        return len(got)

    def destroy(self) -> None:
        pass


def _window(topics=('/probe/out',), window=10):
    node = _Node({t: [ACCEL] for t in topics})
    acks = AckWindow(node, list(topics), window, subscription=node.subscription)
    for t in topics:
        assert acks.publisher_count(t) == 1      # what SubscriberGate waits for
    return node, acks


def _send(acks: AckWindow, stamps) -> None:
    acks.sent(np.asarray(stamps, np.int64))


def test_room_is_the_window_less_what_was_sent_past_the_last_acknowledged_stamp():
    node, acks = _window(window=10)
    assert acks.room() == 10
    _send(acks, range(1000, 8000, 1000))          # 7 sent (stamps 1..7 us)
    assert acks.room() == 3
    _send(acks, [8000, 9000, 10000])
    assert acks.room() == 0                       # 10 in flight: nothing more
    node.subs['/probe/out'].waiting = [_cdr(2000), _cdr(4000)]    # the latest counts
    assert acks.room() == 4
    node.subs['/probe/out'].waiting = [_cdr(3000)]   # an older one changes nothing
    assert acks.room() == 4
    node.subs['/probe/out'].waiting = [_cdr(10000)]
    assert acks.room() == 10
    assert len(acks.pending) == 0                  # forgotten once acknowledged
    assert node.logger.lines == []


def test_the_slower_of_two_ack_topics_holds_the_stream():
    node, acks = _window(('/a', '/b'), window=5)
    _send(acks, [1, 2, 3, 4, 5])
    node.subs['/a'].waiting = [_cdr(5)]
    node.subs['/b'].waiting = [_cdr(2)]
    assert acks.room() == 2
    assert acks.pending.tolist() == [3, 4, 5]


def test_a_topic_without_publisher_no_longer_holds_and_back_holds_only_what_follows(
        monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(ack_window.time, 'monotonic', lambda: clock[0])
    node, acks = _window(window=4)
    _send(acks, [1, 2, 3, 4])
    assert acks.room() == 0
    node.subs['/probe/out'].publishers = 0
    clock[0] += ack_window.PUBLISHERS_CHECK_S
    assert acks.room() == NO_LIMIT
    assert 'no publisher any more' in node.logger.lines[-1]
    _send(acks, [5, 6, 7])                         # sent while it was away
    node.subs['/probe/out'].publishers = 1
    clock[0] += ack_window.PUBLISHERS_CHECK_S
    assert acks.room() == 4                        # what it missed is not its to acknowledge
    assert 'again' in node.logger.lines[-1]
    _send(acks, [8, 9])
    assert acks.room() == 2


def test_silence_counts_from_the_first_send_not_from_when_the_topic_joined(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(ack_window.time, 'monotonic', lambda: clock[0])
    node, acks = _window(window=3)
    clock[0] += 30.0                             # the stream starts long after the gate
    _send(acks, [1, 2, 3])
    assert acks.room() == 0 and node.logger.lines == []


def test_a_silent_consumer_is_named_in_a_warning(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(ack_window.time, 'monotonic', lambda: clock[0])
    node, acks = _window(window=3)
    _send(acks, [1, 2, 3])
    assert acks.room() == 0 and node.logger.lines == []
    clock[0] += ack_window.SILENT_WARN_S
    assert acks.room() == 0
    assert node.logger.lines[-1].startswith('nothing acknowledged on /probe/out for 5 s: '
                                            '3 samples wait for it (ack_window')


def test_a_new_stream_starts_with_nothing_acknowledged():
    node, acks = _window(window=3)
    _send(acks, [10, 20, 30])
    node.subs['/probe/out'].waiting = [_cdr(30)]
    assert acks.room() == 3
    acks.new_stream()
    _send(acks, [1, 2])            # the next stream's stamps start lower
    assert acks.room() == 1


def test_late_acknowledgements_of_the_previous_stream_count_for_nothing():
    """The consumer's last acks arrive while the node ends its stream (no room() then):
    read after new_stream they must not cover the next stream's lower stamps."""
    node, acks = _window(window=3)
    _send(acks, [10, 20, 30])
    node.subs['/probe/out'].waiting = [_cdr(20), _cdr(30)]     # still queued at the end
    acks.new_stream()
    _send(acks, [1, 2, 3])
    assert acks.room() == 0                    # the old 20 and 30 do not count
    node.subs['/probe/out'].waiting = [_cdr(30)]    # one came even later: past last_sent
    assert acks.room() == 0
    node.subs['/probe/out'].waiting = [_cdr(2)]
    assert acks.room() == 2                    # this stream's own still do


@pytest.mark.parametrize('little_endian', [True, False])
def test_the_stamp_is_read_from_cdr_of_either_byte_order(little_endian):
    stamp = 1_700_000_123 * 1_000_000_000 + 456_789_012
    assert header_stamp_ns(_cdr(stamp, little_endian)) == stamp
    assert header_stamp_ns(_cdr(stamp, little_endian)[:11]) is None     # no room for one


def test_an_ack_topic_without_a_header_first_is_refused():
    node = _Node({'/probe/out': ['std_msgs/msg/Float64']})
    acks = AckWindow(node, ['/probe/out'], 10, subscription=node.subscription)
    with pytest.raises(NodeError, match=r'^ack_topics: /probe/out carries std_msgs/msg/Float64, '
                                        r'which does not start with a std_msgs/Header'):
        acks.publisher_count('/probe/out')


def test_an_ack_topic_of_an_unknown_type_is_refused_and_a_missing_one_waits():
    node = _Node({'/probe/out': ['no_such_msgs/msg/Thing']})
    acks = AckWindow(node, ['/probe/out', '/not/yet'], 10, subscription=node.subscription)
    assert acks.publisher_count('/not/yet') == 0      # not in the graph yet: waited for
    with pytest.raises(NodeError, match='not installed here'):
        acks.publisher_count('/probe/out')
    with pytest.raises(NodeError, match="'ack_window' must be >= 1"):
        AckWindow(node, ['/probe/out'], 0)
