"""`bridgescan calibrate stereo` end to end on the real chessboard set."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from bridgescan.cli import app
from flightlog import CameraCalibration


@pytest.fixture(scope="module")
def chessboard_dir(shared_data: Path) -> Path:
    folder = shared_data / "opencv_stereo_chessboard"
    if not folder.is_dir():
        pytest.skip(f"{folder} not present")
    return folder


def test_calibrate_stereo_command(chessboard_dir, tmp_path):
    out = tmp_path / "calib"
    res = CliRunner().invoke(
        app,
        [
            "calibrate",
            "stereo",
            str(chessboard_dir / "left*.jpg"),
            str(chessboard_dir / "right*.jpg"),
            "--board",
            "9x6",
            "--square",
            "0.025",
            "--out",
            str(out),
            "--detector",
            "classic",
            "--compare-sample",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "OpenCV stereo_calib procedure" in res.output
    cam0 = CameraCalibration.from_yaml(out / "cam0" / "sensor.yaml")
    cam1 = CameraCalibration.from_yaml(out / "cam1" / "sensor.yaml")
    assert cam0.resolution == cam1.resolution == (640, 480)
    report = yaml.safe_load((out / "calibration_report.yaml").read_text())
    assert report["rms_stereo_px"] < 0.5
    assert len(report["views"]) == 13
    assert (out / "view_errors.png").stat().st_size > 0
    assert (out / "rectified_check.png").stat().st_size > 0


def test_calibrate_stereo_bad_arguments(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["calibrate", "stereo", str(tmp_path / "l*.png"), str(tmp_path / "r*.png")])
    assert res.exit_code == 1
    assert "no images match" in res.output
    res = runner.invoke(app, ["calibrate", "stereo", "a", "b", "--board", "nine"])
    assert res.exit_code == 1
    assert "COLSxROWS" in res.output


def test_calibrate_depth_error_command(tmp_path):
    """The depth-error study end to end on a small synthetic sweep."""
    from registration.depth_error import DepthErrorModel

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        "model: {models: [linear, gpr_matern52], gpr_hyper_points: 100, gpr_train_points: 300}\n"
        "study: {cv_folds: 4, refit_gpr_hyperparameters_in_cv: false, feature_selection: false}\n"
        "sampling: {points_per_frame: 150}\n"
    )
    out = tmp_path / "de"
    res = CliRunner().invoke(
        app,
        [
            "calibrate",
            "depth-error",
            "--frames",
            "8",
            "--scale",
            "0.5",
            "--config",
            str(cfg),
            "--no-recess",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "MAE of corrected depth" in res.output
    model = DepthErrorModel.load(out / "depth_error_model.joblib")
    assert model.config.study.cv_folds == 4 and model.info["n_frames"] == 8
    for name in (
        "depth_error_table.md",
        "depth_error_study.json",
        "depth_error_study.png",
        "depth_error_dataset.npz",
    ):
        assert (out / name).stat().st_size > 0
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: {models: [nonsense]}\n")
    res = CliRunner().invoke(app, ["calibrate", "depth-error", "--config", str(bad), "--out", str(out)])
    assert res.exit_code == 1 and "nonsense" in res.output
