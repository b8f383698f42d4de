"""Safe transits between passes: straight when the straight segment keeps the clearance,
otherwise weighted A* on a 3D grid of free space (26-connected), shortened by line-of-sight
shortcuts.

Grid nodes are free when their clearance is at least `min_clearance_m` plus half the longest
grid edge, so every edge between free nodes keeps the minimum clearance; edges cost more the
closer their nodes are to the structure (up to `transit_clearance_m`), so transits keep away
from it where they can. Shortcuts keep the clearance of the stretch they replace (capped at
the transit clearance). Every returned segment has been checked against the structure.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from flight.planner.context import PlanContext, PlanningError

_OFFSETS = np.array(
    [
        (dx, dy, dz)
        for dx in (-1, 0, 1)
        for dy in (-1, 0, 1)
        for dz in (-1, 0, 1)
        if (dx, dy, dz) != (0, 0, 0)
    ],
    dtype=np.int64,
)
PENALTY = 4.0  # cost factor for nodes at the minimum clearance (1 at the transit clearance)
MAX_ATTACH_CANDIDATES = 600
HEURISTIC_WEIGHT = 1.5  # weighted A*: paths at most 1.5x the cheapest, found much faster


def _drop_collinear(path: list[int], nodes: np.ndarray) -> list[int]:
    """Grid path without the nodes inside straight runs (the clearance of the run is kept in
    the clearance of the nodes that stay, since a straight run between free nodes is free)."""
    if len(path) <= 2:
        return path
    p = nodes[path]
    d = np.diff(p, axis=0)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.einsum("ij,ij->i", d[:-1], d[1:]) < 1.0 - 1e-9
    keep = [path[0], *[path[i + 1] for i in np.flatnonzero(turn)], path[-1]]
    return keep


@dataclass
class TransitPlanner:
    ctx: PlanContext
    extra_points: np.ndarray  # (N, 3) points the grid must contain (home, pass ends)
    margin_m: float = 6.0
    _cache: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        pc = self.ctx.config.planner
        g = self.ctx.geometry
        res = pc.transit_grid_m
        pts = np.vstack([g.bounds_lo, g.bounds_hi, self.extra_points.reshape(-1, 3)])
        lo = pts.min(axis=0) - self.margin_m
        hi = pts.max(axis=0) + self.margin_m
        floor = float(
            min(
                self.ctx.structure.ground_z_m,
                self.ctx.structure.water.z_m if self.ctx.structure.water else np.inf,
            )
        )
        lo[2] = floor + pc.min_altitude_m
        hi[2] = min(hi[2] + 2.0, self.ctx.home[2] + pc.max_altitude_m)
        self.res = res
        self.lo = lo
        self.shape = np.maximum(np.ceil((hi - lo) / res).astype(np.int64) + 1, 2)
        ii, jj, kk = np.meshgrid(*(np.arange(n) for n in self.shape), indexing="ij")
        nodes = lo + res * np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1)
        half_diag = res * np.sqrt(3.0) / 2.0
        clear = g.clearance(nodes)
        ok = clear >= pc.min_clearance_m + pc.tracking_margin_m + half_diag
        ok &= g.height_above_floor(nodes) >= pc.min_altitude_m + res
        ok &= nodes[:, 2] <= self.ctx.home[2] + pc.max_altitude_m
        free = ok.reshape(self.shape)
        free[[0, -1], :, :] = False
        free[:, [0, -1], :] = False
        free[:, :, [0, -1]] = False
        self.free = free
        self.nodes = nodes
        self.node_clearance = clear
        # edges through tight space cost more, so transits keep away from the structure when they can
        penalty = 1.0 + PENALTY * np.clip((pc.transit_clearance_m - clear) / pc.transit_clearance_m, 0, 1)
        strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1], dtype=np.int64)
        self._free_list = free.ravel().tolist()
        self._penalty_list = penalty.tolist()
        self._xyz_list = [tuple(p) for p in nodes.tolist()]
        self._flat_offsets = (_OFFSETS @ strides).tolist()
        self._offset_lengths = (np.linalg.norm(_OFFSETS, axis=1) * res).tolist()

    # -------------------------------------------------------------- checks
    def segment_ok(self, a: np.ndarray, b: np.ndarray, clearance_m: float) -> bool:
        """One segment keeping `clearance_m` from every element, the altitude limits and the ceiling."""
        a, b = np.asarray(a, dtype=np.float64)[None], np.asarray(b, dtype=np.float64)[None]
        return bool(self._segments_ok(a, b, clearance_m)[0])

    def legs_ok(self, a: np.ndarray, b: np.ndarray, own: frozenset[int]) -> np.ndarray:
        """Segments a[i] -> b[i] that keep the minimum clearance plus the tracking margin from every
        element not in `own`, and from `own` (the elements the passes at their ends image) as much
        clearance as their ends have, capped at that and never below the minimum."""
        g = self.ctx.geometry
        pc = self.ctx.config.planner
        a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
        b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
        c, m = pc.min_clearance_m, pc.tracking_margin_m
        if not own:
            return self._segments_ok(a, b, c + m)
        others = g.others(own)
        ok = g.segment_min_clearance(a, b, refine_below=c + m, elements=others) >= c + m
        ends = np.minimum(g.clearance_among(a, own), g.clearance_among(b, own))
        need_own = np.maximum(c, np.minimum(c + m, ends - g.sample_step_m))
        ok &= g.segment_min_clearance(a, b, refine_below=need_own, elements=own) >= need_own
        ok &= g.segment_min_height(a, b) >= pc.min_altitude_m - 1e-9
        ok &= np.maximum(a[:, 2], b[:, 2]) <= self.ctx.home[2] + pc.max_altitude_m + 1e-9
        return ok

    def _index(self, p: np.ndarray) -> np.ndarray:
        return np.clip(np.round((p - self.lo) / self.res).astype(np.int64), 0, self.shape - 1)

    def _flat(self, ijk: np.ndarray) -> int:
        return int(np.ravel_multi_index(tuple(ijk), self.shape))

    def _segments_ok(self, a: np.ndarray, b: np.ndarray, clearance_m: np.ndarray | float) -> np.ndarray:
        """Vectorised `segment_ok` for segments a[i] -> b[i]."""
        g = self.ctx.geometry
        pc = self.ctx.config.planner
        ok = g.segment_min_clearance(a, b, refine_below=clearance_m) >= clearance_m
        ok &= g.segment_min_height(a, b) >= pc.min_altitude_m - 1e-9
        ok &= np.maximum(a[:, 2], b[:, 2]) <= self.ctx.home[2] + pc.max_altitude_m + 1e-9
        return ok

    def _attach(self, p: np.ndarray, own: frozenset[int]) -> list[int]:
        """Free grid nodes near p reachable from it by a straight leg (see `legs_ok`)."""
        c = self._index(p)
        for radius in (3, 6, 12, 24):
            lo = np.maximum(c - radius, 0)
            hi = np.minimum(c + radius + 1, self.shape)
            sub = self.free[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
            idx = np.argwhere(sub) + lo
            if len(idx) == 0:
                continue
            pos = self.lo + self.res * idx
            order = np.argsort(np.linalg.norm(pos - p, axis=1))[:MAX_ATTACH_CANDIDATES]
            ok = self.legs_ok(np.repeat(p[None], len(order), axis=0), pos[order], own)
            found = [self._flat(idx[j]) for j in order[ok][:6]]
            if found:
                return found
        return []

    # ---------------------------------------------------------------- A*
    def _astar(self, starts: list[int], goals: list[int], goal_p: np.ndarray) -> list[int] | None:
        """Weighted A* (heuristic x HEURISTIC_WEIGHT) over free nodes; the grid border is never free,
        so flat neighbour offsets stay inside the grid."""
        free, pen, xyz = self._free_list, self._penalty_list, self._xyz_list
        offsets, lengths = self._flat_offsets, self._offset_lengths
        gx, gy, gz = (float(v) for v in goal_p)
        w = HEURISTIC_WEIGHT
        goal_set = set(goals)
        g_cost: dict[int, float] = {}
        parent: dict[int, int] = {}
        heap: list[tuple[float, int]] = []
        for s in starts:
            g_cost[s] = 0.0
            parent[s] = -1
            x, y, z = xyz[s]
            heapq.heappush(heap, (w * math.sqrt((x - gx) ** 2 + (y - gy) ** 2 + (z - gz) ** 2), s))
        closed: set[int] = set()
        while heap:
            _, u = heapq.heappop(heap)
            if u in closed:
                continue
            if u in goal_set:
                path = [u]
                while parent[path[-1]] != -1:
                    path.append(parent[path[-1]])
                return path[::-1]
            closed.add(u)
            gu, pu = g_cost[u], pen[u]
            for off, length in zip(offsets, lengths, strict=True):
                v = u + off
                if not free[v] or v in closed:
                    continue
                ng = gu + length * 0.5 * (pu + pen[v])
                if ng < g_cost.get(v, math.inf):
                    g_cost[v] = ng
                    parent[v] = u
                    x, y, z = xyz[v]
                    heapq.heappush(
                        heap, (ng + w * math.sqrt((x - gx) ** 2 + (y - gy) ** 2 + (z - gz) ** 2), v)
                    )
        return None

    def _shortcut(self, pts: list[np.ndarray], clear: np.ndarray, own: frozenset[int]) -> list[np.ndarray]:
        """Greedy line-of-sight shortening: jump to the furthest point whose straight segment keeps
        the clearance of the path it replaces (capped at the transit clearance); legs touching
        the ends follow `legs_ok`."""
        pc = self.ctx.config.planner
        P = np.asarray(pts)
        out = [P[0]]
        i, n = 0, len(P)
        floor = pc.min_clearance_m + pc.tracking_margin_m
        while i < n - 1:
            js = np.arange(n - 1, i, -1)
            need = np.array(
                [
                    max(min(pc.transit_clearance_m, float(clear[i + 1 : j].min(initial=np.inf))), floor)
                    for j in js
                ]
            )
            ok = self._segments_ok(np.repeat(P[i][None], len(js), axis=0), P[js], need)
            end_legs = (js == n - 1) | (i == 0)
            if np.any(end_legs):
                ok[end_legs] = self.legs_ok(
                    np.repeat(P[i][None], int(end_legs.sum()), axis=0), P[js[end_legs]], own
                )
            j = int(js[np.argmax(ok)]) if np.any(ok) else i + 1
            out.append(P[j])
            i = j
        return out

    def route(self, a: np.ndarray, b: np.ndarray, own: frozenset[int] = frozenset()) -> np.ndarray:
        """(K, 3) waypoints from a to b (both included) that keep the clearance; `own`: the elements
        imaged by the passes at a and b (see `legs_ok`)."""
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        key = (tuple(np.round(a, 4)), tuple(np.round(b, 4)), own)
        if key in self._cache:
            return self._cache[key]
        pc = self.ctx.config.planner
        if self.legs_ok(a, b, own)[0]:
            out = np.array([a, b])
        else:
            starts, goals = self._attach(a, own), self._attach(b, own)
            if not starts or not goals:
                which = "start" if not starts else "end"
                p = a if not starts else b
                raise PlanningError(
                    f"no safe transit: the {which} point {np.round(p, 2).tolist()} has no clear "
                    f"way out to free space (clearance {pc.min_clearance_m + pc.tracking_margin_m:.2f} m)"
                )
            path = self._astar(starts, goals, b)
            if path is None:
                raise PlanningError(
                    f"no safe transit from {np.round(a, 2).tolist()} to {np.round(b, 2).tolist()}: "
                    "free space is not connected at the transit clearance"
                )
            path = _drop_collinear(path, self.nodes)
            pts = [a, *[self.nodes[k] for k in path], b]
            clear = np.concatenate(
                [
                    self.ctx.geometry.clearance(a[None]),
                    self.node_clearance[path],
                    self.ctx.geometry.clearance(b[None]),
                ]
            )
            out = np.array(self._shortcut(pts, clear, own))
        self._cache[key] = out
        return out

    def length(self, a: np.ndarray, b: np.ndarray, own: frozenset[int] = frozenset()) -> float:
        r = self.route(a, b, own)
        return float(np.linalg.norm(np.diff(r, axis=0), axis=1).sum())
