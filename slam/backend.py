"""The GTSAM pose graph: key frames as Pose3 variables, VIO odometry as BetweenFactorPose3
with the filter's (or the drift model's) covariance, loop closures as robust
BetweenFactorPose3, and a consistency check between loops.

outlier_rejection:
- "pcm": pairwise consistency maximisation chooses the loops; iSAM2 optimises
  incrementally with a robust kernel (Huber/Cauchy) on each loop factor. A loop enters
  with a Gaussian model, which closes it, and is switched to its robust model once the
  estimate has converged (a redescending kernel would otherwise ignore a loop whose
  residual is large only because of the drift it is meant to remove).
- "gnc": GTSAM's graduated non-convexity (GncLMOptimizer, TLS or Geman-McClure) over the
  whole graph after each new loop, odometry as known inliers.
- "none": every loop in iSAM2 with the robust kernel only.

Position fixes (slam/fixes.py: the autopilot's navigation estimate, in the VIO frame) enter a
final batch solve, `optimise_with_fixes`, as robust GPSFactors beside the odometry and the
accepted loops; they also fix the gauge, so the first key frame's tight prior is left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gtsam
import numpy as np

from slam.config import BackendConfig, DriftConfig
from slam.consistency import PairwiseConsistency
from slam.drift import OdometryChain
from slam.verification import LoopMeasurement


def X(k: int) -> int:
    """The gtsam key of key frame k (plain integers, so that g2o vertex ids are key-frame indices)."""
    return int(k)


@dataclass
class LoopStatus:
    loop: LoopMeasurement
    accepted: bool


class PoseGraph:
    """Incremental pose graph of key frames; see the module docstring for the outlier handling."""

    def __init__(self, cfg: BackendConfig | None = None, drift: DriftConfig | None = None):
        self.cfg = cfg or BackendConfig()
        self.chain = OdometryChain(drift)
        self.pcm = PairwiseConsistency(self.chain, self.cfg)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.cfg.isam2_relinearize_threshold)
        params.relinearizeSkip = self.cfg.isam2_relinearize_skip
        self.isam = gtsam.ISAM2(params)
        self._odometry = gtsam.NonlinearFactorGraph()  # prior + odometry, Gaussian (GNC, g2o)
        self._estimate: list[gtsam.Pose3] = []
        self._isam_loop_factor: dict[int, int] = {}  # loop index -> factor index in iSAM2
        self._robust_pending: set[int] = set()  # loops still in iSAM2 with their Gaussian model
        self._accepted: set[int] = set()
        self.loops: list[LoopMeasurement] = []
        self._gnc_pending = 0
        self.n_optimisations = 0
        self.n_fixes = 0  # position fixes in the last batch solve (optimise_with_fixes)

    # ------------------------------------------------------------ key frames
    def __len__(self) -> int:
        return len(self._estimate)

    def add_keyframe(
        self, t_ns: int, T_world_body_vio: gtsam.Pose3, cov_step: np.ndarray | None = None
    ) -> int:
        """Add the next key frame with its VIO pose; returns its index."""
        k = len(self._estimate)
        cov = self.chain.append(t_ns, T_world_body_vio, cov_step)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        if k == 0:
            sig = [self.cfg.prior_sigma_rotation_rad] * 3 + [self.cfg.prior_sigma_translation_m] * 3
            graph.add(
                gtsam.PriorFactorPose3(
                    X(0), T_world_body_vio, gtsam.noiseModel.Diagonal.Sigmas(np.array(sig))
                )
            )
            initial = T_world_body_vio
        else:
            step = self.chain.poses[k - 1].between(T_world_body_vio)
            graph.add(
                gtsam.BetweenFactorPose3(X(k - 1), X(k), step, gtsam.noiseModel.Gaussian.Covariance(cov))
            )
            initial = self._estimate[k - 1].compose(step)
        values.insert(X(k), initial)
        self._odometry.push_back(graph)
        self._estimate.append(initial)
        if self.cfg.outlier_rejection != "gnc":
            self.isam.update(graph, values)
            self._estimate[k] = self.isam.calculateEstimatePose3(X(k))
        return k

    # ------------------------------------------------------------------ loops
    def add_loops(self, loops: list[LoopMeasurement]) -> list[LoopStatus]:
        """Add verified loops (old and query key frames must exist) and re-optimise.

        Returns the status of every loop added so far (accepted or rejected now).
        """
        for loop in loops:
            for k in (loop.old_id, loop.query_id):
                if not 0 <= k < len(self._estimate):
                    raise ValueError(f"loop refers to key frame {k}, graph has {len(self._estimate)}")
            if not np.all(np.isfinite(loop.covariance)):
                raise ValueError(f"loop {loop.old_id}->{loop.query_id} has a non-finite covariance")
        self.loops.extend(loops)
        mode = self.cfg.outlier_rejection
        if mode == "gnc":
            self._gnc_pending += len(loops)
            if self._gnc_pending >= self.cfg.gnc_min_new_loops:
                self._optimise_gnc()
        elif mode == "pcm":
            for loop in loops:
                self.pcm.add(loop)
            self._update_isam(self.pcm.inliers())
        else:
            self._update_isam(set(range(len(self.loops))))
        return self.loop_status()

    def flush(self) -> None:
        """Optimise with every loop added so far (GNC runs in batches of new loops)."""
        if self.cfg.outlier_rejection == "gnc" and self._gnc_pending:
            self._optimise_gnc()

    def loop_status(self) -> list[LoopStatus]:
        return [LoopStatus(loop, k in self._accepted) for k, loop in enumerate(self.loops)]

    @property
    def accepted_loops(self) -> list[LoopMeasurement]:
        return [self.loops[k] for k in sorted(self._accepted)]

    def _loop_factor(self, loop: LoopMeasurement, robust: bool) -> gtsam.BetweenFactorPose3:
        gauss = gtsam.noiseModel.Gaussian.Covariance(loop.covariance)
        model = self._robust(gauss) if robust else gauss
        return gtsam.BetweenFactorPose3(X(loop.old_id), X(loop.query_id), loop.T_old_query, model)

    def _robust(self, gauss):
        k = self.cfg.robust_kernel_width
        if self.cfg.robust_kernel == "cauchy":
            return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(k), gauss)
        if self.cfg.robust_kernel == "huber":
            return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), gauss)
        return gauss

    def _update_isam(self, wanted: set[int]) -> None:
        to_remove = sorted(set(self._isam_loop_factor) - wanted)
        to_add = sorted(wanted - set(self._isam_loop_factor))
        if not to_remove and not to_add:
            return
        graph = gtsam.NonlinearFactorGraph()
        for k in to_add:
            graph.add(self._loop_factor(self.loops[k], robust=False))
        remove_idx = [self._isam_loop_factor.pop(k) for k in to_remove]
        self._robust_pending -= set(to_remove)
        result = self.isam.update(graph, gtsam.Values(), remove_idx)
        for k, f in zip(to_add, result.getNewFactorsIndices(), strict=True):
            self._isam_loop_factor[k] = int(f)
            self._robust_pending.add(k)
        self._converge()
        self._switch_to_robust()
        self._accepted = set(wanted)
        self.n_optimisations += 1
        self._refresh_estimate()

    def _converge(self) -> None:
        for _ in range(self.cfg.isam2_extra_iterations):
            self.isam.update()

    def _switch_to_robust(self) -> None:
        """Replace the Gaussian loop factors added last by their robust versions."""
        if self.cfg.robust_kernel == "none" or not self._robust_pending:
            self._robust_pending.clear()
            return
        pending = sorted(self._robust_pending)
        graph = gtsam.NonlinearFactorGraph()
        for k in pending:
            graph.add(self._loop_factor(self.loops[k], robust=True))
        result = self.isam.update(graph, gtsam.Values(), [self._isam_loop_factor[k] for k in pending])
        for k, f in zip(pending, result.getNewFactorsIndices(), strict=True):
            self._isam_loop_factor[k] = int(f)
        self._robust_pending.clear()
        self._converge()

    def _optimise_gnc(self) -> None:
        graph = gtsam.NonlinearFactorGraph()
        graph.push_back(self._odometry)
        n_known = graph.size()
        for loop in self.loops:
            graph.add(self._loop_factor(loop, robust=False))
        initial = gtsam.Values()
        for k, pose in enumerate(self._estimate):
            initial.insert(X(k), pose)
        params = gtsam.GncLMParams()
        params.setLossType(gtsam.GncLossType.TLS if self.cfg.gnc_loss == "tls" else gtsam.GncLossType.GM)
        params.setKnownInliers(list(range(n_known)))
        optimizer = gtsam.GncLMOptimizer(graph, initial, params)
        optimizer.setInlierCostThresholdsAtProbability(self.cfg.gnc_inlier_probability)
        result = optimizer.optimize()
        weights = np.asarray(optimizer.getWeights())
        self._accepted = {k for k in range(len(self.loops)) if weights[n_known + k] > 0.5}
        self._gnc_pending = 0
        self._estimate = [result.atPose3(X(k)) for k in range(len(self._estimate))]
        self.n_optimisations += 1

    def optimise_with_fixes(
        self, keys: np.ndarray, p_vio_m: np.ndarray, sigma_m: np.ndarray, huber_k: float
    ) -> np.ndarray:
        """Batch Levenberg-Marquardt over the odometry, the accepted loops (robust) and a position
        fix p_vio_m[i] (m, VIO frame) of the body at key frame keys[i], with per-axis standard
        deviations sigma_m[i] ((K, 3), or (3,) for all) and a Huber kernel of huber_k sigmas; from
        the current estimate, which it replaces. Call after the last key frame (iSAM2 is not
        updated). Returns the fixes' residuals (K, 3), estimate minus fix."""
        graph = self._odometry_and_loops(robust=True)
        sigmas = np.broadcast_to(np.asarray(sigma_m, dtype=float), (len(keys), 3))
        huber = gtsam.noiseModel.mEstimator.Huber.Create(huber_k)
        for k, p, sig in zip(keys, p_vio_m, sigmas, strict=True):
            noise = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Diagonal.Sigmas(sig.copy()))
            graph.add(gtsam.GPSFactor(X(int(k)), gtsam.Point3(*map(float, p)), noise))
        loose = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1] * 3 + [10.0] * 3))  # numerical anchor only
        graph.add(gtsam.PriorFactorPose3(X(0), self._estimate[0], loose))
        params = gtsam.LevenbergMarquardtParams()
        result = gtsam.LevenbergMarquardtOptimizer(graph, self._estimate_values(), params).optimize()
        self._estimate = [result.atPose3(X(k)) for k in range(len(self._estimate))]
        self.n_fixes = len(keys)
        self.n_optimisations += 1
        return np.array([self._estimate[int(k)].translation() for k in keys]).reshape(-1, 3) - p_vio_m

    def _refresh_estimate(self) -> None:
        values = self.isam.calculateEstimate()
        self._estimate = [values.atPose3(X(k)) for k in range(len(self._estimate))]

    # ---------------------------------------------------------------- outputs
    def optimized_poses(self) -> list[gtsam.Pose3]:
        """Current estimate T_world_body of every key frame."""
        return list(self._estimate)

    @property
    def vio_poses(self) -> list[gtsam.Pose3]:
        return list(self.chain.poses)

    def write_g2o(self, path: Path | str) -> None:
        """The graph (odometry and accepted loops, Gaussian models) and the estimate as a g2o file."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        gtsam.writeG2o(self._odometry_and_loops(robust=False), self._estimate_values(), str(path))

    def _odometry_and_loops(self, robust: bool) -> gtsam.NonlinearFactorGraph:
        """The odometry's BetweenFactors and the accepted loops (robust or Gaussian models)."""
        graph = gtsam.NonlinearFactorGraph()
        for i in range(self._odometry.size()):
            f = self._odometry.at(i)
            if isinstance(f, gtsam.BetweenFactorPose3):
                graph.add(f)
        for loop in self.accepted_loops:
            graph.add(self._loop_factor(loop, robust=robust))
        return graph

    def _estimate_values(self) -> gtsam.Values:
        values = gtsam.Values()
        for k, pose in enumerate(self._estimate):
            values.insert(X(k), pose)
        return values
