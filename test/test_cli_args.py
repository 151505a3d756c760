"""Argument checks left from the adversarial run (issue 14): each case is one line naming
the argument, exit status 2, nothing written."""
from __future__ import annotations

import pytest

from rollover_kinematics.commands import resources
from rollover_kinematics.commands.main import main


def one_line_error(capsys, argv, *fragments):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f'rollover-kinematics {argv[0]}: error: '), err
    assert err.count('\n') == 1, err
    for fragment in fragments:
        assert fragment in err, err
    return err


@pytest.mark.parametrize('extra, fragment', [
    (['--rate', 'nan'], '--rate must be a positive finite number, got nan'),
    (['--rate', 'inf'], '--rate must be a positive finite number, got inf'),
    (['--rate', '-5'], '--rate must be a positive finite number, got -5.0'),
    (['--duration', 'inf'], '--duration must be a positive finite number, got inf'),
    (['--duration', '0'], '--duration must be a positive finite number, got 0.0'),
    (['--duration', '1e9'], 'samples need about'),
    (['--rate', '1e7', '--duration', '6'], '60,000,001 samples need about'),
])
def test_simulate_bad_rate_or_duration(tmp_path, capsys, extra, fragment):
    out = tmp_path / 'sim'
    one_line_error(capsys, ['simulate', '-o', str(out), *extra], fragment)
    assert not out.exists() and not list(tmp_path.iterdir())


def test_the_memory_estimate_names_the_limit(monkeypatch):
    monkeypatch.setattr(resources, 'available_memory_bytes', lambda: 10**9)
    with pytest.raises(resources.CommandError, match=r'more than the 0\.8 GB'):
        resources.check_memory('simulate', 1_000_000, resources.SIMULATE_BYTES_PER_SAMPLE)
    resources.check_memory('simulate', 1000, resources.SIMULATE_BYTES_PER_SAMPLE)  # fits


def test_output_under_a_file(tmp_path, capsys):
    afile = tmp_path / 'afile'
    afile.write_text('x')
    one_line_error(capsys, ['simulate', '-o', str(afile / 'out'), '--duration', '0.5'],
                   f'{afile / "out"}: cannot be created: {afile} is not a directory')
    assert afile.read_text() == 'x'


def test_demo_out_is_a_file(tmp_path, capsys):
    afile = tmp_path / 'afile'
    afile.write_text('x')
    one_line_error(capsys, ['demo', '--out', str(afile), '--engine', 'batch'],
                   f'--out {afile}: cannot create the folder')
    assert afile.read_text() == 'x'


def test_demo_out_on_a_read_only_file_system(capsys):
    one_line_error(capsys, ['demo', '--out', '/proc/rollover_demo', '--engine', 'batch'],
                   '--out /proc/rollover_demo: cannot create the folder')


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(['--version'])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith('rollover-kinematics ') and out.count('\n') == 1


@pytest.fixture(scope='module')
def small_reconstruction(tmp_path_factory):
    """A 0.5 s simulated record and its reconstruction."""
    from rollover_kinematics.commands.reconstruct import reconstruct_bag
    from rollover_kinematics.commands.simulate import simulate_bag
    from rollover_kinematics.io.params import default_config_path

    work = tmp_path_factory.mktemp('small')
    simulate_bag(work / 'sim', 10_000.0, 0.5, 'none', 0)
    reconstruct_bag(work / 'sim', work / 'rec', default_config_path(), '/imu/data_raw',
                    quiet=True)
    return work / 'sim', work / 'rec'


@pytest.mark.parametrize('command', ['reconstruct', 'export', 'report'])
def test_batch_commands_refuse_a_record_the_memory_cannot_hold(
        small_reconstruction, tmp_path, capsys, monkeypatch, command):
    """The estimate (samples x bytes per sample of the command) against the memory
    available, before anything is read or written."""
    sim, rec = small_reconstruction
    monkeypatch.setattr(resources, 'available_memory_bytes', lambda: 10**8)
    out = tmp_path / 'out'
    argv = {'reconstruct': ['reconstruct', str(sim), '-o', str(out), '--quiet'],
            'export': ['export', str(rec), '--format', 'csv', '-o', str(out)],
            'report': ['report', str(rec), '-o', str(out)]}[command]
    one_line_error(capsys, argv, f'{command} ', '5,001 samples need about',
                   'more than the 0.08 GB')
    assert not list(tmp_path.iterdir())
