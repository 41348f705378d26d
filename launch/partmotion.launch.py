"""Launch partmotion_node with the package's parameter file (for robot stacks with ROS launch)."""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description():
    params = os.path.join(get_package_share_directory("partmotion"), "config", "partmotion.yaml")
    return LaunchDescription(
        [
            DeclareLaunchArgument("params_file", default_value=params),
            DeclareLaunchArgument("points", default_value="points"),
            DeclareLaunchArgument("joint_states", default_value="joint_states"),
            Node(
                package="partmotion",
                executable="partmotion_node",
                name="partmotion_node",
                parameters=[LaunchConfiguration("params_file")],
                remappings=[
                    ("points", LaunchConfiguration("points")),
                    ("joint_states", LaunchConfiguration("joint_states")),
                ],
                output="screen",
            ),
        ]
    )
