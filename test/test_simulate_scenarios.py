"""`simulate --scenario ... --params-out`, `demo --scenario`, and the end condition and
at-rest checks in what `reconstruct` prints and stores (/rollover/data_quality)."""
import numpy as np
import pytest

from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.core.summary import truth_errors
from rollover_kinematics.io.bag import read_imu
from rollover_kinematics.io.outputs import read_truth
from rollover_kinematics.io.params import load_params
from rollover_kinematics.report import read_quality
from rollover_kinematics.sim import (DollyScenario, scenario, scenario_parameters_yaml,
                                     simulate_dolly, simulate_scenario)


def _one_line_error(capsys, code, command, *fragments):
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f'rollover-kinematics {command}: error: ') and err.count('\n') == 1
    for fragment in fragments:
        assert fragment in err, err


def test_default_simulate_is_todays_dolly(tmp_path, capsys):
    """Default scenario dolly: the record of sim/dolly.py's defaults, as before."""
    assert main(['simulate', '-o', str(tmp_path / 'sim')]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / 'sim')]
    sim = simulate_dolly(DollyScenario())
    imu = read_imu(tmp_path / 'sim')
    np.testing.assert_array_equal(imu.stamps_ns, DEFAULT_STAMP_BASE_NS
                                  + np.round(sim.t * 1e9).astype(np.int64))
    np.testing.assert_array_equal(imu.angular_velocity, sim.gyro_body)
    np.testing.assert_array_equal(imu.linear_acceleration, sim.accel_body)
    assert main(['simulate', '-o', str(tmp_path / 'sim2' / 'sim'), '--scenario', 'dolly',
                 '--duration', '6']) == 0
    ours = next((tmp_path / 'sim').glob('*.mcap')).read_bytes()
    assert next((tmp_path / 'sim2' / 'sim').glob('*.mcap')).read_bytes() == ours


@pytest.mark.parametrize('name', ['curb_trip', 'corkscrew'])
def test_simulate_scenario_writes_its_parameter_file(tmp_path, capsys, name):
    bag, params = tmp_path / 'sim', tmp_path / 'params.yaml'
    assert main(['simulate', '--scenario', name, '-o', str(bag), '--params-out',
                 str(params)]) == 0
    assert capsys.readouterr().out.split() == [str(bag), str(params)]
    assert params.read_text() == scenario_parameters_yaml(scenario(name))
    assert not list(tmp_path.glob('.params.yaml.*'))
    record = scenario(name)
    truth = simulate_scenario(record)
    imu = read_imu(bag)
    np.testing.assert_array_equal(imu.linear_acceleration, truth.accel_body)
    result = reconstruct_bag(bag, tmp_path / 'out', params, '/imu/data_raw', quiet=True)
    errors = truth_errors(result.kinematics, read_truth(bag), at_s=(3.0,))
    assert errors.orientation_deg[0] <= 0.001 and errors.displacement_m[0] <= 0.005
    assert result.kinematics.stamps_ns.size == round(record.duration_s * 1e4) + 1


def test_params_out_is_not_replaced_without_force(tmp_path, capsys):
    bag, params = tmp_path / 'sim', tmp_path / 'params.yaml'
    params.write_text('keep me')
    args = ['simulate', '--scenario', 'ditch', '--duration', '2.5', '-o', str(bag),
            '--params-out', str(params)]
    _one_line_error(capsys, main(args), 'simulate', f'--params-out {params} exists already',
                    '--force')
    assert params.read_text() == 'keep me' and not bag.exists()   # checked before the bag
    assert main(args + ['--force']) == 0
    assert load_params(params)[0].initial_velocity_world == (3.0, 0.0, 0.0)
    _one_line_error(capsys, main(['simulate', '-o', str(tmp_path / 'b'), '--params-out',
                                  str(tmp_path / 'no' / 'p.yaml')]), 'simulate',
                    'directory', 'does not exist')


def test_unknown_scenario_is_an_argparse_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(['simulate', '--scenario', 'barrel_roll', '-o', str(tmp_path / 'sim')])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'barrel_roll'" in err and 'curb_trip' in err


def test_demo_scenario_batch(tmp_path, capsys):
    code = main(['demo', '--engine', 'batch', '--scenario', 'soil_trip', '--noise', 'none',
                 '--out', str(tmp_path / 'demo'), '--quiet'])
    out = capsys.readouterr().out
    assert code == 0, out
    assert 'simulating the soil_trip rollover' in out
    assert (tmp_path / 'demo' / 'params.yaml').read_text() == scenario_parameters_yaml(
        scenario('soil_trip'))
    assert 'at-rest attitude check, bias window' in out and 'end window [2.700' in out
    full = next(line for line in out.splitlines() if 'full record' in line)
    assert float(full.split()[3]) < 0.001 and float(full.split()[6]) < 0.005


def _rest_params(tmp_path, name, extra=''):
    text = scenario_parameters_yaml(scenario(name)) + '    end_condition: rest\n' + extra
    path = tmp_path / 'rest.yaml'
    path.write_text(text)
    return path


def test_reconstruct_reports_the_end_condition(tmp_path, capsys):
    bag = tmp_path / 'sim'
    assert main(['simulate', '--scenario', 'curb_trip', '--noise', 'realistic', '-o',
                 str(bag)]) == 0
    final = read_truth(bag).position_world[-1]
    params = _rest_params(tmp_path, 'curb_trip',
                          f'    final_position_world: [{float(final[0])!r}, {float(final[1])!r}, '
                          f'{float(final[2])!r}]\n')
    capsys.readouterr()
    assert main(['reconstruct', str(bag), '-o', str(tmp_path / 'out'), '--params', str(params),
                 '--quiet']) == 0
    err = capsys.readouterr().err
    assert 'end condition rest: at rest in [3.000, 4.500] s (detected)' in err
    assert 'an acceleration bias of' in err and 'mg' in err
    assert 'end condition rest: surveyed final position' in err
    assert 'at-rest attitude check, end window [3.000, 4.500] s' in err
    statuses = {s.name: s for s in read_quality(tmp_path / 'out')}
    end = statuses['rollover_kinematics: end condition']
    assert end.level == 'OK'
    values = dict(end.values)
    assert values['end_condition'] == 'rest' and values['end_window_detected'] == 'true'
    assert len(values['velocity_correction_m_s'].split()) == 3
    assert len(values['accel_bias_g'].split()) == 3
    assert values['plausible_accel_bias_m_s2'] == '0.5'
    np.testing.assert_allclose([float(v) for v in values['final_position_world_m'].split()],
                               final, rtol=1e-8)
    for window in ('bias window', 'end window'):
        status = statuses[f'rollover_kinematics: at-rest attitude ({window})']
        assert status.level == 'OK' and float(dict(status.values)['angle_deg']) < 3.0


def test_data_quality_warns_on_wrong_axes_and_implausible_correction(tmp_path, capsys):
    from rollover_kinematics.core.pipeline import ImuSamples
    from rollover_kinematics.io import outputs
    from rollover_kinematics.io.mcap_writer import write_rosbag2_mcap
    sim = simulate_scenario(scenario('dolly'))
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    flip = np.array([1.0, -1.0, -1.0])       # SAE J211 axes taken as REP-103
    write_rosbag2_mcap(tmp_path / 'flipped', [outputs.imu_topic(
        outputs.IMU_RAW_TOPIC, ImuSamples(stamps, sim.gyro_body * flip, sim.accel_body * flip))])
    params = _rest_params(tmp_path, 'dolly')
    assert main(['reconstruct', str(tmp_path / 'flipped'), '-o', str(tmp_path / 'out'),
                 '--params', str(params), '--quiet']) == 0
    err = capsys.readouterr().err
    assert 'WARNING: at-rest attitude check, bias window [0.000, 0.300] s' in err
    assert '180.000 deg' in err
    assert 'WARNING: end condition rest: the correction needs up to' in err
    statuses = {s.name: s for s in read_quality(tmp_path / 'out')}
    assert statuses['rollover_kinematics: at-rest attitude (bias window)'].level == 'WARN'
    assert statuses['rollover_kinematics: end condition'].level == 'WARN'


def test_end_condition_none_reports_none_and_a_record_that_does_not_end_at_rest(tmp_path,
                                                                                capsys):
    bag = tmp_path / 'sim'
    assert main(['simulate', '-o', str(bag), '--duration', '2']) == 0    # mid-roll at the end
    params = tmp_path / 'dolly.yaml'
    params.write_text(scenario_parameters_yaml(scenario('dolly')))
    assert main(['reconstruct', str(bag), '-o', str(tmp_path / 'out'), '--params', str(params),
                 '--quiet']) == 0
    assert 'end window: not checked' in capsys.readouterr().err
    statuses = {s.name: s for s in read_quality(tmp_path / 'out')}
    assert statuses['rollover_kinematics: end condition'].message.startswith('none:')
    end = statuses['rollover_kinematics: at-rest attitude (end window)']
    assert end.level == 'OK' and 'not checked' in end.message


@pytest.mark.slow
def test_report_summary_shows_the_end_condition_and_at_rest_checks(tmp_path):
    pytest.importorskip('matplotlib')
    from rollover_kinematics.report import write_report
    bag = tmp_path / 'sim'
    assert main(['simulate', '--scenario', 'ditch', '--noise', 'realistic', '--seed', '1', '-o',
                 str(bag)]) == 0
    params = _rest_params(tmp_path, 'ditch', '    final_position_world: [4.5, -0.6, -0.7]\n')
    reconstruct_bag(bag, tmp_path / 'out', params, '/imu/data_raw', quiet=True)
    html = write_report(tmp_path / 'out', tmp_path / 'report').read_text()
    assert ('<tr><th>end condition (drift control)</th><td class="num">OK: rest in '
            '[1.950, 4.000] s (detected); velocity correction ') in html
    assert 'm/s^2 (plausible up to 0.5 m/s^2)' in html and ' mg; ' in html
    assert '<tr><th>final position: survey, residual before correction</th>' in html
    assert '4.500, -0.600, -0.700 m; ' in html
    for window in ('bias window', 'end window'):
        assert f'<tr><th>at-rest attitude check, {window}</th><td class="num">OK: ' in html
    assert 'reconstructed gravity in [1.950, 4.000] s (warn above 3 deg)' in html
    assert 'gravity used by the reconstruction</th><td class="num">9.80665 m/s^2' in html
