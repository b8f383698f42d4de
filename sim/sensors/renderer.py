"""Stereo rendering by ray casting (open3d RaycastingScene, CPU): images, depth and defect labels.

Both cameras' rays are cast together, sparsely where exact interpolation allows
(sim.sensors.raycast); interpolation and texturing are compiled passes that
release the GIL and run in worker threads. Optional motion blur averages
sub-frames spread over the exposure time, with the head moving at its current
velocity.
"""

from __future__ import annotations

import itertools
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from sim.sensors.camera import CameraRays, StereoConfig
from sim.sensors.exposure import SensorResponse
from sim.sensors.raycast import PrimaryRayCaster
from sim.sensors.shading import SurfaceShader
from sim.world import BridgeWorld


@dataclass
class RenderedView:
    image: np.ndarray  # (H, W) uint8
    depth_m: np.ndarray  # (H, W) float32 z-depth along the optical axis, 0 where nothing was hit
    labels: np.ndarray  # (H, W) uint8 class ids (flightlog.DEFECT_CLASSES)
    radiance: np.ndarray  # (H, W) float32, before exposure and noise


@dataclass
class RenderTimings:
    """Wall time per stage, and the process CPU time of each stage (all threads: load-independent)."""

    cast_s: float = 0.0
    shade_s: float = 0.0
    sensor_s: float = 0.0
    cast_cpu_s: float = 0.0
    shade_cpu_s: float = 0.0
    sensor_cpu_s: float = 0.0
    frames: int = 0
    rays: int = 0  # pixel rays
    rays_cast: int = 0  # of those, cast by open3d (the rest interpolated exactly)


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
        self.caster = PrimaryRayCaster(world, self.rays, self.config.cast_block_px)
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
        t1, c1 = time.perf_counter(), time.process_time()
        if not self.response.primed:
            self.response.prime(rad)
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
        self.timings.sensor_cpu_s += time.process_time() - c1
        self.timings.frames += 1
        return out

    # ------------------------------------------------------------ internals
    def _radiance(self, T_world_head: np.ndarray, cams: list[str]):
        t0, c0 = time.perf_counter(), time.process_time()
        poses = {c: np.asarray(T_world_head) @ self.calibrations[c].T_body_cam for c in cams}
        hits = self.caster.cast(poses, self._run)
        t1, c1 = time.perf_counter(), time.process_time()
        self.timings.cast_s += t1 - t0
        self.timings.cast_cpu_s += c1 - c0
        self.timings.rays += sum(len(h.t_hit) for h in hits.values())
        self.timings.rays_cast += self.caster.rays_cast
        rads, labs, depths, jobs = [], [], [], []
        for c in cams:
            n = len(hits[c].t_hit)
            rad = np.empty(n, dtype=np.float32)
            lab = np.empty(n, dtype=np.uint8)
            depth = np.empty(n, dtype=np.float32)
            r = self.rays[c]
            bounds = np.linspace(0, n, self.threads + 1).astype(int)
            for lo, hi in itertools.pairwise(bounds):
                jobs.append(
                    (int(lo), int(hi), hits[c].t_hit, hits[c].triangle, r.dirs_cam, r.pixel_angle_rad, r.z,
                     poses[c][:3, :3], poses[c][:3, 3], rad, lab, depth)
                )  # fmt: skip
            rads.append(rad)
            labs.append(lab)
            depths.append(depth)
        self._run(self.shader.shade, jobs)
        self.timings.shade_s += time.perf_counter() - t1
        self.timings.shade_cpu_s += time.process_time() - c1
        return rads, labs, depths

    def _run(self, fn, args_list: list[tuple]) -> list:
        """fn(*args) for each args, on the worker threads (compiled passes release the GIL)."""
        if self._pool is None or len(args_list) < 2:
            return [fn(*a) for a in args_list]
        return list(self._pool.map(lambda a: fn(*a), args_list))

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
