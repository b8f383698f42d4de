"""World-frame alignment: `T_world_vio` from the autopilot's telemetry.

The VIO's frame is gravity-aligned at the start pose with an arbitrary yaw (vio/initializer.py);
the world is local ENU at the mission home. The autopilot reports where the vehicle is (GPS/EKF:
lat/lon/alt, or local ENU x/y/z) and its attitude; moved by the lever arm from the vehicle's centre
to the sensor head's IMU (meta.yaml `head.pivot_in_body_m`, vehicle FLU), these are positions of the
trajectory's body in the world. `estimate_alignment` fits T_world_vio to them (4 degrees of
freedom, yaw and translation, since both frames share gravity; or 6), robustly (RANSAC on minimal
sets, then Huber-weighted least squares), with a covariance that accounts for the GPS error being
correlated in time. Without usable telemetry (a real EuRoC log) the world stays the VIO frame and
nothing is georeferenced; `WorldAlignment.note` says so.

Telemetry columns (flightlog.TelemetryRecord): `lat_deg, lon_deg, alt_amsl_m` (the autopilot's
estimate, as MAVLink GLOBAL_POSITION_INT), `x_enu_m, y_enu_m, z_enu_m` (local ENU; in simulated
logs written by the simulator these are its ground truth), `roll_rad, pitch_rad` (nose up),
`yaw_enu_rad`, `gps_fix_type`, `satellites`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from flightlog import FlightLog, LogError, Trajectory
from registration.config import AlignConfig

log = logging.getLogger(__name__)


@dataclass
class WorldAlignment:
    """T_world_vio and how well it is known. `georeferenced`: the world is ENU at the mission home."""

    T_world_vio: np.ndarray
    source: str  # "telemetry", "trajectory" (already world) or "vio" (fallback: world = VIO frame)
    georeferenced: bool
    dof: int = 0
    cov: np.ndarray | None = None  # 4-DoF: (yaw, tx, ty, tz); 6-DoF: (rotation vector, t); rad, m
    n_samples: int = 0
    n_inliers: int = 0
    rms_m: float | None = None  # residual RMS of the inliers (GPS error + trajectory drift)
    yaw_source: str | None = None  # "positions" or "attitude"
    lever_arm_m: tuple[float, float, float] | None = None
    note: str = ""
    residuals_m: np.ndarray | None = field(default=None, repr=False)  # (n, 3) of the used samples
    t_ns: np.ndarray | None = field(default=None, repr=False)

    @property
    def sigma_yaw_rad(self) -> float | None:
        if self.cov is None:
            return None
        return float(np.sqrt(self.cov[0, 0])) if self.dof == 4 else float(np.sqrt(self.cov[2, 2]))

    @property
    def sigma_xyz_m(self) -> tuple[float, float, float] | None:
        if self.cov is None:
            return None
        d = np.sqrt(np.diag(self.cov))
        return tuple(float(x) for x in (d[1:4] if self.dof == 4 else d[3:6]))

    def apply(self, traj: Trajectory) -> Trajectory:
        """The trajectory in the world frame: T_world_body = T_world_vio @ T_vio_body."""
        if np.allclose(self.T_world_vio, np.eye(4)):
            return traj
        return Trajectory.from_matrices(traj.t_ns, self.T_world_vio @ traj.matrices())

    def to_dict(self) -> dict:
        yaw = float(np.arctan2(self.T_world_vio[1, 0], self.T_world_vio[0, 0]))
        return {
            "source": self.source,
            "georeferenced": self.georeferenced,
            "dof": self.dof,
            "T_world_vio": np.asarray(self.T_world_vio).round(9).tolist(),
            "yaw_rad": yaw,
            "translation_m": [float(x) for x in self.T_world_vio[:3, 3]],
            "cov": None if self.cov is None else np.asarray(self.cov).tolist(),
            "sigma_yaw_rad": self.sigma_yaw_rad,
            "sigma_xyz_m": self.sigma_xyz_m,
            "n_samples": self.n_samples,
            "n_inliers": self.n_inliers,
            "rms_m": self.rms_m,
            "yaw_source": self.yaw_source,
            "lever_arm_m": None if self.lever_arm_m is None else list(self.lever_arm_m),
            "note": self.note,
        }


def identity(source: str, georeferenced: bool, note: str) -> WorldAlignment:
    return WorldAlignment(np.eye(4), source, georeferenced, note=note)


# ------------------------------------------------------------------ telemetry
@dataclass
class HeadFixes:
    """Telemetry samples turned into positions (and headings) of the head IMU in the world."""

    t_ns: np.ndarray  # (n,)
    p_world: np.ndarray  # (n, 3)
    yaw_world_rad: np.ndarray | None  # (n,) head heading (vehicle yaw + gimbal yaw), if logged
    stream: str
    position: str  # "geodetic" or "local"
    lever_arm_m: tuple[float, float, float]
    rejected: int  # samples without a good fix or with non-finite values
    fix_type: np.ndarray | None = None  # (n,) MAVLink GPS_FIX_TYPE of each sample (NaN: not logged)


def _lever_arm(flight: FlightLog, cfg: AlignConfig) -> tuple[tuple[float, float, float], str]:
    if cfg.lever_arm_m is not None:
        return tuple(map(float, cfg.lever_arm_m)), "config"
    head = flight.meta.get("head") if isinstance(flight.meta, dict) else None
    arm = head.get("pivot_in_body_m") if isinstance(head, dict) else None
    if arm is None:
        return (0.0, 0.0, 0.0), "none (meta.yaml has no head.pivot_in_body_m)"
    try:
        vals = tuple(float(v) for v in arm)
    except (TypeError, ValueError) as exc:
        raise LogError(flight.root / "meta.yaml", f"head.pivot_in_body_m is not numeric: {arm!r}") from exc
    if len(vals) != 3 or not np.all(np.isfinite(vals)):
        raise LogError(flight.root / "meta.yaml", f"head.pivot_in_body_m must be 3 finite numbers: {arm!r}")
    return vals, "meta.yaml"


def _column(tel: dict, name: str, n: int) -> np.ndarray:
    v = tel.get(name)
    if v is None:
        return np.full(n, np.nan)
    try:
        return np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        return np.full(n, np.nan)


def head_fixes(flight: FlightLog, cfg: AlignConfig, anchor=None) -> HeadFixes | None:
    """Good-fix telemetry samples as head-IMU positions in the world; None if the log has none."""
    for stream in cfg.streams:
        tel = flight.table(stream)
        if tel and len(tel.get("timestamp", [])):
            break
    else:
        return None
    path = flight.mav0 / stream / "data.csv"
    t = np.asarray(tel["timestamp"], dtype=np.int64)
    n = len(t)
    lat, lon, alt = (_column(tel, c, n) for c in ("lat_deg", "lon_deg", "alt_amsl_m"))
    local = np.stack([_column(tel, c, n) for c in ("x_enu_m", "y_enu_m", "z_enu_m")], axis=1)
    geodetic_ok = anchor is not None and np.isfinite(lat).any()
    use = cfg.position if cfg.position != "auto" else ("geodetic" if geodetic_ok else "local")
    if use == "geodetic":
        if anchor is None:
            raise LogError(path, "geodetic telemetry positions need a geodetic anchor (meta.yaml or mission)")
        p = anchor.to_world(lat, lon, alt)
    else:
        p = local
    fix = _column(tel, "gps_fix_type", n)
    sats = _column(tel, "satellites", n)
    roll, pitch, yaw = (_column(tel, c, n) for c in ("roll_rad", "pitch_rad", "yaw_enu_rad"))
    att_ok = np.isfinite(roll) & np.isfinite(pitch) & np.isfinite(yaw)
    good = (
        np.all(np.isfinite(p), axis=1)
        & (np.nan_to_num(fix, nan=-1) >= cfg.min_fix_type)
        & (np.nan_to_num(sats, nan=-1) >= cfg.min_satellites)
    )
    arm, arm_src = _lever_arm(flight, cfg)
    if any(arm) and not att_ok[good].all():
        good &= att_ok  # the lever arm needs the attitude
    if arm_src.startswith("none"):
        log.warning("%s: lever arm %s; telemetry positions used as the head's", flight.root, arm_src)
    idx = np.nonzero(good)[0]
    R_world_vehicle = (
        Rotation.from_euler("ZYX", np.stack([yaw[idx], -pitch[idx], roll[idx]], axis=1))
        if len(idx) and att_ok[idx].all()
        else None
    )
    p_head = p[idx].copy()
    if R_world_vehicle is not None:
        p_head += R_world_vehicle.apply(np.asarray(arm))
    head_yaw = None
    gim = flight.table("gimbal0")
    if R_world_vehicle is not None and gim and len(gim.get("timestamp", [])) >= 2 and "yaw" in gim:
        gt = np.asarray(gim["timestamp"], np.int64)
        gyaw = np.unwrap(np.asarray(gim["yaw"], np.float64))
        inside = (t[idx] >= gt[0]) & (t[idx] <= gt[-1])
        head_yaw = np.full(len(idx), np.nan)
        head_yaw[inside] = yaw[idx][inside] + np.interp(t[idx][inside], gt, gyaw)
    return HeadFixes(t[idx], p_head, head_yaw, stream, use, arm, int(n - len(idx)), fix[idx])


# -------------------------------------------------------------------- fitting
def _yaw_matrix(yaw: float) -> np.ndarray:
    return Rotation.from_euler("z", yaw).as_matrix()


def _fit(q: np.ndarray, p: np.ndarray, w: np.ndarray, dof: int, yaw: float | None = None):
    """Weighted least squares p ~ R q + t. 4-DoF: closed-form yaw (or the given one); 6-DoF: Kabsch
    (scipy align_vectors)."""
    w = w / w.sum()
    qc, pc = (w[:, None] * q).sum(0), (w[:, None] * p).sum(0)
    a, b = q - qc, p - pc
    if dof == 4:
        if yaw is None:
            s = np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
            c = np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
            yaw = float(np.arctan2(s, c))
        R = _yaw_matrix(yaw)
    else:
        R = Rotation.align_vectors(b, a, weights=w)[0].as_matrix()
    return R, pc - R @ qc


def _residuals(q, p, R, t) -> np.ndarray:
    return p - (q @ R.T + t)


def effective_samples(r: np.ndarray) -> float:
    """Effective number of independent samples of a time series of residuals (AR(1) estimate)."""
    n = len(r)
    if n < 4:
        return float(n)
    effs = []
    for k in range(r.shape[1]):
        x = r[:, k] - r[:, k].mean()
        den = float(x @ x)
        rho = float(x[:-1] @ x[1:]) / den if den > 0 else 0.0
        rho = min(max(rho, 0.0), 0.999)
        effs.append(n * (1 - rho) / (1 + rho))
    return float(np.clip(min(effs), 2.0, n))


def _covariance(q, p, R, t, w, dof: int, fixed_yaw_sigma: float | None, bias_sigma_m=None) -> np.ndarray:
    """Gauss-Newton covariance of (yaw, t) or (rotvec, t), residual variance per axis, inflated by
    n / n_eff (GPS errors wander: neighbouring samples are not independent), plus the variance of a
    constant position bias (`bias_sigma_m`, default the residual variance) on the translation."""
    r = _residuals(q, p, R, t)
    var = np.maximum(np.average(r**2, axis=0, weights=w), 1e-8)
    Rq = q @ R.T
    n = len(q)
    if dof == 4:
        J = np.zeros((n, 3, 4))
        J[:, 0, 0], J[:, 1, 0] = -Rq[:, 1], Rq[:, 0]  # d(Rz q)/dyaw
        J[:, :, 1:] = np.eye(3)
    else:
        J = np.zeros((n, 3, 6))
        skew = np.zeros((n, 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -Rq[:, 2], Rq[:, 1], -Rq[:, 0]
        skew -= skew.transpose(0, 2, 1)
        J[:, :, :3] = -skew  # d(Exp(d) R q)/dd = -[Rq]x
        J[:, :, 3:] = np.eye(3)
    Wj = J * (w[:, None, None] / var[None, :, None])
    H = np.einsum("nij,nik->jk", Wj, J)
    if fixed_yaw_sigma is not None and dof == 4:
        H[0, 0] += 1.0 / fixed_yaw_sigma**2  # the yaw came from the attitude, with its own sigma
    cov = np.linalg.pinv(H) * (n / effective_samples(r))
    bias_var = var if bias_sigma_m is None else np.asarray(bias_sigma_m, float) ** 2
    k = 1 if dof == 4 else 3
    cov[k : k + 3, k : k + 3] += np.diag(bias_var)
    return cov


def _ransac(q, p, cfg: AlignConfig) -> np.ndarray:
    """Inlier mask of the best minimal-set hypothesis (2 samples for 4-DoF, 3 for 6-DoF)."""
    n = len(q)
    k = 2 if cfg.dof == 4 else 3
    rng = np.random.default_rng(cfg.seed)
    best = np.ones(n, bool)
    best_count = -1
    for _ in range(cfg.ransac_iterations):
        pick = rng.choice(n, k, replace=False)
        spread = np.linalg.norm(q[pick] - q[pick].mean(0), axis=1).max()
        if spread < 0.5:  # too close together to fix a rotation
            continue
        R, t = _fit(q[pick], p[pick], np.ones(k), cfg.dof)
        inl = np.linalg.norm(_residuals(q, p, R, t), axis=1) <= cfg.ransac_threshold_m
        if inl.sum() > best_count:
            best, best_count = inl, int(inl.sum())
    return best


def _inliers(q, p, R, t, inliers, cfg: AlignConfig) -> np.ndarray:
    """Samples within `outlier_sigmas` robust sigmas (per axis, from the median residual of the current
    inliers: the median norm of 3-D Gaussian errors is 1.54 sigma) or the RANSAC threshold."""
    r = np.linalg.norm(_residuals(q, p, R, t), axis=1)
    sigma = float(np.median(r[inliers])) / 1.538
    return r <= max(cfg.ransac_threshold_m, cfg.outlier_sigmas * sigma)


def _attitude_yaw(fixes: HeadFixes, traj: Trajectory, bias_sigma_rad: float) -> tuple[float, float] | None:
    """(yaw of the world from the VIO frame, its sigma) from the logged heading of the head (vehicle
    yaw + gimbal yaw) against the trajectory's heading, or None when the log has no heading. The
    sigma includes a heading bias (compass, EKF) that the scatter cannot show."""
    if fixes.yaw_world_rad is None:
        return None
    ok = np.isfinite(fixes.yaw_world_rad) & (fixes.t_ns >= traj.t_ns[0]) & (fixes.t_ns <= traj.t_ns[-1])
    if ok.sum() < 3:
        return None
    x_vio = traj.interpolate(fixes.t_ns[ok]).rotations.apply([1.0, 0.0, 0.0])
    d = np.angle(np.exp(1j * (fixes.yaw_world_rad[ok] - np.arctan2(x_vio[:, 1], x_vio[:, 0]))))
    mean = float(np.angle(np.mean(np.exp(1j * d))))
    resid = np.angle(np.exp(1j * (d - mean)))
    scatter = float(np.std(resid) / np.sqrt(effective_samples(resid[:, None])))
    return mean, float(np.hypot(scatter, bias_sigma_rad))


def _irls(q, p, inliers, cfg: AlignConfig, yaw: float | None = None):
    """Huber-weighted least squares from the RANSAC inliers: (R, t, weights)."""
    w = inliers.astype(float)
    R, t = _fit(q[inliers], p[inliers], w[inliers], cfg.dof, yaw)
    for _ in range(cfg.irls_iterations):
        r = np.linalg.norm(_residuals(q, p, R, t), axis=1)
        k = cfg.huber_k * max(1.4826 * float(np.median(r[inliers])), 1e-4)
        w = np.where(r <= k, 1.0, k / np.maximum(r, 1e-12)) * inliers
        R, t = _fit(q, p, w, cfg.dof, yaw)
    return R, t, w


def estimate_alignment(
    flight: FlightLog, traj: Trajectory, cfg: AlignConfig | None = None, anchor=None
) -> WorldAlignment:
    """T_world_vio of `traj` (body = head IMU) from the log's telemetry, or the fallback.

    `anchor` (registration.georef.GeoAnchor) turns lat/lon/alt into world ENU; without it the
    local x/y/z columns are used and nothing is georeferenced."""
    cfg = cfg or AlignConfig()
    if cfg.mode == "trajectory":
        return identity(
            "trajectory", anchor is not None, "the trajectory is taken to be in world ENU as given"
        )
    fixes = head_fixes(flight, cfg, anchor)
    why = None
    if fixes is None:
        why = "the log has no telemetry"
    else:
        inside = (fixes.t_ns >= traj.t_ns[0]) & (fixes.t_ns <= traj.t_ns[-1])
        if inside.sum() < cfg.min_samples:
            why = (
                f"only {int(inside.sum())} good-fix telemetry samples within the trajectory's time "
                f"(need {cfg.min_samples}; {fixes.rejected} rejected for fix quality)"
            )
    if why is not None:
        if cfg.mode == "telemetry":
            where = flight.mav0 / (fixes.stream if fixes is not None else "telemetry")
            raise LogError(where, f"cannot align the trajectory to the world: {why}")
        note = f"{why}: the world frame is the trajectory's (VIO) frame; nothing is georeferenced"
        log.warning("%s: %s", flight.root, note)
        return identity("vio", False, note)
    t, p = fixes.t_ns[inside], fixes.p_world[inside]
    q = traj.interpolate(t).p_world_body
    inliers = _ransac(q, p, cfg)
    R, tr, w = _irls(q, p, inliers, cfg)
    inliers = _inliers(q, p, R, tr, inliers, cfg)
    R, tr, w = _irls(q, p, inliers, cfg)
    cov = _covariance(q, p, R, tr, w, cfg.dof, None, cfg.bias_sigma_m)
    yaw_source = "positions"
    if cfg.dof == 4:
        att = _attitude_yaw(fixes, traj, cfg.heading_bias_sigma_rad)
        if att is not None and att[1] < np.sqrt(cov[0, 0]):
            R, tr, w = _irls(q, p, inliers, cfg, att[0])
            cov = _covariance(q, p, R, tr, w, 4, att[1], cfg.bias_sigma_m)
            yaw_source = "attitude"
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, tr
    res = _residuals(q, p, R, tr)
    used = w > 0
    out = WorldAlignment(
        T,
        "telemetry",
        anchor is not None,
        cfg.dof,
        cov,
        len(t),
        int(used.sum()),
        float(np.sqrt(np.mean(np.sum(res[used] ** 2, axis=1)))),
        yaw_source,
        fixes.lever_arm_m,
        f"{fixes.stream} ({fixes.position} positions): {int(used.sum())}/{len(t)} samples used, "
        f"{fixes.rejected} rejected for fix quality",
        res,
        t,
    )
    if cfg.dof == 4 and out.sigma_yaw_rad > cfg.max_yaw_sigma_rad:
        out.note += (
            f"; yaw poorly observed (sigma {np.degrees(out.sigma_yaw_rad):.1f} deg: little horizontal motion)"
        )
    log.info("world alignment: %s", out.note)
    return out
