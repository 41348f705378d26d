"""The node's parameters as one table: the README, the params file and the RViz view agree with
it, and a change is checked as a whole before it is applied."""

import re
from dataclasses import fields
from pathlib import Path

import pytest
import yaml

from partmotion_ros.parameters import Settings, markdown_table

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_table_is_the_parameter_table():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- parameters -->\n(.*?)\n<!-- /parameters -->", text, re.S)
    assert block, "README.md has no <!-- parameters --> block"
    assert block.group(1) == markdown_table(), "regenerate it: python -m partmotion_ros.parameters"


def test_the_params_file_holds_every_parameter_at_its_default():
    values = yaml.safe_load((ROOT / "config/partmotion.yaml").read_text())["partmotion_node"][
        "ros__parameters"
    ]
    table = {f.name: f.default for f in fields(Settings)}
    assert values.keys() == table.keys()
    assert Settings.of(values) == Settings()


@pytest.mark.parametrize(
    "change,message",
    [
        ({"crop_min": [0.0, 0.0, 0.0], "crop_max": [1.0, -1.0, 1.0]}, "must lie below crop_max"),
        ({"crop_min": [0.0, 1.0]}, "crop_min takes x, y, z"),
        ({"method": "magic"}, "method must be one of hybrid, screw-fit, model, got 'magic'"),
        ({"refine_steps": 5}, "refine_steps is for method 'model' only"),
        ({"method": "model", "infer_joint_types": True}, "infer_joint_types is for the fits"),
        ({"prismatic_joints": ["a"], "revolute_joints": ["a"]}, "joint a is in both prismatic_joints"),
    ],
)
def test_a_change_that_cannot_work_is_refused_in_one_sentence(change, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        Settings().changed(change, loaded=False)


def test_joint_types_are_given_by_the_lists_or_left_to_the_fits():
    s = Settings(prismatic_joints=("slide",), revolute_joints=("hinge",))
    assert s.types(["slide", "hinge", "other"]) == [True, False, False]  # unlisted: revolute
    assert Settings(prismatic_joints=("slide",), infer_joint_types=True).types(["slide", "other"]) == [
        True,
        None,
    ]


def test_read_only_parameters_change_only_while_nothing_is_loaded():
    settings = Settings().changed(
        {"model_path": "/a.pt", "crop_min": [0, 0, 0], "crop_max": [1, 1, 1]}, False
    )
    assert settings.model_path == "/a.pt" and settings.crop_min == (0, 0, 0)
    with pytest.raises(ValueError, match="model_path is read when the method loads"):
        settings.changed({"model_path": "/b.pt"}, loaded=True)
    # the same value again is no change; other parameters change while loaded
    assert settings.changed({"model_path": "/a.pt", "max_queries": 8}, loaded=True).max_queries == 8


def test_the_rviz_view_shows_what_the_node_publishes(ros):
    """Every display of config/partmotion.rviz subscribes to a topic the node has, with QoS
    that matches it (latched topics as transient local), and colours the segmentation by its
    `label` field."""
    from rclpy.qos import DurabilityPolicy

    from partmotion_ros.node import PartMotionNode

    context, _ = ros
    node = PartMotionNode(context=context)
    clouds_in = node._inputs[0]  # the PointCloud2 subscription
    outputs = [node._outputs[k] for k in ("predicted", "segmentation", "markers")]
    topics = {e.topic_name: e.qos_profile for e in [clouds_in, *outputs]}
    view = yaml.safe_load((ROOT / "config/partmotion.rviz").read_text())["Visualization Manager"]
    shown = {d["Topic"]["Value"]: d for d in view["Displays"] if "Topic" in d}
    assert set(shown) == set(topics), "the view and the node's cloud and marker topics differ"
    for name, display in shown.items():
        latched = topics[name].durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert (display["Topic"]["Durability Policy"] == "Transient Local") == latched, name
    segmentation = shown["/partmotion_node/segmentation"]
    assert segmentation["Color Transformer"] == "Intensity" and segmentation["Channel Name"] == "label"
    assert view["Global Options"]["Fixed Frame"]
    node.destroy_node()
