"""The partmotion node: an online two-frame buffer, a cached encoding, ~/predict and ~/articulation.

Subscribes to a PointCloud2 topic and a JointState topic, pairs each cloud with the joint state
nearest in time, keeps a reference frame and the newest frame whose pose differs from it by at
least `min_pose_delta`, encodes each new pair once in a worker thread, and answers
partmotion/srv/PredictCloud from the cached encoding, and partmotion/srv/GetArticulation
(~/articulation: each moving joint's axis, pivot and type, the part label of every point) from the
joints found at the encode, which also go out once per pair on ~/articulation_markers (RViz) and
~/segmentation (the labelled first cloud). Joints that moved less than `min_pose_delta` between
the two frames (the other doors of a cabinet when one opens) are held: the pair is encoded on the
joints that moved, and a query must keep the held ones where they were.

`PartMotion` is the node's work in steps a lifecycle maps onto: load (the method, the intake, the
worker), open (the publishers), connect (the subscriptions and the status timer), serve (the
services), disconnect, unload. `PartMotionNode` runs them all at construction; the managed node
(`partmotion_ros.lifecycle_node`) runs them on configure, activate, deactivate and cleanup.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from dataclasses import fields

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from sensor_msgs.msg import JointState, PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from partmotion.srv import GetArticulation, PredictCloud
from partmotion_core.fit.joints import type_unsure
from partmotion_core.fit.refine import RefineConfig
from partmotion_core.fit.registration import CameraConfig
from partmotion_core.predictor import FitState, Method, load_predictor
from partmotion_ros.articulation_msgs import camera_msg
from partmotion_ros.encoding import EncodedPair, EncodeWorker, Job
from partmotion_ros.intake import CloudDropped, FrameIntake, stamp_msg
from partmotion_ros.memory import release_freed
from partmotion_ros.pairing import Frame, check_queries
from partmotion_ros.parameters import Settings, declarations
from partmotion_ros.pointcloud2 import create_cloud
from partmotion_ros.signals import catch, stopped

NODE_NAME = "partmotion_node"
NO_PAIR = "no frame pair is ready: two frames at poses at least min_pose_delta apart are needed"
# Once per pair, latched: RViz or a planner that starts later still gets the current joints.
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
# A deep request queue: the default (10) drops requests when many clients call at once.
SERVICE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


class StartupError(RuntimeError):
    """A parameter or checkpoint the node cannot work with; main() exits with it, status 1."""


class PartMotion:
    """What the plain and the managed node share; mixed into an rclpy Node or LifecycleNode."""

    def _declare(self, enforce_read_only: bool) -> None:
        """Declare the parameters from the table and take their values; StartupError for a value
        rclpy refuses (out of range, wrong type)."""
        self._lock = threading.Lock()
        self._generation = 0  # bumped by ~/reset, deactivate, cleanup: older encodes are discarded
        self._active = False
        self.pair: EncodedPair | None = None
        self.intake: FrameIntake | None = None
        self.predictor: Method | None = None
        self._inputs: list = []  # the subscriptions
        self._status_timer = None
        self._outputs: dict[str, object] = {}  # the publishers
        self._servers: list = []
        self.last_error = ""
        try:
            self.declare_parameters("", declarations(enforce_read_only))
        except ParameterException as e:
            raise StartupError(f"cannot start: {e}") from None
        self.settings = Settings.of(
            {f.name: self.get_parameter(f.name).value for f in fields(Settings)}, False
        )
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._worker = EncodeWorker(self._encoded)  # for the node's lifetime (encoding.py says why)

    # -- parameters ---------------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate the change as a whole, then apply it: a new settings snapshot, and the values
        the intake reads on every message."""
        with self._lock:
            try:
                settings = self.settings.changed(
                    {p.name: p.value for p in params}, self.predictor is not None
                )
            except ValueError as e:
                return SetParametersResult(successful=False, reason=str(e))
            self.settings = settings
            if self.intake is not None:
                _tune(self.intake, settings)
        return SetParametersResult(successful=True)

    # -- the steps ----------------------------------------------------------------------------
    def _load(self) -> None:
        """The method and the intake; ValueError or FileNotFoundError (one sentence) for settings
        or a checkpoint that cannot work."""
        s = self.settings
        s.check()
        predictor = load_predictor(
            s.method,
            None if s.method == "screw-fit" else s.model_path or None,
            device=s.device,
            refine=RefineConfig(steps=s.refine_steps) if s.refine_steps else None,
            time_budget=None if s.method == "model" else s.fit_time_budget,
            pose_sigma=0.0 if s.method == "model" else s.pose_sigma,
            max_joints=s.max_joints,
            camera=CameraConfig(s.camera, s.max_camera_translation, s.max_camera_rotation),
        )
        with self._lock:
            self.intake = FrameIntake(
                s.sync_tolerance, s.min_pose_delta, s.names("joint_names"), s.target_frame, s.crop()
            )
            _tune(self.intake, s)
            self.counts = self.intake.counts
            self.counts.update(encodes=0, encode_errors=0, encodes_discarded=0)
            self.predictor = predictor
        # The worker hands each encoded pair to the executor, which publishes its joints.
        self._pair_ready = self.create_guard_condition(self._publish_pair)

    def _open(self, publisher: Callable) -> None:
        """The publishers, made by `publisher` (create_publisher, or a lifecycle node's own)."""
        self._outputs = {
            "predicted": publisher(PointCloud2, "~/predicted_points", 1),
            "markers": publisher(MarkerArray, "~/articulation_markers", LATCHED),
            "segmentation": publisher(PointCloud2, "~/segmentation", LATCHED),
            "status": publisher(DiagnosticArray, "~/status", 10),
        }

    def _connect(self) -> None:
        """Start taking frames. Every callback is short (the encode runs in the worker), so one
        executor thread serves them all, in arrival order."""
        s = self.settings
        self._inputs = [
            self.create_subscription(PointCloud2, s.cloud_topic, self._on_cloud, qos_profile_sensor_data),
            self.create_subscription(JointState, s.joint_state_topic, self._on_joints, 50),
        ]
        self._status_timer = self.create_timer(1.0, self.publish_status)
        self._active = True

    def _serve(self) -> None:
        """The services, last: a client that finds them finds the whole node."""
        self._servers = [
            self.create_service(PredictCloud, "~/predict", self._on_predict, qos_profile=SERVICE_QOS),
            self.create_service(GetArticulation, "~/articulation", self._on_articulation),
            self.create_service(Trigger, "~/reset", self._on_reset),
        ]

    def _disconnect(self) -> None:
        """Stop taking frames, forget the pair and discard any encode in flight."""
        self._active = False
        for subscription in self._inputs:
            self.destroy_subscription(subscription)
        self.destroy_timer(self._status_timer)
        self._inputs, self._status_timer = [], None
        self._clear()

    def _unload(self, destroy_publisher: Callable) -> None:
        """Free the method (an encode in flight is discarded), remove the services and publishers."""
        with self._lock:  # first: no encode hands back a pair after this
            self._worker.discard()
            self._generation += 1
            self.intake = self.predictor = self.pair = None
        for service in self._servers:
            self.destroy_service(service)
        for publisher in self._outputs.values():
            destroy_publisher(publisher)
        self._servers, self._outputs = [], {}
        self.destroy_guard_condition(self._pair_ready)
        release_freed()

    def _clear(self) -> None:
        with self._lock:
            if self.intake is not None:
                self.intake.reset()
            self.pair = None
            self._generation += 1

    # -- inputs -------------------------------------------------------------------------------
    def _on_joints(self, msg: JointState) -> None:
        try:
            with self._lock:  # a cloud that waited for this joint state may complete a pair
                self._submit(self.intake.joint_state(msg))
        except ValueError as e:
            self._warn(f"joint state ignored: {e}")

    def _on_cloud(self, msg: PointCloud2) -> None:
        try:
            with self._lock:
                self._submit(self.intake.cloud(msg))
        except CloudDropped as e:
            self._warn(f"cloud dropped: {e}")

    def _submit(self, pair: tuple[Frame, Frame] | None) -> None:
        """Hand a new pair to the worker with the settings and generation it belongs to (called
        under the lock: a reset cannot come between). The worker takes the newest."""
        if pair is not None:
            names = tuple(self.intake.pairer.joint_names or ())
            self._worker.submit(Job(self.predictor, pair[0], pair[1], names, self.settings, self._generation))

    def _encoded(self, job: Job, pair: EncodedPair | None, error: str) -> None:
        """From the worker: keep the pair unless a reset, deactivate or cleanup came meanwhile."""
        with self._lock:
            if pair is None:
                self.counts["encode_errors"] += 1
                self.last_error = error
            elif job.generation != self._generation:
                self.counts["encodes_discarded"] += 1
                return
            else:
                self.pair = pair
                self.counts["encodes"] += 1
                self._pair_ready.trigger()
        if error:
            self.get_logger().error(error)

    def _publish_pair(self) -> None:
        """In the executor, once per encoded pair (triggers coalesce: the newest pair's)."""
        with self._lock:
            pair, outputs = self.pair, self._outputs
        if pair is not None and outputs:
            outputs["segmentation"].publish(pair.segmentation)
            outputs["markers"].publish(pair.markers)
        self.publish_status()

    # -- services -----------------------------------------------------------------------------
    def _refusal(self) -> str:
        """Why no answer can be given now, or ''."""
        if not self._active:
            return f"{self.get_name()} is inactive: it takes no frames and answers nothing until activated"
        return NO_PAIR if self.pair is None else ""

    def _on_reset(self, request, response):
        self._clear()
        response.success, response.message = True, "frame buffer cleared"
        self.publish_status()
        return response

    def _on_predict(self, request: PredictCloud.Request, response: PredictCloud.Response):
        try:
            with self._lock:
                refusal, pair, settings, predictor = self._refusal(), self.pair, self.settings, self.predictor
            response.success, response.message = False, refusal
            if not refusal:
                response = self._predict(request, response, pair, settings, predictor)
        except Exception as e:  # the service must answer, whatever happened
            response.success, response.message = False, f"prediction failed: {e}"
            response.clouds = []
        if not response.success:
            self.get_logger().warn(f"predict refused: {response.message}")
        return response

    def _on_articulation(self, request, response: GetArticulation.Response):
        with self._lock:
            refusal, pair = self._refusal(), self.pair
        response.success = not refusal
        if refusal:
            response.message = refusal
            return response
        first, second = pair.first, pair.second
        response.joints, response.segmentation = pair.joints, pair.segmentation
        response.joint_names = list(pair.names)
        response.first_stamp, response.second_stamp = stamp_msg(first.stamp_ns), stamp_msg(second.stamp_ns)
        response.first_positions, response.second_positions = first.pose.tolist(), second.pose.tolist()
        response.camera, response.camera_motion = camera_msg(pair.state.camera)
        response.camera_agreement = float(pair.state.camera.agreement)
        held = [n for n, m in zip(pair.names, pair.moved) if not m]
        response.message = f"{len(response.joints)} moving joint(s)" + (
            f"; held still: {', '.join(held)}" if held else ""
        )
        fell = [j.name for j in response.joints if j.fallback]
        if fell:
            response.message += f"; the fit fell back for {', '.join(fell)}"
        return response

    def _predict(self, request, response, pair: EncodedPair, s: Settings, predictor: Method):
        """The answer to a request on this pair and these settings; a refusal in the message."""
        names = list(pair.names)
        order = list(request.joint_names) or names
        values = np.asarray(request.positions, dtype=np.float64)
        j = len(names)
        if sorted(order) != sorted(names) or len(set(order)) != len(order):
            response.message = f"joint_names {order} do not match the observed joints {names}"
        elif values.size == 0 or values.size % j:
            response.message = f"positions must hold n_queries x {j} values, got {values.size}"
        elif values.size // j > s.max_queries:
            response.message = (
                f"{values.size // j} query poses exceed max_queries ({s.max_queries}); ask in smaller batches"
            )
        elif not np.isfinite(values).all():
            response.message = "positions contain NaN or infinite values"
        else:
            poses = values.reshape(-1, j)[:, [order.index(n) for n in names]]
            return self._answer(poses, response, pair, s, predictor)
        return response

    def _answer(self, poses: np.ndarray, response, pair: EncodedPair, s: Settings, predictor: Method):
        """Predict at well-formed poses unless they lie out of the pair's reach or the answer
        would pass max_response_points."""
        first, second = pair.first, pair.second
        outside, refusal = check_queries(
            poses, first, second, pair.moved, pair.bound, pair.names, s.max_extrapolation
        )
        n = s.num_points
        per_cloud = len(first.points) if n <= 0 else min(n, len(first.points))
        if refusal is not None:
            response.message = refusal
            return response
        if len(poses) * per_cloud > s.max_response_points:
            response.message = (
                f"{len(poses)} queries x {per_cloud} points exceed max_response_points "
                f"({s.max_response_points}); ask for fewer poses or set num_points"
            )
            return response
        # ValueError when an answer is not finite or out of reach
        clouds = predictor.predict(pair.state, poses[:, pair.moved])
        keep = (
            slice(None)
            if n <= 0 or n >= clouds.shape[1]
            else np.linspace(0, clouds.shape[1] - 1, n).astype(int)
        )
        stamp = stamp_msg(first.stamp_ns)
        response.clouds = [create_cloud(c[keep].astype(np.float32), first.frame_id, stamp) for c in clouds]
        response.joint_names = list(pair.names)
        response.first_stamp, response.second_stamp = stamp, stamp_msg(second.stamp_ns)
        response.first_positions, response.second_positions = first.pose.tolist(), second.pose.tolist()
        response.extrapolated = outside.tolist()
        response.success = True
        response.message = "ok" if not outside.any() else f"ok; {int(outside.sum())} query(ies) extrapolated"
        if s.publish_predictions and "predicted" in self._outputs:
            self._outputs["predicted"].publish(response.clouds[-1])
        return response

    # -- status -------------------------------------------------------------------------------
    def _warn(self, text: str) -> None:
        self.last_error = text
        self.get_logger().warn(text, throttle_duration_sec=2.0)

    def publish_status(self) -> None:
        with self._lock:
            pair, intake, status = self.pair, self.intake, self._outputs.get("status")
            if intake is None or status is None:
                return
            values = {
                "pair ready": str(pair is not None),
                "joint names": ",".join(intake.pairer.joint_names or []),
                "first pose": str(pair.first.pose.tolist()) if pair else "",
                "second pose": str(pair.second.pose.tolist()) if pair else "",
                "frame id": pair.first.frame_id if pair else "",
                "frame changes": str(intake.buffer.frame_changes),
                "encode ms": f"{pair.encode_ms:.1f}" if pair else "nan",
                "camera": _camera_status(pair),
                **_fit_status(pair),
                **{k.replace("_", " "): str(v) for k, v in self.counts.items()},
                "last error": self.last_error,
            }
        ready = pair is not None
        msg = DiagnosticArray(
            status=[
                DiagnosticStatus(
                    name="partmotion",
                    hardware_id=NODE_NAME,
                    level=DiagnosticStatus.OK if ready else DiagnosticStatus.WARN,
                    message="pair ready" if ready else "waiting for a frame pair",
                    values=[KeyValue(key=k, value=v) for k, v in values.items()],
                )
            ]
        )
        msg.header.stamp = self.get_clock().now().to_msg()
        status.publish(msg)

    def destroy_node(self) -> None:
        with self._lock:  # under the lock: no encode hands back a pair after this
            self._generation += 1
            self._worker.submit(None)
        self._worker.join(timeout=5)
        super().destroy_node()


def _tune(intake: FrameIntake, s: Settings) -> None:
    """The settings the intake reads on every message (called under the node's lock)."""
    intake.buffer.min_pose_delta = s.min_pose_delta
    intake.pairer.tolerance_ns = int(s.sync_tolerance * 1e9)
    intake.pairer.max_position = s.max_joint_position
    intake.target_frame, intake.crop = s.target_frame, s.crop()
    intake.max_points, intake.max_range = s.max_points, s.max_range


def _camera_status(pair: EncodedPair | None) -> str:
    """How the camera moved between the pair's frames, as the fit found it."""
    if pair is None:
        return ""
    c = pair.state.camera
    if not c.moved:
        return "still" + (f" (agreement {c.agreement:.2f})" if np.isfinite(c.agreement) else "")
    return (
        f"{c.source}: moved {c.distance:.3f} m, turned {c.angle_deg:.2f} deg (agreement {c.agreement:.2f}), "
        f"t {np.round(c.translation, 4).tolist()}"
    )


def _fit_status(pair: EncodedPair | None) -> dict[str, str]:
    """Per fitted joint: its type (and how sure, where it was found), its parent, residual, part
    size, rate and whether the fit fell back."""
    if pair is None or not isinstance(pair.state, FitState):
        return {}
    names = pair.moving_names
    out = {}
    for jm in pair.state.articulation.joints:
        name = names[jm.joint] if jm.joint < len(names) else str(jm.joint)
        found = ""
        if np.isfinite(jm.type_margin):
            sure = "UNSURE, " if type_unsure(jm.type_margin) else ""
            found = f" (found: {sure}margin {jm.type_margin:+.2f})"
        parent = f", on {names[jm.parent]}" if 0 <= jm.parent < len(names) else ""
        out[f"fit {name}"] = (
            f"{jm.type}{found}{parent}, residual {jm.residual:.3f}, {jm.points} points, rate {jm.rate:.2f}"
            + (", FELL BACK" if jm.fallback else "")
        )
    if pair.state.articulation.notes:
        out["fit notes"] = "; ".join(pair.state.articulation.notes)
    return out


class PartMotionNode(PartMotion, Node):
    """The plain node: loads its method and starts taking frames at construction; its read-only
    parameters are read then, and rclpy refuses any later change."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._declare(enforce_read_only=True)
        try:
            self._load()
        except (ValueError, FileNotFoundError) as e:
            # Fail fast: a node that can never predict must not look alive to a launch system.
            self.destroy_node()
            raise StartupError(f"cannot start: {e}") from None
        self._open(self.create_publisher)
        self._connect()
        self._serve()


def run(
    make: Callable[[], Node], program: str, args=None, until: Callable[[Node], Future] | None = None
) -> None:
    """Start rclpy, build the node and spin it until SIGINT or SIGTERM (or until the future
    `until(node)` is done), then shut down cleanly. A StartupError exits with status 1 and its sentence.

    One thread: rclpy's MultiThreadedExecutor spent a core re-polling callbacks it could not yet
    run, which starved the intake on two cores (docs/design.md)."""
    catch()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = make()
    except StartupError as e:
        print(f"{program}: error: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(1)
    stop = stopped(node)
    done = until(node) if until else stop
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not (stop.done() or done.done()):
            executor.spin_once()
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def main(args=None) -> None:
    run(PartMotionNode, NODE_NAME, args)
