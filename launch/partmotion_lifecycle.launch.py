"""Launch the managed partmotion node and bring it up: configure, then activate once inactive.

A robot stack with a lifecycle manager (nav2's, say) starts the node with `autostart:=false` and
orders it itself."""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

from launch import LaunchDescription


def generate_launch_description():
    params = os.path.join(get_package_share_directory("partmotion"), "config", "partmotion.yaml")
    autostart = IfCondition(LaunchConfiguration("autostart"))
    node = LifecycleNode(
        package="partmotion",
        executable="partmotion_lifecycle_node",
        name="partmotion_node",
        namespace="",
        parameters=[LaunchConfiguration("params_file")],
        remappings=[
            ("points", LaunchConfiguration("points")),
            ("joint_states", LaunchConfiguration("joint_states")),
        ],
        output="screen",
    )

    def transition(transition_id):
        return EmitEvent(
            event=ChangeState(lifecycle_node_matcher=matches_action(node), transition_id=transition_id),
            condition=autostart,
        )

    activate_when_inactive = RegisterEventHandler(
        OnStateTransition(
            target_lifecycle_node=node,
            start_state="configuring",
            goal_state="inactive",
            entities=[transition(Transition.TRANSITION_ACTIVATE)],
        )
    )
    return LaunchDescription(
        [
            DeclareLaunchArgument("params_file", default_value=params),
            DeclareLaunchArgument("points", default_value="points"),
            DeclareLaunchArgument("joint_states", default_value="joint_states"),
            DeclareLaunchArgument("autostart", default_value="true", description="configure and activate"),
            activate_when_inactive,
            node,
            transition(Transition.TRANSITION_CONFIGURE),
        ]
    )
