"""Synthetic inspection pose graphs for testing and benchmarking the back end.

A ground-truth flight scans two piers in layers (the camera facing each face), flies
between them and returns along the deck; VIO-like drift is added (random walk in
rotation and translation per travelled metre, tiny in roll and pitch, which gravity
makes observable); loop measurements are true relative poses between key frames that
view the same surface, with PnP-like noise; wrong loops (perceptual aliasing) claim
the relative pose of a different place.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from flightlog import Trajectory
from slam.poses import poses_from_trajectory
from slam.verification import LoopMeasurement


@dataclass
class SyntheticFlightConfig:
    pier_centres_m: tuple[tuple[float, float], ...] = ((0.0, 0.0), (18.0, 0.0))
    pier_half_size_m: tuple[float, float] = (1.5, 0.8)
    standoff_m: float = 3.0
    layer_heights_m: tuple[float, ...] = (1.5, 3.0, 4.5)
    deck_height_m: float = 7.0
    speed_m_s: float = 1.0
    rate_hz: float = 20.0
    keyframe_spacing_m: float = 0.5
    # VIO-like drift per sqrt(travelled metre)
    drift_yaw_per_sqrt_m: float = 0.006
    drift_tilt_per_sqrt_m: float = 0.0005
    drift_translation_per_sqrt_m: float = 0.04
    # loop measurement noise (PnP-like)
    loop_sigma_rotation_rad: float = 0.004
    loop_sigma_translation_m: float = 0.02
    # two key frames see the same surface when within these of each other
    loop_max_distance_m: float = 1.6
    loop_max_angle_rad: float = 0.5
    loop_min_separation_keyframes: int = 20
    loop_stride: int = 2  # keep every n-th true loop (a real front end does not find all)
    seed: int = 0


@dataclass
class SyntheticFlight:
    groundtruth: Trajectory  # full rate
    vio: Trajectory  # full rate, drifting
    keyframe_index: np.ndarray  # indices of key frames into the full-rate trajectories
    true_loops: list[LoopMeasurement]
    cfg: SyntheticFlightConfig = field(default_factory=SyntheticFlightConfig)

    @property
    def keyframe_t_ns(self) -> np.ndarray:
        return self.groundtruth.t_ns[self.keyframe_index]


def _waypoints(cfg: SyntheticFlightConfig, revisit: bool) -> list[tuple[np.ndarray, float]]:
    """(position, yaw) corners of the flight; the camera (body x) looks at the pier face."""
    pts: list[tuple[np.ndarray, float]] = []
    hx, hy = cfg.pier_half_size_m
    d = cfg.standoff_m
    start = np.array([cfg.pier_centres_m[0][0] - hx - d - 4.0, cfg.pier_centres_m[0][1], 1.0])
    pts.append((start, 0.0))
    for c in cfg.pier_centres_m if revisit else cfg.pier_centres_m[:1]:
        cx, cy = c
        corners = [  # counter-clockwise around the pier, facing inward
            (np.array([cx - hx - d, cy - hy - d]), 0.0),
            (np.array([cx + hx + d, cy - hy - d]), np.pi / 2),
            (np.array([cx + hx + d, cy + hy + d]), np.pi),
            (np.array([cx - hx - d, cy + hy + d]), -np.pi / 2),
        ]
        layers = cfg.layer_heights_m if revisit else cfg.layer_heights_m[:1]
        for z in layers:
            for xy, yaw in corners:
                pts.append((np.array([xy[0], xy[1], z]), yaw))
            if revisit:
                pts.append((np.array([corners[0][0][0], corners[0][0][1], z]), 0.0))
    if revisit:
        # deck pass back to the first pier, then its first layer once more
        last = pts[-1][0]
        pts.append((np.array([last[0], last[1], cfg.deck_height_m - 1.5]), np.pi))
        c0 = cfg.pier_centres_m[0]
        pts.append((np.array([c0[0] - hx - d, c0[1] - hy - d, cfg.deck_height_m - 1.5]), np.pi))
        pts.append((np.array([c0[0] - hx - d, c0[1] - hy - d, cfg.layer_heights_m[0]]), 0.0))
        pts.append((np.array([c0[0] + hx + d, c0[1] - hy - d, cfg.layer_heights_m[0]]), np.pi / 2))
    else:
        # a straight survey away from everything: no place is seen twice
        last = pts[-1][0]
        for k in range(1, 4):
            pts.append((last + np.array([15.0 * k, 0.0, 0.0]), 0.0))
    return pts


def _sample_path(cfg: SyntheticFlightConfig, revisit: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    step_m = cfg.speed_m_s / cfg.rate_hz
    pos, yaw = [], []
    wps = _waypoints(cfg, revisit)
    for (p0, y0), (p1, y1) in itertools.pairwise(wps):
        n = max(int(np.ceil(np.linalg.norm(p1 - p0) / step_m)), 1)
        dy = (y1 - y0 + np.pi) % (2 * np.pi) - np.pi
        for s in np.arange(n) / n:
            pos.append(p0 + s * (p1 - p0))
            yaw.append(y0 + s * dy)
    pos.append(wps[-1][0])
    yaw.append(wps[-1][1])
    t_ns = 1_767_225_600_000_000_000 + (np.arange(len(pos)) * (1e9 / cfg.rate_hz)).astype(np.int64)
    return t_ns, np.asarray(pos), np.asarray(yaw)


def add_vio_drift(
    gt: list[gtsam.Pose3], cfg: SyntheticFlightConfig, rng: np.random.Generator
) -> list[gtsam.Pose3]:
    out = [gt[0]]
    for a, b in itertools.pairwise(gt):
        step = a.between(b)
        d = float(np.linalg.norm(step.translation())) + 1e-3
        xi = np.concatenate(
            [
                rng.normal(0, cfg.drift_tilt_per_sqrt_m * np.sqrt(d), 2),
                rng.normal(0, cfg.drift_yaw_per_sqrt_m * np.sqrt(d), 1),
                rng.normal(0, cfg.drift_translation_per_sqrt_m * np.sqrt(d), 3),
            ]
        )
        out.append(out[-1].compose(step).compose(gtsam.Pose3.Expmap(xi)))
    return out


def true_loop_pairs(
    T_world_kf: list[gtsam.Pose3], cfg: SyntheticFlightConfig, all_pairs: bool = False
) -> list[tuple[int, int]]:
    """(old, query) key-frame pairs whose cameras (body x axes) view the same surface: the closest
    old view per query key frame, or every such pair with `all_pairs`."""
    p = np.array([T.translation() for T in T_world_kf])
    axis = np.array([T.rotation().matrix()[:, 0] for T in T_world_kf])
    pairs = []
    for i in range(len(p)):
        j = np.arange(0, max(i - cfg.loop_min_separation_keyframes, 0))
        if len(j) == 0:
            continue
        dist = np.linalg.norm(p[j] - p[i], axis=1)
        ok = (dist < cfg.loop_max_distance_m) & (axis[j] @ axis[i] > np.cos(cfg.loop_max_angle_rad))
        if all_pairs:
            pairs.extend((int(jj), i) for jj in j[ok])
        elif ok.any():
            pairs.append((int(j[ok][np.argmin(dist[ok])]), i))  # the closest view, as a front end finds
    return pairs


def make_flight(cfg: SyntheticFlightConfig | None = None, revisit: bool = True) -> SyntheticFlight:
    cfg = cfg or SyntheticFlightConfig()
    rng = np.random.default_rng(cfg.seed)
    t_ns, pos, yaw = _sample_path(cfg, revisit)
    R = Rotation.from_euler("z", yaw[:, None])
    gt = Trajectory.from_rotations(t_ns, pos, R)
    gt_poses = poses_from_trajectory(gt)
    vio_poses = add_vio_drift(gt_poses, cfg, rng)
    vio = Trajectory.from_matrices(t_ns, np.stack([P.matrix() for P in vio_poses]))
    # key frames by travelled distance
    kf, acc = [0], 0.0
    for k in range(1, len(pos)):
        acc += float(np.linalg.norm(pos[k] - pos[k - 1]))
        if acc >= cfg.keyframe_spacing_m:
            kf.append(k)
            acc = 0.0
    kf_idx = np.asarray(kf)
    T_kf = [gt_poses[k] for k in kf_idx]
    loops = []
    sigmas = np.array([cfg.loop_sigma_rotation_rad] * 3 + [cfg.loop_sigma_translation_m] * 3)
    for n, (j, i) in enumerate(true_loop_pairs(T_kf, cfg)):
        if n % cfg.loop_stride:
            continue
        z = T_kf[j].between(T_kf[i]).compose(gtsam.Pose3.Expmap(rng.normal(0, sigmas)))
        loops.append(LoopMeasurement(j, i, z, np.diag(sigmas**2), 100, 0.8, 1.0))
    return SyntheticFlight(gt, vio, kf_idx, loops, cfg)


def wrong_loops(flight: SyntheticFlight, fraction: float, seed: int = 1) -> list[LoopMeasurement]:
    """Perceptual aliasing: `fraction` x (true loops) wrong loops, each claiming the query sees the
    old key frame although it sees another place (a random key frame at least 5 m away)."""
    rng = np.random.default_rng(seed)
    T_kf = [gtsam.Pose3(flight.groundtruth.matrices()[k]) for k in flight.keyframe_index]
    p = np.array([T.translation() for T in T_kf])
    n_wrong = round(fraction * len(flight.true_loops) / max(1.0 - fraction, 1e-9))
    sep = flight.cfg.loop_min_separation_keyframes
    out: list[LoopMeasurement] = []
    sigmas = np.array([flight.cfg.loop_sigma_rotation_rad] * 3 + [flight.cfg.loop_sigma_translation_m] * 3)
    while len(out) < n_wrong:
        i = int(rng.integers(sep + 1, len(T_kf)))
        j = int(rng.integers(0, i - sep))
        far = np.flatnonzero(np.linalg.norm(p - p[j], axis=1) > 5.0)
        if len(far) == 0:
            continue
        jp = int(rng.choice(far))
        # the measured relative pose is that of the place really seen (j'), attributed to j
        z = T_kf[jp].between(T_kf[i]) if np.linalg.norm(p[jp] - p[i]) < 3.0 else _plausible(rng)
        out.append(LoopMeasurement(j, i, z, np.diag(sigmas**2), 60, 0.5, 1.0))
    return out


def _plausible(rng: np.random.Generator) -> gtsam.Pose3:
    """A relative pose like a real loop's: up to 2 m apart, up to 30 deg of yaw."""
    t = rng.uniform(-2.0, 2.0, 3)
    return gtsam.Pose3(gtsam.Rot3.Yaw(float(rng.uniform(-0.5, 0.5))), t)
