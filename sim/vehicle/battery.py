"""Lithium-polymer battery: open-circuit voltage from state of charge, sag under load
through the internal resistance, drain from the electrical power the rotors draw."""

from __future__ import annotations

import bisect
import math

from pydantic import BaseModel, Field

AIR_DENSITY_KG_M3 = 1.225

# Resting LiPo cell voltage against state of charge (0..1), a typical discharge curve.
_SOC_POINTS = (0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00)
_CELL_OCV_V = (3.27, 3.50, 3.61, 3.69, 3.73, 3.77, 3.80, 3.84, 3.90, 3.98, 4.08, 4.20)


class BatteryConfig(BaseModel):
    cells: int = Field(4, ge=1, le=14)
    capacity_mah: float = Field(5000.0, gt=0)
    internal_resistance_ohm: float = Field(0.025, ge=0)  # whole pack
    initial_soc: float = Field(1.0, gt=0, le=1)
    avionics_current_a: float = Field(1.5, ge=0)  # flight controller, sensor head, radios
    # Electrical-to-induced power efficiency of motor, ESC and propeller (figure of merit).
    propulsion_efficiency: float = Field(0.55, gt=0, le=1)
    drain_factor: float = Field(1.0, ge=0)  # fault injection: multiplies the charge drawn


class Battery:
    """Integrates charge drawn; reports terminal voltage, current and remaining capacity."""

    def __init__(self, config: BatteryConfig, rotor_disk_area_m2: float):
        self.cfg = config
        self.drain_factor = config.drain_factor
        self._induced_power_coeff = 1.0 / math.sqrt(2.0 * AIR_DENSITY_KG_M3 * rotor_disk_area_m2)
        self.consumed_mah = (1.0 - config.initial_soc) * config.capacity_mah
        self.current_a = config.avionics_current_a
        self.voltage_v = self.open_circuit_voltage_v

    @property
    def soc(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.cfg.capacity_mah)

    @property
    def remaining_pct(self) -> float:
        return 100.0 * self.soc

    @property
    def open_circuit_voltage_v(self) -> float:
        soc = self.soc
        i = min(max(bisect.bisect_right(_SOC_POINTS, soc), 1), len(_SOC_POINTS) - 1)
        s0, s1 = _SOC_POINTS[i - 1], _SOC_POINTS[i]
        v0, v1 = _CELL_OCV_V[i - 1], _CELL_OCV_V[i]
        return self.cfg.cells * (v0 + (v1 - v0) * (min(soc, 1.0) - s0) / (s1 - s0))

    @property
    def cell_voltages_v(self) -> list[float]:
        return [self.voltage_v / self.cfg.cells] * self.cfg.cells

    def update(self, rotor_thrusts_n: list[float], dt_s: float) -> None:
        """Draw the current for rotor thrusts (N, one per rotor) over dt."""
        induced_power_w = sum(max(t, 0.0) ** 1.5 for t in rotor_thrusts_n) * self._induced_power_coeff
        power_w = induced_power_w / self.cfg.propulsion_efficiency
        ocv = self.open_circuit_voltage_v
        # Terminal voltage V = OCV - I R with P = V I: solve I R^2... for I.
        r = self.cfg.internal_resistance_ohm
        if r > 0:
            disc = ocv * ocv - 4.0 * r * power_w
            motor_current = (ocv - math.sqrt(max(disc, 0.0))) / (2.0 * r)
        else:
            motor_current = power_w / ocv
        self.current_a = motor_current + self.cfg.avionics_current_a
        self.voltage_v = max(0.0, ocv - self.current_a * r)
        self.consumed_mah += self.current_a * self.drain_factor * dt_s / 3.6
