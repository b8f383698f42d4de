"""Registration benchmark: the issue's figures on seeded simulated scans, or on a flown log.

    python -P bench/registration.py --seeds 0 1 2 --out /tmp/bench_reg
    python -P bench/registration.py --log LOG --traj traj_slam.tum --frame-step 5 --out /tmp/bench_reg
    python -P bench/registration.py --log OUT/log --traj OUT/traj_slam.tum \
        --detections OUT/detections.jsonl --configs plain-vote relief --out /tmp/bench_reg_det

Per world seed, two face scans are rendered where that world has measurable spalls and cracks
(bench/registration_scans.py, with the autopilot's telemetry), and the ground truth is moved into a
VIO-like frame (seeded yaw and offset) so the world alignment is exercised. Each configuration runs
on the same logs: ground-truth depth (`gt`, the baseline of the same run), stereo with measurements
from the fused mesh (`stereo`), and stereo with spall relief from plane sweeps of view pairs
(`relief`, the default) or from each view's stereo depth (`relief-stereo`).
Printed: recall, false regions and false geometric findings per 10 m^2, found defects the flight's
coverage cut (their errors are left out; `registration.evaluate`) and how many of them, and of the
defects seen whole, the registration marked at the coverage edge, position error in the
map-relative frame (SE(3) to the ground truth) and in the world frame (through the telemetry),
area / max depth / volume errors (median of magnitudes, and signed median), crack length and width
errors, map accuracy (RMS distance of the map, moved into the true frame, to the world's mesh), and
seconds per frame of depth, fusion, defect registration and the geometric detector. A PNG of the
errors per configuration and a JSON of every row are written to --out.

With `--detections` (a flown log and the classifier's detections.jsonl, e.g. a `bridgescan demo`
output) the classifier's evidence is registered instead of the oracle's; `plain-vote` is then the
baseline of the same run: the evidence rules before the incidence-weighted vote (every view alike,
crack pixels without the valley test, cut regions without the mean-vote test).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

# This script's folder must not shadow the `registration` package; the scan helpers sit beside it.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

import importlib.util  # noqa: E402

_spec = importlib.util.spec_from_file_location("registration_scans", _HERE / "registration_scans.py")
_scans = importlib.util.module_from_spec(_spec)
sys.modules["registration_scans"] = _scans  # dataclasses look their module up
_spec.loader.exec_module(_scans)

# the default: what the scans are measured with ("relief": the shipped plane-sweep relief;
# "relief-single": the sweep without its second, smaller-patch pass, 5 px smoothing (the previous
# default's settings; its peak test now also asks for both neighbouring levels sampled);
# "relief-unchecked": the sweep's depth kept where its view pairs disagree (`sweep.agreeing_layers`;
# an earlier default); "relief-spread": the sweep's depth only where all its pairs agree, none
# dropped (`SweepConfig.agree_min_share` 1.0, the previous default); "relief-pairwise": each pair's
# heights from its own correlation only, not guided by all pairs' (`SweepConfig.multi_baseline`
# False, the previous default); "relief-unfiltered": the images correlated with their smooth
# shading (`SweepConfig.highpass_m` 0, the previous default); "relief-unaligned": each
# pair swept as its poses have it, not aligned across its baseline first
# (`SweepConfig.align_max_m` 0, the previous default);
# "relief-stereo": the relief from each view's stereo depth;
# with --detections, "relief-grown": a segmented cavity's cells grown over the depression
# around them (`ReliefConfig.segment_grow_fraction` 0.5; off by default); "relief-hysteresis": the
# cavities segmented in the images grown over the connected pixels above 2 sigma
# (`MeasureConfig.spall_seg_k_sigma_low`; off by default), "relief-dark": the cavities' dark
# cores only, not grown over their openings (`MeasureConfig.spall_seg_openings` False; the
# previous default), "relief-as-flown": each spall's views voted as their poses have them, not
# aligned to the map first (`ViewAlignConfig.enabled` False; the previous default),
# "relief-rim-max": a spall's max depth taken over its whole extent, its rim too
# (`ReliefConfig.max_depth_inset_m` 0; the previous default), "relief-any-layers": inside the rim,
# on cells however few layers saw them (`ReliefConfig.max_depth_min_layer_share` 0; the previous
# default), "relief-stereo-edge": the stereo layers' extent edged at half the depression's depth
# (`ReliefConfig.stereo_edge_fraction` 0.5; off by default), "relief-stereo-extent": the stereo
# layers' depression kept as a spall's extent however shallow stereo read it
# (`SweepConfig.stereo_resolved_share` 0; the previous default), "relief-depression-outline": a
# segmented cavity outlined by the depression in depth where the two overlap by 0.7 IoU, not by
# its segmented cells (`MeasureConfig.segment_iou` 0.7; the previous default), "relief-gt" and
# "relief-gt-depression-outline": the same two with the simulator's exact depth
# (`DepthConfig.source` groundtruth),
# "relief-range-weighted": the cavity vote weighing a view by range^-2 (`VoteConfig.cavity_range_exp`;
# off by default), "relief-any-facing": defects kept
# whichever way their surface faces (`StructureMaskConfig.max_normal_angle_deg` None; the
# previous default), "relief-unsplit": one crack per group of windows, however far apart its crack
# pixels lie (`RegionConfig.crack_split_gap_m` None; the previous default), "relief-near": depth
# fused to 2.5 m instead of 3 m (`DepthConfig.max_depth_m`), "relief-far": to 4 m (the previous
# default); on request with either evidence, "relief-lr-full": the left-right check over the
# right image's full width, so the left image's last columns kept
# (`SgbmConfig.full_width_lr_check`), "relief-padded-left": that and the left image's first
# columns matched too (`SgbmConfig.match_left_edge`), "relief-skeleton-length": a crack's length
# from the whole skeleton of its cells less spurs, not its band's centreline
# (`MeasureConfig.crack_length` "skeleton"; the previous default))
ORACLE_CONFIGS = (
    "gt",
    "stereo",
    "relief",
    "relief-single",
    "relief-unchecked",
    "relief-spread",
    "relief-pairwise",
    "relief-unfiltered",
    "relief-unaligned",
    "relief-stereo",
)
CONFIGS = (
    *ORACLE_CONFIGS,
    "relief-lr-full",
    "relief-padded-left",
    "relief-grown",
    "relief-hysteresis",
    "relief-dark",
    "relief-as-flown",
    "relief-rim-max",
    "relief-any-layers",
    "relief-stereo-edge",
    "relief-stereo-extent",
    "relief-depression-outline",
    "relief-gt",
    "relief-gt-depression-outline",
    "relief-range-weighted",
    "relief-any-facing",
    "relief-unsplit",
    "relief-near",
    "relief-far",
    "relief-skeleton-length",
    "plain-vote",
)


def map_rms_m(result, world, T_true_world: np.ndarray | None) -> float:
    """RMS distance of the map's vertices (moved into the true frame) to the simulated world's mesh."""
    from flightlog import import_open3d

    o3d = import_open3d()
    v = result.surface.vertices_world
    if T_true_world is not None:
        v = v @ T_true_world[:3, :3].T + T_true_world[:3, 3]
    d = world.scene.compute_distance(o3d.core.Tensor(v.astype(np.float32))).numpy()
    return float(np.sqrt(np.mean(d**2)))


# What each configuration changes from the shipped RegistrationConfig (dotted field paths).
VARIANTS: dict[str, dict[str, object]] = {
    "gt": {"depth.source": "groundtruth", "relief.enabled": False},
    "stereo": {"relief.enabled": False},
    "relief": {},
    "relief-single": {"relief.sweep.refine_patch_m": None, "relief.sweep.smooth_px": 5},
    "relief-unchecked": {"relief.sweep.agree_rel": 1e6},
    "relief-spread": {"relief.sweep.agree_min_share": 1.0},
    "relief-pairwise": {"relief.sweep.multi_baseline": False},
    "relief-unfiltered": {"relief.sweep.highpass_m": 0.0},
    "relief-unaligned": {"relief.sweep.align_max_m": 0.0},
    "relief-stereo": {"relief.source": "stereo"},
    "relief-lr-full": {"depth.stereo.sgbm.full_width_lr_check": True},
    "relief-padded-left": {
        "depth.stereo.sgbm.full_width_lr_check": True,
        "depth.stereo.sgbm.match_left_edge": True,
    },
    "relief-grown": {"relief.segment_grow_fraction": 0.5},
    "relief-hysteresis": {"measure.spall_seg_k_sigma_low": 2.0},
    "relief-dark": {"measure.spall_seg_openings": False},
    "relief-as-flown": {"view_align.enabled": False},
    "relief-rim-max": {"relief.max_depth_inset_m": 0.0},
    "relief-any-layers": {"relief.max_depth_min_layer_share": 0.0},
    "relief-stereo-edge": {"relief.stereo_edge_fraction": 0.5},
    "relief-stereo-extent": {"relief.sweep.stereo_resolved_share": 0.0},
    "relief-depression-outline": {"measure.segment_iou": 0.7},
    "relief-gt": {"depth.source": "groundtruth"},
    "relief-gt-depression-outline": {"depth.source": "groundtruth", "measure.segment_iou": 0.7},
    "relief-range-weighted": {"vote.cavity_range_exp": 2.0},
    "relief-any-facing": {"structure.max_normal_angle_deg": None},
    "relief-unsplit": {"regions.crack_split_gap_m": None},
    "relief-near": {"depth.max_depth_m": 2.5},
    "relief-far": {"depth.max_depth_m": 4.0},
    "relief-skeleton-length": {"measure.crack_length": "skeleton"},
    "plain-vote": {
        "vote.incidence_weight_exp": 0.0,
        "measure.crack_seg_valley_share": 0.0,
        "regions.cut_needs_mean_vote": (),
    },
}
assert set(VARIANTS) == set(CONFIGS)


def config(name: str, frame_step: int = 1):
    """The shipped RegistrationConfig with `VARIANTS[name]` applied."""
    from registration import RegistrationConfig

    cfg = RegistrationConfig()
    cfg.depth.frame_step = frame_step
    for path, value in VARIANTS[name].items():
        *parents, leaf = path.split(".")
        node = cfg
        for attr in parents:
            node = getattr(node, attr)
        if not hasattr(node, leaf):
            raise AttributeError(f"bench config {name!r}: no field {path!r}")
        setattr(node, leaf, value)
    return cfg


def vio_frame_log(log_dir: Path, seed: int) -> Path:
    """vio.tum beside the log's groundtruth.tum: the ground truth in a frame of seeded yaw and offset."""
    from scipy.spatial.transform import Rotation

    from flightlog import Trajectory, read_tum, write_tum

    rng = np.random.default_rng(100 + seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix()
    T[:3, 3] = rng.uniform(-5.0, 5.0, 3)
    gt = read_tum(log_dir / "groundtruth.tum")
    out = log_dir / "vio.tum"
    write_tum(out, Trajectory.from_matrices(gt.t_ns, T @ gt.matrices()))
    return out


def row(label: str, name: str, result, ev, world) -> dict:
    s = ev.summary
    t = result.times.per_frame()
    whole = [m for m in ev.matches if m.in_scope and not m.cut_by_coverage]  # measured whole (evaluate)
    width = [abs(m.width_error_m) for m in whole if m.width_error_m is not None]
    shifts = [m.pose_shift_m for m in whole if m.found and m.pose_shift_m is not None]
    try:
        rms = map_rms_m(result, world, ev.T_true_world) if world is not None else None
    except Exception:  # a log whose world is not rebuildable
        rms = None
    return {
        "run": label,
        "config": name,
        "spall_recall": s["spalling"]["recall"],
        "crack_recall": s["crack"]["recall"],
        "false_per_10m2": s["false_per_10m2"],
        # found defects the flight's coverage cut (their errors are left out), and how many of them
        # the registration marked at the coverage edge
        "cut": s["spalling"]["cut_by_coverage"] + s["crack"]["cut_by_coverage"],
        "cut_flagged": s["spalling"]["cut_flagged"] + s["crack"]["cut_flagged"],
        "whole_flagged": s["spalling"]["whole_flagged"] + s["crack"]["whole_flagged"],
        "steps_false_per_10m2": s["depth_steps"]["false_per_10m2"],
        "pos_map_max_m": max(
            [
                v
                for v in (s["spalling"]["position_error_m_max"], s["crack"]["position_error_m_max"])
                if v is not None
            ],
            default=None,
        ),
        "pos_world_max_m": max(
            [
                v
                for v in (
                    s["spalling"]["world_position_error_m_max"],
                    s["crack"]["world_position_error_m_max"],
                )
                if v is not None
            ],
            default=None,
        ),
        # the largest shift the trajectory alone puts on a found defect (registration.evaluate)
        "pose_shift_max_m": max(shifts, default=None),
        "area_err": s["spalling"]["area_rel_error_median"],
        "area_bias": s["spalling"]["area_rel_error_bias"],
        "depth_err": s["spalling"]["max_depth_rel_error_median"],
        "depth_bias": s["spalling"]["max_depth_rel_error_bias"],
        "volume_err": s["spalling"]["volume_rel_error_median"],
        "volume_bias": s["spalling"]["volume_rel_error_bias"],
        "length_err": s["crack"]["length_rel_error_median"],
        "width_err_mm": float(np.median(width)) * 1e3 if width else None,
        "map_rms_mm": None if rms is None else rms * 1e3,
        "world_frame": result.alignment.source if result.alignment else None,
        "s_depth": t["depth"],
        "s_fusion": t["fusion"],
        "s_defects": t["defects"],
        "s_geometric": t["geometric"],
        # per true defect (registration.evaluate.Match), for reading a figure back to its defects
        "matches": [asdict(m) for m in ev.matches],
    }


COLUMNS = (
    ("run", "run", None, ""),
    ("config", "config", None, ""),
    ("spall_recall", "spall rec", 1, ".2f"),
    ("crack_recall", "crack rec", 1, ".2f"),
    ("false_per_10m2", "false/10m²", 1, ".2f"),
    ("steps_false_per_10m2", "steps false/10m²", 1, ".1f"),
    ("cut", "cut", 1, "d"),
    ("cut_flagged", "cut flagged", 1, "d"),
    ("whole_flagged", "whole flagged", 1, "d"),
    ("pos_map_max_m", "pos map cm", 100, ".1f"),
    ("pos_world_max_m", "pos world cm", 100, ".0f"),
    ("pose_shift_max_m", "traj shift cm", 100, ".1f"),
    ("area_err", "area", 1, ".2f"),
    ("depth_err", "depth", 1, ".2f"),
    ("depth_bias", "depth bias", 1, "+.2f"),
    ("volume_err", "vol", 1, ".2f"),
    ("length_err", "crack len", 1, ".2f"),
    ("width_err_mm", "width mm", 1, ".2f"),
    ("map_rms_mm", "map RMS mm", 1, ".1f"),
    ("s_depth", "s/f depth", 1, ".2f"),
    ("s_fusion", "fusion", 1, ".2f"),
    ("s_defects", "defects", 1, ".2f"),
    ("s_geometric", "geometric", 1, ".2f"),
)


def print_table(rows: list[dict]) -> None:
    table = Table(
        title="registration (oracle evidence: gt = ground-truth depth is the baseline; "
        "classifier's detections: plain-vote is)"
    )
    for _, title, _, _ in COLUMNS:
        table.add_column(title)
    for r in rows:
        cells = []
        for key, _, scale, fmt in COLUMNS:
            v = r.get(key)
            cells.append("–" if v is None else (str(v) if scale is None else format(v * scale, fmt)))
        table.add_row(*cells)
    Console(width=max(200, Console().width)).print(table)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ("area_err", "depth_err", "volume_err", "length_err")
    fig, ax = plt.subplots(figsize=(7, 3.5))
    names = [c for c in CONFIGS if any(r["config"] == c for r in rows)]
    for k, name in enumerate(names):
        vals = [[r[key] for r in rows if r["config"] == name and r[key] is not None] for key in keys]
        med = [np.median(v) if v else np.nan for v in vals]
        ax.bar(np.arange(len(keys)) + 0.27 * (k - (len(names) - 1) / 2), med, 0.27, label=name)
    ax.set_xticks(range(len(keys)), ["area", "max depth", "volume", "crack length"])
    ax.set_ylabel("median |relative error|")
    ax.axhline(0.06, color="k", lw=0.5, ls=":")
    ax.legend()
    ax.set_title("measurement errors per configuration (all runs)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def run_seeds(seeds: list[int], out: Path, configs: tuple[str, ...]) -> list[dict]:
    from flightlog import FlightLog
    from registration import evaluate, register
    from sim.world import BridgeWorld, WorldConfig

    rows = []
    for seed in seeds:
        world = BridgeWorld(WorldConfig.for_seed(seed))
        for kind, width in (("spalling", 2.0), ("crack", 1.4)):
            scan, _ = _scans.best_face_scan(world.defects_truth(), kind, width, 1.4)
            log_dir = out / f"seed{seed}_{kind}"
            if not (log_dir / "groundtruth.tum").is_file():
                _scans.write_scan_log(world, scan, log_dir, seed=seed)
            vio = vio_frame_log(log_dir, seed)
            truth = FlightLog.open(log_dir).defects_truth()
            for name in configs:
                try:
                    result = register(log_dir, vio, "oracle", config(name), progress=True)
                except ValueError as exc:  # a scan that gives nothing to measure: say so, go on
                    print(f"seed{seed} {kind} {name}: not registered: {exc}")
                    continue
                rows.append(row(f"seed{seed} {kind}", name, result, evaluate(result, truth), world))
    return rows


def run_log(
    log: Path, traj: Path, frame_step: int, configs: tuple[str, ...], detections: Path | None = None
) -> list[dict]:
    from flightlog import FlightLog
    from registration import evaluate, register
    from sim.world import BridgeWorld, WorldConfig

    flight = FlightLog.open(log)
    world = None
    if (log / "world.yaml").is_file():
        world = BridgeWorld(WorldConfig.from_yaml(log / "world.yaml"))
    rows = []
    for name in configs:
        evidence = "oracle" if detections is None else detections
        result = register(flight, traj, evidence, config(name, frame_step), progress=True)
        label = log.parent.name if log.name == "log" else log.name  # a demo output: OUT/log
        rows.append(row(label, name, result, evaluate(result, flight.defects_truth()), world))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--log", type=Path, help="a flown simulated log (bridgescan simulate) instead of scans")
    ap.add_argument("--traj", type=Path, help="its trajectory (VIO/SLAM, TUM)")
    ap.add_argument("--frame-step", type=int, default=1, help="use every n-th stereo pair (--log)")
    ap.add_argument("--detections", type=Path, help="the classifier's detections.jsonl for --log")
    ap.add_argument("--configs", nargs="+", default=list(ORACLE_CONFIGS), choices=CONFIGS)
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_registration"))
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(2)
    args.out.mkdir(parents=True, exist_ok=True)
    configs = tuple(args.configs)
    if args.log:
        if not args.traj:
            ap.error("--log needs --traj")
        rows = run_log(args.log, args.traj, args.frame_step, configs, args.detections)
    else:
        rows = run_seeds(args.seeds, args.out, configs)
    print_table(rows)
    (args.out / "registration_bench.json").write_text(json.dumps(rows, indent=1))
    plot(rows, args.out / "registration_bench.png")
    Console().print(
        f"rows: {args.out / 'registration_bench.json'}, plot: {args.out / 'registration_bench.png'}"
    )


if __name__ == "__main__":
    main()
