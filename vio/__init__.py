"""Stereo MSCKF visual-inertial odometry on EuRoC/ASL flight logs.

    import vio
    result = vio.run("LOGDIR")                 # whole log -> VioResult
    result.write("traj.tum")                   # TUM + traj.vio.npz (covariances) + traj.timings.csv
    for est in vio.run_iter("LOGDIR"): ...     # live-style stream of VioEstimate

    live = vio.StereoVio.from_calibration(cam0, cam1, imu_cal)   # feed your own sensors
    live.feed_imu(t_ns, gyro, accel); est = live.feed_stereo(t_ns, left, right)

Layout (as OpenVINS' ov_msckf): options.py (all settings, YAML), state.py (error state and
clones), propagator.py (RK4 + FEJ transition + noise), updater_msckf.py / updater_zupt.py
(updates), initializer.py (static init), health.py (divergence), frontend.py + ransac.py
(stereo KLT), estimator.py (the filter loop), pipeline.py (front end + filter), runner.py
(logs), result.py / estimate.py (outputs), evaluation.py (evo), synthetic.py (test scenes).

Conventions (error state, covariance frames) are in vio/state.py and vio/estimate.py. The
world frame is gravity-aligned with its origin and yaw at the IMU when the filter starts.
The filter runs fastest with one BLAS thread (`threadpoolctl.threadpool_limits(1)`, as the
CLI does).
"""

from vio.camera import PinholeCamera, StereoRig
from vio.estimate import VioEstimate, relative_pose_covariance
from vio.estimator import StereoMsckf
from vio.evaluation import Consistency, TrajectoryErrors, evaluate_trajectory, pose_nees, static_drift
from vio.features import FrameFeatures
from vio.frontend import StereoTracker
from vio.options import VioOptions
from vio.pipeline import StereoVio, imu_noise_from
from vio.propagator import ImuNoise
from vio.result import VioResult, load_states
from vio.runner import open_vio, run, run_dead_reckoning, run_iter
from vio.warnings import VioWarning, VioWarnings

__all__ = [
    "Consistency",
    "FrameFeatures",
    "ImuNoise",
    "PinholeCamera",
    "StereoMsckf",
    "StereoRig",
    "StereoTracker",
    "StereoVio",
    "TrajectoryErrors",
    "VioEstimate",
    "VioOptions",
    "VioResult",
    "VioWarning",
    "VioWarnings",
    "evaluate_trajectory",
    "imu_noise_from",
    "load_states",
    "open_vio",
    "pose_nees",
    "relative_pose_covariance",
    "run",
    "run_dead_reckoning",
    "run_iter",
    "static_drift",
]
