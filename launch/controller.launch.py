"""The controller alone, for a real arm: its driver publishes joint_states and takes
joint_commands (see docs/driver_contract.md; check it first with
``python -m aitsm_control.trials.conformance``).

    ros2 launch aitsm_control controller.launch.py
    ros2 launch aitsm_control controller.launch.py controller_config:=itsm.yaml
    ros2 launch aitsm_control controller.launch.py namespace:=arm1

Arguments:
    controller_config  controller params file: a name in share/aitsm_control/config
                       (aitsm.yaml = the proposed TDE-AITSM law, itsm.yaml = Controller 2)
                       or an absolute path (your arm's tuned copy). Default aitsm.yaml.
    namespace          namespace of the controller and its topics; must be the driver's.
                       Default: none.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'aitsm_control'


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            'controller_config', default_value='aitsm.yaml',
            description='controller params file: aitsm.yaml, itsm.yaml (in '
                        'share/aitsm_control/config) or an absolute path'),
        DeclareLaunchArgument(
            'namespace', default_value='',
            description="namespace of the controller and its topics (the driver's)"),
        Node(
            package=PACKAGE,
            executable='controller',
            name='controller',
            namespace=LaunchConfiguration('namespace'),
            parameters=[PathJoinSubstitution(
                [FindPackageShare(PACKAGE), 'config', LaunchConfiguration('controller_config')])],
            output='screen',
        ),
    ])
