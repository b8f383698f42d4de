"""The depth-error study as the paper's Table 1 (rich, Markdown, JSON) and PNG plots."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from registration.depth_error.dataset import DepthErrorDataset
from registration.depth_error.measurement import RecessTrial
from registration.depth_error.study import ModelScore, StudyResult


def _rows(result: StudyResult) -> list[tuple[str, str, str, str]]:
    def row(s: ModelScore) -> tuple[str, str, str, str]:
        n = str(len(s.features)) if s.features else "-"
        cv = f"{1e3 * s.cv_mean_m:.2f} ± {1e3 * s.cv_std_m:.2f}"
        return (s.label + (" *" if s is result.chosen else ""), n, f"{1e3 * s.holdout_mae_m:.2f}", cv)

    return [row(result.raw), *(row(s) for s in result.scores)]


def _caption(result: StudyResult) -> str:
    hyper, train = result.gpr_points
    return (
        f"{result.n_points} pixels from {result.n_frames} frames; target: {result.target} error; GPR "
        f"hyperparameters fitted on {hyper} points, conditioned on {train}; gross mismatches left out: "
        f"{100 * result.gross_outlier_rate:.2f} % of measured pixels; * = chosen (lowest CV MAE)"
    )


def study_table(result: StudyResult):
    """A rich Table: MAE of the corrected depth (mm) per model, holdout and k-fold."""
    from rich.table import Table

    table = Table(title="Depth-error models: MAE of corrected depth (mm)", caption=_caption(result))
    for col, just in (
        ("model", "left"),
        ("features", "right"),
        ("holdout 70/30", "right"),
        ("k-fold CV (mean ± sd)", "right"),
    ):
        table.add_column(col, justify=just)  # type: ignore[arg-type]
    for r in _rows(result):
        table.add_row(*r)
    return table


def importance_table(result: StudyResult):
    from rich.table import Table

    unit = "px" if result.target == "disparity" else "mm"
    scale = 1.0 if result.target == "disparity" else 1e3
    table = Table(title=f"Permutation importance ({result.importance_model}): MAE increase ({unit})")
    table.add_column("feature")
    table.add_column("mean", justify="right")
    table.add_column("sd", justify="right")
    table.add_column("selected")
    for f, (m, s) in sorted(result.importance.items(), key=lambda kv: -kv[1][0]):
        table.add_row(f, f"{scale * m:.4f}", f"{scale * s:.4f}", "yes" if f in result.selected else "")
    return table


def recess_table(trials: Sequence[RecessTrial]):
    from rich.table import Table

    table = Table(title="Measurement gain: recess (spall) depth and stand-off, raw vs corrected (mm)")
    for col in (
        "distance m",
        "incidence deg",
        "true depth",
        "raw depth",
        "corrected depth",
        "true stand-off",
        "raw stand-off",
        "corrected stand-off",
    ):
        table.add_column(col, justify="right")
    for t in trials:
        table.add_row(
            f"{t.distance_m:.2f}",
            f"{t.incidence_deg:.0f}",
            f"{1e3 * t.true_depth_m:.1f}",
            f"{1e3 * t.raw.recess_depth_m:.1f}",
            f"{1e3 * t.corrected.recess_depth_m:.1f}",
            f"{1e3 * t.true_standoff_m:.0f}",
            f"{1e3 * t.raw.standoff_m:.0f}",
            f"{1e3 * t.corrected.standoff_m:.0f}",
        )
    return table


def recess_summary(trials: Sequence[RecessTrial]) -> dict[str, float]:
    """Mean absolute errors (m) of the recess depth and stand-off, raw and corrected."""

    def mae(get) -> float:
        return float(np.mean([abs(get(t)) for t in trials])) if trials else float("nan")

    return {
        "recess_depth_mae_raw_m": mae(lambda t: t.raw.recess_depth_m - t.true_depth_m),
        "recess_depth_mae_corrected_m": mae(lambda t: t.corrected.recess_depth_m - t.true_depth_m),
        "standoff_mae_raw_m": mae(lambda t: t.raw.standoff_m - t.true_standoff_m),
        "standoff_mae_corrected_m": mae(lambda t: t.corrected.standoff_m - t.true_standoff_m),
    }


def markdown_table(result: StudyResult) -> str:
    lines = ["| model | features | holdout 70/30 MAE (mm) | k-fold CV MAE (mm) |", "|---|---:|---:|---:|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in _rows(result)]
    return "\n".join(lines) + f"\n\n{_caption(result)}\n"


def result_dict(result: StudyResult, trials: Sequence[RecessTrial] = ()) -> dict:
    def score(s: ModelScore) -> dict:
        return {
            "name": s.name,
            "label": s.label,
            "features": list(s.features),
            "holdout_mae_m": s.holdout_mae_m,
            "cv_mae_m": s.cv_mae_m,
            "cv_mean_m": s.cv_mean_m,
            "fit_s": s.fit_s,
        }

    return {
        "raw": score(result.raw),
        "models": [score(s) for s in result.scores],
        "chosen": result.chosen.name,
        "importance": {f: {"mean": m, "sd": s} for f, (m, s) in result.importance.items()},
        "importance_model": result.importance_model,
        "selected_features": list(result.selected),
        "n_points": result.n_points,
        "n_frames": result.n_frames,
        "gross_outlier_rate": result.gross_outlier_rate,
        "target": result.target,
        "gpr_points": list(result.gpr_points),
        "recess": [
            {
                "distance_m": t.distance_m,
                "incidence_deg": t.incidence_deg,
                "true_depth_m": t.true_depth_m,
                "raw_depth_m": t.raw.recess_depth_m,
                "corrected_depth_m": t.corrected.recess_depth_m,
                "true_standoff_m": t.true_standoff_m,
                "raw_standoff_m": t.raw.standoff_m,
                "corrected_standoff_m": t.corrected.standoff_m,
            }
            for t in trials
        ],
        "recess_summary": recess_summary(trials) if trials else {},
    }


def write_results(result: StudyResult, out_dir: Path | str, trials: Sequence[RecessTrial] = ()) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "depth_error_table.md", out / "depth_error_study.json"]
    paths[0].write_text(markdown_table(result))
    paths[1].write_text(json.dumps(result_dict(result, trials), indent=2))
    return paths


def plot_study(
    result: StudyResult, ds: DepthErrorDataset, corrected_z_m: np.ndarray | None, path: Path | str
) -> Path:
    """MAE bars per model, and the depth error against distance before/after correction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    rows = [result.raw, *result.scores]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    y = np.arange(len(rows))
    axes[0].barh(y - 0.2, [1e3 * r.holdout_mae_m for r in rows], 0.4, label="holdout 70/30")
    axes[0].barh(
        y + 0.2,
        [1e3 * r.cv_mean_m for r in rows],
        0.4,
        xerr=[1e3 * r.cv_std_m for r in rows],
        label="k-fold CV",
    )
    axes[0].set_yticks(y, [r.label for r in rows], fontsize=7)
    axes[0].invert_yaxis()
    axes[0].set_xlabel("MAE of corrected depth (mm)")
    axes[0].legend(fontsize=7)
    z = ds.z_true_m
    bins = np.linspace(z.min(), z.max(), 12)
    mid = 0.5 * (bins[1:] + bins[:-1])

    def binned(err: np.ndarray) -> np.ndarray:
        which = np.digitize(z, bins[1:-1])
        return np.array(
            [np.mean(np.abs(err[which == i])) if np.any(which == i) else np.nan for i in range(len(mid))]
        )

    axes[1].plot(mid, 1e3 * binned(ds.depth_error_m), "o-", label="raw stereo")
    if corrected_z_m is not None:
        axes[1].plot(mid, 1e3 * binned(corrected_z_m - z), "s-", label=f"corrected ({result.chosen.label})")
    axes[1].set_xlabel("true depth (m)")
    axes[1].set_ylabel("mean |depth error| (mm)")
    axes[1].set_title("held-out frames" if corrected_z_m is not None else "all frames")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
