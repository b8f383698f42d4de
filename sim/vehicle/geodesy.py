"""The geodetic anchor of the local ENU world frame (pymap3d for the conversions)."""

from __future__ import annotations

import numpy as np
import pymap3d
from pydantic import BaseModel, Field


class GeodeticOrigin(BaseModel):
    """WGS84 position of the world origin (the home / take-off point)."""

    lat_deg: float = Field(40.8194, ge=-90, le=90)
    lon_deg: float = Field(-73.9499, ge=-180, le=180)
    alt_m: float = 20.0  # AMSL

    def to_geodetic(self, p_world: np.ndarray) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a world ENU point."""
        lat, lon, alt = pymap3d.enu2geodetic(
            float(p_world[0]), float(p_world[1]), float(p_world[2]), self.lat_deg, self.lon_deg, self.alt_m
        )
        return float(lat), float(lon), float(alt)

    def to_world(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> np.ndarray:
        """World ENU point (m) of a WGS84 position."""
        e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_amsl_m, self.lat_deg, self.lon_deg, self.alt_m)
        return np.array([float(e), float(n), float(u)])
