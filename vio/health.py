"""Divergence detection: when the estimate can no longer be trusted, say why."""

from __future__ import annotations

import numpy as np

from vio.options import HealthOptions
from vio.state import POS, State
from vio.updater_msckf import UpdateStats


class HealthMonitor:
    def __init__(self, options: HealthOptions):
        self.options = options
        self._rejected_frames = 0
        self._rejected_features = 0

    def reset(self) -> None:
        self._rejected_frames = 0
        self._rejected_features = 0

    def check(self, state: State, stats: UpdateStats | None) -> str | None:
        """None while healthy, else the reason the filter has diverged."""
        o = self.options
        if not state.is_healthy():
            return "non-finite or negative-variance state"
        speed = float(np.linalg.norm(state.imu.v_imu_in_world))
        if speed > o.max_speed_m_s:
            return f"speed {speed:.1f} m/s exceeds {o.max_speed_m_s} m/s"
        sigma_p = float(np.sqrt(np.max(np.diag(state.P)[POS])))
        if sigma_p > o.max_position_sigma_m:
            return f"position uncertainty {sigma_p:.1f} m exceeds {o.max_position_sigma_m} m"
        if stats is not None and stats.candidates > 0:
            # Features that reproject badly or fail the gate, and none that fits: the state no longer
            # explains the images. (Features without parallax, as while still, do not count.)
            if stats.used == 0 and stats.misfit > 0:
                self._rejected_frames += 1
                self._rejected_features += stats.misfit
            elif stats.used > 0:
                self._rejected_frames = self._rejected_features = 0
            if (
                self._rejected_frames >= o.max_rejected_frames
                and self._rejected_features >= o.min_features_for_rejection
            ):
                return (
                    f"none of {self._rejected_features} features fitted the estimate in "
                    f"{self._rejected_frames} consecutive updates"
                )
        return None
