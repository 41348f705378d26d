"""Shared fixtures. ROS tests get their own DDS domain, discovery limited to this host."""

import os

import pytest

# Set before rclpy initialises anything; subprocess nodes inherit them.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture
def ros():
    """(context, executor): an rclpy context of its own, spinning in a thread until the test ends
    (partmotion_ros.harness.spinning)."""
    from partmotion_ros.harness import spinning

    with spinning() as context_and_executor:
        yield context_and_executor
