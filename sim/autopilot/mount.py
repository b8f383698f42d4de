"""Gimbal (mount) control: angles from DO_GIMBAL_MANAGER_PITCHYAW / DO_MOUNT_CONTROL, or
pointing at a region of interest; turns them into targets for the vehicle's gimbal.

Conventions: MAVLink gives pitch in degrees positive up and yaw in degrees positive to the
right (clockwise), in the vehicle frame or, with the yaw-lock flags, relative to north. The
gimbal model takes pitch above the horizon and yaw relative to the vehicle, counter-clockwise,
in radians.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from sim.vehicle.control import wrap_pi
from sim.vehicle.gimbal import Gimbal


class MountMode(enum.Enum):
    NEUTRAL = "neutral"
    ANGLES = "angles"
    ROI = "roi"


class MountControl:
    def __init__(self, gimbal: Gimbal):
        self.gimbal = gimbal
        self.mode = MountMode.NEUTRAL
        self.pitch_rad = 0.0
        self.yaw_rel_rad = 0.0  # used when yaw is not earth-locked
        self.yaw_earth_rad: float | None = None  # ENU heading the head keeps when locked
        self.roi_world: np.ndarray | None = None

    def neutral(self) -> None:
        self.mode, self.pitch_rad, self.yaw_rel_rad, self.yaw_earth_rad = MountMode.NEUTRAL, 0.0, 0.0, None

    def set_angles(self, pitch_deg: float | None, yaw_deg: float | None, yaw_earth_frame: bool) -> None:
        """MAVLink angles; a None (NaN on the wire) component keeps its current value."""
        self.mode = MountMode.ANGLES
        if pitch_deg is not None:
            self.pitch_rad = math.radians(pitch_deg)
        if yaw_deg is not None:
            if yaw_earth_frame:
                self.yaw_earth_rad = wrap_pi(math.pi / 2 - math.radians(yaw_deg))
            else:
                self.yaw_earth_rad = None
                self.yaw_rel_rad = -math.radians(yaw_deg)

    def point_at(self, roi_world: np.ndarray | None) -> None:
        if roi_world is None:
            if self.mode is MountMode.ROI:
                self.neutral()
            self.roi_world = None
            return
        self.mode = MountMode.ROI
        self.roi_world = np.asarray(roi_world, dtype=float).copy()

    def update(self, p_vehicle: np.ndarray, vehicle_yaw_rad: float) -> None:
        if self.mode is MountMode.ROI and self.roi_world is not None:
            d = self.roi_world - p_vehicle
            horizontal = math.hypot(d[0], d[1])
            pitch = math.atan2(d[2], horizontal)
            yaw_rel = wrap_pi(math.atan2(d[1], d[0]) - vehicle_yaw_rad) if horizontal > 0.5 else 0.0
            self.gimbal.set_target(pitch, yaw_rel)
        elif self.yaw_earth_rad is not None:
            self.gimbal.set_target(self.pitch_rad, wrap_pi(self.yaw_earth_rad - vehicle_yaw_rad))
        else:
            self.gimbal.set_target(self.pitch_rad, self.yaw_rel_rad)
