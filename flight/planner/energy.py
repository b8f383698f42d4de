"""Flight time and energy of paths, from the vehicle model in `VehicleConfig`.

Assumptions (all in VehicleConfig): the vehicle flies each segment at the commanded speed,
limited by the climb and descent rates; it stops at every vertex where the path turns by
more than STOP_TURN_DEG (costing speed / acceleration seconds at hover power); electrical
power is hover power x (1 + k_v v^2) plus the potential-energy rate of climbing divided by
the climb efficiency (descending recovers nothing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flight.config import VehicleConfig

GRAVITY_M_S2 = 9.81
STOP_TURN_DEG = 20.0


@dataclass
class Cost:
    time_s: float = 0.0
    energy_wh: float = 0.0
    length_m: float = 0.0

    def __add__(self, other: Cost) -> Cost:
        return Cost(
            self.time_s + other.time_s, self.energy_wh + other.energy_wh, self.length_m + other.length_m
        )


def hover_cost(vehicle: VehicleConfig, seconds: float) -> Cost:
    return Cost(seconds, vehicle.hover_power_w * seconds / 3600.0, 0.0)


def path_cost(points: np.ndarray, speed_m_s: float, vehicle: VehicleConfig) -> Cost:
    """Time, energy and length of flying a polyline (N, 3), stopping at sharp turns and at the end."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) < 2:
        return Cost()
    d = np.diff(p, axis=0)
    length = np.linalg.norm(d, axis=1)
    dz = d[:, 2]
    t = np.maximum.reduce(
        [
            length / speed_m_s,
            np.maximum(dz, 0) / vehicle.climb_speed_m_s,
            np.maximum(-dz, 0) / vehicle.descent_speed_m_s,
        ]
    )
    v = np.where(t > 0, length / np.maximum(t, 1e-9), 0.0)
    power = vehicle.hover_power_w * (1.0 + vehicle.speed_power_coeff_per_m2_s2 * v**2)
    climb_w = np.where(t > 0, vehicle.mass_kg * GRAVITY_M_S2 * np.maximum(dz, 0) / np.maximum(t, 1e-9), 0.0)
    energy_j = float(np.sum((power + climb_w / vehicle.climb_efficiency) * t))
    # stops: at sharp turns and once at the end of the path
    u = d / np.maximum(length[:, None], 1e-9)
    cos_turn = np.einsum("ij,ij->i", u[:-1], u[1:])
    stops = int(np.sum(cos_turn < np.cos(np.radians(STOP_TURN_DEG)))) + 1
    t_stop = stops * speed_m_s / vehicle.accel_m_s2
    return Cost(
        float(t.sum()) + t_stop,
        energy_j / 3600.0 + vehicle.hover_power_w * t_stop / 3600.0,
        float(length.sum()),
    )


def vertical_cost(height_m: float, vehicle: VehicleConfig, up: bool) -> Cost:
    """Take-off climb or landing descent."""
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, height_m]])
    return path_cost(
        pts if up else pts[::-1], vehicle.climb_speed_m_s if up else vehicle.descent_speed_m_s, vehicle
    )
