"""Primary rays of the stereo pair: cast sparsely, interpolated exactly where that is provably right.

open3d's `cast_rays` costs about the same per ray whatever the scene, so the renderer casts fewer
rays. The image is cut into blocks of `block_px` pixels; the rays through the block corners are
cast. When all four corners of a block hit the same interpolable planar polygon
(`PlanarSurfaces`), every ray of the block meets its plane in front of the camera, and no other
part of the world can lie in front of that plane inside the block's bundle of rays (or all four
see the sky and nothing at all lies in the bundle), every pixel of the block is intersected
with the plane analytically (and checked to land inside the polygon). The occlusion test is
conservative and exact in float64: each other polygon is projected (clipped at the camera) and
tested for overlap with the block's bounding rectangle of ray slopes (x/z, y/z), then for depth
(where the other polygon's plane can be met in front of the block's farthest hit; 1/z is affine
in the slopes, so its extremes over the rectangle are at the corners); occluder groups (spall
depressions, rebar) by their bounding boxes. Every other pixel is cast. Depth, triangle and
face are then the same as casting every pixel, up to float rounding of the hit distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from sim.sensors.camera import CameraRays
from sim.sensors.surfaces import MAX_POLYGON_VERTICES, PlanarSurfaces
from sim.world import BridgeWorld
from sim.world.world import MISS

_Z_NEAR_M = 1e-6  # occluders are clipped this far in front of the camera
_MIN_PLANE_DISTANCE_M = 1e-9  # a camera (almost) in a polygon's plane casts its rays
_EPS_REL = 1e-6  # relative margin of the depth tests (float64 rounding, with room to spare)
_EDGE_CAP = MAX_POLYGON_VERTICES + 1  # a convex polygon clipped by one plane gains at most one vertex
_FILL, _CAST = 1, 0  # block states
_BIN = 8  # blocks per side of the super-blocks that bin the occluders each frame


@dataclass
class CastResult:
    """First hits of one camera's pixel rays, row-major: distance along the unit ray (inf: none) and
    triangle id (`MISS`: none)."""

    t_hit: np.ndarray  # (H*W,) float32
    triangle: np.ndarray  # (H*W,) uint32


class BlockLayout:
    """The corner grid of one camera's blocks and each block's rectangle of ray slopes."""

    def __init__(self, rays: CameraRays, block_px: int):
        w, h = rays.calib.width, rays.calib.height
        self.width, self.height = w, h
        cols = _node_lines(w, block_px)
        rows = _node_lines(h, block_px)
        self.n_cols, self.n_rows = len(cols), len(rows)  # corner nodes per row / column
        self.node_index = (rows[:, None] * w + cols[None, :]).ravel().astype(np.int64)
        self.col_lo = cols[:-1].astype(np.int64)  # pixels owned by block column i: col_lo..col_hi-1
        self.col_hi = np.r_[cols[1:-1], w].astype(np.int64)
        self.row_lo = rows[:-1].astype(np.int64)
        self.row_hi = np.r_[rows[1:-1], h].astype(np.int64)
        d = rays.dirs_cam.reshape(h, w, 3)
        slopes = (d[..., 0] / d[..., 2], d[..., 1] / d[..., 2])
        self.rect = np.empty((len(rows) - 1, len(cols) - 1, 4))  # x0, x1, y0, y1 over the closed block
        for j in range(len(rows) - 1):
            for k, s in enumerate(slopes):
                band = s[rows[j] : rows[j + 1] + 1]  # the block row with its closing pixel row
                lo, hi = band.min(0), band.max(0)
                # reduceat is half-open: add each block's closing column
                self.rect[j, :, 2 * k] = np.minimum(np.minimum.reduceat(lo, cols[:-1]), lo[cols[1:]])
                self.rect[j, :, 2 * k + 1] = np.maximum(np.maximum.reduceat(hi, cols[:-1]), hi[cols[1:]])
        self.is_node = np.zeros(w * h, dtype=np.bool_)
        self.is_node[self.node_index] = True
        # Super-blocks of _BIN x _BIN blocks: each frame lists the occluders that may overlap each.
        nby, nbx = self.rect.shape[:2]
        self.n_bin_rows, self.n_bin_cols = -(-nby // _BIN), -(-nbx // _BIN)
        bins = np.empty((self.n_bin_rows, self.n_bin_cols, 4))
        for J in range(bins.shape[0]):
            for I in range(bins.shape[1]):
                r = self.rect[J * _BIN : (J + 1) * _BIN, I * _BIN : (I + 1) * _BIN].reshape(-1, 4)
                bins[J, I] = r[:, 0].min(), r[:, 1].max(), r[:, 2].min(), r[:, 3].max()
        self.bin_rect = bins.reshape(-1, 4)

    @property
    def n_blocks(self) -> int:
        return len(self.row_lo) * len(self.col_lo)


def _node_lines(n: int, step: int) -> np.ndarray:
    lines = np.arange(0, n, step)
    return lines if lines[-1] == n - 1 else np.r_[lines, n - 1]


class PrimaryRayCaster:
    """Casts the pixel rays of several cameras in as few open3d rays as is exact (see the module)."""

    def __init__(
        self,
        world: BridgeWorld,
        rays: dict[str, CameraRays],
        block_px: int = 4,
        surfaces: PlanarSurfaces | None = None,
    ):
        self.world = world
        self.rays = rays
        self.block_px = int(block_px)
        self.rays_cast = 0  # open3d rays of the last call
        if self.block_px < 2:
            return
        self.surfaces = surfaces or PlanarSurfaces.from_mesh(world.vertices, world.triangles, world.tri_face)
        self.layouts = {name: BlockLayout(r, self.block_px) for name, r in rays.items()}
        s = self.surfaces
        self._tri_component = s.tri_component
        # Outward in-plane edge normals of every polygon (world): inside iff m . (p - a) <= 0.
        nc = s.n_components
        self._edge_m = np.zeros((nc, MAX_POLYGON_VERTICES, 3))
        self._edge_a = np.zeros((nc, MAX_POLYGON_VERTICES, 3))
        for c in range(nc):
            k = int(s.polygon_size[c])
            P = s.polygon[c, :k]
            e = np.roll(P, -1, axis=0) - P
            m = np.cross(e, s.normal[c])
            self._edge_m[c, :k] = m / np.linalg.norm(m, axis=1, keepdims=True)
            self._edge_a[c, :k] = P

    def cast(self, poses: dict[str, np.ndarray], jobs=None) -> dict[str, CastResult]:
        """Hits of every pixel ray of each camera at its pose T_world_cam (4x4). `jobs(fn, args_list)`
        runs compiled work in parallel threads (default: in turn)."""
        run = jobs or (lambda fn, args: [fn(*a) for a in args])
        names = list(poses)
        Rs = {n: np.ascontiguousarray(poses[n][:3, :3], dtype=np.float64) for n in names}
        os_ = {n: np.ascontiguousarray(poses[n][:3, 3], dtype=np.float64) for n in names}
        if self.block_px < 2:
            idx = {n: np.arange(len(self.rays[n].z), dtype=np.int64) for n in names}
            hits = self._cast_pixels(names, idx, Rs, os_)
            self.rays_cast = sum(len(i) for i in idx.values())
            return {n: CastResult(*hits[n]) for n in names}
        # 1. the block corners
        node_idx = {n: self.layouts[n].node_index for n in names}
        node_hits = self._cast_pixels(names, node_idx, Rs, os_)
        out = {}
        for n in names:
            npx = len(self.rays[n].z)
            t = np.empty(npx, dtype=np.float32)
            tri = np.empty(npx, dtype=np.uint32)
            t[node_idx[n]], tri[node_idx[n]] = node_hits[n]
            out[n] = CastResult(t, tri)
        # 2. blocks: interpolate where exact, list the pixels to cast
        recast = {}
        for n in names:
            lay, R, o = self.layouts[n], Rs[n], os_[n]
            frame = self._frame_tables(lay, R, o)
            args = []
            for rows in np.array_split(np.arange(lay.n_bin_rows), 2):  # super-block rows per thread
                if not len(rows):
                    continue
                J0, J1 = int(rows[0]), int(rows[-1]) + 1
                j0, j1 = J0 * _BIN, min(J1 * _BIN, len(lay.row_lo))
                cap = int((lay.row_hi[j1 - 1] - lay.row_lo[j0]) * lay.width)
                buf = np.empty(cap, dtype=np.int64)
                args.append((J0, J1, n, frame, node_hits[n][1], out[n], buf))
            parts = run(self._blocks, args)
            recast[n] = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        # 3. the rest
        rest = self._cast_pixels(names, recast, Rs, os_)
        for n in names:
            out[n].t_hit[recast[n]], out[n].triangle[recast[n]] = rest[n]
        self.rays_cast = sum(len(i) for i in node_idx.values()) + sum(len(i) for i in recast.values())
        return out

    # ------------------------------------------------------------ internals
    def _cast_pixels(self, names, idx, Rs, os_) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """One open3d call for the listed pixels of all cameras."""
        sizes = [len(idx[n]) for n in names]
        rays = np.empty((sum(sizes), 6), dtype=np.float32)
        a = 0
        for n, k in zip(names, sizes, strict=True):
            _pixel_rays(idx[n], self.rays[n].dirs_cam, Rs[n], os_[n], rays[a : a + k])
            a += k
        t, tri = self.world.cast_rays_first(rays) if len(rays) else (np.zeros(0, np.float32),) * 2
        out, a = {}, 0
        for n, k in zip(names, sizes, strict=True):
            out[n] = (t[a : a + k], tri[a : a + k])
            a += k
        return out

    def _frame_tables(self, lay: BlockLayout, R: np.ndarray, o: np.ndarray) -> tuple:
        """Planes, polygon edges and occluders (binned by super-block) seen from one camera pose."""
        s = self.surfaces
        plane = np.empty((s.n_components, 4))
        plane[:, :3] = s.normal @ R  # R^T n
        plane[:, 3] = s.offset_m - s.normal @ o  # camera frame: n_c . q = h_c
        edge = np.empty((s.n_components, MAX_POLYGON_VERTICES, 4))
        edge[..., :3] = self._edge_m @ R
        edge[..., 3] = np.einsum("ckx,ckx->ck", self._edge_m, o[None, None, :] - self._edge_a)
        occ = _project_occluders(s.polygon, s.polygon_size, plane, s.group_box, R, o, _Z_NEAR_M)
        vis, bbox, lines, n_lines, _ = occ
        bins = _bin_occluders(np.nonzero(vis)[0].astype(np.int64), bbox, lines, n_lines, lay.bin_rect)
        return plane, edge, occ, bins

    def _blocks(self, J0, J1, name, frame, node_tri, res: CastResult, buf: np.ndarray) -> np.ndarray:
        """Interpolate super-block rows J0..J1 of a camera; the pixels left to cast."""
        lay = self.layouts[name]
        plane, edge, (_, bbox, lines, n_lines, zmin), (bin_start, bin_items) = frame
        count = _interpolate_blocks(
            J0, J1, lay.n_cols, node_tri, lay.width, lay.col_lo, lay.col_hi, lay.row_lo, lay.row_hi,
            lay.rect, lay.is_node, self.rays[name].dirs_cam, res.t_hit, res.triangle, self._tri_component,
            self.surfaces.triangle, self.surfaces.polygon_size, plane, edge, lay.n_bin_cols, lay.bin_rect,
            bin_start, bin_items, bbox, lines, n_lines, zmin, self.surfaces.n_components, buf,
        )  # fmt: skip
        return buf[:count]


# ------------------------------------------------------------------ kernels
@numba.njit(cache=True, nogil=True)
def _pixel_rays(idx, dirs_cam, R, o, out):
    """Rows (origin, world direction) of the listed pixels, float32."""
    for k in range(len(idx)):
        i = idx[k]
        dx, dy, dz = dirs_cam[i, 0], dirs_cam[i, 1], dirs_cam[i, 2]
        out[k, 0], out[k, 1], out[k, 2] = o[0], o[1], o[2]
        out[k, 3] = R[0, 0] * dx + R[0, 1] * dy + R[0, 2] * dz
        out[k, 4] = R[1, 0] * dx + R[1, 1] * dy + R[1, 2] * dz
        out[k, 5] = R[2, 0] * dx + R[2, 1] * dy + R[2, 2] * dz


@numba.njit(cache=True, nogil=True)
def _project_occluders(polygon, polygon_size, plane, group_box, R, o, z_near):
    """Per occluder (polygons, then group boxes), in ray slopes (x/z, y/z) of the camera: visible,
    bounding rectangle (x0, x1, y0, y1), the projected polygon's edges as lines (a, b, c) with
    a x + b y + c <= 0 inside (polygons only), and the nearest camera z (group boxes only)."""
    nc = len(polygon_size)
    no = nc + len(group_box)
    vis = np.zeros(no, dtype=np.bool_)
    bbox = np.zeros((no, 4))
    lines = np.zeros((no, _EDGE_CAP, 3))
    n_lines = np.zeros(no, dtype=np.int64)
    zmin = np.full(no, np.inf)
    q = np.empty((MAX_POLYGON_VERTICES, 3))
    clip = np.empty((_EDGE_CAP, 2))
    for c in range(nc):
        k = polygon_size[c]
        for i in range(k):
            for r in range(3):
                q[i, r] = (
                    R[0, r] * (polygon[c, i, 0] - o[0])
                    + R[1, r] * (polygon[c, i, 1] - o[1])
                    + R[2, r] * (polygon[c, i, 2] - o[2])
                )
        # Sutherland-Hodgman against z >= z_near, projecting as we go
        m = 0
        for i in range(k):
            j = (i + 1) % k
            zi, zj = q[i, 2], q[j, 2]
            if zi >= z_near:
                clip[m, 0], clip[m, 1] = q[i, 0] / zi, q[i, 1] / zi
                m += 1
            if (zi >= z_near) != (zj >= z_near):
                s = (z_near - zi) / (zj - zi)
                clip[m, 0] = (q[i, 0] + s * (q[j, 0] - q[i, 0])) / z_near
                clip[m, 1] = (q[i, 1] + s * (q[j, 1] - q[i, 1])) / z_near
                m += 1
        if m < 2:
            continue
        vis[c] = True
        x0, x1, y0, y1 = np.inf, -np.inf, np.inf, -np.inf
        area = 0.0
        for i in range(m):
            j = (i + 1) % m
            x0, x1 = min(x0, clip[i, 0]), max(x1, clip[i, 0])
            y0, y1 = min(y0, clip[i, 1]), max(y1, clip[i, 1])
            area += clip[i, 0] * clip[j, 1] - clip[j, 0] * clip[i, 1]
        bbox[c, 0], bbox[c, 1], bbox[c, 2], bbox[c, 3] = x0, x1, y0, y1
        scale = max(x1 - x0, y1 - y0)
        if m >= 3 and abs(area) > 1e-12 * scale * scale:  # not seen edge-on: its edges separate too
            sign = 1.0 if area > 0 else -1.0
            for i in range(m):
                j = (i + 1) % m
                ex, ey = clip[j, 0] - clip[i, 0], clip[j, 1] - clip[i, 1]
                a, b = sign * ey, -sign * ex
                lines[c, i, 0], lines[c, i, 1] = a, b
                lines[c, i, 2] = -(a * clip[i, 0] + b * clip[i, 1])
            n_lines[c] = m
    corner = np.empty((8, 3))
    for g in range(len(group_box)):
        for b in range(8):
            p0 = group_box[g, (b >> 0) & 1, 0] - o[0]
            p1 = group_box[g, (b >> 1) & 1, 1] - o[1]
            p2 = group_box[g, (b >> 2) & 1, 2] - o[2]
            for r in range(3):
                corner[b, r] = R[0, r] * p0 + R[1, r] * p1 + R[2, r] * p2
        x0, x1, y0, y1, zm = np.inf, -np.inf, np.inf, -np.inf, np.inf
        seen = False
        for b in range(8):
            if corner[b, 2] >= z_near:
                x, y = corner[b, 0] / corner[b, 2], corner[b, 1] / corner[b, 2]
                x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), max(y1, y)
                zm = min(zm, corner[b, 2])
                seen = True
            for axis in range(3):  # the 12 edges: corners differing in one bit
                b2 = b | (1 << axis)
                if b2 == b:
                    continue
                za, zb = corner[b, 2], corner[b2, 2]
                if (za >= z_near) != (zb >= z_near):
                    s = (z_near - za) / (zb - za)
                    x = (corner[b, 0] + s * (corner[b2, 0] - corner[b, 0])) / z_near
                    y = (corner[b, 1] + s * (corner[b2, 1] - corner[b, 1])) / z_near
                    x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), max(y1, y)
                    zm = min(zm, z_near)
                    seen = True
        if seen:
            h = nc + g
            vis[h] = True
            bbox[h, 0], bbox[h, 1], bbox[h, 2], bbox[h, 3] = x0, x1, y0, y1
            zmin[h] = zm
    return vis, bbox, lines, n_lines, zmin


@numba.njit(cache=True, nogil=True)
def _bin_occluders(visible, bbox, lines, n_lines, bin_rect):
    """CSR lists (start, items) of the visible occluders whose projection may overlap each super-block
    (bounding boxes, then the polygon's edges as separating lines)."""
    nb = len(bin_rect)
    start = np.zeros(nb + 1, dtype=np.int64)
    items = np.empty(nb * len(visible), dtype=np.int64)
    m = 0
    for b in range(nb):
        x0, x1, y0, y1 = bin_rect[b, 0], bin_rect[b, 1], bin_rect[b, 2], bin_rect[b, 3]
        for k in range(len(visible)):
            c = visible[k]
            if bbox[c, 0] > x1 or bbox[c, 1] < x0 or bbox[c, 2] > y1 or bbox[c, 3] < y0:
                continue
            apart = False
            for e in range(n_lines[c]):
                la, lb, lc = lines[c, e, 0], lines[c, e, 1], lines[c, e, 2]
                if lc + min(la * x0, la * x1) + min(lb * y0, lb * y1) > 0.0:
                    apart = True
                    break
            if not apart:
                items[m] = c
                m += 1
        start[b + 1] = m
    return start, items[:m]


@numba.njit(cache=True, nogil=True)
def _interpolate_blocks(
    J0, J1, n_cols, node_tri, width, col_lo, col_hi, row_lo, row_hi, rect, is_node, dirs_cam, t_hit, tri,
    tri_component, component_triangle, polygon_size, plane, edge,
    n_bin_cols, bin_rect, bin_start, bin_items, bbox, lines, n_lines, zmin, nc, recast,
):  # fmt: skip
    """Fill the blocks of super-block rows J0..J1 where exact; list the other pixels (not corners) in
    `recast`; return how many. node_tri: the cast triangle (or MISS) of every corner node. A
    super-block whose blocks all see the same polygon (or the sky) is tested for occlusion once, with
    its own slope rectangle and farthest depth."""

    def occluded(x0, x1, y0, y1, own, inv_zmax, lo, hi):
        """Whether an occluder of bin_items[lo:hi] but `own` may be met in front of depth 1 / inv_zmax
        (0: infinity) by a ray with slopes in [x0, x1] x [y0, y1]."""
        for k in range(lo, hi):
            c = bin_items[k]
            if c == own:
                continue
            if bbox[c, 0] > x1 or bbox[c, 1] < x0 or bbox[c, 2] > y1 or bbox[c, 3] < y0:
                continue
            apart = False
            for e in range(n_lines[c]):
                a, b, cc = lines[c, e, 0], lines[c, e, 1], lines[c, e, 2]
                if cc + min(a * x0, a * x1) + min(b * y0, b * y1) > 0.0:
                    apart = True
                    break
            if apart:
                continue
            if c >= nc:  # group box: its nearest point against the farthest hit
                if inv_zmax <= 0.0 or zmin[c] * inv_zmax < 1.0 + _EPS_REL:
                    return True
                continue
            # polygon: 1 / z of its plane is affine in the slopes: is it met nearer than the farthest hit?
            nx, ny, nz, h = plane[c, 0], plane[c, 1], plane[c, 2], plane[c, 3]
            if abs(h) <= _MIN_PLANE_DISTANCE_M:
                return True
            if h > 0:
                kmax = (nz + max(nx * x0, nx * x1) + max(ny * y0, ny * y1)) / h
            else:
                kmax = (nz + min(nx * x0, nx * x1) + min(ny * y0, ny * y1)) / h
            if kmax > inv_zmax * (1.0 - _EPS_REL):
                return True
        return False

    def inside(own, t, dx, dy, dz):
        """Whether the point t along direction d (camera frame) lies in component own's polygon."""
        for e in range(polygon_size[own]):
            if edge[own, e, 3] + t * (edge[own, e, 0] * dx + edge[own, e, 1] * dy + edge[own, e, 2] * dz) > 0:
                return False
        return True

    count = 0
    nby, nbx = rect.shape[0], rect.shape[1]
    own_b = np.empty((_BIN, _BIN), dtype=np.int64)
    invz_b = np.empty((_BIN, _BIN))
    state_b = np.empty((_BIN, _BIN), dtype=np.int64)
    for J in range(J0, J1):
        ja, jb = J * _BIN, min((J + 1) * _BIN, nby)
        for I in range(n_bin_cols):
            ia, ib = I * _BIN, min((I + 1) * _BIN, nbx)
            bn = J * n_bin_cols + I
            lo, hi = bin_start[bn], bin_start[bn + 1]
            # 1. each block's corners: the sky, or the front of one polygon over the whole rectangle
            uniform, common, invz_min = True, -3, np.inf
            for j in range(ja, jb):
                for i in range(ia, ib):
                    own, invz, state = -3, 0.0, _CAST
                    for corner in range(4):
                        p = node_tri[(j + (corner >> 1)) * n_cols + i + (corner & 1)]
                        c = -2 if p == MISS else tri_component[p]
                        if corner == 0:
                            own = c
                        elif c != own:
                            own = -1
                    if own == -2:
                        state = _FILL
                    elif own >= 0 and abs(plane[own, 3]) > _MIN_PLANE_DISTANCE_M:
                        # 1 / z of the plane is affine in the slopes: every ray of the rectangle meets it
                        # in front if it does at the corners; the farthest hit is at a corner too.
                        x0, x1, y0, y1 = rect[j, i, 0], rect[j, i, 1], rect[j, i, 2], rect[j, i, 3]
                        nx, ny, nz, h = plane[own, 0], plane[own, 1], plane[own, 2], plane[own, 3]
                        if h < 0.0:
                            invz = (nz + max(nx * x0, nx * x1) + max(ny * y0, ny * y1)) / h
                        else:
                            invz = (nz + min(nx * x0, nx * x1) + min(ny * y0, ny * y1)) / h
                        if invz > 0.0:
                            state = _FILL
                    own_b[j - ja, i - ia], invz_b[j - ja, i - ia], state_b[j - ja, i - ia] = own, invz, state
                    if state != _FILL or (common != -3 and own != common):
                        uniform = False
                    common = own
                    invz_min = min(invz_min, invz)
            safe = uniform and not occluded(
                bin_rect[bn, 0], bin_rect[bn, 1], bin_rect[bn, 2], bin_rect[bn, 3], common, invz_min, lo, hi
            )
            # 2. per block: occlusion (unless the super-block passed), then fill or list for casting
            for j in range(ja, jb):
                for i in range(ia, ib):
                    own, state = own_b[j - ja, i - ia], state_b[j - ja, i - ia]
                    x0, x1, y0, y1 = rect[j, i, 0], rect[j, i, 1], rect[j, i, 2], rect[j, i, 3]
                    invz = invz_b[j - ja, i - ia]
                    if state == _FILL and not safe and occluded(x0, x1, y0, y1, own, invz, lo, hi):
                        state = _CAST
                    c0, c1 = col_lo[i], col_hi[i]
                    if state == _CAST:
                        for r in range(row_lo[j], row_hi[j]):
                            for px in range(r * width + c0, r * width + c1):
                                if not is_node[px]:
                                    recast[count] = px
                                    count += 1
                        continue
                    if own == -2:
                        for r in range(row_lo[j], row_hi[j]):
                            for px in range(r * width + c0, r * width + c1):
                                t_hit[px] = np.inf
                                tri[px] = MISS
                        continue
                    nx, ny, nz, h = plane[own, 0], plane[own, 1], plane[own, 2], plane[own, 3]
                    # The slopes map projectively onto the plane: with the rectangle's corners inside the
                    # convex polygon, so is every pixel of the block.
                    check = False
                    for corner in range(4):
                        cx = x1 if corner & 1 else x0
                        cy = y1 if corner & 2 else y0
                        if not inside(own, h / (nx * cx + ny * cy + nz), cx, cy, 1.0):
                            check = True
                            break
                    rep = component_triangle[own]
                    for r in range(row_lo[j], row_hi[j]):
                        for px in range(r * width + c0, r * width + c1):
                            dx, dy, dz = dirs_cam[px, 0], dirs_cam[px, 1], dirs_cam[px, 2]
                            t = h / (nx * dx + ny * dy + nz * dz)
                            if not check or inside(own, t, dx, dy, dz):
                                t_hit[px] = t
                                tri[px] = rep
                            elif not is_node[px]:
                                recast[count] = px
                                count += 1
    return count
