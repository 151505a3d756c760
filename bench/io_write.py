"""Bag I/O timings: write 5 x 60 000 messages (ours vs rosbags' Writer), read 60 000 Imu.

Run: python bench/io_write.py [--n 60000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rosbags.rosbag2 import StoragePlugin, Writer

from rollover_kinematics.io import cdr
from rollover_kinematics.io.bag import read_imu
from rollover_kinematics.io.mcap_writer import TopicArrays, write_rosbag2_mcap


def make_topics(n: int) -> tuple[list[TopicArrays], float]:
    """Five output topics of n messages at 8 kHz; returns them and the encode time (s)."""
    rng = np.random.default_rng(0)
    t = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 125_000
    start = time.perf_counter()
    topics = [
        TopicArrays(
            '/rollover/odometry',
            cdr.ODOMETRY,
            t,
            cdr.encode_odometry(
                t,
                'world',
                'base_link',
                position=rng.normal(size=(n, 3)),
                orientation=rng.normal(size=(n, 4)),
                linear=rng.normal(size=(n, 3)),
                angular=rng.normal(size=(n, 3)),
            ),
        ),
        TopicArrays(
            '/rollover/accel',
            cdr.ACCEL_STAMPED,
            t,
            cdr.encode_accel_stamped(
                t, 'base_link', linear=rng.normal(size=(n, 3)), angular=rng.normal(size=(n, 3))
            ),
        ),
        TopicArrays(
            '/rollover/euler',
            cdr.VECTOR3_STAMPED,
            t,
            cdr.encode_vector3_stamped(t, 'world', vector=rng.normal(size=(n, 3))),
        ),
        TopicArrays(
            '/rollover/orientation',
            cdr.QUATERNION_STAMPED,
            t,
            cdr.encode_quaternion_stamped(t, 'world', quaternion=rng.normal(size=(n, 4))),
        ),
        TopicArrays(
            '/imu/data',
            cdr.IMU,
            t,
            cdr.encode_imu(
                t,
                'imu_link',
                angular_velocity=rng.normal(size=(n, 3)),
                linear_acceleration=rng.normal(size=(n, 3)),
            ),
        ),
    ]
    return topics, time.perf_counter() - start


def write_rosbags(path: Path, topics: list[TopicArrays]) -> None:
    """Write already serialised messages with rosbags' Writer, interleaved by time."""
    typestore = cdr.jazzy_typestore()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = [writer.add_connection(x.topic, x.msgtype, typestore=typestore) for x in topics]
        payloads = [x.payloads.tolist() for x in topics]
        stamps = topics[0].log_time_ns.tolist()
        for i, stamp in enumerate(stamps):
            for conn, msgs in zip(conns, payloads):
                writer.write(conn, stamp, msgs[i])


def main() -> None:
    """Print the timings."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--n', type=int, default=60_000, help='messages per topic')
    parser.add_argument('--repeat', type=int, default=3, help='runs; the best is shown')
    args = parser.parse_args()

    cdr.jazzy_typestore()  # load once, outside the timings (about 0.1 s)
    topics, t_encode = make_topics(args.n)
    total = sum(x.payloads.count for x in topics)
    size = sum(x.payloads.rows.nbytes for x in topics) / 1e6
    print(f'{total} messages, {size:.1f} MB of CDR; vectorised encode {t_encode * 1e3:.0f} ms')

    tmp = Path(tempfile.mkdtemp(prefix='io_write_'))
    try:
        ours, theirs = [], []
        for k in range(args.repeat):
            start = time.perf_counter()
            write_rosbag2_mcap(tmp / f'ours{k}', topics)
            ours.append(time.perf_counter() - start)
            start = time.perf_counter()
            write_rosbags(tmp / f'rosbags{k}', topics)
            theirs.append(time.perf_counter() - start)
        for name, best in [('ours', min(ours)), ('rosbags Writer', min(theirs))]:
            print(f'write {name:16} {best * 1e3:7.0f} ms  ({best / total * 1e6:.2f} us/msg)')
        print(f'ratio rosbags/ours    {min(theirs) / min(ours):7.1f} x')

        bag = tmp / 'ours0'
        reads = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            imu = read_imu(bag, '/imu/data')
            reads.append(time.perf_counter() - start)
        print(
            f'read_imu {imu.stamps_ns.size} msgs   {min(reads) * 1e3:7.0f} ms  (from a 5-topic bag)'
        )
    finally:
        shutil.rmtree(tmp)


if __name__ == '__main__':
    main()
