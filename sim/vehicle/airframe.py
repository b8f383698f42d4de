"""The simulated airframe: a 1.6 kg inspection quadrotor (X layout, 10-inch props) described
with rotorpy's parameter names, so rotorpy's `Multirotor` model can be built from it."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field


class AirframeConfig(BaseModel):
    """Physical parameters of the quadrotor (SI units). Defaults: a 450-size inspection quad
    carrying a stereo sensor head, hover thrust about 45 % of maximum."""

    mass_kg: float = Field(1.6, gt=0)
    inertia_kg_m2: tuple[float, float, float] = (0.018, 0.018, 0.032)  # Ixx, Iyy, Izz
    arm_length_m: float = Field(0.225, gt=0)
    rotor_radius_m: float = Field(0.127, gt=0)
    # Thrust and yaw-moment coefficients (N and N m per (rad/s)^2).
    k_eta: float = Field(9.0e-6, gt=0)
    k_m: float = Field(1.4e-7, gt=0)
    rotor_speed_min_rad_s: float = Field(0.0, ge=0)
    rotor_speed_max_rad_s: float = Field(1000.0, gt=0)
    motor_time_constant_s: float = Field(0.02, gt=0)
    # Aerodynamics (rotorpy's model): parasitic drag (N/(m/s)^2, body axes), rotor drag (H force,
    # kg/rad), induced inflow (kg/rad), translational lift (kg/m).
    drag_coeff_body: tuple[float, float, float] = (0.02, 0.02, 0.04)
    rotor_drag_k_d: float = 1.0e-4
    induced_inflow_k_z: float = 2.0e-4
    translational_lift_k_h: float = 1.0e-3
    aero: bool = True

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        return float(np.sqrt(self.mass_kg * 9.81 / (4 * self.k_eta)))

    @property
    def max_total_thrust_n(self) -> float:
        return 4 * self.k_eta * self.rotor_speed_max_rad_s**2

    @property
    def rotor_disk_area_m2(self) -> float:
        return float(np.pi * self.rotor_radius_m**2)

    def rotorpy_params(self) -> dict:
        """The airframe as rotorpy's `quad_params` dictionary (X layout, rotors 1..4 at
        front-left, front-right, back-right, back-left; alternating spin)."""
        d = self.arm_length_m / np.sqrt(2.0)
        ixx, iyy, izz = self.inertia_kg_m2
        cdx, cdy, cdz = self.drag_coeff_body
        return {
            "mass": self.mass_kg,
            "Ixx": ixx,
            "Iyy": iyy,
            "Izz": izz,
            "Ixy": 0.0,
            "Iyz": 0.0,
            "Ixz": 0.0,
            "num_rotors": 4,
            "rotor_radius": self.rotor_radius_m,
            "rotor_pos": {
                "r1": np.array([d, d, 0.0]),
                "r2": np.array([d, -d, 0.0]),
                "r3": np.array([-d, -d, 0.0]),
                "r4": np.array([-d, d, 0.0]),
            },
            "rotor_directions": np.array([1, -1, 1, -1]),
            "rI": np.zeros(3),
            "c_Dx": cdx,
            "c_Dy": cdy,
            "c_Dz": cdz,
            "k_eta": self.k_eta,
            "k_m": self.k_m,
            "k_d": self.rotor_drag_k_d,
            "k_z": self.induced_inflow_k_z,
            "k_h": self.translational_lift_k_h,
            "k_flap": 0.0,
            "tau_m": self.motor_time_constant_s,
            "rotor_speed_min": self.rotor_speed_min_rad_s,
            "rotor_speed_max": self.rotor_speed_max_rad_s,
            "motor_noise_std": 0.0,
        }
