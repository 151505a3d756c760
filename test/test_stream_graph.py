"""The streaming ROS 2 graph (`rollover-kinematics run`) against the offline `reconstruct`.

Runs the real multi-process graph (player, conditioner, integrator, recorder; or the
composed conditioner + integrator) on a private ROS_DOMAIN_ID with the loopback-only
Fast DDS profile. No fixed sleeps: every wait is on a condition with a timeout.
"""
from __future__ import annotations

import ast
import json
import os
import py_compile
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rollover_kinematics.io import cdr
from rollover_kinematics.io.bag import list_topics, read_topic_raw
from rollover_kinematics.io.params import load_params
from rollover_kinematics.io.provenance import params_of, read_provenance

pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
RUN_TIMEOUT_S = 300
NODE_MODULES = ['bag_player', 'imu_conditioner', 'kinematics_integrator', 'composed',
                'bag_recorder']


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
    return env


def _run(*args: str, timeout: float = RUN_TIMEOUT_S) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'rollover_kinematics', 'run', *args],
                          cwd=REPO, env=_env(), capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope='module')
def bags(tmp_path_factory, sim_bag, rec_bag):
    """(this module's output folder, conftest's 1 s sim and its reconstruction)."""
    return tmp_path_factory.mktemp('stream'), sim_bag, rec_bag


def _odometry(bag: Path) -> cdr.OdometryArrays:
    return cdr.decode_odometry(read_topic_raw(bag, '/rollover/odometry')[1])


def _check_equal(out: Path, ref: Path) -> None:
    a, b = _odometry(ref), _odometry(out)
    assert len(b.stamps_ns) == len(a.stamps_ns)
    order = np.argsort(b.stamps_ns, kind='stable')     # log time order = receive order
    assert np.array_equal(b.stamps_ns[order], a.stamps_ns)
    assert np.abs(b.position[order] - a.position).max() <= 1e-6
    dot = np.abs(np.sum(b.orientation[order] * a.orientation, axis=1)).clip(0.0, 1.0)
    assert (2.0 * np.arccos(dot)).max() <= 1e-6
    topics = list_topics(out)
    for topic in ('/rollover/imu_filtered', '/rollover/accel', '/rollover/accel_body',
                  '/rollover/euler'):
        assert topics[topic][1] == len(a.stamps_ns), topic


@pytest.mark.parametrize('layout', ['separate', 'composed', 'single'])
def test_run_equals_reconstruct(bags, layout):
    base, sim, ref = bags
    out = base / f'out_{layout}'
    proc = _run(str(sim), '-o', str(out), '--params', str(PARAMS), '--layout', layout,
                '--filter-mode', 'zero_phase', '--quiet')
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (out / 'metadata.yaml').is_file()
    assert not list(base.glob(f'out_{layout}.partial-*'))
    _check_equal(out, ref)
    # the provenance record run_graph adds to the recorder's bag before publishing it
    record = read_provenance(out)
    assert record['written_by'] == 'run' and params_of(record) == load_params(PARAMS)[0]
    assert json.loads(record['command'])[:3] == ['rollover-kinematics', 'run', str(sim)]
    assert json.loads(record['source'])['path'] == str(sim)


@pytest.mark.parametrize('layout', ['separate', 'composed'])
def test_run_names_the_node_that_died(bags, tmp_path, layout):
    _, sim, _ = bags
    bad = tmp_path / 'bad.yaml'
    bad.write_text('imu_conditioner:\n  ros__parameters:\n    filter_mode: bogus\n')
    out = tmp_path / 'out'
    proc = _run(str(sim), '-o', str(out), '--params', str(bad), '--layout', layout)
    assert proc.returncode != 0
    name = 'imu_conditioner' if layout == 'separate' else 'imu_pipeline'
    last = proc.stderr.strip().splitlines()[-1]
    assert f'node {name} exited' in last and 'filter_mode' in last, last
    assert not out.exists()


def test_run_refuses_existing_output_and_bad_params(bags, tmp_path):
    _, sim, ref = bags
    proc = _run(str(sim), '-o', str(ref))
    assert proc.returncode == 2 and 'exists' in proc.stderr
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    no_such_key: 1\n')
    proc = _run(str(sim), '-o', str(tmp_path / 'out'), '--params', str(bad))
    assert proc.returncode == 2 and 'no_such_key' in proc.stderr


@pytest.mark.parametrize('module', NODE_MODULES)
def test_node_help(module):
    proc = subprocess.run([sys.executable, '-m', f'rollover_kinematics.nodes.{module}',
                           '--help'], cwd=REPO, env=_env(), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert 'parameters:' in proc.stdout


def _node(argv: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    from rollover_kinematics.graph.runner import child_env
    return subprocess.run([sys.executable, *argv], env=child_env(), cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize('module, args, expected', [
    ('bag_player', ['-p', 'bag:=/no/such/bag'], '/no/such/bag'),              # RolloverError
    ('imu_conditioner', ['-p', 'filter_mode:=bogus'], 'filter_mode'),
    ('kinematics_integrator', ['-p', 'no_such_key:=1'], "unknown parameter 'no_such_key'"),
    ('bag_recorder', ['-p', 'output:=/tmp/x', '-p', 'topics:=5'], 'topics'),  # ParameterException
])
def test_a_node_that_cannot_start_says_why_in_one_line_and_exits_2(module, args, expected):
    proc = _node(['-m', f'rollover_kinematics.nodes.{module}', '--ros-args', *args])
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr, proc.stderr[-3000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(f'{module}: error: ') and expected in last, last


def test_single_pipeline_names_the_nodes_it_waited_for_and_exits_1(bags, tmp_path):
    """imu_pipeline play_bag:= starts playing only once wait_for_nodes have reported progress;
    after wait_for_nodes_s it exits 1 naming them, in one line."""
    _, sim, _ = bags
    out = tmp_path / 'out'
    proc = _node(['-m', 'rollover_kinematics.nodes.composed', '--ros-args', '-p',
                  f'play_bag:={sim}', '-p', f'record:={out}', '-p',
                  "wait_for_nodes:=['nobody', 'foxglove_bridge']", '-p',
                  'wait_for_nodes_s:=1.0'])
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr, proc.stderr[-3000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last == ('imu_pipeline: error: not played: after waiting 1 s (wait_for_nodes_s) '
                    'no progress report yet from nobody, foxglove_bridge (are they running, '
                    'on the same ROS_DOMAIN_ID and RMW_IMPLEMENTATION?)'), last
    assert 'playing' not in proc.stderr


def test_single_pipeline_plays_the_bag_once_and_exits(bags, tmp_path):
    """play_bag:= without exit_at_end: one stream (the bag), recorded, then the process exits 0
    (it has no second stream to wait for); a relative imu_topic is resolved as a
    subscription's would be."""
    _, sim, ref = bags
    out = tmp_path / 'out'
    proc = _node(['-m', 'rollover_kinematics.nodes.composed', '--ros-args', '-p',
                  f'play_bag:={sim}', '-p', f'record:={out}', '-p', 'play_rate:=0.0',
                  '-p', 'imu_topic:=imu/data_raw'])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'end of stream (complete)' in proc.stderr, proc.stderr[-3000:]
    assert list_topics(out)['/rollover/odometry'][1] == list_topics(ref)['/rollover/odometry'][1]


def test_single_pipeline_refuses_an_existing_output_in_one_line(bags, tmp_path):
    """An error after the bag feed was made (the record:= bag exists): exit 2, one line,
    no traceback (the feed is destroyed as a subscription would be)."""
    _, sim, _ = bags
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    proc = _node(['-m', 'rollover_kinematics.nodes.composed', '--ros-args', '-p',
                  f'play_bag:={sim}', '-p', f'record:={out}'])
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr, proc.stderr[-3000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith('imu_pipeline: error: ') and str(out) in last, last


def test_single_pipeline_refuses_a_bad_bag_in_one_line(tmp_path):
    proc = _node(['-m', 'rollover_kinematics.nodes.composed', '--ros-args', '-p',
                  f'play_bag:={tmp_path / "missing"}', '-p', f'record:={tmp_path / "out"}'])
    assert proc.returncode == 2, proc.stderr[-3000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith('imu_pipeline: error: ') and 'missing' in last, last
    assert not (tmp_path / 'out').exists()


CRASHING_NODE = """
import sys
from rollover_kinematics.nodes.node_main import run_main
from rollover_kinematics.nodes.stream_node import StreamNode

class Crashing(StreamNode):
    def __init__(self):
        super().__init__('crashing', [])
        self.start_timer(0.01, self.tick)

    def tick(self):
        raise RuntimeError('a bug')

sys.exit(run_main('crashing', 'crashes', [], lambda: [Crashing()]))
"""


def test_a_node_that_crashes_prints_the_traceback_and_exits_1():
    proc = _node(['-c', CRASHING_NODE])
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert 'Traceback' in proc.stderr and "RuntimeError: a bug" in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == 'crashing: error: crashed (see traceback above)'


HANGING_NODE = """
import ctypes, sys, time
from rollover_kinematics.nodes.node_main import run_main
HOW = sys.argv.pop(1)
from rollover_kinematics.nodes.stream_node import StreamNode

class Hanging(StreamNode):
    def __init__(self):
        super().__init__('hanging', [])
        self.start_timer(0.01, self.tick)

    def tick(self):
        self.refuse('/imu/data_raw: bad input')
        self.stop()

    def destroy_node(self):          # the middleware's teardown, stuck
        if HOW == 'gil':
            ctypes.PyDLL(None).sleep(600)      # in C, the GIL held
        time.sleep(600)

sys.exit(run_main('hanging', 'hangs on the way out', [], lambda: [Hanging()]))
"""


@pytest.mark.parametrize('how', ['released', 'gil'])
def test_a_node_stuck_on_the_way_out_exits_with_its_status_and_where_it_hung(how):
    """node_main._guard_exit: a node whose output is complete but whose teardown hangs
    (destroy_node here) exits after EXIT_GUARD_S with its own status and one-line reason
    last, the stacks of its threads printed; with the GIL held in the stuck call, after
    EXIT_DUMP_S with status 1 and the stacks. (Before: it waited until killed.)"""
    from rollover_kinematics.graph.shm import SHM_DIR, remove_dead_shm
    from rollover_kinematics.nodes.node_main import EXIT_DUMP_S, EXIT_GUARD_S
    before = set(os.listdir(SHM_DIR))
    t0 = time.monotonic()
    try:
        proc = _node(['-c', HANGING_NODE, how], timeout=120)
    finally:            # exited without its DDS teardown: its segments are left behind
        remove_dead_shm(set(os.listdir(SHM_DIR)) - before)
    took = time.monotonic() - t0
    assert 'destroy_node' in proc.stderr, proc.stderr[-3000:]      # where it hung
    if how == 'released':
        assert proc.returncode == 2, proc.stderr[-3000:]
        assert EXIT_GUARD_S <= took < EXIT_DUMP_S, took
        assert f'stuck for {EXIT_GUARD_S:g} s on the way out' in proc.stderr, proc.stderr[-3000:]
        assert proc.stderr.strip().splitlines()[-1] == \
            'hanging: error: /imu/data_raw: bad input', proc.stderr[-3000:]
    else:
        assert proc.returncode == 1, proc.stderr[-3000:]
        assert EXIT_DUMP_S <= took < EXIT_DUMP_S + 60, took
        assert 'Timeout' in proc.stderr, proc.stderr[-3000:]      # faulthandler's dump
        assert 'hanging: error: /imu/data_raw: bad input' in proc.stderr   # before it


REFUSED_AT_START = """
import atexit, sys, time
from rollover_kinematics.errors import NodeError
from rollover_kinematics.nodes.node_main import EXIT_GUARD_S, run_main

def refuse():
    atexit.register(time.sleep, EXIT_GUARD_S + 1)     # a slow way out after it
    raise NodeError("parameter 'x' is bad")

sys.exit(run_main('refusing', 'refuses to start', [], refuse))
"""


def test_a_node_refused_at_start_keeps_its_status_however_slow_its_way_out():
    """No nodes were built: nothing to guard, so a slow exit is no reason to change the
    status (the guard, armed with status 0 there, had turned the refusal into 0)."""
    proc = _node(['-c', REFUSED_AT_START])
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert proc.stderr.strip().splitlines()[-1] == "refusing: error: parameter 'x' is bad"


@pytest.mark.parametrize('stop', [signal.SIGINT, signal.SIGTERM])
def test_recorder_closes_a_complete_bag_on_sigint_and_sigterm(tmp_path, stop):
    from rollover_kinematics.graph.runner import child_env
    out = tmp_path / 'rec'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'rollover_kinematics.nodes.bag_recorder', '--ros-args',
         '-p', f'output:={out}'], env=child_env(), cwd=REPO, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if 'recording' in line or time.monotonic() > deadline:
                break
        assert any('recording' in x for x in lines), ''.join(lines)
        proc.send_signal(stop)
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, rest
    assert (out / 'metadata.yaml').is_file()
    assert set(list_topics(out)) >= {'/rollover/odometry', '/rollover/imu_filtered'}


def test_the_integrator_is_the_conditioners_sink():
    """imu_pipeline's hand-off: the integrator has ConditionedSink's methods, with the
    same signatures; the conditioner is typed against the Protocol."""
    import inspect
    import typing

    from rollover_kinematics.nodes.handoff import ConditionedSink
    from rollover_kinematics.nodes.imu_conditioner import ImuConditioner
    from rollover_kinematics.nodes.kinematics_integrator import KinematicsIntegratorNode
    members = ['accept', 'accept_initial', 'blocked', 'end']
    assert sorted(typing.get_protocol_members(ConditionedSink)
                  if hasattr(typing, 'get_protocol_members') else members) == members
    for name in members:
        assert (inspect.signature(getattr(KinematicsIntegratorNode, name))
                == inspect.signature(getattr(ConditionedSink, name))), name
        assert getattr(ConditionedSink, name).__doc__
    hints = typing.get_type_hints(ImuConditioner.__init__)
    assert hints['handoff'] == (ConditionedSink | None)


def test_the_composed_hand_off_type_checks(tmp_path):
    """mypy: composed.py hands the integrator to the conditioner as its ConditionedSink."""
    mypy = Path(sys.executable).with_name('mypy')
    if not mypy.is_file():
        pytest.skip('mypy is not installed')
    proc = subprocess.run([str(mypy), '--ignore-missing-imports', '--follow-imports=silent',
                           '--cache-dir', str(tmp_path / 'mypy'),
                           'rollover_kinematics/nodes/composed.py'],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-1000:]


def test_raw_publish_fn_uses_publish_raw_or_else_the_public_publish():
    from rollover_kinematics.nodes.publishing import raw_publish_fn

    class Inner:
        def publish_raw(self, data):
            pass

    class Private:
        def __init__(self):
            self._Publisher__publisher = Inner()

        def publish(self, data):
            pass

    class Public:
        def publish(self, data):
            pass

    private, public = Private(), Public()
    assert raw_publish_fn(private) == private._Publisher__publisher.publish_raw
    assert raw_publish_fn(public) == public.publish


LAUNCH_FILE = REPO / 'launch' / 'rollover.launch.py'


def _console_scripts() -> set[str]:
    """The console_scripts names of setup.py (its entries are f'NAME = {PACKAGE}.x:main')."""
    return set(re.findall(r"'([\w-]+) = \{PACKAGE\}\.[\w.]+:main'",
                          (REPO / 'setup.py').read_text()))


def test_launch_file_compiles_and_names_installed_executables(tmp_path):
    """Without ROS: the file compiles and every Node(executable=...) is a console script
    of setup.py under package=PACKAGE (the rest needs `launch`: the test below)."""
    py_compile.compile(str(LAUNCH_FILE), cfile=str(tmp_path / 'launch.pyc'), doraise=True)
    tree = ast.parse(LAUNCH_FILE.read_text())
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)
             and getattr(node.func, 'id', None) == 'Node']
    named = {kw.arg: kw.value for call in calls for kw in call.keywords}
    assert calls and 'executable' in named and 'package' in named
    executables = {kw.value.value for call in calls for kw in call.keywords
                   if kw.arg == 'executable' and isinstance(kw.value, ast.Constant)}
    assert len(executables) == len(calls), 'an executable= that is not a literal'
    scripts = _console_scripts()
    assert 'imu_pipeline' in scripts and 'bag_player' in scripts, scripts
    assert executables <= scripts, executables - scripts
    assert executables == {'bag_player', 'imu_conditioner', 'kinematics_integrator',
                           'imu_pipeline', 'bag_recorder'}


def _ros_launch():
    """ROS 2's `launch` and `launch_ros`, or a skip naming what is not checked. A bare
    `import launch` is not enough: run from the repository, its launch/ folder imports as
    an (empty) namespace package of that name."""
    try:
        import launch
        import launch.actions
        import launch_ros.actions
        launch.LaunchDescription   # noqa: B018 - the real package, not the launch/ folder
    except (ImportError, AttributeError):
        pytest.skip("ROS 2 'launch'/'launch_ros' are not importable (no Jazzy wheels on "
                    'PyPI; source /opt/ros/jazzy/setup.bash): NOT checked: that the names '
                    'rollover.launch.py imports exist in them, that '
                    'generate_launch_description() builds, that its declared arguments and '
                    'defaults are DEFAULTS, and which Node actions _nodes() '
                    'makes for each layout, use_player and record')
    return launch, launch_ros


def test_launch_description_loads_where_launch_is_importable():
    import importlib.util
    launch, launch_ros = _ros_launch()
    spec = importlib.util.spec_from_file_location('rollover_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    assert isinstance(description, launch.LaunchDescription)
    declared = [e for e in description.entities
                if isinstance(e, launch.actions.DeclareLaunchArgument)]
    assert [a.name for a in declared] == list(module.DEFAULTS)
    context = launch.LaunchContext()
    for argument in declared:
        default = launch.utilities.perform_substitutions(context, argument.default_value)
        assert default == module.DEFAULTS[argument.name], argument.name
    opaque = [e for e in description.entities if isinstance(e, launch.actions.OpaqueFunction)]
    assert len(opaque) == 1

    def executables(**arguments: str) -> list[str]:
        context = launch.LaunchContext()
        context.launch_configurations.update({**module.DEFAULTS, **arguments})
        nodes = [a for a in opaque[0].execute(context) or []
                 if isinstance(a, launch_ros.actions.Node)]
        return [launch.utilities.perform_substitutions(context, n.node_executable)
                if not isinstance(n.node_executable, str) else n.node_executable
                for n in nodes]

    assert executables(layout='composed') == ['bag_player', 'imu_pipeline', 'bag_recorder']
    assert executables(layout='separate') == ['bag_player', 'imu_conditioner',
                                              'kinematics_integrator', 'bag_recorder']
    assert executables(use_player='false', record='false') == ['imu_pipeline']
