"""Shared fixtures. ROS tests get their own DDS domain, discovery limited to this host."""
import os
import threading
import time

import pytest

# Set before rclpy initialises anything; subprocess nodes inherit them.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture
def ros():
    """An initialised rclpy context with a MultiThreadedExecutor spinning in a thread.

    Yields (context, executor); nodes created with `context=` and added to the executor spin.
    Everything is shut down and the thread joined before the test ends.
    """
    import rclpy
    from rclpy.executors import MultiThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = MultiThreadedExecutor(context=context)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield context, executor
    finally:
        executor.shutdown()
        for node in list(executor.get_nodes()):
            node.destroy_node()
        rclpy.shutdown(context=context)
        thread.join(timeout=10)


def wait_for(predicate, timeout: float = 30.0) -> bool:
    """Poll until predicate() is true or the timeout passes."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False
