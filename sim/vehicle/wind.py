"""Wind at the vehicle: a mean wind plus turbulence.

Turbulence is a first-order Gauss-Markov gust per axis with the low-altitude Dryden length
scales (MIL-F-8785C: L_u = L_v = h / (0.177 + 0.000823 h)^1.2, L_w = h, in feet) and
correlation time L / V, its standard deviation exactly `turbulence_m_s` horizontally and half
of it vertically. (rotorpy's `DrydenGust` fixes the airspeed V to 1 m/s and its output
variance depends on the update rate, so its sigma is not the gust's standard deviation.)
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, Field

_FT = 3.281


class WindConfig(BaseModel):
    speed_m_s: float = Field(0.0, ge=0, le=30)
    from_deg: float = Field(0.0, ge=-360, le=360)  # compass direction the wind blows from
    turbulence_m_s: float = Field(0.0, ge=0, le=10)  # gust standard deviation, horizontal
    reference_altitude_m: float = Field(10.0, gt=0)  # sets the Dryden length scales
    update_rate_hz: float = Field(20.0, gt=0)

    def mean_world(self) -> np.ndarray:
        """Mean wind velocity in world ENU (m/s): air moving away from `from_deg`."""
        a = math.radians(self.from_deg)
        return -self.speed_m_s * np.array([math.sin(a), math.cos(a), 0.0])

    def correlation_times_s(self) -> np.ndarray:
        h_ft = self.reference_altitude_m * _FT
        l_uv = h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 / _FT
        airspeed = max(self.speed_m_s, 1.0)
        return np.array([l_uv, l_uv, self.reference_altitude_m]) / airspeed


class WindModel:
    def __init__(self, config: WindConfig, seed: int):
        self.seed = seed
        self.set_config(config)

    def set_config(self, config: WindConfig) -> None:
        """(Re)start with a new configuration; the gust sequence restarts from the seed."""
        self.cfg = config
        self._rng = np.random.default_rng([self.seed, 0x57494E44])
        self._mean = config.mean_world()
        self._period_s = 1.0 / config.update_rate_hz
        self._phi = np.exp(-self._period_s / config.correlation_times_s())
        self._sigma = config.turbulence_m_s * np.array([1.0, 1.0, 0.5])
        self._gust = self._sigma * self._rng.standard_normal(3)  # stationary start
        self._next_s = 0.0
        self.wind_world = self._mean + self._gust

    def update(self, t_s: float) -> np.ndarray:
        """Wind velocity (world ENU, m/s) at sim time t; held between updates."""
        if self.cfg.turbulence_m_s > 0 and t_s >= self._next_s - 1e-9:
            self._next_s = max(self._next_s + self._period_s, t_s)
            self._gust = self._phi * self._gust + np.sqrt(1.0 - self._phi**2) * self._sigma * (
                self._rng.standard_normal(3)
            )
            self.wind_world = self._mean + self._gust
        return self.wind_world
