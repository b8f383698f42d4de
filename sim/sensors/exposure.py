"""Camera response: auto-exposure, vignetting, shot and read noise, 8-bit quantisation."""

from __future__ import annotations

import math

import numba
import numpy as np

from sim.sensors.camera import ExposureConfig

_NOISE_BANK = 1 << 22  # pre-drawn unit normals, sliced at random offsets per frame
_SATURATED_DN = 250  # metering counts pixels at or above this as saturated


class SensorResponse:
    """Turns radiance into 8-bit gray values. One instance drives both cameras of a stereo pair
    (they share exposure, as the VI-Sensor's do). Auto-exposure reacts to the previous frame."""

    def __init__(self, config: ExposureConfig, seed: int = 0):
        self.config = config
        self._rng = np.random.default_rng([seed, 0xCA3E7A])
        self._bank = self._rng.standard_normal(_NOISE_BANK, dtype=np.float32)
        self.exposure_s = config.fixed_exposure_s
        self.gain = 1.0
        self._primed = False

    @property
    def scale(self) -> float:
        """DN per unit radiance for the current exposure and gain."""
        return self.config.dn_per_radiance_s * self.exposure_s * self.gain

    @property
    def primed(self) -> bool:
        return self._primed

    def prime(self, radiance: np.ndarray | list[np.ndarray]) -> None:
        """Set the exposure straight from a first frame (as a camera does before streaming); radiance of
        one image or a list of images."""
        if self.config.auto and not self._primed:
            parts = radiance if isinstance(radiance, list) else [radiance]
            rad = np.concatenate([np.ravel(p) for p in parts])
            rad = rad[np.isfinite(rad)]  # one bad pixel must not set the exposure of the whole flight
            mean = float(np.mean(rad)) if len(rad) else 0.0
            self._set_total(self.config.target_dn / max(mean, 1e-6))
        self._primed = True

    def _set_total(self, scale: float) -> None:
        if not math.isfinite(scale):
            return  # keep the current exposure
        c = self.config
        t = scale / c.dn_per_radiance_s
        lo, hi = c.exposure_s
        self.exposure_s = float(np.clip(t, lo, hi))
        self.gain = float(np.clip(t / self.exposure_s, *c.gain))

    def metered_dn(self, image: np.ndarray) -> tuple[float, float]:
        """(centre-weighted mean gray value, fraction of saturated pixels) of an (H, W) image."""
        h, w = image.shape
        f = self.config.metering_centre
        mh, mw = int(h * (1 - f) / 2), int(w * (1 - f) / 2)
        total, centre, saturated = _meter(np.ascontiguousarray(image, dtype=np.uint8), mh, mw, _SATURATED_DN)
        wc = self.config.metering_centre_weight
        mean = (wc * centre / ((h - 2 * mh) * (w - 2 * mw)) + total / image.size) / (wc + 1.0)
        return mean, saturated / image.size

    def update(self, mean_dn: float, saturated_fraction: float = 0.0) -> None:
        """Auto-exposure step after a frame with metered gray value `mean_dn` (and this share of pixels
        saturated: highlights on the inspected surface pull the exposure down)."""
        if not self.config.auto:
            return
        err = np.log(self.config.target_dn / max(mean_dn, 1.0))
        if saturated_fraction > self.config.max_saturated_fraction:
            err = min(err, -0.3)
        self._set_total(self.scale * float(np.exp(self.config.adapt_rate * np.clip(err, -1.5, 1.5))))

    def to_dn(self, radiance: np.ndarray, vignetting: np.ndarray) -> np.ndarray:
        """uint8 image values of radiance (any shape matching vignetting) at the current exposure."""
        c = self.config
        rad = np.ascontiguousarray(radiance, dtype=np.float32).reshape(-1)
        vig = np.ascontiguousarray(vignetting, dtype=np.float32).reshape(-1)
        n = rad.size
        e_per_dn = c.full_well_e / 255.0 / self.gain
        if n < _NOISE_BANK:
            start = int(self._rng.integers(0, _NOISE_BANK - n)) if c.noise else 0
            noise = self._bank[start : start + n]
        else:
            noise = np.resize(self._bank, n)
        out = np.empty(n, dtype=np.uint8)
        read_var_dn2 = (c.read_noise_e / e_per_dn) ** 2
        _to_dn(rad, vig, self.scale, bool(c.noise), 1.0 / e_per_dn, read_var_dn2, noise, out)
        return out.reshape(np.shape(radiance))


@numba.njit(cache=True, nogil=True, fastmath=True)
def _to_dn(radiance, vignetting, scale, noise_on, inv_e_per_dn, read_var_dn2, noise, out):
    """Signal in DN with shot and read noise (`noise`: unit normals), rounded and clipped to 8 bits."""
    for i in range(radiance.size):
        s = radiance[i] * scale * vignetting[i]
        if noise_on:
            s += math.sqrt(max(s, 0.0) * inv_e_per_dn + read_var_dn2) * noise[i]
        out[i] = np.uint8(min(max(np.rint(s), 0.0), 255.0))


@numba.njit(cache=True, nogil=True)
def _meter(image, mh, mw, saturated_dn):
    """(sum of the image, sum of its centre window rows mh..h-mh, cols mw..w-mw, pixels >= saturated_dn)."""
    h, w = image.shape
    total = 0
    centre = 0
    saturated = 0
    for r in range(h):
        row = 0
        for c in range(w):
            v = image[r, c]
            row += v
            if mh <= r < h - mh and mw <= c < w - mw:
                centre += v
            if v >= saturated_dn:
                saturated += 1
        total += row
    return float(total), float(centre), saturated
