"""The classical screw-fit baseline: screw algebra, fits on clean frames, the Predictor-like API."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from partmotion_core.data.articulated import PRISMATIC
from partmotion_core.data.observe import ObservationConfig, moved_positions, observe, random_placement
from partmotion_core.data.procedural import make_object
from partmotion_core.fit import screw_fit
from partmotion_core.fit.screw_fit import fit_screws, screw_power
from partmotion_core.predictor import ScrewFitPredictor


def test_screw_power_interpolates_the_motion():
    rng = np.random.default_rng(0)
    rot, t = Rotation.from_rotvec(rng.normal(size=3)).as_matrix(), rng.normal(size=3)
    r1, t1 = screw_power(rot, t, 1.0)
    np.testing.assert_allclose(r1, rot, atol=1e-9)
    np.testing.assert_allclose(t1, t, atol=1e-9)
    r0, t0 = screw_power(rot, t, 0.0)
    np.testing.assert_allclose(r0, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(t0, 0, atol=1e-12)
    rh, th = screw_power(rot, t, 0.5)  # half, applied twice, is the whole
    np.testing.assert_allclose(rh @ rh, rot, atol=1e-9)
    np.testing.assert_allclose(rh @ th + th, t, atol=1e-9)


def frames(category, seed, q1, q2, q3, points=2048):
    obj = make_object(category, seed)
    rng = np.random.default_rng(seed)
    placement = random_placement(rng)
    cfg = ObservationConfig(points=points)
    o1, o2 = observe(obj, q1, placement, cfg, rng), observe(obj, q2, placement, cfg, rng)
    moving = obj.link_mover[o1.draw.link] >= 0
    return o1.points, o2.points, moved_positions(obj, o1, q1, q3, placement), moving


@pytest.mark.parametrize(
    "category,q", [("door", (0.2, 0.9, 1.3)), ("microwave", (0.3, 1.0, 0.6)), ("table", None)]
)
def test_fit_on_clean_full_clouds(category, q):
    obj = make_object(category, 1)
    if q is None:  # a drawer: slide half its range out, predict the far end
        hi = obj.limits[:, 1]
        q = (0.1 * hi, 0.6 * hi, 0.9 * hi)
    q1, q2, q3 = (np.atleast_1d(np.asarray(x, float)) for x in q)
    p1, p2, target, moving = frames(category, 1, q1, q2, q3)
    prismatic = np.array([j.type == PRISMATIC for j in obj.movable_joints])
    pred = ScrewFitPredictor().predict(ScrewFitPredictor().encode(p1, q1, p2, q2, prismatic), q3[None])[0]
    err = np.linalg.norm(pred - target, axis=1)[moving].mean()
    identity = np.linalg.norm(p1 - target, axis=1)[moving].mean()
    # drawers slide along their own walls, which leaves few points that visibly moved (measured: 0.80)
    assert err <= (0.2 if category != "table" else 0.9) * identity


def test_search_on_a_probe_of_the_seeds_keeps_the_exhaustive_answer(monkeypatch):
    """The axis search scores its rotations on a few of the seeds and only its finalists on all
    of them: on a door whose seeds far outnumber the probe, it gives the motion that scoring every
    rotation on every seed gives."""
    p1, p2, _, _ = frames("door", 2, np.array([0.3]), np.array([1.2]), np.array([1.2]), points=1024)
    fit = fit_screws(p1, np.array([0.3]), p2, np.array([1.2]))
    assert screw_fit.moving_mask(p1, p2).sum() > screw_fit.SEARCH_POINTS  # the probe leaves seeds out
    monkeypatch.setattr(screw_fit, "SEARCH_POINTS", len(p1))  # every seed in the probe
    monkeypatch.setattr(screw_fit, "FINALISTS", 10**6)  # every rotation a finalist
    exhaustive = fit_screws(p1, np.array([0.3]), p2, np.array([1.2]))
    np.testing.assert_allclose(fit.motions[0][1], exhaustive.motions[0][1], atol=1e-9)
    np.testing.assert_allclose(fit.motions[0][2], exhaustive.motions[0][2], atol=1e-9)


def test_segmentation_finds_the_moving_part():
    p1, p2, _, moving = frames("door", 2, np.array([0.3]), np.array([1.2]), np.array([1.5]))
    fit = fit_screws(p1, np.array([0.3]), p2, np.array([1.2]))
    assert len(fit.motions) == 1
    truly_moved = np.linalg.norm(
        frames("door", 2, np.array([0.3]), np.array([1.2]), np.array([1.2]))[2] - p1, axis=1
    )
    far = truly_moved > 0.1 * np.ptp(p1, axis=0).max()  # moved by over a tenth of the object's size
    assert (fit.part[far] >= 0).mean() >= 0.95  # measured 0.96
    assert (fit.part[~moving] >= 0).mean() <= 0.01


def test_bad_pairs_are_refused():
    p = np.random.default_rng(0).normal(size=(200, 3))
    with pytest.raises(ValueError, match="different part poses"):
        ScrewFitPredictor().encode(p, 0.5, p, 0.5)
    state = ScrewFitPredictor().encode(p, 0.1, p + 0.01, 0.5)
    with pytest.raises(ValueError, match="poses must be"):
        ScrewFitPredictor().predict(state, np.zeros((2, 3)))
