"""Defects only on the structure: a region is kept when its surface cells lie on the structure the
log describes (LOG/structure.yaml, docs/interfaces.md: vertical prisms in world ENU), not on the
ground, the water or the background the camera also saw, and when the surface it was measured on
faces the way a face of the structure there does (`StructureMask.on_face`): the fused map rounds
the concave corner where a pier meets the ground into a bevel, which lies within the tolerance of
the pier but faces neither the pier's side nor anything else the structure has.

Needs the map in the mission's world frame (telemetry alignment); without it (world = VIO frame)
the structure cannot be placed and nothing is masked.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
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
        d_edge = np.min(_segment_distances_m(xy, a, np.roll(a, -1, axis=0)), axis=1)
        inside = PolygonPath(a).contains_points(xy)
        return np.hypot(np.where(inside, 0.0, d_edge), self._z_outside_m(p_world[:, 2]))

    def _z_outside_m(self, z_m: np.ndarray) -> np.ndarray:
        """How far heights lie below the base or above the top (0 between them)."""
        return np.maximum(np.maximum(self.base_z_m - z_m, z_m - self.top_z_m), 0.0)

    @cached_property
    def faces(self) -> list[tuple[np.ndarray, Callable[[np.ndarray], float]]]:
        """(outward unit normal (3,), distance (m) of a point (3,) to the face) of each side, the
        top and the bottom (made once per prism)."""
        a = self.footprint_xy_m
        b = np.roll(a, -1, axis=0)
        x, y = a[:, 0], a[:, 1]
        ccw = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) > 0.0
        out = []
        for p0, p1 in zip(a, b, strict=True):
            e = p1 - p0
            length = float(np.linalg.norm(e))
            if length < 1e-9:
                continue
            n = np.array([e[1], -e[0], 0.0]) / length * (1.0 if ccw else -1.0)
            out.append((n, self._side_distance(p0, p1)))
        out.append((np.array([0.0, 0.0, 1.0]), self._cap_distance(self.top_z_m)))
        out.append((np.array([0.0, 0.0, -1.0]), self._cap_distance(self.base_z_m)))
        return out

    def _side_distance(self, p0: np.ndarray, p1: np.ndarray) -> Callable[[np.ndarray], float]:
        a, b = p0[None], p1[None]

        def dist(p: np.ndarray) -> float:
            d_xy = _segment_distances_m(p[None, :2], a, b)[0, 0]
            return float(np.hypot(d_xy, self._z_outside_m(p[2])))

        return dist

    def _cap_distance(self, z_m: float) -> Callable[[np.ndarray], float]:
        def dist(p: np.ndarray) -> float:
            flat = np.array([[p[0], p[1], 0.5 * (self.base_z_m + self.top_z_m)]])
            return float(np.hypot(self.distance_m(flat)[0], p[2] - z_m))

        return dist


def _segment_distances_m(xy: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, N) distance of points xy (M, 2) to the segments a[n] -> b[n] ((N, 2) each)."""
    ab = b - a
    t = np.einsum("mnk,nk->mn", xy[:, None, :] - a[None], ab) / np.maximum(np.sum(ab * ab, axis=1), 1e-12)
    closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(xy[:, None, :] - closest, axis=2)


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

    def on_face(self, p_world: np.ndarray, normal_world: np.ndarray, max_angle_deg: float) -> bool:
        """Whether a surface at `p_world` (3,) facing `normal_world` (3,) lies on a face of the
        structure: some face within the tolerance of it faces the same way within `max_angle_deg`."""
        p = np.asarray(p_world, dtype=np.float64).reshape(3)
        n = np.asarray(normal_world, dtype=np.float64).reshape(3)
        n = n / max(float(np.linalg.norm(n)), 1e-12)
        cos_max = float(np.cos(np.radians(max_angle_deg)))
        return any(
            float(np.dot(face_n, n)) >= cos_max and dist(p) <= self.tolerance_m
            for prism in self.prisms
            for face_n, dist in prism.faces
        )
