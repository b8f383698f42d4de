"""Detection over a flight log: distance-dependent windows, JSON lines out, overlays, the default model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from deepinspect.checkpoint import DEFAULT_MODEL, ModelInfo, load_model, save_model
from deepinspect.compact import CompactNet
from deepinspect.config import DetectConfig
from deepinspect.detect import Detector, detect_log
from deepinspect.detections import read_detections
from flightlog import CameraCalibration, FlightLogWriter, ImuCalibration

W, H, F_PX = 320, 240, 200.0


def _camera(x_m: float) -> CameraCalibration:
    T = np.eye(4)
    T[0, 3] = x_m
    return CameraCalibration(T_body_cam=T, resolution=(W, H), intrinsics=(F_PX, F_PX, W / 2, H / 2))


def _write_log(root, n_frames=3, depth_left_m=1.0, depth_right_m=2.0):
    rng = np.random.default_rng(0)
    cams = {"cam0": _camera(0.0), "cam1": _camera(0.11)}
    with FlightLogWriter(root, cams, ImuCalibration()) as w:
        for k in range(n_frames):
            t = 1_000_000_000 + k * 50_000_000
            img = cv2.GaussianBlur(rng.integers(90, 170, (H, W), dtype=np.uint8), (0, 0), 1.5)
            cv2.line(img, (20, 60 + 10 * k), (300, 180), 25, 3)
            labels = np.zeros((H, W), np.uint8)
            cv2.line(labels, (20, 60 + 10 * k), (300, 180), 1, 3)
            depth = np.full((H, W), depth_left_m, np.float32)
            depth[:, W // 2 :] = depth_right_m
            w.write_imu(t, np.zeros(3), np.array([0, 0, 9.81]))
            w.write_frame(t, {"cam0": img, "cam1": img}, depth_m={"cam0": depth}, labels={"cam0": labels})
    return root


@pytest.fixture(scope="module")
def compact_model(tmp_path_factory):
    torch.manual_seed(0)
    net = CompactNet().eval()
    path = tmp_path_factory.mktemp("model") / "compact.pt"
    save_model(
        path,
        net,
        ModelInfo(
            "compact", ("no_defect", "crack", "spalling"), 64, thresholds={"crack": 0.3, "spalling": 0.3}
        ),
        half=False,
    )
    return path


def test_window_size_follows_depth(tmp_path, compact_model):
    log = _write_log(tmp_path / "log")
    out = tmp_path / "det.jsonl"
    summary = detect_log(log, out, compact_model, DetectConfig(depth="groundtruth"), overlay=tmp_path / "ov")
    frames = read_detections(out)
    assert summary.frames == len(frames) == 3 and summary.depth_mode == "groundtruth"
    f = frames[0]
    assert f.classes == ["no_defect", "crack", "spalling"] and f.camera == "cam0"
    boxes = f.boxes()
    left = boxes[boxes[:, 0] + boxes[:, 2] / 2 < W / 2 - 20]
    right = boxes[boxes[:, 0] + boxes[:, 2] / 2 > W / 2 + 20]
    # 0.25 m at 1 m is 50 px, at 2 m 25 px (within one scale band, a factor 1.25)
    assert 50 / 1.13 <= np.median(left[:, 2]) <= 50 * 1.13
    assert 25 / 1.13 <= np.median(right[:, 2]) <= 25 * 1.13
    assert np.all(boxes[:, 0] >= 0) and np.all(boxes[:, 0] + boxes[:, 2] <= W)
    p = f.probs()
    assert np.allclose(p.sum(1), 1.0, atol=1e-4)
    assert len(list((tmp_path / "ov").glob("*.png"))) == 3


def test_standoff_without_depth_and_video_overlay(tmp_path, compact_model):
    log = _write_log(tmp_path / "log", n_frames=2)
    out = tmp_path / "det.jsonl"
    s = detect_log(
        log, out, compact_model, DetectConfig(depth="standoff", standoff_m=1.0), tmp_path / "ov.mp4"
    )
    frames = read_detections(out)
    assert s.depth_mode == "standoff" and len(frames) == 2
    assert frames[0].window_px == 50
    assert (tmp_path / "ov.mp4").stat().st_size > 1000


def test_stereo_depth_gives_the_right_window(tmp_path):
    """cam1 sees the textured plane shifted by the disparity of 1.5 m; SGBM recovers it."""
    rng = np.random.default_rng(1)
    tex = cv2.GaussianBlur(rng.integers(0, 255, (H, W + 40), dtype=np.uint8), (0, 0), 1.2)
    disp = round(F_PX * 0.11 / 1.5)  # 15 px
    left, right = tex[:, 20 : 20 + W], tex[:, 20 + disp : 20 + disp + W]
    cams = {"cam0": _camera(0.0), "cam1": _camera(0.11)}
    with FlightLogWriter(tmp_path / "log", cams, ImuCalibration()) as w:
        w.write_imu(1, np.zeros(3), np.zeros(3))
        w.write_frame(1000, {"cam0": left, "cam1": right})
    from deepinspect.depth import depth_source
    from flightlog import FlightLog

    mode, depth_of = depth_source(FlightLog.open(tmp_path / "log"), "auto")
    d = depth_of(1000, left)
    assert mode == "stereo"
    valid = d[40:-40, 120:-40]
    valid = valid[valid > 0]
    assert valid.size > 1000 and abs(np.median(valid) - 1.5) < 0.1


def test_default_model_is_shipped_and_used_when_no_path_is_given(caplog):
    assert DEFAULT_MODEL.is_file() and DEFAULT_MODEL.stat().st_size < 5_000_000
    with caplog.at_level("INFO", logger="deepinspect"):
        det = Detector(None)
    assert "shipped default" in caplog.text
    assert det.info.arch == "compact" and det.info.metrics["test"]["accuracy"] > 0.6  # CSSC, by photo
    # on a simulated world it was not trained on, most plain concrete (and background) stays plain
    held_out = det.info.metrics["held_out_sim_windows"]["per_class"]
    assert held_out["no_defect"]["recall"] > 0.8 and held_out["spalling"]["recall"] > 0.4
    _model, info = load_model(None)
    assert info.path == DEFAULT_MODEL


def test_recorded_metrics_are_added_to_a_model_file_and_weights_kept(tmp_path, compact_model):
    import shutil

    from deepinspect.checkpoint import ModelFileError, record_metrics

    path = tmp_path / "copy.pt"
    shutil.copy(compact_model, path)
    record_metrics(path, "held_out", {"models": [{"model": "a", "cssc_test": {"accuracy": 0.5}}]})
    model, info = load_model(path)
    ref, _ = load_model(compact_model)
    assert info.metrics["held_out"]["models"][0]["cssc_test"]["accuracy"] == 0.5
    sd, sd_ref = model.state_dict(), ref.state_dict()
    assert sd.keys() == sd_ref.keys() and all(torch.equal(sd[k], sd_ref[k]) for k in sd)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match=r"bad\.pt"):
        record_metrics(bad, "x", {})


def test_bad_model_file_is_a_clear_error(tmp_path):
    from deepinspect.checkpoint import ModelFileError

    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match=r"bad\.pt"):
        load_model(bad)
    with pytest.raises(ModelFileError, match="not found"):
        load_model(tmp_path / "missing.pt")
