"""The Predictor: units of prismatic joints, its API and its refusals."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from partmotion_core import Predictor
from partmotion_core.apps.train import TrainConfig
from partmotion_core.checkpoint import save_checkpoint
from partmotion_core.fit.registration import CameraConfig
from partmotion_core.model import PartMotionModel
from partmotion_core.predictor import check_reach


def test_predictor_scales_prismatic_joints_like_the_points(tmp_path, tiny, screw_decoder):
    model = PartMotionModel(replace(tiny, n_joints=1, use_grid=False))
    # slide along x, 1 canonical unit per unit
    model.decoder = screw_decoder(
        (0, 0, 0), (0, 0, 0), (1.0, 0, 0), feat_dim=model.decoder.net[0].in_features
    )
    save_checkpoint(
        tmp_path / "s.pt",
        model,
        TrainConfig(),
        {"spec": {}, "categories": [], "n_joints": 1},
        1,
        None,
        {},
        0.0,
    )
    p = Predictor.load(tmp_path / "s.pt")
    cloud = np.random.default_rng(0).random((500, 3)) * 3.0  # metres; canonical scale is about 3
    state = p.encode(cloud, 0.0, cloud + [0.05, 0, 0], 0.05, prismatic=[True])
    moved = p.predict(state, 0.2)[0]
    # 0.2 m, whatever the scale
    np.testing.assert_allclose(moved - cloud, np.tile([0.2, 0, 0], (500, 1)), atol=1e-5)
    # the motion is defined anywhere in space: any few points, not only cloud1's, move the same way
    elsewhere = cloud[:7] + [0.5, -0.3, 0.2]
    np.testing.assert_allclose(
        p.predict(state, 0.2, points=elsewhere)[0] - elsewhere, [[0.2, 0, 0]] * 7, atol=1e-5
    )
    with pytest.raises(ValueError, match="points contains NaN"):
        p.predict(state, 0.2, points=np.full((3, 3), np.nan))


def test_predictor_api_and_errors(tmp_path, tiny):
    torch.manual_seed(0)
    model = PartMotionModel(tiny)
    save_checkpoint(
        tmp_path / "p.pt",
        model,
        TrainConfig(),
        {"spec": {}, "categories": [], "n_joints": 3},
        1,
        None,
        {},
        0.0,
    )
    p = Predictor.load(tmp_path / "p.pt")
    still = Predictor(p.model, camera=CameraConfig("still"))
    rng = np.random.default_rng(0)
    c1 = rng.random((5000, 3)) * [2, 1, 1] + [3, 0, 0]  # metres, far from the origin
    c2 = c1 + 0.01
    state = p.encode(c1, 0.1, c2, 0.6)
    out = p.predict(state, [0.2, 0.4, 0.9])
    assert out.shape == (3, 5000, 3)
    # an untrained decoder is the identity, in the input frame
    np.testing.assert_allclose(out[0], c1, atol=1e-5)
    assert p.predict(state, 0.3).shape == (1, 5000, 3)
    two = p.encode(c1, [0.1, 0.0], c2, [0.5, 0.2], prismatic=[False, True])
    assert p.predict(two, [[0.2, 0.1]]).shape == (1, 5000, 3)
    bad = c1.copy()
    bad[3, 1] = np.nan
    errors = [
        (lambda: p.encode(bad, 0.1, c2, 0.6), "NaN"),
        (lambda: p.encode(c1[:10], 0.1, c2, 0.6), "at least 64"),
        (lambda: p.encode(c1, 0.5, c2, 0.5), "pose1 equals pose2"),
        (lambda: p.encode(c1[:, :2], 0.1, c2, 0.6), "shape"),
        (lambda: p.encode(c1, [0.1, 0.2], c2, 0.6), "joints"),
        (lambda: p.encode(c1, [0.1] * 4, c2, [0.2] * 4), "at most 3 joints"),
        (lambda: p.predict(state, [[0.1, 0.2]]), r"\(Q, 1\)"),
        (lambda: p.predict(two, [0.1, 0.2, 0.3]), r"\(Q, 2\)"),
        (lambda: p.predict(state, [np.inf]), "NaN or infinite"),
        (lambda: Predictor.load(tmp_path / "none.pt"), "does not exist"),
        (lambda: p.encode(c1, 1e300, c2, 0.6), "beyond ±100"),
        (lambda: p.encode(c1, 0.1, c1 * 5, 0.6), "differ by more than 3 times"),
        (lambda: p.encode(c1, 0.1, c1 + 100.0, 0.6), "camera moved by 1.* beyond the bound"),
        (lambda: still.encode(c1, 0.1, c1 + 100.0, 0.6), "do not overlap"),
        (lambda: p.encode(c1, 0.1, c2, 0.6, camera_motion=np.eye(3)), "4x4 transform"),
        (lambda: p.encode(c1, 0.1, c2, 0.6, camera_motion=2 * np.eye(4)), "no rigid transform"),
        (lambda: still.encode(c1, 0.1, c2, 0.6, camera_motion=np.eye(4)), "give one or the other"),
        (lambda: check_reach(np.full((1, 5, 3), np.nan), c1), "not finite"),
        (lambda: check_reach(c1[None] + 1e4, c1), "more than 2 times its size"),
    ]
    for call, match in errors:
        with pytest.raises((ValueError, FileNotFoundError), match=match):
            call()
    assert p.predict(p.encode(c1, [0.1, 0.3], c2, [0.5, 0.3]), [[0.2, 0.9]]).shape == (1, 5000, 3)
