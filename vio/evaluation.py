"""Trajectory errors with evo: APE after SE(3) alignment, RPE, and drift of a still sequence."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from flightlog import Trajectory


@dataclass
class TrajectoryErrors:
    ape_rmse_m: float
    ape_mean_m: float
    ape_median_m: float
    ape_max_m: float
    ape_rmse_pct: float  # of the ground-truth distance flown over the matched span
    rpe_trans_rmse_m: float
    rpe_rot_rmse_deg: float
    rpe_delta: float
    rpe_unit: str
    distance_m: float
    duration_s: float
    matched_poses: int

    def to_dict(self) -> dict:
        return asdict(self)


def evaluate_trajectory(
    estimate: Trajectory,
    groundtruth: Trajectory,
    *,
    rpe_delta: float = 1.0,
    rpe_unit: str = "m",
    max_time_diff_s: float = 0.01,
    align: bool = True,
) -> TrajectoryErrors:
    """APE (translation, after SE(3) Umeyama alignment unless `align` is False) and RPE.

    rpe_unit: "m" (delta in metres travelled), "frames" or "s" (delta in seconds, via frames)."""
    from evo.core import filters, metrics, sync
    from evo.core.units import Unit

    if len(estimate) < 2 or len(groundtruth) < 2:
        raise ValueError("trajectory evaluation needs at least two poses in each trajectory")
    ref, est = sync.associate_trajectories(groundtruth.to_evo(), estimate.to_evo(), max_diff=max_time_diff_s)
    if ref.num_poses < 2:
        raise ValueError("fewer than two poses of the estimate match the ground truth in time")
    if align:
        est.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    st = ape.get_all_statistics()
    distance = float(ref.path_length)
    duration = float(ref.timestamps[-1] - ref.timestamps[0])

    if rpe_unit == "m":
        unit, delta = Unit.meters, rpe_delta
    elif rpe_unit == "frames":
        unit, delta = Unit.frames, int(rpe_delta)
    elif rpe_unit == "s":
        rate = (ref.num_poses - 1) / max(duration, 1e-9)
        unit, delta = Unit.frames, max(round(rpe_delta * rate), 1)
    else:
        raise ValueError(f"rpe_unit must be 'm', 'frames' or 's', not {rpe_unit!r}")
    rpe_t = rpe_r = float("nan")
    try:
        rt = metrics.RPE(metrics.PoseRelation.translation_part, delta=delta, delta_unit=unit, all_pairs=False)
        rt.process_data((ref, est))
        rpe_t = float(rt.get_statistic(metrics.StatisticsType.rmse))
        rr = metrics.RPE(
            metrics.PoseRelation.rotation_angle_deg, delta=delta, delta_unit=unit, all_pairs=False
        )
        rr.process_data((ref, est))
        rpe_r = float(rr.get_statistic(metrics.StatisticsType.rmse))
    except (metrics.MetricsException, filters.FilterException):
        pass  # too short for the chosen delta: RPE stays NaN
    return TrajectoryErrors(
        ape_rmse_m=float(st["rmse"]),
        ape_mean_m=float(st["mean"]),
        ape_median_m=float(st["median"]),
        ape_max_m=float(st["max"]),
        ape_rmse_pct=100.0 * float(st["rmse"]) / distance if distance > 0 else float("nan"),
        rpe_trans_rmse_m=rpe_t,
        rpe_rot_rmse_deg=rpe_r,
        rpe_delta=float(rpe_delta),
        rpe_unit=rpe_unit,
        distance_m=distance,
        duration_s=duration,
        matched_poses=int(ref.num_poses),
    )


@dataclass
class Drift:
    position_m: float  # final position error after aligning the first poses
    yaw_deg: float  # final heading error (about gravity) after aligning the first poses
    duration_s: float


def static_drift(estimate: Trajectory, groundtruth: Trajectory) -> Drift:
    """Drift from the first estimated pose to the last one, both compared with the ground truth.

    The estimate's first pose is aligned with the ground truth at that time; the errors are
    those of the last pose (position in m, yaw about the world z axis in degrees)."""
    if len(estimate) < 2:
        raise ValueError("drift needs at least two estimated poses")
    t0, t1 = int(estimate.t_ns[0]), int(estimate.t_ns[-1])
    gt = groundtruth.interpolate(np.array([t0, t1]))
    T_gt = gt.matrices()
    T_est = estimate.matrices()[[0, -1]]
    T_align = T_gt[0] @ np.linalg.inv(T_est[0])
    T_end = T_align @ T_est[1]
    dp = float(np.linalg.norm(T_end[:3, 3] - T_gt[1][:3, 3]))
    R_err = T_gt[1][:3, :3] @ T_end[:3, :3].T  # world-frame rotation error
    yaw = float(Rotation.from_matrix(R_err).as_euler("ZYX")[0])
    return Drift(dp, abs(np.degrees(yaw)), (t1 - t0) * 1e-9)


@dataclass
class Consistency:
    """Pose NEES of an estimate against ground truth (6 dof: rotation and position)."""

    nees: np.ndarray  # (N,) per estimate
    median: float
    mean: float
    in_band: float  # fraction inside the two-sided 95 % chi-square band of 6 dof

    def to_dict(self) -> dict:
        return {"nees_median": self.median, "nees_mean": self.mean, "nees_in_band": self.in_band}


def pose_nees(estimates, groundtruth: Trajectory) -> Consistency:
    """NEES of each VioEstimate's pose against the ground truth with its `cov_pose_world`.

    The gauge is removed first: the yaw and position of the first estimate are aligned with the
    ground truth (its tilt error is a real error that the covariance must cover)."""
    from scipy.stats import chi2

    if not estimates:
        raise ValueError("no estimates")
    t = np.array([e.t_ns for e in estimates], dtype=np.int64)
    keep = (t >= groundtruth.t_ns[0]) & (t <= groundtruth.t_ns[-1])
    estimates = [e for e, k in zip(estimates, keep, strict=True) if k]
    if not estimates:
        raise ValueError("no estimate within the ground truth's time span")
    T_gt = groundtruth.interpolate(t[keep]).matrices()
    e0 = estimates[0]
    psi = Rotation.from_matrix(T_gt[0][:3, :3] @ e0.R_world_imu.T).as_euler("ZYX")[0]
    Rz = Rotation.from_euler("z", psi).as_matrix()
    t0 = T_gt[0][:3, 3] - Rz @ e0.p_imu_in_world
    out = np.empty(len(estimates))
    for k, (e, T) in enumerate(zip(estimates, T_gt, strict=True)):
        dtheta = Rotation.from_matrix(Rz.T @ T[:3, :3] @ e.R_world_imu.T).as_rotvec()
        dp = Rz.T @ (T[:3, 3] - t0) - e.p_imu_in_world
        x = np.r_[dtheta, dp]
        out[k] = x @ np.linalg.solve(e.cov_pose_world, x)
    lo, hi = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)
    return Consistency(
        out, float(np.median(out)), float(np.mean(out)), float(np.mean((out > lo) & (out < hi)))
    )
