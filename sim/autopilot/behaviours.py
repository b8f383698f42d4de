"""Flight behaviours the modes are made of: hold, brake, go to a point, take off, land,
fly a velocity, return to launch. Each `update` gives the position-controller target
(position or None, velocity, acceleration; world ENU) for one autopilot cycle."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from sim.autopilot.navigation import Brake, NavLimits, TrackSegment, stopping_point

if TYPE_CHECKING:
    from sim.autopilot.core import Autopilot

Target = tuple[np.ndarray | None, np.ndarray, np.ndarray]
_ZERO = np.zeros(3)


class Behaviour:
    #: ENU heading of the travel direction (for WP_YAW_BEHAVIOR), None when not travelling
    travel_heading: float | None = None

    @property
    def done(self) -> bool:
        return False

    def update(self, ap: Autopilot, dt: float) -> Target:
        raise NotImplementedError


class Hold(Behaviour):
    """Hold a position (LOITER, GUIDED idle, end of a mission)."""

    def __init__(self, p_world: np.ndarray):
        self.p = np.asarray(p_world, dtype=float).copy()

    def update(self, ap: Autopilot, dt: float) -> Target:
        return self.p, _ZERO, _ZERO


class BrakeThenHold(Behaviour):
    """Stop from the current velocity at the acceleration limits, then hold (BRAKE; the start
    of LOITER/RTL/LAND when entered at speed)."""

    def __init__(self, p: np.ndarray, v: np.ndarray, limits: NavLimits, decel_scale: float = 1.0):
        self._brake = Brake(p, v, limits, decel_scale)

    @property
    def done(self) -> bool:
        return self._brake.stopped

    @property
    def position(self) -> np.ndarray:
        return self._brake.p

    def update(self, ap: Autopilot, dt: float) -> Target:
        return self._brake.update(dt)


class GoTo(Behaviour):
    """Fly a straight track to a point; done when the track has arrived and the vehicle is
    within the acceptance radius (or has passed the point, for a pass-through waypoint)."""

    def __init__(
        self,
        start: np.ndarray,
        end: np.ndarray,
        limits: NavLimits,
        radius_m: float,
        initial_speed: float = 0.0,
        end_speed: float = 0.0,
        speed_override: float | None = None,
    ):
        self.track = TrackSegment(start, end, limits, initial_speed, end_speed, speed_override)
        self.radius_m = radius_m
        self.end = self.track.end
        self._arrived = False
        u = self.track.u
        self.travel_heading = math.atan2(u[1], u[0]) if math.hypot(u[0], u[1]) > 0.1 else None

    @property
    def done(self) -> bool:
        return self._arrived

    def update(self, ap: Autopilot, dt: float) -> Target:
        p, v, a = self.track.update(dt)
        if self.track.done and not self._arrived:
            to_end = self.end - ap.p_est
            passed = self.track.end_speed > 0 and float(to_end @ self.track.u) < 0
            self._arrived = passed or float(np.linalg.norm(to_end)) <= self.radius_m
        return p, v, a


class Takeoff(Behaviour):
    """Climb vertically to an altitude above home."""

    def __init__(self, ap: Autopilot, alt_above_home_m: float):
        start = ap.p_est.copy()
        end = np.array([start[0], start[1], ap.home_world[2] + alt_above_home_m])
        if end[2] < start[2]:
            end[2] = start[2]
        self._goto = GoTo(start, end, ap.nav_limits(), radius_m=0.3)
        self.target_alt_m = float(end[2])

    @property
    def done(self) -> bool:
        return self._goto.done

    def update(self, ap: Autopilot, dt: float) -> Target:
        return self._goto.update(ap, dt)


class Land(Behaviour):
    """Descend at the landing speeds, holding the horizontal position, until the land
    detector reports touchdown."""

    def __init__(self, ap: Autopilot, p_xy: np.ndarray | None = None):
        self.xy = (ap.p_est[:2] if p_xy is None else np.asarray(p_xy, dtype=float)[:2]).copy()
        self.vz = min(0.0, float(ap.v_est[2]))
        self._landed = False

    @property
    def done(self) -> bool:
        return self._landed

    def update(self, ap: Autopilot, dt: float) -> Target:
        params = ap.params
        alt = float(ap.p_est[2] - ap.home_world[2])
        high = params["LAND_SPEED_HIGH"] or params["WPNAV_SPEED_DN"]
        speed = (params["LAND_SPEED"] if alt < params["LAND_ALT_LOW"] / 100.0 else high) / 100.0
        accel = ap.nav_limits().accel_z_m_s2
        self.vz += min(max(-speed - self.vz, -accel * dt), accel * dt)
        self._landed = ap.landed
        # Horizontal hold, vertical velocity only (no altitude target near the ground).
        p = np.array([self.xy[0], self.xy[1], float(ap.p_est[2])])
        return p, np.array([0.0, 0.0, self.vz]), _ZERO


class FlyVelocity(Behaviour):
    """GUIDED velocity control; the vehicle stops if no new command comes within the timeout
    (as ArduCopter, 3 s)."""

    TIMEOUT_S = 3.0

    def __init__(self, v_world: np.ndarray, t_s: float, v_now: np.ndarray):
        self.v_target = np.asarray(v_world, dtype=float).copy()
        self.v = np.asarray(v_now, dtype=float).copy()
        self.t_set = t_s

    def update(self, ap: Autopilot, dt: float) -> Target:
        lim = ap.nav_limits()
        goal = self.v_target if ap.t_s - self.t_set <= self.TIMEOUT_S else _ZERO
        dv = goal - self.v
        step = np.array([lim.accel_xy_m_s2, lim.accel_xy_m_s2, lim.accel_z_m_s2]) * dt
        a = np.clip(dv, -step, step) / dt
        self.v = self.v + a * dt
        n = math.hypot(self.v[0], self.v[1])
        self.travel_heading = math.atan2(self.v[1], self.v[0]) if n > 0.5 else None
        return None, self.v.copy(), a


class ReturnToLaunch(Behaviour):
    """ArduCopter's RTL: brake, climb (or descend) to the return altitude, fly home, loiter
    RTL_LOIT_TIME, then descend to RTL_ALT_FINAL or land."""

    def __init__(self, ap: Autopilot):
        self.stage = "brake"
        self._active: Behaviour = BrakeThenHold(ap.p_est, ap.v_est, ap.nav_limits())
        self.return_alt_m = ap.rtl_altitude_m()
        self._loiter_until = 0.0
        self.finished = False

    @property
    def done(self) -> bool:
        return self.finished

    @property
    def travel_heading(self) -> float | None:  # type: ignore[override]
        return self._active.travel_heading

    def _next(self, ap: Autopilot) -> None:
        lim = ap.nav_limits()
        home = ap.home_world
        speed = ap.params["RTL_SPEED"] / 100.0 or None
        p = ap.p_est
        if self.stage == "brake":
            self.stage = "climb"
            start = self._active.position if isinstance(self._active, BrakeThenHold) else p
            self._active = GoTo(start, np.array([start[0], start[1], home[2] + self.return_alt_m]), lim, 0.5)
        elif self.stage == "climb":
            self.stage = "return"
            start = self._active.end if isinstance(self._active, GoTo) else p
            end = np.array([home[0], home[1], start[2]])
            self._active = GoTo(start, end, lim, ap.params["WPNAV_RADIUS"] / 100.0, speed_override=speed)
        elif self.stage == "return":
            self.stage = "loiter"
            self._loiter_until = ap.t_s + ap.params["RTL_LOIT_TIME"] / 1000.0
            self._active = Hold(self._active.end if isinstance(self._active, GoTo) else p)
        elif self.stage == "loiter":
            final_alt = ap.params["RTL_ALT_FINAL"] / 100.0
            if final_alt > 0:
                self.stage = "final"
                start = self._active.p if isinstance(self._active, Hold) else p
                self._active = GoTo(start, np.array([home[0], home[1], home[2] + final_alt]), lim, 0.5)
            else:
                self.stage = "land"
                self._active = Land(ap, home[:2])
        elif self.stage == "final":
            self.stage = "hold"
            self._active = Hold(self._active.end if isinstance(self._active, GoTo) else p)
            self.finished = True
        elif self.stage == "land":
            self.finished = True

    def update(self, ap: Autopilot, dt: float) -> Target:
        target = self._active.update(ap, dt)
        if self.stage == "loiter":
            if ap.t_s >= self._loiter_until:
                self._next(ap)
        elif self._active.done and not self.finished:
            self._next(ap)
        return target


def stop_position(ap: Autopilot) -> np.ndarray:
    return stopping_point(ap.p_est, ap.v_est, ap.nav_limits())
