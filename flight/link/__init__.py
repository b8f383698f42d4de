"""Flying over MAVLink (pymavlink): connection and heartbeat watch, mission/fence/rally upload
with retries and read-back, preflight checks, arming and start, live display, Ctrl-C -> RTL,
telemetry recording and the flight report."""

from flight.link.connection import VehicleLink, VehicleState
from flight.link.errors import (
    CommandFailedError,
    LinkError,
    LinkLostError,
    MissionRejectedError,
    MissionTransferError,
    PreflightError,
)
from flight.link.runner import FlightReport, MissionRunner, SortieResult, load_sorties
from flight.link.transfer import clear, download, upload, upload_verified

__all__ = [
    "CommandFailedError",
    "FlightReport",
    "LinkError",
    "LinkLostError",
    "MissionRejectedError",
    "MissionRunner",
    "MissionTransferError",
    "PreflightError",
    "SortieResult",
    "VehicleLink",
    "VehicleState",
    "clear",
    "download",
    "load_sorties",
    "upload",
    "upload_verified",
]
