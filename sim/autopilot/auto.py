"""AUTO mode: runs the stored mission like ArduPilot's AP_Mission.

Navigation commands run one at a time; the DO_ and CONDITION_ commands that follow one run
while it flies (a CONDITION_ holds back the DO_ commands after it until it is met); DO_JUMP
is resolved when looking for the next navigation command. Item 0 is home and never runs.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.behaviours import Behaviour, GoTo, Hold, Land, ReturnToLaunch, Takeoff, Target
from sim.autopilot.mission import CONDITION_COMMANDS, NAV_COMMANDS, MissionItem

if TYPE_CHECKING:
    from sim.autopilot.core import Autopilot

_WAYPOINTS = (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_SPLINE_WAYPOINT)


class MissionExecutor:
    def __init__(self, ap: Autopilot):
        self.ap = ap
        self.nav_index = 0
        self.behaviour: Behaviour | None = None
        self.complete = False
        self._item: MissionItem | None = None
        self._do_index: int | None = None
        self._condition: MissionItem | None = None
        self._condition_until = 0.0
        self._hold_until: float | None = None
        self._jumps_left: dict[int, int] = {}
        self._last_track_end: np.ndarray | None = None
        self._last_velocity = np.zeros(3)
        self._land_after_goto: np.ndarray | None = None
        self._last_reached = -1

    @property
    def items(self) -> list[MissionItem]:
        return self.ap.mission_items()

    # ------------------------------------------------------------------ sequencing
    def start(self, index: int | None = None) -> bool:
        """Start (or resume) at a command index; False if there is nothing to fly."""
        self._jumps_left.clear()
        self.complete = False
        self._last_track_end = None
        i = max(1, self.nav_index if index is None else index)
        nxt = self._find_nav(i)
        if nxt is None:
            self._finish()
            return False
        self._start_nav(nxt)
        return True

    def _find_nav(self, i: int) -> int | None:
        """Index of the next navigation command at or after i, following DO_JUMPs; DO_
        commands met before it (at the start of a mission) run on the way."""
        items = self.items
        guard = 0
        while i < len(items) and guard < 10 * len(items) + 10:
            guard += 1
            it = items[i]
            if it.command in NAV_COMMANDS:
                return i
            if it.command == mav.MAV_CMD_DO_JUMP:
                target, repeat = int(it.param1), int(it.param2)
                left = self._jumps_left.setdefault(i, repeat)
                if (left > 0 or repeat < 0) and 1 <= target < len(items):
                    if left > 0:
                        self._jumps_left[i] = left - 1
                    i = target
                    continue
            elif it.command not in CONDITION_COMMANDS:
                self._run_do(it)
            i += 1
        return None

    def _start_nav(self, i: int) -> None:
        ap = self.ap
        it = self.items[i]
        self.nav_index, self._item = i, it
        self._do_index, self._condition, self._hold_until = i + 1, None, None
        ap.on_mission_current(i)
        ap.yaw_on_new_waypoint()
        lim = ap.nav_limits()
        start = self._last_track_end if self._last_track_end is not None else ap.stop_point()
        cmd = it.command
        self._land_after_goto = None
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            if ap.landed:
                self.behaviour = Takeoff(
                    ap,
                    max(float(it.z), 1.0)
                    if it.relative_alt
                    else float(ap.item_position(it)[2] - ap.home_world[2]),
                )
            else:
                end = start.copy()
                end[2] = max(start[2], float(ap.item_position(it)[2]))
                self.behaviour = GoTo(start, end, lim, radius_m=0.5)
        elif cmd in _WAYPOINTS or cmd in (mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_LOITER_UNLIM):
            end = ap.item_position(it, default_xy=start)
            radius = (
                float(it.param2) if cmd in _WAYPOINTS and it.param2 > 0 else ap.params["WPNAV_RADIUS"] / 100.0
            )
            end_speed = self._corner_speed(i, start, end) if cmd in _WAYPOINTS and it.param1 <= 0 else 0.0
            d = end - start
            n = float(np.linalg.norm(d))
            v0 = float(self._last_velocity @ d) / n if n > 1e-6 else 0.0
            self.behaviour = GoTo(
                start,
                end,
                lim,
                radius,
                initial_speed=max(v0, 0.0),
                end_speed=end_speed,
                speed_override=ap.speed_override_m_s,
            )
        elif cmd == mav.MAV_CMD_NAV_LAND:
            xy = ap.item_position(it)[:2] if it.has_location else None
            if xy is not None and math.hypot(*(xy - start[:2])) > 1.0:
                end = np.array([xy[0], xy[1], start[2]])
                self.behaviour = GoTo(
                    start, end, lim, ap.params["WPNAV_RADIUS"] / 100.0, speed_override=ap.speed_override_m_s
                )
                self._land_after_goto = xy
            else:
                self.behaviour = Land(ap, xy)
        elif cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.behaviour = ReturnToLaunch(ap)
        elif cmd == mav.MAV_CMD_NAV_DELAY:
            self.behaviour = Hold(start)
            self._hold_until = ap.t_s + max(float(it.param1), 0.0)
        else:  # pragma: no cover - NAV_COMMANDS is exhaustive above
            self.behaviour = Hold(start)

    def _corner_speed(self, i: int, start: np.ndarray, end: np.ndarray) -> float:
        """Pass-through speed at a waypoint with no hold, from the turn to the next one."""
        nxt = self._peek_next_nav(i + 1)
        if nxt is None or nxt.command not in _WAYPOINTS:
            return 0.0
        after = self.ap.item_position(nxt, default_xy=end)
        a, b = end - start, after - end
        na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
        if na < 1e-3 or nb < 1e-3:
            return 0.0
        cos_turn = float(a @ b) / (na * nb)
        return max(0.0, cos_turn) ** 2 * (self.ap.speed_override_m_s or self.ap.nav_limits().speed_xy_m_s)

    def _peek_next_nav(self, i: int) -> MissionItem | None:
        items = self.items
        while i < len(items):
            if items[i].command in NAV_COMMANDS:
                return items[i]
            if items[i].command == mav.MAV_CMD_DO_JUMP:
                return None
            i += 1
        return None

    def _finish(self) -> None:
        if not self.complete:
            self.complete = True
            last = len(self.items) - 1
            if last >= 1 and self._last_reached != last:  # trailing DO_ items: report the end too
                self.ap.on_item_reached(last)
            self.ap.on_mission_current(self.nav_index)  # MISSION_CURRENT now says COMPLETE
            self.ap.announce("Mission complete", "info")
        self.behaviour = Hold(self.ap.stop_point()) if not self.ap.landed else None

    # ------------------------------------------------------------------ per cycle
    def update(self, dt: float) -> Target | None:
        ap = self.ap
        if self.behaviour is None:
            return None
        target = self.behaviour.update(ap, dt)
        self._last_velocity = target[1]
        if self.complete:
            return target
        self._run_do_commands()
        if self._nav_done():
            i = self.nav_index
            if isinstance(self.behaviour, GoTo):
                self._last_track_end = self.behaviour.end
            elif not isinstance(self.behaviour, Hold):
                self._last_track_end = None  # after a landing or RTL, start from where we are
            ap.on_item_reached(i)
            self._last_reached = i
            nxt = self._find_nav(i + 1)
            if nxt is None:
                self._finish()
            else:
                self._start_nav(nxt)
        return target

    def _nav_done(self) -> bool:
        it, b, ap = self._item, self.behaviour, self.ap
        if it is None or b is None:
            return False
        if self._hold_until is not None:  # holding at the point, or NAV_DELAY
            return ap.t_s >= self._hold_until
        cmd = it.command
        if cmd == mav.MAV_CMD_NAV_LOITER_UNLIM or not b.done:
            return False
        if cmd == mav.MAV_CMD_NAV_LAND and self._land_after_goto is not None:
            self.behaviour = Land(ap, self._land_after_goto)  # arrived above the landing point
            self._land_after_goto = None
            return False
        hold_s = float(it.param1) if cmd in _WAYPOINTS or cmd == mav.MAV_CMD_NAV_LOITER_TIME else 0.0
        if hold_s > 0:
            end = b.end if isinstance(b, GoTo) else ap.p_est.copy()
            self._hold_until = ap.t_s + hold_s
            self.behaviour = Hold(end)
            self._last_track_end = end
            return False
        return True

    def _run_do_commands(self) -> None:
        items, ap = self.items, self.ap
        if self._condition is not None:
            if not self._condition_met():
                return
            self._condition = None
        while self._do_index is not None and self._do_index < len(items):
            it = items[self._do_index]
            if it.command in NAV_COMMANDS or it.command == mav.MAV_CMD_DO_JUMP:
                self._do_index = None
                return
            self._do_index += 1
            if it.command in CONDITION_COMMANDS:
                self._condition = it
                if it.command == mav.MAV_CMD_CONDITION_DELAY:
                    self._condition_until = ap.t_s + max(float(it.param1), 0.0)
                else:
                    ap.condition_yaw(it.param1, it.param2, int(it.param3), bool(it.param4))
                if not self._condition_met():
                    return
                self._condition = None
            else:
                self._run_do(it)

    def _condition_met(self) -> bool:
        c = self._condition
        if c is None:
            return True
        if c.command == mav.MAV_CMD_CONDITION_DELAY:
            return self.ap.t_s >= self._condition_until
        return self.ap.yaw.reached

    def _run_do(self, it: MissionItem) -> None:
        ok, reason = self.ap.run_do_command(
            it.command,
            (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z),
            frame=it.frame,
            is_int=True,
        )
        if not ok:
            self.ap.announce(f"Mission item {it.seq}: {reason}", "warning")
