"""Defects (cracks, spalls) and distractors in face surface coordinates, with exact ground truth.

A crack is a set of branches, each a polyline (u, v) with a width at every
vertex. A spall is an irregular star-shaped opening with a depth field that
is zero on the outline; the mesh is displaced by it (sim/world/mesh.py), the
texture shows exposed aggregate inside it (sim/world/texture.py).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from sim.world.noise import fbm


@dataclass
class CrackBranch:
    uv_m: np.ndarray  # (M, 2) polyline on the face
    width_m: np.ndarray  # (M,) full width at each vertex


@dataclass
class Crack:
    id: str
    face: int
    branches: list[CrackBranch]

    def bbox(self, pad_m: float = 0.0) -> tuple[float, float, float, float]:
        pts = np.concatenate([b.uv_m for b in self.branches])
        w = max(float(b.width_m.max()) for b in self.branches)
        lo, hi = pts.min(0) - pad_m - w, pts.max(0) + pad_m + w
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    @property
    def length_m(self) -> float:
        return float(sum(np.linalg.norm(np.diff(b.uv_m, axis=0), axis=1).sum() for b in self.branches))

    def segment_widths(self) -> tuple[np.ndarray, np.ndarray]:
        """Lengths and mean widths of all polyline segments."""
        lens, widths = [], []
        for b in self.branches:
            lens.append(np.linalg.norm(np.diff(b.uv_m, axis=0), axis=1))
            widths.append(0.5 * (b.width_m[1:] + b.width_m[:-1]))
        return np.concatenate(lens), np.concatenate(widths)


@dataclass
class Spall:
    """Opening r(theta) = radius (1 + sum a_k cos(k theta + phi_k)) in a frame rotated by `angle_rad`
    and squeezed by `aspect` along its y; depth = max_depth * rim profile * roughness."""

    id: str
    face: int
    center_uv_m: tuple[float, float]
    radius_m: float
    aspect: float
    angle_rad: float
    harmonics: np.ndarray  # (K, 2): amplitude, phase for k = 2..K+1
    depth_m: float  # depth scale (the deepest point is at most this)
    rim_width: float  # fraction of the radius over which the wall drops to full depth
    noise_seed: int
    mesh_step_m: float
    rebar: list = field(default_factory=list)  # exposed bars: (axis 'u'|'v', offset_m, depth_m, radius_m)

    def _local(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        du, dv = u - self.center_uv_m[0], v - self.center_uv_m[1]
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        x = c * du + s * dv
        y = (-s * du + c * dv) / self.aspect
        return np.hypot(x, y), np.arctan2(y, x)

    def outline_radius(self, theta: np.ndarray) -> np.ndarray:
        k = np.arange(2, 2 + len(self.harmonics))
        return self.radius_m * (
            1.0 + (self.harmonics[:, 0] * np.cos(np.multiply.outer(theta, k) + self.harmonics[:, 1])).sum(-1)
        )

    def s(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Normalised radius: < 1 inside the opening."""
        r, th = self._local(u, v)
        return r / self.outline_radius(th)

    def outline_uv(self, n: int = 128) -> np.ndarray:
        """The opening polygon (n, 2), counter-clockwise in (u, v)."""
        th = np.linspace(-np.pi, np.pi, n, endpoint=False)
        r = self.outline_radius(th)
        x, y = r * np.cos(th), r * np.sin(th) * self.aspect
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        return np.stack([self.center_uv_m[0] + c * x - s * y, self.center_uv_m[1] + s * x + c * y], axis=1)

    def bbox(self, pad_m: float = 0.0) -> tuple[float, float, float, float]:
        o = self.outline_uv(256)
        lo, hi = o.min(0) - pad_m, o.max(0) + pad_m
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def depth_grid(self, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
        """Depth below the surface (m, >= 0) on the grid vs x us (shape (len(vs), len(us)))."""
        U, V = np.meshgrid(us, vs)
        s = self.s(U, V)
        rim = np.clip((1.0 - s) / self.rim_width, 0.0, 1.0) ** 0.6
        rough = fbm(self.noise_seed, us, vs, cell=max(self.radius_m * 0.5, 0.01), octaves=5, gain=0.55)
        grain = fbm(self.noise_seed + 7, us, vs, cell=0.006, octaves=2, gain=0.5)
        m = np.clip(0.78 + 0.3 * rough + 0.08 * grain, 0.3, 1.0)
        return (self.depth_m * rim * m).astype(np.float64)


@dataclass
class Distractor:
    """Something that looks like a defect but is not. Shapes in face coordinates."""

    id: str
    kind: str  # formwork_joint | tie_hole | stain | efflorescence | marking
    face: int
    center_uv_m: tuple[float, float]
    size_m: tuple[float, float] = (0.0, 0.0)  # half-extents (u, v) of the affected area
    strokes_uv_m: list = field(default_factory=list)  # markings: polylines (M, 2)
    stroke_width_m: float = 0.0
    strength: float = 0.0  # relative albedo change (negative darkens)
    noise_seed: int = 0

    def outline_uv(self) -> np.ndarray:
        cu, cv = self.center_uv_m
        hu, hv = self.size_m
        if self.kind == "tie_hole":
            th = np.linspace(0, 2 * np.pi, 8, endpoint=False)
            return np.stack([cu + hu * np.cos(th), cv + hu * np.sin(th)], axis=1)
        if self.kind == "formwork_joint":
            return np.array([[cu - hu, cv - hv], [cu + hu, cv + hv]])
        return np.array([[cu - hu, cv - hv], [cu + hu, cv - hv], [cu + hu, cv + hv], [cu - hu, cv + hv]])


# ----------------------------------------------------------------- generation
def make_crack(
    rng: np.random.Generator,
    crack_id: str,
    face: int,
    start_uv: np.ndarray,
    heading_rad: float,
    length_m: float,
    max_width_m: float,
    max_branches: int,
    step_m: float = 0.005,
) -> Crack:
    """A tortuous crack: a persistent random walk with a tapering width, plus a few thinner branches."""

    def walk(p0: np.ndarray, heading: float, length: float, w_max: float, taper_start: bool) -> CrackBranch:
        n = max(3, round(length / step_m))
        turn = np.cumsum(rng.normal(0.0, 0.06, n))
        turn -= np.linspace(0, 1, n) * turn[-1] * 0.7  # drift back towards the main heading
        jag = rng.normal(0.0, 0.45, n)  # zig-zag around aggregate at the step scale
        sway = 0.2 * np.sin(np.linspace(0, rng.uniform(1, 4) * np.pi, n) + rng.uniform(0, 6))
        ang = heading + turn + sway + jag
        steps = step_m * rng.uniform(0.7, 1.3, n)[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        pts = p0 + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
        s = np.linspace(0.0, 1.0, len(pts))
        prof = np.sin(np.pi * s) if taper_start else np.cos(0.5 * np.pi * s)
        wiggle = 1.0 + 0.12 * np.sin(np.linspace(0, rng.uniform(6, 20), len(pts)) + rng.uniform(0, 6))
        w = w_max * np.clip(np.maximum(prof, 0.12) ** 0.45 * wiggle, 0.1, 1.0)
        return CrackBranch(pts, w)

    main = walk(np.asarray(start_uv, dtype=np.float64), heading_rad, length_m, max_width_m, True)
    branches = [main]
    for _ in range(int(rng.integers(0, max_branches + 1))):
        k = int(rng.integers(len(main.uv_m) // 5, max(len(main.uv_m) * 4 // 5, len(main.uv_m) // 5 + 1)))
        seg = main.uv_m[min(k + 1, len(main.uv_m) - 1)] - main.uv_m[max(k - 1, 0)]
        parent = float(np.arctan2(seg[1], seg[0]))
        ang = parent + rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.0)
        b_len = length_m * rng.uniform(0.15, 0.45)
        branches.append(walk(main.uv_m[k], ang, b_len, float(main.width_m[k]) * rng.uniform(0.4, 0.7), False))
    return Crack(crack_id, face, branches)


def make_spall(
    rng: np.random.Generator,
    spall_id: str,
    face: int,
    center_uv: tuple[float, float],
    extent_m: float,
    depth_m: float,
    mesh_step_range_m: tuple[float, float],
) -> Spall:
    """An irregular spall about `extent_m` across and at most `depth_m` deep."""
    n_h = 6
    k = np.arange(2, 2 + n_h)
    harm = np.stack([rng.uniform(0.03, 0.22, n_h) / k**0.6, rng.uniform(0, 2 * np.pi, n_h)], axis=1)
    aspect = float(rng.uniform(0.55, 1.0))
    radius = extent_m / 2 / (1 + harm[:, 0].sum() * 0.6)
    lo, hi = mesh_step_range_m
    step = float(np.clip(extent_m / 60.0, lo, hi))
    spall = Spall(
        spall_id,
        face,
        (float(center_uv[0]), float(center_uv[1])),
        float(radius),
        aspect,
        float(rng.uniform(0, np.pi)),
        harm,
        float(depth_m),
        float(rng.uniform(0.15, 0.35)),
        int(rng.integers(1, 2**31 - 1)),
        step,
    )
    spall.radius_m *= extent_m / max_extent(spall.outline_uv(256))  # exactly `extent_m` across
    return spall


def spall_rebar(
    spall: Spall,
    cover_m: float,
    diameter_m: float,
    spacing_m: float,
    phase_uv_m: tuple[float, float],
    max_depth_m: float,
) -> list[tuple[str, float, float, float]]:
    """Bars of the face's reinforcement grid that the spall lays bare: ('u' bars run along u at a fixed v)."""
    r = diameter_m / 2
    bars = []
    u0, v0, u1, v1 = spall.bbox()
    layers = (
        ("u", cover_m + r, v0, v1, phase_uv_m[1]),
        ("v", cover_m + diameter_m + r, u0, u1, phase_uv_m[0]),
    )
    for axis, depth_c, lo, hi, phase in layers:
        if max_depth_m < depth_c - r * 0.4:  # the bar's top must be below the spall floor somewhere
            continue
        first = np.ceil((lo - phase) / spacing_m) * spacing_m + phase
        for off in np.arange(first, hi, spacing_m):
            bars.append((axis, float(off), float(depth_c), float(r)))
    return bars


def polyline_distance(pts: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance of points (N, 2) to a polyline (M, 2); also the nearest segment index and its parameter."""
    tree = cKDTree(line)
    _, k = tree.query(pts)
    best_d = np.full(len(pts), np.inf)
    best_seg = np.zeros(len(pts), dtype=np.int64)
    best_t = np.zeros(len(pts))
    for off in (-1, 0):
        seg = np.clip(k + off, 0, len(line) - 2)
        a, b = line[seg], line[seg + 1]
        ab = b - a
        t = np.clip(((pts - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-18), 0.0, 1.0)
        d = np.linalg.norm(pts - (a + t[:, None] * ab), axis=1)
        better = d < best_d
        best_d[better], best_seg[better], best_t[better] = d[better], seg[better], t[better]
    return best_d, best_seg, best_t


def polygon_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def polygon_centroid(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    a = cross.sum() / 2
    return np.array(
        [((x + np.roll(x, -1)) * cross).sum() / (6 * a), ((y + np.roll(y, -1)) * cross).sum() / (6 * a)]
    )


def max_extent(points: np.ndarray) -> float:
    """Largest distance between any two points (through the convex hull)."""
    from scipy.spatial import ConvexHull

    pts = np.asarray(points, dtype=np.float64)
    with contextlib.suppress(Exception):  # degenerate (collinear) point sets: use them all
        pts = pts[ConvexHull(pts).vertices]
    d = pts[:, None, :] - pts[None, :, :]
    return float(np.sqrt((d**2).sum(-1)).max())
