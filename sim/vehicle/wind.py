"""Wind at the vehicle: a mean wind plus Dryden turbulence (rotorpy's `DrydenGust`).

rotorpy's gust model draws from numpy's global random state; to keep runs repeatable with a
seed and to leave other users of the global state alone, the model runs on its own saved
`np.random` state, swapped in around each update. rotorpy's Dryden module imports torch
(seconds), so it is imported only when turbulence is asked for.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, Field


class WindConfig(BaseModel):
    speed_m_s: float = Field(0.0, ge=0, le=30)
    from_deg: float = Field(0.0, ge=-360, le=360)  # compass direction the wind blows from
    turbulence_m_s: float = Field(0.0, ge=0, le=10)  # Dryden sigma, horizontal (half vertical)
    reference_altitude_m: float = Field(10.0, gt=0)  # sets the Dryden length scales
    update_rate_hz: float = Field(20.0, gt=0)

    def mean_world(self) -> np.ndarray:
        """Mean wind velocity in world ENU (m/s): air moving away from `from_deg`."""
        a = math.radians(self.from_deg)
        return -self.speed_m_s * np.array([math.sin(a), math.cos(a), 0.0])


class WindModel:
    def __init__(self, config: WindConfig, seed: int):
        self.set_config(config, seed)

    def set_config(self, config: WindConfig, seed: int) -> None:
        self.cfg = config
        self._mean = config.mean_world()
        self._period_s = 1.0 / config.update_rate_hz
        self._next_s = 0.0
        self.wind_world = self._mean.copy()
        self._gust = None
        if config.turbulence_m_s > 0:
            from rotorpy.wind.dryden_winds import DrydenGust

            sigma = config.turbulence_m_s * np.array([1.0, 1.0, 0.5])
            saved = np.random.get_state()
            np.random.seed(seed % 2**32)
            self._gust = DrydenGust(
                dt=self._period_s, avg_wind=np.zeros(3), sig_wind=sigma, altitude=config.reference_altitude_m
            )
            self._rng_state = np.random.get_state()
            np.random.set_state(saved)

    def update(self, t_s: float) -> np.ndarray:
        """Wind velocity (world ENU, m/s) at sim time t; held between updates."""
        if self._gust is not None and t_s >= self._next_s:
            self._next_s = t_s + self._period_s
            saved = np.random.get_state()
            np.random.set_state(self._rng_state)
            gust = self._gust.update(t_s, None)
            self._rng_state = np.random.get_state()
            np.random.set_state(saved)
            self.wind_world = self._mean + gust
        elif self._gust is None:
            self.wind_world = self._mean
        return self.wind_world
