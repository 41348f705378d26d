"""The partmotion node: an online two-frame buffer, a cached transformation grid, ~/predict.

Subscribes to a PointCloud2 topic and a JointState topic, pairs each cloud with the joint state
nearest in time, keeps a reference frame and the newest frame whose pose differs from it by at
least `min_pose_delta`, encodes each new pair once in a worker thread, and answers
partmotion/srv/PredictCloud from the cached encoding, and partmotion/srv/GetArticulation
(~/articulation: each moving joint's axis, pivot and type, the part label of every point) from the
joints found at the encode, which also go out once per pair on ~/articulation_markers (RViz) and
~/segmentation (the labelled first cloud). Joints that moved less than
`min_pose_delta` between the two frames (the other doors of a cabinet when one opens) are held:
the pair is encoded on the joints that moved, and a query must keep the held ones where they were.
"""

from __future__ import annotations

import queue
import sys
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState, PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from partmotion.srv import GetArticulation, PredictCloud
from partmotion_core.fit.refine import RefineConfig
from partmotion_core.predictor import DEFAULT_METHOD, AnyPredictor, FitState, PairState, load_predictor
from partmotion_ros.articulation_msgs import (
    SWEEP_STEPS,
    articulation_markers,
    far_corner,
    joint_msgs,
    segmentation_cloud,
)
from partmotion_ros.intake import (
    MAX_EXTRAPOLATION,
    MAX_JOINT_POSITION,
    MAX_POINTS,
    MAX_RANGE,
    MAX_RESPONSE_POINTS,
    MIN_POSE_DELTA,
    SYNC_TOLERANCE,
    CloudDropped,
    FrameIntake,
    stamp_msg,
)
from partmotion_ros.pairing import Frame, check_queries, moved_joints
from partmotion_ros.pointcloud2 import create_cloud


class StartupError(RuntimeError):
    """A parameter or checkpoint the node cannot work with; main() exits with it, status 1."""


class PartMotionNode(Node):
    def __init__(self, **kwargs):
        super().__init__("partmotion_node", **kwargs)
        param = self._declare
        param(
            "method",
            DEFAULT_METHOD,
            "hybrid: the learned model's screws finished by the articulation fit; screw-fit: the "
            "classical axis search finished by the same fit (no learning); model: the learned "
            "model alone (the fits take joints in radians and metres)",
            read_only=True,
        )
        param("model_path", "", "checkpoint to load; empty: the shipped default model", read_only=True)
        param("device", "cpu", "cpu, cuda or auto", read_only=True)
        param(
            "refine_steps",
            0,
            "model only: fit a copy of the decoder to each pair's second frame in this many steps "
            "(30 cost about four encodes); 0: off",
            integer_range=(0, 10_000),
            read_only=True,
        )
        param(
            "num_points",
            0,
            "points per predicted cloud (a subset of the first frame); 0: all of them",
            integer_range=(0, 10_000_000),
        )
        param(
            "min_pose_delta",
            MIN_POSE_DELTA,
            "least joint change (joint units) between the two frames of a pair",
            float_range=(1e-6, 1e3),
        )
        param(
            "sync_tolerance",
            SYNC_TOLERANCE,
            "largest time gap (s) between a cloud and its joint state",
            float_range=(0.0, 10.0),
        )
        param(
            "joint_names",
            [""],
            "joints that make up the part pose; empty: all joints of the first JointState",
            read_only=True,
        )
        param("prismatic_joints", [""], "names of joints measured in metres (others are radians)")
        param("cloud_topic", "points", "PointCloud2 input topic", read_only=True)
        param("joint_state_topic", "joint_states", "JointState input topic", read_only=True)
        param("publish_predictions", True, "publish the latest prediction on ~/predicted_points")
        param(
            "target_frame",
            "",
            "if set, clouds in any other frame are dropped (no tf lookup: the node works in the "
            "cloud's frame)",
        )
        param("crop_min", [0.0], "crop box lower corner x, y, z in the cloud frame; one value: no crop")
        param("crop_max", [0.0], "crop box upper corner x, y, z in the cloud frame; one value: no crop")
        param(
            "max_extrapolation",
            MAX_EXTRAPOLATION,
            "refuse targets farther outside the pair's poses than this many times |φ2 - φ1|",
            float_range=(0.0, 100.0),
        )
        param(
            "max_queries",
            64,
            "most target poses one ~/predict request may ask for (each answer is a whole cloud)",
            integer_range=(1, 10_000),
        )
        param(
            "max_response_points",
            MAX_RESPONSE_POINTS,
            "most points one ~/predict answer may hold in all (queries x points per cloud)",
            integer_range=(1_000, 100_000_000),
        )
        param(
            "max_points",
            MAX_POINTS,
            "points per input cloud; larger clouds are thinned evenly to this many (bounds the "
            "work per pair and the size of every answer)",
            integer_range=(64, 10_000_000),
        )
        param(
            "max_range",
            MAX_RANGE,
            "points farther than this from the sensor (m) are dropped and counted",
            float_range=(0.01, 1e4),
        )
        param(
            "fit_time_budget",
            10.0,
            "seconds the articulation fit may take per pair (hybrid, screw-fit); past it the fit "
            "stops with the best motion so far and the status says so",
            float_range=(0.1, 600.0),
            read_only=True,
        )
        param(
            "max_joint_position",
            MAX_JOINT_POSITION,
            "joint states with a position beyond ± this (rad or m) are refused "
            "(at most the Predictor's own bound)",
            float_range=(1e-3, MAX_JOINT_POSITION),
        )
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._lock = threading.Lock()
        names = [n for n in self.get_parameter("joint_names").value if n]
        try:
            crop = self._crop(self.get_parameter("crop_min").value, self.get_parameter("crop_max").value)
        except ValueError as e:
            raise StartupError(f"cannot start: {e}") from None
        self.intake = FrameIntake(
            self.get_parameter("sync_tolerance").value,
            self.get_parameter("min_pose_delta").value,
            names,
            self.get_parameter("target_frame").value,
            crop,
            self.get_parameter("max_points").value,
            self.get_parameter("max_range").value,
            self.get_parameter("max_joint_position").value,
        )
        self.state: PairState | FitState | None = None
        self.state_pair: tuple[Frame, Frame] | None = None
        self.state_moved: np.ndarray | None = None  # per observed joint: did it move between the frames
        self.state_bound = MIN_POSE_DELTA  # the min_pose_delta that split moved from held joints
        self.state_joints: tuple | None = None  # (ArticulatedJoint msgs, segmentation, markers) of the pair
        self.counts = self.intake.counts
        self.counts.update(encodes=0, encode_errors=0, encodes_discarded=0)
        self.last_error = ""
        self.encode_ms = float("nan")
        method = self.get_parameter("method").value
        try:
            steps = self.get_parameter("refine_steps").value
            if steps and method != "model":
                raise ValueError("refine_steps is for method 'model' only")
            path = self.get_parameter("model_path").value or None
            self.predictor: AnyPredictor = load_predictor(
                method,
                None if method == "screw-fit" else path,
                device=self.get_parameter("device").value,
                refine=RefineConfig(steps=steps) if steps else None,
                time_budget=None if method == "model" else self.get_parameter("fit_time_budget").value,
            )
        except (ValueError, FileNotFoundError) as e:
            # Fail fast: a node that can never predict must not look alive to a launch system.
            raise StartupError(f"cannot start: {e}") from None

        # Bumped by ~/reset: an encode that started before it is discarded when it finishes.
        self._generation = 0
        self._jobs: queue.Queue[tuple[tuple[Frame, Frame], int] | None] = queue.Queue(maxsize=1)
        self._stopping = threading.Event()  # set by destroy_node: an encode still running publishes nothing

        self.pred_pub = self.create_publisher(PointCloud2, "~/predicted_points", 1)
        # Once per pair, latched: RViz or a planner that starts later still gets the current joints.
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.markers_pub = self.create_publisher(MarkerArray, "~/articulation_markers", latched)
        self.segmentation_pub = self.create_publisher(PointCloud2, "~/segmentation", latched)
        self.status_pub = self.create_publisher(DiagnosticArray, "~/status", 10)
        # The worker hands each encoded pair to the executor, which publishes its joints.
        self._encoded = self.create_guard_condition(self._publish_pair)
        self._worker = threading.Thread(target=self._encode_loop, name="partmotion-encode", daemon=True)
        self._worker.start()
        # Every callback is short (the encode runs in the worker), so one executor thread serves them
        # all, in arrival order; see main() for why it is not a MultiThreadedExecutor.
        self.create_subscription(
            PointCloud2, self.get_parameter("cloud_topic").value, self._on_cloud, qos_profile_sensor_data
        )
        self.create_subscription(
            JointState, self.get_parameter("joint_state_topic").value, self._on_joints, 50
        )
        self.create_timer(1.0, self.publish_status)
        # The services last: a client that finds them finds the whole node.
        # A deep request queue: the default (10) drops requests when many clients call at once.
        service_qos = QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
        )
        self.create_service(PredictCloud, "~/predict", self._on_predict, qos_profile=service_qos)
        self.create_service(GetArticulation, "~/articulation", self._on_articulation)
        self.create_service(Trigger, "~/reset", self._on_reset)

    # -- parameters ---------------------------------------------------------------------------
    def _declare(self, name, default, description, float_range=None, integer_range=None, read_only=False):
        """read_only: read at start-up (the model, the topics); rclpy refuses any later change."""
        desc = ParameterDescriptor(description=description, read_only=read_only)
        if float_range:
            desc.floating_point_range = [
                FloatingPointRange(from_value=float(float_range[0]), to_value=float(float_range[1]))
            ]
        if integer_range:
            desc.integer_range = [IntegerRange(from_value=integer_range[0], to_value=integer_range[1])]
        if isinstance(default, list):
            desc.type = (
                ParameterType.PARAMETER_STRING_ARRAY
                if isinstance(default[0], str)
                else ParameterType.PARAMETER_DOUBLE_ARRAY
            )
        self.declare_parameter(name, default, desc)

    @staticmethod
    def _crop(lo, hi) -> tuple[np.ndarray, np.ndarray] | None:
        """The crop box, None for no crop; ValueError (one sentence) for a box that would drop
        everything or nothing by accident."""
        for name, v in (("crop_min", lo), ("crop_max", hi)):
            if len(v) not in (1, 3):
                raise ValueError(f"{name} takes x, y, z (or one value for no crop)")
        if len(lo) != 3 or len(hi) != 3:
            return None
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise ValueError("crop_min and crop_max must be finite")
        if (lo >= hi).any():
            raise ValueError(f"crop_min {lo.tolist()} must lie below crop_max {hi.tolist()} on every axis")
        return lo, hi

    def _check_parameters(self, params) -> SetParametersResult:
        values = {p.name: p.value for p in params}
        if "crop_min" in values or "crop_max" in values:
            try:
                self._crop(
                    values.get("crop_min", self.get_parameter("crop_min").value),
                    values.get("crop_max", self.get_parameter("crop_max").value),
                )
            except ValueError as e:
                return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        """After a change passed the checks: the values the intake reads on every message."""
        values = {p.name: p.value for p in params}
        with self._lock:
            if "min_pose_delta" in values:
                self.intake.buffer.min_pose_delta = float(values["min_pose_delta"])
            if "sync_tolerance" in values:
                self.intake.pairer.tolerance_ns = int(float(values["sync_tolerance"]) * 1e9)
            if "target_frame" in values:
                self.intake.target_frame = values["target_frame"]
            if "max_points" in values:
                self.intake.max_points = int(values["max_points"])
            if "max_range" in values:
                self.intake.max_range = float(values["max_range"])
            if "max_joint_position" in values:
                self.intake.pairer.max_position = float(values["max_joint_position"])
            if "crop_min" in values or "crop_max" in values:
                self.intake.crop = self._crop(
                    self.get_parameter("crop_min").value, self.get_parameter("crop_max").value
                )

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
        """Hand a new pair to the worker, with the generation it belongs to (called under the lock:
        a reset cannot come between). The worker takes the newest; an older waiting one is replaced."""
        if pair is None:
            return
        try:
            self._jobs.get_nowait()
        except queue.Empty:
            pass
        self._jobs.put((pair, self._generation))

    def _encode_loop(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            pair, generation = job
            first, second = pair
            names = self.intake.pairer.joint_names or []
            prismatic = np.array(
                [n in set(self.get_parameter("prismatic_joints").value) for n in names], dtype=bool
            )
            # the pairer guarantees that one joint moved by min_pose_delta; the others are held, with
            # this bound kept beside the state, so a later change of the parameter cannot move it
            bound = self.intake.buffer.min_pose_delta
            moved = moved_joints(first, second, bound)
            t = time.perf_counter()
            try:
                state = self.predictor.encode(
                    first.points,
                    first.pose[moved],
                    second.points,
                    second.pose[moved],
                    prismatic=prismatic[moved] if len(prismatic) == len(moved) else None,
                )
                ms = (time.perf_counter() - t) * 1000
                joints = self._joints(state, pair, moved, [n for n, m in zip(names, moved) if m])
            except Exception as e:  # a failed encode must not kill the worker
                self.counts["encode_errors"] += 1
                self.last_error = f"encoding failed: {e}"
                self.get_logger().error(self.last_error)
                continue
            with self._lock:
                if generation != self._generation:  # ~/reset came while this pair encoded
                    self.counts["encodes_discarded"] += 1
                    continue
                self.state, self.state_pair, self.state_moved, self.state_bound = state, pair, moved, bound
                self.state_joints = joints
                self.encode_ms = ms
                self.counts["encodes"] += 1
                if self._stopping.is_set():  # destroy_node came while this pair encoded
                    return
                self._encoded.trigger()

    def _publish_pair(self) -> None:
        """In the executor, once per encoded pair (triggers coalesce: the newest pair's)."""
        with self._lock:
            joints = self.state_joints
        if joints is not None:
            self.segmentation_pub.publish(joints[1])
            self.markers_pub.publish(joints[2])
        self.publish_status()

    def _joints(self, state, pair: tuple[Frame, Frame], moved: np.ndarray, names: list[str]) -> tuple:
        """The pair's joints as (ArticulatedJoint msgs, segmentation cloud, markers). Each sweep
        runs over the range ~/predict answers: the observed one widened by max_extrapolation."""
        first, second = pair
        found = self.predictor.articulation(state)
        a, b = first.pose[moved], second.pose[moved]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        reach = self.get_parameter("max_extrapolation").value * (hi - lo)
        sweeps = {}
        for jm in found:
            corner = far_corner(state.cloud1, jm.labels == jm.joint + 1, jm.type, jm.axis, jm.pivot)
            if corner is not None:
                poses = np.repeat(a[None], SWEEP_STEPS, axis=0)
                poses[:, jm.joint] = np.linspace(
                    lo[jm.joint] - reach[jm.joint], hi[jm.joint] + reach[jm.joint], SWEEP_STEPS
                )
                sweeps[jm.joint] = self.predictor.predict(state, poses)[:, corner]
        stamp = stamp_msg(first.stamp_ns)
        labels = found[0].labels if found else np.zeros(len(state.cloud1), int)
        return (
            joint_msgs(found, names),
            segmentation_cloud(state.cloud1, labels, first.frame_id, stamp),
            articulation_markers(found, names, state.cloud1, sweeps, first.frame_id, stamp),
        )

    # -- services -----------------------------------------------------------------------------
    def _on_reset(self, request, response):
        with self._lock:
            self.intake.reset()
            self.state = self.state_pair = self.state_moved = self.state_joints = None
            self._generation += 1
        response.success, response.message = True, "frame buffer cleared"
        self.publish_status()
        return response

    def _on_predict(self, request: PredictCloud.Request, response: PredictCloud.Response):
        try:
            response = self._predict(request, response)
        except Exception as e:  # the service must answer, whatever happened
            response.success, response.message = False, f"prediction failed: {e}"
            response.clouds = []
        if not response.success:
            self.get_logger().warn(f"predict refused: {response.message}")
        return response

    def _on_articulation(self, request, response: GetArticulation.Response):
        with self._lock:
            pair, joints, moved = self.state_pair, self.state_joints, self.state_moved
            names = list(self.intake.pairer.joint_names or [])
        if pair is None or joints is None:
            response.success = False
            response.message = (
                "no frame pair is ready: two frames at poses at least min_pose_delta apart are needed"
            )
            return response
        first, second = pair
        response.joints, response.segmentation = joints[0], joints[1]
        response.joint_names = names
        response.first_stamp, response.second_stamp = stamp_msg(first.stamp_ns), stamp_msg(second.stamp_ns)
        response.first_positions, response.second_positions = first.pose.tolist(), second.pose.tolist()
        response.success = True
        held = [n for n, m in zip(names, moved) if not m]
        response.message = f"{len(response.joints)} moving joint(s)" + (
            f"; held still: {', '.join(held)}" if held else ""
        )
        fell = [j.name for j in response.joints if j.fallback]
        if fell:
            response.message += f"; the fit fell back for {', '.join(fell)}"
        return response

    def _predict(self, request, response):
        response.success = False
        with self._lock:
            state, pair, moved, bound = self.state, self.state_pair, self.state_moved, self.state_bound
            names = self.intake.pairer.joint_names
        if state is None or pair is None:
            response.message = (
                "no frame pair is ready: two frames at poses at least min_pose_delta apart are needed"
            )
            return response
        order = list(request.joint_names) or list(names)
        if sorted(order) != sorted(names) or len(set(order)) != len(order):
            response.message = f"joint_names {order} do not match the observed joints {names}"
            return response
        values = np.asarray(request.positions, dtype=np.float64)
        j = len(names)
        if values.size == 0 or values.size % j:
            response.message = f"positions must hold n_queries x {j} values, got {values.size}"
            return response
        limit = self.get_parameter("max_queries").value
        if values.size // j > limit:
            response.message = (
                f"{values.size // j} query poses exceed max_queries ({limit}); ask in smaller batches"
            )
            return response
        poses = values.reshape(-1, j)[:, [order.index(n) for n in names]]
        if not np.isfinite(poses).all():
            response.message = "positions contain NaN or infinite values"
            return response
        first, second = pair
        outside, refusal = check_queries(
            poses, first, second, moved, bound, names, self.get_parameter("max_extrapolation").value
        )
        if refusal is not None:
            response.message = refusal
            return response
        poses = poses[:, moved]
        n = self.get_parameter("num_points").value
        per_cloud = len(first.points) if n <= 0 else min(n, len(first.points))
        cap = self.get_parameter("max_response_points").value
        if len(poses) * per_cloud > cap:
            response.message = (
                f"{len(poses)} queries x {per_cloud} points exceed max_response_points ({cap}); "
                "ask for fewer poses or set num_points"
            )
            return response
        # ValueError when an answer is not finite or out of reach
        clouds = self.predictor.predict(state, poses)
        keep = (
            slice(None)
            if n <= 0 or n >= clouds.shape[1]
            else np.linspace(0, clouds.shape[1] - 1, n).astype(int)
        )
        stamp = stamp_msg(first.stamp_ns)
        response.clouds = [create_cloud(c[keep].astype(np.float32), first.frame_id, stamp) for c in clouds]
        response.joint_names = list(names)
        response.first_stamp, response.second_stamp = stamp, stamp_msg(second.stamp_ns)
        response.first_positions, response.second_positions = first.pose.tolist(), second.pose.tolist()
        response.extrapolated = outside.tolist()
        response.success = True
        response.message = "ok" if not outside.any() else f"ok; {int(outside.sum())} query(ies) extrapolated"
        if self.get_parameter("publish_predictions").value:
            self.pred_pub.publish(response.clouds[-1])
        return response

    # -- status -------------------------------------------------------------------------------
    def _warn(self, text: str) -> None:
        self.last_error = text
        self.get_logger().warn(text, throttle_duration_sec=2.0)

    def publish_status(self) -> None:
        with self._lock:
            pair = self.state_pair
            ready = self.state is not None
            values = {
                "pair ready": str(ready),
                "joint names": ",".join(self.intake.pairer.joint_names or []),
                "first pose": str(pair[0].pose.tolist()) if pair else "",
                "second pose": str(pair[1].pose.tolist()) if pair else "",
                "frame id": pair[0].frame_id if pair else "",
                "frame changes": str(self.intake.buffer.frame_changes),
                "encode ms": f"{self.encode_ms:.1f}",
                **self._fit_status(),
                **{k.replace("_", " "): str(v) for k, v in self.counts.items()},
                "last error": self.last_error,
            }
        status = DiagnosticStatus(
            name="partmotion",
            hardware_id="partmotion_node",
            level=DiagnosticStatus.OK if ready else DiagnosticStatus.WARN,
            message="pair ready" if ready else "waiting for a frame pair",
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(msg)

    def _fit_status(self) -> dict[str, str]:
        """Per fitted joint: its residual and whether the fit fell back (called under the lock)."""
        if not isinstance(self.state, FitState):
            return {}
        names = [n for n, m in zip(self.intake.pairer.joint_names or [], self.state_moved) if m]
        out = {}
        for jm in self.state.articulation.joints:
            name = names[jm.joint] if jm.joint < len(names) else str(jm.joint)
            out[f"fit {name}"] = (
                f"{jm.type}, residual {jm.residual:.3f}, {jm.points} points, rate {jm.rate:.2f}"
                + (", FELL BACK" if jm.fallback else "")
            )
        if self.state.articulation.notes:
            out["fit notes"] = "; ".join(self.state.articulation.notes)
        return out

    def destroy_node(self) -> None:
        with self._lock:  # under the lock: no encode triggers the guard condition after this
            self._stopping.set()
            try:
                self._jobs.get_nowait()
            except queue.Empty:
                pass
            self._jobs.put(None)  # the worker's stop signal
        self._worker.join(timeout=5)
        super().destroy_node()


def main(args=None) -> None:
    rclpy.init(args=args)
    try:
        node = PartMotionNode()
    except StartupError as e:
        print(f"partmotion_node: error: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(1)
    except Exception:
        if rclpy.ok():
            raise
        return  # SIGINT or SIGTERM came while the node was being built: a clean stop
    # One thread: rclpy's MultiThreadedExecutor spent a core re-polling callbacks it could not yet
    # run, so on 2 cores a 30 Hz stream lost most clouds' joint states and ~/predict's p99 passed
    # 100 ms while pairs encoded (`make soak`; README, "The node").
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
