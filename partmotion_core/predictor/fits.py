"""The fits behind the Predictor API: the articulation fit (partmotion_core.fit) from the learned
model's decoded screws (hybrid, the default) or from the classical axis search (screw-fit)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from partmotion_core.fit.articulation import fallback_articulation, fit_articulation
from partmotion_core.fit.geometry import Cloud
from partmotion_core.fit.guesses import guess_from_rigid, guesses_from_decoded_screws, with_known_units
from partmotion_core.fit.joints import (
    PRISMATIC,
    REVOLUTE,
    Articulation,
    EstimatedJoint,
    InitialGuess,
    estimated_joint,
    moved_joints,
)
from partmotion_core.fit.judge import clearly_lower, worse_than_staying
from partmotion_core.fit.registration import (
    FREE_CAMERA,
    STILL,
    CameraConfig,
    CameraMotion,
    agreement,
    on_static_body,
)
from partmotion_core.fit.screw_fit import fit_screws
from partmotion_core.predictor.checks import (
    CheckedPair,
    check_pair,
    check_poses,
    check_reach,
)
from partmotion_core.predictor.learned import PairState, Predictor
from partmotion_core.predictor.method import Method
from partmotion_core.predictor.points import FitPoints
from partmotion_core.rigid import IDENTITY, Motion, compose

MAX_JOINTS = 6  # joints a pair may have for the fits, by default (load_predictor's max_joints)
STATIC_ROUNDS = 3  # corrections on the fit's static body, each from the fit the last one won
MIN_STATIC_POINTS = 200  # of the fit's points of cloud1, the static body a moved camera is corrected on
JOINT_BOUND = (1, 16)  # the range max_joints may be set in


@dataclass
class FitState:
    """A frame pair whose joints were fitted (partmotion_core.fit.articulation): the fitted joints and
    the part label of every point of cloud1 (0 static, j + 1 moved by joint j)."""

    articulation: Articulation
    cloud1: np.ndarray
    labels: np.ndarray
    pose1: np.ndarray
    pose2: np.ndarray
    camera: CameraMotion = STILL  # how the sensor moved between the frames (frame 2 -> frame 1)

    @property
    def n_joints(self) -> int:
        return len(self.pose1)


class _FitPredictor(Method):
    """What the two fit methods share: the articulation fit of a pair from their initial guesses,
    and predictions as the fitted rigid motion of each part. time_budget: seconds the fit may take
    (past it, it stops with the best motion so far and says so in its notes); None: no bound.
    max_joints: the most joints a pair may have (work per pair is bounded). camera: whether the
    sensor may have moved between the frames (fit/registration.py)."""

    def __init__(
        self,
        units_known: bool = True,
        time_budget: float | None = None,
        pose_sigma: float = 0.0,
        max_joints: int = MAX_JOINTS,
        camera: CameraConfig = FREE_CAMERA,
    ):
        self.units_known = units_known
        self.time_budget = time_budget
        self.pose_sigma = pose_sigma
        self.max_joints = max_joints
        self.camera = camera

    def _check(self, cloud1, pose1, cloud2, pose2, prismatic) -> CheckedPair:
        return check_pair(
            cloud1, pose1, cloud2, pose2, prismatic, self.max_joints, overlap=self.camera.mode == "still"
        )

    def _encode_registered(
        self, pair: CheckedPair, pts: FitPoints, camera: CameraMotion, seed: int
    ) -> FitState:
        """The joints fitted between the two frames; where the registration could not rule out a
        rival camera motion (still, or moved by about a spacing), both are fitted and the pair
        loss judges."""
        state = self._encode(pair.with_cloud2(pts.cloud2), pts, seed)
        state.camera = camera
        if camera.moved:
            return self._refit_on_static_body(pair, pts, state, seed)
        if camera.rival is not None:  # still or moved by about a spacing: the pair loss judges
            moved = pts.moved(camera.rival)
            rival = self._encode(pair.with_cloud2(moved.cloud2), moved, seed)
            rival.camera = camera.rival
            if clearly_lower(rival.articulation.loss, state.articulation.loss):
                return rival
        return state

    def _refit_on_static_body(
        self, pair: CheckedPair, pts: FitPoints, state: FitState, seed: int
    ) -> FitState:
        """A moved camera's motion corrected on the static body the fit found (registration
        .on_static_body) and the pair fitted again there, where the correction moves the scene;
        the lower pair loss wins, and while a refit wins the next round corrects on its static
        body (STATIC_ROUNDS at most). The registration lays the whole scene on itself, and a part
        that moved a little (a door near its hinge, a drawer pulled a few centimetres) pulls it."""
        for _ in range(STATIC_ROUNDS):
            fit1, fit2 = pts.clouds
            static = state.labels[pts.i1] == 0
            if static.sum() < MIN_STATIC_POINTS:
                return state
            delta = on_static_body(Cloud(fit1.points[static], fit1.viewpoint), fit2)
            if delta is None:
                return state
            moved = pts.moved(CameraMotion(*delta, "registered", float("nan")))
            again = self._encode(pair.with_cloud2(moved.cloud2), moved, seed)
            if not clearly_lower(again.articulation.loss, state.articulation.loss):
                return state
            rot, t = compose(delta, Motion(state.camera.rotation, state.camera.translation))
            first, second = moved.clouds
            again.camera = CameraMotion(rot, t, state.camera.source, agreement(first, second, IDENTITY))
            state, pts = again, moved
        return state

    def _fit(self, pts: FitPoints, p1: np.ndarray, p2: np.ndarray, guesses_of) -> FitState:
        """The articulation fit on pts, started from guesses_of(indices into cloud1, into cloud2),
        then every point of cloud1 labelled like its nearest fitted point."""
        c1, i1, i2 = pts.cloud1, pts.i1, pts.i2
        guesses = []
        try:
            guesses = guesses_of(i1, i2)
            if self.units_known:
                guesses = with_known_units(guesses)
            fit1, fit2 = pts.clouds
            art = fit_articulation(
                fit1,
                p1,
                fit2,
                p2,
                guesses,
                free_scale=not self.units_known,
                time_budget=self.time_budget,
                pose_sigma=self.pose_sigma,
            )
        # the pair passed check_pair: a failure inside the fit is ours, not the caller's
        except Exception as e:
            art = fallback_articulation(p1, p2, guesses, len(i1), type(e).__name__)
        labels = art.labels
        if len(i1) < len(c1):  # the fit's thinned cloud: each point takes its nearest fitted one's label
            _, nearest = cKDTree(c1[i1]).query(c1)
            labels = art.labels[nearest]
        return FitState(art, c1, labels, p1, p2)

    def _classical_guesses(self, pair: CheckedPair, i1, i2, joints) -> list[InitialGuess]:
        """Starts for `joints` from the classical axis search on the pair's points i1, i2 (the
        other joints held in it); a joint whose type is not given gets a start of each type from
        its rigid motion."""
        c1, c2, p1, p2 = pair.cloud1[i1], pair.cloud2[i2], pair.pose1, pair.pose2
        prism, typed = pair.prismatic, pair.typed
        held = np.where(np.isin(np.arange(len(p1)), joints), p2, p1)
        fit = fit_screws(c1, p1, c2, held, prism & typed, self.units_known)

        def kinds(j) -> tuple[bool, ...]:  # prismatic or not, each a start
            return (bool(prism[j]),) if typed[j] else (False, True)

        out = [
            guess_from_rigid(j, prismatic, rot, t, float(p2[j] - p1[j]), fit.part == k)
            for k, (j, rot, t) in enumerate(fit.motions)
            for prismatic in kinds(j)
        ]
        for j in np.setdiff1d(joints, [j for j, _, _ in fit.motions]):  # the search found nothing:
            for prismatic in kinds(j):  # a neutral start
                kind = PRISMATIC if prismatic else REVOLUTE
                out.append(InitialGuess(int(j), kind, np.array([0.0, 0.0, 1.0]), c1.mean(0)))
        return out

    def predict(self, state: FitState, poses) -> np.ndarray:
        """cloud1 moved to each target pose: (Q, N1, 3) in the input frame."""
        return check_reach(
            state.articulation.predict(state.cloud1, check_poses(state.n_joints, poses), state.labels),
            state.cloud1,
        )

    def articulation(self, state: FitState) -> list[EstimatedJoint]:
        """The fitted joints, in joint order, with the part labels of every point of cloud1."""
        joints = sorted(state.articulation.joints, key=lambda jm: jm.joint)
        return [estimated_joint(state.cloud1, state.labels, jm) for jm in joints]


class HybridPredictor(_FitPredictor):
    """The grid encoder's decoded screws as the initial guess, the articulation fit as the finish.

    units_known: joints in radians and metres, so each joint moves by exactly Δφ; otherwise (φ as
    a fraction of the range, say) the fit also finds the motion per unit of φ. The model is told
    the joints that moved, as the node and the one-joint datasets tell it (a joint held still
    changes nothing), and at most its own number: with more, the ones that moved most, and the
    classical axis search starts the rest."""

    def __init__(
        self,
        model: Predictor,
        units_known: bool = True,
        time_budget: float | None = None,
        pose_sigma: float = 0.0,
        max_joints: int = MAX_JOINTS,
        camera: CameraConfig = FREE_CAMERA,
    ):
        super().__init__(units_known, time_budget, pose_sigma, max_joints, camera)
        self.model = model

    def _encode(self, pair: CheckedPair, pts: FitPoints, seed: int) -> FitState:
        """encode on the checked pair, its clouds in one frame: the model's decoded screws as the
        starts."""
        c1, p1, p2 = pair.cloud1, pair.pose1, pair.pose2
        delta, moved = np.abs(p2 - p1), moved_joints(p1, p2)
        told = np.sort(moved[np.argsort(-delta[moved], kind="stable")][: self.model.max_joints])
        state = self.model.encode_checked(pair.joints(told), seed)
        y = np.zeros((len(c1), len(p1), 9))
        y[:, told] = self.model.decoded_screws(state)
        learned, rest = np.intersect1d(moved, told), np.setdiff1d(moved, told)

        def guesses_of(i1, i2):
            # a joint whose type is not given gets a revolute start, then a prismatic one
            out = guesses_from_decoded_screws(c1[i1], y[i1], learned, pair.prismatic & pair.typed)
            untyped = learned[~pair.typed[learned]]
            out += guesses_from_decoded_screws(c1[i1], y[i1], untyped, np.ones(len(p1), bool))
            if rest.size:
                out += self._classical_guesses(pair, i1, i2, rest)
            return out

        def searched(i1, i2):
            return self._classical_guesses(pair, i1, i2, moved)

        fit = self._fit(pts, p1, p2, guesses_of)
        # the start judged: where the decoded motion explains the pair clearly worse than staying
        # put, the classical search's start is fitted too and the lower pair loss wins
        if self._learned_holds(state, pts):
            return fit
        other = self._fit(pts, p1, p2, searched)
        if clearly_lower(other.articulation.loss, fit.articulation.loss):
            other.articulation.notes.append(
                "the learned start explained the pair worse than the classical search's: the search's won"
            )
            return other
        return fit

    def _learned_holds(self, state: PairState, pts: FitPoints) -> bool:
        """The decoded motion carries I1 onto I2 (the fit's points of each) not clearly worse than
        staying put does."""
        try:
            (moved1,) = self.model.predict(state, state.pose2[None])
        except ValueError:  # it throws points beyond any joint's reach
            return False
        fit1, fit2 = pts.clouds
        return not worse_than_staying(fit1, moved1[pts.i1], fit2)


class ScrewFitPredictor(_FitPredictor):
    """The classical screw fit (partmotion_core.fit.screw_fit: an axis search, no learning) as the
    initial guess, the articulation fit as the finish, behind the Predictor's encode/predict API.

    No checkpoint. units_known: revolute joints in radians (the search tries hinges at the angle
    Δφ gives) and prismatic ones in metres; otherwise angles are searched and rates fitted."""

    def _encode(self, pair: CheckedPair, pts: FitPoints, seed: int) -> FitState:
        """encode on the checked pair, its clouds in one frame: the classical search's starts."""
        moved = moved_joints(pair.pose1, pair.pose2)

        def guesses_of(i1, i2):
            return self._classical_guesses(pair, i1, i2, moved)

        return self._fit(pts, pair.pose1, pair.pose2, guesses_of)
