"""Exact synthetic stereo images of textured flat rectangles, with ground-truth depth.

A small ray caster: every pixel's ray (through the camera's distortion model) is
intersected with each rectangle; the nearest hit gives the z-depth and a point
on the rectangle, whose albedo is read from the rectangle's texture with
trilinear mip-mapping (so far, slanted surfaces do not alias). Images are
rendered at `supersample` x `supersample` rays per pixel and averaged; depth is
the ray through the pixel centre. A photometric model (exposure gain,
vignetting, shot and read noise, 8-bit quantisation) turns albedo into gray
levels. This is what the depth-error model trains on until sim/sensors renders
calibration flights.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from flightlog import CameraCalibration

_MIN_DENOM = 1e-9


def _bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of `image` at float pixel positions (any count; remap wants < 32767 rows)."""
    n = len(x)
    width = 4096
    rows = max(1, -(-n // width))
    mx = np.zeros(rows * width, np.float32)
    my = np.zeros(rows * width, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(
        image,
        mx.reshape(rows, width),
        my.reshape(rows, width),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT,
    )
    return out.ravel()[:n]


@dataclass
class TexturedRect:
    """Points p_origin + s axis_u + t axis_v, 0 <= s <= size_u, 0 <= t <= size_v (world frame, m).

    texture: (rows, cols) float32 albedo in [0, 1]; columns run along axis_u, rows along axis_v.
    """

    p_origin_in_world: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    size_m: tuple[float, float]
    texture: np.ndarray
    _mips: list[np.ndarray] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self.p_origin_in_world = np.asarray(self.p_origin_in_world, dtype=np.float64)
        self.axis_u = np.asarray(self.axis_u, dtype=np.float64) / np.linalg.norm(self.axis_u)
        self.axis_v = np.asarray(self.axis_v, dtype=np.float64) / np.linalg.norm(self.axis_v)
        if abs(float(self.axis_u @ self.axis_v)) > 1e-6:
            raise ValueError("axis_u and axis_v of a rectangle must be perpendicular")

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.axis_u, self.axis_v)

    @property
    def texel_m(self) -> float:
        return self.size_m[0] / self.texture.shape[1]

    def mips(self) -> list[np.ndarray]:
        if not self._mips:
            level = self.texture.astype(np.float32)
            self._mips.append(level)
            while min(level.shape) > 8:
                level = cv2.pyrDown(level)
                self._mips.append(level)
        return self._mips

    def sample(self, s_m: np.ndarray, t_m: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """Albedo at rectangle coordinates (m), filtered to the pixel footprint (m)."""
        mips = self.mips()
        lod = np.clip(np.log2(np.maximum(footprint_m / self.texel_m, 1.0)), 0, len(mips) - 1)
        lo = np.floor(lod).astype(np.int32)
        out = np.zeros(s_m.shape, np.float32)
        for level in np.unique(lo):
            sel = lo == level
            frac = (lod[sel] - level).astype(np.float32)
            vals = []
            for lv in (int(level), min(int(level) + 1, len(mips) - 1)):
                tex = mips[lv]
                sx = tex.shape[1] / self.size_m[0]
                sy = tex.shape[0] / self.size_m[1]
                vals.append(_bilinear(tex, s_m[sel] * sx - 0.5, t_m[sel] * sy - 0.5))
            out[sel] = vals[0] * (1 - frac) + vals[1] * frac
        return out


@dataclass
class Photometry:
    """Albedo to 8-bit gray: gain x albedo x vignetting x 255, plus shot and read noise."""

    exposure_gain: float = 1.0
    vignetting: float = 0.25  # relative fall-off at the image corner (cos^4-like, quadratic in radius)
    read_noise_dn: float = 1.5  # gray levels, 1 sigma
    shot_noise_dn: float = 0.35  # sigma = shot_noise_dn * sqrt(signal in gray levels)

    def apply(self, albedo: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        h, w = albedo.shape
        y, x = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((x - w / 2) / (w / 2)) ** 2 + ((y - h / 2) / (h / 2)) ** 2
        signal = 255.0 * self.exposure_gain * albedo * (1.0 - self.vignetting * r2 / 2.0)
        sigma = np.sqrt(self.read_noise_dn**2 + self.shot_noise_dn**2 * np.maximum(signal, 0))
        noisy = signal + rng.standard_normal(signal.shape).astype(np.float32) * sigma
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


_RAY_CACHE: dict[tuple, np.ndarray] = {}
_RAY_CACHE_SIZE = 8


def pixel_rays_in_cam(cam: CameraCalibration, supersample: int = 1) -> np.ndarray:
    """(H*ss, W*ss, 3) float64 rays (z = 1) through the (sub-)pixel centres, through the distortion
    model. Cached per camera model."""
    key = (cam.resolution, tuple(cam.intrinsics), tuple(cam.distortion_coefficients), supersample)
    if key in _RAY_CACHE:
        return _RAY_CACHE[key]
    ss = supersample
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    u = (np.arange(cam.width)[:, None] + offs[None, :]).ravel()
    v = (np.arange(cam.height)[:, None] + offs[None, :]).ravel()
    uu, vv = np.meshgrid(u, v)
    xy = cam.undistort_normalized(np.stack([uu.ravel(), vv.ravel()], axis=1))
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1).reshape(len(v), len(u), 3)
    if len(_RAY_CACHE) >= _RAY_CACHE_SIZE:
        _RAY_CACHE.pop(next(iter(_RAY_CACHE)))
    _RAY_CACHE[key] = rays
    return rays


def raycast(
    rects: list[TexturedRect], p_cam_in_world: np.ndarray, rays_in_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit along each ray (N, 3): (ray parameter lam, rect index or -1, s_m, t_m)."""
    n = len(rays_in_world)
    dt = rays_in_world.dtype
    best = np.full(n, np.inf, dt)
    idx = np.full(n, -1, np.int32)
    s_best = np.zeros(n, dt)
    t_best = np.zeros(n, dt)
    for k, rect in enumerate(rects):
        normal = rect.normal.astype(dt)
        denom = rays_in_world @ normal
        ok = np.abs(denom) > _MIN_DENOM
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(
                ok, dt.type((rect.p_origin_in_world - p_cam_in_world) @ rect.normal) / denom, np.inf
            )
        # Rectangle coordinates of the hit: (p_cam - origin) . axis + lam * (ray . axis).
        rel0 = p_cam_in_world - rect.p_origin_in_world
        s = dt.type(rel0 @ rect.axis_u) + lam * (rays_in_world @ rect.axis_u.astype(dt))
        t = dt.type(rel0 @ rect.axis_v) + lam * (rays_in_world @ rect.axis_v.astype(dt))
        inside = ok & (lam > 0) & (s >= 0) & (s <= rect.size_m[0]) & (t >= 0) & (t <= rect.size_m[1])
        better = inside & (lam < best)
        best[better] = lam[better]
        idx[better] = k
        s_best[better] = s[better]
        t_best[better] = t[better]
    return best, idx, s_best, t_best


@dataclass
class RenderedView:
    albedo: np.ndarray  # (H, W) float32 mean albedo over the pixel
    depth_m: np.ndarray  # (H, W) float32 z in the camera frame, 0 where nothing was hit
    rect_id: np.ndarray  # (H, W) int32 rectangle seen at the pixel centre, -1 for none


def render_view(
    rects: list[TexturedRect],
    cam: CameraCalibration,
    T_world_cam: np.ndarray,
    supersample: int = 2,
    background_albedo: float = 0.0,
) -> RenderedView:
    """Albedo and ground-truth depth of one camera (OpenCV frame) at pose T_world_cam."""
    R, p = T_world_cam[:3, :3], T_world_cam[:3, 3]
    h, w = cam.height, cam.width
    ss = supersample
    rays_cam = pixel_rays_in_cam(cam, ss).reshape(-1, 3).astype(np.float32)
    rays_world = rays_cam @ R.T.astype(np.float32)
    lam, idx, s, t = raycast(rects, p, rays_world)
    # Footprint of a sub-pixel on the surface: range / f / cos(incidence) = lam |ray|^2 / (f |n . ray|).
    f = 0.5 * (cam.intrinsics[0] + cam.intrinsics[1]) * ss
    ray_sq = np.einsum("ij,ij->i", rays_cam, rays_cam)
    albedo = np.full(len(lam), background_albedo, np.float32)
    for k, rect in enumerate(rects):
        sel = idx == k
        if not np.any(sel):
            continue
        n_dot = np.abs(rays_world[sel] @ rect.normal.astype(np.float32))
        footprint = lam[sel] * ray_sq[sel] / f / np.maximum(n_dot, 0.2 * np.sqrt(ray_sq[sel]))
        albedo[sel] = rect.sample(s[sel], t[sel], footprint)
    albedo_img = albedo.reshape(h, ss, w, ss).mean(axis=(1, 3)) if ss > 1 else albedo.reshape(h, w)

    rays_c = pixel_rays_in_cam(cam, 1).reshape(-1, 3)
    lam_c, idx_c, _, _ = raycast(rects, p, rays_c @ R.T)
    depth = np.where(idx_c >= 0, lam_c, 0.0).reshape(h, w).astype(np.float32)  # rays have z = 1
    return RenderedView(albedo_img.astype(np.float32), depth, idx_c.reshape(h, w))


def concrete_texture(
    shape: tuple[int, int], texel_m: float, rng: np.random.Generator, contrast: float = 1.0
) -> np.ndarray:
    """A concrete-like albedo pattern (rows, cols) with a physical spectrum: octaves of smooth noise
    from 4 mm to 0.5 m wavelength, aggregate speckle and dark pores. Mean about 0.5."""
    rows, cols = shape
    tex = np.zeros(shape, np.float32)
    wavelength = 0.004
    while wavelength <= 0.5:
        cells = max(2.0, wavelength / texel_m)
        gh, gw = int(np.ceil(rows / cells)) + 2, int(np.ceil(cols / cells)) + 2
        grid = rng.standard_normal((gh, gw)).astype(np.float32)
        layer = cv2.resize(grid, (int(gw * cells), int(gh * cells)), interpolation=cv2.INTER_CUBIC)[
            :rows, :cols
        ]
        tex += layer * (wavelength / 0.004) ** 0.1
        wavelength *= 2.0
    tex = (tex - tex.mean()) / (tex.std() + 1e-6)
    speckle = rng.random(shape).astype(np.float32) < 0.02
    speckle_img = cv2.GaussianBlur(speckle.astype(np.float32), (0, 0), max(0.6, 0.0015 / texel_m))
    pores = cv2.GaussianBlur(
        (rng.random(shape) < 0.002).astype(np.float32), (0, 0), max(0.8, 0.002 / texel_m)
    )
    albedo = 0.45 + contrast * (0.09 * tex + 0.5 * speckle_img - 1.5 * pores)
    return np.clip(albedo, 0.02, 0.98).astype(np.float32)
