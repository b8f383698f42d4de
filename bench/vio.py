"""Benchmark of the stereo MSCKF (vio/): accuracy and speed on one core, next to baselines.

    python bench/vio.py                      # EuRoC micro + two seeded 60 s simulated flights
    python bench/vio.py --quick              # EuRoC micro + two 12 s simulated flights
    python bench/vio.py --logs DIR [DIR ..]  # also any flight log (e.g. from `bridgescan simulate`)

Per log, in the same process and on one core (BLAS and OpenCV limited to one thread): the
full VIO (its written trajectory, fixed-lag smoothed, and the same run's filter estimates, as a
live consumer gets them: the baseline), the VIO without zero-velocity updates, and IMU-only dead
reckoning (same initialisation and propagation). Reported: ATE RMSE after SE(3) alignment (m and % of the
distance flown), RPE per metre, drift of a still log, ms per frame split into image
reading, front end, propagation and update, and the real-time factor (data time over
processing time; 752x480 at 20 Hz). Simulated flights are rendered by sim/ (FlightRecorder
driven by a ScriptedTrajectory with a still start) and cached under --cache. Writes a JSON
report and a PNG of the trajectories to --out.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import logging
import re
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

# `python bench/vio.py` puts bench/ first on the path, where this file would shadow the vio package.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

REPO = Path(__file__).resolve().parents[1]
EUROC_MICRO = REPO.parent / "shared" / "data" / "euroc_v101_micro"

# Scripted flights in front of a pier face: a gentle inspection sweep and a fast aggressive one.
FLIGHTS = {
    "sweep": dict(standoff_m=2.0, sweep_m=1.2),
    "aggressive": dict(
        standoff_m=2.6,
        sweep_m=1.8,
        period_s=(5.0, 4.0, 3.5),
        yaw_amplitude_rad=0.45,
        yaw_period_s=4.5,
        tilt_amplitude_rad=0.15,
        tilt_period_s=2.0,
        gimbal_pitch_amplitude_rad=0.3,
        gimbal_pitch_period_s=4.0,
        gimbal_yaw_amplitude_rad=0.25,
        gimbal_yaw_period_s=5.0,
    ),
}
STILL_S, RAMP_S = 2.0, 2.0


class StillStart:
    """A ScriptedTrajectory that stands still for `still_s`, then eases into its motion over `ramp_s`.

    Exact time warp t -> tau(t) with tau' rising smoothly from 0 to 1, so velocities, accelerations
    and rates stay consistent (v = V tau', a = A tau'^2 + V tau'', ...)."""

    def __init__(self, traj, still_s: float, ramp_s: float):
        self.traj, self.still_s, self.ramp_s = traj, still_s, ramp_s

    def _tau(self, t: float) -> tuple[float, float, float]:
        x = (t - self.still_s) / self.ramp_s
        if x <= 0:
            return 0.0, 0.0, 0.0
        if x >= 1:
            return self.ramp_s * 0.5 + (t - self.still_s - self.ramp_s), 1.0, 0.0
        tau = self.ramp_s * (x**6 - 3 * x**5 + 2.5 * x**4)  # integral of smootherstep
        rate = 6 * x**5 - 15 * x**4 + 10 * x**3
        acc = (30 * x**4 - 60 * x**3 + 30 * x**2) / self.ramp_s
        return tau, rate, acc

    def snapshot(self, t_ns: int):
        t0 = self.traj.t0_ns
        tau, d1, d2 = self._tau((t_ns - t0) * 1e-9)
        s = self.traj.snapshot(t0 + round(tau * 1e9))
        v, g = s.vehicle, s.gimbal
        veh = replace(
            v,
            v_world=v.v_world * d1,
            a_world=v.a_world * d1**2 + v.v_world * d2,
            omega_body=v.omega_body * d1,
            alpha_body=v.alpha_body * d1**2 + v.omega_body * d2,
        )
        gim = replace(g, pitch_rate_rad_s=g.pitch_rate_rad_s * d1, yaw_rate_rad_s=g.yaw_rate_rad_s * d1)
        return replace(s, t_ns=int(t_ns), vehicle=veh, gimbal=gim)

    def run(self, listener, duration_s: float, step_s: float = 0.0025) -> None:
        step_ns = round(step_s * 1e9)
        for k in range(round(duration_s / step_s) + 1):
            listener(self.snapshot(self.traj.t0_ns + k * step_ns))


def simulated_flight(kind: str, seed: int, duration_s: float, cache: Path) -> Path:
    """Render (once) a scripted flight of `duration_s` in the seeded bridge world; returns the log folder."""
    root = cache / f"{kind}_seed{seed}_{duration_s:g}s"
    done = root / "complete"
    if done.is_file():
        return root
    import shutil

    from sim.recording import FlightRecorder, RecorderConfig
    from sim.sensors.trajectory import ScriptedTrajectory
    from sim.world import BridgeWorld, WorldConfig

    shutil.rmtree(root, ignore_errors=True)
    world = BridgeWorld(WorldConfig.for_seed(seed))
    # The broad faces of the piers (pierN/+x, pierN/-x): 3-4 m wide and 5 m tall.
    faces = [f for f in world.faces if re.fullmatch(r"pier\d+/[+-]x", f.name)]
    face = faces[seed % len(faces)]
    target = face.to_world(np.array(face.size_u_m / 2), np.array(2.5))
    p = dict(FLIGHTS[kind])
    traj = ScriptedTrajectory.facing(target, face.normal, p.pop("standoff_m"), p.pop("sweep_m"), **p)
    cfg = RecorderConfig(seed=seed, truth_cameras=())
    print(f"rendering {kind} flight seed {seed} ({duration_s:g} s) in front of {face.name} ...", flush=True)
    t0 = time.perf_counter()
    with FlightRecorder(world, root, cfg, meta={"bench": "vio", "flight": kind}) as rec:
        StillStart(traj, STILL_S, RAMP_S).run(rec, duration_s)
    done.write_text(f"rendered in {time.perf_counter() - t0:.0f} s\n")
    return root


def run_variants(log_dir: Path, rpe_delta_m: float) -> list[dict]:
    import vio
    from flightlog import FlightLog

    log = FlightLog.open(log_dir)
    gt = log.groundtruth.trajectory if log.has_groundtruth else None
    rows = []
    # "vio, filtered": the same run's filter estimates, as a live consumer gets them (the baseline
    # of the written, fixed-lag smoothed trajectory)
    variants = [
        ("vio", {}),
        ("vio, filtered", {"filtered": True}),
        ("vio, no ZUPT", {"zupt": False}),
        ("IMU only", {"imu_only": True}),
    ]
    results = {}
    for name, kw in variants:
        options = vio.VioOptions()
        if kw.get("zupt") is False:
            options.zupt.enabled = False
        t0 = time.perf_counter()
        if kw.get("filtered"):
            res = results["vio"]  # the same run
        else:
            res = vio.run_dead_reckoning(log, options) if kw.get("imu_only") else vio.run(log, options)
        wall = time.perf_counter() - t0 if not kw.get("filtered") else rows[0]["wall_s"]
        results[name] = res
        row = {
            "log": log_dir.name,
            "variant": name,
            "frames": res.frames_in,
            "estimates": len(res),
            "duration_s": res.duration_s,
            "wall_s": wall,
            **res.timing_summary(),
        }
        row["resets"] = res.warnings.count_kind("filter_reset")
        if gt is not None and len(res) > 1:
            traj = res.trajectory(smoothed=not kw.get("filtered"))
            err = vio.evaluate_trajectory(traj, gt, rpe_delta=rpe_delta_m, rpe_unit="m")
            row.update(err.to_dict())
            if name != "IMU only":
                row.update(vio.pose_nees(res.estimates, gt).to_dict())
            if err.distance_m < 0.5:  # a still log: the drift says more than a percentage
                d = vio.static_drift(traj, gt)
                row.update(drift_m=d.position_m, drift_yaw_deg=d.yaw_deg)
        rows.append(row)
    return rows, results, gt


def print_table(rows: list[dict]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(
        title="vio benchmark: one thread; median pose NEES (6 dof) and the share of frames in its 95 % band; "
        "ms per frame (io, front end, propagation, update, wall total, CPU total); real-time factor from "
        "wall and from CPU time"
    )
    for c in (
        "log",
        "variant",
        "dist m",
        "ATE m",
        "ATE %",
        "RPE m/m",
        "drift",
        "NEES",
        "in band",
        "io",
        "front",
        "prop",
        "update",
        "wall ms",
        "cpu ms",
        "RT wall",
        "RT cpu",
    ):
        t.add_column(c, justify="right" if c not in ("log", "variant") else "left")
    for r in rows:

        def f(key, fmt, r=r):
            v = r.get(key)
            return fmt.format(v) if v is not None and np.isfinite(v) else "-"

        drift = f"{r['drift_m'] * 100:.1f} cm / {r['drift_yaw_deg']:.2f}°" if "drift_m" in r else "-"
        rpe = r["rpe_trans_rmse_m"] / r["rpe_delta"] if "rpe_delta" in r else None
        t.add_row(
            r["log"],
            r["variant"],
            f("distance_m", "{:.1f}"),
            f("ape_rmse_m", "{:.3f}"),
            f("ape_rmse_pct", "{:.2f}"),
            "-" if rpe is None or not np.isfinite(rpe) else f"{rpe:.3f}",
            drift,
            f("nees_median", "{:.1f}"),
            f("nees_in_band", "{:.0%}"),
            f("io_ms", "{:.1f}"),
            f("frontend_ms", "{:.1f}"),
            f("propagation_ms", "{:.1f}"),
            f("update_ms", "{:.1f}"),
            f("total_ms", "{:.1f}"),
            f("cpu_ms", "{:.1f}"),
            f("realtime_factor", "{:.2f}"),
            f("realtime_factor_cpu", "{:.2f}"),
        )
    Console(width=200).print(t)


def plot(all_results: dict, out_png: Path) -> None:
    """Top: trajectories (x-y) after SE(3) alignment; bottom: position error over time (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from evo.core import sync

    n = len(all_results)
    fig, axes = plt.subplots(2, n, figsize=(5.5 * n, 9), squeeze=False)
    for col, (name, (results, gt)) in enumerate(all_results.items()):
        ax, ax_err = axes[0, col], axes[1, col]
        t0 = None
        for variant, res in results.items():
            if len(res) < 2 or gt is None:
                continue
            traj = res.trajectory()
            ref, est = sync.associate_trajectories(gt.to_evo(), traj.to_evo(), max_diff=0.01)
            est.align(ref)
            if t0 is None:
                t0 = ref.timestamps[0]
                span = ref.positions_xyz[:, :2]
                ax.plot(span[:, 0], span[:, 1], "k-", lw=2.5, label="ground truth")
                pad = max(np.ptp(span, axis=0).max() * 0.3, 0.05)
                lim = (span.min(axis=0) - pad, span.max(axis=0) + pad)
            ax.plot(est.positions_xyz[:, 0], est.positions_xyz[:, 1], lw=1, label=variant)
            err = np.linalg.norm(est.positions_xyz - ref.positions_xyz, axis=1)
            ax_err.semilogy(ref.timestamps - t0, np.maximum(err, 1e-4), lw=1, label=variant)
        if t0 is not None:
            ax.set_xlim(lim[0][0], lim[1][0])
            ax.set_ylim(lim[0][1], lim[1][1])
        ax.set_title(f"{name}: x-y after SE(3) alignment")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="box")
        ax.legend(fontsize=7)
        ax_err.set_title("position error")
        ax_err.set_xlabel("time (s)")
        ax_err.set_ylabel("m")
        ax_err.grid(True, which="both", alpha=0.3)
        ax_err.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", nargs="*", type=Path, default=[], help="more flight logs to run")
    ap.add_argument("--sim-seeds", nargs="*", type=int, default=[1, 2], help="seeds of the simulated flights")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated flight length (s)")
    ap.add_argument("--quick", action="store_true", help="12 s simulated flights")
    ap.add_argument("--no-sim", action="store_true", help="skip the simulated flights")
    ap.add_argument("--render-only", action="store_true", help="render (and cache) the flights, run nothing")
    ap.add_argument("--cache", type=Path, default=REPO / "runs" / "vio_bench")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "vio_bench" / "report")
    ap.add_argument("--rpe-delta", type=float, default=1.0, help="RPE distance (m)")
    args = ap.parse_args(argv)
    logging.getLogger("flightlog").setLevel(logging.ERROR)
    logging.getLogger("vio").setLevel(logging.ERROR)

    import cv2
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    duration = 12.0 if args.quick else args.duration
    logs = [EUROC_MICRO] if EUROC_MICRO.is_dir() else []
    if not args.no_sim:
        kinds = list(FLIGHTS)
        for i, seed in enumerate(args.sim_seeds):
            logs.append(simulated_flight(kinds[i % len(kinds)], seed, duration, args.cache))
    logs += args.logs
    if args.render_only:
        return 0
    if not logs:
        print("no logs to run", file=sys.stderr)
        return 2
    rows, plotted = [], {}
    with threadpool_limits(limits=1):
        for log_dir in logs:
            r, results, gt = run_variants(log_dir, args.rpe_delta)
            rows += r
            plotted[log_dir.name] = (results, gt)
    print_table(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "vio_bench.json").write_text(json.dumps(rows, indent=2, default=float))
    plot(plotted, args.out / "vio_bench.png")
    vio_rows = [r for r in rows if r["variant"] == "vio"]
    base = {r["log"]: r for r in rows if r["variant"] == "IMU only"}
    for r in vio_rows:
        ratio = r["cpu_ms"] / max(base[r["log"]]["cpu_ms"], 1e-9) if r["log"] in base else float("nan")
        print(
            f"{r['log']}: real-time factor {r['realtime_factor_cpu']:.2f} on CPU time, "
            f"{r['realtime_factor']:.2f} on wall time (goal >= 1.5); {ratio:.1f}x the CPU time per frame of "
            f"IMU-only dead reckoning; ATE {r.get('ape_rmse_pct', float('nan')):.2f} % of "
            f"{r.get('distance_m', 0):.1f} m (goal <= 1 %)"
        )
    print(f"report: {args.out / 'vio_bench.json'}, plot: {args.out / 'vio_bench.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
