"""A smooth scripted flight (no physics, no autopilot) that produces `SimSnapshot`s with exact
derivatives: drives the sensors and the recorder in tests and benchmarks without the SITL."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydantic import BaseModel, ConfigDict
from scipy.spatial.transform import Rotation

from sim.state import SIM_EPOCH_NS, AutopilotStatus, GimbalState, SimSnapshot, VehicleState


class ScriptedTrajectory(BaseModel):
    """p(t) = centre + amplitude * sin(2 pi t / period + phase) per axis; yaw, gimbal pitch and yaw,
    and a small vehicle tilt likewise (angles in rad, periods in s)."""

    model_config = ConfigDict(extra="forbid")

    centre_m: tuple[float, float, float] = (0.0, 0.0, 2.0)
    amplitude_m: tuple[float, float, float] = (1.0, 0.5, 0.3)
    period_s: tuple[float, float, float] = (12.0, 9.0, 7.0)
    phase_rad: tuple[float, float, float] = (0.0, 0.5, 1.0)
    yaw_rad: float = 0.0
    yaw_amplitude_rad: float = 0.3
    yaw_period_s: float = 10.0
    tilt_amplitude_rad: float = 0.05  # vehicle roll/pitch wobble (the gimbal keeps the head level)
    tilt_period_s: float = 3.0
    gimbal_pitch_rad: float = 0.0
    gimbal_pitch_amplitude_rad: float = 0.15
    gimbal_pitch_period_s: float = 8.0
    gimbal_yaw_amplitude_rad: float = 0.1
    gimbal_yaw_period_s: float = 11.0
    t0_ns: int = SIM_EPOCH_NS

    # ----------------------------------------------------------------- pieces
    @staticmethod
    def _sin(t: float, amp, period, phase=0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        amp, period = np.asarray(amp, dtype=float), np.asarray(period, dtype=float)
        w = 2 * np.pi / period
        x = w * t + np.asarray(phase, dtype=float)
        return amp * np.sin(x), amp * w * np.cos(x), -amp * w * w * np.sin(x)

    def _euler(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Vehicle yaw, pitch, roll (ZYX intrinsic, FLU) and their rates."""
        y, yd, _ = self._sin(t, self.yaw_amplitude_rad, self.yaw_period_s)
        p, pd, _ = self._sin(t, self.tilt_amplitude_rad, self.tilt_period_s, 0.3)
        r, rd, _ = self._sin(t, self.tilt_amplitude_rad, self.tilt_period_s * 1.3, 1.1)
        return np.array([self.yaw_rad + y, p, r]), np.array([yd, pd, rd])

    def _omega_body(self, t: float) -> np.ndarray:
        (_, th, ph), (psd, thd, phd) = self._euler(t)
        return np.array(
            [
                phd - psd * np.sin(th),
                thd * np.cos(ph) + psd * np.cos(th) * np.sin(ph),
                -thd * np.sin(ph) + psd * np.cos(th) * np.cos(ph),
            ]
        )

    def snapshot(self, t_ns: int) -> SimSnapshot:
        t = (int(t_ns) - self.t0_ns) * 1e-9
        p, v, a = self._sin(t, self.amplitude_m, self.period_s, self.phase_rad)
        eul, _ = self._euler(t)
        h = 1e-4
        alpha = (self._omega_body(t + h) - self._omega_body(t - h)) / (2 * h)
        veh = VehicleState(
            np.asarray(self.centre_m) + p, v, a, Rotation.from_euler("ZYX", eul), self._omega_body(t), alpha
        )
        gp, gpd, _ = self._sin(t, self.gimbal_pitch_amplitude_rad, self.gimbal_pitch_period_s, 0.7)
        gy, gyd, _ = self._sin(t, self.gimbal_yaw_amplitude_rad, self.gimbal_yaw_period_s, 0.2)
        gim = GimbalState(self.gimbal_pitch_rad + float(gp), float(gy), float(gpd), float(gyd))
        ap = AutopilotStatus(
            mode="GUIDED",
            armed=True,
            landed=False,
            battery_voltage_v=15.8,
            battery_remaining_pct=90.0,
            gps_fix_type=3,
            satellites=12,
        )
        return SimSnapshot(int(t_ns), veh, gim, ap)

    def run(self, listener: Callable[[SimSnapshot], None], duration_s: float, step_s: float = 0.0025) -> None:
        """Call `listener` every `step_s` of simulated time for `duration_s` (as the SITL's physics does)."""
        step_ns = round(step_s * 1e9)
        for k in range(round(duration_s / step_s) + 1):
            listener(self.snapshot(self.t0_ns + k * step_ns))

    @classmethod
    def facing(
        cls,
        p_target_world: np.ndarray,
        normal_world: np.ndarray,
        standoff_m: float = 1.5,
        sweep_m: float = 0.6,
        **overrides,
    ) -> ScriptedTrajectory:
        """Hover `standoff_m` in front of a surface point (horizontal normal), the head looking at it,
        sweeping along the surface."""
        n = np.asarray(normal_world, dtype=float)
        n = n / np.linalg.norm(n)
        c = np.asarray(p_target_world, dtype=float) + standoff_m * n
        along = np.cross([0.0, 0.0, 1.0], n)
        amp = sweep_m * np.abs(along) + 0.1 * np.abs(n) + np.array([0.0, 0.0, 0.2])
        kw = {"centre_m": tuple(c), "amplitude_m": tuple(amp), "yaw_rad": float(np.arctan2(-n[1], -n[0]))}
        kw.update(overrides)
        return cls(**kw)
