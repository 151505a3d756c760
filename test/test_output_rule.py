"""The one output rule (io/fsutil.py, issue 9): outputs are published by a rename that never
replaces; an output that appears while a command runs is kept (exit 2); --force moves the
old output aside and removes it only once the new one is in place; an output may never be
an input, lie inside one or hold one, not even with --force."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.errors import OutputError
from rollover_kinematics.io import fsutil, outputs
from rollover_kinematics.io.bag import list_topics
from rollover_kinematics.io.fsutil import check_output, publish_dir, publish_file, rename_noreplace
from rollover_kinematics.io.mcap_writer import write_rosbag2_mcap
from rollover_kinematics.io.params import default_config_path

PARAMS = default_config_path('j2114_dolly.yaml')


@pytest.fixture(params=['renameat2', 'fallback'])
def noreplace(request, monkeypatch):
    """rename_noreplace through Linux renameat2, and through link/mkdir where it is missing."""
    if request.param == 'fallback':
        monkeypatch.setattr(fsutil, '_renameat2', None)
    elif fsutil._renameat2 is None:
        pytest.skip('no renameat2 in this C library')
    return request.param


def _tree(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob('*'))
            if p.is_file()}


# --------------------------------------------------------------------------- fsutil
def test_rename_noreplace_never_replaces(tmp_path, noreplace):
    src, dst = tmp_path / 'src', tmp_path / 'dst'
    src.write_text('new')
    dst.write_text('old')
    with pytest.raises(FileExistsError):
        rename_noreplace(src, dst)
    assert dst.read_text() == 'old' and src.read_text() == 'new'
    dst.unlink()
    rename_noreplace(src, dst)
    assert dst.read_text() == 'new' and not src.exists()
    # directories: not over a directory, not even an empty one, nor over a file
    (tmp_path / 'd1').mkdir()
    (tmp_path / 'd1' / 'x').write_text('x')
    (tmp_path / 'd2').mkdir()
    with pytest.raises(FileExistsError):
        rename_noreplace(tmp_path / 'd1', tmp_path / 'd2')
    with pytest.raises(FileExistsError):
        rename_noreplace(tmp_path / 'd1', dst)
    assert (tmp_path / 'd1' / 'x').exists() and not any((tmp_path / 'd2').iterdir())
    rename_noreplace(tmp_path / 'd1', tmp_path / 'd3')
    assert (tmp_path / 'd3' / 'x').read_text() == 'x' and not (tmp_path / 'd1').exists()


def test_check_output(tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'bag.mcap').write_text('x')
    for out, how in ((bag, 'is'), (bag / 'sub', 'is inside'), (bag / 'bag.mcap', 'is inside'),
                     (tmp_path, 'holds')):
        with pytest.raises(OutputError, match=f'{out} {how} the input .*not even with --force'):
            check_output(out, [None, bag], force=True)
    with pytest.raises(OutputError, match='holds the input'):
        check_output(tmp_path, [bag / 'bag.mcap'])
    link = tmp_path / 'link'
    link.symlink_to(bag)
    with pytest.raises(OutputError, match='is the input'):
        check_output(link, [bag], force=True)
    with pytest.raises(OutputError, match=f'{bag} exists already, not overwriting'):
        check_output(bag)
    assert check_output(bag, force=True) == bag
    with pytest.raises(OutputError, match='no, thanks'):
        check_output(bag, force=True, replaceable=lambda p: 'no, thanks')
    assert check_output(str(tmp_path / 'new'), [bag]) == tmp_path / 'new'


def test_publish_file(tmp_path, noreplace):
    out = tmp_path / 'out.csv'
    tmp = tmp_path / '.out.csv.partial'
    tmp.write_text('first')
    assert publish_file(tmp, out, replace=False) == out and out.read_text() == 'first'
    tmp.write_text('second')
    with pytest.raises(OutputError, match='appeared while this command ran; not replacing'):
        publish_file(tmp, out, replace=False)
    assert out.read_text() == 'first' and not tmp.exists()
    tmp.write_text('third')
    publish_file(tmp, out, replace=True)
    assert out.read_text() == 'third' and sorted(os.listdir(tmp_path)) == ['out.csv']


def test_atomic_text_file(tmp_path, noreplace):
    """The one atomic text file of the package (export files, simulate --params-out): never
    over a file without overwrite, never a directory, a missing folder or an input; a
    failing writer leaves nothing behind."""
    out = tmp_path / 'table.csv'
    assert fsutil.atomic_text_file(out, False, lambda f: f.write('a\nb\n')) == out
    assert out.read_bytes() == b'a\nb\n' and oct(out.stat().st_mode & 0o777) == '0o644'
    with pytest.raises(OutputError, match=f'{out} exists already, not overwriting'):
        fsutil.atomic_text_file(out, False, lambda f: f.write('new'))
    assert out.read_text() == 'a\nb\n'
    fsutil.atomic_text_file(out, True, lambda f: f.write('new'))
    assert out.read_text() == 'new'
    with pytest.raises(OutputError, match='is a directory'):
        fsutil.atomic_text_file(tmp_path, True, lambda f: f.write('x'))
    with pytest.raises(OutputError, match='does not exist'):
        fsutil.atomic_text_file(tmp_path / 'no' / 'such.csv', False, lambda f: f.write('x'))
    with pytest.raises(OutputError, match='is the input'):
        fsutil.atomic_text_file(out, True, lambda f: f.write('x'), inputs=[out])

    def broken(file):
        file.write('half')
        raise OSError(28, 'No space left on device')
    with pytest.raises(OSError, match='No space'):
        fsutil.atomic_text_file(tmp_path / 'other.csv', False, broken)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['table.csv']


def test_publish_dir(tmp_path, noreplace):
    out = tmp_path / 'out'

    def staging(text):
        path = tmp_path / f'.stage-{text}'
        path.mkdir()
        (path / 'data').write_text(text)
        return path

    publish_dir(staging('a'), out, replace=False)
    second = staging('b')
    with pytest.raises(OutputError, match='appeared while this command ran'):
        publish_dir(second, out, replace=False)
    assert (out / 'data').read_text() == 'a' and (second / 'data').read_text() == 'b'
    with pytest.raises(OutputError, match='not ours'):
        publish_dir(second, out, replace=True, replaceable=lambda p: 'not ours')
    assert (out / 'data').read_text() == 'a'
    publish_dir(second, out, replace=True)
    assert (out / 'data').read_text() == 'b'
    assert sorted(os.listdir(tmp_path)) == ['out']     # the old one removed, nothing aside


def test_publish_dir_puts_the_old_output_back_when_the_new_cannot_go_in(tmp_path,
                                                                       monkeypatch):
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'data').write_text('old')
    stage = tmp_path / 'stage'
    stage.mkdir()
    real = fsutil.rename_noreplace

    def failing(src, dst):
        if Path(src) == stage:
            raise PermissionError(13, 'Permission denied')
        real(src, dst)

    monkeypatch.setattr(fsutil, 'rename_noreplace', failing)
    with pytest.raises(PermissionError):
        publish_dir(stage, out, replace=True)
    assert (out / 'data').read_text() == 'old'
    assert sorted(os.listdir(tmp_path)) == ['out', 'stage']


# --------------------------------------------------------------------------- the commands
@pytest.fixture(scope='module')
def bags(sim_bag, rec_bag):
    return sim_bag, rec_bag          # conftest: 1 s at 10 kHz, reconstructed with PARAMS


def _one_line(capsys, command: str, *fragments: str) -> None:
    """The command failed with one error line, its last line (reconstruct may have said
    what it found in the data before), no traceback."""
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert lines and lines[-1].startswith(f'rollover-kinematics {command}: error: '), err
    assert 'Traceback' not in err and sum(' error: ' in line for line in lines) == 1, err
    for fragment in fragments:
        assert fragment in lines[-1], err


@pytest.mark.parametrize('command', ['reconstruct', 'run', 'export', 'report', 'import'])
def test_the_output_may_not_be_the_input_not_even_with_force(bags, tmp_path, capsys, command):
    sim, rec = bags
    source = rec if command in ('export', 'report') else sim
    extra = {'export': ['--format', 'csv'], 'import': ['--format', 'csv']}.get(command, [])
    before = _tree(source)
    for out, how in ((source, 'is the input'), (source / 'x', 'is inside the input'),
                     (source.parent, 'holds the input')):
        assert main([command, str(source), '-o', str(out), '--force', *extra]) == 2
        _one_line(capsys, command, how)
    assert _tree(source) == before


def test_reconstruct_params_and_report_truth_are_inputs_too(bags, tmp_path, capsys):
    sim, rec = bags
    params = tmp_path / 'params.yaml'
    params.write_text(PARAMS.read_text())
    assert main(['reconstruct', str(sim), '-o', str(params), '--params', str(params),
                 '--force', '--quiet']) == 2
    _one_line(capsys, 'reconstruct', 'is the input')
    assert params.read_text() == PARAMS.read_text()
    assert main(['report', str(rec), '-o', str(sim), '--truth', str(sim), '--force']) == 2
    _one_line(capsys, 'report', 'is the input')
    assert (sim / 'metadata.yaml').is_file()


def test_simulate_refuses_an_existing_output_before_it_simulates(tmp_path, capsys):
    out = tmp_path / 'sim'
    out.mkdir()
    (out / 'keep').write_text('x')
    assert main(['simulate', '-o', str(out)]) == 2
    _one_line(capsys, 'simulate', 'exists already, not overwriting (use --force)')
    assert main(['simulate', '-o', str(out), '--force', '--duration', '0.1']) == 2
    _one_line(capsys, 'simulate', 'not a rosbag2 directory')
    assert _tree(out) == {'keep': b'x'}


def _appears(monkeypatch, out: Path, make) -> None:
    """Another process creates ``out`` just before this one's final rename."""
    real = fsutil.rename_noreplace
    done: list[bool] = []

    def rename(src, dst):
        if Path(dst) == out and not fsutil.exists(out) and not done:
            done.append(True)
            make(out)   # (its own publishing goes through here too: once is enough)
        real(src, dst)

    monkeypatch.setattr(fsutil, 'rename_noreplace', rename)


def _other_bag(out: Path) -> None:
    simulate_bag(out, 1000.0, 0.1, 'none', 1)


def test_reconstruct_race(bags, tmp_path, capsys, monkeypatch):
    sim, _ = bags
    out = tmp_path / 'out'
    _appears(monkeypatch, out, _other_bag)
    assert main(['reconstruct', str(sim), '-o', str(out), '--params', str(PARAMS),
                 '--quiet']) == 2
    _one_line(capsys, 'reconstruct', f'{out}: appeared while this command ran; not replacing '
                                     'it (use --force)')
    assert '/truth/odometry' in list_topics(out)            # the other bag, intact
    assert sorted(os.listdir(tmp_path)) == ['out']          # no partial left


def test_export_race_and_force(bags, tmp_path, capsys, monkeypatch):
    _, rec = bags
    out = tmp_path / 'x.csv'
    _appears(monkeypatch, out, lambda p: p.write_text('theirs'))
    assert main(['export', str(rec), '--format', 'csv', '-o', str(out)]) == 2
    _one_line(capsys, 'export', 'appeared while this command ran')
    assert out.read_text() == 'theirs' and sorted(os.listdir(tmp_path)) == ['x.csv']
    assert main(['export', str(rec), '--format', 'csv', '-o', str(out), '--force']) == 0
    assert out.read_text().startswith('# rollover_kinematics')


def test_two_exports_to_one_output(bags, tmp_path, capsys):
    _, rec = bags
    out = tmp_path / 'x.xml'
    assert main(['export', str(rec), '--format', 'madymo', '-o', str(out)]) == 0
    first = out.read_bytes()
    assert main(['export', str(rec), '--format', 'madymo', '-o', str(out), '--every', '2']) == 2
    _one_line(capsys, 'export', 'exists already')
    assert out.read_bytes() == first


@pytest.mark.slow
def test_report_race(bags, tmp_path, capsys, monkeypatch):
    pytest.importorskip('matplotlib')
    _, rec = bags
    out = tmp_path / 'report'

    def theirs(path):
        path.mkdir()
        (path / 'index.html').write_text('theirs')

    _appears(monkeypatch, out, theirs)
    assert main(['report', str(rec), '-o', str(out)]) == 2
    _one_line(capsys, 'report', 'appeared while this command ran')
    assert _tree(out) == {'index.html': b'theirs'} and sorted(os.listdir(tmp_path)) == ['report']


class _FakeGraph:
    """The node graph, without ROS: the recorder's bag appears at once."""

    def __init__(self, commands, env, echo, require_end=False):
        self.commands = commands

    def start(self):
        argv = self.commands.get('bag_recorder') or self.commands['imu_pipeline']
        out = next(a.split(':=', 1)[1] for a in argv
                   if a.startswith(('output:=', 'record:=')))
        stamps = 10**18 + np.arange(10, dtype=np.int64)
        samples = ImuSamples(stamps, np.zeros((10, 3)), np.zeros((10, 3)))
        write_rosbag2_mcap(out, [outputs.imu_topic(outputs.IMU_FILTERED_TOPIC, samples)])

    def wait(self, timeout_s, poll=None):
        pass

    def stop(self):
        pass


@pytest.mark.ros
@pytest.mark.slow
def test_two_runs_to_one_output(bags, tmp_path, capsys, monkeypatch):
    """Issue 9: the second `run` to the same -o used to replace the first silently."""
    from rollover_kinematics.graph import runner
    sim, _ = bags
    monkeypatch.setattr(runner, 'Graph', _FakeGraph)
    out = tmp_path / 'out'
    assert main(['run', str(sim), '-o', str(out), '--quiet']) == 0
    first = _tree(out)
    assert main(['run', str(sim), '-o', str(out), '--quiet']) == 2     # at the start
    _one_line(capsys, 'run', 'exists already')
    out2 = tmp_path / 'out2'
    _appears(monkeypatch, out2, _other_bag)                           # or at the end
    assert main(['run', str(sim), '-o', str(out2), '--quiet']) == 2
    _one_line(capsys, 'run', f'{out2}: appeared while this command ran')
    assert '/truth/odometry' in list_topics(out2) and _tree(out) == first
    assert sorted(os.listdir(tmp_path)) == ['out', 'out2']             # no staging left
    assert main(['run', str(sim), '-o', str(out2), '--quiet', '--force']) == 0
    assert set(list_topics(out2)) == {outputs.IMU_FILTERED_TOPIC}
    assert sorted(os.listdir(tmp_path)) == ['out', 'out2']
