"""The simulated arm and the controller, in one namespace.

    ros2 launch aitsm_control sim_and_controller.launch.py
    ros2 launch aitsm_control sim_and_controller.launch.py controller_config:=itsm.yaml
    ros2 launch aitsm_control sim_and_controller.launch.py namespace:=arm1

Arguments:
    controller_config  controller params file: a name in share/aitsm_control/config
                       (aitsm.yaml = the proposed TDE-AITSM law, itsm.yaml = Controller 2)
                       or an absolute path. Default aitsm.yaml.
    simulator_config   simulator params file, same rule. Default simulator.yaml.
    namespace          namespace of both nodes and their topics. Default: none.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'aitsm_control'


def generate_launch_description():
    config_dir = [FindPackageShare(PACKAGE), 'config']
    namespace = LaunchConfiguration('namespace')
    return LaunchDescription([
        DeclareLaunchArgument(
            'controller_config', default_value='aitsm.yaml',
            description='controller params file: aitsm.yaml, itsm.yaml (in '
                        'share/aitsm_control/config) or an absolute path'),
        DeclareLaunchArgument(
            'simulator_config', default_value='simulator.yaml',
            description='simulator params file (in share/aitsm_control/config) or an '
                        'absolute path'),
        DeclareLaunchArgument(
            'namespace', default_value='',
            description='namespace of both nodes and their topics'),
        Node(
            package=PACKAGE,
            executable='simulator',
            name='simulator',
            namespace=namespace,
            parameters=[PathJoinSubstitution(
                config_dir + [LaunchConfiguration('simulator_config')])],
            output='screen',
        ),
        Node(
            package=PACKAGE,
            executable='controller',
            name='controller',
            namespace=namespace,
            parameters=[PathJoinSubstitution(
                config_dir + [LaunchConfiguration('controller_config')])],
            output='screen',
        ),
    ])
