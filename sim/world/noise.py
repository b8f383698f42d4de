"""Hashed value noise: seamless, evaluable on any grid, repeatable from a seed.

Lattice values come from an integer hash of (seed, i, j), so a texture can be
evaluated chunk by chunk (or at a single point) and always agrees with itself;
with `period_cells` the noise tiles.
"""

from __future__ import annotations

import numpy as np

_M1, _M2, _M3, _M4 = (
    np.uint32(0x8DA6B343),
    np.uint32(0xD8163841),
    np.uint32(0xCB1AB31F),
    np.uint32(0x5BD1E995),
)


def hash_uniform(seed: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Uniform values in [0, 1) (float32) for integer lattice coordinates i, j (broadcast)."""
    with np.errstate(over="ignore"):
        h = (np.asarray(i).astype(np.uint32) * _M1) ^ (np.asarray(j).astype(np.uint32) * _M2)
        h ^= np.uint32((int(seed) * 0x27D4EB2F) & 0xFFFFFFFF) * _M3
        h ^= h >> np.uint32(13)
        h *= _M4
        h ^= h >> np.uint32(15)
        h *= _M1
        h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def _axis(coords: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    g = np.asarray(coords, dtype=np.float64) / cell
    i0 = np.floor(g)
    f = (g - i0).astype(np.float32)
    return i0.astype(np.int64), f * f * (3.0 - 2.0 * f)  # smoothstep weights


def value_noise(
    seed: int,
    xs: np.ndarray,
    ys: np.ndarray,
    cell: float | tuple[float, float],
    period_cells: tuple[int, int] | None = None,
) -> np.ndarray:
    """Noise in [-1, 1] on the grid ys x xs (shape (len(ys), len(xs))), lattice spacing `cell`
    (same unit as the coordinates; (cx, cy) for anisotropic noise)."""
    cx, cy = (cell, cell) if np.isscalar(cell) else cell
    ix, fx = _axis(xs, cx)
    iy, fy = _axis(ys, cy)
    x_lo, y_lo = int(ix.min()), int(iy.min())
    lx = np.arange(x_lo, int(ix.max()) + 2)
    ly = np.arange(y_lo, int(iy.max()) + 2)
    if period_cells is not None:
        lx, ly = lx % period_cells[0], ly % period_cells[1]
    lat = hash_uniform(seed, lx[None, :], ly[:, None])  # (ny, nx)
    jx = ix - x_lo
    a = lat[:, jx] * (1.0 - fx) + lat[:, jx + 1] * fx  # (ny, W)
    jy = iy - y_lo
    out = a[jy] * (1.0 - fy)[:, None] + a[jy + 1] * fy[:, None]
    return out * np.float32(2.0) - np.float32(1.0)


def fbm(
    seed: int,
    xs: np.ndarray,
    ys: np.ndarray,
    cell: float,
    octaves: int,
    gain: float = 0.5,
    period: tuple[float, float] | None = None,
    aspect: float = 1.0,
) -> np.ndarray:
    """Fractal sum of `octaves` value-noise layers from `cell` down by halves, normalised to about [-1, 1].
    `aspect` stretches the noise along y (streaks); `period` (same unit as xs) makes it tile."""
    out = np.zeros((len(ys), len(xs)), dtype=np.float32)
    amp, norm = 1.0, 0.0
    c = float(cell)
    for k in range(octaves):
        cxy, pc = (c, c * aspect), None
        if period is not None:  # whole cells per period, so the layer tiles exactly
            pc = (max(1, round(period[0] / cxy[0])), max(1, round(period[1] / cxy[1])))
            cxy = (period[0] / pc[0], period[1] / pc[1])
        out += np.float32(amp) * value_noise(seed * 131 + k, xs, ys, cxy, pc)
        norm += amp
        amp *= gain
        c *= 0.5
    return out / np.float32(norm)


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
