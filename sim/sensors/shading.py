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



class SurfaceShader:
    def __init__(self, world: BridgeWorld):
        self.world = world
        atlas = world.atlas
        faces = world.faces
        inv = np.array([1.0 / world.looks[f.index].texel_m for f in faces])
        e_u = np.array([f.e_u for f in faces]) * inv[:, None]
        e_v = np.array([f.e_v for f in faces]) * inv[:, None]
        org = np.array([f.origin for f in faces])
        # Per face (struct of arrays, np.take-friendly): texel coordinates = A . p + b.
        self.Au = [np.ascontiguousarray(e_u[:, i], dtype=np.float32) for i in range(3)]
        self.Av = [np.ascontiguousarray(e_v[:, i], dtype=np.float32) for i in range(3)]
        self.bu = (-(org * e_u).sum(1)).astype(np.float32)
        self.bv = (-(org * e_v).sum(1)).astype(np.float32)
        self.inv_texel = inv.astype(np.float32)
        period = np.where([world.looks[f.index].wrap for f in faces], atlas.tile_texels, 1 << 40)
        self.period = period.astype(np.float32)
        lv = np.arange(N_LEVELS)
        self.side = (atlas.tile_texels[:, None] >> lv[None, :]).reshape(-1)  # tile side per (face, level)
        self.max_x = ((atlas.tiles_u * atlas.tile_texels)[:, None] >> lv[None, :]).reshape(-1) - 1
        self.max_y = ((atlas.tiles_v * atlas.tile_texels)[:, None] >> lv[None, :]).reshape(-1) - 1
        self.first_tile = atlas.first_tile
        self.tiles_u = atlas.tiles_u
        self.base = atlas.base.reshape(-1)
        self.wrap = np.array([world.looks[f.index].wrap for f in faces])
        self.any_wrap_face = self.wrap.any()
        self.tri_face = world.tri_face.astype(np.int32)
        # True triangle normals (spall walls, bars) for footprints and rebar shading, facing out.
        v = world.vertices[world.triangles]
        n_tri = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        n_tri /= np.maximum(np.linalg.norm(n_tri, axis=1, keepdims=True), 1e-15)
        face_n = np.array([f.normal for f in faces])[world.tri_face]
        rebar = np.array([f.host_face >= 0 for f in faces])[world.tri_face]
        flip = ((n_tri * face_n).sum(1) < 0) & ~rebar  # bars are already oriented out of the bar
        n_tri[flip] *= -1
        self.tri_n = [np.ascontiguousarray(n_tri[:, i], dtype=np.float32) for i in range(3)]
        self.level_scale = (0.5 ** np.arange(N_LEVELS)).astype(np.float32)
        self.separate_light = np.array([not world.looks[f.index].baked_light for f in faces])
        sky = world.config.lighting.sky_irradiance
        self.sky_radiance = (1.1 * sky, 0.9 * sky)  # zenith, horizon
        self._irradiance: dict[int, np.ndarray] = {}

    def shade(self, origin: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, t_hit: np.ndarray,
              prim: np.ndarray, pixel_angle_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(radiance float32 (N,), class id uint8 (N,)) of rays from `origin` (3,) along unit directions
        (dx, dy, dz) with their cast results (prim < 0: a miss, which sees the sky)."""
        take = np.take
        hit = prim >= 0
        t = np.where(hit, t_hit, np.float32(0.0))
        tri = np.where(hit, prim, 0)
        face = take(self.tri_face, tri)
        px = np.float32(origin[0]) + t * dx
        py = np.float32(origin[1]) + t * dy
        pz = np.float32(origin[2]) + t * dz
        tu = take(self.Au[0], face) * px + take(self.Au[1], face) * py + take(self.Au[2], face) * pz \
            + take(self.bu, face)
        tv = take(self.Av[0], face) * px + take(self.Av[1], face) * py + take(self.Av[2], face) * pz \
            + take(self.bv, face)
        nx, ny, nz = take(self.tri_n[0], tri), take(self.tri_n[1], tri), take(self.tri_n[2], tri)
        cos = np.abs(nx * dx + ny * dy + nz * dz)
        wrap = take(self.wrap, face) if self.any_wrap_face else None
        tu_plane, tv_plane = tu, tv
        if wrap is not None and wrap.any():
            per = take(self.period, face)
            tu = np.where(wrap, np.mod(tu, per), tu)
            tv = np.where(wrap, np.mod(tv, per), tv)
        # Footprint in level-0 texels: ray spread over the surface, stretched at grazing incidence.
        foot = t * pixel_angle_rad * take(self.inv_texel, face) / np.sqrt(np.maximum(cos, np.float32(0.05)))
        level = np.clip(np.rint(np.log2(np.maximum(foot, np.float32(1e-6)))), 0, N_LEVELS - 1).astype(np.int64)
        k = face * N_LEVELS + level
        scale = take(self.level_scale, level)
        x = tu * scale - np.float32(0.5)
        y = tv * scale - np.float32(0.5)
        x0f = np.floor(x)
        y0f = np.floor(y)
        fx = x - x0f
        fy = y - y0f
        side = take(self.side, k)
        x0 = x0f.astype(np.int64)
        y0 = y0f.astype(np.int64)
        # Before the first texel centre: wrapped faces take the last column (the tile is the period),
        # the others clamp; past the last texel, clamp.
        if wrap is not None:
            x0 = np.where(x0 < 0, np.where(wrap, x0 + side, 0), x0)
            y0 = np.where(y0 < 0, np.where(wrap, y0 + side, 0), y0)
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
            self._apply_lightmaps(rad, sep, face, tu_plane, tv_plane, (nx, ny, nz))
        miss = ~hit
        if miss.any():
            zen, hor = self.sky_radiance
            rad[miss] = hor + (zen - hor) * np.clip(dz[miss], 0.0, 1.0)
            labels[miss] = 0
        return rad, labels

    def _apply_lightmaps(self, rad: np.ndarray, sep: np.ndarray, face: np.ndarray, tu: np.ndarray,
                         tv: np.ndarray, normals: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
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
            texel = self.world.looks[int(f)].texel_m
            gx = np.clip(tu[sel] * (texel / lm.texel_m) - 0.5, 0, irr.shape[1] - 1.001)
            gy = np.clip(tv[sel] * (texel / lm.texel_m) - 0.5, 0, irr.shape[0] - 1.001)
            x0 = gx.astype(np.int64)
            y0 = gy.astype(np.int64)
            x1 = np.minimum(x0 + 1, irr.shape[1] - 1)
            y1 = np.minimum(y0 + 1, irr.shape[0] - 1)
            fx, fy = gx - x0, gy - y0
            e = (irr[y0, x0] * (1 - fx) + irr[y0, x1] * fx) * (1 - fy) + (irr[y1, x0] * (1 - fx)
                                                                          + irr[y1, x1] * fx) * fy
            if face_obj.host_face >= 0:  # rebar in a spall: lit through its own normal, darker in the hole
                n = face_obj.normal
                facing = normals[0][sel] * n[0] + normals[1][sel] * n[1] + normals[2][sel] * n[2]
                e = e * (0.25 + 0.45 * np.clip(facing, 0, 1))
            rad[sel] *= e.astype(np.float32)
