"""Shared fixtures. ROS tests get their own DDS domain, discovery limited to this host."""

import itertools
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


_namespaces = itertools.count()


@pytest.fixture
def namespace():
    """A ROS namespace no other test, and no other process on this domain, uses. Nodes and
    clients under it cannot meet a stale or foreign `partmotion_node` in the graph (another run
    that drew the same ROS_DOMAIN_ID, or a participant whose lease has not yet run out), which
    once kept a client's wait_for_service false for 20 s in CI."""
    return f"/test_{os.getpid()}_{next(_namespaces)}"
