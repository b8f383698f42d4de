"""Defects only on the structure: a region is kept when its surface cells lie on the structure the
log describes (LOG/structure.yaml, docs/interfaces.md: vertical prisms in world ENU), not on the
ground, the water or the background the camera also saw.

Needs the map in the mission's world frame (telemetry alignment); without it (world = VIO frame)
the structure cannot be placed and nothing is masked.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from matplotlib.path import Path as PolygonPath


@dataclass(frozen=True)
class Prism:
    name: str
    footprint_xy_m: np.ndarray  # (N, 2), world x/y
    base_z_m: float
    top_z_m: float

    def distance_m(self, p_world: np.ndarray) -> np.ndarray:
        """(M,) Euclidean distance of points (M, 3) to the solid prism (0 inside)."""
        xy = p_world[:, :2]
        a = self.footprint_xy_m
        b = np.roll(a, -1, axis=0)
        ab = b - a  # (N, 2) edges
        t = np.einsum("mnk,nk->mn", xy[:, None, :] - a[None], ab) / np.maximum(np.sum(ab * ab, axis=1), 1e-12)
        closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
        d_edge = np.min(np.linalg.norm(xy[:, None, :] - closest, axis=2), axis=1)
        inside = PolygonPath(a).contains_points(xy)
        d_xy = np.where(inside, 0.0, d_edge)
        d_z = np.maximum(np.maximum(self.base_z_m - p_world[:, 2], p_world[:, 2] - self.top_z_m), 0.0)
        return np.hypot(d_xy, d_z)


def read_structure(path: Path | str) -> list[Prism]:
    """The elements of a structure.yaml as prisms; a clear error names the file and element."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read the structure: {exc}") from exc
    prisms = []
    for i, e in enumerate(doc.get("elements") or []):
        try:
            fp = np.asarray(e["footprint"], dtype=np.float64).reshape(-1, 2)
            prisms.append(Prism(str(e.get("name", i)), fp, float(e["base_z_m"]), float(e["top_z_m"])))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: element {e.get('name', i)!r}: {exc}") from exc
    if not prisms:
        raise ValueError(f"{path}: no elements")
    return prisms


class StructureMask:
    """Tells which map points lie on the structure, within `tolerance_m` (map and GNSS error)."""

    def __init__(self, prisms: list[Prism], tolerance_m: float):
        self.prisms = prisms
        self.tolerance_m = tolerance_m

    def distance_m(self, p_world: np.ndarray) -> np.ndarray:
        p = np.asarray(p_world, dtype=np.float64).reshape(-1, 3)
        return np.min(np.stack([pr.distance_m(p) for pr in self.prisms]), axis=0)

    def on_structure(self, p_world: np.ndarray) -> np.ndarray:
        return self.distance_m(p_world) <= self.tolerance_m
