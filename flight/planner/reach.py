"""Which surface cells any camera pose could image at the target GSD while keeping the rules.

For every cell, candidate viewpoints are sampled in the space in front of it: at three
heights above its plane (just outside the minimum clearance, the standoff, and halfway), each
straight in front of the cell and offset sideways in eight directions, by half and by nine
tenths of the largest offset at which the oblique view still holds the target GSD (the range
squared may not exceed gsd * f * height). The camera points at the cell (its sharpest pixels
are at the image centre). A candidate is feasible when it keeps the minimum clearance from the
structure (a pass can always run parallel to the surfaces near it and stop elsewhere, where
the tracking margin applies), the altitude limits and the gimbal limits, and sees the cell
unobstructed at or below the target GSD. A cell with no feasible candidate cannot be imaged
by any plan under these rules: it is reported as unreachable, with the reason that stopped
its best candidate. Oblique views reach cells a square-on view cannot (next to a re-entrant
corner), as long as the GSD including the incidence holds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flight.camera import PlanningCamera, R_world_cam, yaw_pitch_towards
from flight.planner.geometry import StructureGeometry
from flight.planner.surfaces import SurfaceCells
from flight.planner.views import worst_gsd

REASONS = ("ok", "clearance", "altitude", "gimbal", "occluded", "gsd")


@dataclass
class ViewLimits:
    """The rules a camera pose must keep (derived from PlannerConfig)."""

    standoff_m: float  # longest range for a fronto-parallel view at the target GSD (with margin)
    gsd_max_m: float
    max_incidence_rad: float
    min_clearance_m: float
    tracking_margin_m: float  # kept on top of min_clearance from the elements not being imaged
    min_altitude_m: float
    max_altitude_z_m: float  # world z
    sample_step_m: float = 0.0  # clearances must hold with this to spare (the path sampling step)
    f_px: float = 0.0  # the camera's (smaller) focal length, for the oblique offsets


@dataclass
class Reachability:
    reachable: np.ndarray  # (M,) bool
    reason: np.ndarray  # (M,) index into REASONS of what stopped the furthest-going candidate
    cand_cell: np.ndarray  # (K,) cell of each feasible candidate
    cand_p: np.ndarray  # (K, 3) viewpoint
    cand_yaw: np.ndarray  # (K,)
    cand_pitch: np.ndarray  # (K,)
    cand_dir: np.ndarray  # (K, 3) unit direction cell -> viewpoint


LATERAL_FRACTIONS = (0.5, 0.9)  # of the largest offset that keeps the GSD
AZIMUTHS_DEG = tuple(range(0, 360, 45))
HEIGHT_PAD_M = 0.02  # the lowest candidate height above min clearance + sample step


def candidate_offsets(limits: ViewLimits) -> np.ndarray:
    """(D, 3) viewpoint offsets in the cell frame (t1, t2, n), metres: heights above the cell's
    plane from just outside the minimum clearance up to the standoff, straight in front and
    sideways (oblique views within the GSD and incidence limits)."""
    lo = limits.min_clearance_m + limits.sample_step_m + HEIGHT_PAD_M
    hi = max(limits.standoff_m, lo)
    gf = limits.gsd_max_m * limits.f_px if limits.f_px > 0 else limits.standoff_m
    out = []
    for h in np.unique(np.round([lo, 0.5 * (lo + hi), hi], 6)):
        out.append([0.0, 0.0, h])
        reach = float(np.sqrt(max(gf * h - h * h, 0.0)))
        reach = min(reach, h * np.tan(limits.max_incidence_rad))
        for frac in LATERAL_FRACTIONS:
            lat = frac * reach
            if lat < 1e-3:
                continue
            for phi in np.radians(AZIMUTHS_DEG):
                out.append([lat * np.cos(phi), lat * np.sin(phi), h])
    return np.asarray(out)


def compute_reachability(
    geometry: StructureGeometry, camera: PlanningCamera, cells: SurfaceCells, limits: ViewLimits
) -> Reachability:
    """Reachability of every cell (see the module docstring)."""
    m = len(cells)
    offsets = candidate_offsets(limits)
    n_c = len(offsets)
    cell_idx = np.repeat(np.arange(m), n_c)
    dl = np.tile(offsets, (m, 1))
    off_world = (
        dl[:, 0:1] * cells.t1[cell_idx] + dl[:, 1:2] * cells.t2[cell_idx] + dl[:, 2:3] * cells.n[cell_idx]
    )
    P = cells.p[cell_idx]
    V = P + off_world
    d_world = off_world / np.linalg.norm(off_world, axis=1, keepdims=True)
    stage = np.zeros(len(V), dtype=np.int64)  # how far each candidate got (1 = passed clearance, ...)
    alive = np.ones(len(V), dtype=bool)
    if len(V):
        ok = geometry.clearance(V) >= limits.min_clearance_m + limits.sample_step_m
        stage[ok] = 1
        alive &= ok
        h = geometry.height_above_floor(V)
        ok = alive & (h >= limits.min_altitude_m) & (V[:, 2] <= limits.max_altitude_z_m)
        stage[ok] = 2
        alive = ok
        yaw, pitch = yaw_pitch_towards(-d_world)
        lo, hi = np.radians(camera.gimbal_pitch_min_deg), np.radians(camera.gimbal_pitch_max_deg)
        ok = alive & (pitch >= lo - 1e-9) & (pitch <= hi + 1e-9)
        stage[ok] = 3
        alive = ok
        idx = np.flatnonzero(alive)
        vis = geometry.visible(V[idx], P[idx])
        ok = np.zeros(len(V), dtype=bool)
        ok[idx[vis]] = True
        stage[ok] = 4
        alive = ok
        idx = np.flatnonzero(alive)
        if len(idx):
            R = R_world_cam(yaw[idx], pitch[idx])
            p_cam = np.einsum("kji,kj->ki", R, P[idx] - V[idx])
            T_world = np.stack([cells.t1[cell_idx[idx]], cells.t2[cell_idx[idx]]], axis=2)
            T_cam = np.einsum("kji,kjl->kil", R, T_world)
            g = worst_gsd(camera, p_cam, T_cam)
            sharp = g <= limits.gsd_max_m * (1 + 1e-9)
            ok = np.zeros(len(V), dtype=bool)
            ok[idx[sharp]] = True
            stage[ok] = 5
            alive = ok
    else:
        yaw = pitch = np.zeros(0)
    best = np.zeros(m, dtype=np.int64)
    np.maximum.at(best, cell_idx, stage)
    reachable = best >= 5
    reason = np.where(reachable, 0, best + 1)  # first failed test
    feas = np.flatnonzero(alive)
    return Reachability(
        reachable=reachable,
        reason=np.minimum(reason, len(REASONS) - 1),
        cand_cell=cell_idx[feas],
        cand_p=V[feas],
        cand_yaw=yaw[feas] if len(V) else np.zeros(0),
        cand_pitch=pitch[feas] if len(V) else np.zeros(0),
        cand_dir=d_world[feas],
    )
