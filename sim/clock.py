"""Simulated time: a fixed physics step, paced against the wall clock.

Two modes:
- wall: time starts at the current time and runs `speedup` times faster than the wall
  clock (1 = real time). When the loop cannot keep up (slow listeners, loaded CPU) it falls
  behind and the achieved real-time factor is reported; it never skips physics.
- lockstep: time starts at `sim.state.SIM_EPOCH_NS` and advances only with physics steps, as
  fast as the CPU allows (or at most `speedup` times real time when one is given), so a
  seeded run is repeatable.
"""

from __future__ import annotations

import enum
import time
from collections import deque

from pydantic import BaseModel, Field, model_validator

from sim.state import SIM_EPOCH_NS


class ClockMode(enum.StrEnum):
    WALL = "wall"
    LOCKSTEP = "lockstep"


class ClockConfig(BaseModel):
    mode: ClockMode = ClockMode.WALL
    # wall: target ratio of simulated to wall time; lockstep: upper bound (None = unbounded).
    speedup: float | None = Field(None, gt=0)
    physics_rate_hz: int = Field(200, ge=200, le=2000)

    @model_validator(mode="after")
    def _check(self) -> ClockConfig:
        if 1_000_000_000 % self.physics_rate_hz:
            raise ValueError(f"physics_rate_hz={self.physics_rate_hz} must divide 1e9 (integer ns step)")
        return self

    @property
    def target_speedup(self) -> float | None:
        """The pacing ratio, or None for as fast as possible."""
        if self.mode is ClockMode.WALL:
            return self.speedup or 1.0
        return self.speedup


class SimClock:
    """Holds simulated time (int64 ns) and paces the loop."""

    def __init__(self, config: ClockConfig):
        self.cfg = config
        self.dt_ns = 1_000_000_000 // config.physics_rate_hz
        self.dt_s = self.dt_ns * 1e-9
        self.start_ns = SIM_EPOCH_NS if config.mode is ClockMode.LOCKSTEP else time.time_ns()
        self.elapsed_ns = 0
        self._wall_start = time.perf_counter()
        self._pace_origin = (self._wall_start, 0)  # (wall s, elapsed ns) that pacing counts from
        self._window: deque[tuple[float, int]] = deque(maxlen=64)
        self._last_sample_wall = 0.0

    @property
    def now_ns(self) -> int:
        return self.start_ns + self.elapsed_ns

    @property
    def elapsed_s(self) -> float:
        return self.elapsed_ns * 1e-9

    def advance(self) -> None:
        self.elapsed_ns += self.dt_ns

    def restart_pacing(self) -> None:
        """Count pacing from now (after a pause, or when the loop starts)."""
        self._pace_origin = (time.perf_counter(), self.elapsed_ns)

    def pace(self) -> None:
        """Sleep while simulated time is ahead of the pacing target; record the RTF."""
        now = time.perf_counter()
        if now - self._last_sample_wall > 0.05:
            self._window.append((now, self.elapsed_ns))
            self._last_sample_wall = now
        k = self.cfg.target_speedup
        if k is None:
            return
        wall0, sim0 = self._pace_origin
        ahead_s = (self.elapsed_ns - sim0) * 1e-9 / k - (now - wall0)
        if ahead_s > 0.002:
            time.sleep(ahead_s)
        elif ahead_s < -0.5:
            # Far behind (slow listeners, loaded CPU): do not race to catch up later.
            self._pace_origin = (now, self.elapsed_ns)

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall second over the last few seconds (nan before known)."""
        if len(self._window) < 2:
            return float("nan")
        (w0, s0), (w1, s1) = self._window[0], self._window[-1]
        return (s1 - s0) * 1e-9 / (w1 - w0) if w1 > w0 else float("nan")
