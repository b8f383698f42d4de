"""How uncertain the VIO odometry is between two key frames.

`OdometryChain` keeps, for every key frame k, its VIO pose P_k and the accumulated
covariance C_k of P_k since the first key frame (expressed at k, gtsam order rot/trans).
Either the VIO supplies C_k (the filter's pose covariance), or `DriftConfig` models the
increment of each odometry step as a random walk in travelled distance and time. The
covariance of the relative motion P_j^-1 P_i between any two key frames then follows in
O(1): C_i = Ad C_j Ad^T + Sigma_ji for independent increments.
"""

from __future__ import annotations

import gtsam
import numpy as np

from slam.config import DriftConfig
from slam.poses import compose_cov, nearest_psd, transport_cov


def modelled_step_covariance(step: gtsam.Pose3, dt_s: float, cfg: DriftConfig) -> np.ndarray:
    """Covariance (rot, trans) of one odometry step under the random-walk drift model."""
    d_m = float(np.linalg.norm(step.translation()))
    dt_s = max(float(dt_s), 0.0)
    var_r = cfg.sigma_rotation_per_sqrt_m**2 * d_m + cfg.sigma_rotation_per_sqrt_s**2 * dt_s
    var_t = cfg.sigma_translation_per_sqrt_m**2 * d_m + cfg.sigma_translation_per_sqrt_s**2 * dt_s
    var_r += cfg.sigma_rotation_floor_rad**2
    var_t += cfg.sigma_translation_floor_m**2
    return np.diag([var_r] * 3 + [var_t] * 3)


class OdometryChain:
    """Key-frame VIO poses with accumulated covariances; relative covariance between any two."""

    def __init__(self, cfg: DriftConfig | None = None):
        self.cfg = cfg or DriftConfig()
        self.poses: list[gtsam.Pose3] = []
        self.t_ns: list[int] = []
        self._cum_cov: list[np.ndarray] = []
        self._floor = np.diag(
            [self.cfg.sigma_rotation_floor_rad**2] * 3 + [self.cfg.sigma_translation_floor_m**2] * 3
        )

    def __len__(self) -> int:
        return len(self.poses)

    def append(self, t_ns: int, T_world_body: gtsam.Pose3, cov_step: np.ndarray | None = None) -> np.ndarray:
        """Add key frame k; returns the covariance of the step from k-1 (the odometry factor's).

        cov_step: covariance of P_{k-1}^-1 P_k if the VIO provides it (the drift model's is added
        to it with `add_model_to_vio_covariance`); else the drift model's.
        """
        if not self.poses:
            self.poses.append(T_world_body)
            self.t_ns.append(int(t_ns))
            self._cum_cov.append(np.zeros((6, 6)))
            return self._floor.copy()
        prev = self.poses[-1]
        step = prev.between(T_world_body)
        modelled = modelled_step_covariance(step, (int(t_ns) - self.t_ns[-1]) * 1e-9, self.cfg)
        if cov_step is None:
            cov_step = modelled
        elif self.cfg.add_model_to_vio_covariance:
            cov_step = np.asarray(cov_step, dtype=np.float64) + modelled
        cov_step = nearest_psd(np.asarray(cov_step, dtype=np.float64)) + self._floor * 1e-6
        self._cum_cov.append(compose_cov(prev, self._cum_cov[-1], step, cov_step))
        self.poses.append(T_world_body)
        self.t_ns.append(int(t_ns))
        return cov_step

    def relative(self, j: int, i: int) -> tuple[gtsam.Pose3, np.ndarray]:
        """VIO relative pose P_j^-1 P_i and its covariance (expressed at i), for j < i or j > i."""
        if j == i:
            return gtsam.Pose3(), self._floor.copy()
        if j > i:
            D, cov = self.relative(i, j)
            Ad = D.AdjointMap()
            return D.inverse(), Ad @ cov @ Ad.T
        D = self.poses[j].between(self.poses[i])
        cov = self._cum_cov[i] - transport_cov(D, self._cum_cov[j])
        return D, nearest_psd(cov, floor=1e-12) + self._floor

    def position_covariance_world(self, j: int, i: int) -> np.ndarray:
        """3x3 covariance (world axes) of the position of key frame i relative to key frame j."""
        _, cov = self.relative(j, i)
        R = self.poses[i].rotation().matrix()
        return R @ cov[3:, 3:] @ R.T
