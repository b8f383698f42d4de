"""The 2-axis gimbal carrying the sensor head: earth-stabilised pitch (positive up, range
including straight up for deck undersides) and yaw relative to the vehicle, both driven
towards their targets with rate and acceleration limits, so the motion is smooth."""

from __future__ import annotations

import math

from pydantic import BaseModel, Field, model_validator

from sim.state import GimbalState


class GimbalConfig(BaseModel):
    pitch_min_deg: float = Field(-90.0, ge=-180, le=0)
    pitch_max_deg: float = Field(90.0, ge=0, le=180)
    yaw_min_deg: float = Field(-170.0, ge=-180, le=0)  # relative to the vehicle, counter-clockwise
    yaw_max_deg: float = Field(170.0, ge=0, le=180)
    max_rate_deg_s: float = Field(60.0, gt=0)
    max_accel_deg_s2: float = Field(180.0, gt=0)
    initial_pitch_deg: float = 0.0

    @model_validator(mode="after")
    def _initial_in_range(self) -> GimbalConfig:
        if not self.pitch_min_deg <= self.initial_pitch_deg <= self.pitch_max_deg:
            raise ValueError("gimbal initial_pitch_deg outside [pitch_min_deg, pitch_max_deg]")
        return self


class _SlewAxis:
    """One axis: a double integrator chasing its target under rate/acceleration limits
    (time-optimal approach: brake so as to stop exactly at the target)."""

    def __init__(self, angle: float, lo: float, hi: float, max_rate: float, max_accel: float):
        self.angle, self.rate, self.lo, self.hi = angle, 0.0, lo, hi
        self.max_rate, self.max_accel = max_rate, max_accel
        self.target = angle

    def step(self, dt: float) -> None:
        err = min(max(self.target, self.lo), self.hi) - self.angle
        # Fastest speed that can still stop at the target decelerating a*dt per step (the
        # discrete-time bang-bang profile), never more than reaches the target this step.
        a_dt = self.max_accel * dt
        v_stop = a_dt * (math.sqrt(0.25 + 2.0 * abs(err) / (a_dt * dt)) - 0.5)
        v_des = math.copysign(min(self.max_rate, v_stop, abs(err) / dt), err)
        self.rate += min(max(v_des - self.rate, -a_dt), a_dt)
        self.angle += self.rate * dt


class Gimbal:
    def __init__(self, config: GimbalConfig):
        self.cfg = config
        rate, accel = math.radians(config.max_rate_deg_s), math.radians(config.max_accel_deg_s2)
        self.pitch = _SlewAxis(
            math.radians(config.initial_pitch_deg),
            math.radians(config.pitch_min_deg),
            math.radians(config.pitch_max_deg),
            rate,
            accel,
        )
        self.yaw = _SlewAxis(
            0.0, math.radians(config.yaw_min_deg), math.radians(config.yaw_max_deg), rate, accel
        )

    def set_target(self, pitch_rad: float | None = None, yaw_rel_rad: float | None = None) -> None:
        """Targets: pitch above the horizon, yaw relative to the vehicle (counter-clockwise);
        clamped to the mechanical range. None keeps the current target."""
        if pitch_rad is not None and math.isfinite(pitch_rad):
            self.pitch.target = pitch_rad
        if yaw_rel_rad is not None and math.isfinite(yaw_rel_rad):
            self.yaw.target = (yaw_rel_rad + math.pi) % (2 * math.pi) - math.pi

    def step(self, dt_s: float) -> None:
        self.pitch.step(dt_s)
        self.yaw.step(dt_s)

    def state(self) -> GimbalState:
        return GimbalState(self.pitch.angle, self.yaw.angle, self.pitch.rate, self.yaw.rate)
