"""Warnings about the input or the estimate, each with the time it concerns."""

from __future__ import annotations

import logging
from dataclasses import dataclass

log = logging.getLogger("vio")


@dataclass(frozen=True)
class VioWarning:
    """kind: machine-readable tag (imu_gap, dropped_frames, unreadable_image, divergence_reset, ...)."""

    kind: str
    t_ns: int | None
    message: str

    def __str__(self) -> str:
        when = f"t_ns={self.t_ns}: " if self.t_ns is not None else ""
        return f"{when}{self.message} [{self.kind}]"


class VioWarnings(list[VioWarning]):
    """Collected warnings; each is logged once on the `vio` logger."""

    def add(self, kind: str, t_ns: int | None, message: str) -> VioWarning:
        w = VioWarning(kind, None if t_ns is None else int(t_ns), message)
        self.append(w)
        log.warning("%s", w)
        return w

    def count_kind(self, kind: str) -> int:
        return sum(1 for w in self if w.kind == kind)
