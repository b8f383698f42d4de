"""The simulator's whole configuration, one pydantic model loadable from YAML. Every field
has a working default; a YAML file only needs what it changes."""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import BaseModel, Field, ValidationError

from sim.autopilot.core import AutopilotConfig
from sim.autopilot.link import LinkFaults
from sim.autopilot.server import MavlinkConfig
from sim.clock import ClockConfig
from sim.vehicle.geodesy import GeodeticOrigin
from sim.vehicle.vehicle import VehicleConfig


class FaultConfig(BaseModel):
    """Faults to inject (also settable while running: `Simulation.inject`)."""

    packet_loss_pct: float = Field(0.0, ge=0, le=100)
    latency_ms: float = Field(0.0, ge=0, le=5000)
    gps_loss: bool = False
    battery_drain_factor: float = Field(1.0, ge=0, le=1000)
    wind_speed_m_s: float = Field(0.0, ge=0, le=30)
    wind_from_deg: float = Field(0.0, ge=0, le=360)
    wind_turbulence_m_s: float = Field(0.0, ge=0, le=10)

    def link(self) -> LinkFaults:
        return LinkFaults(loss_pct=self.packet_loss_pct, latency_ms=self.latency_ms)


class SimConfig(BaseModel):
    seed: int = 0
    origin: GeodeticOrigin = Field(default_factory=GeodeticOrigin)
    clock: ClockConfig = Field(default_factory=ClockConfig)
    vehicle: VehicleConfig = Field(default_factory=VehicleConfig)
    autopilot: AutopilotConfig = Field(default_factory=AutopilotConfig)
    mavlink: MavlinkConfig | None = Field(default_factory=MavlinkConfig)  # None = no MAVLink link
    faults: FaultConfig = Field(default_factory=FaultConfig)

    @classmethod
    def from_yaml(cls, path: str | Path) -> SimConfig:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read simulator config: {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path}: simulator config must be a mapping, got {type(data).__name__}")
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise ValueError(f"{path}: invalid simulator config:\n{exc}") from exc

    def to_yaml(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False))
