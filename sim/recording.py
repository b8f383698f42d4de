"""FlightRecorder: a simulation listener that writes a flight log (EuRoC/ASL + bridgescan additions).

Wiring (what `python -m sim --log DIR` does):

    recorder = FlightRecorder(world, "DIR", RecorderConfig())
    simulation.add_listener(recorder)        # called with a SimSnapshot after every physics step
    ...
    recorder.close()

Per snapshot it emits everything due since the previous one on fixed grids
from the first snapshot: IMU + ground truth at 200 Hz, stereo (images, depth,
labels) at 20 Hz on IMU ticks, gimbal angles and telemetry at their rates.
Between two physics steps the state is interpolated (sim/sensors/head.py), so
the physics rate need not divide the sensor rates. The log is crash-safe
(flightlog.FlightLogWriter): killed mid-flight, it reads up to the last
complete frame.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from flightlog import FlightLogWriter, TelemetryRecord
from flightlog.writer import IMAGE_HEADER
from sim.sensors.camera import StereoConfig
from sim.sensors.head import HeadConfig, check_snapshot, head_state, interpolate_snapshot
from sim.sensors.imu import ImuConfig, ImuModel
from sim.sensors.renderer import StereoRenderer
from sim.state import SimSnapshot
from sim.world import BridgeWorld

log = logging.getLogger(__name__)


class RecorderConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    seed: int = 0  # sensor noise
    imu: ImuConfig = Field(default_factory=ImuConfig)
    stereo: StereoConfig = Field(default_factory=StereoConfig)
    head: HeadConfig = Field(default_factory=HeadConfig)
    record_images: bool = True
    truth_cameras: tuple[str, ...] = ("cam0", "cam1")  # depth and label images for these
    gimbal_rate_hz: float = Field(50.0, gt=0)
    telemetry_rate_hz: float = Field(10.0, gt=0)
    render_threads: int = Field(2, ge=1)
    png_compression: int = Field(1, ge=0, le=9)
    # Render frames in a background thread so the physics loop (and its MAVLink link) keeps its pace
    # when rendering is slower than real time; close() waits for the queued frames.
    async_render: bool = True

    @classmethod
    def from_yaml(cls, path: Path | str) -> RecorderConfig:
        """A recorder configuration file (only the fields it changes); errors name the file."""
        import yaml

        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
            return cls.model_validate(data)
        except (OSError, yaml.YAMLError, ValueError) as exc:
            raise ValueError(f"{path}: invalid recorder configuration: {exc}") from exc

    def to_yaml(self, path: Path | str) -> None:
        Path(path).write_text(_yaml(self.model_dump(mode="json")))


class FlightRecorder:
    """Records a simulated flight of `world` into `log_dir` (see the module docstring)."""

    def __init__(
        self,
        world: BridgeWorld,
        log_dir: Path | str,
        config: RecorderConfig | None = None,
        *,
        mission_plan: str | Path | dict | None = None,
        meta: dict | None = None,
    ):
        self.world = world
        self.config = config or RecorderConfig()
        self.root = Path(log_dir)
        c = self.config
        self.imu = ImuModel(c.imu, seed=c.seed)
        self.renderer = (
            StereoRenderer(world, c.stereo, seed=c.seed, threads=c.render_threads)
            if c.record_images
            else None
        )
        cams = c.stereo.calibrations()
        from bridgescan import __version__

        base_meta = {
            "software": "bridgescan",
            "software_version": __version__,
            "simulator": "bridgescan-sim",
            "world": world.config.name,
            "seed": world.config.seed,
            "sensor_seed": c.seed,
            "anchor": world.config.anchor.model_dump(),
            "gravity_m_s2": c.imu.gravity_m_s2,
            "body_frame": "sensor head IMU (gimbal pivot), x along the optical axes, y left, z up",
            "world_frame": "local ENU at the take-off point",
            "head": c.head.model_dump(),
            "recorder": c.model_dump(mode="json", exclude={"stereo", "imu"}),
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "complete": False,
        }
        base_meta.update(meta or {})
        self.writer = FlightLogWriter(
            self.root,
            cams if c.record_images else {"cam0": cams["cam0"]},
            c.imu.calibration(),
            base_meta,
            png_compression=c.png_compression,
        )
        if not c.record_images:  # an IMU-only log is still a valid ASL folder with an empty image list
            listing = self.writer.mav0 / "cam0" / "data.csv"
            if not listing.exists():
                listing.write_text(IMAGE_HEADER + "\n")
        self.writer.write_file("structure.yaml", _yaml(world.structure()))
        self.writer.write_file("world.yaml", _yaml(world.description()))
        self.writer.write_defects(world.defects_truth())
        if mission_plan is not None:
            self.set_mission(mission_plan)
        self._prev: SimSnapshot | None = None
        self._t0: int | None = None
        self._next = {}
        self._period = {
            "imu": self.imu.period_ns,
            "frame": round(1e9 / c.stereo.rate_hz / self.imu.period_ns) * self.imu.period_ns,
            "gimbal": round(1e9 / c.gimbal_rate_hz),
            "telemetry": round(1e9 / c.telemetry_rate_hz),
        }
        self.frames = 0
        self.imu_samples = 0
        self.skipped_snapshots = 0
        self._closed = False
        self._queue: queue.Queue | None = None
        self._worker: threading.Thread | None = None
        self._worker_error: BaseException | None = None
        if self.renderer is not None and c.async_render:
            self._queue = queue.Queue()
            self._worker = threading.Thread(
                target=self._render_loop, name="flight-recorder-render", daemon=True
            )
            self._worker.start()

    # -------------------------------------------------------------- listener
    def __call__(self, snapshot: SimSnapshot) -> None:
        self.on_step(snapshot)

    def on_step(self, snapshot: SimSnapshot) -> None:
        if self._closed:
            raise RuntimeError(f"{self.root}: recorder already closed")
        bad = check_snapshot(snapshot)
        if bad is not None:
            self.skipped_snapshots += 1
            log.warning(
                "%s: snapshot at t_ns=%d has a non-finite %s; not recorded", self.root, snapshot.t_ns, bad
            )
            return
        t = int(snapshot.t_ns)
        if self._prev is None:
            self._t0 = t
            self._next = dict.fromkeys(self._period, t)
        elif t <= self._prev.t_ns:
            self.skipped_snapshots += 1
            log.warning(
                "%s: snapshot time %d does not increase (previous %d); skipped", self.root, t, self._prev.t_ns
            )
            return
        while True:
            due = min(self._next.values())
            if due > t:
                break
            snap = snapshot if due == t else interpolate_snapshot(self._prev, snapshot, due)
            self._emit(snap, due)
        self._prev = snapshot

    def _emit(self, snap: SimSnapshot, t_ns: int) -> None:
        """Everything due at t_ns, IMU first (so each frame's IMU data is on disk before it)."""
        head = None
        for key in ("imu", "frame", "gimbal", "telemetry"):
            if self._next[key] != t_ns:
                continue
            self._next[key] += self._period[key]
            head = head or head_state(snap, self.config.head)
            if key == "imu":
                s = self.imu.sample(head)
                self.writer.write_imu(t_ns, s.gyro_rad_s, s.accel_m_s2)
                q = head.R_world_head.as_quat(scalar_first=True)
                self.writer.write_groundtruth(
                    t_ns, head.p_world, q, head.v_world, s.gyro_bias_rad_s, s.accel_bias_m_s2
                )
                self.imu_samples += 1
            elif key == "frame" and self.renderer is not None:
                self._frame(head, t_ns)
            elif key == "gimbal":
                self.writer.write_gimbal(t_ns, 0.0, snap.gimbal.pitch_rad, snap.gimbal.yaw_rad)
            elif key == "telemetry":
                self.writer.write_telemetry(self._telemetry(snap, t_ns))

    def _frame(self, head, t_ns: int) -> None:
        if self._worker_error is not None:
            raise RuntimeError(f"{self.root}: frame rendering failed") from self._worker_error
        job = (t_ns, head.T_world_head(), head.v_world.copy(), head.omega_world.copy())
        if self._queue is not None:
            self._queue.put(job)
        else:
            self._render_frame(*job)

    @property
    def frames_pending(self) -> int:
        return self._queue.qsize() if self._queue is not None else 0

    def _render_loop(self) -> None:
        while True:
            job = self._queue.get()
            if job is None:
                return
            try:
                self._render_frame(*job)
            except BaseException as exc:  # surfaced on the next frame and by close()
                self._worker_error = exc
                log.exception("%s: rendering the frame at t_ns=%d failed", self.root, job[0])
                return

    def _render_frame(
        self, t_ns: int, T_world_head: np.ndarray, v_world: np.ndarray, omega_world: np.ndarray
    ) -> None:
        views = self.renderer.render(T_world_head, v_world, omega_world)
        truth = [c for c in self.config.truth_cameras if c in views]
        self.writer.write_frame(
            t_ns,
            {n: v.image for n, v in views.items()},
            depth_m={n: views[n].depth_m for n in truth},
            labels={n: views[n].labels for n in truth},
        )
        self.frames += 1

    def _telemetry(self, snap: SimSnapshot, t_ns: int) -> TelemetryRecord:
        v, ap = snap.vehicle, snap.autopilot
        yaw, pitch_flu, roll = v.R_world_body.as_euler("ZYX")
        lat, lon, alt = ap.lat_deg, ap.lon_deg, ap.alt_amsl_m
        if not np.all(np.isfinite([lat, lon, alt])):
            import pymap3d

            a = self.world.config.anchor
            lat, lon, alt = pymap3d.enu2geodetic(*v.p_world, a.lat_deg, a.lon_deg, a.alt_m)
        return TelemetryRecord(
            timestamp=t_ns,
            lat_deg=float(lat),
            lon_deg=float(lon),
            alt_amsl_m=float(alt),
            x_enu_m=float(v.p_world[0]),
            y_enu_m=float(v.p_world[1]),
            z_enu_m=float(v.p_world[2]),
            vx_enu_m_s=float(v.v_world[0]),
            vy_enu_m_s=float(v.v_world[1]),
            vz_enu_m_s=float(v.v_world[2]),
            roll_rad=float(roll),
            pitch_rad=float(-pitch_flu),
            yaw_enu_rad=float(yaw),
            battery_voltage_v=float(ap.battery_voltage_v),
            battery_remaining_pct=float(ap.battery_remaining_pct),
            mode=str(ap.mode),
            armed=int(bool(ap.armed)),
            gps_fix_type=int(ap.gps_fix_type),
            satellites=int(ap.satellites),
            mission_seq=int(ap.mission_seq),
        )

    # ----------------------------------------------------------------- other
    def set_mission(self, plan: str | Path | dict) -> None:
        """Store the flown mission (QGroundControl .plan: a path, its JSON text, or the parsed dict)."""
        if isinstance(plan, dict):
            text = json.dumps(plan, indent=2)
        elif isinstance(plan, Path) or (isinstance(plan, str) and not plan.lstrip().startswith("{")):
            text = Path(plan).read_text()
        else:
            text = str(plan)
        json.loads(text)  # must be JSON
        self.writer.write_file("mission.plan", text)

    @property
    def duration_s(self) -> float:
        return 0.0 if self._prev is None or self._t0 is None else (self._prev.t_ns - self._t0) * 1e-9

    def wait_frames(self, progress: Callable[[int, int], None] | None = None) -> None:
        """Block until every queued frame is rendered and written; `progress(done, total)` meanwhile."""
        if self._queue is None or self._worker is None:
            return
        total = self.frames + self._queue.qsize()
        while self._worker.is_alive() and (self._queue.qsize() or self.frames < total):
            if progress is not None:
                progress(self.frames, total)
            time.sleep(0.2)
            if self._worker_error is not None:
                break
        if progress is not None:
            progress(self.frames, total)

    def close(self, progress: Callable[[int, int], None] | None = None) -> None:
        """Finish the log: render what is queued, write the closing meta.yaml entries."""
        if self._closed:
            return
        self._closed = True
        if self._queue is not None and self._worker is not None:
            self.wait_frames(progress)
            self._queue.put(None)
            self._worker.join()
        extra = {
            "complete": True,
            "duration_s": round(self.duration_s, 3),
            "frames": self.frames,
            "imu_samples": self.imu_samples,
            "skipped_snapshots": self.skipped_snapshots,
        }
        if self.renderer is not None:
            tm = self.renderer.timings
            extra["render_s_per_pair"] = round((tm.cast_s + tm.shade_s + tm.sensor_s) / max(tm.frames, 1), 4)
            self.renderer.close()
        if self._worker_error is not None:
            extra["render_error"] = repr(self._worker_error)
        self.writer.update_meta(**extra)
        self.writer.close()
        if self._worker_error is not None:
            raise RuntimeError(f"{self.root}: frame rendering failed") from self._worker_error

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _yaml(data: dict) -> str:
    import yaml

    return yaml.safe_dump(data, sort_keys=False)
