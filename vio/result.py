"""A whole run's estimates: TUM trajectory plus a side file of covariances, states and timings.

The trajectory of a whole run is fixed-lag smoothed: each frame's pose is its clone's when the
clone left the MSCKF window (refined by every update while in it, ~1 s at 20 Hz), and the
filtered estimate (what a live consumer gets) only where no clone left normally (a reset
dropped it). On the demo flight that halved the relative error over 0.2-0.6 s (README).

`VioResult.write(path)` writes `path` (TUM, image timestamps) and beside it
`<stem>.vio.npz` with one row per estimate:

    t_ns (N,) int64, t_imu_ns (N,), p_imu_in_world (N, 3), q_world_imu (N, 4) w x y z (the
    written, smoothed pose), smoothed (N,) bool, p_imu_in_world_filtered (N, 3) and
    q_world_imu_filtered (N, 4) (the filter's estimate at the frame),
    v_imu_in_world (N, 3), gyro_bias_rad_s (N, 3), accel_bias_m_s2 (N, 3),
    cov_pose (N, 6, 6) and cov_pose_world (N, 6, 6)  (conventions in vio/estimate.py),
    T_prev_cur (N, 4, 4) and cov_rel (N, 6, 6)  (NaN where there is none: first frame, resets;
    T_prev_cur between the written poses, cov_rel the filter's),
    still (N,) bool, reset (N,) bool, n_features (N,), n_used (N,), time_offset_s (N,),
    timing_names (K,) str and timings_ms (N, K).

and `<stem>.timings.csv` with the per-frame timings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from flightlog import Trajectory, write_tum
from vio.estimate import VioEstimate
from vio.warnings import VioWarnings

TIMING_NAMES = ("io_ms", "frontend_ms", "propagation_ms", "update_ms", "total_ms", "cpu_ms")


@dataclass
class VioResult:
    estimates: list[VioEstimate]
    warnings: VioWarnings = field(default_factory=VioWarnings)
    frames_in: int = 0  # stereo frames offered to the VIO
    duration_s: float = 0.0  # time spanned by the frames offered
    # t_ns -> (R_world_imu, p_imu_in_world) of the frames' clones when they left the window
    smoothed: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.estimates)

    def poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per estimate: R_world_imu (N, 3, 3) and p_imu_in_world (N, 3), smoothed where a clone
        left the window normally, and whether it did (N,)."""
        R = np.array([self.smoothed.get(e.t_ns, (e.R_world_imu, None))[0] for e in self.estimates])
        p = np.array([self.smoothed.get(e.t_ns, (None, e.p_imu_in_world))[1] for e in self.estimates])
        return (
            R.reshape(-1, 3, 3),
            p.reshape(-1, 3),
            np.array([e.t_ns in self.smoothed for e in self.estimates]),
        )

    def trajectory(self, smoothed: bool = True) -> Trajectory:
        """The run's trajectory: smoothed (see the module's doc), or the filter's estimates as a
        live consumer got them."""
        if not self.estimates:
            return Trajectory(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))
        t_ns = np.array([e.t_ns for e in self.estimates], dtype=np.int64)
        if not smoothed:
            return Trajectory(
                t_ns,
                np.stack([e.p_imu_in_world for e in self.estimates]),
                np.stack([e.q_world_imu for e in self.estimates]),
            )
        R, p, _ = self.poses()
        return Trajectory(t_ns, p, Rotation.from_matrix(R).as_quat(scalar_first=True))

    def timings(self) -> dict[str, np.ndarray]:
        """Per-frame timings (ms) by name; missing entries are 0."""
        names = sorted({k for e in self.estimates for k in e.timings_ms} | set(TIMING_NAMES))
        return {k: np.array([e.timings_ms.get(k, 0.0) for e in self.estimates]) for k in names}

    def timing_summary(self) -> dict[str, float]:
        """Mean ms per frame of each part and the real-time factor (data time / processing time),
        from wall-clock time and from this process's CPU time (`realtime_factor_cpu`: what one
        core would achieve when the machine is shared)."""
        t = self.timings()
        out = {k: float(np.mean(v)) if len(v) else 0.0 for k, v in t.items()}
        for key, name in (("total_ms", "realtime_factor"), ("cpu_ms", "realtime_factor_cpu")):
            spent_s = float(np.sum(t[key])) * 1e-3 if len(t[key]) else 0.0
            out[name] = self.duration_s / spent_s if spent_s > 0 else float("nan")
        return out

    def write(self, path: Path | str) -> dict[str, Path]:
        path = Path(path)
        write_tum(path, self.trajectory())
        side = path.with_name(path.stem + ".vio.npz")
        np.savez_compressed(side, **self.arrays())
        timings = self.timings()
        csv = path.with_name(path.stem + ".timings.csv")
        names = list(timings)
        with csv.open("w") as f:
            f.write("#t_ns," + ",".join(names) + "\n")
            for i, e in enumerate(self.estimates):
                f.write(f"{e.t_ns}," + ",".join(f"{timings[k][i]:.3f}" for k in names) + "\n")
        return {"trajectory": path, "states": side, "timings": csv}

    def arrays(self) -> dict[str, np.ndarray]:
        est = self.estimates
        n = len(est)
        nan44 = np.full((4, 4), np.nan)
        nan66 = np.full((6, 6), np.nan)
        timings = self.timings()
        names = list(timings)
        R, p, smoothed = self.poses()
        q = Rotation.from_matrix(R).as_quat(scalar_first=True) if n else np.zeros((0, 4))
        filtered = self.trajectory(smoothed=False)
        return {
            "t_ns": np.array([e.t_ns for e in est], dtype=np.int64),
            "t_imu_ns": np.array([e.t_imu_ns for e in est], dtype=np.int64),
            "p_imu_in_world": p,
            "q_world_imu": q,
            "smoothed": smoothed,
            "p_imu_in_world_filtered": filtered.p_world_body,
            "q_world_imu_filtered": filtered.q_world_body,
            "v_imu_in_world": np.stack([e.v_imu_in_world for e in est]) if n else np.zeros((0, 3)),
            "gyro_bias_rad_s": np.stack([e.gyro_bias_rad_s for e in est]) if n else np.zeros((0, 3)),
            "accel_bias_m_s2": np.stack([e.accel_bias_m_s2 for e in est]) if n else np.zeros((0, 3)),
            "cov_pose": np.stack([e.cov_pose for e in est]) if n else np.zeros((0, 6, 6)),
            "cov_pose_world": np.stack([e.cov_pose_world for e in est]) if n else np.zeros((0, 6, 6)),
            "T_prev_cur": self._relative_motions(R, p, nan44) if n else np.zeros((0, 4, 4)),
            "cov_rel": np.stack([e.cov_rel if e.cov_rel is not None else nan66 for e in est])
            if n
            else np.zeros((0, 6, 6)),
            "still": np.array([e.still for e in est], dtype=bool),
            "reset": np.array([e.reset for e in est], dtype=bool),
            "n_features": np.array([e.n_features for e in est], dtype=np.int64),
            "n_used": np.array([e.n_used for e in est], dtype=np.int64),
            "time_offset_s": np.array([e.time_offset_s for e in est]),
            "timing_names": np.array(names),
            "timings_ms": np.stack([timings[k] for k in names], axis=1) if n else np.zeros((0, len(names))),
        }

    def _relative_motions(self, R: np.ndarray, p: np.ndarray, nan44: np.ndarray) -> np.ndarray:
        """T_prev_cur (N, 4, 4) between consecutive written poses R (N, 3, 3), p (N, 3), where the
        filter gave one."""
        T = np.tile(np.eye(4), (len(R), 1, 1))
        T[:, :3, :3], T[:, :3, 3] = R, p
        out = np.stack([nan44] * len(R))
        for i, e in enumerate(self.estimates):
            if i > 0 and e.T_prev_cur is not None:
                out[i] = np.linalg.inv(T[i - 1]) @ T[i]
        return out


def load_states(path: Path | str) -> dict[str, np.ndarray]:
    """The `<stem>.vio.npz` side file of a written trajectory (pass the .tum or the .npz path)."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.stem + ".vio.npz")
    with np.load(path) as data:
        return {k: data[k] for k in data.files}
