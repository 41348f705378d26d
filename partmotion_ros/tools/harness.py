"""What the tests, benchmarks and soak share to drive a node: an rclpy context spinning in a
thread of its own, the installed executable as a child process, that process's memory, and a
poll with a timeout."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

# The executables `ros2 run partmotion partmotion_node` (and partmotion_lifecycle_node, the managed
# one) start, in this checkout's install/.
INSTALLED = Path(__file__).resolve().parents[2] / "install/partmotion/lib/partmotion"
INSTALLED_NODE = INSTALLED / "partmotion_node"
INSTALLED_LIFECYCLE_NODE = INSTALLED / "partmotion_lifecycle_node"


@contextmanager
def spinning() -> Iterator[tuple[Context, MultiThreadedExecutor]]:
    """An initialised rclpy context of its own and an executor spinning it in a thread.

    Nodes made with `context=` and added to the executor spin until the block ends; then every
    node is destroyed, the context shut down and the thread joined."""
    context = Context()
    rclpy.init(context=context)
    executor = MultiThreadedExecutor(context=context)
    stop = threading.Event()

    def spin() -> None:  # in short turns, so that the thread has stopped before the executor shuts down
        while not stop.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        yield context, executor
    finally:
        stop.set()
        thread.join(timeout=10)
        executor.shutdown()
        for node in list(executor.get_nodes()):
            node.destroy_node()
        rclpy.shutdown(context=context)


@contextmanager
def installed_node(
    name: str,
    parameters: dict[str, object] | None = None,
    log: IO | None = None,
    executable: Path = INSTALLED_NODE,
    namespace: str = "",
) -> Iterator[subprocess.Popen]:
    """The installed node as a child process named `name`, in `namespace` if given (parameters
    as -p name:=value), its output to log (default: discarded). On leaving, SIGINT, then a kill
    after 20 s; the process's returncode is then set."""
    if not executable.is_file():
        raise FileNotFoundError(f"{executable} not found; run `make setup` first")
    args = [str(executable), "--ros-args", "-r", f"__node:={name}"]
    if namespace:
        args += ["-r", f"__ns:={namespace}"]
    for key, value in (parameters or {}).items():
        args += ["-p", f"{key}:={value}"]
    out = log if log is not None else subprocess.DEVNULL
    proc = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ))
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def memory_mb(pid: int, key: str = "VmRSS") -> float:
    """A process's resident memory now (VmRSS) or at its peak (VmHWM), in MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"process {pid} has no {key}")


def wait_for(predicate: Callable[[], object], timeout: float = 30.0) -> bool:
    """Poll until predicate() is true or the timeout passes; whether it became true."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False


class LifecycleClient:
    """A managed node's ChangeState and GetState services, called from `node` (spinning)."""

    def __init__(self, node: Node, target: str):
        """target: the managed node's fully qualified name."""
        self._change = node.create_client(ChangeState, f"{target}/change_state")
        self._get = node.create_client(GetState, f"{target}/get_state")

    def wait(self, timeout: float = 60.0) -> bool:
        """Whether the lifecycle services came up within the timeout."""
        return self._change.wait_for_service(timeout_sec=timeout) and self._get.wait_for_service(
            timeout_sec=5
        )

    def state(self) -> str:
        return self._call(self._get, GetState.Request()).current_state.label

    def change(self, transition: int) -> bool:
        """Ask for a transition (lifecycle_msgs/Transition id); whether it succeeded."""
        return self._call(self._change, ChangeState.Request(transition=Transition(id=transition))).success

    def bring_up(self) -> bool:
        """configure, then activate."""
        return self.change(Transition.TRANSITION_CONFIGURE) and self.change(Transition.TRANSITION_ACTIVATE)

    @staticmethod
    def _call(client, request, timeout: float = 60.0):
        future = client.call_async(request)
        if not wait_for(future.done, timeout):
            raise TimeoutError(f"{client.srv_name} did not answer within {timeout:g} s")
        return future.result()
