"""Buffered IMU samples with input checks (order, NaN, sensor range) and gap queries."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio.options import PropagationOptions
from vio.warnings import VioWarnings


@dataclass
class ImuSamples:
    """A run of IMU samples: times (IMU clock, ns), gyro (rad/s) and accel (m/s^2) in the IMU frame."""

    t_ns: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray

    def __len__(self) -> int:
        return len(self.t_ns)


class ImuBuffer:
    """IMU samples in time order; bad samples are warned about (with their time) and skipped."""

    def __init__(self, options: PropagationOptions, warnings: VioWarnings):
        self.options = options
        self.warnings = warnings
        self._t: list[int] = []
        self._w: list[np.ndarray] = []
        self._a: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._t)

    @property
    def latest_t_ns(self) -> int | None:
        return self._t[-1] if self._t else None

    @property
    def earliest_t_ns(self) -> int | None:
        return self._t[0] if self._t else None

    def add(self, t_ns: int, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray) -> bool:
        """Append one sample; False (and a warning) when it is out of order, not finite or out of range."""
        t_ns = int(t_ns)
        w = np.asarray(gyro_rad_s, dtype=np.float64).reshape(3)
        a = np.asarray(accel_m_s2, dtype=np.float64).reshape(3)
        if self._t and t_ns <= self._t[-1]:
            kind = "imu_duplicate_timestamp" if t_ns == self._t[-1] else "imu_out_of_order"
            self.warnings.add(
                kind, t_ns, f"IMU sample time does not increase (previous {self._t[-1]}); skipped"
            )
            return False
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(a))):
            self.warnings.add("imu_nan", t_ns, "IMU sample has NaN/inf values; skipped")
            return False
        if np.max(np.abs(w)) > self.options.max_gyro_rad_s or np.max(np.abs(a)) > self.options.max_accel_m_s2:
            self.warnings.add("imu_out_of_range", t_ns, "IMU sample beyond the sensor range; skipped")
            return False
        self._t.append(t_ns)
        self._w.append(w)
        self._a.append(a)
        return True

    def samples_covering(self, t0_ns: int, t1_ns: int) -> ImuSamples:
        """Samples spanning [t0, t1]: those inside plus the nearest one before t0 and after t1 (if any)."""
        t = self._t
        i0 = max(int(np.searchsorted(t, t0_ns, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(t, t1_ns, side="left")), len(t) - 1)
        sl = slice(i0, i1 + 1)
        return ImuSamples(np.asarray(t[sl], dtype=np.int64), np.asarray(self._w[sl]), np.asarray(self._a[sl]))

    def bracket(self, t_ns: int) -> tuple[int | None, int | None]:
        """Times of the last sample at or before t_ns and of the first at or after it (None if absent)."""
        t = self._t
        i = int(np.searchsorted(t, t_ns, side="right"))
        before = t[i - 1] if i > 0 else None
        j = int(np.searchsorted(t, t_ns, side="left"))
        after = t[j] if j < len(t) else None
        return before, after

    def largest_gap_s(self, t0_ns: int, t1_ns: int) -> tuple[float, int]:
        """Longest spacing between samples covering [t0, t1] (s) and the time it starts (ns)."""
        s = self.samples_covering(t0_ns, t1_ns)
        edges = np.concatenate([[t0_ns], s.t_ns[(s.t_ns > t0_ns) & (s.t_ns < t1_ns)], [t1_ns]])
        if len(s) and s.t_ns[0] <= t0_ns:
            edges[0] = s.t_ns[0]
        if len(s) and s.t_ns[-1] >= t1_ns:
            edges[-1] = s.t_ns[-1]
        d = np.diff(edges)
        if len(d) == 0:
            return 0.0, int(t0_ns)
        k = int(np.argmax(d))
        return float(d[k]) * 1e-9, int(edges[k])

    def discard_before(self, t_ns: int) -> None:
        """Forget samples older than the last one at or before t_ns."""
        i = max(int(np.searchsorted(self._t, t_ns, side="right")) - 1, 0)
        if i > 0:
            del self._t[:i], self._w[:i], self._a[:i]
