"""The surfaces to inspect and their sampling into small cells.

Targets (docs/interfaces.md): the vertical faces and the underside of every element with
`inspect: true`, less what touches the ground, the water or another element. A wall is one
footprint edge extruded from base to top; an underside is the footprint at the base height.
Cells are squares of about `cell_size_m` on each surface; a cell is dropped when the point just
outside it lies inside another element (contact), when it is below the ground or water, or,
for an underside, when it is closer to the ground than `min_underside_gap_m` (nothing can fly
under it).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from fnmatch import fnmatchcase
from typing import Literal

import numpy as np
from matplotlib.path import Path as MplPath

from flight.planner.geometry import StructureGeometry
from flight.structure import Structure

CONTACT_PROBE_M = 0.02  # how far outside a cell the contact test looks
COMPASS = {  # wall normals (ENU) the face selectors name
    "east": (1.0, 0.0),
    "+x": (1.0, 0.0),
    "west": (-1.0, 0.0),
    "-x": (-1.0, 0.0),
    "north": (0.0, 1.0),
    "+y": (0.0, 1.0),
    "south": (0.0, -1.0),
    "-y": (0.0, -1.0),
}
COMPASS_COS = float(np.cos(np.radians(45.0)))  # a wall faces a direction within 45 degrees of it


@dataclass
class Surface:
    """One planar target surface of an element."""

    index: int
    name: str  # "pier1.wall2", "deck.underside"
    element: str
    element_kind: str
    kind: Literal["wall", "underside"]
    normal: np.ndarray  # (3,) outward unit normal
    edge: int = -1  # walls: the footprint edge (p0 = footprint[edge])
    # walls: edge from p0 to p1 (counter-clockwise footprint order), z range
    p0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    p1: np.ndarray = field(default_factory=lambda: np.zeros(2))
    z_lo: float = 0.0
    z_hi: float = 0.0
    # undersides: footprint polygon at height z_lo (= z_hi)
    polygon: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def along(self) -> np.ndarray:
        """Unit horizontal direction p0 -> p1 of a wall (3,)."""
        d = self.p1 - self.p0
        d = d / np.linalg.norm(d)
        return np.array([d[0], d[1], 0.0])

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))


@dataclass
class SurfaceCells:
    """Sample cells of all target surfaces (the unit of coverage)."""

    p: np.ndarray  # (M, 3) centres, world
    n: np.ndarray  # (M, 3) outward unit normals
    t1: np.ndarray  # (M, 3) unit tangent (along the wall / x of the underside grid)
    t2: np.ndarray  # (M, 3) unit tangent (up the wall / y of the underside grid)
    area: np.ndarray  # (M,) m^2
    surface: np.ndarray  # (M,) index into the surface list

    def __len__(self) -> int:
        return len(self.p)

    def subset(self, mask: np.ndarray) -> SurfaceCells:
        return SurfaceCells(
            self.p[mask], self.n[mask], self.t1[mask], self.t2[mask], self.area[mask], self.surface[mask]
        )


def target_surfaces(structure: Structure) -> list[Surface]:
    """Walls and undersides of the elements to inspect (before contact removal)."""
    out: list[Surface] = []
    for el in structure.elements:
        if not el.inspect:
            continue
        xy = el.footprint_xy
        n = len(xy)
        for i in range(n):
            p0, p1 = xy[i], xy[(i + 1) % n]
            d = (p1 - p0) / np.linalg.norm(p1 - p0)
            normal = np.array([d[1], -d[0], 0.0])  # outward for a counter-clockwise polygon
            out.append(
                Surface(
                    index=len(out),
                    name=f"{el.name}.wall{i}",
                    element=el.name,
                    element_kind=el.kind,
                    kind="wall",
                    normal=normal,
                    edge=i,
                    p0=p0.copy(),
                    p1=p1.copy(),
                    z_lo=el.base_z_m,
                    z_hi=el.top_z_m,
                )
            )
        out.append(
            Surface(
                index=len(out),
                name=f"{el.name}.underside",
                element=el.name,
                element_kind=el.kind,
                kind="underside",
                normal=np.array([0.0, 0.0, -1.0]),
                z_lo=el.base_z_m,
                z_hi=el.base_z_m,
                polygon=xy.copy(),
            )
        )
    return out


class SelectionError(ValueError):
    """An element or face selector matches nothing; the message lists what there is."""


def _element_matches(el_name: str, el_kind: str, pattern: str) -> bool:
    return fnmatchcase(el_name, pattern) or el_kind == pattern


def _face_matches(s: Surface, pattern: str) -> bool:
    p = pattern.lower()
    if p in ("wall", "walls"):
        return s.kind == "wall"
    if p in ("underside", "undersides"):
        return s.kind == "underside"
    if p in COMPASS:
        if s.kind != "wall":
            return False
        return float(np.dot(s.normal[:2], COMPASS[p])) >= COMPASS_COS - 1e-9
    return fnmatchcase(s.name, pattern)


def select_surfaces(
    surfaces: list[Surface], elements: list[str] | None, faces: list[str] | None, structure_name: str
) -> list[Surface]:
    """The target surfaces of the selected elements (names, shell patterns like 'pier*', or kinds
    like 'girder') and faces ('walls', 'underside', a compass direction of a wall's normal:
    'north' .. 'west' or '+x' .. '-y', or surface name patterns like 'pier1.wall*'), renumbered.
    None selects everything. A selector that matches nothing is an error."""
    out = surfaces
    if elements:
        for pat in elements:
            if not any(_element_matches(s.element, s.element_kind, pat) for s in surfaces):
                names = sorted({s.element for s in surfaces})
                kinds = sorted({s.element_kind for s in surfaces})
                raise SelectionError(
                    f"elements: '{pat}' matches no element of '{structure_name}' to inspect "
                    f"(elements: {', '.join(names)}; kinds: {', '.join(kinds)})"
                )
        out = [s for s in out if any(_element_matches(s.element, s.element_kind, p) for p in elements)]
    if faces:
        for pat in faces:
            if not any(_face_matches(s, pat) for s in out):
                raise SelectionError(
                    f"faces: '{pat}' matches no face of the selected elements of '{structure_name}' "
                    "(use walls, underside, north/south/east/west, or names like "
                    f"{', '.join(s.name for s in out[:3])})"
                )
        out = [s for s in out if any(_face_matches(s, p) for p in faces)]
    return [replace(s, index=k) for k, s in enumerate(out)]


def _wall_cells(s: Surface, cell: float) -> tuple[np.ndarray, ...]:
    length = s.length_m
    height = s.z_hi - s.z_lo
    ns, nz = max(1, int(np.ceil(length / cell))), max(1, int(np.ceil(height / cell)))
    ds, dz = length / ns, height / nz
    sv = (np.arange(ns) + 0.5) * ds
    zv = s.z_lo + (np.arange(nz) + 0.5) * dz
    S, Z = np.meshgrid(sv, zv, indexing="ij")
    along = s.along
    p = np.column_stack([s.p0[0] + along[0] * S.ravel(), s.p0[1] + along[1] * S.ravel(), Z.ravel()])
    m = len(p)
    return (
        p,
        np.tile(s.normal, (m, 1)),
        np.tile(along, (m, 1)),
        np.tile([0.0, 0.0, 1.0], (m, 1)),
        np.full(m, ds * dz),
    )


def _underside_cells(s: Surface, cell: float) -> tuple[np.ndarray, ...]:
    poly = s.polygon
    # grid aligned with the longest edge, so rectangles at any heading are sampled cleanly
    edges = np.roll(poly, -1, axis=0) - poly
    k = int(np.argmax(np.linalg.norm(edges, axis=1)))
    ax = edges[k] / np.linalg.norm(edges[k])
    ay = np.array([-ax[1], ax[0]])
    local = np.column_stack([poly @ ax, poly @ ay])
    lo, hi = local.min(axis=0), local.max(axis=0)
    nu = max(1, int(np.ceil((hi[0] - lo[0]) / cell)))
    nv = max(1, int(np.ceil((hi[1] - lo[1]) / cell)))
    du, dv = (hi[0] - lo[0]) / nu, (hi[1] - lo[1]) / nv
    U, V = np.meshgrid(lo[0] + (np.arange(nu) + 0.5) * du, lo[1] + (np.arange(nv) + 0.5) * dv, indexing="ij")
    xy = np.outer(U.ravel(), ax) + np.outer(V.ravel(), ay)
    xy = xy[MplPath(poly).contains_points(xy)]
    m = len(xy)
    p = np.column_stack([xy, np.full(m, s.z_lo)])
    t1 = np.tile([ax[0], ax[1], 0.0], (m, 1))
    t2 = np.tile([ay[0], ay[1], 0.0], (m, 1))
    return p, np.tile(s.normal, (m, 1)), t1, t2, np.full(m, du * dv)


def sample_cells(
    structure: Structure,
    geometry: StructureGeometry,
    surfaces: list[Surface],
    cell_size_m: float,
    min_underside_gap_m: float,
) -> SurfaceCells:
    """Cells of the target surfaces, less contact, buried, submerged and unreachable-underside cells."""
    parts = []
    for s in surfaces:
        cells = _wall_cells(s, cell_size_m) if s.kind == "wall" else _underside_cells(s, cell_size_m)
        parts.append((*cells, np.full(len(cells[0]), s.index)))
    if not parts:
        z = np.zeros((0, 3))
        return SurfaceCells(z, z, z, z, np.zeros(0), np.zeros(0, dtype=np.int64))
    p, n, t1, t2, area, surf = (np.concatenate([pt[i] for pt in parts]) for i in range(6))
    probe = p + CONTACT_PROBE_M * n
    keep = geometry.inside_element(probe) < 0
    floor = structure.floor_z(p[:, :2])
    keep &= p[:, 2] >= floor + CONTACT_PROBE_M
    is_under = n[:, 2] < -0.5
    keep &= ~(is_under & (p[:, 2] - floor < min_underside_gap_m))
    return SurfaceCells(p[keep], n[keep], t1[keep], t2[keep], area[keep], surf[keep].astype(np.int64))
