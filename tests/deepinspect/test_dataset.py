"""Import (CSSC names and their deviations), corrupt images, source-photo splits, stats and sheets."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from deepinspect.config import ImportConfig, SplitConfig
from deepinspect.dataset_import import import_folders, source_of
from deepinspect.manifest import Manifest, ManifestError
from deepinspect.split import sources_on_several_sides, split_manifest, split_summary
from deepinspect.stats import contact_sheets, dataset_stats


def _write(path, seed=0, size=100):
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.random.default_rng(seed).integers(0, 255, (size, size, 3), dtype=np.uint8)
    cv2.imwrite(str(path), img)


def _fake_cssc(root, photos=12, per=4):
    for p in range(1, photos + 1):
        for k in range(per):
            _write(root / "crack" / f"accept{p:03d}{k:03d}.jpg", p * 10 + k)
            _write(root / "crack_negative" / f"nonAccept{p:03d}{k + 50:03d}.jpg", p * 10 + k + 5)
            _write(root / "spalling" / f"accept{p:03d}{k:03d}.jpg", p * 10 + k + 7)
            _write(root / "spalling_negative" / f"nonAccept{p:03d}{k + 50:03d}.jpg", p * 10 + k + 9)
    for n in range(1, 121):  # five-digit background names
        _write(root / "spalling_negative" / f"nonAccept{n:05d}.jpg", 1000 + n)
    _write(root / "spalling_negative" / "accept003099.jpg", 7)  # prefix disagrees with the folder
    _write(root / "spalling" / "nonAccept004098.jpg", 8)


def test_cssc_names_and_deviations():
    cfg = ImportConfig()
    assert source_of("crack", "accept123045", "crack", cfg) == ("crack:123", "")
    assert source_of("crack_negative", "nonAccept123046", "no_defect", cfg) == ("crack:123", "")
    # crack and spalling photos are numbered separately
    assert source_of("spalling_negative", "nonAccept123046", "no_defect", cfg)[0] == "spalling:123"
    assert source_of("spalling_negative", "nonAccept00051", "no_defect", cfg) == (
        "spalling:u0001",
        "five_digit",
    )
    assert source_of("spalling_negative", "accept109004", "no_defect", cfg) == (
        "spalling:109",
        "prefix_mismatch",
    )
    assert (
        source_of("spalling_negative", "accept109004", "no_defect", ImportConfig(mismatched_prefix="drop"))[0]
        is None
    )
    assert source_of("crack", "IMG_0001", "crack", cfg) == ("crack:IMG_0001", "own_source")
    rx = ImportConfig(source_regex=r"^(?P<source>.+)_p\d+$")
    assert source_of("crack", "bridge7_p12", "crack", rx) == ("crack:bridge7", "")


def test_import_labels_by_folder_and_lists_corrupt_images(tmp_path):
    _fake_cssc(tmp_path)
    (tmp_path / "crack" / "accept005077.jpg").write_bytes(b"\xff\xd8\xff\xe0broken")  # corrupt
    trunc = tmp_path / "crack" / "accept006077.jpg"
    _write(trunc, 3)
    trunc.write_bytes(trunc.read_bytes()[:300])  # truncated JPEG
    res = import_folders(tmp_path)
    m = res.manifest
    assert {p.name for p, _ in res.skipped} == {"accept005077.jpg", "accept006077.jpg"}
    assert m.counts() == {"crack": 48, "no_defect": 48 + 48 + 120 + 1, "spalling": 48 + 1}
    assert res.notes["five_digit"] == 120 and res.notes["prefix_mismatch"] == 2
    by_name = {s.path.name: s for s in m.samples}
    assert by_name["accept003099.jpg"].label == "no_defect"  # the folder is the label
    assert by_name["nonAccept004098.jpg"].label == "spalling"
    assert all(s.width == 100 and s.height == 100 for s in m.samples)
    m.write(tmp_path / "m.csv")
    back = Manifest.read(tmp_path / "m.csv")
    assert [s.path for s in back.samples] == [s.path for s in m.samples]


def test_empty_class_is_an_error(tmp_path):
    _write(tmp_path / "crack" / "accept001001.jpg")
    _write(tmp_path / "crack_negative" / "nonAccept001002.jpg")
    with pytest.raises(ManifestError, match="spalling"):
        import_folders(tmp_path)


def test_malformed_manifest_names_file_and_line(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text(
        "path,class,source,width,height\na.jpg,crack,crack:001,100,100\nb.jpg,rust,crack:001,100,100\n"
    )
    with pytest.raises(ManifestError, match=r"m\.csv: line 3: class 'rust'"):
        Manifest.read(p)
    p.write_text("path,class\na.jpg,crack\n")
    with pytest.raises(ManifestError, match="missing column"):
        Manifest.read(p)


def test_source_split_has_no_photo_on_two_sides(tmp_path):
    _fake_cssc(tmp_path, photos=30, per=3)
    m = import_folders(tmp_path, ImportConfig(verify_images=False)).manifest
    s = split_manifest(m, SplitConfig(seed=3))
    assert sources_on_several_sides(s) == {}
    summary = split_summary(s)
    n = len(m)
    assert abs(sum(summary["train"][c] for c in m.classes) / n - 0.7) < 0.1
    assert all(summary[sp]["sources"] > 0 for sp in ("train", "val", "test"))
    again = split_manifest(m, SplitConfig(seed=3))
    assert [x.split for x in again.samples] == [x.split for x in s.samples]  # seeded
    other = split_manifest(m, SplitConfig(seed=4))
    assert [x.split for x in other.samples] != [x.split for x in s.samples]
    by_file = split_manifest(m, SplitConfig(by="file"))
    assert sources_on_several_sides(by_file)  # the easy random split mixes photos


def test_real_cssc_split_by_photo(shared_data):
    m = import_folders(shared_data / "cssc" / "patches100", ImportConfig(verify_images=False)).manifest
    assert len(m) == 37502
    s = split_manifest(m, SplitConfig(seed=0))
    assert sources_on_several_sides(s) == {}
    summary = split_summary(s)
    for sp, target in (("train", 0.7), ("val", 0.1), ("test", 0.2)):
        for c in m.classes:
            share = summary[sp][c] / m.counts()[c]
            assert abs(share - target) < 0.06, (sp, c, share)


def test_stats_and_sheets(tmp_path):
    _fake_cssc(tmp_path / "data", photos=4, per=2)
    m = import_folders(tmp_path / "data").manifest
    st = dataset_stats(split_manifest(m))
    assert st["classes"]["crack"] == 8 and st["sources_per_class"]["crack"] == 4
    assert st["notes"]["five_digit"] == 120
    assert st["sizes"] == {"100x100": len(m)}
    paths = contact_sheets(m, tmp_path / "sheets", per_class=9)
    assert [p.name for p in paths] == ["sheet_no_defect.png", "sheet_crack.png", "sheet_spalling.png"]
    assert cv2.imread(str(paths[0])) is not None
