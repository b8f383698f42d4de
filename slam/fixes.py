"""Position fixes from the autopilot's telemetry in the pose graph.

Loop closures correct the VIO's drift only where the flight sees a place again, and they can bend
the trajectory between two loops; the autopilot's navigation estimate (GNSS and barometer, in
the open) bounds it everywhere. Its positions, moved to the head IMU by the lever arm
(`registration.align.head_fixes`, good fixes only), are expressed in the VIO frame through the
4-DoF alignment of the optimised key frames (`registration.align.estimate_alignment`) and enter a
final batch solve as robust GPSFactors on the key frames they fall within `max_dt_s` of
(`PoseGraph.optimise_with_fixes`).

Each fix is weighed by what its fix type says the navigation delivers (`FixConfig.sigma_by_fix_type_m`:
RTK fixed a few centimetres, RTK float decimetres); a plain 3D fix is not used. Its error wanders
by metres over a minute, and how much cannot be told from the flight: weighing fixes by their
residuals to the loop-closed trajectory (inflated for their correlation) was tried, and a slowly
wandering fix and a slowly bent trajectory look alike (README). The alignment's offset takes up a
constant error (a barometer's bias): the absolute position is no better than the navigation's.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from flightlog import FlightLog, Trajectory
from slam.config import FixConfig
from slam.poses import trajectory_from_poses

log = logging.getLogger(__name__)


@dataclass
class FixReport:
    """What the fixes did: how many key frames had one, their median sigmas and the residuals."""

    n_fixes: int
    sigma_horizontal_m: float
    sigma_vertical_m: float
    prefit_horizontal_m: float  # robust scale of the residuals to the trajectory before
    prefit_vertical_m: float
    residual_horizontal_m: float  # and after the last solve
    residual_vertical_m: float
    iterations: int

    def to_dict(self) -> dict:
        return asdict(self)


def _robust_scale(r: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(r))) if r.size else 0.0


def nearest_fixes(
    keyframe_t_ns: np.ndarray, fix_t_ns: np.ndarray, max_dt_ns: int
) -> tuple[np.ndarray, np.ndarray]:
    """(key frame indices, fix indices) of the key frames with a fix within max_dt_ns (the nearest)."""
    if len(fix_t_ns) == 0 or len(keyframe_t_ns) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    j = np.clip(np.searchsorted(fix_t_ns, keyframe_t_ns), 1, max(len(fix_t_ns) - 1, 1))
    lo = np.clip(j - 1, 0, len(fix_t_ns) - 1)
    hi = np.clip(j, 0, len(fix_t_ns) - 1)
    pick = np.where(np.abs(fix_t_ns[lo] - keyframe_t_ns) <= np.abs(fix_t_ns[hi] - keyframe_t_ns), lo, hi)
    ok = np.abs(fix_t_ns[pick] - keyframe_t_ns) <= max_dt_ns
    return np.nonzero(ok)[0], pick[ok]


def _types(fix_type: np.ndarray | None) -> set[int]:
    if fix_type is None:
        return set()
    return {int(v) for v in fix_type[np.isfinite(fix_type)]}


def fix_sigmas_m(fix_type: np.ndarray | None, cfg: FixConfig) -> np.ndarray:
    """(N, 3) per-axis standard deviations (m) of fixes of these GPS_FIX_TYPEs (N,); NaN rows for
    the types not used (and for all where the log has no fix type)."""
    n = 0 if fix_type is None else len(fix_type)
    out = np.full((n, 3), np.nan)
    for t, (h, v) in cfg.sigma_by_fix_type_m.items():
        out[np.asarray(fix_type) == t] = (h, h, v)
    return out


def fuse_fixes(graph, keyframe_t_ns: np.ndarray, flight: FlightLog, cfg: FixConfig) -> FixReport | None:
    """Solve `graph` (slam.backend.PoseGraph, complete) with the log's telemetry fixes; None, and
    the graph unchanged, when the log has too few good fixes within the key frames' times."""
    from registration.align import estimate_alignment, head_fixes
    from registration.config import AlignConfig
    from registration.georef import anchor_of

    align_cfg = AlignConfig()
    try:
        anchor = anchor_of(flight)
    except Exception:  # local ENU positions then (align.head_fixes)
        anchor = None
    fixes = head_fixes(flight, align_cfg, anchor)
    if fixes is None:
        return None
    sigma = fix_sigmas_m(fixes.fix_type, cfg)
    used = np.isfinite(sigma).all(axis=1)
    if not used.any():
        log.info("no RTK telemetry fix (fix types %s): the loops alone", sorted(_types(fixes.fix_type)))
        return None

    def align(traj: Trajectory) -> np.ndarray | None:
        alignment = estimate_alignment(flight, traj, align_cfg, anchor)
        return alignment.T_world_vio if alignment.source == "telemetry" else None

    return solve_with_fixes(
        graph, keyframe_t_ns, fixes.t_ns[used], fixes.p_world[used], sigma[used], align, cfg
    )


def correlation_inflation(fix_t_ns: np.ndarray, correlation_s: float) -> float:
    """sqrt(the mean number of fixes within `correlation_s`): the factor on each fix's sigma that
    makes the fixes within one correlation time weigh as one independent fix (at least 1)."""
    t = np.sort(np.asarray(fix_t_ns, np.int64))
    if len(t) < 2 or correlation_s <= 0:
        return 1.0
    rate_hz = (len(t) - 1) / max((t[-1] - t[0]) * 1e-9, 1e-9)
    return float(np.sqrt(max(1.0, correlation_s * rate_hz)))


def solve_with_fixes(
    graph,
    keyframe_t_ns: np.ndarray,
    fix_t_ns: np.ndarray,
    fix_p_world_m: np.ndarray,
    fix_sigma_m: np.ndarray,
    align: Callable[[Trajectory], np.ndarray | None],
    cfg: FixConfig,
) -> FixReport | None:
    """Solve `graph` with body position fixes (t_ns (N,), world positions (N, 3) m, per-axis
    standard deviations (N, 3) m); `align(key frames as a Trajectory)` gives T_world_vio (4x4) or
    None (then nothing is done). Alignment and solve alternate `cfg.iterations` times."""
    kf_t = np.asarray(keyframe_t_ns, np.int64)
    fix_p = np.asarray(fix_p_world_m, dtype=float).reshape(-1, 3)
    fix_s = np.broadcast_to(np.asarray(fix_sigma_m, dtype=float), fix_p.shape)
    finite = np.isfinite(fix_p).all(axis=1) & np.isfinite(fix_s).all(axis=1)  # a NaN is no fix
    fix_t, fix_p, fix_s = np.asarray(fix_t_ns, np.int64)[finite], fix_p[finite], fix_s[finite]
    keys, idx = nearest_fixes(kf_t, fix_t, int(cfg.max_dt_s * 1e9))
    if len(keys) < cfg.min_fixes:
        log.info("%d key frames with a position fix (need %d): none used", len(keys), cfg.min_fixes)
        return None
    p_world, sigma = fix_p[idx], fix_s[idx] * correlation_inflation(fix_t[idx], cfg.correlation_s)
    prefit_h = prefit_v = None
    resid = np.zeros((len(keys), 3))
    for _ in range(cfg.iterations):
        T_world_vio = align(trajectory_from_poses(kf_t, graph.optimized_poses()))
        if T_world_vio is None:
            return None
        T_vio_world = np.linalg.inv(T_world_vio)
        p_vio = p_world @ T_vio_world[:3, :3].T + T_vio_world[:3, 3]
        if prefit_h is None:  # how far the fixes were from the trajectory before
            before = np.array([graph.optimized_poses()[int(k)].translation() for k in keys]) - p_vio
            prefit_h, prefit_v = _robust_scale(before[:, :2].ravel()), _robust_scale(before[:, 2])
        resid = graph.optimise_with_fixes(keys, p_vio, sigma, cfg.huber_k)
    report = FixReport(
        len(keys),
        float(np.median(sigma[:, 0])),
        float(np.median(sigma[:, 2])),
        prefit_h,
        prefit_v,
        _robust_scale(resid[:, :2].ravel()),
        _robust_scale(resid[:, 2]),
        cfg.iterations,
    )
    log.info(
        "%d position fixes in the pose graph: median sigma %.3f m horizontal, %.3f m vertical (residuals "
        "before %.3f, %.3f m; after %.3f, %.3f m)",
        report.n_fixes,
        report.sigma_horizontal_m,
        report.sigma_vertical_m,
        report.prefit_horizontal_m,
        report.prefit_vertical_m,
        report.residual_horizontal_m,
        report.residual_vertical_m,
    )
    return report
