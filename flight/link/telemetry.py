"""Telemetry recording next to the flight log: `LOG/mav0/telemetry/data.csv` with the columns
of `flightlog.TelemetryRecord` (read back by `flightlog.FlightLog.table("telemetry")`).

When that file already exists (the simulator's recorder, or the sensor head, writes its own
telemetry there), the link's copy goes to `LOG/mav0/telemetry_gcs/data.csv` instead. Every
row is flushed when written, so a killed process loses at most the row being written.
Timestamps are the ground station's clock (ns since the epoch) at reception.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import IO

import numpy as np

from flight.geo import geodetic_to_enu
from flight.link.connection import VehicleState
from flight.structure import Anchor
from flightlog import TelemetryRecord
from flightlog.writer import TELEMETRY_HEADER


class TelemetryCsv:
    def __init__(self, log_dir: Path | str, name: str = "telemetry"):
        root = Path(log_dir) / "mav0"
        path = root / name / "data.csv"
        if path.exists():
            path = root / f"{name}_gcs" / "data.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        new = not path.exists()
        self.path = path
        self._f: IO[str] = path.open("a", buffering=1)
        if new:
            self._f.write(TELEMETRY_HEADER + "\n")
            self._f.flush()
        self.rows = 0

    def write(self, record: TelemetryRecord) -> None:
        self._f.write(",".join(_fmt(v) for v in asdict(record).values()) + "\n")
        self._f.flush()
        self.rows += 1

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


def enu_position(state: VehicleState, anchor: Anchor, home_z_m: float | None = None) -> np.ndarray:
    """The vehicle's world ENU position (NaN until a position arrived). With `home_z_m` (the
    world z of home), z is home_z_m + the altitude above home the vehicle reports: the frame the
    mission is flown in, free of the GPS altitude bias that AMSL carries."""
    if not all(math.isfinite(v) for v in (state.lat_deg, state.lon_deg, state.alt_amsl_m)):
        return np.full(3, np.nan)
    p = geodetic_to_enu(np.array([[state.lat_deg, state.lon_deg, state.alt_amsl_m]]), anchor)[0]
    if home_z_m is not None and math.isfinite(state.relative_alt_m):
        p[2] = home_z_m + state.relative_alt_m
    return p


def record_from_state(
    state: VehicleState, anchor: Anchor, t_ns: int | None = None, home_z_m: float | None = None
) -> TelemetryRecord:
    p = enu_position(state, anchor, home_z_m)
    vn, ve, vd = state.v_ned_m_s
    return TelemetryRecord(
        timestamp=int(time.time_ns() if t_ns is None else t_ns),
        lat_deg=float(state.lat_deg),
        lon_deg=float(state.lon_deg),
        alt_amsl_m=float(state.alt_amsl_m),
        x_enu_m=float(p[0]),
        y_enu_m=float(p[1]),
        z_enu_m=float(p[2]),
        vx_enu_m_s=float(ve),
        vy_enu_m_s=float(vn),
        vz_enu_m_s=float(-vd),
        roll_rad=float(state.roll_rad),
        pitch_rad=float(state.pitch_rad),
        yaw_enu_rad=float(math.atan2(math.cos(state.yaw_ned_rad), math.sin(state.yaw_ned_rad)))
        if math.isfinite(state.yaw_ned_rad)
        else math.nan,
        battery_voltage_v=float(state.battery_voltage_v),
        battery_remaining_pct=float(state.battery_pct),
        mode=state.mode,
        armed=int(state.armed),
        gps_fix_type=int(state.gps_fix_type),
        satellites=int(state.satellites),
        mission_seq=int(state.mission_current),
    )
