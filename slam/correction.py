"""Drift correction of VIO poses from the optimised key frames.

After each optimisation the error of key frame k is T_error_k = P*_k P_k^-1 (optimised
times VIO pose, a correction applied on the world side). Live, the newest key frame's
T_error corrects every VIO pose that arrives (`LiveCorrector`); in batch, the correction
of a pose between two key frames is interpolated between theirs (rotation slerp, linear
translation), so the full-rate trajectory is continuous and exact at the key frames.
"""

from __future__ import annotations

import gtsam
import numpy as np

from flightlog import Trajectory
from slam.poses import poses_from_trajectory, trajectory_from_poses


def keyframe_corrections(vio: list[gtsam.Pose3], optimised: list[gtsam.Pose3]) -> list[gtsam.Pose3]:
    """T_error_k = P*_k P_k^-1 for every key frame."""
    if len(vio) != len(optimised):
        raise ValueError("VIO and optimised key-frame lists differ in length")
    return [opt.compose(v.inverse()) for v, opt in zip(vio, optimised, strict=True)]


def _interpolate(a: gtsam.Pose3, b: gtsam.Pose3, s: float) -> gtsam.Pose3:
    rot = a.rotation().slerp(s, b.rotation())
    return gtsam.Pose3(rot, (1.0 - s) * a.translation() + s * b.translation())


def correct_trajectory(
    vio: Trajectory, keyframe_t_ns: np.ndarray, corrections: list[gtsam.Pose3]
) -> Trajectory:
    """Apply interpolated key-frame corrections to a full-rate VIO trajectory.

    Poses before the first key frame take its correction, poses after the last take the last's.
    """
    kf_t = np.asarray(keyframe_t_ns, dtype=np.int64)
    if len(kf_t) != len(corrections):
        raise ValueError("one correction per key frame is needed")
    if len(kf_t) == 0:
        return vio
    if np.any(np.diff(kf_t) <= 0):
        raise ValueError("key-frame times must increase")
    poses = poses_from_trajectory(vio)
    out = []
    idx = np.searchsorted(kf_t, vio.t_ns, side="right") - 1  # key frame at or before each pose
    for t, P, k in zip(vio.t_ns, poses, idx, strict=True):
        if k < 0:
            C = corrections[0]
        elif k >= len(kf_t) - 1:
            C = corrections[-1]
        else:
            s = float(t - kf_t[k]) / float(kf_t[k + 1] - kf_t[k])
            C = _interpolate(corrections[k], corrections[k + 1], s)
        out.append(C.compose(P))
    return trajectory_from_poses(vio.t_ns, out)


class LiveCorrector:
    """Corrects VIO poses as they arrive with the latest key frame's T_error."""

    def __init__(self) -> None:
        self.T_error = gtsam.Pose3()

    def update(self, vio_last: gtsam.Pose3, optimised_last: gtsam.Pose3) -> None:
        self.T_error = optimised_last.compose(vio_last.inverse())

    def correct(self, T_world_body_vio: gtsam.Pose3) -> gtsam.Pose3:
        return self.T_error.compose(T_world_body_vio)
