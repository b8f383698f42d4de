"""The stereo MSCKF estimator: IMU in, feature frames in, one estimate per frame out.

Per frame: propagate to the frame (IMU clock), apply a zero-velocity update if the vehicle
is still, clone, run the MSCKF update with the features that ended and those about to
leave the window, marginalise the oldest clone, check health, report. While still, only
one clone per `zupt.still_keyframe_interval_s` is kept (the others are marginalised with
their observations), so a long stop neither fills the window nor loses the visual
constraint on rotation and gyro bias.
"""

from __future__ import annotations

import time

import numpy as np

from vio.camera import StereoRig
from vio.estimate import VioEstimate, relative_pose_covariance, world_to_body_covariance
from vio.features import FeatureDatabase, FrameFeatures
from vio.health import HealthMonitor
from vio.imu_buffer import ImuBuffer, ImuSamples
from vio.initializer import StaticInitializer
from vio.options import VioOptions
from vio.propagator import ImuNoise, Propagator
from vio.state import IMU_DIM, POS, TH, VEL, ImuState, State
from vio.updater_msckf import MsckfUpdater, UpdateStats
from vio.updater_zupt import ZuptUpdater
from vio.warnings import VioWarnings


class StereoMsckf:
    """The filter alone (no images): feed IMU samples and front-end frames in time order."""

    def __init__(
        self,
        rig: StereoRig,
        noise: ImuNoise,
        options: VioOptions | None = None,
        warnings: VioWarnings | None = None,
    ):
        self.options = options or VioOptions()
        o = self.options
        self.rig = rig
        self.noise = noise.scaled(o.imu.noise_inflation, o.imu.random_walk_inflation)
        self.warnings = warnings if warnings is not None else VioWarnings()
        g = o.imu.gravity_m_s2
        self.imu_buffer = ImuBuffer(o.propagation, self.warnings)
        self.propagator = Propagator(self.noise, o.propagation, g)
        self.msckf = MsckfUpdater(o.msckf, rig)
        self.zupt = ZuptUpdater(o.zupt, self.noise, g)
        self.initializer = StaticInitializer(o.init, self.noise, g)
        self.health = HealthMonitor(o.health)
        self.features = FeatureDatabase()
        self.state: State | None = None
        self._last_frame_t: int | None = None
        self._first_frame_t: int | None = None
        self._last_good: ImuState | None = None
        self._pending_reset = False
        self._waiting_warned = False
        self._last_gap_warned: int | None = None
        # t_ns -> (R_world_imu, p_imu_in_world) of each frame's clone when it left the window: the
        # fixed-lag smoothed pose, refined by every update while the clone was in it
        self.smoothed: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.frame_period_ns = int(1e9 / rig.rate_hz) if rig.rate_hz > 0 else 50_000_000

    # ------------------------------------------------------------------ input
    @property
    def initialized(self) -> bool:
        return self.state is not None

    def feed_imu(self, t_ns: int, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray) -> bool:
        return self.imu_buffer.add(t_ns, gyro_rad_s, accel_m_s2)

    def initialize(self, imu: ImuState, P_imu: np.ndarray) -> None:
        """Start from a known state (tests, or a pose handed over by another estimator)."""
        self._new_state(imu, P_imu)

    def feed_frame(self, frame: FrameFeatures) -> VioEstimate | None:
        """Process one front-end frame; None while initialising or when the frame is skipped."""
        t_frame = int(frame.t_ns)
        if self._last_frame_t is not None and t_frame <= self._last_frame_t:
            kind = "duplicate_frame" if t_frame == self._last_frame_t else "frame_out_of_order"
            self.warnings.add(
                kind, t_frame, f"frame time does not increase (previous {self._last_frame_t}); skipped"
            )
            return None
        if self._first_frame_t is None:
            self._first_frame_t = t_frame
        timings: dict[str, float] = {}
        if self.state is None:
            est = self._try_initialize(frame)
            if est is not None:
                self._last_frame_t = t_frame
            return est
        t_imu = t_frame + round(self.state.time_offset_s * 1e9)
        latest = self.imu_buffer.latest_t_ns
        if latest is None or latest < t_imu - int(self.options.propagation.max_imu_gap_s * 1e9):
            self.warnings.add(
                "no_imu_for_frame",
                t_frame,
                f"no IMU data up to this frame (latest IMU sample {latest}); frame skipped",
            )
            return None
        prev_t, next_t = self.imu_buffer.bracket(t_imu)
        bridged_ns = self.options.propagation.max_bridged_gap_s * 1e9
        if prev_t is None or (next_t is not None and next_t - prev_t > bridged_ns):
            self.warnings.add(
                "frame_in_imu_gap",
                t_frame,
                f"no IMU data around this frame ({prev_t} .. {next_t}); frame skipped",
            )
            return None
        if self._last_frame_t is not None:
            gap = t_frame - self._last_frame_t
            if gap > self.options.dropped_frame_factor * self.frame_period_ns:
                missing = round(gap / self.frame_period_ns) - 1
                self.warnings.add(
                    "dropped_frames",
                    t_frame,
                    f"{missing} frame(s) missing before this one ({gap * 1e-6:.0f} ms since the last)",
                )
        self._last_frame_t = t_frame

        t0 = time.perf_counter()
        reset_now = self._propagate_to(t_imu, t_frame)
        if self.state is None:
            return None  # nothing left to go on: initialise again
        interval = self.imu_buffer.samples_covering(self._prev_imu_t, t_imu)
        self._prev_imu_t = t_imu
        omega_world = self.state.imu.R_world_imu @ (interval.gyro_rad_s[-1] - self.state.imu.gyro_bias_rad_s)
        timings["propagation_ms"] = (time.perf_counter() - t0) * 1e3

        t0 = time.perf_counter()
        still = (
            not reset_now
            and self.zupt.looks_still(frame.disparity_px, frame.n_tracked)
            and self.zupt.try_update(self.state, _inside(interval, t_imu))
        )
        clone = self.state.augment_clone(t_frame, omega_world, still=still)
        clone.keyframe = not still or self._still_keyframe_due(t_frame)
        self.features.add_frame(frame)
        stats = self._msckf_update(t_frame)
        self._marginalize_window()
        timings["update_ms"] = (time.perf_counter() - t0) * 1e3

        reason = self.health.check(self.state, stats)
        if reason is not None:
            self._reset(t_frame, f"filter diverged ({reason}); reset")
            reset_now = True
            if self.state is None:
                return None
        est = self._estimate(t_frame, frame, stats, still, reset_now or self._pending_reset, timings)
        self._pending_reset = False
        # While still, keep one clone per still_keyframe_interval_s: the others add nothing new.
        if len(self.state.clones) >= 2 and not self.state.clones[-2].keyframe:
            self._drop_clone(len(self.state.clones) - 2)
        self._last_good = self.state.imu.copy()
        self.imu_buffer.discard_before(t_imu - 2 * int(self.options.init.window_s * 1e9))
        return est

    # ------------------------------------------------------------- internals
    def _try_initialize(self, frame: FrameFeatures) -> VioEstimate | None:
        o = self.options.init
        t_frame = int(frame.t_ns)
        t_imu = t_frame + round(self.options.calibration.time_offset_s * 1e9)
        first = self.imu_buffer.earliest_t_ns
        window_ns = int(o.window_s * 1e9)
        if (
            first is None
            or first > t_imu - window_ns
            or (self.imu_buffer.latest_t_ns or 0) < t_imu - window_ns
        ):
            return None
        window = _inside(self.imu_buffer.samples_covering(t_imu - window_ns, t_imu), t_imu, t_imu - window_ns)
        still = self.initializer.is_still(window, frame.disparity_px)
        waited_s = (t_frame - (self._first_frame_t or t_frame)) * 1e-9
        if not still and waited_s < o.max_wait_s:
            if not self._waiting_warned:
                self.warnings.add("init_waiting", t_frame, "not still yet; waiting to initialise")
                self._waiting_warned = True
            return None
        if not still:
            self.warnings.add(
                "init_moving",
                t_frame,
                f"no still window within {o.max_wait_s} s; initialising with a wide velocity prior",
            )
        init = self.initializer.initialize(window, t_imu, still=still)
        self._new_state(init.imu, init.P_imu)
        self.state.augment_clone(t_frame, np.zeros(3), still=False)
        self.features.add_frame(frame)
        est = self._estimate(t_frame, frame, None, False, True, {})
        self._last_good = self.state.imu.copy()
        return est

    def _new_state(self, imu: ImuState, P_imu: np.ndarray) -> None:
        c = self.options.calibration
        T = self.rig.T_imu_cam0
        P_ext = np.diag([c.extrinsic_rotation_sigma_rad] * 3 + [c.extrinsic_translation_sigma_m] * 3) ** 2
        self.state = State(
            imu.copy(),
            P_imu,
            T[:3, :3],
            T[:3, 3],
            time_offset_s=c.time_offset_s,
            estimate_extrinsics=c.estimate_extrinsics,
            estimate_time_offset=c.estimate_time_offset,
            P_extrinsics=P_ext,
            var_time_offset_s2=c.time_offset_sigma_s**2,
        )
        self._prev_imu_t = imu.t_ns
        self.features.clear()
        self.health.reset()

    def _propagate_to(self, t_imu: int, t_frame: int) -> bool:
        """Propagate to t_imu, bridging short IMU gaps; True if a long gap forced a reset."""
        p = self.options.propagation
        t_state = self.state.imu.t_ns
        gap_s, gap_at = self.imu_buffer.largest_gap_s(t_state, t_imu)
        if gap_s > p.max_bridged_gap_s:
            dt = (t_imu - t_state) * 1e-9
            self.state.imu.p_imu_in_world = self.state.imu.p_imu_in_world + self.state.imu.v_imu_in_world * dt
            self.state.imu.t_ns = t_imu
            self._reset(
                t_frame,
                f"IMU gap of {gap_s:.3f} s from t_ns={gap_at} is too long to bridge; filter reset",
                keep_velocity=True,
            )
            return True
        scale = 1.0
        if gap_s > p.max_imu_gap_s:
            if gap_at != self._last_gap_warned:  # once per gap, not for every frame across it
                self._last_gap_warned = gap_at
                self.warnings.add(
                    "imu_gap",
                    gap_at,
                    f"IMU gap of {gap_s:.3f} s bridged by interpolation (noise x{p.gap_noise_inflation:g})",
                )
            scale = p.gap_noise_inflation
        samples = self.imu_buffer.samples_covering(t_state, t_imu)
        self.propagator.propagate(self.state, samples, t_imu, noise_scale=scale)
        return False

    def _still_keyframe_due(self, t_frame: int) -> bool:
        """A still clone is kept when it starts a still period or the last kept one is old enough."""
        prev = self.state.clones[-2] if len(self.state.clones) >= 2 else None
        if prev is None or not prev.still:
            return True
        last_kf = next((c.t_ns for c in reversed(self.state.clones[:-1]) if c.keyframe), None)
        interval_ns = int(self.options.zupt.still_keyframe_interval_s * 1e9)
        return last_kf is None or t_frame - last_kf >= interval_ns

    def _msckf_update(self, t_frame: int) -> UpdateStats:
        db, state = self.features, self.state
        # While the velocity is uncertain (after a reset, or a start while moving) the clones drift
        # apart quickly: use every track as soon as it spans enough clones, and let the chi-square
        # gate (which knows P) judge instead of the reprojection test, until the velocity is known.
        sigma_v = float(np.sqrt(np.max(np.diag(state.P)[VEL])))
        recovering = sigma_v >= self.options.msckf.strict_velocity_sigma_m_s
        lost = db.lost_since(t_frame)
        use = list(lost)
        lost_set = set(lost)
        if recovering:
            n_min = self.options.msckf.min_observation_clones
            use += [fid for fid, tr in db.tracks.items() if fid not in lost_set and len(tr) >= n_min]
        elif len(state.clones) > self.options.msckf.max_clones:
            oldest = state.clones[0].t_ns
            use += [fid for fid in db.seen_at(oldest) if fid not in lost_set]
        tracks = [db.tracks[fid] for fid in use]
        stats = self.msckf.update(state, tracks, strict=not recovering) if tracks else UpdateStats()
        db.remove(use)
        return stats

    def _marginalize_window(self) -> None:
        while len(self.state.clones) > self.options.msckf.max_clones:
            self._drop_clone(0)

    def _drop_clone(self, i: int) -> None:
        clone = self.state.marginalize_clone(i)
        self.smoothed[clone.t_ns] = (clone.R_world_imu.copy(), clone.p_imu_in_world.copy())
        self.features.remove_observations_at(clone.t_ns)

    def record_window(self) -> None:
        """Record the clones still in the window as smoothed (at the end of a run: no later update
        will refine them)."""
        for clone in self.state.clones if self.state is not None else []:
            self.smoothed[clone.t_ns] = (clone.R_world_imu.copy(), clone.p_imu_in_world.copy())

    def _reset(self, t_frame: int, message: str, *, keep_velocity: bool = False) -> None:
        """Restart from the current pose with wide uncertainty; clones and feature tracks are dropped.

        After a divergence the velocity (and any bias that ran away) cannot be trusted: they
        restart at zero with wide priors and the stereo updates re-estimate them. After an
        IMU gap the velocity before the gap is kept as the best guess. The next estimate is
        flagged `reset`."""
        h, init = self.options.health, self.options.init
        self.warnings.add("filter_reset", t_frame, message)
        current = self.state.imu
        finite = np.all(np.isfinite(current.R_world_imu)) and np.all(np.isfinite(current.p_imu_in_world))
        base = current if finite else self._last_good
        if base is None:
            self.state = None  # nothing trustworthy left: initialise again
            self._first_frame_t = t_frame
            return
        imu = base.copy()
        imu.t_ns = current.t_ns
        speed = float(np.linalg.norm(imu.v_imu_in_world))
        if not keep_velocity or not np.isfinite(speed) or speed > h.max_speed_m_s:
            imu.v_imu_in_world = np.zeros(3)
        if not np.all(np.abs(imu.gyro_bias_rad_s) < 3 * init.sigma_gyro_bias_rad_s):
            imu.gyro_bias_rad_s = np.zeros(3)
        if not np.all(np.abs(imu.accel_bias_m_s2) < 3 * init.sigma_accel_bias_m_s2):
            imu.accel_bias_m_s2 = np.zeros(3)
        sig = np.zeros(IMU_DIM)
        sig[TH] = h.reset_sigma_rotation_rad
        sig[POS] = h.reset_sigma_position_m
        sig[VEL] = h.reset_sigma_velocity_m_s
        sig[9:12] = init.sigma_gyro_bias_rad_s
        sig[12:15] = init.sigma_accel_bias_m_s2
        self.state.imu = imu
        self.state.reset_covariance_to(np.diag(sig**2))
        self._prev_imu_t = imu.t_ns
        self.features.clear()
        self.health.reset()
        self._pending_reset = True

    def _estimate(
        self,
        t_frame: int,
        frame: FrameFeatures,
        stats: UpdateStats | None,
        still: bool,
        reset: bool,
        timings: dict[str, float],
    ) -> VioEstimate:
        st = self.state
        imu = st.imu
        cov_w = st.P[np.r_[TH, POS]][:, np.r_[TH, POS]].copy()
        T_rel = cov_rel = None
        if not reset and len(st.clones) >= 2 and st.clones[-1].t_ns == t_frame:
            a, b = st.clones[-2], st.clones[-1]
            ia, ib = st.clone_index(len(st.clones) - 2), st.clone_index(len(st.clones) - 1)
            idx = np.r_[ia : ia + 6, ib : ib + 6]
            T_rel, cov_rel = relative_pose_covariance(
                a.R_world_imu, a.p_imu_in_world, b.R_world_imu, b.p_imu_in_world, st.P[np.ix_(idx, idx)]
            )
        T_ic = np.eye(4)
        T_ic[:3, :3], T_ic[:3, 3] = st.R_imu_cam0, st.p_cam0_in_imu
        return VioEstimate(
            t_ns=t_frame,
            t_imu_ns=imu.t_ns,
            R_world_imu=imu.R_world_imu.copy(),
            p_imu_in_world=imu.p_imu_in_world.copy(),
            v_imu_in_world=imu.v_imu_in_world.copy(),
            gyro_bias_rad_s=imu.gyro_bias_rad_s.copy(),
            accel_bias_m_s2=imu.accel_bias_m_s2.copy(),
            cov_pose=world_to_body_covariance(imu.R_world_imu, cov_w),
            cov_pose_world=cov_w,
            T_prev_cur=T_rel,
            cov_rel=cov_rel,
            still=still,
            reset=reset,
            n_features=len(frame),
            n_used=stats.used if stats is not None else 0,
            time_offset_s=st.time_offset_s,
            T_imu_cam0=T_ic,
            timings_ms=timings,
        )


def _inside(s: ImuSamples, t1_ns: int, t0_ns: int | None = None) -> ImuSamples:
    """The samples of `s` within [t0, t1] (all up to t1 when t0 is None)."""
    keep = s.t_ns <= t1_ns
    if t0_ns is not None:
        keep &= s.t_ns >= t0_ns
    if not np.any(keep):
        return s
    return ImuSamples(s.t_ns[keep], s.gyro_rad_s[keep], s.accel_m_s2[keep])
