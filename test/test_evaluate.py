"""partmotion-eval on a tiny dataset: every method's row, the figure, and its errors."""

import json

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
    assert set(json.loads(out.read_text())["overall"]) >= {"screw-fit", "identity"}
    assert not {"hybrid", "model"} & set(json.loads(out.read_text())["overall"])
    assert (
        eval_main(["--checkpoint", str(tmp_path / "m.pt"), "--data", str(tiny_data), "--refine-steps", "-1"])
        == 1
    )
