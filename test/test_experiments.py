"""A tiny run of partmotion-experiments, end to end: data, training, every table, figures."""

import json

import pytest

from partmotion_core.apps.experiments import FEW_SHOT_CONDITIONS, SHIPPED, Budget, main, run


@pytest.mark.parametrize(
    "conditions", [("clean",), pytest.param(("clean", "fraction"), marks=pytest.mark.eval)], ids="+".join
)
def test_tiny_run_writes_every_table_and_figure(tmp_path, conditions):
    """One condition; `make eval`: two, with the fine-tuning a second condition needs."""
    budget = Budget(
        objects=3,
        samples=1,
        points=128,
        test_objects=1,
        test_per_category=1,
        finetune_steps=1,
        pretrain_steps=1,
        batch_size=2,
        fewshot_objects=6,
    )
    report = run(
        tmp_path,
        budget,
        SHIPPED / "default.pt",
        SHIPPED / "ablation_no_grid.pt",
        [],
        workers=1,
        conditions=conditions,
        progress=False,
    )
    results = report["results"]
    for c in conditions:
        unseen = results[f"unseen/{c}"]
        assert set(unseen["overall"]) >= {"hybrid", "model", "w/o NIR", "screw-fit", "identity", "emd_floor"}
        assert len(unseen["per_category"]) == 8
        for key in ("interpolate", "extrapolate", "multipart"):
            assert f"{key}/{c}" in results
        for key in ("fewshot/oven_to_refrigerator", "fewshot/door_to_laptop"):
            assert (f"{key}/{c}" in results) == (c in FEW_SHOT_CONDITIONS)
    # the identity moves nothing: its moving-part EPE is the motion itself, the model's differs
    o = results["unseen/clean"]["overall"]
    assert o["identity"]["epe_moving"] > 0 and o["model"]["epe_moving"] != o["identity"]["epe_moving"]
    md = (tmp_path / "report.md").read_text()
    for heading in ("Table 1", "Table 2", "Table 3", "Table 4", "Multi-part", "Real objects", "Who wins"):
        assert heading in md
    assert "| method | " + " | ".join(conditions) + " |" in md
    for png in (
        "before_after_clean.png",
        "motion_field_door.png",
        "motion_field_laptop.png",
        "pose_strips.png",
    ):
        assert (tmp_path / png).stat().st_size > 10_000
    assert json.loads((tmp_path / "report.json").read_text())["results"].keys() == results.keys()


def test_cli_refuses_a_missing_checkpoint(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--quick", "--checkpoint", str(tmp_path / "none.pt")]) == 1
    assert capsys.readouterr().err.strip().startswith("partmotion-experiments: error: checkpoint")


def test_verdicts_skip_categories_without_moving_points():
    from partmotion_core.apps.experiments import verdicts

    def m(hybrid, model, fit):
        return {
            "hybrid": {"epe_moving": hybrid},
            "model": {"epe_moving": model},
            "screw-fit": {"epe_moving": fit},
        }

    results = {
        "real/clean": {
            "overall": m(1.5, 2.0, 1.0),
            "per_category": {
                "door": m(1.5, 2.0, 1.0),
                "camera": m(None, None, None),
                "scissors": m(0.8, 0.5, 1.0),
                "table": m(1.0, 1.01, 2.0),
            },
        }
    }
    (line,) = verdicts(results, "real", ["clean"])
    assert "screw-fit wins overall" in line
    # table: a tie
    assert "model 1 of 3 (scissors)" in line and "screw-fit 1 of 3 (door)" in line and "hybrid 0 of 3" in line


def test_every_condition_has_real_objects_and_only_few_shot_ones_pretrain():
    from partmotion_core.apps.experiments import CONDITIONS, QUICK, datasets

    for c in CONDITIONS:
        names = set(datasets(c, QUICK, ["object/mobility.urdf"]))
        assert {"main", "interpolate", "extrapolate", "multipart", "real"} <= names
        assert any(n.startswith("pretrain_") for n in names) == (c in FEW_SHOT_CONDITIONS)


def test_a_finished_evaluation_is_kept_and_not_run_again(tmp_path):
    from partmotion_core.apps.experiments import run_evaluations

    done = tmp_path / "evaluations"
    done.mkdir()
    (done / "unseen__clean.json").write_text('{"samples": 7}')
    missing = {"data": str(tmp_path / "no_such_dataset"), "split": "test", "methods": {}}
    assert run_evaluations({"unseen/clean": missing}, 1, done) == {"unseen/clean": {"samples": 7}}
    with pytest.raises(FileNotFoundError, match="not a PartMotion dataset"):
        run_evaluations({"unseen/clean": missing, "real/clean": missing}, 1, done)
