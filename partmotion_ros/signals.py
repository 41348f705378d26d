"""SIGINT and SIGTERM as a wake-up of the node's executor, caught from the executable's first lines.

rclpy's own handlers shut the context down from a thread of theirs, alongside the main thread's
clean-up after the wake; with them a SIGTERM once left the node hanging (CI, cause not found).
Here a signal only wakes the executor, and the main thread alone shuts down, in order.
"""

from __future__ import annotations

import os
import signal
import threading
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.task import Future

_pipe: list[int] = []  # the read end, once caught: signals are the process's, caught once


def catch() -> None:
    """From now on SIGINT and SIGTERM only write to a pipe that `stopped` watches. The
    executables call it first, so that a signal while torch imports or the node is built stops
    the node once it is built; a second call does nothing."""
    if _pipe:
        return
    read, write = os.pipe()
    os.set_blocking(write, False)
    # the pipe first: a signal that arrives once its handler is in place must find it (the
    # handlers first left a SIGTERM sent at that moment caught and lost, the node running on)
    signal.set_wakeup_fd(write)
    for sig in (signal.SIGINT, signal.SIGTERM):
        # a handler that does nothing: the wakeup fd is written from whichever thread it hit
        signal.signal(sig, lambda *_: None)
    _pipe.append(read)


def stopped(node: Node) -> Future:
    """A future done in the node's executor at the first signal caught (at once for one caught
    before this call)."""
    from rclpy.task import Future

    catch()
    done = Future()
    guard = node.create_guard_condition(lambda: done.done() or done.set_result(True))

    def wait() -> None:
        os.read(_pipe[0], 1)
        guard.trigger()

    threading.Thread(target=wait, name="partmotion-signals", daemon=True).start()
    return done
