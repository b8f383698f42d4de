"""Simulated inspection scans for registration tests and benchmarks: the sensor head flies a
lawn-mower pattern in front of one vertical face of the simulated bridge (sim/), facing it, and
the stereo pair, ground-truth depth and labels, poses and defects are written as a flight log."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from flightlog import FlightLogWriter, ImuCalibration, Trajectory, write_tum


@dataclass
class FaceScan:
    """A rectangle on a vertical face: centre (world), outward normal, width along the face, height."""

    centre_world: tuple[float, float, float]
    normal_world: tuple[float, float, float]
    width_m: float
    height_m: float
    standoff_m: float = 1.5
    step_m: float = 0.25  # between frames along a row
    row_step_m: float = 0.7
    rate_hz: float = 20.0


def scan_poses(scan: FaceScan) -> np.ndarray:
    """(N, 4, 4) T_world_head of the lawn-mower pattern (head FLU: x towards the face, z up)."""
    n = np.asarray(scan.normal_world, float)
    n /= np.linalg.norm(n)
    along = np.cross([0.0, 0.0, 1.0], n)
    along /= np.linalg.norm(along)
    R = Rotation.from_euler("z", np.arctan2(-n[1], -n[0])).as_matrix()
    rows = np.arange(-scan.height_m / 2, scan.height_m / 2 + 1e-9, scan.row_step_m)
    cols = np.arange(-scan.width_m / 2, scan.width_m / 2 + 1e-9, scan.step_m)
    out = []
    for k, z in enumerate(rows):
        for s in cols if k % 2 == 0 else cols[::-1]:
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = np.asarray(scan.centre_world) + scan.standoff_m * n + s * along + [0.0, 0.0, z]
            out.append(T)
    return np.asarray(out)


def write_scan_log(world, scan: FaceScan, out: Path, seed: int = 0, progress=None) -> tuple[Path, Path]:
    """Render the scan into the flight log `out`; returns (log folder, TUM ground-truth trajectory)."""
    from sim.sensors.renderer import StereoRenderer

    out = Path(out)
    renderer = StereoRenderer(world, seed=seed, threads=2)
    anchor = world.config.anchor
    meta = {
        "simulator": "bench/registration_scans",
        "seed": seed,
        "world": world.config.name,
        "anchor": {"lat_deg": anchor.lat_deg, "lon_deg": anchor.lon_deg, "alt_m": anchor.alt_m},
    }
    poses = scan_poses(scan)
    t0 = 1_700_000_000_000_000_000
    dt = round(1e9 / scan.rate_hz)
    t_ns = t0 + dt * np.arange(len(poses), dtype=np.int64)
    try:
        with FlightLogWriter(out, renderer.calibrations, ImuCalibration(), meta) as w:
            for t, T in zip(t_ns, poses, strict=True):
                views = renderer.render(T)
                w.write_frame(
                    int(t),
                    {c: v.image for c, v in views.items()},
                    {c: v.depth_m for c, v in views.items()},
                    {c: v.labels for c, v in views.items()},
                )
                q = Rotation.from_matrix(T[:3, :3]).as_quat(scalar_first=True)
                w.write_groundtruth(int(t), T[:3, 3], q, np.zeros(3), np.zeros(3), np.zeros(3))
                w.write_imu(int(t), np.zeros(3), np.array([0.0, 0.0, 9.81]))
                if progress is not None:
                    progress()
            w.write_defects(world.defects_truth())
    finally:
        renderer.close()
    traj = Trajectory.from_matrices(t_ns, poses)
    tum = out / "groundtruth.tum"
    write_tum(tum, traj)
    return out, tum
