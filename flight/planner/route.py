"""Order the passes into a flight, connect them with safe transits, and split the flight into
sorties that each fit the battery.

Order: groups (one element's structure scan, one underside's rows, one gap pass) are taken
nearest-first; inside a group the layers go in order (bottom up, or top down with
`start_from_top`), each pass flown in the direction (and, for closed loops, from the vertex)
nearest to where the vehicle is.
Sorties: passes are added in order while take-off, the flight so far, the next pass and the
way back home still fit the usable energy (battery less the reserve).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flight.planner.context import PlanContext, PlanningError
from flight.planner.energy import Cost, hover_cost, path_cost, vertical_cost
from flight.planner.passes import Pass
from flight.planner.transit import TransitPlanner

APPROACH_M = 2.0  # the end of a long transit is flown at the pass's speed
ROUTE_EXACT_FRACTION = 0.75  # plan the real way home once a sortie has used this share of its energy
RETURN_GUESS_FACTOR = 2.0


@dataclass
class Leg:
    kind: str  # takeoff | transit | pass | land
    points: np.ndarray  # (K, 3)
    speed_m_s: float
    cost: Cost
    pass_: Pass | None = None
    approach_speed_m_s: float | None = None  # speed of the last segment, when it differs


@dataclass
class Sortie:
    index: int
    legs: list[Leg] = field(default_factory=list)

    @property
    def cost(self) -> Cost:
        total = Cost()
        for leg in self.legs:
            total = total + leg.cost
        return total

    @property
    def passes(self) -> list[Pass]:
        return [leg.pass_ for leg in self.legs if leg.pass_ is not None]

    def path(self) -> np.ndarray:
        """All waypoints of the sortie in flight order (M, 3), home first and last."""
        pts = [self.legs[0].points[:1]]
        for leg in self.legs:
            pts.append(leg.points[1:] if len(pts) else leg.points)
        return np.vstack(pts)


def _orient(p: Pass, here: np.ndarray) -> Pass:
    """The pass flown from the end (or loop vertex) nearest to `here`."""
    if p.closed:
        starts = p.loop_starts()
        d = np.linalg.norm(p.points[starts] - here, axis=1)
        return p.rotated(int(starts[np.argmin(d)]))
    if np.linalg.norm(p.end - here) < np.linalg.norm(p.start - here):
        return p.reversed()
    return p


def order_passes(passes: list[Pass], start: np.ndarray) -> list[Pass]:
    groups: dict[str, list[Pass]] = defaultdict(list)
    for p in passes:
        groups[p.group].append(p)
    here = np.asarray(start, dtype=np.float64)
    out: list[Pass] = []
    while groups:

        def entry_distance(name: str, here: np.ndarray = here) -> float:
            first_layer = min(q.layer for q in groups[name])
            cands = [q for q in groups[name] if q.layer == first_layer]
            return min(float(np.min(np.linalg.norm(q.points - here, axis=1))) for q in cands)

        name = min(groups, key=entry_distance)
        members = groups.pop(name)
        for layer in sorted({q.layer for q in members}):
            todo = [q for q in members if q.layer == layer]
            while todo:
                j = int(np.argmin([float(np.min(np.linalg.norm(q.points - here, axis=1))) for q in todo]))
                q = _orient(todo.pop(j), here)
                out.append(q)
                here = q.end
    return out


ItemCount = Callable[[Pass], int]
BASE_ITEMS = 3  # ArduPilot's home item, take-off, speed
RETURN_ITEMS = 12  # room kept for the way home (transit waypoints, landing)


class SortieBuilder:
    """Packs ordered passes into sorties that fit the usable energy and the autopilot's
    mission item limit (`item_count` gives the mission items a pass needs)."""

    def __init__(self, ctx: PlanContext, transits: TransitPlanner, item_count: ItemCount | None = None):
        self.ctx = ctx
        self.transits = transits
        self.item_count = item_count or (lambda p: 4 * len(p.points) + 6)
        pc = ctx.config.planner
        self.home = ctx.home
        self.top = ctx.home + np.array([0.0, 0.0, pc.takeoff_altitude_m])
        climb = ctx.geometry.segment_min_clearance(self.home[None], self.top[None])[0]
        if climb < pc.min_clearance_m:
            raise PlanningError(
                f"the take-off climb from home {self.home.tolist()} to {pc.takeoff_altitude_m} m "
                "comes too close to the structure"
            )

    def _transit_leg(
        self,
        a: np.ndarray,
        b: np.ndarray,
        own: frozenset[int],
        entry: bool = False,
        leave: bool = False,
        approach_speed: float | None = None,
    ) -> Leg:
        """A safe transit a -> b. A long one is flown at transit speed, except its last
        APPROACH_M (an extra waypoint on the final segment), flown at `approach_speed`, so the
        vehicle does not overshoot the start of a pass next to the structure."""
        pc = self.ctx.config.planner
        v = self.ctx.config.vehicle
        pts = self.transits.route(a, b, own)
        if pc.entrance_altitude_m is not None and (entry or leave):
            pts = self._entrance_exit(a, b, pts, own, entry, leave)
        length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        fast = length >= pc.fast_transit_min_m
        speed = pc.transit_speed_m_s if fast else pc.inspection_speed_m_s
        if not fast or approach_speed is None:
            return Leg("transit", pts, speed, path_cost(pts, speed, v))
        last = float(np.linalg.norm(pts[-1] - pts[-2]))
        if last > APPROACH_M + 0.5:
            mid = pts[-1] + (pts[-2] - pts[-1]) * (APPROACH_M / last)
            pts = np.vstack([pts[:-1], mid[None], pts[-1:]])
        cost = path_cost(pts[:-1], speed, v) + path_cost(pts[-2:], approach_speed, v)
        return Leg("transit", pts, speed, cost, approach_speed_m_s=approach_speed)

    def _entrance_exit(
        self, a: np.ndarray, b: np.ndarray, pts: np.ndarray, own: frozenset[int], entry: bool, leave: bool
    ) -> np.ndarray:
        """QGroundControl's entrance/exit altitude: climb straight up to it when leaving a structure
        scan, arrive above the next scan's start at it and descend straight down (each only when
        that vertical leg keeps the clearance)."""
        pc = self.ctx.config.planner
        z = self.home[2] + float(pc.entrance_altitude_m)  # type: ignore[arg-type]
        start, end = a, b
        above_a, above_b = np.array([a[0], a[1], z]), np.array([b[0], b[1], z])
        if leave and self.transits.legs_ok(a, above_a, own)[0]:
            start = above_a
        if entry and self.transits.legs_ok(above_b, b, own)[0]:
            end = above_b
        if start is a and end is b:
            return pts
        try:
            mid = self.transits.route(start, end, own)
        except PlanningError:
            return pts
        parts = ([a[None]] if start is not a else []) + [mid] + ([b[None]] if end is not b else [])
        return np.vstack(parts)

    def _pass_leg(self, p: Pass) -> Leg:
        v = self.ctx.config.vehicle
        pc = self.ctx.config.planner
        cost = path_cost(p.points, p.speed_m_s, v) + hover_cost(v, pc.settle_s)
        return Leg("pass", p.points, p.speed_m_s, cost, pass_=p)

    def _return_cost(self, p: np.ndarray, own: frozenset[int], exact: bool, leave: bool = False) -> Cost:
        """The way home from p and the landing: the transit `_close` will fly when `exact`,
        otherwise a rough guess (RETURN_GUESS_FACTOR x the straight line), used only far from the
        battery limit."""
        pc = self.ctx.config.planner
        v = self.ctx.config.vehicle
        landing = vertical_cost(pc.takeoff_altitude_m, v, up=False)
        if exact:
            return self._transit_leg(p, self.top, own, leave=leave).cost + landing
        pts = np.array([p, p + RETURN_GUESS_FACTOR * (self.top - p)])
        return path_cost(pts, pc.transit_speed_m_s, v) + landing

    def _open(self, index: int) -> Sortie:
        pc = self.ctx.config.planner
        v = self.ctx.config.vehicle
        s = Sortie(index)
        s.legs.append(
            Leg(
                "takeoff",
                np.array([self.home, self.top]),
                v.climb_speed_m_s,
                vertical_cost(pc.takeoff_altitude_m, v, up=True),
            )
        )
        return s

    def _close(self, s: Sortie, here: np.ndarray, own: frozenset[int], leave: bool = False) -> None:
        pc = self.ctx.config.planner
        v = self.ctx.config.vehicle
        s.legs.append(self._transit_leg(here, self.top, own, leave=leave))
        s.legs.append(
            Leg(
                "land",
                np.array([self.top, self.home]),
                v.descent_speed_m_s,
                vertical_cost(pc.takeoff_altitude_m, v, up=False),
            )
        )

    def build(self, ordered: list[Pass]) -> list[Sortie]:
        usable = self.ctx.config.vehicle.usable_energy_wh
        sorties: list[Sortie] = []
        cur = self._open(1)
        here = self.top.copy()
        used = cur.cost.energy_wh
        limit = self.ctx.config.vehicle.mission_item_limit - RETURN_ITEMS
        n_items = BASE_ITEMS
        prev_group = None
        here_own: frozenset[int] = frozenset()
        for p in ordered:
            entry = p.group != prev_group and p.group.startswith("scan:")
            leave = prev_group is not None and prev_group != p.group and prev_group.startswith("scan:")
            t_in = self._transit_leg(
                here, p.start, here_own | p.own, entry=entry, leave=leave, approach_speed=p.speed_m_s
            )
            leg = self._pass_leg(p)
            add_items = self.item_count(p) + len(t_in.points) - 2
            back = self._return_cost(
                p.end,
                p.own,
                exact=used + t_in.cost.energy_wh + leg.cost.energy_wh > ROUTE_EXACT_FRACTION * usable,
                leave=p.group.startswith("scan:"),
            )
            too_much = used + t_in.cost.energy_wh + leg.cost.energy_wh + back.energy_wh > usable
            if (too_much or n_items + add_items > limit) and len(cur.legs) > 1:
                self._close(
                    cur, here, here_own, leave=prev_group is not None and prev_group.startswith("scan:")
                )
                sorties.append(cur)
                cur = self._open(len(sorties) + 1)
                here = self.top.copy()
                used = cur.cost.energy_wh
                n_items = BASE_ITEMS
                t_in = self._transit_leg(
                    here, p.start, p.own, entry=p.group.startswith("scan:"), approach_speed=p.speed_m_s
                )
                add_items = self.item_count(p) + len(t_in.points) - 2
                if n_items + add_items > limit:
                    raise PlanningError(
                        f"pass '{p.name}' alone needs {add_items} mission items, more than the vehicle's "
                        f"limit of {self.ctx.config.vehicle.mission_item_limit}"
                    )
                if used + t_in.cost.energy_wh + leg.cost.energy_wh + back.energy_wh > usable:
                    need = t_in.cost.energy_wh + leg.cost.energy_wh + back.energy_wh
                    raise PlanningError(
                        f"pass '{p.name}' alone needs {need:.1f} Wh with the way there and back, more than "
                        f"the usable {usable:.1f} Wh of one battery"
                    )
            cur.legs.extend([t_in, leg])
            used += t_in.cost.energy_wh + leg.cost.energy_wh
            n_items += add_items
            here = p.end.copy()
            here_own = p.own
            prev_group = p.group
        self._close(cur, here, here_own, leave=prev_group is not None and prev_group.startswith("scan:"))
        sorties.append(cur)
        for s in sorties:
            if s.cost.energy_wh > usable + 1e-6:
                raise PlanningError(
                    f"sortie {s.index} needs {s.cost.energy_wh:.1f} Wh, more than the usable "
                    f"{usable:.1f} Wh (battery less reserve)"
                )
        return sorties
