"""The HTML report (bridgescan/report) from a real output folder (a three-frame simulated scan of
a spall): summary, world frame, the defect table with crops from the best views, plots; a missing
input gives an error naming it."""

import re

import pytest

from flightlog import LogError


def test_report_has_the_defect_table_and_images(outputs_dir):
    from bridgescan.report import crop_of, write_report
    from bridgescan.review import load_outputs

    o = load_outputs(outputs_dir)
    html = write_report(o).read_text()
    assert html.startswith("<!DOCTYPE html>")
    for d in o.defects:
        assert f"<td>{d['id']}</td><td>{d['class']}</td>" in html
        crop = crop_of(o, d)
        assert crop is not None and crop.shape[0] >= 8 and crop.shape[1] >= 8
    assert "world frame: trajectory" in html
    # one crop per defect and the plots (trajectory, coverage, measurements)
    assert len(re.findall(r"data:image/png;base64,", html)) >= len(o.defects) + 3
    assert 'class="crop"' in html


def test_report_without_the_log_still_writes(outputs_dir, tmp_path):
    """Without the flight log the crops are left out (marked), the rest is written."""
    from bridgescan.report import write_report
    from bridgescan.review import load_outputs

    o = load_outputs(outputs_dir)
    o.log = None
    html = write_report(o, tmp_path / "r.html").read_text()
    assert 'class="crop"' not in html and "<td>–</td></tr>" in html


def test_missing_output_folder_is_named(tmp_path):
    from bridgescan.review import load_outputs

    with pytest.raises(LogError, match=r"registration\.json"):
        load_outputs(tmp_path / "nowhere")


def test_a_thinly_supported_spall_depth_is_marked():
    """The depth cell says how the depth was measured and marks one seen by few layers or over
    little of the spall (a flown demo's spall: its median cell in 1 stereo layer, 49% of it in 2
    or more; depth +62%)."""
    from bridgescan.report.html import _depth_note

    well = _depth_note({"depth_source": "sweep", "depth_layers": 8, "depth_coverage": 0.92})
    assert "sweep, 8 layers, 92% seen" in well and "read with care" not in well
    for layers, seen in ((2, 0.9), (5, 0.49)):
        note = _depth_note({"depth_source": "stereo", "depth_layers": layers, "depth_coverage": seen})
        assert "read with care" in note
    assert _depth_note({"depth_source": "mesh"}) == "<br>(mesh)"
    assert _depth_note({"class": "crack"}) == ""


def test_a_spall_narrower_than_the_sweep_resolves_and_one_the_coverage_cuts_are_marked():
    from bridgescan.report.html import _depth_note, _edge_note

    narrow = {"depth_source": "sweep", "depth_layers": 8, "depth_coverage": 1.0, "depth_resolved": False}
    assert "depth and volume uncertain" in _depth_note(narrow)
    assert "depth and volume uncertain" not in _depth_note(narrow | {"depth_resolved": True})
    assert "depth and volume uncertain" not in _depth_note(narrow | {"depth_resolved": None})
    cut = _edge_note({"at_coverage_edge": True, "surroundings_mapped": 0.52})
    assert "coverage edge, 52% of its surroundings mapped" in cut and "lower bound" in cut
    assert _edge_note({"at_coverage_edge": False, "surroundings_mapped": 1.0}) == ""
