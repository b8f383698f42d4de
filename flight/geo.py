"""World ENU (m, origin at the structure's anchor) <-> WGS84 (deg, AMSL m), and ENU <-> MAVLink
heading conventions. The only place flight/ converts between the frames."""

from __future__ import annotations

import numpy as np
import pymap3d

from flight.structure import Anchor


def enu_to_geodetic(p_enu: np.ndarray, anchor: Anchor) -> np.ndarray:
    """(N, 3) lat_deg, lon_deg, alt_amsl_m of world ENU points (N, 3)."""
    p = np.asarray(p_enu, dtype=np.float64).reshape(-1, 3)
    lat, lon, alt = pymap3d.enu2geodetic(
        p[:, 0], p[:, 1], p[:, 2], anchor.lat_deg, anchor.lon_deg, anchor.alt_m
    )
    return np.stack([np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt)], axis=1)


def geodetic_to_enu(lla: np.ndarray, anchor: Anchor) -> np.ndarray:
    """(N, 3) world ENU of points given as (lat_deg, lon_deg, alt_amsl_m) rows."""
    g = np.asarray(lla, dtype=np.float64).reshape(-1, 3)
    e, n, u = pymap3d.geodetic2enu(g[:, 0], g[:, 1], g[:, 2], anchor.lat_deg, anchor.lon_deg, anchor.alt_m)
    return np.stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)], axis=1)


def yaw_enu_to_heading_deg(yaw_enu_rad: float | np.ndarray) -> np.ndarray:
    """Compass heading (deg, 0 = north, clockwise, in [0, 360)) of an ENU yaw angle."""
    return np.mod(90.0 - np.degrees(yaw_enu_rad), 360.0)


def heading_deg_to_yaw_enu(heading_deg: float | np.ndarray) -> np.ndarray:
    """ENU yaw (rad, 0 = east, counter-clockwise, in (-pi, pi]) of a compass heading."""
    yaw = np.radians(90.0 - np.asarray(heading_deg, dtype=np.float64))
    return np.arctan2(np.sin(yaw), np.cos(yaw))
