"""What the autopilot believes: the navigation estimate (EKF output) as truth plus an error
that follows the GPS error horizontally (and a barometer error vertically) while a 3D fix is
fused, and drifts (dead reckoning, e.g. visual-inertial) while GPS is denied, e.g. under a
bridge deck."""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, Field


class EstimatorConfig(BaseModel):
    gps_fusion_time_constant_s: float = Field(2.0, gt=0)  # how fast the EKF follows GPS
    # Altitude comes from the barometer: its own Gauss-Markov error (m, s).
    baro_sigma_m: float = Field(0.25, ge=0)
    baro_correlation_s: float = Field(120.0, gt=0)
    gps_timeout_s: float = Field(1.0, gt=0)  # no 3D fix for this long = GPS not fused
    # Velocity-error random walk while dead reckoning, horizontal and vertical (m/s per sqrt(s)).
    dead_reckoning_drift_xy_m_s_per_sqrt_s: float = Field(0.003, ge=0)
    dead_reckoning_drift_z_m_s_per_sqrt_s: float = Field(0.001, ge=0)
    drift_velocity_decay_s: float = Field(5.0, gt=0)  # once GPS is back


class NavEstimator:
    def __init__(self, config: EstimatorConfig, rng: np.random.Generator):
        self.cfg = config
        self.rng = rng
        self.error_p = np.zeros(3)
        self.error_v = np.zeros(3)
        self.last_gps_fix_s = -math.inf
        self._drift = np.array(
            [
                config.dead_reckoning_drift_xy_m_s_per_sqrt_s,
                config.dead_reckoning_drift_xy_m_s_per_sqrt_s,
                config.dead_reckoning_drift_z_m_s_per_sqrt_s,
            ]
        )
        self.initialised = False
        self._baro_error = config.baro_sigma_m * float(rng.standard_normal())

    def gps_fused(self, t_s: float) -> bool:
        return t_s - self.last_gps_fix_s <= self.cfg.gps_timeout_s

    def on_gps(self, t_s: float, gps_error: np.ndarray) -> None:
        """A 3D fix arrived whose position error (measured - true) is gps_error."""
        if not self.initialised:
            self.error_p = gps_error.copy()  # the EKF initialises on its first fix
            self.error_p[2] = self._baro_error
            self.initialised = True
        self.last_gps_fix_s = t_s
        self._gps_error = gps_error

    def update(self, t_s: float, dt_s: float) -> None:
        phi = math.exp(-dt_s / self.cfg.baro_correlation_s)
        self._baro_error = phi * self._baro_error + math.sqrt(
            1.0 - phi * phi
        ) * self.cfg.baro_sigma_m * float(self.rng.standard_normal())
        if self.gps_fused(t_s):
            k = dt_s / self.cfg.gps_fusion_time_constant_s
            target = self._gps_error.copy()
            target[2] = self._baro_error
            self.error_p += k * (target - self.error_p)
            self.error_v *= math.exp(-dt_s / self.cfg.drift_velocity_decay_s)
        else:
            self.error_v += self._drift * math.sqrt(dt_s) * self.rng.standard_normal(3)
            self.error_p += self.error_v * dt_s

    def estimate(self, p_true: np.ndarray, v_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return p_true + self.error_p, v_true + self.error_v
