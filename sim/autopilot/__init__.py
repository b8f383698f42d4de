"""The ArduCopter-like autopilot: flight logic (`Autopilot`) and its MAVLink 2 server."""

from sim.autopilot.core import Autopilot, AutopilotConfig, StatusText
from sim.autopilot.link import LinkFaults
from sim.autopilot.mission import MissionItem, MissionStore, MissionType
from sim.autopilot.modes import CopterMode
from sim.autopilot.params import PARAM_SPECS, ParamError, ParamStore
from sim.autopilot.server import MavlinkConfig, MavlinkServer

__all__ = [
    "PARAM_SPECS",
    "Autopilot",
    "AutopilotConfig",
    "CopterMode",
    "LinkFaults",
    "MavlinkConfig",
    "MavlinkServer",
    "MissionItem",
    "MissionStore",
    "MissionType",
    "ParamError",
    "ParamStore",
    "StatusText",
]
