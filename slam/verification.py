"""Geometric verification of a loop candidate: stereo 3D points of the old key frame matched
to ORB features of the query key frame, PnP RANSAC (OpenCV), Levenberg-Marquardt refinement,
and the covariance of the relative pose from the reprojection Jacobian."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import gtsam
import numpy as np

from slam.config import VerificationConfig
from slam.features import FrameFeatures, StereoRig, ratio_matches

_JACOBIAN_STEP = 1e-6


@dataclass
class LoopMeasurement:
    """A verified relative pose between an old key frame and the query key frame (body frames)."""

    old_id: int
    query_id: int
    T_old_query: gtsam.Pose3  # pose of the query body in the old body frame
    covariance: np.ndarray  # 6x6 (rot, trans) at T_old_query
    n_inliers: int
    inlier_ratio: float
    pixel_sigma_px: float


@dataclass
class VerificationResult:
    measurement: LoopMeasurement | None
    reason: str  # "ok" or why the candidate was rejected
    n_matches: int = 0
    n_inliers: int = 0


class PnpVerifier:
    """3D (old key frame, stereo) to 2D (query key frame, left image) PnP RANSAC."""

    def __init__(self, rig: StereoRig, cfg: VerificationConfig | None = None):
        self.rig = rig
        self.cfg = cfg or VerificationConfig()
        self._K = rig.left.K
        self._dist = rig.left.dist
        self._T_body_cam = gtsam.Pose3(rig.T_body_cam0)
        self._focal_px = float(np.mean(self._K[[0, 1], [0, 1]]))

    def verify(
        self, old_id: int, old: FrameFeatures, query_id: int, query: FrameFeatures
    ) -> VerificationResult:
        cfg = self.cfg
        with_depth = np.flatnonzero(old.has_depth)
        if len(with_depth) < cfg.min_inliers:
            return VerificationResult(None, "too few stereo points in the old key frame")
        m = ratio_matches(
            old.descriptors[with_depth], query.descriptors, cfg.match_max_hamming, cfg.match_ratio
        )
        if len(m) < cfg.min_inliers:
            return VerificationResult(None, "too few descriptor matches", len(m))
        X_old = old.p_in_cam0[with_depth[m[:, 0]]]
        x_px = query.keypoints_px[m[:, 1]]
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            X_old,
            x_px,
            self._K,
            self._dist,
            iterationsCount=cfg.ransac_iterations,
            reprojectionError=cfg.ransac_reproj_px,
            confidence=cfg.ransac_confidence,
            flags=cv2.SOLVEPNP_EPNP,
        )
        if not ok or inliers is None or len(inliers) < cfg.min_inliers:
            return VerificationResult(
                None, "PnP RANSAC found too few inliers", len(m), 0 if inliers is None else len(inliers)
            )
        idx = inliers.reshape(-1)
        rvec, tvec = cv2.solvePnPRefineLM(X_old[idx], x_px[idx], self._K, self._dist, rvec, tvec)
        # inliers again after refinement
        proj, _ = cv2.projectPoints(X_old, rvec, tvec, self._K, self._dist)
        err = np.linalg.norm(proj.reshape(-1, 2) - x_px, axis=1)
        in_front = (X_old @ cv2.Rodrigues(rvec)[0].T + tvec.reshape(1, 3))[:, 2] > 0
        idx = np.flatnonzero((err < cfg.ransac_reproj_px) & in_front)
        ratio = len(idx) / len(m)
        if len(idx) < cfg.min_inliers or ratio < cfg.min_inlier_ratio:
            return VerificationResult(None, "too few inliers after refinement", len(m), len(idx))
        R = cv2.Rodrigues(rvec)[0]
        Y = gtsam.Pose3(gtsam.Rot3(R), tvec.reshape(3))  # T_querycam_oldcam
        cov_Y, sigma = self._pose_covariance(Y, X_old[idx], x_px[idx])
        B = self._T_body_cam.inverse()  # T_cam_body
        T_old_query = self._T_body_cam.compose(Y.inverse()).compose(B)
        Ad = B.inverse().compose(Y).AdjointMap()
        cov = Ad @ cov_Y @ Ad.T
        meas = LoopMeasurement(old_id, query_id, T_old_query, 0.5 * (cov + cov.T), len(idx), ratio, sigma)
        return VerificationResult(meas, "ok", len(m), len(idx))

    def _project(self, Y: gtsam.Pose3, X: np.ndarray) -> np.ndarray:
        rvec = cv2.Rodrigues(Y.rotation().matrix())[0]
        px, _ = cv2.projectPoints(X, rvec, Y.translation().reshape(3, 1), self._K, self._dist)
        return px.reshape(-1)

    def _pose_covariance(self, Y: gtsam.Pose3, X: np.ndarray, x_px: np.ndarray) -> tuple[np.ndarray, float]:
        """(sum J_i^T R_i^-1 J_i)^-1 with J_i the reprojection Jacobian of point i in gtsam's right
        perturbation of Y, and R_i its residual covariance: pixel noise plus the stereo depth
        uncertainty of the 3D point (sigma_z = z^2 sigma_disparity / (f b), along its ray)."""
        n = len(X)
        r0 = self._project(Y, X)
        J = np.empty((2 * n, 6))
        for k in range(6):
            xi = np.zeros(6)
            xi[k] = _JACOBIAN_STEP
            J[:, k] = (self._project(Y.retract(xi), X) - r0) / _JACOBIAN_STEP
        JX = np.empty((n, 2, 3))  # each projection depends on its own point only
        for k in range(3):
            dX = np.zeros(3)
            dX[k] = _JACOBIAN_STEP * 1e3
            JX[:, :, k] = ((self._project(Y, X + dX) - r0) / (_JACOBIAN_STEP * 1e3)).reshape(n, 2)
        resid = r0 - x_px.reshape(-1)
        dof = max(len(resid) - 6, 1)
        sigma = max(float(np.sqrt(resid @ resid / dof)), self.cfg.pixel_sigma_floor_px)
        ray = X / X[:, 2:3]
        sigma_z = X[:, 2] ** 2 * np.sqrt(2.0) * sigma / (self._focal_px * self.rig.baseline_m)
        cov_X = (sigma_z**2)[:, None, None] * np.einsum("ni,nj->nij", ray, ray)
        R = sigma**2 * np.eye(2)[None] + JX @ cov_X @ JX.transpose(0, 2, 1)
        R_inv = np.linalg.inv(R)
        Jp = J.reshape(n, 2, 6)
        info = np.einsum("nai,nab,nbj->ij", Jp, R_inv, Jp)
        return np.linalg.inv(info), sigma
