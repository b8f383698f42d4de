"""GPS receiver: fix type and satellites from sky visibility, correlated position error,
update rate; a fault drops the fix."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, Field

from sim.state import SkyVisibility

FIX_NONE, FIX_2D, FIX_3D = 1, 2, 3  # GPS_FIX_TYPE (0 = no GPS connected)
FIX_RTK_FLOAT, FIX_RTK_FIXED = 5, 6


class GpsConfig(BaseModel):
    rate_hz: float = Field(5.0, gt=0)
    satellites_open_sky: int = Field(16, ge=0, le=40)
    min_satellites_3d: int = Field(6, ge=4)
    min_satellites_2d: int = Field(4, ge=3)
    time_to_first_fix_s: float = Field(3.0, ge=0)
    # First-order Gauss-Markov position error (m) and its correlation time (s), open sky.
    horizontal_sigma_m: float = Field(0.4, ge=0)
    vertical_sigma_m: float = Field(0.7, ge=0)
    error_correlation_s: float = Field(60.0, gt=0)
    velocity_sigma_m_s: float = Field(0.05, ge=0)
    hdop_open_sky: float = Field(0.7, gt=0)
    # an RTK receiver (the sigmas above are then its fixed solution's): it reports RTK fixed with
    # at least rtk_min_satellites, RTK float with fewer (a 3D fix otherwise)
    rtk: bool = False
    rtk_min_satellites: int = Field(8, ge=4)


@dataclass
class GpsFix:
    t_s: float
    fix_type: int
    satellites: int
    hdop: float
    p_world: np.ndarray  # measured position, world ENU (m); meaningless without a fix
    v_world: np.ndarray

    @property
    def has_3d_fix(self) -> bool:
        return self.fix_type >= FIX_3D


class GpsReceiver:
    """Samples the true position at `rate_hz`; `lost` (fault injection) blanks the fix."""

    def __init__(
        self, config: GpsConfig, rng: np.random.Generator, sky_visibility: SkyVisibility | None = None
    ):
        self.cfg = config
        self.rng = rng
        self.sky_visibility = sky_visibility
        self.lost = False
        self._sigma = np.array(
            [config.horizontal_sigma_m, config.horizontal_sigma_m, config.vertical_sigma_m]
        )
        self._error = self._sigma * rng.standard_normal(3)  # stationary start
        self._period_s = 1.0 / config.rate_hz
        self._next_s = 0.0
        self.latest = GpsFix(0.0, FIX_NONE, 0, 99.99, np.zeros(3), np.zeros(3))
        self.latest_error = self._error.copy()  # measured minus true position of the latest fix

    def update(self, t_s: float, p_true: np.ndarray, v_true: np.ndarray) -> GpsFix | None:
        """Advance to sim time t (s since start); returns a new fix when one is due."""
        if t_s < self._next_s - 1e-9:
            return None
        dt = self._period_s if self._next_s > 0 else 0.0
        self._next_s += self._period_s  # on a fixed grid
        if self._next_s <= t_s:
            self._next_s = t_s + self._period_s
        visibility = 1.0 if self.sky_visibility is None else float(self.sky_visibility(p_true))
        visibility = min(max(visibility if math.isfinite(visibility) else 0.0, 0.0), 1.0)
        sats = 0 if self.lost else round(self.cfg.satellites_open_sky * visibility)
        if t_s < self.cfg.time_to_first_fix_s or sats < self.cfg.min_satellites_2d:
            fix = FIX_NONE
        elif sats < self.cfg.min_satellites_3d:
            fix = FIX_2D
        elif self.cfg.rtk:
            fix = FIX_RTK_FIXED if sats >= self.cfg.rtk_min_satellites else FIX_RTK_FLOAT
        else:
            fix = FIX_3D
        # Error grows as satellites drop (dilution of precision ~ 1/sqrt(sats)).
        dop_scale = math.sqrt(self.cfg.satellites_open_sky / max(sats, 1))
        phi = math.exp(-dt / self.cfg.error_correlation_s)
        self._error = phi * self._error + math.sqrt(1.0 - phi * phi) * self._sigma * self.rng.standard_normal(
            3
        )
        p_meas = p_true + self._error * dop_scale
        v_meas = v_true + self.cfg.velocity_sigma_m_s * dop_scale * self.rng.standard_normal(3)
        hdop = self.cfg.hdop_open_sky * dop_scale if fix != FIX_NONE else 99.99
        self.latest = GpsFix(t_s, fix, sats, hdop, p_meas, v_meas)
        self.latest_error = self._error * dop_scale
        return self.latest
