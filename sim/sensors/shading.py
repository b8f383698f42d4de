"""Radiance, defect class and depth of ray hits, looked up in the world's baked texture atlas.

One compiled pass per pixel (numba, GIL released, so chunks run in parallel threads): the hit
triangle gives the face, the hit point gives the face's level-0 texel coordinates (an affine map
of the hit distance, per face and camera), the pixel footprint on the surface picks the mip level
(area-averaged texels, so sub-pixel cracks darken by their covered share), and four texels are
blended bilinearly. Faces without baked light (ground, water, road, rebar) are multiplied by their
lightmap. Tiles and lightmaps not made yet are reported back, made, and the chunk is shaded again.
"""

from __future__ import annotations

import math
import threading

import numba
import numpy as np

from sim.world import BridgeWorld
from sim.world.texture import LABEL_MASK, N_LEVELS, RAD_PER_CODE
from sim.world.world import MISS

_MIN_COS = 0.05  # footprint stretch at grazing incidence is capped at 1 / sqrt(_MIN_COS)
_REBAR_LIGHT = (0.25, 0.45)  # rebar in a spall: lit through its own normal, darker in the hole


class SurfaceShader:
    """Per-face tables of the atlas and lightmaps, and the per-pixel shading pass."""

    def __init__(self, world: BridgeWorld):
        self.world = world
        atlas, faces, looks = world.atlas, world.faces, world.looks
        nf = len(faces)
        self.tri_face = world.tri_face.astype(np.int32)
        v = world.vertices[world.triangles]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        self.tri_normal = n.astype(np.float32)
        self.inv_texel = np.array([1.0 / looks[f.index].texel_m for f in faces])
        self.origin = np.array([f.origin for f in faces], dtype=np.float64)
        # In-plane axes scaled to level-0 texels: u_texel = (p - origin) . axis_u
        self.axis_u = np.array([f.e_u for f in faces]) * self.inv_texel[:, None]
        self.axis_v = np.array([f.e_v for f in faces]) * self.inv_texel[:, None]
        self.wrap = np.array([looks[f.index].wrap for f in faces], dtype=np.bool_)
        self.period = np.where(self.wrap, atlas.tile_texels, 1 << 40).astype(np.float64)
        lv = np.arange(N_LEVELS)
        self.side = (atlas.tile_texels[:, None] >> lv[None, :]).reshape(-1).astype(np.int64)
        # Tiles of unique faces are a power of two wide: a texel's tile is a shift away.
        unique = ~self.wrap[:, None].repeat(N_LEVELS, 1).reshape(-1)
        if np.any(((self.side & (self.side - 1)) != 0) & unique) or np.any(self.side[unique] < 1):
            raise ValueError("texture atlas: tiles of unique faces must be a power of two texels wide")
        self.side_shift = np.where(unique, np.log2(np.maximum(self.side, 1)), 0).astype(np.int64)
        width0, height0 = atlas.tiles_u * atlas.tile_texels, atlas.tiles_v * atlas.tile_texels
        self.max_x = ((width0[:, None] >> lv[None, :]).reshape(-1) - 1).astype(np.int64)
        self.max_y = ((height0[:, None] >> lv[None, :]).reshape(-1) - 1).astype(np.int64)
        self.first_tile = atlas.first_tile.astype(np.int64)
        self.tiles_u = atlas.tiles_u.astype(np.int64)
        self.base = atlas.base.reshape(-1).astype(np.int64)
        self.level_scale = 0.5 ** np.arange(N_LEVELS, dtype=np.float64)
        self.separate_light = np.array([not looks[f.index].baked_light for f in faces], dtype=np.bool_)
        self.rebar = np.array([f.host_face >= 0 for f in faces], dtype=np.bool_)
        self.face_normal = np.array([f.normal for f in faces], dtype=np.float32)
        sky = world.config.lighting.sky_irradiance
        self.sky_zenith, self.sky_horizon = 1.1 * sky, 0.9 * sky
        # Lightmaps of the separately lit faces, packed: face f's irradiance (h, w) at lm_offset[f].
        self.lm_offset = np.full(nf, -1, dtype=np.int64)
        self.lm_w = np.zeros(nf, dtype=np.int64)
        self.lm_h = np.zeros(nf, dtype=np.int64)
        self.lm_scale = np.zeros(nf, dtype=np.float64)  # lightmap texels per level-0 texel
        self.lm_data = np.zeros(1, dtype=np.float32)
        self._lm_lock = threading.Lock()

    # ------------------------------------------------------------------ API
    def face_offsets(self, p_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Level-0 texel coordinates (u, v) of a camera centre on every face's plane: with a hit at
        distance t along the unit world direction d, u = u_cam + t * (axis_u . d)."""
        rel = np.asarray(p_world_cam, dtype=np.float64)[None, :] - self.origin
        return np.einsum("fc,fc->f", rel, self.axis_u), np.einsum("fc,fc->f", rel, self.axis_v)

    def shade(
        self,
        lo: int,
        hi: int,
        t_hit: np.ndarray,
        prim: np.ndarray,
        dirs_cam: np.ndarray,
        pixel_angle_rad: np.ndarray,
        z_per_t: np.ndarray,
        R_world_cam: np.ndarray,
        p_world_cam: np.ndarray,
        radiance: np.ndarray,
        labels: np.ndarray,
        depth_m: np.ndarray,
    ) -> None:
        """Shade pixels lo..hi of one camera in place: radiance (float32), class id (uint8) and z-depth
        (float32, 0 on a miss) from the cast results t_hit (float32) and triangle (uint32, `MISS`)."""
        R = np.ascontiguousarray(R_world_cam, dtype=np.float64)
        u_cam, v_cam = self.face_offsets(p_world_cam)
        atlas = self.world.atlas
        for _attempt in range(3):
            need_tile = np.zeros(len(atlas.baked), dtype=np.bool_)
            need_lm = np.zeros(len(self.lm_offset), dtype=np.bool_)
            lm = self.lightmaps()
            missing = _shade_pixels(
                lo, hi, t_hit, prim, dirs_cam, pixel_angle_rad, z_per_t, R, u_cam, v_cam,
                self.tri_face, self.tri_normal, self.inv_texel, self.axis_u, self.axis_v,
                self.wrap, self.period, self.side, self.side_shift, self.max_x, self.max_y, self.first_tile,
                self.tiles_u, self.base, self.level_scale, atlas.baked, atlas.data,
                self.separate_light, self.rebar, self.face_normal, *lm,
                self.sky_zenith, self.sky_horizon, radiance, labels, depth_m, need_tile, need_lm,
            )  # fmt: skip
            if not missing:
                return
            if need_tile.any():
                self.world.ensure_baked(np.nonzero(need_tile)[0])
            for f in np.nonzero(need_lm)[0]:
                self._add_lightmap(int(f))
        raise RuntimeError("shading: texture tiles or lightmaps stayed missing after baking them")

    def lightmaps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A consistent snapshot of the packed lightmaps (offsets, widths, heights, scales, data):
        the shading pass reads it without the GIL while another thread may append a lightmap, and
        an offset seen without its data would read past the end of the array."""
        with self._lm_lock:
            return (
                self.lm_offset.copy(),
                self.lm_w.copy(),
                self.lm_h.copy(),
                self.lm_scale.copy(),
                self.lm_data,
            )

    # ------------------------------------------------------------ internals
    def _add_lightmap(self, f: int) -> None:
        """Compute face f's lightmap (ray cast, cached by the world) and append it to the packed data."""
        with self._lm_lock:
            if self.lm_offset[f] >= 0:
                return
            lm = self.world.lightmap(f)
            irr = np.ascontiguousarray(lm.irradiance(self.world.config.lighting), dtype=np.float32)
            h, w = irr.shape
            data = np.concatenate([self.lm_data, irr.ravel()])
            self.lm_w[f], self.lm_h[f] = w, h
            self.lm_scale[f] = self.world.looks[f].texel_m / lm.texel_m
            self.lm_data = data  # readers keep their snapshot (`lightmaps`) until their next call
            self.lm_offset[f] = len(data) - irr.size


@numba.njit(cache=True, nogil=True, fastmath=True)
def _shade_pixels(
    lo, hi, t_hit, prim, dirs_cam, pixel_angle, z_per_t, R, u_cam, v_cam,
    tri_face, tri_normal, inv_texel, axis_u, axis_v, wrap, period, side_tab, side_shift, max_x, max_y,
    first_tile, tiles_u, base, level_scale, baked, data, separate_light, rebar, face_normal,
    lm_offset, lm_w, lm_h, lm_scale, lm_data, sky_zenith, sky_horizon,
    radiance, labels, depth_m, need_tile, need_lm,
):  # fmt: skip
    """The per-pixel pass of `SurfaceShader.shade`; returns how many pixels met a missing tile or
    lightmap (flagged in need_tile / need_lm)."""
    missing = 0
    top_level = N_LEVELS - 1
    for i in range(lo, hi):
        dcx, dcy, dcz = dirs_cam[i, 0], dirs_cam[i, 1], dirs_cam[i, 2]
        dx = R[0, 0] * dcx + R[0, 1] * dcy + R[0, 2] * dcz
        dy = R[1, 0] * dcx + R[1, 1] * dcy + R[1, 2] * dcz
        dz = R[2, 0] * dcx + R[2, 1] * dcy + R[2, 2] * dcz
        p = prim[i]
        if p == MISS:  # the sky: brighter towards the zenith
            radiance[i] = sky_horizon + (sky_zenith - sky_horizon) * min(max(dz, 0.0), 1.0)
            labels[i] = 0
            depth_m[i] = 0.0
            continue
        t = np.float64(t_hit[i])
        f = tri_face[p]
        # the texture's coordinates are the hit projected onto the face's plane (a tiling texture:
        # the triangle's own), so the footprint stretches with the incidence on that plane; on a
        # spall's steep wall the triangle's incidence would pick a level many texels too coarse
        if wrap[f]:
            cos = abs(tri_normal[p, 0] * dx + tri_normal[p, 1] * dy + tri_normal[p, 2] * dz)
        else:
            cos = abs(face_normal[f, 0] * dx + face_normal[f, 1] * dy + face_normal[f, 2] * dz)
        tu = u_cam[f] + t * (axis_u[f, 0] * dx + axis_u[f, 1] * dy + axis_u[f, 2] * dz)
        tv = v_cam[f] + t * (axis_v[f, 0] * dx + axis_v[f, 1] * dy + axis_v[f, 2] * dz)
        wu, wv = tu, tv
        if wrap[f]:  # tiling textures: coordinates modulo the period
            wu -= period[f] * math.floor(wu / period[f])
            wv -= period[f] * math.floor(wv / period[f])
        # Footprint in level-0 texels: ray spread over the surface, stretched at grazing incidence;
        # the mip level is round(log2(footprint)).
        # footprint^2 = fn^2 / cos; level l while footprint * sqrt(2) >= 2^l, i.e. fn^2 >= 2^(2l - 1) cos
        fn = t * pixel_angle[i] * inv_texel[f]
        q = fn * fn
        c = max(cos, _MIN_COS)
        level = 0
        thr = 2.0 * c
        while level < top_level and q >= thr:
            level += 1
            thr *= 4.0
        k = f * N_LEVELS + level
        x = wu * level_scale[level] - 0.5
        y = wv * level_scale[level] - 0.5
        x0f = math.floor(x)
        y0f = math.floor(y)
        fx = x - x0f
        fy = y - y0f
        side = side_tab[k]
        x0 = np.int64(x0f)
        y0 = np.int64(y0f)
        # Before the first texel centre: wrapped faces take the last column (the tile is the period),
        # the others clamp; past the last texel, clamp.
        if wrap[f]:
            if x0 < 0:
                x0 += side
            if y0 < 0:
                y0 += side
        x0 = min(max(x0, 0), max_x[k])
        y0 = min(max(y0, 0), max_y[k])
        tx = 0  # wrapped faces are one tile
        ty = 0
        if not wrap[f]:
            tx = x0 >> side_shift[k]
            ty = y0 >> side_shift[k]
        tile = first_tile[f] + ty * tiles_u[f] + tx
        if not baked[tile]:
            need_tile[tile] = True
            missing += 1
            continue
        n1 = side + 1
        idx = base[tile * N_LEVELS + level] + (y0 - ty * side) * n1 + (x0 - tx * side)
        c00 = data[idx]
        c01 = data[idx + 1]
        c10 = data[idx + n1]
        c11 = data[idx + n1 + 1]
        r00 = np.float64(c00 >> 2)
        r01 = np.float64(c01 >> 2)
        r10 = np.float64(c10 >> 2)
        r11 = np.float64(c11 >> 2)
        top = r00 + fx * (r01 - r00)
        bot = r10 + fx * (r11 - r10)
        rad = (top + fy * (bot - top)) * RAD_PER_CODE
        right = fx >= 0.5
        near = (c01 if right else c00) if fy < 0.5 else (c11 if right else c10)
        if separate_light[f]:
            off = lm_offset[f]
            if off < 0:
                need_lm[f] = True
                missing += 1
                continue
            w = lm_w[f]
            h = lm_h[f]
            gx = min(max(tu * lm_scale[f] - 0.5, 0.0), w - 1.001)
            gy = min(max(tv * lm_scale[f] - 0.5, 0.0), h - 1.001)
            ix = np.int64(gx)
            iy = np.int64(gy)
            ex = gx - ix
            ey = gy - iy
            j = off + iy * w + ix  # lightmaps are at least 2 x 2 and gx < w - 1: j + w + 1 is inside
            e_top = lm_data[j] * (1.0 - ex) + lm_data[j + 1] * ex
            e_bot = lm_data[j + w] * (1.0 - ex) + lm_data[j + w + 1] * ex
            e = e_top * (1.0 - ey) + e_bot * ey
            if rebar[f]:
                facing = abs(
                    tri_normal[p, 0] * face_normal[f, 0]
                    + tri_normal[p, 1] * face_normal[f, 1]
                    + tri_normal[p, 2] * face_normal[f, 2]
                )
                e *= _REBAR_LIGHT[0] + _REBAR_LIGHT[1] * facing
            rad *= e
        radiance[i] = rad
        labels[i] = near & LABEL_MASK
        depth_m[i] = t * z_per_t[i]
    return missing
