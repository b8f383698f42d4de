"""The CSSC paper's sub-image rule and the annotation loaders."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from deepinspect.build import build_subimages, cut_image, rule_label
from deepinspect.config import BuildConfig
from deepinspect.labels import LabelledImage, coco, labelme, png_masks, rle_decode
from deepinspect.manifest import Manifest

K100, K130 = 0.04, 0.06


@pytest.mark.parametrize(
    ("count", "total", "k", "expected"),
    [
        (40, 1000, K100, "crack"),  # exactly k*N: positive
        (39, 1000, K100, None),  # just below: dropped
        (0, 1000, K100, "no_defect"),  # none: negative
        (60, 1000, K130, "crack"),
        (59, 1000, K130, None),  # 130x130 needs 6 %
        (1, 10, K100, "crack"),  # tiny defect: one pixel is enough
    ],
)
def test_rule_cases(count, total, k, expected):
    assert (
        rule_label({"crack": count, "spalling": 0}, {"crack": total, "spalling": 0}, k, 100 * 100) == expected
    )


def test_rule_other_class_pixels_make_a_cut_not_negative():
    # spalling pixels below their threshold, no crack: neither positive nor negative
    assert rule_label({"crack": 0, "spalling": 5}, {"crack": 500, "spalling": 5000}, K100, 10000) is None


def test_rule_picks_the_class_furthest_above_its_threshold():
    label = rule_label({"crack": 50, "spalling": 900}, {"crack": 1000, "spalling": 10000}, K100, 10000)
    assert label == "spalling"  # 900/400 beats 50/40


def test_rule_threshold_cap_for_defects_larger_than_a_cut_allows():
    # N = 400k: k*N = 16k > 10k pixels of a 100x100 cut; the cap (0.5 of the cut) keeps a full cut positive
    assert rule_label({"crack": 10000}, {"crack": 400_000}, K100, 10000, 0.5) == "crack"
    assert rule_label({"crack": 10000}, {"crack": 400_000}, K100, 10000, None) is None  # the bare rule


def _crack_image(h=300, w=400):
    img = np.full((h, w, 3), 128, np.uint8)
    m = np.zeros((h, w), np.uint8)
    cv2.line(m, (10, 10), (w - 10, h - 10), 1, thickness=3)  # a diagonal crack, 3 px wide
    mask = m > 0
    img[mask] = 30
    return img, mask


def test_cut_image_follows_the_rule_for_every_cut():
    img, mask = _crack_image()
    cfg = BuildConfig(cuts_per_image=300, max_negatives_per_image=None, seed=1)
    cuts, tally = cut_image({"crack": mask}, img.shape[:2], cfg, np.random.default_rng(0))
    integral = cv2.integral(mask.astype(np.uint8))
    n_total = int(mask.sum())
    assert tally["positive"] > 0 and tally["negative"] > 0 and tally["dropped"] > 0
    for c in cuts:
        n = int(
            integral[c.y + c.size, c.x + c.size]
            - integral[c.y, c.x + c.size]
            - integral[c.y + c.size, c.x]
            + integral[c.y, c.x]
        )
        k = K100 if c.size == 100 else K130
        if c.label == "crack":
            assert n >= k * n_total
        else:
            assert c.label == "no_defect" and n == 0
    assert len({(c.x, c.y, c.size) for c in cuts}) == len(cuts)  # no duplicate places
    assert {c.size for c in cuts} == {100, 130}


def test_build_writes_patches_and_removes_duplicates(tmp_path):
    img, mask = _crack_image()
    flat = np.full((300, 400, 3), 200, np.uint8)  # every cut of a flat image has the same pixels
    items = [
        LabelledImage(tmp_path / "a.png", "a", {"crack": mask}, image=img),
        LabelledImage(tmp_path / "flat.png", "flat", {}, image=flat),
    ]
    res = build_subimages(items, tmp_path / "out", BuildConfig(cuts_per_image=100, seed=0))
    assert res.counts["duplicate_pixels"] > 0
    m = res.manifest
    m.write(tmp_path / "out" / "manifest.csv")
    back = Manifest.read(tmp_path / "out" / "manifest.csv")
    assert len(back) == len(m) and back.counts()["crack"] > 0
    assert sum(1 for s in back.samples if s.source == "flat") == 2  # one per size survives de-duplication
    s = back.samples[0]
    patch = cv2.imread(str(s.path))
    assert patch.shape[:2] == (s.height, s.width)


def test_png_labelme_and_coco_give_the_same_mask(tmp_path):
    img = np.full((200, 240, 3), 100, np.uint8)
    poly = [[40, 30], [180, 40], [150, 160], [50, 140]]
    ref = np.zeros((200, 240), np.uint8)
    cv2.fillPoly(ref, [np.array(poly, np.int32)], 1)
    (tmp_path / "img").mkdir()
    cv2.imwrite(str(tmp_path / "img" / "p1.png"), img)
    # PNG per class
    (tmp_path / "masks" / "spalling").mkdir(parents=True)
    cv2.imwrite(str(tmp_path / "masks" / "spalling" / "p1.png"), ref * 255)
    [a] = list(png_masks(tmp_path / "img", tmp_path / "masks"))
    # LabelMe
    lm = {
        "imagePath": "img/p1.png",
        "imageHeight": 200,
        "imageWidth": 240,
        "shapes": [
            {"label": "Spalling", "points": poly, "shape_type": "polygon"},
            {"label": "graffiti", "points": [[0, 0], [5, 5]], "shape_type": "rectangle"},
        ],
    }
    (tmp_path / "p1.json").write_text(json.dumps(lm))
    b = labelme(tmp_path / "p1.json")
    # COCO
    cc = {
        "images": [{"id": 7, "file_name": "p1.png", "height": 200, "width": 240}],
        "categories": [{"id": 1, "name": "spall"}],
        "annotations": [
            {"id": 1, "image_id": 7, "category_id": 1, "segmentation": [[v for pt in poly for v in pt]]}
        ],
    }
    (tmp_path / "coco.json").write_text(json.dumps(cc))
    [c] = list(coco(tmp_path / "coco.json", tmp_path / "img"))
    for item in (a, b, c):
        assert set(item.masks) == {"spalling"}
        assert np.array_equal(item.masks["spalling"], ref > 0)


def _coco_rle_string(counts: list[int]) -> str:
    """pycocotools' rleToString (maskApi.c), transcribed: deltas from the count two back, 5-bit groups."""
    out = []
    for i, c in enumerate(counts):
        x = c - counts[i - 2] if i > 2 else c
        more = True
        while more:
            ch = x & 0x1F
            x >>= 5
            more = x != -1 if ch & 0x10 else x != 0
            if more:
                ch |= 0x20
            out.append(chr(ch + 48))
    return "".join(out)


def test_coco_rle_uncompressed_and_compressed():
    # 3x4 image, column-major runs: 2 off, 3 on, 7 off
    m = rle_decode({"counts": [2, 3, 7]}, 3, 4)
    expected = np.zeros(12, bool)
    expected[2:5] = True
    assert np.array_equal(m, expected.reshape(4, 3).T)
    rng = np.random.default_rng(3)
    h, w = 37, 53
    ref = rng.random((h, w)) > 0.7
    flat = ref.T.ravel()
    change = np.flatnonzero(np.diff(flat.astype(int))) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = list(np.diff(bounds))
    if flat[0]:
        counts = [0, *counts]
    s = _coco_rle_string([int(c) for c in counts])
    assert np.array_equal(rle_decode({"counts": s}, h, w), ref)


def test_corrupt_image_is_skipped_and_listed(tmp_path):
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    img, mask = _crack_image()
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), img)
    items = [LabelledImage(bad, "bad", {"crack": mask}), LabelledImage(good, "good", {"crack": mask})]
    res = build_subimages(items, tmp_path / "out", BuildConfig(cuts_per_image=50))
    assert [p for p, _ in res.skipped] == [bad]
    assert len(res.manifest) > 0 and all(s.source == "good" for s in res.manifest.samples)
