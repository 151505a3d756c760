"""What a command may hold in memory: one estimate (samples x bytes per sample), checked
before the work starts, so that a record too long for this machine is one line (exit 2)
instead of an out-of-memory kill after minutes of work.

The bytes per sample are peak-RSS growth per sample measured with `/usr/bin/time -v` on
this 2-core, 24 GB machine, with some margin: simulate on 6 s and 30 s records at 10 kHz;
reconstruct, export and report with bench/memory.py (the slope over 30 to 300 s at 10 kHz),
which work in chunks and hold only a few whole-record arrays (export about 450 and report
780 bytes a sample measured); reconstruct keeps the record's channels in scratch files
(`scratch_directory`) and holds the stamps and one channel at a time.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from rollover_kinematics.errors import CommandError

SIMULATE_BYTES_PER_SAMPLE = 2_000     # arrays of the truth, noise, five encoded topics
RECONSTRUCT_BYTES_PER_SAMPLE = 100    # stamps, flags, one channel and its filtering
RECONSTRUCT_SCRATCH_BYTES_PER_SAMPLE = 72   # on disk: 6 IMU + 3 validation channels, float64
EXPORT_BYTES_PER_SAMPLE = 600         # the exported fields, read once; rows by blocks
REPORT_BYTES_PER_SAMPLE = 1_000       # the output topics and the truth, read once
BASE_BYTES = 250_000_000              # the interpreter with numpy, scipy, rosbags loaded
USABLE_FRACTION = 0.8                 # of the memory the kernel says is available


def available_memory_bytes() -> int:
    """MemAvailable of /proc/meminfo (bytes); the physical memory where that is missing."""
    try:
        with open('/proc/meminfo') as meminfo:
            for line in meminfo:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')


def check_memory(what: str, samples: int, bytes_per_sample: int) -> None:
    """CommandError naming `what` when `samples` would need more memory than is available."""
    need = BASE_BYTES + samples * bytes_per_sample
    limit = int(available_memory_bytes() * USABLE_FRACTION)
    if need > limit:
        raise CommandError(
            f'{what}: {samples:,} samples need about {need / 1e9:.3g} GB of memory, more '
            f'than the {limit / 1e9:.3g} GB this machine has available '
            f'({USABLE_FRACTION:.0%} of MemAvailable); shorten the record or lower the rate')


def check_results_memory(what: str, bag: Path, bytes_per_sample: int) -> None:
    """`check_memory` for a command that reads a reconstruction bag (export, report): its
    samples are the messages of /rollover/odometry (none when the bag has not the topic:
    the command then says what is wrong with it)."""
    from rollover_kinematics.io.bag import list_topics
    from rollover_kinematics.io.outputs import ODOMETRY_TOPIC

    check_memory(what, list_topics(bag).get(ODOMETRY_TOPIC, ('', 0))[1], bytes_per_sample)


@contextmanager
def scratch_directory(what: str, samples: int, bytes_per_sample: int) -> Iterator[Path]:
    """A temporary directory (in TMPDIR, tempfile's choice) for a command's whole-record
    channels, removed on the way out whatever happens; CommandError naming `what` and the
    directory when its file system has not the room for `samples` x `bytes_per_sample`."""
    base = Path(tempfile.gettempdir())
    need = samples * bytes_per_sample
    free = shutil.disk_usage(base).free
    if need > free:
        raise CommandError(
            f'{what}: {samples:,} samples need about {need / 1e9:.3g} GB of scratch space in '
            f'{base}, which has {free / 1e9:.3g} GB free; set TMPDIR to a larger file system')
    with tempfile.TemporaryDirectory(prefix='rollover-kinematics-') as directory:
        yield Path(directory)
