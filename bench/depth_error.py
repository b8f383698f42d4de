"""Benchmark: the learned stereo depth-error model (the sidewalk paper's Table 1 for our rig).

    python bench/depth_error.py [--frames 40] [--scale 1.0] [--out bench_out/depth_error] [--quick]

Renders the synthetic calibration sweep (flat target at 1.5-6 m, 0-60 deg, several
exposures and temperatures), measures it with SGBM, and compares every model against the
raw stereo depth (the baseline, same frames, same run): MAE of corrected depth on a 70/30
holdout and in 10-fold CV (by frame), a feature-set ablation (the paper's features alone),
the full-image correction of held-out frames, and the recess (spall) measurement.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

# bench/registration.py would shadow the registration package when run as `python bench/...`.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from registration.depth_error import (  # noqa: E402
    DepthErrorConfig,
    DepthErrorModel,
    FlatTargetSweep,
    ModelConfig,
    RigConfig,
    StudyConfig,
    TargetPose,
    build_dataset,
    flat_target_frames,
    recess_trials,
    run_study,
)
from registration.depth_error.dataset import EstimatorCache  # noqa: E402
from registration.depth_error.report import (  # noqa: E402
    importance_table,
    plot_study,
    recess_summary,
    recess_table,
    study_table,
    write_results,
)
from registration.depth_error.study import fit_model, holdout_split  # noqa: E402

PAPER_FEATURES = (
    "depth_m",
    "disparity_px",
    "incidence_rad",
    "u_norm",
    "v_norm",
    "radius_norm",
    "texture",
    "intensity",
    "confidence",
)


def _full_image_gain(frames, ds, cfg, model_name, features, console) -> tuple[float, float, float, float]:
    """Correct whole depth maps of the held-out frames; (raw MAE, corrected MAE, raw |bias|, corrected |bias|)
    in m, bias = mean error over 15x15-pixel patches (what averaging measurements see)."""
    train, _ = holdout_split(ds, cfg.study.holdout_test_fraction, cfg.study.seed)
    train_ids = {ds.frame_ids[g] for g in np.unique(ds.groups[train])}
    model = DepthErrorModel.fit(ds.subset(train), model_name, features, cfg)
    est = EstimatorCache(cfg)
    raw_e, cor_e, raw_b, cor_b = [], [], [], []
    for f in frames:
        if f.frame_id in train_ids:
            continue
        raw = est.get(f.cam0, f.cam1).compute(f.left, f.right).on_left_image()
        cor = model.correct(raw, f.left, f.cam0, f.scalars)
        gt = f.depth_true_m
        ok = (gt > 0) & raw.valid & cor.valid
        ok &= np.abs(raw.depth_m - gt) < 0.1 * np.where(gt > 0, gt, 1)  # gross mismatches out of both
        ok &= gt <= cfg.sampling.max_depth_m
        raw_e.append(np.abs(raw.depth_m[ok] - gt[ok]))
        cor_e.append(np.abs(cor.depth_m[ok] - gt[ok]))
        h, w = gt.shape
        for y in range(0, h - 15, 15):
            for x in range(0, w - 15, 15):
                sel = ok[y : y + 15, x : x + 15]
                if sel.mean() > 0.8:
                    g = gt[y : y + 15, x : x + 15][sel]
                    raw_b.append(abs(np.mean(raw.depth_m[y : y + 15, x : x + 15][sel] - g)))
                    cor_b.append(abs(np.mean(cor.depth_m[y : y + 15, x : x + 15][sel] - g)))
    return (
        float(np.mean(np.concatenate(raw_e))),
        float(np.mean(np.concatenate(cor_e))),
        float(np.mean(raw_b)),
        float(np.mean(cor_b)),
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("bench_out/depth_error"))
    ap.add_argument("--quick", action="store_true", help="half-size images, 20 frames, small GPRs")
    args = ap.parse_args()
    console = Console(width=160)
    n_frames, scale = (20, 0.5) if args.quick else (args.frames, args.scale)
    cfg = DepthErrorConfig()
    if args.quick:
        cfg = cfg.model_copy(
            update={
                "min_depth_m": 0.8,
                "model": ModelConfig(gpr_hyper_points=300, gpr_train_points=1200),
                "study": StudyConfig(refit_gpr_hyperparameters_in_cv=False),
            }
        )
    sweep = FlatTargetSweep(
        n_frames=n_frames,
        seed=args.seed,
        rig=RigConfig(scale=scale),
        supersample=1 if args.quick else 2,
        distance_m=(1.2, 4.0) if args.quick else (1.5, 6.0),
    )

    t0 = time.perf_counter()
    frames = flat_target_frames(sweep)
    t_render = time.perf_counter() - t0
    t0 = time.perf_counter()
    ds = build_dataset(frames, cfg)
    t_data = time.perf_counter() - t0
    console.print(
        f"{len(frames)} frames {frames[0].left.shape[1]}x{frames[0].left.shape[0]} rendered in "
        f"{t_render:.0f} s, {len(ds)} pixels sampled in {t_data:.0f} s"
    )

    t0 = time.perf_counter()

    def note(msg: str) -> None:
        console.print(f"  [{time.perf_counter() - t0:5.0f} s] {msg}")

    result = run_study(ds, cfg, progress=note)
    console.print(study_table(result))
    console.print(importance_table(result))

    # Ablation: the paper's features only (no disparity phase or slope, no temperature).
    paper = tuple(f for f in PAPER_FEATURES if f in ds.feature_names)
    ablation = Table(title="Feature-set ablation: MAE of corrected depth (mm), holdout / 10-fold CV")
    for col in ("model", "paper features", "all features"):
        ablation.add_column(col, justify="right")
    holdout = holdout_split(ds, cfg.study.holdout_test_fraction, cfg.study.seed)
    from registration.depth_error.study import corrected_mae_m

    for name in ("linear", "gpr_matern52"):
        cells = []
        for feats in (paper, ds.feature_names):
            model = fit_model(ds, holdout[0], name, feats, cfg)
            cells.append(f"{1e3 * corrected_mae_m(model, ds, holdout[1], feats, cfg):.2f}")
        ablation.add_row(name, *cells)
    console.print(ablation)

    chosen = result.chosen
    base = chosen.name.removesuffix("_selected")
    raw_mae, cor_mae, raw_bias, cor_bias = _full_image_gain(frames, ds, cfg, base, chosen.features, console)
    gain = Table(title=f"Whole held-out depth maps corrected with {chosen.label} (mm)")
    for col in ("", "raw stereo (baseline)", "corrected", "ratio"):
        gain.add_column(col, justify="right")
    gain.add_row("per-pixel MAE", f"{1e3 * raw_mae:.2f}", f"{1e3 * cor_mae:.2f}", f"{cor_mae / raw_mae:.2f}")
    gain.add_row(
        "15x15 patch |mean error|",
        f"{1e3 * raw_bias:.2f}",
        f"{1e3 * cor_bias:.2f}",
        f"{cor_bias / raw_bias:.2f}",
    )
    console.print(gain)

    model = DepthErrorModel.fit(ds, base, chosen.features, cfg)
    poses = [
        TargetPose(d, np.deg2rad(a), 0.7 * i)
        for i, (d, a) in enumerate([(1.5, 10), (2.0, 25), (2.5, 5), (3.0, 35), (3.5, 15), (4.0, 30)])
    ]
    trials = recess_trials(model, sweep, poses, recess_m=(0.4, 0.3, 0.05))
    console.print(recess_table(trials))
    s = recess_summary(trials)
    console.print(
        f"recess depth MAE: raw {1e3 * s['recess_depth_mae_raw_m']:.1f} mm, corrected "
        f"{1e3 * s['recess_depth_mae_corrected_m']:.1f} mm; stand-off MAE: raw "
        f"{1e3 * s['standoff_mae_raw_m']:.1f} mm, corrected {1e3 * s['standoff_mae_corrected_m']:.1f} mm"
    )

    write_results(result, args.out, trials)
    train, test = holdout
    held = fit_model(ds, train, base, chosen.features, cfg)
    z = ds.corrected_depth_m(held.predict(ds.columns(chosen.features)[test]), cfg.model.target, test)
    plot_study(result, ds.subset(test), z, args.out / "depth_error_study.png")
    console.print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
