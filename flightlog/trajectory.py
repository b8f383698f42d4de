"""Timestamped pose sequences and the TUM trajectory format.

A `Trajectory` holds `T_world_body` poses: position `p_world_body` (N, 3) in m
and orientation `q_world_body` (N, 4) as (w, x, y, z). TUM files store
`t[s] tx ty tz qx qy qz qw`; times are kept as int64 nanoseconds inside.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from flightlog.errors import LogError


@dataclass
class Trajectory:
    t_ns: np.ndarray  # (N,) int64
    p_world_body: np.ndarray  # (N, 3) m
    q_world_body: np.ndarray  # (N, 4) w, x, y, z

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64).reshape(-1)
        self.p_world_body = np.asarray(self.p_world_body, dtype=np.float64).reshape(-1, 3)
        self.q_world_body = np.asarray(self.q_world_body, dtype=np.float64).reshape(-1, 4)
        n = len(self.t_ns)
        if len(self.p_world_body) != n or len(self.q_world_body) != n:
            raise ValueError("t_ns, p_world_body and q_world_body must have the same length")

    def __len__(self) -> int:
        return len(self.t_ns)

    @classmethod
    def from_rotations(cls, t_ns: np.ndarray, p_world_body: np.ndarray, R_world_body: Rotation) -> Trajectory:
        q_xyzw = R_world_body.as_quat()
        return cls(t_ns, p_world_body, np.roll(q_xyzw.reshape(-1, 4), 1, axis=1))

    @classmethod
    def from_matrices(cls, t_ns: np.ndarray, T_world_body: np.ndarray) -> Trajectory:
        T = np.asarray(T_world_body).reshape(-1, 4, 4)
        return cls.from_rotations(t_ns, T[:, :3, 3], Rotation.from_matrix(T[:, :3, :3]))

    @property
    def rotations(self) -> Rotation:
        """Orientations R_world_body as one scipy Rotation."""
        return Rotation.from_quat(self.q_world_body, scalar_first=True)

    def matrices(self) -> np.ndarray:
        """Poses T_world_body as (N, 4, 4)."""
        T = np.tile(np.eye(4), (len(self), 1, 1))
        T[:, :3, :3] = self.rotations.as_matrix()
        T[:, :3, 3] = self.p_world_body
        return T

    @property
    def t_s(self) -> np.ndarray:
        return self.t_ns.astype(np.float64) * 1e-9

    def path_length_m(self) -> float:
        return (
            float(np.linalg.norm(np.diff(self.p_world_body, axis=0), axis=1).sum()) if len(self) > 1 else 0.0
        )

    def interpolate(self, t_ns: np.ndarray) -> Trajectory:
        """Poses at `t_ns` (linear in position, slerp in rotation); times must lie within the span."""
        t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        if len(self) < 2:
            raise ValueError("interpolation needs at least two poses")
        if t_ns.min() < self.t_ns[0] or t_ns.max() > self.t_ns[-1]:
            raise ValueError("interpolation times outside the trajectory span")
        t0 = self.t_ns[0]
        ts = (self.t_ns - t0).astype(np.float64)
        tq = (t_ns - t0).astype(np.float64)
        p = np.stack([np.interp(tq, ts, self.p_world_body[:, i]) for i in range(3)], axis=1)
        rot = Slerp(ts, self.rotations)(tq)
        return Trajectory.from_rotations(t_ns, p, rot)

    def slice_time(self, t0_ns: int, t1_ns: int) -> Trajectory:
        keep = (self.t_ns >= t0_ns) & (self.t_ns <= t1_ns)
        return Trajectory(self.t_ns[keep], self.p_world_body[keep], self.q_world_body[keep])

    def to_evo(self):
        """An evo PoseTrajectory3D (evo uses w, x, y, z quaternions and seconds)."""
        from evo.core.trajectory import PoseTrajectory3D

        return PoseTrajectory3D(
            positions_xyz=self.p_world_body.copy(),
            orientations_quat_wxyz=self.q_world_body.copy(),
            timestamps=self.t_s,
        )


def write_tum(path: Path | str, traj: Trajectory) -> None:
    """Write `t tx ty tz qx qy qz qw` lines (seconds with ns precision)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as f:
        f.write("# timestamp[s] tx ty tz qx qy qz qw\n")
        for t, p, q in zip(traj.t_ns, traj.p_world_body, traj.q_world_body, strict=True):
            sec, nsec = divmod(int(t), 1_000_000_000)
            f.write(
                f"{sec}.{nsec:09d} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} "
                f"{q[1]:.9f} {q[2]:.9f} {q[3]:.9f} {q[0]:.9f}\n"
            )


def _parse_seconds_to_ns(text: str) -> int:
    """Exact ns from a decimal seconds string (avoids float rounding of 1e18-scale values)."""
    if "e" in text.lower():
        return round(float(text) * 1e9)
    whole, _, frac = text.partition(".")
    frac = (frac + "000000000")[:9]
    sign = -1 if whole.startswith("-") else 1
    return int(whole) * 1_000_000_000 + sign * int(frac)


def read_tum(path: Path | str) -> Trajectory:
    """Read a TUM trajectory; comment lines start with '#'. Errors name the file and line."""
    path = Path(path)
    if not path.is_file():
        raise LogError(path, "trajectory file not found")
    t, p, q = [], [], []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise LogError(
                path, f"line {lineno}: expected 8 values (t tx ty tz qx qy qz qw), got {len(parts)}"
            )
        try:
            vals = [float(v) for v in parts[1:]]
            t_ns = _parse_seconds_to_ns(parts[0])
        except ValueError as exc:
            raise LogError(path, f"line {lineno}: not a number ({exc})") from exc
        if not np.all(np.isfinite(vals)):
            raise LogError(path, f"line {lineno}: non-finite value")
        t.append(t_ns)
        p.append(vals[0:3])
        q.append([vals[6], vals[3], vals[4], vals[5]])
    if not t:
        raise LogError(path, "no poses in trajectory file")
    q_arr = np.asarray(q)
    norms = np.linalg.norm(q_arr, axis=1)
    if np.any(norms < 1e-6):
        raise LogError(path, f"line with zero quaternion (pose {int(np.argmin(norms))})")
    return Trajectory(np.asarray(t, dtype=np.int64), np.asarray(p), q_arr / norms[:, None])
