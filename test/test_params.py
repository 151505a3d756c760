"""Parameter files in ROS 2 layout."""
import pytest

from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.io.params import ParamError, default_config_path, load_params


def write(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    return path


def test_shipped_dolly_config_loads():
    params, node_values = load_params(default_config_path('j2114_dolly.yaml'))
    assert params == ReconstructionParams(
        initial_orientation_rpy_deg=(23.0, 0.0, 0.0), initial_velocity_world=(0.0, -13.408, 0.0),
        bias_window_s=(0.0, 0.3))
    assert node_values == {}


def test_sections_in_file_order_and_node_only_keys(tmp_path):
    path = write(tmp_path, """
kinematics_integrator:
  ros__parameters:
    integrator: exp
    publish_rate_hz: 1000.0
/**:
  ros__parameters:
    gravity: 9.81
    integrator: rk4
    accel_cfc: 180
""")
    params, node_values = load_params(path)
    assert params.gravity == 9.81 and params.accel_cfc == 180.0
    assert params.integrator == 'rk4'          # file order, as rclpy: /** comes later here
    assert node_values == {'publish_rate_hz': 1000.0}


@pytest.mark.parametrize('body,message', [
    ('gravityy: 9.8', "unknown parameter 'gravityy'"),
    ('gravity: fast', "'gravity' must be a number, got 'fast'"),
    ('gravity: true', "'gravity' must be a number"),
    ('bias_window_s: [0.1]', "'bias_window_s' must be a list of 2 numbers"),
    ('initial_velocity_world: [0, x, 0]', "'initial_velocity_world': a list mixing integers and strings"),
    ('initial_velocity_world: [0.0, x, 0.0]', "'initial_velocity_world': a list mixing floats and strings"),
    ('initial_velocity_world: [0.0, .nan, 0.0]', r"'initial_velocity_world\[1\]' must be a number, got nan"),
    ('integrator: euler', 'integrator must be one of rk4, exp'),
    ('initial_orientation_mode: upright', 'initial_orientation_mode must be one of fixed, level'),
    ('bias_window_s: [0.3, 0.1]', 'bias_window_s must be'),
    ('vehicle_dimensions_m: [4.8, 1.85]', "'vehicle_dimensions_m' must be a list of 3 numbers"),
    ('vehicle_dimensions_m: [4.8, 0.0, 1.45]', 'vehicle_dimensions_m must be 3 positive lengths'),
    ('vehicle_dimensions_m: [4.8, -1.85, 1.45]', r'got \[4.8, -1.85, 1.45\]'),
])
def test_bad_values_name_the_file_and_key(tmp_path, body, message):
    path = write(tmp_path, f'/**:\n  ros__parameters:\n    {body}\n')
    with pytest.raises(ParamError, match=message) as info:
        load_params(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize('text,message', [
    ('just text', 'expected a mapping'),
    ('/**:\n  parameters:\n    gravity: 9.8\n', r"line 3: section '/\*\*/parameters': 'gravity' must hold \"ros__parameters\""),
    ('/**: [unclosed', 'not valid YAML'),
])
def test_bad_layout_is_an_error(tmp_path, text, message):
    with pytest.raises(ParamError, match=message):
        load_params(write(tmp_path, text))


def test_missing_file_is_an_error(tmp_path):
    with pytest.raises(ParamError, match='cannot read parameter file'):
        load_params(tmp_path / 'nope.yaml')


def test_vehicle_dimensions_and_the_bridge_keys(tmp_path):
    """vehicle_dimensions_m (issue 13) is a reconstruction parameter with its description;
    the Foxglove bridge's own keys are node-only (reconstruct notes and ignores them)."""
    from rollover_kinematics.core.params import PARAM_DESCRIPTIONS
    from rollover_kinematics.io import visual
    assert ReconstructionParams().vehicle_dimensions_m == (4.8, 1.85, 1.45)
    assert 'vehicle_dimensions_m' in PARAM_DESCRIPTIONS
    path = write(tmp_path, '/**:\n  ros__parameters:\n    vehicle_dimensions_m: [4.2, 1.7, 1.5]\n'
                           '    address: 127.0.0.1:8765\n    backlog_s: 2.0\n'
                           '    message_backlog_size: 100\n    linger_s: 1.0\n'
                           '    wait_for_client_s: 30.0\n')
    params, node_values = load_params(path)
    assert visual.vehicle_dimensions(params) == (4.2, 1.7, 1.5)
    assert sorted(node_values) == ['address', 'backlog_s', 'linger_s', 'message_backlog_size',
                                   'wait_for_client_s']
