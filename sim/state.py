"""What the simulator shares each physics step: the contract between the vehicle and
autopilot (sim/vehicle, sim/autopilot) and the world, sensors and recorder
(sim/world, sim/sensors, sim/recording).

Listeners registered on the simulation are called after every physics step with
a `SimSnapshot`. Frames: world local ENU (m), body FLU; see docs/interfaces.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

# Simulated time starts here in lockstep runs, so seeded runs are repeatable
# (2026-01-01T00:00:00Z). Wall-clock runs start at the current time instead.
SIM_EPOCH_NS = 1_767_225_600_000_000_000


@dataclass
class VehicleState:
    """True rigid-body state of the vehicle (centre of mass)."""

    p_world: np.ndarray  # (3,) m, ENU
    v_world: np.ndarray  # (3,) m/s
    a_world: np.ndarray  # (3,) m/s^2, true linear acceleration (gravity not included)
    R_world_body: Rotation  # body FLU -> world ENU
    omega_body: np.ndarray  # (3,) rad/s, angular velocity in the body frame
    alpha_body: np.ndarray  # (3,) rad/s^2, angular acceleration in the body frame


@dataclass
class GimbalState:
    """The 2-axis gimbal carrying the sensor head (earth-stabilised, roll 0)."""

    pitch_rad: float = 0.0  # head pitch above the horizon, positive up (+pi/2 = straight up)
    yaw_rad: float = 0.0  # head yaw relative to the vehicle heading, counter-clockwise
    pitch_rate_rad_s: float = 0.0
    yaw_rate_rad_s: float = 0.0


@dataclass
class AutopilotStatus:
    """What the autopilot would report (for telemetry in the log)."""

    mode: str = "STABILIZE"
    armed: bool = False
    mission_seq: int = -1
    battery_voltage_v: float = float("nan")
    battery_remaining_pct: float = float("nan")
    gps_fix_type: int = 0
    satellites: int = 0
    lat_deg: float = float("nan")
    lon_deg: float = float("nan")
    alt_amsl_m: float = float("nan")
    camera_trigger_distance_m: float = 0.0  # DO_SET_CAM_TRIGG_DIST (0 = off)
    landed: bool = True


@dataclass
class SimSnapshot:
    t_ns: int  # simulated time, ns since the epoch
    vehicle: VehicleState
    gimbal: GimbalState = field(default_factory=GimbalState)
    autopilot: AutopilotStatus = field(default_factory=AutopilotStatus)


StepListener = Callable[[SimSnapshot], None]
# The world tells the GPS model how much of the sky is visible at a point (1 open, 0 blocked),
# e.g. under the deck. The vehicle's GPS loses its fix below a visibility threshold.
SkyVisibility = Callable[[np.ndarray], float]
