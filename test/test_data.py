"""Articulated objects, procedural categories, URDF import, observations, datasets."""

import logging
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from partmotion_core.data.articulated import ArticulatedObject, Joint, Link
from partmotion_core.data.dataset import (
    DatasetSpec,
    generate,
    load_split,
    load_splits,
    read_manifest,
    read_manifests,
)
from partmotion_core.data.observe import ObservationConfig, observe, random_camera, random_placement
from partmotion_core.data.procedural import ALL_CATEGORIES, CATEGORIES, make_object
from partmotion_core.data.samples import SampleConfig, make_sample, sample_poses
from partmotion_core.data.urdf import load_urdf

REAL = Path(__file__).resolve().parents[2] / "shared" / "real_objects"


def chain() -> ArticulatedObject:
    """base -(revolute z)-> arm -(prismatic x)-> slider, plus a fixed sibling on base."""
    box = trimesh.creation.box
    links = [
        Link("base", box((1, 1, 0.1))),
        Link("arm", box((0.5, 0.1, 0.1))),
        Link("slider", box((0.1, 0.1, 0.1))),
        Link("cap", box((0.2, 0.2, 0.2))),
    ]
    t = np.eye(4)
    t[:3, 3] = [0.3, 0, 0.2]
    joints = [
        Joint("hinge", "revolute", "base", "arm", t, (0, 0, 1), -1, 1),
        Joint("slide", "prismatic", "arm", "slider", t, (1, 0, 0), 0, 0.3),
        Joint("fix", "fixed", "base", "cap", t),
    ]
    return ArticulatedObject("chain", links, joints)


def test_forward_kinematics_moves_only_the_child_subtree():
    obj = chain()
    rest = obj.link_poses([0.0, 0.0])
    turned = obj.link_poses([0.7, 0.0])
    names = obj.link_names
    for fixed in ("base", "cap"):
        np.testing.assert_allclose(turned[names.index(fixed)], rest[names.index(fixed)])
    assert not np.allclose(turned[names.index("arm")], rest[names.index("arm")])
    assert not np.allclose(turned[names.index("slider")], rest[names.index("slider")])
    slid = obj.link_poses([0.0, 0.2])
    np.testing.assert_allclose(slid[names.index("arm")], rest[names.index("arm")])
    np.testing.assert_allclose(
        slid[names.index("slider")][:3, 3] - rest[names.index("slider")][:3, 3], [0.2, 0, 0], atol=1e-12
    )
    assert obj.moved_by(0).tolist() == [False, True, True, False]
    assert obj.link_mover.tolist() == [-1, 0, 1, -1]
    with pytest.raises(ValueError, match="2 movable joints"):
        obj.link_poses([0.1])


@pytest.mark.parametrize("category", ALL_CATEGORIES)
def test_moving_points_are_a_rigid_transform_of_the_same_draw(category):
    obj = make_object(category, 5)
    draw = obj.sample_surface(1024, np.random.default_rng(3))
    lo, hi = obj.limits[:, 0], obj.limits[:, 1]
    qa, qb = lo + 0.2 * (hi - lo), lo + 0.9 * (hi - lo)
    pa, _ = obj.pose_points(draw, qa)
    pb, _ = obj.pose_points(draw, qb)
    poses_a, poses_b = obj.link_poses(qa), obj.link_poses(qb)
    for link in np.unique(draw.link):
        sel = draw.link == link
        motion = poses_b[link] @ np.linalg.inv(poses_a[link])
        np.testing.assert_allclose(pa[sel] @ motion[:3, :3].T + motion[:3, 3], pb[sel], atol=1e-10)
        if obj.link_mover[link] < 0:
            np.testing.assert_allclose(pa[sel], pb[sel])
    # A second draw from the same seed is the same draw.
    np.testing.assert_array_equal(obj.sample_surface(1024, np.random.default_rng(3)).local, draw.local)


def test_generators_are_deterministic_and_give_200_distinct_instances():
    for category in ALL_CATEGORIES:
        a, b = make_object(category, 11), make_object(category, 11)
        np.testing.assert_array_equal(a.mesh_at(a.limits[:, 0]).vertices, b.mesh_at(b.limits[:, 0]).vertices)
        objects = (make_object(category, s) for s in range(200))
        sizes = {tuple(np.round(o.bounds(np.zeros(len(o.movable_joints))).ravel(), 6)) for o in objects}
        assert len(sizes) == 200, category


def axis_in_object_frame(obj, k=0):
    axis, point = obj.joint_frames(obj.limits[:, 0])
    return axis[k], point[k]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_category_joint_types_and_axes(seed):
    z = np.array([0, 0, 1.0])
    for category in CATEGORIES:
        obj = make_object(category, seed)
        types = {j.type for j in obj.movable_joints}
        lo, hi = obj.limits[:, 0], obj.limits[:, 1]
        assert np.all(lo == 0) and np.all(hi > lo)
        b = obj.bounds(lo)
        for k in range(len(obj.movable_joints)):
            axis, point = axis_in_object_frame(obj, k)
            vertical = abs(axis @ z) > 0.999
            horizontal = abs(axis @ z) < 1e-6
            if category == "table":
                assert types == {"prismatic"} and horizontal and hi[k] < 0.6
            else:
                assert types == {"revolute"}
            if category in ("door", "refrigerator", "microwave", "scissors"):
                assert vertical, category
            if category in ("laptop", "stapler", "oven"):
                assert horizontal, category
            if category in ("door", "refrigerator", "microwave"):
                assert 1.3 < hi[k] < 2.2  # about 75..125 degrees
        if category == "oven":  # hinged at the bottom front edge, opening downwards
            _, point = axis_in_object_frame(obj)
            assert point[2] < b[0, 2] + 0.1 * (b[1, 2] - b[0, 2])
            opened = obj.bounds(hi)
            assert opened[0, 1] < b[0, 1] - 0.2  # the door swings out to the front
        if category == "laptop":  # lid hinge at the back edge
            _, point = axis_in_object_frame(obj)
            assert point[1] > b[1, 1] - 0.02
        if category == "refrigerator":
            assert len(obj.movable_joints) in (1, 2)


def test_refrigerators_include_two_door_variants():
    counts = {len(make_object("refrigerator", s).movable_joints) for s in range(30)}
    assert counts == {1, 2}


def test_cabinets_have_several_small_doors_and_drawers():
    rng = np.random.default_rng(2)
    counts, shares, types = [], [], set()
    for seed in range(20):
        obj = make_object("cabinet", seed)
        lo, hi = obj.limits[:, 0], obj.limits[:, 1]
        closed = obj.bounds(lo)
        counts.append(len(lo))
        for k, joint in enumerate(obj.movable_joints):
            types.add(joint.type)
            axis, _ = axis_in_object_frame(obj, k)
            if joint.type == "revolute":  # hinged on a vertical edge, opening 75..110 degrees
                assert abs(axis[2]) > 0.999 and 1.3 <= hi[k] <= 1.9
            else:  # a drawer slides out of the front
                np.testing.assert_allclose(axis, [0, -1, 0], atol=1e-9)
            part, vertices = obj.link_names.index(joint.child), obj.links[joint.child].mesh.vertices
            front = [
                (vertices @ pose[:3, :3].T + pose[:3, 3])[:, 1].min()  # it comes out of the front when opened
                for pose in (obj.link_poses(q)[part] for q in (lo, np.where(np.arange(len(lo)) == k, hi, lo)))
            ]
            assert front[1] < front[0] - 0.04 and front[0] > closed[0, 1] - 1e-9, (seed, k)
        s = make_sample(obj, SampleConfig(ObservationConfig(points=1024), move="one"), rng)
        shares.append((s.labels1 >= 0).mean())
    assert min(counts) >= 2 and max(counts) <= 9 and types == {"revolute", "prismatic"}
    assert 0.03 < np.mean(shares) < 0.15  # one part is a small share of the cloud, as on real cabinets


def test_sampled_poses_respect_limits_and_modes():
    rng = np.random.default_rng(0)
    limits = np.array([[0.0, 1.5], [-0.2, 0.4]])
    for mode in ("any", "interpolate", "extrapolate"):
        for _ in range(200):
            p1, p2, p3 = sample_poses(limits, mode, 0.15, rng)
            for p in (p1, p2, p3):
                assert np.all(p >= limits[:, 0] - 1e-12) and np.all(p <= limits[:, 1] + 1e-12)
            assert np.all(np.abs(p2 - p1) >= 0.15 * (limits[:, 1] - limits[:, 0]) - 1e-9)
            lo, hi = np.minimum(p1, p2), np.maximum(p1, p2)
            inside = (p3 >= lo) & (p3 <= hi)
            if mode == "interpolate":
                assert inside.all()
            if mode == "extrapolate":
                assert not inside.any()


def test_sample_canonical_frame_and_targets():
    obj = make_object("table", 4)
    s = make_sample(obj, SampleConfig(), np.random.default_rng(1))
    both = np.concatenate([s.points1, s.points2])
    np.testing.assert_allclose((both.max(0) + both.min(0)) / 2, 0, atol=1e-6)
    assert abs((both.max(0) - both.min(0)).max() - 1) < 1e-5
    # prismatic positions are scaled like the points: back in metres they lie within the limits
    assert np.all(s.pose3 * s.scale <= obj.limits[:, 1] + 1e-6)
    # static points do not move; drawer points move along the drawer axis by Δφ
    static = s.labels1 == -1
    np.testing.assert_allclose(s.target1[static], s.points1[static], atol=1e-6)
    for k in range(len(obj.movable_joints)):
        sel = s.labels1 == k
        if sel.any():
            shift = s.target1[sel] - s.points1[sel]
            np.testing.assert_allclose(
                shift, np.tile(s.joint_axis[k] * (s.pose3[k] - s.pose1[k]), (sel.sum(), 1)), atol=1e-5
            )
    # back to the sensor frame
    sensor = s.points1 * s.scale + s.center
    assert np.linalg.norm(sensor.mean(0) - s.placement[:3, 3]) < 2.0


@pytest.mark.parametrize("partial", [False, True])
def test_a_moved_camera_sees_the_second_frame_in_its_own_frame(partial):
    obj = make_object("cabinet", 3)
    cfg = SampleConfig(ObservationConfig(partial=partial, fixed_camera=partial), move="one")
    still = make_sample(obj, cfg, np.random.default_rng(2))
    moved = make_sample(obj, replace(cfg, camera_motion=(0.2, 15.0)), np.random.default_rng(2))
    np.testing.assert_array_equal(still.camera_motion, np.eye(4))
    rot, t = moved.camera_motion[:3, :3].astype(float), moved.camera_motion[:3, 3].astype(float)
    angle = np.degrees(np.arccos(np.clip((np.trace(rot) - 1) / 2, -1, 1)))
    assert 7.5 - 1e-4 <= angle <= 15.0 + 1e-4
    # the second frame's static points, brought back by the motion, lie on the first frame's
    static1, static2 = moved.points1[moved.labels1 == -1], moved.points2[moved.labels2 == -1]
    back = static2 @ rot.T + t
    near = lambda x: np.median(np.min(np.linalg.norm(x[:, None] - static1[None], axis=-1), axis=1))  # noqa: E731
    assert near(back) < 0.03 and near(static2) > 3 * near(back)
    if partial:  # the one camera, carried with the sensor: the same place in each frame's own frame
        np.testing.assert_allclose(moved.viewpoint2, moved.viewpoint1, atol=1e-5)


def test_placements_vary_yaw_and_stay_upright():
    rng = np.random.default_rng(0)
    yaws, tilts = [], []
    for _ in range(300):
        t = random_placement(rng, 5.0)
        np.testing.assert_allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-12)
        tilts.append(np.degrees(np.arccos(np.clip(t[2, 2], -1, 1))))
        yaws.append(np.arctan2(t[1, 0], t[0, 0]))
    assert max(tilts) <= 5.0 + 1e-9
    assert np.histogram(yaws, bins=8, range=(-np.pi, np.pi))[0].min() > 10


def test_partial_views_contain_only_visible_points():
    from trimesh.ray.ray_triangle import RayMeshIntersector  # pure numpy, independent of embree

    rng = np.random.default_rng(2)
    for category in ("refrigerator", "laptop", "oven"):
        obj = make_object(category, 2)
        q = obj.limits.mean(axis=1)
        placement = random_placement(rng)
        cam = random_camera(rng, obj, q, placement)
        obs = observe(obj, q, placement, ObservationConfig(points=400, partial=True), rng, cam)
        mesh = obj.mesh_at(q)
        mesh.apply_transform(placement)
        intersector = RayMeshIntersector(mesh)

        def occluded(points):
            d = points - cam
            dist = np.linalg.norm(d, axis=1)
            hits, ray, _ = intersector.intersects_location(
                np.repeat(cam[None], len(d), 0), d / dist[:, None], multiple_hits=False
            )
            first = np.full(len(d), np.inf)
            first[ray] = np.linalg.norm(hits - cam, axis=1)
            return first < dist - 2e-3 * mesh.scale

        assert not occluded(obs.points).any(), category
        # and a full-surface cloud of the same object is not all visible (the view really is partial)
        full = observe(obj, q, placement, ObservationConfig(points=400), rng)
        assert occluded(full.points).mean() > 0.2


def test_noise_and_outliers():
    obj = make_object("door", 0)
    s = make_sample(
        obj,
        SampleConfig(ObservationConfig(points=2000, noise=0.005, outliers=0.02)),
        np.random.default_rng(0),
    )
    frac = np.mean(s.labels1 == -2)
    assert 0.01 < frac < 0.03
    out = s.labels1 == -2
    np.testing.assert_array_equal(s.target1[out], s.points1[out])


def write_urdf(tmp_path: Path) -> Path:
    trimesh.creation.box((0.2, 0.2, 0.2)).export(tmp_path / "body.obj")
    trimesh.creation.box((0.2, 0.02, 0.2)).export(tmp_path / "lid.obj")
    (tmp_path / "empty.obj").write_text("")
    urdf = """<robot name="t">
  <link name="base"><visual><geometry><mesh filename="body.obj"/></geometry></visual>
                    <visual><geometry><mesh filename="gone.obj"/></geometry></visual></link>
  <link name="lid"><visual><geometry><mesh filename="lid.obj" scale="2 2 2"/></geometry></visual></link>
  <link name="wheel"><visual><geometry><cylinder radius="0.05" length="0.02"/></geometry></visual></link>
  <link name="stuck"><visual><geometry><mesh filename="empty.obj"/></geometry></visual></link>
  <link name="tray"><visual><geometry><box size="0.1 0.1 0.01"/></geometry></visual></link>
  <joint name="hinge" type="revolute"><parent link="base"/><child link="lid"/>
    <origin xyz="0 0.1 0.1"/><axis xyz="1 0 0"/><limit lower="0" upper="1.2" effort="1" velocity="1"/></joint>
  <joint name="spin" type="continuous"><parent link="base"/><child link="wheel"/><axis xyz="0 0 1"/></joint>
  <joint name="dead" type="revolute"><parent link="base"/><child link="stuck"/>
    <axis xyz="0 0 1"/><limit lower="0.3" upper="0.3" effort="1" velocity="1"/></joint>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="tray"/>
    <origin xyz="0 0 0.05"/><axis xyz="0 -1 0"/><limit lower="0" upper="0.1" effort="1" velocity="1"/></joint>
</robot>"""
    path = tmp_path / "t.urdf"
    path.write_text(urdf)
    return path


def test_urdf_import_quirks(tmp_path, caplog):
    path = write_urdf(tmp_path)
    with caplog.at_level(logging.WARNING):
        obj = load_urdf(path, scale=2.0)
    text = caplog.text
    assert "gone.obj is missing" in text and "empty.obj is empty" in text and "degenerate limits" in text
    assert [j.name for j in obj.movable_joints] == ["hinge", "spin", "slide"]
    np.testing.assert_allclose(obj.limits, [[0, 1.2], [-np.pi, np.pi], [0, 0.2]])
    assert obj.links["stuck"].mesh is None
    # scale applies to meshes (lid mesh scale 2 then object scale 2) and to joint origins
    assert np.allclose(obj.links["lid"].mesh.extents, [0.8, 0.08, 0.8])
    np.testing.assert_allclose(obj.joint_frames([0, 0, 0])[1][0], [0, 0.2, 0.2])
    s = make_sample(obj, SampleConfig(ObservationConfig(points=512)), np.random.default_rng(0))
    assert s.points1.shape == (512, 3)


def test_urdf_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_urdf(tmp_path / "none.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link")
    with pytest.raises(ValueError, match="could not be parsed"):
        load_urdf(bad)


@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/real_objects is not present")
def test_urdf_import_of_the_shared_real_objects(caplog):
    expected = {
        "door_8867": 2,
        "door_8893": 2,
        "door_8897": 2,
        "door_8903": 2,
        "door_8983": 1,
        "cabinet_41003": 4,
        "cabinet_41083": 4,
        "scissors_10495": 1,
        "camera_102442": 12,
    }
    rng = np.random.default_rng(0)
    for name, joints in expected.items():
        obj = load_urdf(REAL / name / "mobility.urdf")
        assert len(obj.movable_joints) == joints, name
        assert np.all(obj.limits[:, 1] > obj.limits[:, 0])
        s = make_sample(obj, SampleConfig(ObservationConfig(points=1024)), rng)
        assert np.isfinite(s.points1).all() and (s.labels1 >= 0).any(), name
    kinds = {j.type for j in load_urdf(REAL / "cabinet_41083" / "mobility.urdf").movable_joints}
    assert kinds == {"revolute", "prismatic"}


def test_dataset_generation_splits_by_object(tmp_path):
    spec = DatasetSpec(
        categories=["door", "table"],
        objects_per_category=10,
        samples_per_object=3,
        seed=4,
        sample=SampleConfig(ObservationConfig(points=256)),
        holdout_categories=["oven"],
        shard_size=16,
    )
    manifest = generate(tmp_path / "ds", spec, workers=2, progress=False)
    assert manifest == read_manifest(tmp_path / "ds")
    objects = {s: set(manifest["splits"][s]["objects"]) for s in ("train", "val", "test")}
    assert (
        not (objects["train"] & objects["val"])
        and not (objects["train"] & objects["test"])
        and not (objects["val"] & objects["test"])
    )
    assert sum(len(v) for v in objects.values()) == 30
    assert all(o.startswith("oven:") is False for o in objects["train"] | objects["val"])
    data = {s: load_split(tmp_path / "ds", s) for s in ("train", "val", "test")}
    assert sum(len(d["points1"]) for d in data.values()) == 90
    assert set(np.unique(data["test"]["category"])) == {"door", "table", "oven"}
    for split, d in data.items():
        assert set(np.unique(d["object_id"])) == {
            f"{o.split(':')[0]}_{int(o.split(':')[1]):05d}" for o in objects[split]
        }
        assert d["points1"].shape[1:] == (256, 3) and d["pose1"].shape[1] == manifest["n_joints"]
        assert (d["joint_mask"].sum(1) == (d["joint_type"] >= 0).sum(1)).all()
    again = generate(tmp_path / "ds2", spec, workers=1, progress=False)
    np.testing.assert_array_equal(load_split(tmp_path / "ds2", "train")["points1"], data["train"]["points1"])
    assert again["splits"] == manifest["splits"]


def test_datasets_load_together_with_joints_padded(tmp_path):
    def make(name, category, points=128, move="all"):
        spec = DatasetSpec(
            categories=[category],
            objects_per_category=6,
            samples_per_object=2,
            seed=1,
            sample=SampleConfig(ObservationConfig(points=points), move=move),
        )
        return generate(tmp_path / name, spec, workers=1, progress=False)

    tables, cabinets = make("t", "table"), make("c", "cabinet", move="one")
    assert tables["n_joints"] == 3 and cabinets["n_joints"] == 1
    roots = [tmp_path / "t", tmp_path / "c"]
    m = read_manifests(roots)
    assert m["n_joints"] == 3 and m["categories"] == ["cabinet", "table"] and len(m["specs"]) == 2
    for split in ("train", "val", "test"):
        both, t, c = load_splits(roots, split), load_split(roots[0], split), load_split(roots[1], split)
        n = len(t["points1"])
        assert len(both["points1"]) == n + len(c["points1"]) and both["pose1"].shape[1] == 3
        np.testing.assert_array_equal(both["points1"][n:], c["points1"])
        np.testing.assert_array_equal(both["pose1"][n:, 0], c["pose1"][:, 0])
        assert (both["joint_mask"][n:].sum(1) == 1).all() and (both["joint_type"][n:, 1:] == -1).all()
        np.testing.assert_array_equal(both["joint_mask"][:n], t["joint_mask"])
    make("few", "door", points=64)
    with pytest.raises(ValueError, match="different point counts"):
        read_manifests([tmp_path / "t", tmp_path / "few"])
    spec = DatasetSpec(
        categories=["door"],
        objects_per_category=6,
        samples_per_object=2,
        seed=1,
        sample=SampleConfig(ObservationConfig(points=128), pose_units="fraction"),
    )
    generate(tmp_path / "frac", spec, workers=1, progress=False)
    with pytest.raises(ValueError, match="different pose units"):
        read_manifests([tmp_path / "t", tmp_path / "frac"])

    # a dataset written before pose units has no joint_rate: it gets ones, the other keeps its own
    for shard in (tmp_path / "c").glob("train-*.npz"):
        old = dict(np.load(shard))
        del old["joint_rate"]
        np.savez(shard, **old)
    both, t = (
        load_splits([tmp_path / "frac", tmp_path / "c"], "train"),
        load_split(tmp_path / "frac", "train"),
    )
    n = len(t["points1"])
    np.testing.assert_array_equal(both["joint_rate"][:n], t["joint_rate"])
    assert (both["joint_rate"][n:] == 1).all() and not (t["joint_rate"] == 1).all()


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "partmotion_core.data.cli", *args], capture_output=True, text=True
    )


def test_cli_generate_render_and_errors(tmp_path, capsys):
    """generate through the installed entry point's module, in a process of its own; render and
    the refusals in this one."""
    from partmotion_core.data.cli import main

    r = run_cli(
        "generate",
        "--out",
        str(tmp_path / "d"),
        "--categories",
        "laptop",
        "scissors",
        "--objects-per-category",
        "3",
        "--samples-per-object",
        "2",
        "--points",
        "128",
        "--partial",
        "--workers",
        "1",
    )
    assert r.returncode == 0, r.stderr
    assert "train" in r.stdout and (tmp_path / "d" / "manifest.json").is_file()
    assert main(["render", str(tmp_path / "d"), "--out", str(tmp_path / "sheet.png"), "--split", "test"]) == 0
    assert (tmp_path / "sheet.png").stat().st_size > 10_000
    capsys.readouterr()
    assert main(["render", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.png")]) == 1
    assert "no manifest.json" in capsys.readouterr().err
    assert main(["generate", "--out", str(tmp_path / "e"), "--urdf", str(tmp_path / "missing.urdf")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_move_one_joint_holds_the_others_still():
    obj = chain()  # hinge moves arm and slider; slide moves slider only
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(20):
        s = make_sample(obj, SampleConfig(ObservationConfig(points=300), move="one"), rng)
        assert s.pose1.shape == (1,) and s.joint_limits.shape == (1, 2)
        moving = s.labels1 == 0
        np.testing.assert_allclose(s.target1[~moving], s.points1[~moving], atol=1e-6)  # the rest holds still
        assert (np.linalg.norm(s.target1[moving] - s.points1[moving], axis=1) > 1e-6).all()
        seen.add(int(s.joint_type[0]))
    assert seen == {0, 1}  # both the revolute and the prismatic joint were picked
