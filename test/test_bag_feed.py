"""nodes/bag_feed.BagFeed: imu_pipeline's input read from a bag in its own process (`run
--layout single`), without ROS: the bag's messages byte for byte in stamp order, never
before they are due at rate 1.0 (a live stream does not run ahead of its sensor), all at
once at rate 0, a count at the end, and the wall times the samples were due."""
from __future__ import annotations

import time

import numpy as np
import pytest

from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.errors import BagError, NodeError
from rollover_kinematics.io import cdr
from rollover_kinematics.io.bag import read_topic_raw
from rollover_kinematics.io.outputs import IMU_RAW_TOPIC
from rollover_kinematics.nodes.bag_feed import BagFeed

RATE_HZ = 2000.0


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('feed') / 'sim'
    simulate_bag(path, RATE_HZ, 0.5, 'none', 0)
    return path


def _drain(feed: BagFeed, limit: int, timeout_s: float = 30.0) -> tuple[list, list]:
    """Take until the feed has ended: (messages, [(monotonic s, count taken) per take])."""
    messages: list[bytes] = []
    takes = []
    deadline = time.monotonic() + timeout_s
    while not feed.ended and time.monotonic() < deadline:
        n = feed.take(limit, messages)
        takes.append((time.monotonic(), n))
        time.sleep(0.002)
    return messages, takes


def test_rate_0_gives_the_bag_byte_for_byte_in_limits(bag):
    feed = BagFeed(bag, IMU_RAW_TOPIC, 0.0)
    messages, takes = _drain(feed, 300)
    _, payloads, _ = read_topic_raw(bag, IMU_RAW_TOPIC)
    assert messages == list(payloads)
    assert all(n <= 300 for _, n in takes) and takes[0][1] == 300
    assert feed.ended and feed.total == len(payloads)
    assert feed.due_wall_ns(np.array([0], np.int64)) is None     # not paced


def test_rate_1_is_never_ahead_of_the_sensor(bag):
    """At every take, no sample is given before its stamp is due (counted from the first
    take); the whole bag comes, in order, taking at least its span."""
    feed = BagFeed(bag, IMU_RAW_TOPIC, 1.0)
    stamps = cdr.decode_imu(read_topic_raw(bag, IMU_RAW_TOPIC)[1]).stamps_ns
    messages: list[bytes] = []
    t0 = None
    deadline = time.monotonic() + 30.0       # a 0.5 s bag: polled, not a fixed wait
    while not feed.ended:
        assert time.monotonic() < deadline, 'the feed never ended'
        before = len(messages)
        feed.take(10_000, messages)
        now = time.monotonic_ns()
        t0 = t0 if t0 is not None else feed.t_play
        if len(messages) > before:
            last = cdr.decode_imu(messages[-1:]).stamps_ns[0]
            assert last - stamps[0] <= now - t0, 'a sample given before it was due'
        time.sleep(0.003)
    assert cdr.decode_imu(messages).stamps_ns.tolist() == stamps.tolist()
    assert (time.monotonic_ns() - t0) / 1e9 >= (stamps[-1] - stamps[0]) / 1e9
    # the wall time each sample was due: the first take's, plus its stamp's offset
    due = feed.due_wall_ns(stamps[[0, 100]])
    assert due[0] == feed.wall_play
    assert due[1] - due[0] == stamps[100] - stamps[0]


def test_nothing_is_taken_before_ready(bag):
    calls = []

    def ready() -> bool:
        calls.append(1)
        return len(calls) >= 3
    feed = BagFeed(bag, IMU_RAW_TOPIC, 0.0, ready=ready)
    messages: list[bytes] = []
    assert feed.take(100, messages) == 0 and feed.take(100, messages) == 0
    assert feed.t_play is None and not messages
    assert feed.take(100, messages) == 100 and feed.t_play is not None
    feed.take(100, messages)
    assert len(calls) == 3            # asked only until it said yes


def test_bad_bag_and_topic_are_one_line_errors(bag, tmp_path):
    with pytest.raises(BagError, match="no topic '/no/such'"):
        BagFeed(bag, '/no/such', 1.0)
    with pytest.raises(BagError):
        BagFeed(tmp_path / 'missing', IMU_RAW_TOPIC, 1.0)
    with pytest.raises(NodeError, match='no samples after the start offset'):
        BagFeed(bag, IMU_RAW_TOPIC, 1.0, offset_ns=10**10)
