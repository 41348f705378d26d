"""The generator's robot-like conditions: clutter, range-dependent depth noise, flying pixels."""

import numpy as np
import pytest
from test_data import REAL

from partmotion_core.data.clutter import CLUTTER_SHARE, with_clutter
from partmotion_core.data.observe import ObservationConfig, observe, random_camera, random_placement
from partmotion_core.data.procedural import make_object
from partmotion_core.data.samples import SampleConfig, make_sample
from partmotion_core.data.urdf import load_urdf


def test_clutter_is_static_but_the_gripper_moves_with_its_part():
    obj = make_object("door", 3)
    cfg = SampleConfig(ObservationConfig(points=2000, clutter=("floor", "wall", "box", "gripper")))
    s = make_sample(obj, cfg, np.random.default_rng(0))
    on = s.clutter1
    moved = np.linalg.norm(s.target1 - s.points1, axis=1)
    static = on & (s.labels1 == -1)
    gripper = on & (s.labels1 == 0)
    assert abs(static.mean() - CLUTTER_SHARE) < 0.01  # floor, wall and box
    assert gripper.sum() > 10  # the gripper on the leaf, drawn as densely as the leaf
    assert moved[static].max() < 1e-6
    assert np.median(moved[gripper]) > 0.05 and moved[s.labels1 == 0].min() >= 0
    # the clutter surrounds the object: the floor under its lowest point, the wall behind it
    body = s.points1[~on]
    assert s.points1[static, 2].min() <= body[:, 2].min() + 1e-3


def test_the_wall_stands_behind_the_front_and_faces_it():
    obj = make_object("refrigerator", 1)  # ours face -y
    scene, clutter = with_clutter(obj, ("wall",), np.array([0]), np.random.default_rng(0))
    wall = scene.links["clutter_wall"].mesh
    assert clutter[scene.link_names.index("clutter_wall")] and clutter.sum() == 1
    assert wall.vertices[:, 1].min() > obj.bounds(obj.limits[:, 1])[1, 1]
    assert np.allclose(wall.face_normals, [0, -1, 0])


@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/real_objects is not present")
def test_a_urdf_objects_front_is_where_its_door_opens():
    door = load_urdf(REAL / "door_8983" / "mobility.urdf")  # PartNet's doors open towards -x
    assert door.front == (0, -1.0)


def single_view(cfg: ObservationConfig, seed: int = 0):
    obj = make_object("oven", 1)
    rng = np.random.default_rng(seed)
    q = obj.limits.mean(axis=1)
    placement = random_placement(rng)
    cam = random_camera(rng, obj, q, placement)
    clean = observe(
        obj, q, placement, ObservationConfig(points=cfg.points, partial=True), np.random.default_rng(1), cam
    )
    return clean, observe(obj, q, placement, cfg, np.random.default_rng(1), cam), cam


def test_range_noise_grows_with_the_square_of_the_range():
    clean, noisy, cam = single_view(ObservationConfig(points=3000, partial=True, depth_noise_quadratic=0.01))
    reach = np.linalg.norm(clean.points - cam, axis=1)
    err = np.linalg.norm(noisy.points - clean.points, axis=1)
    near, far = reach < np.quantile(reach, 0.3), reach > np.quantile(reach, 0.7)
    expected = (0.01 * reach[far] ** 2).mean() / (0.01 * reach[near] ** 2).mean()
    assert err[far].mean() / err[near].mean() == pytest.approx(expected, rel=0.2)
    along = np.cross(noisy.points - clean.points, clean.points - cam)  # noise along the rays only
    assert np.abs(along).max() < 1e-9 * reach.max() ** 2 + 1e-9


def test_flying_pixels_sit_between_surfaces_at_depth_edges_and_are_outliers():
    clean, noisy, cam = single_view(ObservationConfig(points=3000, partial=True, flying_pixels=0.01))
    thrown = noisy.outlier
    assert thrown.sum() == 30
    before = np.linalg.norm(clean.points[thrown] - cam, axis=1)
    after = np.linalg.norm(noisy.points[thrown] - cam, axis=1)
    direction = (noisy.points[thrown] - cam) / after[:, None]
    assert np.allclose(direction, (clean.points[thrown] - cam) / before[:, None])  # on its own ray
    assert np.abs(after - before).min() > 0  # thrown off its surface
    assert np.array_equal(noisy.points[~thrown], clean.points[~thrown])
