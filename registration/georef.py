"""Georeferencing: the world frame is local ENU at the mission home; pymap3d maps it to WGS84."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pymap3d

from flightlog import FlightLog, LogError
from registration.config import GeorefConfig


@dataclass(frozen=True)
class GeoAnchor:
    """WGS84 of the world origin (alt above mean sea level, as the log stores it)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    source: str

    def to_wgs84(self, p_world: np.ndarray) -> np.ndarray:
        """(N, 3) lat_deg, lon_deg, alt_m of ENU points (N, 3)."""
        p = np.asarray(p_world, dtype=np.float64).reshape(-1, 3)
        lat, lon, alt = pymap3d.enu2geodetic(
            p[:, 0], p[:, 1], p[:, 2], self.lat_deg, self.lon_deg, self.alt_m
        )
        return np.stack([np.asarray(lat), np.asarray(lon), np.asarray(alt)], axis=1)

    def to_world(self, lat_deg, lon_deg, alt_m) -> np.ndarray:
        e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, self.lat_deg, self.lon_deg, self.alt_m)
        return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1)


def _checked(path, lat, lon, alt, source: str) -> GeoAnchor:
    try:
        vals = float(lat), float(lon), float(alt)
    except (TypeError, ValueError) as exc:
        raise LogError(path, f"geodetic anchor is not numeric: {lat!r}, {lon!r}, {alt!r}") from exc
    if not all(np.isfinite(vals)) or not (-90 <= vals[0] <= 90 and -180 <= vals[1] <= 180):
        raise LogError(path, f"geodetic anchor out of range: {vals}")
    return GeoAnchor(*vals, source=source)


def anchor_of(flight: FlightLog, cfg: GeorefConfig | None = None) -> GeoAnchor:
    """From the configuration if set, else meta.yaml's `anchor`, else mission.plan's planned home."""
    cfg = cfg or GeorefConfig()
    if cfg.lat_deg is not None and cfg.lon_deg is not None:
        return _checked("config", cfg.lat_deg, cfg.lon_deg, cfg.alt_m or 0.0, "config")
    anchor = flight.meta.get("anchor") if isinstance(flight.meta, dict) else None
    if isinstance(anchor, dict):
        return _checked(
            flight.root / "meta.yaml",
            anchor.get("lat_deg"),
            anchor.get("lon_deg"),
            anchor.get("alt_m", 0.0),
            "meta.yaml",
        )
    plan = flight.mission_plan_path
    if plan is not None:
        try:
            home = json.loads(plan.read_text())["mission"]["plannedHomePosition"]
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise LogError(plan, f"no mission.plannedHomePosition: {exc}") from exc
        if not isinstance(home, list) or len(home) < 3:
            raise LogError(plan, "mission.plannedHomePosition must be [lat, lon, alt]")
        return _checked(plan, home[0], home[1], home[2], "mission.plan")
    raise LogError(flight.root, "no geodetic anchor: meta.yaml has no 'anchor' and there is no mission.plan")
