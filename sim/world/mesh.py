"""Triangle meshes of the world: flat faces, faces with spall depressions, rebar, ground and water.

A face carrying spalls is a tensor-product grid whose lines are dense over each
spall (no T-junctions, so the surface stays watertight for the ray caster);
its vertices are pushed into the element by the spall depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.world.defects import Spall, polyline_distance
from sim.world.layout import Face


@dataclass
class MeshPart:
    vertices: np.ndarray  # (V, 3) float64
    triangles: np.ndarray  # (T, 3) int64
    face: int  # index of the Face every triangle belongs to


def _grid_triangles(nu: int, nv: int) -> np.ndarray:
    """Two counter-clockwise (seen from +normal) triangles per cell of an nu x nv vertex grid (v-major)."""
    iu, iv = np.meshgrid(np.arange(nu - 1), np.arange(nv - 1))
    a = (iv * nu + iu).ravel()
    b, c, d = a + 1, a + nu + 1, a + nu
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _cells(lines_u: np.ndarray, lines_v: np.ndarray) -> np.ndarray:
    """Corner indices (cells, 4) of the grid cells (u-major within a v row)."""
    nu = len(lines_u)
    iu, iv = np.meshgrid(np.arange(nu - 1), np.arange(len(lines_v) - 1))
    a = (iv * nu + iu).ravel()
    return np.stack([a, a + 1, a + nu + 1, a + nu], 1)


def spall_patch_grid(s: Spall) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The spall's displaced grid: lines us, vs over its padded bounding box and depth (len(vs), len(us)).

    The surface between a displaced vertex and an undisplaced neighbour is linear, so it leaves the
    face up to one grid step outside the outline (half a step on average: 4-5% of a 10 cm spall's
    area at 2 mm). The vertices within half a step inside the outline stay on the face, so that the
    depression opens where the outline is (on average), as the texture and the labels do."""
    u0, v0, u1, v1 = s.bbox(pad_m=2 * s.mesh_step_m)
    us = np.linspace(u0, u1, max(3, int(np.ceil((u1 - u0) / s.mesh_step_m)) + 1))
    vs = np.linspace(v0, v1, max(3, int(np.ceil((v1 - v0) / s.mesh_step_m)) + 1))
    depth = s.depth_grid(us, vs)
    depth[_within_of_outline(s, us, vs, depth > 0.0, 0.5 * s.mesh_step_m)] = 0.0
    depth[0, :] = depth[-1, :] = 0.0  # the rim of the patch stays on the surface
    depth[:, 0] = depth[:, -1] = 0.0
    return us, vs, depth


def _within_of_outline(
    s: Spall, us: np.ndarray, vs: np.ndarray, inside: np.ndarray, dist_m: float
) -> np.ndarray:
    """(len(vs), len(us)) bool: the grid vertices in `inside` closer than `dist_m` to the outline."""
    out = np.zeros(inside.shape, dtype=bool)
    iv, iu = np.nonzero(inside)
    if len(iv) == 0:
        return out
    outline = s.outline_uv(512)
    d = polyline_distance(np.stack([us[iu], vs[iv]], axis=1), np.vstack([outline, outline[:1]]))[0]
    near = d < dist_m
    out[iv[near], iu[near]] = True
    return out


def face_mesh(face: Face, spalls: list[Spall]) -> tuple[MeshPart, dict[str, tuple]]:
    """A face with spall depressions, and each spall's grid (us, vs, depth) for volume ground truth.

    The face is cut along the lines of the spalls' bounding boxes into large flat cells; the cell of each
    spall is replaced by its fine displaced grid. Faces are axis-aligned, so the patch edges' vertices lie
    exactly on the straight edges of the neighbouring cells and the surface stays closed."""
    patches = {s.id: spall_patch_grid(s) for s in spalls}
    lines_u = np.unique(
        np.concatenate([[0.0, face.size_u_m]] + [[p[0][0], p[0][-1]] for p in patches.values()])
    )
    lines_v = np.unique(
        np.concatenate([[0.0, face.size_v_m]] + [[p[1][0], p[1][-1]] for p in patches.values()])
    )
    U, V = np.meshgrid(lines_u, lines_v)
    verts = [face.to_world(U.ravel(), V.ravel())]
    cells = _cells(lines_u, lines_v)
    centre_u = 0.5 * (U.ravel()[cells[:, 0]] + U.ravel()[cells[:, 1]])
    centre_v = 0.5 * (V.ravel()[cells[:, 0]] + V.ravel()[cells[:, 3]])
    keep = np.ones(len(cells), dtype=bool)
    for us, vs, _ in patches.values():
        keep &= ~((centre_u > us[0]) & (centre_u < us[-1]) & (centre_v > vs[0]) & (centre_v < vs[-1]))
    c = cells[keep]
    tris = [np.concatenate([c[:, [0, 1, 2]], c[:, [0, 2, 3]]])]
    base = len(verts[0])
    for us, vs, depth in patches.values():
        Pu, Pv = np.meshgrid(us, vs)
        verts.append(face.to_world(Pu.ravel(), Pv.ravel(), depth.ravel()))
        tris.append(_grid_triangles(len(us), len(vs)) + base)
        base += Pu.size
    part = MeshPart(np.concatenate(verts), np.concatenate(tris), face.index)
    return part, patches


def grid_volume_m3(
    us: np.ndarray, vs: np.ndarray, depth: np.ndarray, mask: np.ndarray | None = None
) -> float:
    """Volume (m^3) under the piecewise-linear depth surface of `face_mesh` (both triangles of a cell
    have the same area; each contributes area x mean vertex depth)."""
    du, dv = np.diff(us), np.diff(vs)
    area = np.outer(dv, du) / 2
    d00, d10, d11, d01 = depth[:-1, :-1], depth[:-1, 1:], depth[1:, 1:], depth[1:, :-1]
    cell = area * ((d00 + d10 + d11) + (d00 + d11 + d01)) / 3
    if mask is not None:
        cell = cell * mask[:-1, :-1]
    return float(cell.sum())


def rebar_mesh(
    face: Face, spall: Spall, bars: list[tuple[str, float, float, float]], rebar_face: int, sides: int = 10
) -> MeshPart | None:
    """Cylinders for the bars laid bare by a spall (clipped to the spall's bounding box)."""
    if not bars:
        return None
    u0, v0, u1, v1 = spall.bbox(pad_m=0.01)
    ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    verts, tris = [], []
    for axis, off, depth_c, r in bars:
        lo, hi = (u0, u1) if axis == "u" else (v0, v1)
        n_len = max(2, int(np.ceil((hi - lo) / 0.02)) + 1)
        along = np.linspace(lo, hi, n_len)
        A, T = np.meshgrid(ang, along)  # rows along the bar
        across = off + r * np.cos(A)
        depth = depth_c + r * np.sin(A)
        u, v = (T, across) if axis == "u" else (across, T)
        p = face.to_world(u.ravel(), v.ravel(), depth.ravel())
        base = sum(len(x) for x in verts)
        iv, ia = np.meshgrid(np.arange(n_len - 1), np.arange(sides))
        a = (iv * sides + ia).ravel()
        b = (iv * sides + (ia + 1) % sides).ravel()
        c, d = b + sides, a + sides
        t = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        # Orient outward: compare the triangle normal with the radial direction.
        centre_axis = face.to_world(
            *(np.array([0.0]), np.array([off])) if axis == "u" else (np.array([off]), np.array([0.0])),
            depth_c,
        )[0]
        tri_n = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
        radial = p[t].mean(1) - centre_axis
        bar_dir = face.e_u if axis == "u" else face.e_v
        radial -= np.outer(radial @ bar_dir, bar_dir)
        flip = (tri_n * radial).sum(1) < 0
        t[flip] = t[flip][:, ::-1]
        verts.append(p)
        tris.append(t + base)
    return MeshPart(np.concatenate(verts), np.concatenate(tris), rebar_face)


def ground_mesh(face: Face, x_breaks: np.ndarray, z_at_breaks: np.ndarray) -> MeshPart:
    """A ground sheet over the face's rectangle, piecewise planar across x (a stream channel)."""
    us = np.asarray(x_breaks, dtype=np.float64) - face.origin[0]
    vs = np.array([0.0, face.size_v_m])
    U, V = np.meshgrid(us, vs)
    Z = np.tile(np.asarray(z_at_breaks, dtype=np.float64), (2, 1))
    verts = face.to_world(U.ravel(), V.ravel(), -(Z.ravel() - face.origin[2]))
    return MeshPart(verts, _grid_triangles(len(us), 2), face.index)


def flat_mesh(face: Face) -> MeshPart:
    verts = face.to_world(
        np.array([0.0, face.size_u_m, 0.0, face.size_u_m]), np.array([0.0, 0.0, face.size_v_m, face.size_v_m])
    )
    return MeshPart(verts, _grid_triangles(2, 2), face.index)
