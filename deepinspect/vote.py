"""Decisions from window probabilities: per-class thresholds, and the multi-view vote (the
probabilities of every view of one surface place averaged, as in the CSSC paper).

Place keys come from registration (a surface cell id per window); without them `image_vote` is
the per-image mode: each cell of the image averages every window covering it.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np

from deepinspect.detections import FrameDetections
from deepinspect.metrics import decide


@dataclass
class MultiViewVote:
    """Running mean of class probabilities per place key."""

    classes: tuple[str, ...]
    _sum: dict[Hashable, np.ndarray] = field(default_factory=dict)
    _weight: dict[Hashable, float] = field(default_factory=dict)
    _views: dict[Hashable, int] = field(default_factory=dict)

    def add(self, key: Hashable, probs, weight: float = 1.0) -> None:
        p = np.asarray(probs, dtype=np.float64)
        if p.shape != (len(self.classes),) or not np.all(np.isfinite(p)):
            raise ValueError(
                f"place {key!r}: probabilities must be {len(self.classes)} finite numbers, got {probs}"
            )
        if weight <= 0:
            return
        if key not in self._sum:
            self._sum[key] = np.zeros(len(self.classes))
            self._weight[key] = 0.0
            self._views[key] = 0
        self._sum[key] += weight * p
        self._weight[key] += weight
        self._views[key] += 1

    def add_many(self, keys, probs, weights=None) -> None:
        probs = np.asarray(probs, dtype=np.float64)
        weights = np.ones(len(probs)) if weights is None else np.asarray(weights, dtype=np.float64)
        for k, p, w in zip(keys, probs, weights, strict=True):
            self.add(k, p, float(w))

    def __len__(self) -> int:
        return len(self._sum)

    def keys(self) -> list[Hashable]:
        return list(self._sum)

    def mean(self, key: Hashable) -> np.ndarray:
        return self._sum[key] / self._weight[key]

    def views(self, key: Hashable) -> int:
        return self._views[key]

    def means(self) -> tuple[list[Hashable], np.ndarray]:
        keys = self.keys()
        return keys, np.array([self.mean(k) for k in keys]).reshape(-1, len(self.classes))

    def decisions(self, thresholds: dict[str, float] | None = None) -> dict[Hashable, str]:
        keys, p = self.means()
        ids = decide(p, self.classes, thresholds) if len(keys) else np.zeros(0, int)
        return {k: self.classes[int(i)] for k, i in zip(keys, ids, strict=True)}


def image_vote(frame: FrameDetections, shape: tuple[int, int], cell_px: int = 8) -> np.ndarray:
    """Per-image mode: (ceil(H/cell), ceil(W/cell), C) mean probabilities of the windows covering each
    cell (cells no window covers get NaN)."""
    H, W = shape
    gh, gw = -(-H // cell_px), -(-W // cell_px)
    acc = np.zeros((gh, gw, len(frame.classes)))
    n = np.zeros((gh, gw))
    for w in frame.windows:
        y0, x0 = max(0, w.y) // cell_px, max(0, w.x) // cell_px
        y1, x1 = min(H, w.y + w.h) // cell_px, min(W, w.x + w.w) // cell_px
        if y1 <= y0 or x1 <= x0:
            continue
        acc[y0:y1, x0:x1] += np.asarray(w.p)
        n[y0:y1, x0:x1] += 1
    with np.errstate(invalid="ignore"):
        return acc / n[..., None]


def label_map(
    mean_probs: np.ndarray, classes: tuple[str, ...], thresholds: dict[str, float] | None
) -> np.ndarray:
    """Class ids (-1 where no window voted) from an `image_vote` map."""
    flat = mean_probs.reshape(-1, mean_probs.shape[-1])
    ok = np.all(np.isfinite(flat), axis=1)
    ids = np.full(len(flat), -1, dtype=np.int64)
    if ok.any():
        ids[ok] = decide(flat[ok], classes, thresholds)
    return ids.reshape(mean_probs.shape[:2])
