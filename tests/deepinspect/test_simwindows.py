"""The detector-window data set: its crops are exactly the windows the dense pass classifies (same
probabilities for the same frame boxes), labelled by the rule, negatives subsampled; batch shares."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from deepinspect.config import DetectConfig, SimWindowsConfig
from deepinspect.dense import to_tensor
from deepinspect.detect import Detector
from deepinspect.frame_eval import window_truth
from deepinspect.simwindows import build_window_set
from deepinspect.train import BalancedSampler
from flightlog import FlightLog

from .test_detect import _write_log, compact_model  # noqa: F401  (the module's fixture)


def _probs_of_crops(det: Detector, paths) -> np.ndarray:
    x = torch.cat([to_tensor(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)) for p in paths])
    return det.dense.crop_prob(x)


def _focal_px(log: FlightLog) -> float:
    return log.camera("cam0").intrinsics[0]


def test_windows_are_the_detectors_windows(tmp_path, compact_model):  # noqa: F811
    log_dir = _write_log(tmp_path / "log", n_frames=2)
    cfg = SimWindowsConfig(
        frame_step=1, negative_fraction=1.0, frame_scales=(1.0, 0.5), detect=DetectConfig(depth="groundtruth")
    )
    res = build_window_set([log_dir], tmp_path / "win", cfg)
    m = res.manifest
    assert (
        res.counts["windows"]
        == res.counts["positive"] + res.counts["negative_kept"] + res.counts["dropped_by_rule"]
    )
    assert {s.label for s in m.samples} == {"no_defect", "crack"} and {s.source for s in m.samples} == {
        "sim:log:0000"
    }
    # the same frame through the detector: every window it classifies is in the set with its label
    det = Detector(compact_model, DetectConfig(depth="groundtruth"))
    log = FlightLog.open(log_dir)
    t = int(log.images("cam0").t_ns[0])
    frame = det.detect(log.images("cam0").read(0), t, _focal_px(log), log.read_depth_m("cam0", t))
    truth = window_truth(log.read_labels("cam0", t), frame.boxes())
    by_box = {
        tuple(int(v) for v in s.path.stem.split("_")[-3:]): s for s in m.samples if f"_{t}_s1_" in s.path.name
    }
    keys = [(int(b[0]), int(b[1]), int(b[2])) for b in frame.boxes()]
    kept = [i for i, k in enumerate(keys) if truth[i] >= 0]
    assert len(kept) == len(by_box) and all(keys[i] in by_box for i in kept)
    assert all(by_box[keys[i]].label == ("no_defect", "crack", "spalling")[truth[i]] for i in kept)
    p_set = _probs_of_crops(det, [by_box[keys[i]].path for i in kept])
    assert np.abs(p_set - frame.probs()[kept]).max() < 1e-4
    # the half-resolution camera's windows are there too, cracks still labelled
    half = [s for s in m.samples if s.note.endswith("@0.5")]
    assert half and {s.label for s in half} == {"no_defect", "crack"}


def test_negatives_are_subsampled(tmp_path):
    log_dir = _write_log(tmp_path / "log", n_frames=2)
    full = build_window_set([log_dir], tmp_path / "a", SimWindowsConfig(frame_step=1, negative_fraction=1.0))
    part = build_window_set([log_dir], tmp_path / "b", SimWindowsConfig(frame_step=1, negative_fraction=0.2))
    n_full, n_part = full.manifest.counts(), part.manifest.counts()
    assert n_part["crack"] == n_full["crack"]
    assert 0.1 * n_full["no_defect"] < n_part["no_defect"] < 0.3 * n_full["no_defect"]


def test_class_shares_of_balanced_batches():
    labels = np.r_[np.zeros(900, int), np.ones(60, int), np.full(40, 2)]
    s = BalancedSampler(labels, 3, True, 0, shares=np.array([0.5, 0.25, 0.25]))
    got = np.bincount(labels[s.batch(20_000)], minlength=3) / 20_000
    assert np.allclose(got, [0.5, 0.25, 0.25], atol=0.02)
    equal = np.bincount(labels[BalancedSampler(labels, 3, True, 0).batch(20_000)], minlength=3) / 20_000
    assert np.allclose(equal, 1 / 3, atol=0.02)


def test_hard_negatives_are_the_negatives_the_model_flags(tmp_path, compact_model):  # noqa: F811
    log_dir = _write_log(tmp_path / "log", n_frames=1)
    detect = DetectConfig(depth="groundtruth")
    # the model's scores of the frame's plain windows, independently: the detector on the frame
    det = Detector(compact_model, detect)
    log = FlightLog.open(log_dir)
    t = int(log.images("cam0").t_ns[0])
    frame = det.detect(log.images("cam0").read(0), t, _focal_px(log), log.read_depth_m("cam0", t))
    truth = window_truth(log.read_labels("cam0", t), frame.boxes())
    score = frame.probs()[:, 1:].max(axis=1)
    min_p = float(np.median(score[truth == 0]))  # half of the plain windows are "hard" to this model
    cfg = SimWindowsConfig(
        frame_step=1,
        negative_fraction=1e-9,
        frame_scales=(1.0,),
        detect=detect,
        hard_negative_model=compact_model,
        hard_negative_min_p=min_p,
    )
    res = build_window_set([log_dir], tmp_path / "win", cfg)
    hard = [s for s in res.manifest.samples if s.note.endswith(":hard")]
    expected = {
        tuple(int(v) for v in b[:3])
        for b, y, p in zip(frame.boxes(), truth, score, strict=True)
        if y == 0 and p >= min_p
    }
    got = {tuple(int(v) for v in s.path.stem.split("_")[-3:]) for s in hard}
    assert got == expected and res.counts["hard_negative_kept"] == len(expected) > 0
    assert {s.label for s in hard} == {"no_defect"}
    assert _probs_of_crops(det, [s.path for s in hard])[:, 1:].max(axis=1).min() >= min_p - 1e-4
    # without the model no window is called hard
    plain = build_window_set(
        [log_dir], tmp_path / "plain", cfg.model_copy(update={"hard_negative_model": None})
    )
    assert plain.counts["hard_negative_kept"] == 0 and not any(
        s.note.endswith(":hard") for s in plain.manifest.samples
    )
