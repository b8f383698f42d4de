"""Loop confirmation over consecutive key frames, as ORB-SLAM3 does before it closes a loop.

Each verified loop (old j -> query i) implies a world correction C = P_j Z P_i^-1 of the
VIO (P: VIO poses, Z: measured relative pose). Detections of one true revisit in
consecutive key frames imply nearly the same C and old key frames near each other; a
hypothesis collects such detections and is confirmed after `required` of them. Once
confirmed, further consistent detections pass at once. A hypothesis that finds no
consistent detection for `max_missed` key frames in a row is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam

from slam.config import ConfirmationConfig
from slam.poses import translation_rotation_distance
from slam.verification import LoopMeasurement


@dataclass
class LoopHypothesis:
    loops: list[LoopMeasurement]
    correction: gtsam.Pose3  # C = P_old Z P_query^-1 of the newest detection
    missed: int = 0
    confirmed: bool = False
    emitted: int = 0  # loops of `loops` already handed on

    @property
    def last_old_id(self) -> int:
        return self.loops[-1].old_id


@dataclass
class LoopConfirmer:
    cfg: ConfirmationConfig = field(default_factory=ConfirmationConfig)
    hypotheses: list[LoopHypothesis] = field(default_factory=list)

    def guided_candidates(self) -> list[int]:
        """Old key frames to try for the next query even if place recognition missed them."""
        out: list[int] = []
        for h in self.hypotheses:
            for d in (0, 1, -1, 2):
                out.append(h.last_old_id + d)
        return sorted(set(k for k in out if k >= 0))

    def update(
        self, query_id: int, measurements: list[LoopMeasurement], vio_poses: list[gtsam.Pose3]
    ) -> list[LoopMeasurement]:
        """Feed the loops verified for key frame `query_id`; returns the loops confirmed now."""
        extended: set[int] = set()
        for m in sorted(measurements, key=lambda x: -x.n_inliers):
            C = vio_poses[m.old_id].compose(m.T_old_query).compose(vio_poses[m.query_id].inverse())
            h = self._matching(m, C, extended)
            if h is None:
                self.hypotheses.append(LoopHypothesis([m], C))
                extended.add(len(self.hypotheses) - 1)
            else:
                k = self.hypotheses.index(h)  # one detection per hypothesis and key frame (see _matching)
                h.loops.append(m)
                h.correction = C
                h.missed = 0
                extended.add(k)
        confirmed: list[LoopMeasurement] = []
        keep = []
        for k, h in enumerate(self.hypotheses):
            if k not in extended:
                h.missed += 1
            if h.missed > self.cfg.max_missed:
                continue
            if not h.confirmed and len(h.loops) >= self.cfg.required:
                h.confirmed = True
            if h.confirmed and h.emitted < len(h.loops):
                confirmed.extend(h.loops[h.emitted :])
                h.emitted = len(h.loops)
            keep.append(h)
        self.hypotheses = keep
        return confirmed

    def _matching(self, m: LoopMeasurement, C: gtsam.Pose3, taken: set[int]) -> LoopHypothesis | None:
        best, best_d = None, float("inf")
        for k, h in enumerate(self.hypotheses):
            if k in taken or abs(m.old_id - h.last_old_id) > self.cfg.neighbour_window:
                continue
            dt, dr = translation_rotation_distance(h.correction, C)
            if dt <= self.cfg.max_translation_m and dr <= self.cfg.max_rotation_rad and dt < best_d:
                best, best_d = h, dt
        return best
