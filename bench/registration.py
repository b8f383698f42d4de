"""Registration benchmark: the issue's figures on seeded simulated face scans.

    python bench/registration.py --seeds 0 1 --out /tmp/bench_reg

For each seed and each configuration (ground-truth depth, the oracle's upper bound; stereo depth,
the real path) it prints recall, false regions per 10 m^2, position / area / depth / volume errors,
map accuracy (RMS distance of map vertices to the world's true mesh) and seconds per frame for
depth, fusion and defect registration. The ground-truth-depth row is the baseline of the same run.
"""

from __future__ import annotations

import argparse
import sys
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
FaceScan, write_scan_log = _scans.FaceScan, _scans.write_scan_log


def map_rms_m(result, world) -> float:
    """RMS distance of the map's vertices to the simulated world's mesh."""
    from flightlog import import_open3d

    o3d = import_open3d()
    d = world.scene.compute_distance(
        o3d.core.Tensor(result.surface.vertices_world.astype(np.float32))
    ).numpy()
    return float(np.sqrt(np.mean(d**2)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_registration"))
    args = ap.parse_args()
    import torch

    torch.set_num_threads(2)
    from flightlog import FlightLog
    from registration import RegistrationConfig, evaluate, register
    from sim.world import BridgeWorld, WorldConfig

    table = Table(title="registration on simulated face scans")
    for col in (
        "seed",
        "depth",
        "spall recall",
        "crack recall",
        "false/10m²",
        "pos err max cm",
        "area err med",
        "depth err med",
        "vol err med",
        "map RMS mm",
        "s/frame depth",
        "fusion",
        "defects",
    ):
        table.add_column(col)
    for seed in args.seeds:
        world = BridgeWorld(WorldConfig.for_seed(seed))
        truth = world.defects_truth()
        spalls = [
            d
            for d in truth.defects
            if d.kind == "spalling" and d.extent_m >= 0.05 and abs(d.normal_world[2]) < 0.5
        ]
        target = max(spalls, key=lambda d: d.extent_m)
        scan = FaceScan(
            tuple(np.asarray(target.centroid_world) + 0.001 * np.asarray(target.normal_world)),
            tuple(target.normal_world),
            1.4,
            1.4,
        )
        log_dir = args.out / f"seed{seed}"
        if not (log_dir / "groundtruth.tum").is_file():
            write_scan_log(world, scan, log_dir, seed=seed)
        tum = log_dir / "groundtruth.tum"
        for source in ("groundtruth", "stereo"):
            cfg = RegistrationConfig()
            cfg.depth.source = source
            cfg.measure.spall_extent = "votes" if source == "groundtruth" else "depression"
            res = register(log_dir, tum, "oracle", cfg)
            s = evaluate(res, FlightLog.open(log_dir).defects_truth()).summary
            try:
                rms = f"{map_rms_m(res, world) * 1e3:.1f}"
            except Exception:
                rms = "n/a"
            t = res.times.per_frame()

            def f(v, scale=1.0, fmt=".2f"):
                return "–" if v is None else format(v * scale, fmt)

            table.add_row(
                str(seed),
                source,
                f(s["spalling"]["recall"]),
                f(s["crack"]["recall"]),
                f(s["false_per_10m2"]),
                f(s["spalling"]["position_error_m_max"], 100, ".1f"),
                f(s["spalling"]["area_rel_error_median"]),
                f(s["spalling"]["max_depth_rel_error_median"]),
                f(s["spalling"]["volume_rel_error_median"]),
                rms,
                f(t["depth"]),
                f(t["fusion"]),
                f(t["defects"]),
            )
    Console().print(table)


if __name__ == "__main__":
    main()
