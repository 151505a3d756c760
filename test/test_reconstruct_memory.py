"""`reconstruct` holds the stamps and one channel, not the record (issue 10): the record's
channels live in scratch files (core/store.ColumnStore in commands/resources
.scratch_directory), removed whatever happens; a file system without the room is one line.

The memory figure is tracemalloc's peak of Python and numpy allocations (deterministic, not
timed): its growth from a 2 s to an 8 s record, per added sample. Before the channels went
to files it was 43 bytes a sample here (the whole-record arrays: raw, conditioned and the
filter's work; at these lengths the fixed chunk buffers of the writing hide most of them,
at a minute and more they were about 300 bytes a sample); now it is the stamps and a few
flags (measured: -5, the peak is the fixed buffers'). bench/memory.py gives the process's
peak RSS against length.
"""
from __future__ import annotations

import shutil
import tempfile
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from rollover_kinematics.commands import resources
from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.core.store import ColumnStore
from rollover_kinematics.errors import RolloverError
from rollover_kinematics.io.bag import read_imu, read_imu_store, read_imu_values
from rollover_kinematics.io.params import load_params

REPO = Path(__file__).resolve().parents[1]
DOLLY = REPO / 'config' / 'j2114_dolly.yaml'
RATE = 10_000.0


def _peak_bytes(source: Path, out: Path) -> int:
    tracemalloc.start()
    try:
        reconstruct_bag(source, out, DOLLY, '/imu/data_raw', quiet=True)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.slow
def test_reconstruct_memory_does_not_grow_with_the_record(tmp_path, monkeypatch):
    scratch = tmp_path / 'scratch'
    scratch.mkdir()
    monkeypatch.setattr(tempfile, 'tempdir', str(scratch))    # TMPDIR, as tempfile reads it
    peaks = {}
    for seconds in (2.0, 8.0):
        simulate_bag(tmp_path / f'sim-{seconds:g}', RATE, seconds, 'realistic', 0)
        peaks[seconds] = _peak_bytes(tmp_path / f'sim-{seconds:g}', tmp_path / f'rec-{seconds:g}')
    per_sample = (peaks[8.0] - peaks[2.0]) / (6.0 * RATE)
    assert per_sample < 20.0, f'{per_sample:.0f} bytes a sample'
    assert list(scratch.iterdir()) == []                        # scratch files removed
    # the result is the in-memory reconstruction's
    values = read_imu(tmp_path / 'sim-8')
    params, _ = load_params(DOLLY)
    whole = reconstruct(ImuSamples(values.stamps_ns, values.angular_velocity,
                                   values.linear_acceleration), params)
    written = reconstruct_bag(tmp_path / 'sim-8', tmp_path / 'again', DOLLY, '/imu/data_raw',
                              quiet=True).kinematics
    np.testing.assert_allclose(written.position_world, whole.kinematics.position_world,
                               rtol=0, atol=1e-9)


def test_scratch_space_too_small_is_one_line_and_no_output(tmp_path, monkeypatch, capsys):
    from rollover_kinematics.commands.main import main
    simulate_bag(tmp_path / 'sim', RATE, 1.0, 'realistic', 0)
    free = shutil.disk_usage(tmp_path)._replace(free=1000)
    monkeypatch.setattr(resources.shutil, 'disk_usage', lambda path: free)
    code = main(['reconstruct', str(tmp_path / 'sim'), '-o', str(tmp_path / 'rec'), '--params',
                 str(DOLLY), '--quiet'])
    assert code == 2
    lines = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert len(lines) == 1, lines
    assert 'scratch space in' in lines[0] and 'TMPDIR' in lines[0] and '10,001 samples' in lines[0]
    assert not (tmp_path / 'rec').exists()


def test_scratch_files_removed_after_bad_input(tmp_path, monkeypatch):
    """A record refused half way (motion in the bias window) leaves no scratch file."""
    scratch = tmp_path / 'scratch'
    scratch.mkdir()
    monkeypatch.setattr(tempfile, 'tempdir', str(scratch))
    simulate_bag(tmp_path / 'sim', RATE, 1.0, 'realistic', 0)
    moving = tmp_path / 'moving.yaml'
    moving.write_text(DOLLY.read_text().replace('bias_window_s: [0.0, 0.3]',
                                                'bias_window_s: [0.4, 0.9]'))
    with pytest.raises(RolloverError, match="bias_window_s"):
        reconstruct_bag(tmp_path / 'sim', tmp_path / 'rec', moving, '/imu/data_raw', quiet=True)
    assert list(scratch.iterdir()) == []
    assert not (tmp_path / 'rec').exists()


def test_store_read_equals_the_array_read(tmp_path):
    """read_imu_store's stamps, frame and channels (in files) are read_imu_values'."""
    simulate_bag(tmp_path / 'sim', RATE, 0.5, 'realistic', 0)
    expected = read_imu_values(tmp_path / 'sim')
    store = ColumnStore(6, tmp_path)
    found = read_imu_store(tmp_path / 'sim', '/imu/data_raw', store)
    np.testing.assert_array_equal(found.stamps_ns, expected.stamps_ns)
    assert found.frame_id == expected.frame_id
    np.testing.assert_array_equal(np.column_stack(store.columns()), expected.values)
    np.testing.assert_array_equal(store.rows(100, 133), expected.values[100:133])
    np.testing.assert_array_equal(store.rows(100, 133, (5, 0)), expected.values[100:133, [5, 0]])


def test_column_store_in_memory_and_in_files_agree(tmp_path):
    rng = np.random.default_rng(3)
    values = rng.normal(size=(1000, 3))
    stores = [ColumnStore(3), ColumnStore(3, tmp_path)]
    for store in stores:
        for start in range(0, 1000, 300):
            store.append(values[start:start + 300])
        assert store.n == 1000
        np.testing.assert_array_equal(store.rows(250, 701), values[250:701])
        np.testing.assert_array_equal(store.rows(990, 2000), values[990:])
        channel = store.column(1)
        channel[:] = -channel                   # a copy: the store is unchanged
        np.testing.assert_array_equal(store.column(1), values[:, 1])
        store.set_column(1, channel)
        np.testing.assert_array_equal(store.rows(0, 1000)[:, 1], -values[:, 1])


def test_the_gravity_parameter_reaches_the_plausibility_checks():
    """A noise-free dolly under g = 9.0 with `gravity: 9.0`: its quiet start and end are a
    rest of that g, so no channel is flagged for holding its value there (with the
    standard 9.80665 the rest would not be recognised and 11 end runs would be)."""
    import dataclasses

    from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
    from rollover_kinematics.sim import DollyScenario, simulate_dolly
    sim = simulate_dolly(DollyScenario(duration_s=6.0, gravity=9.0))
    params = dataclasses.replace(load_params(DOLLY)[0], gravity=9.0)
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    samples = ImuSamples(stamps, sim.gyro_body, sim.accel_body)
    assert [f.message for f in reconstruct(samples, params).findings if f.kind == 'stuck'] == []
    standard = dataclasses.replace(params, gravity=9.80665)
    assert len([f for f in reconstruct(samples, standard).findings if f.kind == 'stuck']) > 0


def test_a_record_too_short_for_the_bias_window_names_the_window_first():
    """80 samples at 10 kHz: the bias window [0, 0.3] s lies outside the data (as before the
    channels went to a store), not the filter's end padding."""
    from rollover_kinematics.errors import OffsetError
    params, _ = load_params(DOLLY)
    stamps = np.arange(80, dtype=np.int64) * 100_000 + 10**18
    accel = np.tile([0.0, 0.0, 9.80665], (80, 1)) + np.random.default_rng(0).normal(0, 1e-3,
                                                                                    (80, 3))
    gyro = np.random.default_rng(1).normal(0, 1e-4, (80, 3))
    with pytest.raises(OffsetError, match=r'bias_window_s .* lies outside the data'):
        reconstruct(ImuSamples(stamps, gyro, accel), params)


def test_a_scratch_file_that_cannot_be_written_is_one_error(tmp_path):
    """The scratch file system filling up while the command runs: a ScratchError naming the
    file and TMPDIR (one line and exit 2 through the command), not a traceback."""
    from rollover_kinematics.errors import ScratchError
    store = ColumnStore(2, tmp_path)
    store.append(np.ones((3, 2)))
    (tmp_path / 'channel-1.f8').unlink()
    (tmp_path / 'channel-1.f8').mkdir()            # a write now fails as a full disk would
    with pytest.raises(ScratchError, match=r'channel-1\.f8: cannot write the scratch file: '
                                           r'.*; set TMPDIR'):
        store.append(np.ones((3, 2)))
