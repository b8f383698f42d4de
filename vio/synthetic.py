"""A synthetic VIO scenario with exact ground truth: random landmarks on the walls of a room,
a smooth 3D trajectory, a consistent IMU (white noise and bias random walk at the
sensor.yaml densities) and the stereo feature tracks an ideal front end would produce.

It bypasses the images, so the filter can be checked alone: accuracy, NEES consistency,
observability (yaw), zero-velocity updates and online calibration. Features are
normalised coordinates with Gaussian pixel noise; tracks end when a landmark leaves the
view or reaches the maximum track length, and get a new id when seen again, as with KLT.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vio.camera import PinholeCamera, StereoRig
from vio.features import FrameFeatures
from vio.imu_buffer import ImuSamples
from vio.propagator import ImuNoise

# EuRoC's VI-Sensor: cam0/cam1 extrinsics in the IMU frame and intrinsics (MT9M034, 752x480).
EUROC_T_IMU_CAM0 = np.array(
    [
        [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
        [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
        [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
EUROC_T_IMU_CAM1 = np.array(
    [
        [0.0125552670891, -0.999755099723, 0.0182237714554, -0.0198435579556],
        [0.999598781151, 0.0130119051815, 0.0251588363115, 0.0453689425024],
        [-0.0253898008918, 0.0179005838253, 0.999517347078, 0.00786212447038],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
EUROC_K0 = np.array([[458.654, 0.0, 367.215], [0.0, 457.296, 248.375], [0.0, 0.0, 1.0]])
EUROC_K1 = np.array([[457.587, 0.0, 379.999], [0.0, 456.134, 255.238], [0.0, 0.0, 1.0]])
EUROC_NOISE = ImuNoise(1.6968e-04, 1.9393e-05, 2.0e-3, 3.0e-3)

# IMU axes in a level, east-facing world pose: EuRoC's IMU x points up and z (the cameras' optical axis)
# forward, so this is the "camera looking at the horizon" attitude.
R_WORLD_IMU_LEVEL = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


def euroc_rig() -> StereoRig:
    from vio.camera import invert_pose

    cam0 = PinholeCamera(EUROC_K0.copy(), np.zeros(4), 752, 480)
    cam1 = PinholeCamera(EUROC_K1.copy(), np.zeros(4), 752, 480)
    return StereoRig(
        cam0, cam1, EUROC_T_IMU_CAM0.copy(), invert_pose(EUROC_T_IMU_CAM1) @ EUROC_T_IMU_CAM0, 20.0
    )


@dataclass
class SyntheticConfig:
    duration_s: float = 20.0
    still_start_s: float = 0.0  # stand still this long before moving
    still_end_s: float = 0.0  # stand still this long at the end
    imu_rate_hz: float = 200.0
    camera_rate_hz: float = 20.0
    radius_m: float = 3.0  # horizontal size of the figure-eight path
    height_amplitude_m: float = 0.5
    period_s: float = 12.0  # one figure eight
    yaw_amplitude_rad: float = 1.0  # heading swings about the direction of the room centre
    tilt_amplitude_rad: float = 0.1
    room_half_size_m: float = 9.0
    room_height_m: float = 6.0
    n_landmarks: int = 4000
    max_features: int = 150
    max_track_length: int = 60
    pixel_sigma_px: float = 0.5
    noise: ImuNoise = field(default_factory=lambda: EUROC_NOISE)
    initial_gyro_bias_rad_s: tuple[float, float, float] = (0.002, -0.003, 0.001)
    initial_accel_bias_m_s2: tuple[float, float, float] = (0.02, -0.03, 0.04)
    gravity_m_s2: float = 9.81
    seed: int = 0


@dataclass
class Truth:
    t_ns: np.ndarray
    R_world_imu: np.ndarray  # (N, 3, 3)
    p_imu_in_world: np.ndarray
    v_imu_in_world: np.ndarray
    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray

    def at(self, t_ns: int) -> int:
        i = int(np.searchsorted(self.t_ns, t_ns))
        if i >= len(self.t_ns) or self.t_ns[i] != t_ns:
            raise KeyError(f"no ground truth at t_ns={t_ns}")
        return i


@dataclass
class SyntheticRun:
    config: SyntheticConfig
    rig: StereoRig
    imu: ImuSamples
    frames: list[FrameFeatures]
    truth_imu: Truth  # at the IMU sample times
    truth_frames: Truth  # at the frame times
    landmarks_world: np.ndarray


class _Motion:
    """The smooth reference motion: position and attitude as functions of time (s)."""

    def __init__(self, c: SyntheticConfig):
        self.c = c
        self.t_move = c.duration_s - c.still_start_s - c.still_end_s

    def _blend(self, t: np.ndarray) -> np.ndarray:
        """0 while still, 1 while moving, smooth (C3) ramps of 1.5 s in between."""
        c, ramp = self.c, 1.5
        up = np.clip((t - c.still_start_s) / ramp, 0.0, 1.0)
        down = np.clip((c.duration_s - c.still_end_s - t) / ramp, 0.0, 1.0)
        s = np.minimum(up, down)
        return s**4 * (35 - 84 * s + 70 * s**2 - 20 * s**3)

    def phase(self, t: np.ndarray) -> np.ndarray:
        # The phase advances only while moving: integral of blend, done in closed form by sampling.
        return 2 * np.pi * (t - self.c.still_start_s) / self.c.period_s

    def position(self, t: np.ndarray) -> np.ndarray:
        c = self.c
        b = self._blend(t)
        ph = self.phase(t)
        x = c.radius_m * np.sin(ph)
        y = 0.5 * c.radius_m * np.sin(2 * ph)
        z = 1.5 + c.height_amplitude_m * np.sin(1.5 * ph)
        x0, y0, z0 = 0.0, 0.0, 1.5
        return np.stack([x0 + b * (x - x0), y0 + b * (y - y0), z0 + b * (z - z0)], axis=-1)

    def rotation(self, t: np.ndarray) -> np.ndarray:
        c = self.c
        b = self._blend(t)
        ph = self.phase(t)
        yaw = 0.3 + b * c.yaw_amplitude_rad * np.sin(0.7 * ph)
        pitch = b * c.tilt_amplitude_rad * np.sin(1.3 * ph + 0.5)
        roll = b * c.tilt_amplitude_rad * np.cos(0.9 * ph)
        R_tilt = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=-1)).as_matrix()
        return R_tilt @ R_WORLD_IMU_LEVEL


def _kinematics(m: _Motion, t_s: np.ndarray, h: float = 1e-4):
    """Positions, velocities, accelerations, rotations and body rates at times t_s (central differences)."""
    p = m.position(t_s)
    v = (m.position(t_s + h) - m.position(t_s - h)) / (2 * h)
    a = (m.position(t_s + h) - 2 * p + m.position(t_s - h)) / (h * h)
    R = m.rotation(t_s)
    Rm, Rp = m.rotation(t_s - h), m.rotation(t_s + h)
    w = Rotation.from_matrix(np.transpose(Rm, (0, 2, 1)) @ Rp).as_rotvec() / (2 * h)  # body rate at t
    return p, v, a, R, w


def generate(config: SyntheticConfig | None = None) -> SyntheticRun:
    c = config or SyntheticConfig()
    rng = np.random.default_rng(c.seed)
    motion = _Motion(c)
    rig = euroc_rig()
    g_world = np.array([0.0, 0.0, -c.gravity_m_s2])
    t0_ns = 1_000_000_000_000

    # IMU at its rate, with bias random walks.
    n_imu = round(c.duration_s * c.imu_rate_hz) + 1
    dt = 1.0 / c.imu_rate_hz
    t_s = np.arange(n_imu) * dt
    p, v, a, R, w = _kinematics(motion, t_s)
    n = c.noise
    bg = np.asarray(c.initial_gyro_bias_rad_s) + np.cumsum(
        np.vstack([np.zeros(3), rng.normal(0, n.gyro_random_walk * np.sqrt(dt), (n_imu - 1, 3))]), axis=0
    )
    ba = np.asarray(c.initial_accel_bias_m_s2) + np.cumsum(
        np.vstack([np.zeros(3), rng.normal(0, n.accel_random_walk * np.sqrt(dt), (n_imu - 1, 3))]), axis=0
    )
    f_body = np.einsum("nji,nj->ni", R, a - g_world)
    gyro = w + bg + rng.normal(0, n.gyro_noise_density / np.sqrt(dt), (n_imu, 3))
    accel = f_body + ba + rng.normal(0, n.accel_noise_density / np.sqrt(dt), (n_imu, 3))
    t_imu_ns = t0_ns + np.round(t_s * 1e9).astype(np.int64)
    truth_imu = Truth(t_imu_ns, R, p, v, bg, ba)

    landmarks = _room_landmarks(c, rng)
    n_frames = int(np.floor(c.duration_s * c.camera_rate_hz)) + 1
    step = round(c.imu_rate_hz / c.camera_rate_hz)
    frame_idx = np.arange(0, n_imu, step)[:n_frames]
    frames = _features(c, rig, landmarks, truth_imu, frame_idx, rng)
    truth_frames = Truth(
        t_imu_ns[frame_idx], R[frame_idx], p[frame_idx], v[frame_idx], bg[frame_idx], ba[frame_idx]
    )
    return SyntheticRun(c, rig, ImuSamples(t_imu_ns, gyro, accel), frames, truth_imu, truth_frames, landmarks)


def _room_landmarks(c: SyntheticConfig, rng: np.random.Generator) -> np.ndarray:
    """Points on the four walls, the floor and the ceiling of a room centred on the path."""
    L, H = c.room_half_size_m, c.room_height_m
    k = c.n_landmarks
    u = rng.uniform(-L, L, k)
    h = rng.uniform(0, H, k)
    wall = rng.integers(0, 6, k)
    pts = np.empty((k, 3))
    pts[wall == 0] = np.stack([np.full((wall == 0).sum(), L), u[wall == 0], h[wall == 0]], 1)
    pts[wall == 1] = np.stack([np.full((wall == 1).sum(), -L), u[wall == 1], h[wall == 1]], 1)
    pts[wall == 2] = np.stack([u[wall == 2], np.full((wall == 2).sum(), L), h[wall == 2]], 1)
    pts[wall == 3] = np.stack([u[wall == 3], np.full((wall == 3).sum(), -L), h[wall == 3]], 1)
    v = rng.uniform(-L, L, k)
    pts[wall == 4] = np.stack([u[wall == 4], v[wall == 4], np.zeros((wall == 4).sum())], 1)
    pts[wall == 5] = np.stack([u[wall == 5], v[wall == 5], np.full((wall == 5).sum(), H)], 1)
    pts += rng.normal(0, 0.2, pts.shape)  # relief, so the walls are not perfect planes
    return pts


def _features(c, rig: StereoRig, landmarks, truth: Truth, frame_idx, rng) -> list[FrameFeatures]:
    T_ic0 = rig.T_imu_cam0
    R_10, t_10 = rig.R_cam1_cam0, rig.p_cam0_in_cam1
    sig0 = c.pixel_sigma_px / rig.cam0.focal_px
    sig1 = c.pixel_sigma_px / rig.cam1.focal_px
    track_id = np.full(len(landmarks), -1, dtype=np.int64)
    track_len = np.zeros(len(landmarks), dtype=np.int64)
    last_px = np.full((len(landmarks), 2), np.nan)
    next_id = 0
    frames = []
    for i in frame_idx:
        R_wi, p_wi = truth.R_world_imu[i], truth.p_imu_in_world[i]
        p_i = (landmarks - p_wi) @ R_wi  # R_wi^T (l - p)
        p_c0 = (p_i - T_ic0[:3, 3]) @ T_ic0[:3, :3]
        p_c1 = p_c0 @ R_10.T + t_10
        ok0 = (p_c0[:, 2] > 0.3) & (p_c0[:, 2] < 25.0)
        xy0 = p_c0[:, :2] / np.where(ok0, p_c0[:, 2], 1.0)[:, None]
        px0 = xy0 @ rig.cam0.K[:2, :2].T + rig.cam0.K[:2, 2]
        ok0 &= rig.cam0.inside(px0, 10)
        ok1 = p_c1[:, 2] > 0.3
        xy1 = p_c1[:, :2] / np.where(ok1, p_c1[:, 2], 1.0)[:, None]
        ok1 &= rig.cam1.inside(xy1 @ rig.cam1.K[:2, :2].T + rig.cam1.K[:2, 2], 10) & ok0
        # Tracks: keep visible ones (up to the maximum length), then fill with new landmarks.
        tracked = ok0 & (track_id >= 0) & (track_len < c.max_track_length)
        ended = (track_id >= 0) & ~tracked
        track_id[ended], track_len[ended] = -1, 0
        keep = np.where(tracked)[0]
        if len(keep) > c.max_features:
            keep = keep[: c.max_features]
            drop = np.setdiff1d(np.where(tracked)[0], keep)
            track_id[drop], track_len[drop] = -1, 0
        room = c.max_features - len(keep)
        fresh = np.where(ok0 & (track_id < 0))[0]
        if room > 0 and len(fresh):
            new = rng.choice(fresh, size=min(room, len(fresh)), replace=False)
            track_id[new] = np.arange(next_id, next_id + len(new))
            next_id += len(new)
            keep = np.concatenate([keep, new])
        n_tracked = int(tracked.sum())
        motion = np.linalg.norm(px0[keep] - last_px[keep], axis=1)
        motion = motion[np.isfinite(motion)]
        disparity = float(np.median(motion)) if len(motion) else float("nan")
        track_len[keep] += 1
        last_px[:] = np.nan
        last_px[keep] = px0[keep]
        m0 = xy0[keep] + rng.normal(0, sig0, (len(keep), 2))
        m1 = np.where(ok1[keep, None], xy1[keep] + rng.normal(0, sig1, (len(keep), 2)), np.nan)
        frames.append(FrameFeatures(int(truth.t_ns[i]), track_id[keep].copy(), m0, m1, disparity, n_tracked))
    return frames


# Prior sigmas used when a filter is started from the (perturbed) truth: tilt/yaw (rad),
# position (m), velocity (m/s), gyro bias (rad/s), accel bias (m/s^2).
TRUTH_START_SIGMAS = (0.005, 0.005, 0.005, 0.01, 0.02, 0.002, 0.02)


def truth_start(run: SyntheticRun, rng: np.random.Generator | None = None, sigmas=TRUTH_START_SIGMAS):
    """IMU state at the first frame drawn around the truth with covariance P0 (and P0 itself)."""
    from vio.state import BA, BG, POS, TH, VEL, ImuState, exp_so3

    s_roll, s_pitch, s_yaw, s_p, s_v, s_bg, s_ba = sigmas
    sig = np.r_[s_roll, s_pitch, s_yaw, [s_p] * 3, [s_v] * 3, [s_bg] * 3, [s_ba] * 3]
    P0 = np.diag(sig**2)
    dx = np.zeros(15) if rng is None else rng.normal(0, sig)
    tr, i = run.truth_frames, 0
    imu = ImuState(
        int(tr.t_ns[i]),
        exp_so3(dx[TH]) @ tr.R_world_imu[i],
        tr.p_imu_in_world[i] + dx[POS],
        tr.v_imu_in_world[i] + dx[VEL],
        tr.gyro_bias_rad_s[i] + dx[BG],
        tr.accel_bias_m_s2[i] + dx[BA],
    )
    return imu, P0


def feed(filter_, run: SyntheticRun, frames: list[FrameFeatures] | None = None):
    """Feed the run's IMU and frames to a StereoMsckf in time order; yields (estimate, truth index)."""
    imu = run.imu
    k = 0
    for fr in frames if frames is not None else run.frames:
        while k < len(imu) and imu.t_ns[k] <= fr.t_ns:
            filter_.feed_imu(int(imu.t_ns[k]), imu.gyro_rad_s[k], imu.accel_m_s2[k])
            k += 1
        if k < len(imu):
            filter_.feed_imu(int(imu.t_ns[k]), imu.gyro_rad_s[k], imu.accel_m_s2[k])
            k += 1
        est = filter_.feed_frame(fr)
        if est is not None:
            yield est, run.truth_frames.at(fr.t_ns)


def pose_error(est, truth: Truth, i: int) -> np.ndarray:
    """[dtheta_world, dp_world] with truth = Exp(dtheta) est, in the filter's error convention."""
    dtheta = Rotation.from_matrix(truth.R_world_imu[i] @ est.R_world_imu.T).as_rotvec()
    return np.concatenate([dtheta, truth.p_imu_in_world[i] - est.p_imu_in_world])
