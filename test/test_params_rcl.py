"""`reconstruct`'s parameter files against ROS 2's own parser, file by file.

Each file below goes through `load_params` (what `reconstruct` reads) and, in a subprocess,
through rcl (`rclpy.init(args=['--ros-args', '--params-file', F])` and the overrides a node
then gets: what the nodes read). One line per file: rcl's verdict, ours, and a fragment of
our message when we refuse. For the files rcl accepts, the values rcl gives the node must be
what `read_param_file` gives (same type: bool, integer, double, string, arrays, not set) and
what `load_params` gives (the same numbers).

Verdicts that differ are the deliberate ones, where rcl takes a file silently that is
almost surely a mistake: a key given twice (rcl keeps one of the values), a list inside a
list (rcl flattens it), a file that is one plain value (rcl ignores it). Files rcl parses
whose values the nodes then refuse (an empty list is "not set", `yes` is a boolean) are
refused by `load_params` too.
"""
import json
import subprocess
import sys

import pytest

from conftest import REPO
from rollover_kinematics.core.params import PARAM_NAMES
from rollover_kinematics.io.params import ParamError, load_params, read_param_file

pytest.importorskip('rclpy', reason='rclpy (ROS 2 Jazzy) is not installed')

pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)

P = b'/**:\n  ros__parameters:\n'
K = b'kinematics_integrator:\n  ros__parameters:\n'
SHIPPED = 'config/j2114_dolly.yaml'

# name, file bytes (or a shipped file), rcl's verdict, ours, fragment of our refusal
CASES = [
    ('shipped_dolly', SHIPPED, 'accept', 'accept', None),
    ('float_list', P + b'    bias_window_s: [0.0, 0.3]\n', 'accept', 'accept', None),
    ('integer_list', P + b'    bias_window_s: [0, 1]\n', 'accept', 'accept', None),
    ('block_list', P + b'    bias_window_s:\n      - 0.0\n      - 0.3\n', 'accept', 'accept', None),
    ('exponent', P + b'    max_gap_s: 5e-2\n    gyro_cfc: 1.0E3\n', 'accept', 'accept', None),
    ('leading_dot', P + b'    max_gap_s: .05\n    accel_cfc: 60.\n', 'accept', 'accept', None),
    ('integer', P + b'    accel_cfc: 60\n', 'accept', 'accept', None),
    ('hex_integer', P + b'    accel_cfc: 0x3C\n', 'accept', 'accept', None),
    ('quoted_strings', P + b"    integrator: 'exp'\n    initial_orientation_mode: \"level\"\n", 'accept', 'accept', None),
    ('string_list', P + b'    point_names: [head, chest]\n    point_positions_base: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]\n', 'accept', 'accept', None),
    ('later_section_wins', K + b'    integrator: exp\n' + P + b'    integrator: rk4\n    gravity: 9.81\n', 'accept', 'accept', None),
    ('later_node_section_wins', P + b'    integrator: rk4\n' + K + b'    integrator: exp\n', 'accept', 'accept', None),
    ('octal_integer', P + b'    accel_cfc: 060\n', 'accept', 'accept', None),
    ('node_only_keys', K + b'    publish_rate_hz: 1000.0\n    exit_at_end: true\n', 'accept', 'accept', None),
    ('two_documents', P + b'    gravity: 9.81\n---\n' + P + b'    integrator: exp\n', 'accept', 'accept', None),
    ('nested_namespace', b'ns:\n  kinematics_integrator:\n    ros__parameters:\n      gravity: 9.81\n', 'accept', 'accept', None),
    ('empty_parameters', b'/**:\n  ros__parameters: {}\n', 'accept', 'accept', None),
    ('empty_file', b'', 'accept', 'accept', None),
    ('comments_only', b'# nothing here yet\n', 'accept', 'accept', None),
    ('utf8_bom', b'\xef\xbb\xbf' + P + b'    gravity: 9.81\n', 'accept', 'accept', None),
    ('utf8_comment', P + '    gravity: 9.81   # Prüfstand Süd, 23°\n'.encode(), 'accept', 'accept', None),
    ('utf16_bom', (P + b'    gravity: 9.81\n').decode().encode('utf-16'), 'accept', 'accept', None),
    ('mixed_int_float', P + b'    bias_window_s: [0, 0.3]\n', 'refuse', 'refuse', r"line 3: \[/\*\*\] parameter 'bias_window_s': a list mixing integers and floats is refused by ROS 2: write 0 as 0\.0"),
    ('mixed_float_int', P + b'    initial_velocity_world: [0.0, -13.408, 0]\n', 'refuse', 'refuse', 'write 0 as 0.0'),
    ('mixed_string_int', P + b'    point_names: [head, 1]\n', 'refuse', 'refuse', 'a list mixing integers and strings'),
    ('mixed_bool_int', P + b'    point_positions_base: [yes, 1]\n', 'refuse', 'refuse', 'a list mixing booleans and integers'),
    ('no_value', P + b'    gravity:\n', 'refuse', 'refuse', r"line 3: \[/\*\*\] parameter 'gravity' has no value"),
    ('no_value_in_list', P + b'    bias_window_s:\n      -\n      - 0.3\n', 'refuse', 'refuse', "parameter 'bias_window_s' has no value"),
    ('latin1_comment', P + b'    gravity: 9.81   # Pr\xfcfstand\n', 'refuse', 'refuse', r'line 3: byte 48 \(0xfc\) is not UTF-8: ROS 2 reads parameter files as UTF-8'),
    ('latin1_value', P + b'    integrator: rk\xe94\n', 'refuse', 'refuse', r'line 3: byte 42 \(0xe9\) is not UTF-8'),
    ('alias', P + b'    gravity: &g 9.81\n    max_gap_s: *g\n', 'refuse', 'refuse', r"line 4: \[/\*\*\] parameter 'max_gap_s': aliases"),
    ('tab_indent', P + b'\tgravity: 9.81\n', 'refuse', 'refuse', 'line 3, column 1: not valid YAML'),
    ('unclosed_list', P + b'    bias_window_s: [0.0, 0.3\n', 'refuse', 'refuse', 'not valid YAML'),
    ('flow_hole', P + b'    bias_window_s: [0.0, , 0.3]\n', 'refuse', 'refuse', 'line 3, column 26: not valid YAML'),
    ('value_before_ros_parameters', b'/**:\n  gravity: 9.81\n', 'refuse', 'refuse', r"line 2: section '/\*\*': 'gravity' must hold \"ros__parameters\""),
    ('no_node_name', b'ros__parameters:\n  gravity: 9.81\n', 'refuse', 'refuse', r'line 1: "ros__parameters" needs a node name'),
    ('ros_parameters_value', b'/**:\n  ros__parameters: 5\n', 'refuse', 'refuse', '\'ros__parameters\' must hold "ros__parameters" or node names'),
    ('list_at_top', b'- gravity\n', 'refuse', 'refuse', 'line 1: expected a mapping of node names'),
    ('empty_document', b'---\n', 'refuse', 'refuse', 'expected a mapping of node names'),
    ('list_as_key', P + b'    ? [a, b]\n    : 1\n', 'refuse', 'refuse', 'a key must be a name'),
    # rcl parses these; the nodes then refuse the value (as load_params does)
    ('empty_list', P + b'    point_names: []\n', 'accept', 'refuse', r"line 3: parameter 'point_names' is empty \(\[\] or \{\}\), which ROS 2 reads as not set"),
    ('empty_mapping', P + b'    bias_window_s: {}\n', 'accept', 'refuse', "'bias_window_s' is empty"),
    ('yes_is_a_bool', P + b'    gravity: yes\n', 'accept', 'refuse', "'gravity' must be a number, got True"),
    ('null_is_a_string', P + b'    gravity: null\n', 'accept', 'refuse', "'gravity' must be a number, got 'null'"),
    ('nan', P + b'    gravity: .nan\n', 'accept', 'refuse', "'gravity' must be a number, got nan"),
    ('unknown_key', P + b'    gravityy: 9.81\n', 'accept', 'refuse', "line 3: unknown parameter 'gravityy'"),
    # stricter than rcl, on purpose
    ('duplicate_key', P + b'    gravity: 9.8\n    gravity: 9.7\n', 'accept', 'refuse', r"line 4: duplicate key 'gravity' \(first at line 3\)"),
    ('duplicate_key_types', P + b'    bias_window_s: [0.0, 0.3]\n    bias_window_s: 0.3\n', 'accept', 'refuse', "duplicate key 'bias_window_s'"),
    ('duplicate_section', P + b'    gravity: 9.81\n' + P + b'    integrator: exp\n', 'accept', 'refuse', r"line 4: duplicate key '/\*\*' \(first at line 1\)"),
    ('duplicate_dotted', P + b'    a:\n      b: 1\n    a.b: 2\n', 'accept', 'refuse', r"parameter 'a\.b' is given twice \(first at line 4\)"),
    ('nested_list', P + b'    bias_window_s: [[0.0, 0.3]]\n', 'accept', 'refuse', 'a list of lists or of mappings is not a parameter'),
    ('plain_text', b'just some text\n', 'accept', 'refuse', 'line 1: expected a mapping of node names'),
]
STRICTER = {'duplicate_key', 'duplicate_key_types', 'duplicate_section', 'duplicate_dotted',
            'nested_list', 'plain_text'}

# every scalar form rcl types differently from YAML 1.1 or 1.2, in one file (read_param_file)
SCALARS = P + b'''\
    b1: yes
    b2: Off
    b3: tRue
    i1: 0x1F
    i2: 010
    i3: -0
    i4: 9223372036854775807
    d1: 08
    d2: 9223372036854775808
    d3: 1e-2
    d4: 0x1p3
    d5: inf
    d6: -.inf
    d7: nAn
    d8: 2.5e-308
    s1: 1e400
    s2: 1e-310
    s3: ~
    s4: null
    s5: 1_000
    s6: .nAn
    s7: !!str 5
    s8: "5"
    s9: |
      5
    s10: 0o10
    t1: !!float 5
    a1: {b: 1, c: {d: 2.5}}
    a2: [x, !!str 5]
    a3: [true, Y]
    a4: [1e3, .5]
'''

RCL_PROBE = r'''
import json, sys
import rclpy
from rclpy.context import Context
from rclpy.node import Node

out = {}
for name, path, namespace in json.loads(sys.argv[1]):
    context = Context()
    try:
        rclpy.init(args=['--ros-args', '--params-file', path], context=context)
    except Exception as error:                      # rcl refuses the file
        out[name] = {'refused': str(error)}
        continue
    node = Node('kinematics_integrator', namespace=namespace, context=context,
                start_parameter_services=False, enable_rosout=False)
    values = {}
    for key, parameter in node._parameter_overrides.items():
        value = parameter.value
        value = value.tolist() if hasattr(value, 'tolist') else \
            list(value) if isinstance(value, (list, tuple)) or type(value).__name__ == 'array' \
            else value
        values[key] = [parameter.type_.name, value]
    out[name] = {'accepted': values}
    node.destroy_node()
    rclpy.shutdown(context=context)
print(json.dumps(out))
'''
TYPES = {bool: 'BOOL', int: 'INTEGER', float: 'DOUBLE', str: 'STRING'}


@pytest.fixture(scope='module')
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp('params')
    out = {}
    for name, text, *_ in CASES + [('scalars', SCALARS)]:
        out[name] = folder / f'{name}.yaml'
        out[name].write_bytes((REPO / text).read_bytes() if isinstance(text, str) else text)
    return out


@pytest.fixture(scope='module')
def rcl(files):
    """{file name: {'accepted': {key: [type, value]}} or {'refused': rcl's message}}."""
    from rollover_kinematics.graph.ros_env import loopback_ros_env
    jobs = [(name, str(path), '/ns' if name == 'nested_namespace' else '/')
            for name, path in files.items()]
    done = subprocess.run([sys.executable, '-c', RCL_PROBE, json.dumps(jobs)], env=loopback_ros_env(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


def rcl_form(value):
    """A value of read_param_file as [rcl type, value]."""
    if value is None:
        return ['NOT_SET', None]
    if isinstance(value, list):
        return [TYPES[type(value[0])] + '_ARRAY', value]
    return [TYPES[type(value)], value]


def ours_for_the_node(path):
    """read_param_file's values as the node gets them: the sections in file order."""
    sections, _ = read_param_file(path)
    merged = {}
    for values in sections.values():
        merged.update(values)
    return {key: rcl_form(value) for key, value in merged.items()}


@pytest.mark.parametrize('name,text,rcl_verdict,our_verdict,fragment', CASES,
                         ids=[case[0] for case in CASES])
def test_load_params_agrees_with_rcl(files, rcl, name, text, rcl_verdict, our_verdict, fragment):
    theirs = rcl[name]
    assert ('accepted' in theirs) == (rcl_verdict == 'accept'), theirs
    if our_verdict == 'refuse':
        with pytest.raises(ParamError, match=fragment) as info:
            load_params(files[name])
        assert str(files[name]) in str(info.value) and '\n' not in str(info.value)
    if rcl_verdict == 'refuse' or name in STRICTER:
        return
    assert json.dumps(ours_for_the_node(files[name])) == json.dumps(theirs['accepted'])
    if our_verdict == 'accept':
        params, node_values = load_params(files[name])
        for key, (_, value) in theirs['accepted'].items():
            mine = getattr(params, key) if key in PARAM_NAMES else node_values[key]
            assert (list(mine) if isinstance(mine, tuple) else mine) == value, key


def test_scalars_are_typed_as_rcl_types_them(files, rcl):
    theirs = rcl['scalars']['accepted']
    ours = ours_for_the_node(files['scalars'])
    assert sorted(ours) == sorted(theirs)
    for key in theirs:
        assert json.dumps(ours[key]) == json.dumps(theirs[key]), key
