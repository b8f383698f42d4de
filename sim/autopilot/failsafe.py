"""Failsafes: low and critical battery, lost ground station, geofence breach, and too long
without GPS (dead reckoning). Each is announced by STATUSTEXT and changes the mode as the
parameters say."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sim.autopilot.fence import FenceGeometry, FenceLimits, fence_breaches
from sim.autopilot.modes import CopterMode

if TYPE_CHECKING:
    from sim.autopilot.core import Autopilot

# ArduPilot's failsafe action numbers (BATT_FS_*_ACT, FS_GCS_ENABLE, FS_DR_ENABLE)
ACTION_NONE, ACTION_LAND, ACTION_RTL = 0, 1, 2


class FailsafeMonitor:
    def __init__(self, ap: Autopilot):
        self.ap = ap
        self.battery_low = False
        self.battery_critical = False
        self.gcs_lost = False
        self.fence_breached: list[str] = []
        self.dead_reckoning = False
        self._low_since: float | None = None
        self._crit_since: float | None = None
        self.fence_geometry = FenceGeometry()

    @property
    def active(self) -> list[str]:
        out = []
        if self.battery_critical:
            out.append("battery critical")
        elif self.battery_low:
            out.append("battery low")
        if self.gcs_lost:
            out.append("gcs")
        if self.fence_breached:
            out.append("fence")
        if self.dead_reckoning:
            out.append("dead reckoning")
        return out

    def fence_limits(self) -> FenceLimits:
        p = self.ap.params
        return FenceLimits(
            bool(p["FENCE_ENABLE"]),
            int(p["FENCE_TYPE"]),
            p["FENCE_ALT_MAX"],
            p["FENCE_ALT_MIN"],
            p["FENCE_RADIUS"],
        )

    def current_fence_breaches(self) -> list[str]:
        return fence_breaches(self.ap.p_est, self.ap.home_world, self.fence_limits(), self.fence_geometry)

    def update(self) -> None:
        ap = self.ap
        flying = ap.armed and not ap.landed
        self._battery(flying)
        self._gcs(flying)
        self._fence(flying)
        self._dead_reckoning(flying)

    # ------------------------------------------------------------------ individual checks
    def _battery(self, flying: bool) -> None:
        ap, p = self.ap, self.ap.params
        bat = ap.vehicle.battery
        remaining_mah = bat.cfg.capacity_mah - bat.consumed_mah
        t = ap.t_s
        low = (p["BATT_LOW_VOLT"] > 0 and bat.voltage_v < p["BATT_LOW_VOLT"]) or (
            p["BATT_LOW_MAH"] > 0 and remaining_mah < p["BATT_LOW_MAH"]
        )
        crit = (p["BATT_CRT_VOLT"] > 0 and bat.voltage_v < p["BATT_CRT_VOLT"]) or (
            p["BATT_CRT_MAH"] > 0 and remaining_mah < p["BATT_CRT_MAH"]
        )
        self._low_since = (self._low_since if self._low_since is not None else t) if low else None
        self._crit_since = (self._crit_since if self._crit_since is not None else t) if crit else None
        timer = p["BATT_LOW_TIMER"]
        if not self.battery_critical and self._crit_since is not None and t - self._crit_since >= timer:
            self.battery_critical = self.battery_low = True
            ap.announce(
                f"Battery 1 is critical {bat.voltage_v:.2f}V used {bat.consumed_mah:.0f} mAh", "critical"
            )
            if flying:
                self._act(int(p["BATT_FS_CRT_ACT"]), "Battery Failsafe")
        elif not self.battery_low and self._low_since is not None and t - self._low_since >= timer:
            self.battery_low = True
            ap.announce(f"Battery 1 is low {bat.voltage_v:.2f}V used {bat.consumed_mah:.0f} mAh", "warning")
            if flying:
                self._act(int(p["BATT_FS_LOW_ACT"]), "Battery Failsafe")

    def _gcs(self, flying: bool) -> None:
        """FS_GCS_ENABLE: no ground-station heartbeat for FS_GCS_TIMEOUT (simulated) seconds
        while flying, after one has been heard."""
        ap, p = self.ap, self.ap.params
        if ap.last_gcs_heartbeat_s is None:
            return
        lost = ap.t_s - ap.last_gcs_heartbeat_s > p["FS_GCS_TIMEOUT"]
        enable = int(p["FS_GCS_ENABLE"])
        if lost and flying and enable and not self.gcs_lost:
            self.gcs_lost = True
            ap.announce("GCS Failsafe", "critical")
            if enable == 2 and ap.mode is CopterMode.AUTO:
                ap.announce("GCS Failsafe - Continuing Auto Mode", "warning")
            else:
                self._act(ACTION_LAND if enable in (5, 6) else ACTION_RTL, "GCS Failsafe")
        elif not lost and self.gcs_lost:
            self.gcs_lost = False
            ap.announce("GCS Failsafe Cleared", "info")

    def _fence(self, flying: bool) -> None:
        ap, p = self.ap, self.ap.params
        breaches = self.current_fence_breaches() if flying else []
        if breaches and not self.fence_breached:
            ap.announce(f"Fence Breach: {', '.join(breaches)}", "critical")
            action = int(p["FENCE_ACTION"])
            if action == 1:
                if ap.mode not in (CopterMode.RTL, CopterMode.LAND):
                    self._act(ACTION_RTL, "Fence Breach")
            elif action == 2 and ap.mode is not CopterMode.LAND:
                self._act(ACTION_LAND, "Fence Breach")
        elif not breaches and self.fence_breached:
            ap.announce("Fence breach cleared", "info")
        self.fence_breached = breaches

    def _dead_reckoning(self, flying: bool) -> None:
        ap, p = self.ap, self.ap.params
        est = ap.vehicle.estimator
        denied_s = ap.t_s - est.last_gps_fix_s if est.initialised else 0.0
        dr = flying and est.initialised and denied_s > p["FS_DR_TIMEOUT"]
        if dr and not self.dead_reckoning:
            action = int(p["FS_DR_ENABLE"])
            ap.announce(f"Dead Reckoning Failsafe ({denied_s:.0f}s without GPS)", "critical")
            if action in (ACTION_LAND, ACTION_RTL):
                self._act(action, "Dead Reckoning Failsafe")
        self.dead_reckoning = dr

    def _act(self, action: int, reason: str) -> None:
        ap = self.ap
        if action == ACTION_RTL:
            if ap.mode is not CopterMode.RTL and not ap.set_mode(CopterMode.RTL, reason=reason)[0]:
                ap.set_mode(CopterMode.LAND, reason=reason)
        elif action == ACTION_LAND and ap.mode is not CopterMode.LAND:
            ap.set_mode(CopterMode.LAND, reason=reason)
