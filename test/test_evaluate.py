"""partmotion-eval on a tiny dataset: every method's row, the figure, and its errors."""

import json

import numpy as np
import pytest

from partmotion_core.apps.train import TrainConfig
from partmotion_core.checkpoint import save_checkpoint
from partmotion_core.model import PartMotionModel


def test_eval_cli_report(tiny_data, tmp_path, tiny):
    from partmotion_core.apps.evaluate import main as eval_main

    model = PartMotionModel(tiny)  # untrained: the decoder starts at the identity
    save_checkpoint(
        tmp_path / "m.pt",
        model,
        TrainConfig(),
        {"spec": {}, "categories": [], "n_joints": 3},
        1,
        None,
        {},
        0.0,
    )
    out = tmp_path / "r.json"
    assert (
        eval_main(
            [
                "--checkpoint",
                str(tmp_path / "m.pt"),
                "--data",
                str(tiny_data),
                "--out",
                str(out),
                "--per-category",
                "2",
                "--refine-steps",
                "3",
                "--figure",
                str(tmp_path / "f.png"),
            ]
        )
        == 0
    )
    report = json.loads(out.read_text())
    assert set(report["per_category"]) == {"laptop", "door"} and report["overall"]["samples"] == 4
    r = report["overall"]
    assert r["model"]["epe_moving"] == pytest.approx(r["identity"]["epe_moving"], rel=1e-5)
    assert r["hybrid"]["epe_moving"] is not None  # the fit runs from an untrained model's (empty) screws
    assert r["emd_floor"] > 0 and r["screw-fit"]["epe_moving"] < r["identity"]["epe_moving"]
    assert r["model + refine"]["epe_moving"] != r["model"]["epe_moving"]  # three steps moved the identity
    assert (tmp_path / "f.png").stat().st_size > 10_000
    assert eval_main(["--checkpoint", str(tmp_path / "none.pt"), "--data", str(tiny_data)]) == 1
    # one method: its row beside the identity's, no other (and no checkpoint for the screw fit)
    assert (
        eval_main(
            ["--data", str(tiny_data), "--per-category", "1", "--methods", "screw-fit", "--out", str(out)]
        )
        == 0
    )
    rows = set(json.loads(out.read_text())["overall"])
    assert rows >= {"screw-fit", "identity"} and not {"hybrid", "model"} & rows
    assert (
        eval_main(["--checkpoint", str(tmp_path / "m.pt"), "--data", str(tiny_data), "--refine-steps", "-1"])
        == 1
    )


def test_the_told_pose_floor_keeps_only_the_error_the_frames_cannot_show(tiny_data):
    """Told φ1 + e, φ2 - e, the frames show the whole error (Δφ off by -2e): a perfect fit is
    exact. Told φ1 + e, φ2 + e, they show none of it: each part stays e off at φ3."""
    import numpy as np

    from partmotion_core.data.dataset import load_split
    from partmotion_core.evaluation import told_pose_floor
    from partmotion_core.metrics import epe

    data = load_split(tiny_data, "test")
    i = int(np.flatnonzero(data["category"] == "door")[0])
    moving = data["labels1"][i] >= 0
    e = 0.05
    opposite = {**data, "told1": data["pose1"] + e, "told2": data["pose2"] - e}
    assert epe(told_pose_floor(opposite, i).points, data["target1"][i], moving) < 1e-6
    common = {**data, "told1": data["pose1"] + e, "told2": data["pose2"] + e}
    x = data["target1"][i][moving]
    axis, point = data["joint_axis"][i][0], data["joint_point"][i][0]
    radius = np.linalg.norm(np.cross(x - point, axis), axis=1)  # a turn by e moves each point 2r sin(e/2)
    floor = told_pose_floor(common, i).points[moving]
    assert np.allclose(np.linalg.norm(floor - x, axis=1), 2 * radius * np.sin(e / 2), atol=1e-5)


def test_the_joints_figure_draws_samples_with_several_joints_moving(tiny_data, tmp_path, capsys):
    """--joints-figure draws a sample per category where two or more joints moved, and refuses in
    one sentence where none did (the tiny laptops and doors have one joint each)."""
    from partmotion_core.apps.evaluate import main as eval_main
    from partmotion_core.data.dataset import DatasetSpec, generate
    from partmotion_core.data.observe import ObservationConfig
    from partmotion_core.data.samples import SampleConfig

    spec = DatasetSpec(
        categories=["refrigerator", "table"],
        objects_per_category=3,
        samples_per_object=1,
        seed=1,
        sample=SampleConfig(ObservationConfig(points=256), move="all"),
    )
    generate(tmp_path / "d", spec, workers=1, progress=False)
    png = tmp_path / "joints.png"
    args = ["--methods", "screw-fit", "--no-emd", "--joints-figure", str(png)]
    assert eval_main(["--data", str(tmp_path / "d"), "--split", "train", *args]) == 0
    assert png.stat().st_size > 10_000
    capsys.readouterr()
    assert eval_main(["--data", str(tiny_data), *args]) == 1
    assert "needs a sample with two or more joints moving" in capsys.readouterr().err
    assert (
        eval_main(
            [
                "--data",
                str(tmp_path / "d"),
                "--split",
                "train",
                "--methods",
                "model",
                "--joints-figure",
                str(png),
            ]
        )
        == 1
    )


def test_a_set_of_few_objects_gets_a_table_row_per_object(tiny_data):
    from partmotion_core.data.dataset import load_split
    from partmotion_core.evaluation import evaluate, identity_method
    from partmotion_core.report import format_report

    data = load_split(tiny_data, "train")
    data = {k: v[:6] for k, v in data.items()}

    def half_way(data, i):  # moves every point half way to its true place at φ3
        return (data["points1"][i] + data["target1"][i]) / 2, None, None

    report = evaluate(data, {"half": half_way, "identity": identity_method}, with_emd=False, progress=False)
    objects = sorted(set(data["object_id"].tolist()))
    assert sorted(report["per_object"]) == objects and len(objects) > 1
    rows = [
        r
        for r in format_report(report).splitlines()
        if r.startswith("| ") and r.split(" | ")[0][2:] in objects
    ]
    assert len(rows) == len(objects)
    for o in objects:
        assert report["per_object"][o]["half"]["ratio"] == pytest.approx(0.5, abs=1e-4)


def test_a_camera_motion_is_judged_at_the_object_in_metres():
    from partmotion_core.evaluation import camera_metrics
    from partmotion_core.fit.registration import STILL, CameraMotion
    from partmotion_core.rigid import rotation_about

    truth = np.eye(4)
    truth[:3, :3] = rotation_about(np.array([0.0, 0.0, 1.0]), np.radians(10.0))
    truth[:3, 3] = [0.1, 0.0, 0.0]  # canonical units, 2 m each
    found = CameraMotion(
        rotation_about(np.array([0.0, 0.0, 1.0]), np.radians(10.5)),
        np.array([0.1, 0.001, 0.0]),
        "registered",
        0.9,
    )
    m = camera_metrics(found, truth, 2.0)
    assert m["still_right"] == 1.0
    assert m["camera_deg"] == pytest.approx(0.5) and m["camera_mm"] == pytest.approx(2.0)
    assert camera_metrics(STILL, truth, 2.0)["still_right"] == 0.0
    assert camera_metrics(STILL, np.eye(4), 2.0) == {"still_right": 1.0}
