"""Stereo rendering by ray casting (open3d RaycastingScene, CPU): images, depth and defect labels.

Both cameras' rays are cast in one call; texturing runs in worker threads
(numpy releases the GIL). Optional motion blur averages sub-frames spread over
the exposure time, with the head moving at its current velocity.
"""

from __future__ import annotations

import itertools
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from sim.sensors.camera import CameraRays, StereoConfig
from sim.sensors.exposure import SensorResponse
from sim.sensors.shading import SurfaceShader
from sim.world import BridgeWorld
from sim.world.world import MISS


@dataclass
class RenderedView:
    image: np.ndarray  # (H, W) uint8
    depth_m: np.ndarray  # (H, W) float32 z-depth along the optical axis, 0 where nothing was hit
    labels: np.ndarray  # (H, W) uint8 class ids (flightlog.DEFECT_CLASSES)
    radiance: np.ndarray  # (H, W) float32, before exposure and noise


@dataclass
class RenderTimings:
    cast_s: float = 0.0
    shade_s: float = 0.0
    sensor_s: float = 0.0
    frames: int = 0
    rays: int = 0


class StereoRenderer:
    """Renders the calibrated stereo pair of the sensor head at a head pose."""

    def __init__(
        self, world: BridgeWorld, config: StereoConfig | None = None, seed: int = 0, threads: int = 2
    ):
        self.world = world
        self.config = config or StereoConfig()
        self.calibrations = self.config.calibrations()
        self.rays = {name: CameraRays(c) for name, c in self.calibrations.items()}
        self.shader = SurfaceShader(world)
        self.response = SensorResponse(self.config.exposure, seed)
        self.vignetting = {n: r.vignetting(self.config.exposure.vignetting) for n, r in self.rays.items()}
        self.threads = max(1, int(threads))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self.timings = RenderTimings()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    # ------------------------------------------------------------------ API
    def render(
        self,
        T_world_head: np.ndarray,
        v_world: np.ndarray | None = None,
        omega_world: np.ndarray | None = None,
    ) -> dict[str, RenderedView]:
        """Both cameras at the head pose (4x4). With motion blur on, v_world (m/s) and omega_world (rad/s)
        of the head move it during the exposure."""
        cams = list(self.calibrations)
        rad, labels, depth = self._radiance(T_world_head, cams)  # depth and labels: mid-exposure
        samples = self._blur_samples(depth, v_world, omega_world)
        if samples > 1:  # average sub-frames spread evenly over the exposure
            texp = self.response.exposure_s
            acc = [np.zeros_like(r) for r in rad]
            for k in range(samples):
                dt = texp * ((k + 0.5) / samples - 0.5)
                r_k = (
                    rad
                    if abs(dt) < 1e-12
                    else self._radiance(_advance(T_world_head, v_world, omega_world, dt), cams)[0]
                )
                for i in range(len(cams)):
                    acc[i] += r_k[i]
            rad = [a / samples for a in acc]
        t1 = time.perf_counter()
        self.response.prime(np.concatenate(rad))
        out = {}
        h, w = self.calibrations[cams[0]].height, self.calibrations[cams[0]].width
        metered = []
        for i, name in enumerate(cams):
            img = self.response.to_dn(rad[i], self.vignetting[name])
            metered.append(self.response.metered_dn(img.reshape(h, w)))
            out[name] = RenderedView(
                img.reshape(h, w), depth[i].reshape(h, w), labels[i].reshape(h, w), rad[i].reshape(h, w)
            )
        m = np.mean(np.asarray(metered), axis=0)
        self.response.update(float(m[0]), float(m[1]))
        self.timings.sensor_s += time.perf_counter() - t1
        self.timings.frames += 1
        return out

    # ------------------------------------------------------------ internals
    def _radiance(self, T_world_head: np.ndarray, cams: list[str]):
        t0 = time.perf_counter()
        n = [len(self.rays[c].z) for c in cams]
        rays = np.empty((sum(n), 6), dtype=np.float32)
        spans, dirs = [], []
        a = 0
        for name, k in zip(cams, n, strict=True):
            T = np.asarray(T_world_head) @ self.calibrations[name].T_body_cam
            # One affine map per camera writes origin and world direction of every ray: (6 x 4) [0 o; R 0].
            M = np.zeros((6, 4), dtype=np.float32)
            M[:3, 3] = T[:3, 3]
            M[3:, :3] = T[:3, :3]
            block = rays[a : a + k]
            cv2.transform(self.rays[name].dirs_cam32, M, dst=block.reshape(-1, 1, 6))
            spans.append((a, a + k))
            dirs.append((block[:, 3], block[:, 4], block[:, 5]))
            a += k
        hits = self.world.cast_rays_full(rays)
        t_hit, prim, bary, normals = hits["t_hit"], hits["triangle"], hits["barycentric"], hits["normal"]
        t1 = time.perf_counter()
        self.timings.cast_s += t1 - t0
        self.timings.rays += len(t_hit)
        hit = prim != MISS
        rad = np.empty(len(t_hit), dtype=np.float32)
        lab = np.empty(len(t_hit), dtype=np.uint8)
        jobs = []
        per_cam = max(1, self.threads)
        for name, (a, b), d in zip(cams, spans, dirs, strict=True):
            bounds = np.linspace(0, b - a, per_cam + 1).astype(int)
            for lo, hi in itertools.pairwise(bounds):
                jobs.append((a, lo, hi, d, self.rays[name].pixel_angle_rad))

        def work(job) -> None:
            a, lo, hi, d, pa = job
            s = slice(a + lo, a + hi)
            rad[s], lab[s] = self.shader.shade(
                d[0][lo:hi], d[1][lo:hi], d[2][lo:hi], t_hit[s], prim[s], bary[s], normals[s], pa[lo:hi]
            )

        if self._pool is not None:
            list(self._pool.map(work, jobs))
        else:
            for j in jobs:
                work(j)
        self.timings.shade_s += time.perf_counter() - t1
        rads, labs, depths = [], [], []
        for name, (a, b) in zip(cams, spans, strict=True):
            z = np.where(hit[a:b], t_hit[a:b] * self.rays[name].z, np.float32(0.0))
            rads.append(rad[a:b])
            labs.append(lab[a:b])
            depths.append(z)
        return rads, labs, depths

    def _blur_samples(self, depth: list[np.ndarray], v_world, omega_world) -> int:
        if not self.config.motion_blur or v_world is None or omega_world is None:
            return 1
        z = np.concatenate(depth)
        z = z[z > 0]
        if not len(z):
            return 1
        f = self.calibrations["cam0"].intrinsics[0]
        texp = self.response.exposure_s
        blur_px = (
            f * texp * (np.linalg.norm(v_world) / float(np.percentile(z, 10)) + np.linalg.norm(omega_world))
        )
        return int(np.clip(np.ceil(blur_px), 1, self.config.max_blur_samples))


def _advance(T: np.ndarray, v_world: np.ndarray, omega_world: np.ndarray, dt: float) -> np.ndarray:
    out = np.array(T, dtype=np.float64)
    out[:3, :3] = Rotation.from_rotvec(np.asarray(omega_world) * dt).as_matrix() @ out[:3, :3]
    out[:3, 3] += np.asarray(v_world) * dt
    return out
