"""Shared fixtures. ROS tests get their own DDS domain, discovery limited to this host."""

import itertools
import os
from dataclasses import dataclass

import numpy as np
import pytest

# Set before rclpy initialises anything; subprocess nodes inherit them.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture
def ros():
    """(context, executor): an rclpy context of its own, spinning in a thread until the test ends
    (partmotion_ros.tools.harness.spinning)."""
    from partmotion_ros.tools.harness import spinning

    with spinning() as context_and_executor:
        yield context_and_executor


_namespaces = itertools.count()


@pytest.fixture
def namespace():
    """A ROS namespace no other test, and no other process on this domain, uses. Nodes and
    clients under it cannot meet a stale or foreign `partmotion_node` in the graph (another run
    that drew the same ROS_DOMAIN_ID, or a participant whose lease has not yet run out)."""
    return f"/test_{os.getpid()}_{next(_namespaces)}"


@dataclass
class ObservedPair:
    """Two clean full-surface frames of a procedural object in a sensor frame, and its truth."""

    obj: object  # the ArticulatedObject
    placement: np.ndarray  # object to sensor
    o1: object  # the two Observations
    o2: object
    q1: np.ndarray  # their joint positions
    q2: np.ndarray
    axes: np.ndarray  # (J, 3) every joint's axis at q1, sensor frame
    points: np.ndarray  # (J, 3) a point on each axis
    labels: np.ndarray  # (N1,) the joint moving each point of the first frame, -1 static
    extent: float  # the first frame's largest extent

    @property
    def clouds(self):
        return self.o1.points, self.o2.points

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.obj.movable_joints]

    @property
    def axis(self) -> np.ndarray:  # the first joint's
        return self.axes[0]

    @property
    def point(self) -> np.ndarray:
        return self.points[0]

    @property
    def moving(self) -> np.ndarray:
        return self.labels >= 0


@pytest.fixture
def observed_pair(observed_object):
    """observed_pair(category, seed, q1, q2, points=2048) -> ObservedPair: the object `seed` of
    the category, placed and observed with a generator seeded by `seed`."""
    from partmotion_core.data.procedural import make_object

    def make(category: str, seed: int, q1, q2, points: int = 2048) -> ObservedPair:
        return observed_object(make_object(category, seed), seed, q1, q2, points)

    return make


@pytest.fixture
def observed_object():
    """observed_object(obj, seed, q1, q2, points=2048) -> ObservedPair: any ArticulatedObject
    placed and observed with a generator seeded by `seed`."""
    from partmotion_core.data.observe import ObservationConfig, observe, random_placement

    def make(obj, seed: int, q1, q2, points: int = 2048) -> ObservedPair:
        rng = np.random.default_rng(seed)
        placement = random_placement(rng)
        cfg = ObservationConfig(points=points)
        q1, q2 = np.atleast_1d(np.asarray(q1, float)), np.atleast_1d(np.asarray(q2, float))
        o1, o2 = observe(obj, q1, placement, cfg, rng), observe(obj, q2, placement, cfg, rng)
        axes, on_axes = obj.joint_frames(q1)
        return ObservedPair(
            obj,
            placement,
            o1,
            o2,
            q1,
            q2,
            axes @ placement[:3, :3].T,
            on_axes @ placement[:3, :3].T + placement[:3, 3],
            obj.link_mover[o1.draw.link],
            float(np.ptp(o1.points, axis=0).max()),
        )

    return make


@pytest.fixture(scope="session")
def tiny():
    """A ModelConfig small enough to train and run in seconds."""
    from partmotion_core.model import ModelConfig

    return ModelConfig(
        points=128,
        sa1_points=32,
        sa1_k=8,
        sa1_mlp=(8, 16),
        sa2_points=16,
        sa2_k=8,
        sa2_mlp=(16, 32),
        point_dim=16,
        pose_dim=8,
        art_channels=8,
        grid=8,
        unet_channels=(8, 16),
        decoder_hidden=(32,),
    )


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """A dataset of 4 laptops and 4 doors, 4 samples each, 192 points per cloud."""
    from partmotion_core.data.dataset import DatasetSpec, generate
    from partmotion_core.data.observe import ObservationConfig
    from partmotion_core.data.samples import SampleConfig

    out = tmp_path_factory.mktemp("data")
    spec = DatasetSpec(
        categories=["laptop", "door"],
        objects_per_category=4,
        samples_per_object=4,
        seed=3,
        sample=SampleConfig(ObservationConfig(points=192)),
    )
    generate(out, spec, workers=1, progress=False)
    return out


@pytest.fixture
def screw_decoder(tiny):
    """screw_decoder(w, c, v, feat_dim=4): a 1-joint screw decoder whose output is the constant
    (w, c, v) for every point."""
    from dataclasses import replace

    import torch

    from partmotion_core.model import MotionDecoder

    def make(w, c, v, feat_dim=4):
        dec = MotionDecoder(replace(tiny, n_joints=1), feat_dim=feat_dim)
        with torch.no_grad():
            dec.net[-1].bias.copy_(torch.tensor([*w, *c, *v], dtype=torch.float32))
        return dec

    return make
