"""Which surface cells any camera pose could image at the target GSD while keeping the rules.

For every cell, candidate viewpoints are sampled on a cone of directions about its normal
(incidence 0 to the limit, eight azimuths) at the longest range the target GSD allows at that
incidence and halfway down to the minimum clearance. A candidate is feasible when it keeps the
clearance from the structure, the altitude limits and the gimbal limits, and sees the cell
unobstructed at or below the target GSD. A cell with no feasible candidate cannot be imaged
by any plan under these rules: it is reported as unreachable, with the reason that stopped
its best candidate.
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


@dataclass
class Reachability:
    reachable: np.ndarray  # (M,) bool
    reason: np.ndarray  # (M,) index into REASONS of what stopped the furthest-going candidate
    cand_cell: np.ndarray  # (K,) cell of each feasible candidate
    cand_p: np.ndarray  # (K, 3) viewpoint
    cand_yaw: np.ndarray  # (K,)
    cand_pitch: np.ndarray  # (K,)
    cand_dir: np.ndarray  # (K, 3) unit direction cell -> viewpoint


def candidate_directions(max_incidence_rad: float, standoff_m: float, min_clearance_m: float) -> np.ndarray:
    """(D, 3) directions in the cell frame (t1, t2, n): incidences 0..limit, 8 azimuths."""
    dirs = [np.array([0.0, 0.0, 1.0])]
    for theta in np.radians([15.0, 30.0, 45.0, 60.0, 75.0]):
        if theta > max_incidence_rad + 1e-9 or standoff_m * np.cos(theta) < min_clearance_m:
            continue
        for phi in np.radians(np.arange(0.0, 360.0, 45.0)):
            dirs.append(np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]))
    return np.array(dirs)


def compute_reachability(
    geometry: StructureGeometry,
    camera: PlanningCamera,
    cells: SurfaceCells,
    limits: ViewLimits,
    cell_element: np.ndarray | None = None,
) -> Reachability:
    """`cell_element` (M,): the element each cell belongs to; viewpoints keep the minimum
    clearance from it and the tracking margin on top from every other element."""
    m = len(cells)
    local = candidate_directions(limits.max_incidence_rad, limits.standoff_m, limits.min_clearance_m)
    cos_t = local[:, 2]
    ranges = []
    for c in cos_t:
        r_max = limits.standoff_m * c
        ranges.append([r_max, 0.5 * (r_max + limits.min_clearance_m)])
    rows_dir, rows_r = [], []
    for k, rs in enumerate(ranges):
        for r in rs:
            if r >= limits.min_clearance_m:
                rows_dir.append(k)
                rows_r.append(r)
    rows_dir = np.asarray(rows_dir)
    rows_r = np.asarray(rows_r)
    n_c = len(rows_r)
    cell_idx = np.repeat(np.arange(m), n_c)
    dl = local[np.tile(rows_dir, m)]
    r = np.tile(rows_r, m)
    d_world = (
        dl[:, 0:1] * cells.t1[cell_idx] + dl[:, 1:2] * cells.t2[cell_idx] + dl[:, 2:3] * cells.n[cell_idx]
    )
    P = cells.p[cell_idx]
    V = P + r[:, None] * d_world
    stage = np.zeros(len(V), dtype=np.int64)  # how far each candidate got (1 = passed clearance, ...)
    alive = np.ones(len(V), dtype=bool)
    if len(V):
        ok = np.zeros(len(V), dtype=bool)
        owner = cell_element[cell_idx] if cell_element is not None else np.full(len(V), -1)
        for e in np.unique(owner):
            sel = owner == e
            if e < 0:
                ok[sel] = geometry.clearance(V[sel]) >= limits.min_clearance_m + limits.tracking_margin_m
                continue
            own = frozenset({int(e)})
            ok[sel] = (geometry.clearance_among(V[sel], own) >= limits.min_clearance_m) & (
                geometry.clearance_among(V[sel], geometry.others(own))
                >= limits.min_clearance_m + limits.tracking_margin_m
            )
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
