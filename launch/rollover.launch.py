"""The streaming rollover graph for a ROS 2 (Jazzy) install.

    ros2 launch rollover_kinematics rollover.launch.py bag:=/data/run1 output:=/data/run1_out
    ros2 launch rollover_kinematics rollover.launch.py bag:=... output:=... \
        layout:=composed rate:=1.0 filter_mode:=causal publish_rate_hz:=1000.0
    ros2 launch rollover_kinematics rollover.launch.py use_player:=false output:=...   # live IMU

Same nodes and parameters as `rollover-kinematics run` (one params file for every node,
config/j2114_dolly.yaml by default). Unlike `run`, this does not set a private
ROS_DOMAIN_ID or the loopback Fast DDS profile: it uses the environment it is started in
(export ROS_DOMAIN_ID / FASTDDS_DEFAULT_PROFILES_FILE beforehand to choose).
The launch ends when the recorder exits (end of stream, or Ctrl-C).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition, LaunchConfigurationEquals
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'rollover_kinematics'


def generate_launch_description() -> LaunchDescription:
    params_file = LaunchConfiguration('params_file')
    exit_at_end = LaunchConfiguration('exit_at_end')
    conditioner_params = [params_file, {
        'filter_mode': LaunchConfiguration('filter_mode'),
        'imu_topic': LaunchConfiguration('imu_topic'),
        'exit_at_end': exit_at_end,
    }]
    integrator_params = [params_file, {
        'publish_rate_hz': LaunchConfiguration('publish_rate_hz'),
        'exit_at_end': exit_at_end,
    }]
    player = Node(
        package=PACKAGE, executable='bag_player', name='bag_player', output='screen',
        condition=IfCondition(LaunchConfiguration('use_player')),
        parameters=[params_file, {
            'bag': LaunchConfiguration('bag'),
            'rate': LaunchConfiguration('rate'),
            'topics': [LaunchConfiguration('imu_topic')],
            'clock': LaunchConfiguration('clock'),
        }])
    conditioner = Node(
        package=PACKAGE, executable='imu_conditioner', name='imu_conditioner',
        output='screen', parameters=conditioner_params,
        condition=LaunchConfigurationEquals('layout', 'separate'))
    integrator = Node(
        package=PACKAGE, executable='kinematics_integrator', name='kinematics_integrator',
        output='screen', parameters=integrator_params,
        condition=LaunchConfigurationEquals('layout', 'separate'))
    # Both nodes of the composed process read the same parameter list (each takes its own).
    composed = Node(
        package=PACKAGE, executable='imu_pipeline', name='imu_pipeline', output='screen',
        parameters=conditioner_params + [integrator_params[1]],
        condition=LaunchConfigurationEquals('layout', 'composed'))
    recorder = Node(
        package=PACKAGE, executable='bag_recorder', name='bag_recorder', output='screen',
        condition=IfCondition(LaunchConfiguration('record')),
        parameters=[params_file, {
            'output': LaunchConfiguration('output'),
            'overwrite': LaunchConfiguration('overwrite'),
            'exit_at_end': exit_at_end,
        }])
    return LaunchDescription([
        DeclareLaunchArgument('bag', default_value='', description='input bag (player)'),
        DeclareLaunchArgument('output', default_value='rollover_out',
                              description='output bag directory (recorder)'),
        DeclareLaunchArgument('params_file', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'config', 'j2114_dolly.yaml']),
            description='ROS 2 parameter file for every node'),
        DeclareLaunchArgument('layout', default_value='composed',
                              choices=['separate', 'composed'],
                              description='one process per node, or conditioner + '
                                          'integrator in one process'),
        DeclareLaunchArgument('rate', default_value='1.0',
                              description='player rate: 1.0 real time, 0 as fast as possible'),
        DeclareLaunchArgument('filter_mode', default_value='zero_phase',
                              choices=['zero_phase', 'causal']),
        DeclareLaunchArgument('publish_rate_hz', default_value='0.0',
                              description='integrator outputs per second (0 = every sample)'),
        DeclareLaunchArgument('imu_topic', default_value='/imu/data_raw'),
        DeclareLaunchArgument('clock', default_value='false',
                              description='player publishes /clock'),
        DeclareLaunchArgument('use_player', default_value='true',
                              description='false: a live IMU driver publishes imu_topic'),
        DeclareLaunchArgument('record', default_value='true'),
        DeclareLaunchArgument('overwrite', default_value='false'),
        DeclareLaunchArgument('exit_at_end', default_value='true',
                              description='nodes exit at the end of the stream'),
        player, conditioner, integrator, composed, recorder,
        RegisterEventHandler(OnProcessExit(target_action=recorder,
                                           on_exit=[EmitEvent(event=Shutdown(
                                               reason='recorder finished'))])),
    ])
