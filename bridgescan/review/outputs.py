"""Reading a registration output folder back (registration.json, map.ply) for the review and the report."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightlog import FlightLog, LogError, Trajectory, import_open3d, read_tum

CLASS_COLORS = {"no_defect": (150, 150, 150), "crack": (230, 30, 60), "spalling": (255, 150, 0)}


@dataclass
class RegistrationOutputs:
    folder: Path
    summary: dict
    map_xyz: np.ndarray
    map_rgb: np.ndarray  # float 0..1
    map_class: np.ndarray
    map_views: np.ndarray
    log: FlightLog | None
    traj: Trajectory | None

    @property
    def defects(self) -> list[dict]:
        return self.summary.get("defects", [])

    @property
    def views(self) -> list[dict]:
        return self.summary.get("views", [])


def load_outputs(
    folder: Path | str, log_dir: Path | str | None = None, traj: Path | str | None = None
) -> RegistrationOutputs:
    folder = Path(folder)
    path = folder / "registration.json"
    if not path.is_file():
        raise LogError(path, "not a registration output folder (run `bridgescan register` first)")
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise LogError(path, f"not valid JSON: {exc}") from exc
    o3d = import_open3d()
    ply = folder / "map.ply"
    pc = o3d.t.io.read_point_cloud(str(ply))
    if "positions" not in pc.point:
        raise LogError(ply, "map has no points")
    xyz = pc.point.positions.numpy().astype(np.float64)
    rgb = pc.point.colors.numpy() if "colors" in pc.point else np.full((len(xyz), 3), 0.5)
    cls = pc.point["class"].numpy().reshape(-1) if "class" in pc.point else np.zeros(len(xyz), np.int32)
    views = pc.point["views"].numpy().reshape(-1) if "views" in pc.point else np.zeros(len(xyz), np.int32)
    log_dir = log_dir or summary.get("log")
    flight = FlightLog.open(log_dir) if log_dir and Path(log_dir).is_dir() else None
    trajectory = _world_trajectory(folder, summary, traj)
    return RegistrationOutputs(folder, summary, xyz, rgb, cls, views, flight, trajectory)


def _world_trajectory(folder: Path, summary: dict, traj: Path | str | None) -> Trajectory | None:
    """The trajectory in the map's world frame: the given one (or registration.json's) moved by the
    recorded T_world_vio, else trajectory_world.tum from the output folder."""
    traj = traj or summary.get("trajectory")
    if traj and Path(traj).is_file():
        t = read_tum(traj)
        align = summary.get("world_alignment") or {}
        T = np.asarray(align.get("T_world_vio", np.eye(4)), dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise LogError(folder / "registration.json", "world_alignment.T_world_vio is not a 4x4 matrix")
        return t if np.allclose(T, np.eye(4)) else Trajectory.from_matrices(t.t_ns, T @ t.matrices())
    world = folder / "trajectory_world.tum"
    return read_tum(world) if world.is_file() else None


def vio_sigma(traj_path: Path | str | None) -> tuple[np.ndarray, np.ndarray] | None:
    """(t_ns, position sigma m) from the VIO side file `<stem>.vio.npz` beside a TUM trajectory."""
    if not traj_path:
        return None
    p = Path(traj_path)
    side = p.with_name(p.stem + ".vio.npz")
    if not side.is_file():
        return None
    with np.load(side) as z:
        if "cov_pose_world" not in z or "t_ns" not in z:
            return None
        cov = z["cov_pose_world"]
        sigma = np.sqrt(np.clip(np.trace(cov[:, 3:6, 3:6], axis1=1, axis2=2), 0, None))
        return z["t_ns"].astype(np.int64), sigma
