"""Frame conversions at the MAVLink boundary: world ENU / body FLU inside, NED / FRD on the
wire; compass headings (clockwise from north) against ENU yaw (counter-clockwise from east)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

# x_ned = R_NED_ENU @ x_enu ; x_flu = R_FLU_FRD @ x_frd (both proper rotations, own inverses)
R_NED_ENU = Rotation.from_matrix([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
R_FLU_FRD = Rotation.from_matrix([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
_FLIP_YZ = np.array([1.0, -1.0, -1.0])


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    return np.array([v[1], v[0], -v[2]])


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    return np.array([v[1], v[0], -v[2]])


def flu_to_frd(v: np.ndarray) -> np.ndarray:
    return v * _FLIP_YZ


def attitude_ned_frd(R_world_body: Rotation) -> Rotation:
    """Body FRD -> NED rotation from body FLU -> world ENU."""
    return R_NED_ENU * R_world_body * R_FLU_FRD


def euler_ned(R_world_body: Rotation) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad as MAVLink ATTITUDE reports them."""
    yaw, pitch, roll = attitude_ned_frd(R_world_body).as_euler("ZYX")
    return float(roll), float(pitch), float(yaw)


def compass_deg(yaw_enu_rad: float) -> float:
    """Compass heading in [0, 360) of an ENU yaw."""
    return (90.0 - math.degrees(yaw_enu_rad)) % 360.0


def enu_yaw_from_compass(heading_deg: float) -> float:
    return math.radians(90.0 - heading_deg)
