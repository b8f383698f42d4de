"""Software-in-the-loop simulator: bridge world, quadrotor physics, sensors, and an
autopilot that speaks MAVLink 2 like ArduCopter.

    from sim import Sitl, SimConfig
    with Sitl(SimConfig()) as sitl:             # MAVLink on udp sitl.host:sitl.port
        ...
    sim = Simulation(SimConfig(mavlink=None))   # or fly it directly, no link
    sim.autopilot.set_mode(CopterMode.GUIDED); sim.autopilot.arm(); sim.autopilot.takeoff(10)
    sim.run_for(20.0)

Names are imported on first use, so `import sim.world` stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "SIM_EPOCH_NS": "sim.state",
    "AutopilotStatus": "sim.state",
    "GimbalState": "sim.state",
    "SimSnapshot": "sim.state",
    "VehicleState": "sim.state",
    "ClockConfig": "sim.clock",
    "ClockMode": "sim.clock",
    "FaultConfig": "sim.config",
    "SimConfig": "sim.config",
    "Simulation": "sim.simulation",
    "Sitl": "sim.sitl",
    "SitlError": "sim.sitl",
    "Autopilot": "sim.autopilot.core",
    "AutopilotConfig": "sim.autopilot.core",
    "CopterMode": "sim.autopilot.modes",
    "MavlinkConfig": "sim.autopilot.server",
    "MissionItem": "sim.autopilot.mission",
    "MissionType": "sim.autopilot.mission",
    "GeodeticOrigin": "sim.vehicle.geodesy",
    "VehicleConfig": "sim.vehicle.vehicle",
}

__all__ = [
    "SIM_EPOCH_NS",
    "Autopilot",
    "AutopilotConfig",
    "AutopilotStatus",
    "ClockConfig",
    "ClockMode",
    "CopterMode",
    "FaultConfig",
    "GeodeticOrigin",
    "GimbalState",
    "MavlinkConfig",
    "MissionItem",
    "MissionType",
    "SimConfig",
    "SimSnapshot",
    "Simulation",
    "Sitl",
    "SitlError",
    "VehicleConfig",
    "VehicleState",
]

if TYPE_CHECKING:
    from sim.autopilot.core import Autopilot, AutopilotConfig
    from sim.autopilot.mission import MissionItem, MissionType
    from sim.autopilot.modes import CopterMode
    from sim.autopilot.server import MavlinkConfig
    from sim.clock import ClockConfig, ClockMode
    from sim.config import FaultConfig, SimConfig
    from sim.simulation import Simulation
    from sim.sitl import Sitl, SitlError
    from sim.state import SIM_EPOCH_NS, AutopilotStatus, GimbalState, SimSnapshot, VehicleState
    from sim.vehicle.geodesy import GeodeticOrigin
    from sim.vehicle.vehicle import VehicleConfig


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
