"""Per-frame feature measurements and the database of feature tracks the filter keeps.

Coordinates are normalised (undistorted x/z, y/z) in cam0 and cam1; a feature without a
right-image match has NaN for cam1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class FrameFeatures:
    """What the front end hands the filter for one stereo frame."""

    t_ns: int  # camera clock
    ids: np.ndarray  # (N,) int64, stable while a feature is tracked
    xy0: np.ndarray  # (N, 2) normalised cam0 coordinates
    xy1: np.ndarray  # (N, 2) normalised cam1 coordinates, NaN where no stereo match
    # Median image motion of the tracked features since the last frame that the gyro-measured rotation
    # does not explain (parallax); NaN without tracks.
    disparity_px: float = float("nan")
    n_tracked: int = 0  # features carried over from the last frame

    def __post_init__(self) -> None:
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        self.xy0 = np.asarray(self.xy0, dtype=np.float64).reshape(-1, 2)
        self.xy1 = np.asarray(self.xy1, dtype=np.float64).reshape(-1, 2)

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def stereo_mask(self) -> np.ndarray:
        return np.all(np.isfinite(self.xy1), axis=1)


@dataclass
class FeatureTrack:
    """The observations of one feature at clone times (camera clock)."""

    feature_id: int
    t_ns: list[int] = field(default_factory=list)
    xy0: list[np.ndarray] = field(default_factory=list)
    xy1: list[np.ndarray] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t_ns)


class FeatureDatabase:
    """Tracks of the features seen in the clones of the sliding window."""

    def __init__(self) -> None:
        self.tracks: dict[int, FeatureTrack] = {}

    def __len__(self) -> int:
        return len(self.tracks)

    def add_frame(self, frame: FrameFeatures) -> None:
        t = int(frame.t_ns)
        for fid, a, b in zip(frame.ids.tolist(), frame.xy0, frame.xy1, strict=True):
            track = self.tracks.get(fid)
            if track is None:
                track = self.tracks[fid] = FeatureTrack(fid)
            track.t_ns.append(t)
            track.xy0.append(a)
            track.xy1.append(b)

    def lost_since(self, t_ns: int) -> list[int]:
        """Features whose last observation is older than t_ns (no longer tracked)."""
        return [fid for fid, tr in self.tracks.items() if tr.t_ns[-1] < t_ns]

    def seen_at(self, t_ns: int) -> list[int]:
        return [fid for fid, tr in self.tracks.items() if t_ns in tr.t_ns]

    def remove(self, ids: list[int] | np.ndarray) -> None:
        for fid in ids:
            self.tracks.pop(int(fid), None)

    def remove_observations_at(self, t_ns: int) -> None:
        """Forget every observation made at t_ns (its clone was marginalised)."""
        empty = []
        for fid, tr in self.tracks.items():
            if t_ns in tr.t_ns:
                k = tr.t_ns.index(t_ns)
                del tr.t_ns[k], tr.xy0[k], tr.xy1[k]
                if not tr.t_ns:
                    empty.append(fid)
        self.remove(empty)

    def clear(self) -> None:
        self.tracks.clear()
