"""The loop-closing SLAM: key frames, place recognition, verification, confirmation, pose graph,
and drift correction of the VIO output, frame by frame (live) or over a whole log (batch).

    slam = LoopClosingSlam(rig, Vocabulary.default())
    for each stereo frame with its VIO estimate:
        T_world_body = slam.process(t_ns, left, right, T_world_body_vio, T_prev_cur, cov_rel)
    result = slam.result(vio_full_rate)   # optimised key frames, corrected trajectory, loops
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from flightlog import FlightLog, Trajectory
from slam.backend import PoseGraph
from slam.config import SlamConfig
from slam.confirmation import LoopConfirmer
from slam.correction import LiveCorrector, correct_trajectory, keyframe_corrections
from slam.database import KeyframeDatabase
from slam.features import FrameFeatures, StereoFeatureExtractor, StereoRig
from slam.fixes import FixReport, fuse_fixes
from slam.keyframes import KeyframeDecision, KeyframeSelector
from slam.poses import compose_cov, mahalanobis2, pose_error, trajectory_from_poses
from slam.verification import LoopMeasurement, PnpVerifier
from slam.vocabulary import BowVector, Vocabulary


@dataclass
class Keyframe:
    id: int
    t_ns: int
    reason: str
    features: FrameFeatures
    bow: BowVector


@dataclass
class LoopCounts:
    proposed: int = 0  # candidates from place recognition that passed the covariance gate
    gated_out: int = 0  # candidates the covariance gate removed
    guided: int = 0  # extra candidates tried for open hypotheses
    verified: int = 0  # passed PnP RANSAC and the 6-dof gate
    rejected_by_gate: int = 0  # passed PnP, failed the 6-dof gate against the VIO
    confirmed: int = 0  # handed to the back end after consecutive confirmation


@dataclass
class SlamTimings:
    """Per key frame, ms."""

    features_ms: list[float] = field(default_factory=list)
    recognition_ms: list[float] = field(default_factory=list)
    verification_ms: list[float] = field(default_factory=list)
    optimisation_ms: list[float] = field(default_factory=list)

    def mean(self) -> dict[str, float]:
        return {k: float(np.mean(v)) if v else 0.0 for k, v in self.__dict__.items()}


@dataclass
class SlamResult:
    keyframe_t_ns: np.ndarray
    keyframes_vio: Trajectory
    keyframes_optimised: Trajectory
    corrected: Trajectory  # full rate
    proposed_pairs: list[tuple[int, int]]
    verified: list[LoopMeasurement]
    confirmed: list[LoopMeasurement]
    accepted: list[LoopMeasurement]
    counts: LoopCounts
    timings: SlamTimings
    fixes: FixReport | None = None  # telemetry fixes in the final solve (slam/fixes.py)


class LoopClosingSlam:
    """Loop closing on top of a VIO (see the module docstring)."""

    def __init__(self, rig: StereoRig, vocabulary: Vocabulary, cfg: SlamConfig | None = None):
        self.cfg = cfg or SlamConfig()
        self.rig = rig
        self.vocabulary = vocabulary
        self.features = StereoFeatureExtractor(rig, self.cfg.features)
        self.selector = KeyframeSelector(rig, self.cfg.keyframes)
        self.verifier = PnpVerifier(rig, self.cfg.verification)
        self.database = KeyframeDatabase()
        self.confirmer = LoopConfirmer(self.cfg.confirmation)
        self.graph = PoseGraph(self.cfg.backend, self.cfg.drift)
        self.live = LiveCorrector()
        self.keyframes: list[Keyframe] = []
        self.counts = LoopCounts()
        self.timings = SlamTimings()
        self.proposed_pairs: list[tuple[int, int]] = []
        self.verified: list[LoopMeasurement] = []
        self.confirmed: list[LoopMeasurement] = []
        self._T_body_cam = gtsam.Pose3(rig.T_body_cam0)
        self._acc_T = gtsam.Pose3()  # VIO motion since the last key frame
        self._acc_cov: np.ndarray | None = np.zeros((6, 6))
        self._reset_pending = False
        self.fix_report: FixReport | None = None

    # ------------------------------------------------------------------ live
    def process(
        self,
        t_ns: int,
        left: np.ndarray,
        right: np.ndarray | None,
        T_world_body_vio: np.ndarray | gtsam.Pose3,
        T_prev_cur: np.ndarray | None = None,
        cov_rel: np.ndarray | None = None,
        reset: bool = False,
    ) -> gtsam.Pose3:
        """One stereo frame with its VIO pose; returns the drift-corrected pose.

        T_prev_cur, cov_rel: the VIO's relative motion since its previous estimate and its
        covariance (gtsam convention); without them the drift model gives the odometry noise.
        reset: the VIO re-initialised at this frame: the frame becomes a key frame whose
        odometry from the previous one gets the loose DriftConfig.reset_* sigmas.
        """
        P = T_world_body_vio if isinstance(T_world_body_vio, gtsam.Pose3) else gtsam.Pose3(T_world_body_vio)
        self._accumulate(T_prev_cur, cov_rel)
        if reset and self.keyframes:
            self._reset_pending = True
        decision = self.selector.motion_decision(int(t_ns), P)
        if self._reset_pending:
            decision = KeyframeDecision(True, "reset")
        left_orb = None
        if decision is None:
            t0 = time.perf_counter()
            left_orb = self.features.orb.detect(left)
            decision = self.selector.parallax_decision(P, *left_orb)
            self.timings.features_ms.append((time.perf_counter() - t0) * 1e3)
        if decision.is_keyframe:
            self._add_keyframe(int(t_ns), left, right, P, decision.reason, left_orb)
        return self.live.correct(P)

    def _accumulate(self, T_prev_cur: np.ndarray | None, cov_rel: np.ndarray | None) -> None:
        if (
            T_prev_cur is None
            or cov_rel is None
            or not np.all(np.isfinite(cov_rel))
            or not np.all(np.isfinite(T_prev_cur))
        ):
            self._acc_cov = None  # this segment falls back to the drift model
            return
        step = gtsam.Pose3(np.asarray(T_prev_cur, dtype=np.float64))
        if self._acc_cov is not None:
            self._acc_cov = compose_cov(
                self._acc_T, self._acc_cov, step, np.asarray(cov_rel, dtype=np.float64)
            )
        self._acc_T = self._acc_T.compose(step)

    def _add_keyframe(self, t_ns, left, right, P, reason, left_orb) -> None:
        t0 = time.perf_counter()
        feats = self.features.extract(left, right, left_orb)
        bow = self.vocabulary.transform(feats.descriptors)
        self.timings.features_ms.append((time.perf_counter() - t0) * 1e3)
        self.selector.accept(t_ns, P, feats.keypoints_px, feats.descriptors)
        cov_step = self._acc_cov if self.keyframes and self._acc_cov is not None else None
        if self._reset_pending:
            d = self.cfg.drift
            cov_step = np.diag([d.reset_sigma_rotation_rad**2] * 3 + [d.reset_sigma_translation_m**2] * 3)
            self._reset_pending = False
        self._acc_T, self._acc_cov = gtsam.Pose3(), np.zeros((6, 6))
        k = self.graph.add_keyframe(t_ns, P, cov_step)
        kf = Keyframe(k, t_ns, reason, feats, bow)
        self.keyframes.append(kf)

        t1 = time.perf_counter()
        candidates = self._recognise(kf)
        t2 = time.perf_counter()
        measurements = self._verify(kf, candidates)
        confirmed = self.confirmer.update(k, measurements, self.graph.vio_poses)
        t3 = time.perf_counter()
        self.database.add(k, bow)
        if confirmed:
            self.counts.confirmed += len(confirmed)
            self.confirmed.extend(confirmed)
            self.graph.add_loops(confirmed)
            self.live.update(P, self.graph.optimized_poses()[-1])
        elif self.graph.accepted_loops:
            self.live.update(P, self.graph.optimized_poses()[-1])
        t4 = time.perf_counter()
        self.timings.recognition_ms.append((t2 - t1) * 1e3)
        self.timings.verification_ms.append((t3 - t2) * 1e3)
        self.timings.optimisation_ms.append((t4 - t3) * 1e3)

    # ------------------------------------------------------- recognition
    def _recognise(self, kf: Keyframe) -> list[int]:
        cfg = self.cfg.recognition
        if kf.id == 0 or len(kf.bow) == 0:
            return []
        newest_allowed = kf.id - cfg.min_separation_keyframes
        if newest_allowed <= 0:
            return []
        min_sep_ns = int(cfg.min_separation_s * 1e9)
        s_prev = kf.bow.score(self.keyframes[kf.id - 1].bow)
        threshold = max(cfg.min_score, cfg.min_score_ratio * s_prev)
        out = []
        for j, score in self.database.query(kf.bow, exclude_from_id=newest_allowed):
            if score < threshold or len(out) >= cfg.max_candidates:
                break
            if kf.t_ns - self.keyframes[j].t_ns < min_sep_ns:
                continue
            if self._can_be_same_place(j, kf.id):
                out.append(j)
                self.proposed_pairs.append((j, kf.id))
                self.counts.proposed += 1
            else:
                self.counts.gated_out += 1
        return out

    def _can_be_same_place(self, j: int, i: int) -> bool:
        """Covariance gate: can the cameras of key frames j and i see the same surface, given the drift?"""
        cfg = self.cfg.recognition
        chain = self.graph.chain
        Pj, Pi = chain.poses[j], chain.poses[i]
        dp = Pi.translation() - Pj.translation()
        S = chain.position_covariance_world(j, i) + cfg.view_radius_m**2 * np.eye(3)
        if mahalanobis2(dp, S) > cfg.gate_chi2_3dof:
            return False
        _, cov = chain.relative(j, i)
        sigma_rot = float(np.sqrt(np.max(np.linalg.eigvalsh(cov[:3, :3]))))
        cam_j = Pj.compose(self._T_body_cam).rotation().matrix()[:, 2]
        cam_i = Pi.compose(self._T_body_cam).rotation().matrix()[:, 2]
        angle = float(np.arccos(np.clip(cam_j @ cam_i, -1.0, 1.0)))
        return angle <= cfg.max_view_angle_rad + 3.0 * sigma_rot

    # ------------------------------------------------------ verification
    def _verify(self, kf: Keyframe, candidates: list[int]) -> list[LoopMeasurement]:
        newest_allowed = kf.id - self.cfg.recognition.min_separation_keyframes
        guided = [j for j in self.confirmer.guided_candidates() if j not in candidates and j < newest_allowed]
        self.counts.guided += len(guided)
        out = []
        for j in candidates + guided:
            res = self.verifier.verify(j, self.keyframes[j].features, kf.id, kf.features)
            if res.measurement is None:
                continue
            if not self._agrees_with_odometry(res.measurement):
                self.counts.rejected_by_gate += 1
                continue
            self.counts.verified += 1
            self.verified.append(res.measurement)
            out.append(res.measurement)
        return out

    def _agrees_with_odometry(self, m: LoopMeasurement) -> bool:
        D, cov_D = self.graph.chain.relative(m.old_id, m.query_id)
        d2 = mahalanobis2(pose_error(D, m.T_old_query), cov_D + m.covariance)
        return d2 <= self.cfg.verification.gate_chi2_6dof

    # ------------------------------------------------------------ results
    def fuse_fixes(self, flight: FlightLog) -> FixReport | None:
        """After the last frame: solve the graph again with the log's telemetry position fixes
        (slam/fixes.py); None where the log has too few."""
        self.graph.flush()
        kf_t = np.array([k.t_ns for k in self.keyframes], dtype=np.int64)
        self.fix_report = fuse_fixes(self.graph, kf_t, flight, self.cfg.fixes)
        return self.fix_report

    def result(self, vio_full_rate: Trajectory | None = None) -> SlamResult:
        """Optimised key frames and the full-rate corrected trajectory (of `vio_full_rate` if given)."""
        self.graph.flush()
        kf_t = np.array([k.t_ns for k in self.keyframes], dtype=np.int64)
        vio_kf = self.graph.vio_poses
        opt_kf = self.graph.optimized_poses()
        unchanged = not self.graph.accepted_loops and self.fix_report is None
        if unchanged:
            opt_kf = list(vio_kf)  # neither loop nor fix: the optimum is the VIO itself, unchanged
        corrections = keyframe_corrections(vio_kf, opt_kf)
        if vio_full_rate is not None and len(kf_t):
            corrected = vio_full_rate if unchanged else correct_trajectory(vio_full_rate, kf_t, corrections)
        else:
            corrected = trajectory_from_poses(kf_t, opt_kf)
        return SlamResult(
            kf_t,
            trajectory_from_poses(kf_t, vio_kf),
            trajectory_from_poses(kf_t, opt_kf),
            corrected,
            list(self.proposed_pairs),
            list(self.verified),
            list(self.confirmed),
            self.graph.accepted_loops,
            self.counts,
            self.timings,
            self.fix_report,
        )


def max_correction(result: SlamResult) -> tuple[float, float]:
    """Largest translation (m) and rotation (rad) between VIO and optimised key frames."""
    if len(result.keyframe_t_ns) == 0:
        return 0.0, 0.0
    d = np.linalg.norm(result.keyframes_vio.p_world_body - result.keyframes_optimised.p_world_body, axis=1)
    rot = (result.keyframes_vio.rotations.inv() * result.keyframes_optimised.rotations).magnitude()
    return float(d.max()), float(rot.max())
