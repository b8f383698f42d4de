"""Detections JSON lines, thresholds, the multi-view vote and the distance-dependent window."""

from __future__ import annotations

import json

import numpy as np
import pytest

from deepinspect.config import DetectConfig
from deepinspect.detections import DetectionsError, DetectionsWriter, FrameDetections, Window, read_detections
from deepinspect.metrics import calibrate_thresholds, decide
from deepinspect.scale import fill_depth, scale_bands, window_px_at
from deepinspect.vote import MultiViewVote, image_vote, label_map

CLASSES = ("no_defect", "crack", "spalling")


def _frame(t, windows):
    return FrameDetections(t, "cam0", 64, 16, list(CLASSES), [Window(*w) for w in windows])


def test_jsonl_roundtrip_matches_the_interface(tmp_path):
    path = tmp_path / "det.jsonl"
    frames = [_frame(10, [(0, 0, 64, 64, [0.7, 0.2, 0.1]), (16, 0, 64, 64, [0.1, 0.8, 0.1])]), _frame(20, [])]
    with DetectionsWriter(path) as w:
        for f in frames:
            w.write(f)
    first = json.loads(path.read_text().splitlines()[0])
    assert set(first) == {"t_ns", "camera", "window_px", "stride_px", "classes", "windows"}
    assert set(first["windows"][0]) == {"x", "y", "w", "h", "p"}
    back = read_detections(path)
    assert [f.t_ns for f in back] == [10, 20]
    assert np.allclose(back[0].probs(), frames[0].probs())
    assert back[0].boxes().tolist() == [[0, 0, 64, 64], [16, 0, 64, 64]]


def test_cut_last_line_is_skipped_other_errors_name_the_line(tmp_path):
    path = tmp_path / "det.jsonl"
    good = _frame(10, [(0, 0, 64, 64, [0.7, 0.2, 0.1])]).to_json()
    path.write_text(good + "\n" + good[:25])  # a writer killed mid-line
    assert len(read_detections(path)) == 1
    path.write_text(good + "\n" + good.replace('"p":[0.7,0.2,0.1]', '"p":[0.7,0.2]') + "\n")
    with pytest.raises(DetectionsError, match=r"det\.jsonl: line 2: window 0: 'p' must have 3"):
        read_detections(path)
    path.write_text(good.replace('"t_ns":10', '"t_ns":"ten"') + "\n")
    with pytest.raises(DetectionsError, match="line 1: field 't_ns'"):
        read_detections(path)


def test_thresholds_decide_per_class():
    p = np.array([[0.5, 0.35, 0.15], [0.2, 0.25, 0.55], [0.6, 0.1, 0.3], [0.1, 0.45, 0.45]])
    assert decide(p, CLASSES, None).tolist() == [0, 2, 0, 1]
    assert decide(p, CLASSES, {"crack": 0.3, "spalling": 0.6}).tolist() == [1, 0, 0, 1]
    assert decide(p, CLASSES, {"crack": 0.9, "spalling": 0.3}).tolist() == [0, 2, 2, 2]


def test_calibrated_threshold_removes_confident_false_positives():
    rng = np.random.default_rng(0)
    y = np.repeat([0, 1, 2], 200)
    p = np.zeros((600, 3))
    pc = np.where(rng.random(600) < 0.3, rng.uniform(0.38, 0.55, 600), 0.1)  # 30 % shadows, crack-like
    p[y == 0] = np.stack([(1 - pc) * 0.7, pc, (1 - pc) * 0.3], 1)[y == 0]
    pc = rng.uniform(0.5, 0.95, 600)
    p[y == 1] = np.stack([(1 - pc) * 0.7, pc, (1 - pc) * 0.3], 1)[y == 1]
    ps = rng.uniform(0.5, 1.0, 600)
    p[y == 2] = np.stack([(1 - ps) * 0.5, (1 - ps) * 0.5, ps], 1)[y == 2]
    thr = calibrate_thresholds(p, y, CLASSES)

    def crack_f1(pred):
        tp = ((pred == 1) & (y == 1)).sum()
        return 2 * tp / ((pred == 1).sum() + (y == 1).sum())

    calibrated, argmax = decide(p, CLASSES, thr), decide(p, CLASSES, None)
    assert ((calibrated == 1) & (y == 0)).sum() < 0.5 * ((argmax == 1) & (y == 0)).sum()
    assert crack_f1(calibrated) > crack_f1(argmax)
    assert 0.45 <= thr["crack"] <= 0.6


def test_multi_view_vote_averages_views():
    v = MultiViewVote(CLASSES)
    v.add("cell7", [0.6, 0.3, 0.1])  # one view fooled by a shadow ...
    v.add("cell7", [0.2, 0.7, 0.1])
    v.add("cell7", [0.1, 0.8, 0.1])  # ... the others see the crack
    v.add("cell9", [0.4, 0.5, 0.1], weight=0.0)  # zero weight: ignored
    v.add("cell8", [0.9, 0.05, 0.05])
    assert np.allclose(v.mean("cell7"), [0.3, 0.6, 0.1]) and v.views("cell7") == 3
    assert v.decisions() == {"cell7": "crack", "cell8": "no_defect"}
    assert v.decisions({"crack": 0.65, "spalling": 0.5}) == {"cell7": "no_defect", "cell8": "no_defect"}
    with pytest.raises(ValueError, match="cell1"):
        v.add("cell1", [np.nan, 0.5, 0.5])


def test_image_vote_per_cell():
    f = _frame(1, [(0, 0, 32, 32, [0.2, 0.8, 0.0]), (16, 0, 32, 32, [0.8, 0.2, 0.0])])
    mean = image_vote(f, (40, 64), cell_px=8)
    assert mean.shape == (5, 8, 3)
    assert np.allclose(mean[0, 0], [0.2, 0.8, 0.0])  # covered by the first window only
    assert np.allclose(mean[0, 2], [0.5, 0.5, 0.0])  # both
    assert np.isnan(mean[4, 7]).all()
    ids = label_map(mean, CLASSES, None)
    assert ids[0, 0] == 1 and ids[0, 3] == 0 and ids[4, 7] == -1


def test_window_covers_fixed_size_at_each_depth():
    assert window_px_at(2.0, 458.0, 0.25) == pytest.approx(57.25)
    depth = np.full((120, 200), 2.0, np.float32)
    depth[:, 100:] = 4.0  # the right half twice as far
    bands = scale_bands(depth, 458.0, 64, DetectConfig(window_m=0.25))
    assert len(bands) == 2
    near, far = bands
    assert near.mask[:, :90].all() and far.mask[:, 110:].all()
    assert near.scale * 57.25 == pytest.approx(64, rel=0.12)  # a band step is 1.25
    assert far.scale == pytest.approx(near.scale * 2, rel=0.3)


def test_unknown_depth_falls_back():
    d = np.zeros((40, 60), np.float32)
    assert np.all(fill_depth(d, (40, 60), 3.0) == 3.0)
    d[:20] = 2.0
    d[20:] = np.nan
    assert np.allclose(fill_depth(d, (40, 60), 3.0), 2.0)
    with pytest.raises(ValueError, match="does not match"):
        fill_depth(np.ones((5, 5)), (40, 60), 3.0)
