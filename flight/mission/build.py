"""Mission items of one sortie: take-off, transits, inspection passes with camera pointing and
capture, and the landing.

Item order follows ArduPilot's mission semantics: the DO/CONDITION items after a NAV item run
once that waypoint is reached, while the vehicle heads for the next one. So a pass is

    [CONDITION_YAW + gimbal pitch]    run at the last transit waypoint: turn during the approach
    NAV_WAYPOINT pass start (hold settle_s)
    DO_CHANGE_SPEED inspection speed, DO_SET_CAM_TRIGG_DIST d (trigger at once)
    NAV_WAYPOINT ... (pointing items after a waypoint where the pointing changes)
    NAV_WAYPOINT pass end
    DO_SET_CAM_TRIGG_DIST 0
    (DO_CHANGE_SPEED transit speed, when the transit that follows is long)

ArduCopter keeps a CONDITION_YAW heading over later waypoints only with WP_YAW_BEHAVIOR = 0
(flight/link sets it); PX4 takes the heading from NAV_WAYPOINT param4, written for PX4 only.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flight.config import PlannerConfig
from flight.geo import enu_to_geodetic, yaw_enu_to_heading_deg
from flight.mission.items import FRAME_GLOBAL_RELATIVE_ALT, FRAME_MISSION, MissionItem
from flight.planner.passes import Pass
from flight.planner.route import Sortie
from flight.structure import Anchor

NAN = float("nan")


class ItemBuilder:
    def __init__(self, anchor: Anchor, home_enu: np.ndarray, cfg: PlannerConfig):
        self.anchor = anchor
        self.home = np.asarray(home_enu, dtype=np.float64)
        self.cfg = cfg
        self.home_lla = enu_to_geodetic(self.home[None], anchor)[0]
        self.items: list[MissionItem] = []
        self._yaw_deg: float | None = None
        self._pitch_deg: float | None = None
        self._roi = False
        self._speed: float | None = None

    # ------------------------------------------------------------ helpers
    def _lla(self, p: np.ndarray) -> tuple[float, float, float]:
        lat, lon, _ = enu_to_geodetic(np.asarray(p)[None], self.anchor)[0]
        return float(lat), float(lon), float(p[2] - self.home[2])

    def waypoint(self, p: np.ndarray, hold_s: float = 0.0, heading_deg: float = NAN) -> None:
        lat, lon, alt = self._lla(p)
        yaw = heading_deg if self.cfg.firmware == "px4" else NAN
        self.items.append(
            MissionItem(
                mavlink.MAV_CMD_NAV_WAYPOINT,
                FRAME_GLOBAL_RELATIVE_ALT,
                float(hold_s),
                float(self.cfg.acceptance_radius_m),
                0.0,
                yaw,
                lat,
                lon,
                alt,
            )
        )

    def speed(self, v: float) -> None:
        if self._speed is not None and abs(self._speed - v) < 1e-9:
            return
        self._speed = float(v)
        self.items.append(
            MissionItem(mavlink.MAV_CMD_DO_CHANGE_SPEED, FRAME_MISSION, 1.0, float(v), -1.0, 0.0)
        )

    def point(self, yaw_rad: float, pitch_rad: float, roi: np.ndarray | None = None) -> None:
        """Camera pointing for what follows: a region of interest, or a heading and gimbal pitch."""
        if roi is not None and np.all(np.isfinite(roi)):
            lat, lon, alt = self._lla(roi)
            self.items.append(
                MissionItem(
                    mavlink.MAV_CMD_DO_SET_ROI_LOCATION,
                    FRAME_GLOBAL_RELATIVE_ALT,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    lat,
                    lon,
                    alt,
                )
            )
            self._roi = True
            self._yaw_deg = self._pitch_deg = None
            return
        if self._roi:
            self.items.append(MissionItem(mavlink.MAV_CMD_DO_SET_ROI_NONE, FRAME_MISSION))
            self._roi = False
            self._yaw_deg = self._pitch_deg = None
        heading = float(np.round(yaw_enu_to_heading_deg(yaw_rad), 3)) % 360.0
        pitch = float(np.round(np.degrees(pitch_rad), 3))
        if self.cfg.firmware == "ardupilot" and (
            self._yaw_deg is None or abs(heading - self._yaw_deg) > 1e-6
        ):
            self.items.append(
                MissionItem(mavlink.MAV_CMD_CONDITION_YAW, FRAME_MISSION, heading, 0.0, 0.0, 0.0)
            )
            self._yaw_deg = heading
        if self._pitch_deg is None or abs(pitch - self._pitch_deg) > 1e-6:
            if self.cfg.gimbal_command == "gimbal_manager":
                self.items.append(
                    MissionItem(
                        mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                        FRAME_MISSION,
                        pitch,
                        0.0,
                        NAN,
                        NAN,
                        0.0,
                        0.0,
                        0.0,
                    )
                )
            else:
                self.items.append(
                    MissionItem(
                        mavlink.MAV_CMD_DO_MOUNT_CONTROL,
                        FRAME_MISSION,
                        pitch,
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                        float(mavlink.MAV_MOUNT_MODE_MAVLINK_TARGETING),
                    )
                )
            self._pitch_deg = pitch

    def capture(self, trigger_m: float, speed_m_s: float) -> None:
        if self.cfg.capture_command == "trigger_distance":
            self.items.append(
                MissionItem(
                    mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
                    FRAME_MISSION,
                    float(trigger_m),
                    0.0,
                    1.0 if trigger_m > 0 else 0.0,
                    0.0,
                )
            )
        elif trigger_m > 0:
            interval = trigger_m / speed_m_s
            self.items.append(
                MissionItem(
                    mavlink.MAV_CMD_IMAGE_START_CAPTURE, FRAME_MISSION, 0.0, float(interval), 0.0, 0.0
                )
            )
        else:
            self.items.append(MissionItem(mavlink.MAV_CMD_IMAGE_STOP_CAPTURE, FRAME_MISSION))

    # ------------------------------------------------------------- pieces
    def takeoff(self, altitude_m: float) -> None:
        lat, lon, _ = (float(v) for v in self.home_lla)
        self.items.append(
            MissionItem(
                mavlink.MAV_CMD_NAV_TAKEOFF,
                FRAME_GLOBAL_RELATIVE_ALT,
                0.0,
                0.0,
                0.0,
                NAN,
                lat,
                lon,
                float(altitude_m),
            )
        )

    def flight_pass(self, p: Pass) -> None:
        """The pass from its start (the transit has just arrived before it)."""
        heading = yaw_enu_to_heading_deg(p.yaw)
        self.point(float(p.yaw[0]), float(p.pitch[0]), p.roi[0])
        self.waypoint(p.points[0], hold_s=self.cfg.settle_s, heading_deg=float(heading[0]))
        self.speed(p.speed_m_s)
        self.capture(p.trigger_m, p.speed_m_s)
        for k in range(1, len(p.points)):
            h = float(heading[min(k, len(heading) - 1)])
            self.waypoint(p.points[k], heading_deg=h)
            if k < len(p.points) - 1:
                changed = (
                    abs(p.yaw[k] - p.yaw[k - 1]) > 1e-9
                    or abs(p.pitch[k] - p.pitch[k - 1]) > 1e-9
                    or np.any(np.isfinite(p.roi[k]))
                    or np.any(np.isfinite(p.roi[k - 1]))
                )
                if changed:
                    self.point(float(p.yaw[k]), float(p.pitch[k]), p.roi[k])
        self.capture(0.0, p.speed_m_s)

    def land(self) -> None:
        if self.cfg.end_action == "rtl":
            self.items.append(MissionItem(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, FRAME_MISSION))
            return
        lat, lon, _ = (float(v) for v in self.home_lla)
        self.items.append(
            MissionItem(
                mavlink.MAV_CMD_NAV_LAND, FRAME_GLOBAL_RELATIVE_ALT, 0.0, 0.0, 0.0, NAN, lat, lon, 0.0
            )
        )


def sortie_items(
    sortie: Sortie, anchor: Anchor, home_enu: np.ndarray, cfg: PlannerConfig
) -> list[MissionItem]:
    """The mission items of one sortie (without ArduPilot's home item 0)."""
    b = ItemBuilder(anchor, home_enu, cfg)
    for leg in sortie.legs:
        if leg.kind == "takeoff":
            b.takeoff(float(leg.points[-1][2] - b.home[2]))
            b.speed(cfg.transit_speed_m_s)
        elif leg.kind == "transit":
            b.speed(leg.speed_m_s)
            for p in leg.points[1:-1]:
                b.waypoint(p)
            if leg.approach_speed_m_s is not None and len(leg.points) > 2:
                b.speed(leg.approach_speed_m_s)  # from the last transit waypoint on
            if leg is sortie.legs[-2]:  # the way home: its end is the point above home
                b.waypoint(leg.points[-1])
        elif leg.kind == "pass":
            b.flight_pass(leg.pass_)  # type: ignore[arg-type]
        elif leg.kind == "land":
            b.land()
    return b.items


def pass_item_count(p: Pass, anchor: Anchor, home_enu: np.ndarray, cfg: PlannerConfig) -> int:
    """Mission items one pass needs on its own (its pointing set afresh)."""
    b = ItemBuilder(anchor, home_enu, cfg)
    b.flight_pass(p)
    return len(b.items)
