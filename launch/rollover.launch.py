"""The streaming rollover graph for a ROS 2 (Jazzy) install.

    ros2 launch rollover_kinematics rollover.launch.py bag:=/data/run1 output:=/data/run1_out
    ros2 launch rollover_kinematics rollover.launch.py bag:=... output:=... \
        params_file:=/data/j2114.yaml layout:=separate rate:=1.0 filter_mode:=causal
    ros2 launch rollover_kinematics rollover.launch.py use_player:=false output:=...   # live IMU

Same nodes, parameters and defaults as `rollover-kinematics run` (DEFAULTS below: no
parameter file unless params_file is given, playback as fast as the graph takes it,
composed layout, zero-phase filters; filter_mode goes to the conditioner and the
integrator). Unlike `run`, this does not set a private ROS_DOMAIN_ID or the loopback Fast
DDS profile: it uses the environment it is started in (`eval "$(rollover-kinematics
env)"` beforehand gives the same as `run`; `--domain-id N` joins a `run`).
The launch ends when the recorder exits (end of stream, or Ctrl-C).
"""
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction,
                            RegisterEventHandler)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'rollover_kinematics'

#: Launch arguments and their defaults: those of `rollover-kinematics run` (checked by
#: test/test_stream_env.py against the command's parser). A literal: read without ROS.
DEFAULTS = {
    'bag': '',
    'output': 'rollover_out',
    'params_file': '',                 # run --params: none
    'layout': 'composed',              # run --layout
    'rate': '0.0',                     # run --rate
    'filter_mode': 'zero_phase',       # run --filter-mode (the nodes' default)
    'publish_rate_hz': '0.0',          # run --publish-rate
    'imu_topic': '/imu/data_raw',      # run --imu-topic
    'overwrite': 'false',              # run --force
    'wait_for_subscribers_s': '60.0',  # as run starts the player
    'clock': 'false',
    'use_player': 'true',
    'record': 'true',
    'exit_at_end': 'true',
}
DESCRIPTIONS = {
    'bag': 'input bag (player)',
    'output': 'output bag directory (recorder)',
    'params_file': "ROS 2 parameter file for every node ('' = none, as run)",
    'layout': 'separate: one process per node; composed: conditioner + integrator in one; '
              'single: that process also plays the bag (no player; use_player is ignored)',
    'rate': 'player rate: 1.0 real time, 0 as fast as the graph takes the samples',
    'filter_mode': 'zero_phase or causal (conditioner and integrator)',
    'publish_rate_hz': 'integrator outputs per second (0 = every sample)',
    'imu_topic': 'IMU topic',
    'overwrite': 'recorder replaces an existing output',
    'wait_for_subscribers_s': 'player waits this long for the nodes',
    'clock': 'player publishes /clock',
    'use_player': 'false: a live IMU driver publishes imu_topic',
    'record': 'start the recorder',
    'exit_at_end': 'nodes exit at the end of the stream',
}
CHOICES = {'layout': ['separate', 'composed', 'single'],
           'filter_mode': ['zero_phase', 'causal']}


def _nodes(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name in DEFAULTS}
    files = [arg['params_file']] if arg['params_file'] else []
    exit_at_end = arg['exit_at_end']
    separate, single = arg['layout'] == 'separate', arg['layout'] == 'single'
    conditioner = {'filter_mode': arg['filter_mode'], 'imu_topic': arg['imu_topic'],
                   'exit_at_end': exit_at_end}
    integrator = {'filter_mode': arg['filter_mode'],
                  'publish_rate_hz': float(arg['publish_rate_hz']), 'exit_at_end': exit_at_end}
    nodes = []
    if arg['use_player'] == 'true' and not single:
        wait_for = ['imu_conditioner'] + (['kinematics_integrator'] if separate else [])
        if arg['record'] == 'true':
            wait_for.append('bag_recorder')
        nodes.append(Node(package=PACKAGE, executable='bag_player', name='bag_player',
                          output='screen', parameters=files + [{
                              'bag': arg['bag'], 'rate': float(arg['rate']),
                              'topics': [arg['imu_topic']], 'clock': arg['clock'] == 'true',
                              'wait_for_nodes': wait_for,
                              'wait_for_subscribers_s': float(arg['wait_for_subscribers_s']),
                              'exit_at_end': exit_at_end}]))
    if separate:
        nodes.append(Node(package=PACKAGE, executable='imu_conditioner', name='imu_conditioner',
                          output='screen', parameters=files + [conditioner]))
        nodes.append(Node(package=PACKAGE, executable='kinematics_integrator',
                          name='kinematics_integrator', output='screen',
                          parameters=files + [integrator]))
    else:
        # Both nodes of the composed process read the same parameter list (each takes its own).
        play = [{'play_bag': arg['bag'], 'play_rate': float(arg['rate']),
                 'wait_for_nodes': ['bag_recorder'] if arg['record'] == 'true' else [],
                 'wait_for_nodes_s': float(arg['wait_for_subscribers_s']),
                 # live: the tick run gives it (graph/runner.SINGLE_LIVE_TICK_S)
                 'tick_s': 0.005 if float(arg['rate']) > 0 else 0.002}] if single else []
        nodes.append(Node(package=PACKAGE, executable='imu_pipeline', name='imu_pipeline',
                          output='screen', parameters=files + [conditioner, integrator] + play))
    if arg['record'] == 'true':
        recorder = Node(package=PACKAGE, executable='bag_recorder', name='bag_recorder',
                        output='screen', parameters=files + [{
                            'output': arg['output'], 'overwrite': arg['overwrite'] == 'true',
                            'exit_at_end': exit_at_end}])
        nodes += [recorder, RegisterEventHandler(OnProcessExit(
            target_action=recorder,
            on_exit=[EmitEvent(event=Shutdown(reason='recorder finished'))]))]
    return nodes


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=value, description=DESCRIPTIONS[name],
                                **({'choices': CHOICES[name]} if name in CHOICES else {}))
          for name, value in DEFAULTS.items()),
        OpaqueFunction(function=_nodes),
    ])
