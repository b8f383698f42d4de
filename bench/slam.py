"""Benchmark of slam/: ATE before/after loop closure, loops proposed/verified/accepted, precision
and recall of loop detection against ground truth, and ms per key frame for recognition,
verification and optimisation.

    python bench/slam.py                       # synthetic pose graphs (back end) only
    python bench/slam.py --log LOGDIR          # + the whole pipeline on a simulated log
    python bench/slam.py --log LOGDIR --vio traj.tum   # ... on a real VIO trajectory (vio/)
    python bench/slam.py --render DIR          # render a revisiting sweep flight first (slow)

Baselines in the same run: VIO-only ATE for the ATE columns; the loops alone (no telemetry
fixes) for the fixes' effect on a log with RTK telemetry (slam/fixes.py), the ATE and the world
position error through the telemetry alignment; for timings, the ORB feature extraction of the
same key frames (the part every visual front end pays).
"""

# ruff: noqa: E402  (sys.path is fixed before the imports, see below)
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

# run as `python bench/slam.py`, this file's folder comes first on sys.path and its name would
# shadow the slam package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import gtsam
import numpy as np
from rich.console import Console
from rich.table import Table

from flightlog import FlightLog, Trajectory, read_tum
from slam import SlamConfig, ate_rmse_m, load_vio_states, run_log
from slam.backend import PoseGraph
from slam.config import BackendConfig
from slam.poses import poses_from_trajectory, trajectory_from_poses
from slam.synthetic import SyntheticFlightConfig, add_vio_drift, make_flight, wrong_loops

console = Console()


def _kf_traj(traj: Trajectory, idx: np.ndarray) -> Trajectory:
    return Trajectory(traj.t_ns[idx], traj.p_world_body[idx], traj.q_world_body[idx])


def bench_backend(seeds: list[int]) -> None:
    table = Table(title="back end on synthetic inspection pose graphs (ATE baseline: VIO in the same run)")
    for col in (
        "seed",
        "method",
        "wrong %",
        "VIO ATE m",
        "ATE m",
        "ratio",
        "true acc.",
        "wrong acc.",
        "ms/kf",
    ):
        table.add_column(col, justify="right")
    for seed in seeds:
        flight = make_flight(SyntheticFlightConfig(seed=seed))
        gt_kf, vio_kf = (
            _kf_traj(flight.groundtruth, flight.keyframe_index),
            _kf_traj(flight.vio, flight.keyframe_index),
        )
        vio_ate = ate_rmse_m(vio_kf, gt_kf)
        true_set = {(m.old_id, m.query_id) for m in flight.true_loops}
        bad = wrong_loops(flight, 0.3, seed=100 + seed)
        for method in ("pcm", "gnc", "none"):
            for frac, loops in ((0, flight.true_loops), (30, flight.true_loops + bad)):
                graph = PoseGraph(BackendConfig(outlier_rejection=method))
                by_q: dict[int, list] = {}
                for m in loops:
                    by_q.setdefault(m.query_id, []).append(m)
                t0 = time.perf_counter()
                for k, T in enumerate(vio_kf.matrices()):
                    graph.add_keyframe(int(vio_kf.t_ns[k]), gtsam.Pose3(T))
                    if k in by_q:
                        graph.add_loops(by_q[k])
                graph.flush()
                ms = (time.perf_counter() - t0) * 1e3 / len(vio_kf)
                est = trajectory_from_poses(vio_kf.t_ns, graph.optimized_poses())
                ate = ate_rmse_m(est, gt_kf)
                acc = graph.accepted_loops
                n_true = sum((m.old_id, m.query_id) in true_set for m in acc)
                table.add_row(
                    str(seed),
                    method,
                    str(frac),
                    f"{vio_ate:.3f}",
                    f"{ate:.3f}",
                    f"{ate / vio_ate:.2f}",
                    f"{n_true}/{len(flight.true_loops)}",
                    str(len(acc) - n_true),
                    f"{ms:.1f}",
                )
    console.print(table)


def _correct(m, T_gt: np.ndarray, max_t_m: float = 0.1, max_r_rad: float = 0.05) -> bool:
    true_rel = gtsam.Pose3(np.linalg.inv(T_gt[m.old_id]) @ T_gt[m.query_id])
    d = true_rel.between(m.T_old_query)
    return (
        np.linalg.norm(d.translation()) < max_t_m
        and np.linalg.norm(gtsam.Rot3.Logmap(d.rotation())) < max_r_rad
    )


def _revisit_queries(
    T_gt: np.ndarray, T_body_cam: np.ndarray, sep: int, radius_m: float, angle_rad: float
) -> set[int]:
    cams = T_gt @ T_body_cam
    p, z = cams[:, :3, 3], cams[:, :3, 2]
    out = set()
    for i in range(len(p)):
        j = np.arange(max(i - sep, 0))
        if len(j) and np.any(
            (np.linalg.norm(p[j] - p[i], axis=1) < radius_m) & (z[j] @ z[i] > np.cos(angle_rad))
        ):
            out.add(i)
    return out


def bench_pipeline(logdir: Path, vio_path: Path | None, cfg: SlamConfig, out: Path) -> None:
    log = FlightLog.open(logdir)
    gt_full = log.groundtruth.trajectory
    states = None
    if vio_path is not None:
        vio = read_tum(vio_path)
        states = load_vio_states(vio_path.with_name(vio_path.stem + ".vio.npz"), vio)
        source = f"VIO {vio_path.name}"
    else:
        t = np.array([p.t_ns for p in log.stereo_pairs()], dtype=np.int64)
        gt = gt_full.interpolate(t)
        drift = SyntheticFlightConfig(drift_yaw_per_sqrt_m=0.006, drift_translation_per_sqrt_m=0.05)
        vio = trajectory_from_poses(
            t, add_vio_drift(poses_from_trajectory(gt), drift, np.random.default_rng(0))
        )
        source = "ground truth + VIO-like drift"
    t0 = time.perf_counter()
    result, slam = run_log(log, vio, vio_states=states, cfg=cfg)
    wall_s = time.perf_counter() - t0
    loops_only = None
    if result.fixes is not None:
        no_fixes = cfg.model_copy(update={"fixes": cfg.fixes.model_copy(update={"enabled": False})})
        loops_only, _ = run_log(log, vio, vio_states=states, cfg=no_fixes)
    inside = (vio.t_ns >= gt_full.t_ns[0]) & (vio.t_ns <= gt_full.t_ns[-1])
    gt = gt_full.interpolate(vio.t_ns[inside])
    ate_vio = ate_rmse_m(Trajectory(vio.t_ns[inside], vio.p_world_body[inside], vio.q_world_body[inside]), gt)
    ate_slam = ate_rmse_m(result.corrected, gt)
    T_gt = gt_full.interpolate(result.keyframe_t_ns).matrices()
    c = result.counts
    queries = _revisit_queries(
        T_gt, slam.rig.T_body_cam0, cfg.recognition.min_separation_keyframes, 1.0, 0.35
    )

    def pr(loops):
        ok = [m for m in loops if _correct(m, T_gt)]
        prec = len(ok) / len(loops) if loops else float("nan")
        rec = len({m.query_id for m in ok} & queries) / len(queries) if queries else float("nan")
        return prec, rec

    table = Table(
        title=f"pipeline on {logdir.name} ({source}; {len(result.keyframe_t_ns)} key frames, {wall_s:.0f} s)"
    )
    for col in ("stage", "loops", "precision", "recall"):
        table.add_column(col, justify="right")
    table.add_row("proposed (BoW + gate)", str(c.proposed), "", "")
    for name, loops in (
        ("verified (PnP + gate)", result.verified),
        ("confirmed", result.confirmed),
        ("accepted (PCM)", result.accepted),
    ):
        p, r = pr(loops)
        table.add_row(name, str(len(loops)), f"{p:.2f}", f"{r:.2f}")
    console.print(table)
    ms = result.timings.mean()
    t2 = Table(title="ms per key frame (baseline: ORB features of the same key frames)")
    for col in ("part", "ms", "x features"):
        t2.add_column(col, justify="right")
    for k, v in ms.items():
        t2.add_row(
            k.removesuffix("_ms"), f"{v:.1f}", f"{v / ms['features_ms']:.2f}" if ms["features_ms"] else ""
        )
    console.print(t2)
    console.print(f"ATE: VIO {ate_vio:.3f} m -> SLAM {ate_slam:.3f} m (ratio {ate_slam / ate_vio:.2f})")
    if loops_only is not None:
        t3 = Table(title=f"telemetry fixes ({result.fixes.n_fixes} key frames; baseline: the loops alone)")
        for col in ("trajectory", "ATE m", "world error rms m", "median", "max"):
            t3.add_column(col, justify="right")
        for name, traj in (
            ("VIO", vio),
            ("loops", loops_only.corrected),
            ("loops + fixes", result.corrected),
        ):
            w = _world_error_m(log, traj)
            row = [f"{ate_rmse_m(traj, gt):.3f}"]
            row += (
                [f"{np.sqrt(np.mean(w**2)):.3f}", f"{np.median(w):.3f}", f"{w.max():.3f}"]
                if w is not None
                else [""] * 3
            )
            t3.add_row(name, *row)
        console.print(t3)
    _plot(gt, vio, result.corrected, out / f"slam_{logdir.name}.png")


def _world_error_m(log: FlightLog, traj: Trajectory) -> np.ndarray | None:
    """|position - truth| (m) of `traj` taken to the world by the telemetry alignment (as
    registration does), or None without telemetry."""
    from registration.align import estimate_alignment
    from registration.georef import anchor_of

    try:
        anchor = anchor_of(log)
    except Exception:
        anchor = None
    alignment = estimate_alignment(log, traj, None, anchor)
    if alignment.source != "telemetry":
        return None
    world = alignment.apply(traj)
    gt = log.groundtruth.trajectory
    inside = (world.t_ns >= gt.t_ns[0]) & (world.t_ns <= gt.t_ns[-1])
    truth = gt.interpolate(world.t_ns[inside]).p_world_body
    return np.linalg.norm(world.p_world_body[inside] - truth, axis=1)


def _plot(gt: Trajectory, vio: Trajectory, slam_traj: Trajectory, path: Path) -> None:
    from slam.plot import plot_trajectories

    plot_trajectories({"ground truth": gt, "VIO": vio, "SLAM": slam_traj}, path, title=path.stem)
    console.print(f"plot: {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--log", type=Path, help="simulated flight log with ground truth")
    ap.add_argument("--vio", type=Path, help="VIO trajectory of --log (TUM, with its .vio.npz)")
    ap.add_argument("--render", type=Path, help="render a revisiting sweep flight into this folder first")
    ap.add_argument("--config", type=Path, help="SLAM config YAML")
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    args = ap.parse_args()
    if args.seeds:
        bench_backend(args.seeds)
    cfg = SlamConfig.from_yaml(args.config) if args.config else SlamConfig()
    log = args.log
    if args.render is not None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from tests.slam.test_sim_flight import record_sweep, slam_config

        record_sweep(args.render, seed=11)
        log, cfg = args.render, slam_config() if args.config is None else cfg
    if log is not None:
        bench_pipeline(log, args.vio, cfg, args.out)


if __name__ == "__main__":
    main()
