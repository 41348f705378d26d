"""The partmotion node: serves ~/predict (partmotion/srv/PredictCloud).

At this stage the node carries the interface only: it answers every request with
success: false until a model and a frame pair are wired in.
"""
from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rcl_interfaces.msg import ParameterDescriptor

from partmotion.srv import PredictCloud


class PartMotionNode(Node):
    def __init__(self, **kwargs):
        super().__init__("partmotion_node", **kwargs)
        self.declare_parameter(
            "model_path", "", ParameterDescriptor(description="checkpoint to load; empty: none")
        )
        self.create_service(PredictCloud, "~/predict", self._on_predict)

    def _on_predict(self, request: PredictCloud.Request, response: PredictCloud.Response):
        response.success = False
        response.message = "no model loaded"
        return response


def main(args=None) -> None:
    rclpy.init(args=args)
    node = PartMotionNode()
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
