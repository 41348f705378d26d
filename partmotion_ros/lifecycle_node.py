"""The managed partmotion node (rclpy.lifecycle): the plain node's work, ordered by a lifecycle.

configure reads the parameters and loads the method (a setting or checkpoint that cannot work
fails the transition with one sentence; the node stays unconfigured and alive); activate starts
taking frames and serving; deactivate stops taking frames, forgets the pair and answers every
request with a refusal that says the node is inactive, keeping the loaded method; cleanup frees
the method; shutdown ends from any state, and the process exits. The read-only parameters are
read at configure: they can be changed while the node is unconfigured.
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.task import Future

from partmotion_ros.node import NODE_NAME, PartMotion, run

EXECUTABLE = "partmotion_lifecycle_node"


class ManagedPartMotionNode(PartMotion, LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._declare(enforce_read_only=False)
        self.finalized = Future()  # done at shutdown: main() stops spinning once its answer is out
        self._change_state = self._service_change_state.callback
        self._service_change_state.callback = self._on_change_state

    def _on_change_state(self, request, response):
        """rclpy raises on a transition id the current state does not have, which ends the
        executor; such a request is refused instead, with a log line."""
        available = {t[0] for t in self._state_machine.available_transitions}
        if not request.transition.label and request.transition.id not in available:
            state = self._state_machine.current_state[1]
            self.get_logger().warn(f"transition {request.transition.id} refused: the node is {state}")
            response.success = False
            return response
        return self._change_state(request, response)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._load()
        except (ValueError, FileNotFoundError) as e:
            self.get_logger().error(f"cannot configure: {e}")
            return TransitionCallbackReturn.FAILURE
        self._open(self.create_lifecycle_publisher)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._connect()
        if not self._servers:  # made once per configure; they refuse while inactive
            self._serve()
        return super().on_activate(state)  # enables the lifecycle publishers

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._disconnect()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._unload(self.destroy_lifecycle_publisher)
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        self.finalized.set_result(True)
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: free what was made; the node goes back to unconfigured."""
        self.get_logger().error(f"a transition from {state.label} failed; the node is unconfigured again")
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        """Whatever the state: stop taking frames, free the method."""
        if self._active:
            self._disconnect()
        if self.predictor is not None:
            self._unload(self.destroy_lifecycle_publisher)


def main(args=None) -> None:
    run(ManagedPartMotionNode, EXECUTABLE, args, until=lambda node: node.finalized)
