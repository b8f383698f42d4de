"""Procedural surface appearance, baked per face into a mip-mapped texture atlas.

Each face gets its own texels (concrete: unique, `texel_m` apart; ground,
water and road: a tile that repeats). A texel stores the lit radiance
(Lambertian, baked from the world's lightmaps) in 14 bits and the defect
class (0 none, 1 crack, 2 spalling) in 2 bits of one uint16. Cracks are baked
by area coverage: a texel is darkened by the fraction of it the crack covers,
and box-filtered mip levels carry that fraction on, so a crack thinner than a
pixel still darkens the pixel by the share of it that the crack covers.
Tiles of a face are baked the first time a ray hits them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightlog import CLASS_ID
from sim.world.config import LightingConfig, TextureConfig
from sim.world.defects import Crack, Distractor, Spall, polyline_distance
from sim.world.layout import Face
from sim.world.noise import fbm, smoothstep, value_noise

RADIANCE_MAX = 1.6  # radiance (albedo x irradiance, sun irradiance = 1) mapped to the top code
_RAD_CODES = (1 << 14) - 1
RAD_PER_CODE = RADIANCE_MAX / _RAD_CODES
LABEL_MASK = 3
CRACK_LABEL, SPALL_LABEL = CLASS_ID["crack"], CLASS_ID["spalling"]  # label codes
N_LEVELS = 7
_ALIGN = 1 << (N_LEVELS - 1)
TILE_TEXELS = 512  # side of the baking unit of unique faces (1 m at 2 mm texels)
TILE_MARGIN = (
    _ALIGN  # extra level-0 texels baked past a tile's edge (its guard column and row at every level)
)


@dataclass
class FaceLook:
    """What a face's texture needs besides its geometry."""

    seed: int
    base_albedo: float
    wrap: bool  # tiles (ground, water, road, rebar) or unique (concrete)
    texel_m: float
    baked_light: bool  # lighting baked into the texels (else a separate lightmap multiplies)
    cracks: list[Crack]
    spalls: list[Spall]
    distractors: list[Distractor]
    formwork: bool
    tie_holes: bool
    formwork_phase_m: tuple[float, float] = (0.0, 0.0)
    tie_phase_m: tuple[float, float] = (0.3, 0.3)
    material: str = "concrete"
    tile_m: float = 0.0  # repeat period of wrapped textures


# ----------------------------------------------------------------- layers
def band_coverage(dist_m: np.ndarray, width_m: np.ndarray | float, texel_m: float) -> np.ndarray:
    """Fraction of a texel (side `texel_m`, centre `dist_m` from a line) covered by a band of `width_m`."""
    h = texel_m / 2
    w = np.asarray(width_m) / 2
    d = np.abs(dist_m)
    return (np.clip(np.minimum(d + w, h) - np.maximum(d - w, -h), 0.0, None) / texel_m).astype(np.float32)


def _periodic_distance(x: np.ndarray, period: float, phase: float) -> np.ndarray:
    r = np.mod(x - phase, period)
    return np.minimum(r, period - r)


def concrete_albedo(
    look: FaceLook, face: Face, us: np.ndarray, vs: np.ndarray, tex: TextureConfig
) -> np.ndarray:
    """Albedo of bare concrete on the grid vs x us (m): multi-scale noise, aggregate, pores, grain,
    weathering streaks, formwork joints and tie holes."""
    sd = look.seed
    alb = np.full((len(vs), len(us)), look.base_albedo, dtype=np.float32)
    alb *= 1.0 + tex.noise_contrast * fbm(sd, us, vs, cell=0.6, octaves=7, gain=0.6)
    alb *= 1.0 + 0.06 * value_noise(sd + 11, us, vs, 0.0035)  # sand grain, about a pixel at 1.5 m
    agg = smoothstep(0.15, 0.5, value_noise(sd + 2, us, vs, tex.aggregate_size_m))
    tone = value_noise(sd + 3, us, vs, tex.aggregate_size_m * 0.8)
    alb *= 1.0 + tex.aggregate_contrast * agg * tone
    pores = smoothstep(
        1.0 - 5.0 * tex.pore_density, 1.0 - 3.0 * tex.pore_density, value_noise(sd + 4, us, vs, 0.004)
    )
    alb *= 1.0 - 0.55 * pores
    if abs(face.normal[2]) < 0.5:  # vertical face: rain streaks running down from the top
        streak = np.clip(fbm(sd + 5, us, vs, cell=0.05, octaves=3, aspect=14.0), 0.0, None)
        fade = (0.35 + 0.65 * np.clip(vs / max(face.size_v_m, 1e-6), 0, 1))[:, None]
        alb *= 1.0 - tex.weathering_contrast * 2.0 * streak * fade
    else:  # horizontal (underside): broad blotches of dampness
        damp = np.clip(fbm(sd + 6, us, vs, cell=1.5, octaves=3), 0.0, None)
        alb *= 1.0 - tex.weathering_contrast * damp
    t = look.texel_m
    if look.formwork:
        pu, pv = tex.formwork_panel_m
        cu = band_coverage(
            _periodic_distance(us, pu, look.formwork_phase_m[0]), tex.formwork_joint_width_m, t
        )
        cv = band_coverage(
            _periodic_distance(vs, pv, look.formwork_phase_m[1]), tex.formwork_joint_width_m, t
        )
        joint = np.maximum(cu[None, :], cv[:, None])
        alb *= 1.0 - tex.formwork_joint_contrast * joint
    if look.tie_holes:
        su, sv = tex.tie_hole_spacing_m
        du = _periodic_distance(us, su, look.tie_phase_m[0])
        dv = _periodic_distance(vs, sv, look.tie_phase_m[1])
        inside_u = (us > 0.1) & (us < face.size_u_m - 0.1)
        inside_v = (vs > 0.1) & (vs < face.size_v_m - 0.1)
        r = np.hypot(du[None, :], dv[:, None])
        rad = tex.tie_hole_diameter_m / 2
        hole = np.clip((rad - r) / t + 0.5, 0, 1) * (inside_u[None, :] & inside_v[:, None])
        patch = np.clip((1.6 * rad - r) / t + 0.5, 0, 1) * (inside_u[None, :] & inside_v[:, None])
        alb *= (1.0 + 0.10 * (patch - hole)) * (1.0 - 0.6 * hole)
    return alb


def apply_distractors(
    alb: np.ndarray, look: FaceLook, us: np.ndarray, vs: np.ndarray, tex: TextureConfig
) -> None:
    """Stains, efflorescence and paint markings (in place)."""
    for d in look.distractors:
        cu, cv = d.center_uv_m
        hu, hv = d.size_m
        iu = np.nonzero((us > cu - hu) & (us < cu + hu))[0]
        iv = np.nonzero((vs > cv - hv) & (vs < cv + hv))[0]
        if not len(iu) or not len(iv):
            continue
        su, sv = us[iu], vs[iv]
        block = alb[iv[0] : iv[-1] + 1, iu[0] : iu[-1] + 1]
        if d.kind in ("stain", "efflorescence"):
            r = np.hypot((su[None, :] - cu) / hu, (sv[:, None] - cv) / hv)
            n = fbm(d.noise_seed, su, sv, cell=max(hu, hv) * 0.6, octaves=4)
            m = smoothstep(1.0, 0.55, r + 0.35 * n)
            block *= 1.0 + d.strength * m
        elif d.kind == "marking":
            pts = np.stack(np.meshgrid(su, sv), -1).reshape(-1, 2)
            dist = np.full(len(pts), np.inf)
            for stroke in d.strokes_uv_m:
                dist = np.minimum(dist, polyline_distance(pts, np.asarray(stroke))[0])
            cov = band_coverage(dist, d.stroke_width_m, look.texel_m).reshape(len(sv), len(su))
            paint = 0.8 if d.strength > 0 else 0.08
            block *= 1.0 - cov
            block += paint * cov


def crack_coverage(
    cracks: list[Crack], us: np.ndarray, vs: np.ndarray, texel_m: float, halo_factor: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Covered fraction (0..1) of each texel on the grid vs x us by any crack, and by the cracks'
    darker margins (`halo_factor` times as wide: dirt and fine chipping along the edges)."""
    import cv2

    cov = np.zeros((len(vs), len(us)), dtype=np.float32)
    halo = np.zeros_like(cov)
    if not cracks:
        return cov, halo
    u_lo, v_lo = us[0] - texel_m / 2, vs[0] - texel_m / 2
    for crack in cracks:
        u0, v0, u1, v1 = crack.bbox(pad_m=2 * texel_m)
        if u1 < us[0] or u0 > us[-1] or v1 < vs[0] or v0 > vs[-1]:
            continue
        for br in crack.branches:
            # Candidate texels: a thick rasterised polyline around the centre line.
            px = ((br.uv_m - [u_lo, v_lo]) / texel_m * 16).round().astype(np.int32)
            thick = int(np.ceil(float(br.width_m.max()) * max(halo_factor, 1.0) / texel_m)) + 3
            x0, y0 = px.min(0) // 16 - thick - 1
            x1, y1 = px.max(0) // 16 + thick + 2
            xa, ya = max(x0, 0), max(y0, 0)
            xb, yb = min(x1, len(us)), min(y1, len(vs))
            if xb <= xa or yb <= ya:
                continue
            mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
            cv2.polylines(
                mask, [(px - 16 * np.array([x0, y0])).reshape(-1, 1, 2)], False, 1, thick, cv2.LINE_8, 4
            )
            mask = mask[ya - y0 : yb - y0, xa - x0 : xb - x0]
            iy, ix = np.nonzero(mask)
            if not len(iy):
                continue
            iy, ix = iy + ya, ix + xa
            pts = np.stack([us[ix], vs[iy]], 1)
            d, seg, t = polyline_distance(pts, br.uv_m)
            w = br.width_m[seg] * (1 - t) + br.width_m[seg + 1] * t
            np.maximum.at(cov, (iy, ix), band_coverage(d, w, texel_m))
            np.maximum.at(halo, (iy, ix), band_coverage(d, w * halo_factor, texel_m))
    return np.minimum(cov, 1.0), np.minimum(halo, 1.0)


def spall_appearance(
    spall: Spall,
    face: Face,
    us: np.ndarray,
    vs: np.ndarray,
    look: FaceLook,
    light: LightingConfig,
    sun_vis: np.ndarray,
    diffuse: np.ndarray,
    tex: TextureConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(inside mask, radiance, depth) of the spall on a grid block, lit through its own surface normals."""
    s = spall.s(*np.meshgrid(us, vs))
    inside = s < 1.0
    if not inside.any():
        return None
    depth = spall.depth_grid(us, vs)
    t = look.texel_m
    d_v, d_u = np.gradient(depth, t, t)
    n = face.normal
    n_loc = n[None, None, :] + d_u[..., None] * face.e_u + d_v[..., None] * face.e_v
    n_loc /= np.linalg.norm(n_loc, axis=-1, keepdims=True)
    sun = sun_direction(light)
    cos_sun = np.clip(n_loc @ sun, 0.0, None)
    ao = 1.0 - 0.5 * np.clip(depth / max(0.3 * spall.radius_m, 1e-3), 0.0, 1.0)
    sd = spall.noise_seed
    alb = 0.5 * look.base_albedo / 0.55 * (1.0 + 0.22 * fbm(sd + 1, us, vs, cell=0.03, octaves=4))
    stones = smoothstep(0.0, 0.4, value_noise(sd + 2, us, vs, 0.009))
    alb = alb * (1.0 + 0.45 * stones * value_noise(sd + 3, us, vs, 0.007))
    fresh = smoothstep(0.7, 1.0, s) * 0.15  # freshly broken, lighter concrete near the rim
    alb = alb * (1.0 + fresh)
    rad = alb * (light.sun_irradiance * sun_vis * cos_sun + diffuse * ao)
    return inside, rad.astype(np.float32), depth


def sun_direction(light: LightingConfig) -> np.ndarray:
    """Unit vector towards the sun in world ENU."""
    ce = np.cos(light.sun_elevation_rad)
    return np.array(
        [
            ce * np.cos(light.sun_azimuth_rad),
            ce * np.sin(light.sun_azimuth_rad),
            np.sin(light.sun_elevation_rad),
        ]
    )


def tile_albedo(material: str, seed: int, us: np.ndarray, vs: np.ndarray, tile_m: float) -> np.ndarray:
    """Repeating materials: ground (soil and grass), water, road, rebar (rust)."""
    per = (tile_m, tile_m)
    if material == "ground":
        a = 0.2 * (1 + 0.35 * fbm(seed, us, vs, cell=tile_m / 4, octaves=9, gain=0.6, period=per))
        clumps = smoothstep(0.1, 0.5, fbm(seed + 1, us, vs, cell=tile_m / 48, octaves=3, period=per))
        return (a * (1 - 0.35 * clumps)).astype(np.float32)
    if material == "water":
        ripple = fbm(seed, us, vs, cell=tile_m / 12, octaves=5, gain=0.5, period=per, aspect=3.0)
        return (0.07 * (1 + 0.25 * ripple)).astype(np.float32)
    if material == "road":
        return (0.14 * (1 + 0.25 * fbm(seed, us, vs, cell=tile_m / 64, octaves=6, period=per))).astype(
            np.float32
        )
    if material == "rebar":
        return (0.2 * (1 + 0.4 * fbm(seed, us, vs, cell=tile_m / 8, octaves=5, period=per))).astype(
            np.float32
        )
    raise ValueError(f"unknown material '{material}'")


# ------------------------------------------------------------------ atlas
class TextureAtlas:
    """Packed texels of all faces in tiles with mip levels, in one flat uint16 array, baked on first use.

    A unique (concrete) face is cut into square tiles of `TILE_TEXELS`; a wrapped face is one tile (its
    repeat period). Level l of a tile holds (n_l + 1)^2 texels, n_l = tile side >> l: one extra column
    and row evaluated past the tile's edge, so bilinear lookups stay inside the tile. Texel (r, c) of
    level l of tile k is at `base[k, l] + r * (n_l + 1) + c`.
    """

    def __init__(self, faces: list[Face], looks: list[FaceLook]):
        self.faces, self.looks = faces, looks
        nf = len(faces)
        self.tile_texels = np.zeros(nf, dtype=np.int64)
        self.tiles_u = np.zeros(nf, dtype=np.int64)
        self.tiles_v = np.zeros(nf, dtype=np.int64)
        self.first_tile = np.zeros(nf, dtype=np.int64)
        tile_face, tile_uv, bases = [], [], []
        total = 0
        for f, look in zip(faces, looks, strict=True):
            if look.wrap:
                n = round(look.tile_m / look.texel_m)
                side, nu, nv = n, 1, 1
            else:
                side = TILE_TEXELS
                nu = max(1, int(np.ceil(f.size_u_m / look.texel_m / side)))
                nv = max(1, int(np.ceil(f.size_v_m / look.texel_m / side)))
            self.tile_texels[f.index], self.tiles_u[f.index], self.tiles_v[f.index] = side, nu, nv
            self.first_tile[f.index] = len(tile_face)
            for tv in range(nv):
                for tu in range(nu):
                    tile_face.append(f.index)
                    tile_uv.append((tu, tv))
                    b = []
                    for lvl in range(N_LEVELS):
                        b.append(total)
                        total += ((side >> lvl) + 1) ** 2
                    bases.append(b)
        self.tile_face = np.asarray(tile_face, dtype=np.int64)
        self.tile_uv = np.asarray(tile_uv, dtype=np.int64).reshape(-1, 2)
        self.base = np.asarray(bases, dtype=np.int64).reshape(-1, N_LEVELS)
        self.data = np.zeros(total, dtype=np.uint16)  # pages are only committed once a tile is baked
        self.baked = np.zeros(len(tile_face), dtype=bool)
        self.inv_texel = np.array([1.0 / lk.texel_m for lk in looks])

    @property
    def committed_bytes(self) -> int:
        side = self.tile_texels[self.tile_face[self.baked]]
        return int(sum(((side >> lvl) + 1) ** 2 for lvl in range(N_LEVELS)).sum() * 2) if len(side) else 0

    def tile_region(self, tile: int) -> tuple[int, int, int]:
        """(face, first level-0 column, first level-0 row) of a tile."""
        f = int(self.tile_face[tile])
        side = int(self.tile_texels[f])
        return f, int(self.tile_uv[tile, 0]) * side, int(self.tile_uv[tile, 1]) * side

    def store_tile(self, tile: int, radiance: np.ndarray, labels: np.ndarray) -> None:
        """Pack a tile's level-0 block (side + margin texels square) and its mip levels."""
        f = int(self.tile_face[tile])
        side = int(self.tile_texels[f])
        rad, lab = radiance, labels.astype(np.uint16)
        spall = (lab == SPALL_LABEL).astype(np.float32)  # share of the level-0 texels under a texel
        crack = lab == CRACK_LABEL
        for lvl in range(N_LEVELS):
            if lvl:
                rad = _blocks(rad).mean(axis=(1, 3))
                spall = _blocks(spall).mean(axis=(1, 3))
                crack = _blocks(crack).any(axis=(1, 3))
                # a spall's area by the majority of its texels (the labels outline the opening, not a
                # coarse texel's worth beyond it); a crack where any texel has one (a thin crack stays)
                lab = np.where(spall >= 0.5, SPALL_LABEL, np.where(crack, CRACK_LABEL, 0)).astype(np.uint16)
            n = (side >> lvl) + 1
            code = (
                np.clip(np.round(rad[:n, :n] / RAD_PER_CODE), 0, _RAD_CODES).astype(np.uint16) << 2
            ) | lab[:n, :n]
            b = int(self.base[tile, lvl])
            self.data[b : b + n * n] = code.ravel()
        self.baked[tile] = True


def _blocks(a: np.ndarray) -> np.ndarray:
    """(h, 2, w, 2) view of the 2 x 2 texel blocks of `a` (an odd last row or column dropped)."""
    h, w = a.shape[0] // 2, a.shape[1] // 2
    return a[: 2 * h, : 2 * w].reshape(h, 2, w, 2)


@dataclass
class Lightmap:
    """Irradiance on a face sampled every `texel_m`: sun visibility (0..1) and diffuse (sky + bounce)."""

    texel_m: float
    sun_vis: np.ndarray  # (nv, nu) float32
    diffuse: np.ndarray  # (nv, nu) float32
    cos_sun: float  # of the face normal

    def upsample(self, us: np.ndarray, vs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear sun visibility and diffuse irradiance at texel centres (vs x us)."""
        return _bilinear(self.sun_vis, us / self.texel_m - 0.5, vs / self.texel_m - 0.5), _bilinear(
            self.diffuse, us / self.texel_m - 0.5, vs / self.texel_m - 0.5
        )

    def irradiance(self, light: LightingConfig) -> np.ndarray:
        return (light.sun_irradiance * self.sun_vis * self.cos_sun + self.diffuse).astype(np.float32)


def _bilinear(grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Separable bilinear interpolation of `grid` at columns x (W,) and rows y (H,) -> (H, W)."""
    nx, ny = grid.shape[1], grid.shape[0]
    x = np.clip(x, 0, nx - 1)
    y = np.clip(y, 0, ny - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), max(nx - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(ny - 2, 0))
    fx = (x - x0).astype(np.float32)
    fy = (y - y0).astype(np.float32)
    x1, y1 = np.minimum(x0 + 1, nx - 1), np.minimum(y0 + 1, ny - 1)
    a = grid[:, x0] * (1 - fx) + grid[:, x1] * fx
    return a[y0] * (1 - fy)[:, None] + a[y1] * fy[:, None]
