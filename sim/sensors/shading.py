"""Radiance and defect class of ray hits, looked up in the world's baked texture atlas.

Per hit: the triangle's face gives surface coordinates (an affine map of the
hit point, stored per triangle), the pixel footprint on the surface picks the
mip level (area-averaged texels, so sub-pixel cracks darken by their covered
share), and four texels are blended bilinearly. Faces without baked light
(ground, water, road, rebar) are multiplied by their lightmap.
"""

from __future__ import annotations

import numpy as np

from sim.world import BridgeWorld
from sim.world.texture import LABEL_MASK, N_LEVELS, RAD_PER_CODE
from sim.world.world import MISS


class SurfaceShader:
    def __init__(self, world: BridgeWorld):
        self.world = world
        atlas = world.atlas
        faces = world.faces
        inv = np.array([1.0 / world.looks[f.index].texel_m for f in faces])
        # Level-0 texel coordinates of every triangle's vertices: a hit's are its barycentric blend.
        e_u = np.array([f.e_u for f in faces]) * inv[:, None]
        e_v = np.array([f.e_v for f in faces]) * inv[:, None]
        org = np.array([f.origin for f in faces])
        tf = world.tri_face
        v = world.vertices[world.triangles]  # (T, 3, 3)
        rel = v - org[tf][:, None, :]
        tu = np.einsum("tkc,tc->tk", rel, e_u[tf])
        tv = np.einsum("tkc,tc->tk", rel, e_v[tf])
        self.tu0 = tu[:, 0].astype(np.float32)
        self.tu1 = (tu[:, 1] - tu[:, 0]).astype(np.float32)
        self.tu2 = (tu[:, 2] - tu[:, 0]).astype(np.float32)
        self.tv0 = tv[:, 0].astype(np.float32)
        self.tv1 = (tv[:, 1] - tv[:, 0]).astype(np.float32)
        self.tv2 = (tv[:, 2] - tv[:, 0]).astype(np.float32)
        self.inv_texel = inv.astype(np.float32)
        period = np.where([world.looks[f.index].wrap for f in faces], atlas.tile_texels, 1 << 40)
        self.period = period.astype(np.float32)
        # Index arithmetic in int32 when the atlas allows (twice as fast as int64 in numpy).
        it = self.index_dtype = np.int32 if atlas.data.size < 2**31 - 1 else np.int64
        lv = np.arange(N_LEVELS)
        self.side = (atlas.tile_texels[:, None] >> lv[None, :]).reshape(-1).astype(it)  # per (face, level)
        width0, height0 = atlas.tiles_u * atlas.tile_texels, atlas.tiles_v * atlas.tile_texels
        self.max_x = ((width0[:, None] >> lv[None, :]).reshape(-1) - 1).astype(it)
        self.max_y = ((height0[:, None] >> lv[None, :]).reshape(-1) - 1).astype(it)
        self.first_tile = atlas.first_tile.astype(it)
        self.tiles_u = atlas.tiles_u.astype(it)
        self.base = atlas.base.reshape(-1).astype(it)
        self.wrap = np.array([world.looks[f.index].wrap for f in faces])
        self.any_wrap_face = self.wrap.any()
        self.tri_face = tf.astype(np.int32)
        self.level_scale = (0.5 ** np.arange(N_LEVELS)).astype(np.float32)
        self.separate_light = np.array([not world.looks[f.index].baked_light for f in faces])
        sky = world.config.lighting.sky_irradiance
        self.sky_radiance = (1.1 * sky, 0.9 * sky)  # zenith, horizon
        self._irradiance: dict[int, np.ndarray] = {}

    def shade(
        self,
        dx: np.ndarray,
        dy: np.ndarray,
        dz: np.ndarray,
        t_hit: np.ndarray,
        prim: np.ndarray,
        bary: np.ndarray,
        normals: np.ndarray,
        pixel_angle_rad: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(radiance float32 (N,), class id uint8 (N,)) of rays along unit directions (dx, dy, dz) with their
        cast results: distance, triangle (`MISS`: the ray sees the sky), barycentric (u, v), normal."""
        take = np.take
        hit = prim != MISS
        t = np.where(hit, t_hit, np.float32(0.0))
        tri = np.where(hit, prim, 0).astype(self.index_dtype)
        face = take(self.tri_face, tri)
        b1, b2 = bary[:, 0], bary[:, 1]
        tu = take(self.tu0, tri) + b1 * take(self.tu1, tri) + b2 * take(self.tu2, tri)
        tv = take(self.tv0, tri) + b1 * take(self.tv1, tri) + b2 * take(self.tv2, tri)
        cos = np.abs(normals[:, 0] * dx + normals[:, 1] * dy + normals[:, 2] * dz)
        tu_plane, tv_plane = tu, tv
        wrapped = np.nonzero(take(self.wrap, face))[0] if self.any_wrap_face else np.zeros(0, np.int64)
        if len(wrapped):  # tiling textures: coordinates modulo the period (only those hits)
            per = take(self.period, take(face, wrapped))
            tu, tv = tu.copy(), tv.copy()
            tu[wrapped] = np.mod(tu[wrapped], per)
            tv[wrapped] = np.mod(tv[wrapped], per)
        # Footprint in level-0 texels: ray spread over the surface, stretched at grazing incidence.
        foot = t * pixel_angle_rad * take(self.inv_texel, face) / np.sqrt(np.maximum(cos, np.float32(0.05)))
        # round(log2(foot)) = exponent of foot * sqrt(2) in [0.5, 1) * 2^e, minus one
        level = np.frexp(foot * np.float32(np.sqrt(2.0)))[1] - 1
        level = np.clip(level, 0, N_LEVELS - 1).astype(self.index_dtype)
        k = face * N_LEVELS + level
        scale = take(self.level_scale, level)
        x = tu * scale - np.float32(0.5)
        y = tv * scale - np.float32(0.5)
        x0f = np.floor(x)
        y0f = np.floor(y)
        fx = x - x0f
        fy = y - y0f
        side = take(self.side, k)
        x0 = x0f.astype(self.index_dtype)
        y0 = y0f.astype(self.index_dtype)
        # Before the first texel centre: wrapped faces take the last column (the tile is the period),
        # the others clamp; past the last texel, clamp.
        if len(wrapped):
            sw = take(side, wrapped)
            xw, yw = take(x0, wrapped), take(y0, wrapped)
            x0[wrapped] = np.where(xw < 0, xw + sw, xw)
            y0[wrapped] = np.where(yw < 0, yw + sw, yw)
        x0 = np.clip(x0, 0, take(self.max_x, k))
        y0 = np.clip(y0, 0, take(self.max_y, k))
        tx = x0 // side
        ty = y0 // side
        tile = take(self.first_tile, face) + ty * take(self.tiles_u, face) + tx
        todo = ~take(self.world.atlas.baked, tile)
        if todo.any():
            self.world.ensure_baked(tile[todo])
        n1 = side + 1
        idx = take(self.base, tile * N_LEVELS + level) + (y0 - ty * side) * n1 + (x0 - tx * side)
        data = self.world.atlas.data
        c00 = take(data, idx)
        c01 = take(data, idx + 1)
        idx += n1
        c10 = take(data, idx)
        c11 = take(data, idx + 1)
        r00 = (c00 >> 2).astype(np.float32)
        r01 = (c01 >> 2).astype(np.float32)
        top = r00 + fx * (r01 - r00)
        r10 = (c10 >> 2).astype(np.float32)
        bot = r10 + fx * ((c11 >> 2).astype(np.float32) - r10)
        rad = (top + fy * (bot - top)) * np.float32(RAD_PER_CODE)
        right = fx >= 0.5
        near = np.where(fy < 0.5, np.where(right, c01, c00), np.where(right, c11, c10))
        labels = (near & LABEL_MASK).astype(np.uint8)
        sep = take(self.separate_light, face) & hit
        if sep.any():
            self._apply_lightmaps(rad, sep, face, tu_plane, tv_plane, normals)
        miss = ~hit
        if miss.any():
            zen, hor = self.sky_radiance
            rad[miss] = hor + (zen - hor) * np.clip(dz[miss], 0.0, 1.0)
            labels[miss] = 0
        return rad, labels

    def _apply_lightmaps(
        self,
        rad: np.ndarray,
        sep: np.ndarray,
        face: np.ndarray,
        tu: np.ndarray,
        tv: np.ndarray,
        normals: np.ndarray,
    ) -> None:
        """Multiply hits on faces without baked light by their lightmap (tu, tv: unwrapped level-0 texels)."""
        idx = np.nonzero(sep)[0]
        fsub = face[idx]
        light = self.world.config.lighting
        for f in np.nonzero(np.bincount(fsub, minlength=len(self.world.faces)))[0]:
            sel = idx[fsub == f]
            face_obj = self.world.faces[int(f)]
            lm = self.world.lightmap(int(f))
            irr = self._irradiance.get(int(f))
            if irr is None:
                irr = self._irradiance[int(f)] = lm.irradiance(light)
            scale = np.float32(self.world.looks[int(f)].texel_m / lm.texel_m)
            h, w = irr.shape
            gx = np.clip(tu[sel] * scale - np.float32(0.5), 0, np.float32(w - 1.001))
            gy = np.clip(tv[sel] * scale - np.float32(0.5), 0, np.float32(h - 1.001))
            x0 = gx.astype(np.int64)
            y0 = gy.astype(np.int64)
            fx = gx - x0.astype(np.float32)
            fy = gy - y0.astype(np.float32)
            i00 = y0 * w + x0  # lightmaps are at least 2 x 2 and gx < w - 1, so i00 + 1 + w is inside
            flat = irr.ravel()
            top = np.take(flat, i00) * (1 - fx) + np.take(flat, i00 + 1) * fx
            bot = np.take(flat, i00 + w) * (1 - fx) + np.take(flat, i00 + w + 1) * fx
            e = top * (1 - fy) + bot * fy
            if face_obj.host_face >= 0:  # rebar in a spall: lit through its own normal, darker in the hole
                facing = np.abs(normals[sel] @ face_obj.normal.astype(np.float32))
                e = e * (0.25 + 0.45 * facing)
            rad[sel] *= e.astype(np.float32)
