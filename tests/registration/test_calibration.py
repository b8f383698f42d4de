"""Stereo calibration on OpenCV's real sample chessboard set (9x6, 25 mm)."""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from flightlog import CameraCalibration
from registration.calibration import (
    CalibrationConfig,
    CalibrationError,
    Chessboard,
    DetectionConfig,
    DetectionError,
    StereoCalibrator,
    detect_board,
    expand_glob,
    opencv_sample_calibration,
    pair_images,
    write_sensor_yamls,
)
from registration.calibration.stereo_calib import drop_outlier_views
from registration.stereo import T_cam1_cam0_from

BOARD = Chessboard(9, 6, 0.025)


@pytest.fixture(scope="module")
def chessboard_dir(shared_data: Path) -> Path:
    folder = shared_data / "opencv_stereo_chessboard"
    if not folder.is_dir():
        pytest.skip(f"{folder} not present")
    return folder


@pytest.fixture(scope="module")
def pairs(chessboard_dir: Path):
    pairs, unpaired = pair_images(
        expand_glob(chessboard_dir / "left*.jpg"), expand_glob(chessboard_dir / "right*.jpg")
    )
    assert unpaired == []
    return pairs


@pytest.fixture(scope="module")
def detected(pairs):
    return StereoCalibrator(BOARD).detect(pairs)


@pytest.fixture(scope="module")
def result(detected):
    return StereoCalibrator(BOARD).calibrate_views(copy.deepcopy(detected))


def test_pairs_by_number(pairs):
    assert len(pairs) == 13
    assert all(p.left.name.removeprefix("left") == p.right.name.removeprefix("right") for p in pairs)


def test_real_set_reaches_subpixel_rms(result):
    assert result.n_stereo_views >= 11
    assert result.rms_px < 0.5
    assert result.mono[0].rms_px < 0.5 and result.mono[1].rms_px < 0.5
    assert result.epipolar_error_px < 0.5
    assert result.rectified_row_error_px[0] < 0.3
    # The rig: about 83 mm baseline along +x, nearly parallel cameras.
    assert 0.075 < result.baseline_m < 0.09
    assert result.t_cam1_cam0_m[0] < 0
    angle_rad = np.arccos(np.clip((np.trace(result.R_cam1_cam0) - 1) / 2, -1, 1))
    assert angle_rad < np.deg2rad(3)


def test_not_worse_than_opencv_sample(pairs, result):
    sample = opencv_sample_calibration(pairs, BOARD)
    assert sample.n_pairs == 13
    assert result.rms_px <= sample.rms_px
    assert result.epipolar_error_px <= sample.epipolar_error_px
    # Both describe the same rig.
    assert abs(result.baseline_m - np.linalg.norm(sample.t_cam1_cam0_m)) < 0.003


def test_sensor_yaml_round_trip(result, tmp_path):
    R_body_cam0 = cv2.Rodrigues(np.array([0.1, -0.2, 0.05]))[0]
    T_body_cam0 = np.eye(4)
    T_body_cam0[:3, :3] = R_body_cam0
    T_body_cam0[:3, 3] = [0.02, -0.06, 0.01]
    p0, p1 = write_sensor_yamls(result, tmp_path, T_body_cam0, rate_hz=15.0)
    assert p0 == tmp_path / "cam0" / "sensor.yaml" and p1 == tmp_path / "cam1" / "sensor.yaml"
    cam0, cam1 = CameraCalibration.from_yaml(p0), CameraCalibration.from_yaml(p1)
    np.testing.assert_allclose(cam0.T_body_cam, T_body_cam0, atol=1e-12)
    np.testing.assert_allclose(T_cam1_cam0_from(cam0, cam1), result.T_cam1_cam0, atol=1e-9)
    assert cam0.resolution == (640, 480) and cam0.rate_hz == 15.0
    np.testing.assert_allclose(cam0.K, result.K[0])
    np.testing.assert_allclose(cam1.dist, result.dist[1][:4])


def test_corner_order_follows_the_board(chessboard_dir):
    """Turning the image by 180 degrees must not change which physical corner comes first,
    and both detectors must agree on the order."""
    img = cv2.imread(str(chessboard_dir / "left01.jpg"), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    sb = detect_board(img, BOARD, DetectionConfig(method="sb"))
    classic = detect_board(img, BOARD, DetectionConfig(method="classic"))
    assert np.max(np.abs(sb.corners_px - classic.corners_px)) < 1.0
    turned = detect_board(cv2.rotate(img, cv2.ROTATE_180), BOARD, DetectionConfig(method="classic"))
    back = np.array([w - 1, h - 1], np.float32) - turned.corners_px
    assert np.max(np.abs(back - classic.corners_px)) < 1.0
    mirrored = detect_board(cv2.flip(img, 1), BOARD, DetectionConfig(method="classic"))
    grid = mirrored.corners_px.reshape(BOARD.rows, BOARD.cols, 2)
    first, last_in_row = grid[0, 0], grid[0, -1]
    # Handedness is kept: along a row the board's x still runs clockwise of its y.
    a, b = last_in_row - first, grid[-1, 0] - first
    assert a[0] * b[1] - a[1] * b[0] > 0


def test_corrupt_and_boardless_images_are_skipped(chessboard_dir, tmp_path, caplog):
    for p in sorted(chessboard_dir.glob("*.jpg")):
        if p.stem[-2:] in {"01", "02", "03", "04", "05", "06", "07", "08"}:
            shutil.copy(p, tmp_path / p.name)
    data = (tmp_path / "left03.jpg").read_bytes()
    (tmp_path / "left03.jpg").write_bytes(data[:200])  # truncated: not decodable
    img = cv2.imread(str(tmp_path / "right05.jpg"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(tmp_path / "right05.jpg"), cv2.GaussianBlur(img, (0, 0), 12))  # no board visible
    img = cv2.imread(str(tmp_path / "left07.jpg"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(tmp_path / "left07.jpg"), cv2.resize(img, (320, 240)))  # another camera's size
    pairs, _ = pair_images(expand_glob(tmp_path / "left*.jpg"), expand_glob(tmp_path / "right*.jpg"))
    cfg = CalibrationConfig(min_views=4)
    with caplog.at_level("WARNING"):
        res = StereoCalibrator(BOARD, cfg).calibrate(pairs)
    text = "\n".join(res.messages)
    assert "left03.jpg: image unreadable or corrupt; skipped" in text
    assert "right05.jpg: no complete 9x6 chessboard found; skipped" in text
    assert "left07.jpg: image size (320, 240) differs from (640, 480); skipped" in text
    assert "left03.jpg" in caplog.text and "right05.jpg" in caplog.text
    used = {v.pair.left.name for v in res.views if v.used_in_stereo}
    assert not used & {"left03.jpg", "left05.jpg", "left07.jpg"}
    assert len(used) >= 4
    assert res.rms_px < 0.5
    # left05 alone still helps the left intrinsics.
    assert next(v for v in res.views if v.pair.left.name == "left05.jpg").mono_rms_px[0] is not None


def test_bad_view_is_dropped_as_outlier(detected):
    views = copy.deepcopy(detected)
    rng = np.random.default_rng(3)
    bad = views[4].right
    bad.corners_px = bad.corners_px + rng.normal(0, 2.0, bad.corners_px.shape).astype(np.float32)
    res = StereoCalibrator(BOARD).calibrate_views(views)
    assert not res.views[4].used_in_stereo
    assert any("right05.jpg: right view dropped" in m for m in res.messages)
    assert res.rms_px < 0.5


def test_drop_outlier_views_stops_at_floor():
    errors = {0: 0.2, 1: 0.21, 2: 0.19, 3: 0.22, 4: 0.2, 5: 0.21, 6: 0.2, 7: 2.0, 8: 0.45}
    dropped = []

    def fit(idx):
        return np.array([errors[i] for i in idx])

    kept, errs = drop_outlier_views(list(errors), fit, CalibrationConfig(), lambda i, e, t: dropped.append(i))
    assert dropped == [7]  # 0.45 px is above the robust threshold but below the 0.5 px floor
    assert 8 in kept and len(errs) == len(kept)


def test_too_few_views_is_an_error(detected):
    with pytest.raises(CalibrationError, match="need 3"):
        StereoCalibrator(BOARD).calibrate_views(copy.deepcopy(detected[:2]))


def test_missing_file_is_a_detection_failure(tmp_path):
    from registration.calibration import detect_board_in_file

    with pytest.raises(DetectionError, match="not found"):
        detect_board_in_file(tmp_path / "nope.png", BOARD)


def test_board_parse():
    assert Chessboard.parse("9x6", 0.025).pattern_size == (9, 6)
    with pytest.raises(ValueError, match="COLSxROWS"):
        Chessboard.parse("9-6", 0.025)
    with pytest.raises(ValueError, match="positive"):
        Chessboard.parse("9x6", -1)


def test_pairing_reports_unpaired(tmp_path):
    for name in ("l1.png", "l2.png", "l3.png", "r1.png", "r3.png"):
        (tmp_path / name).write_bytes(b"")
    pairs, unpaired = pair_images(sorted(tmp_path.glob("l*.png")), sorted(tmp_path.glob("r*.png")))
    assert [p.left.name for p in pairs] == ["l1.png", "l3.png"]
    assert len(unpaired) == 1 and "l2.png" in unpaired[0]
