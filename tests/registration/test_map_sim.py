"""End to end on a simulated scan of a pier face (sim/ world with real spall depressions and
cracks): map, multi-view vote with oracle evidence, measurements against defects_gt.json, and the
files (PLY, GeoJSON, CSV, Rerun recording, HTML report)."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightlog import FlightLog, LogError, import_open3d
from registration import RegistrationConfig, evaluate, register, write_outputs

REPO = Path(__file__).resolve().parents[2]


def _scans():
    spec = importlib.util.spec_from_file_location(
        "registration_scans", REPO / "bench" / "registration_scans.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules["registration_scans"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def scan_log(tmp_path_factory):
    from sim.world import BridgeWorld, WorldConfig

    scans = _scans()
    world = BridgeWorld(WorldConfig())
    scan = scans.FaceScan((4.781, 10.2, 3.2), (1.0, 0.0, 0.0), 1.4, 1.4)  # pier1's east face
    return scans.write_scan_log(world, scan, tmp_path_factory.mktemp("scan") / "log")


@pytest.mark.slow
def test_oracle_registration_meets_targets(scan_log, tmp_path):
    log_dir, tum = scan_log
    cfg = RegistrationConfig()
    cfg.depth.source = "groundtruth"
    cfg.measure.spall_extent = "votes"
    result = register(log_dir, tum, "oracle", cfg)
    ev = evaluate(result, FlightLog.open(log_dir).defects_truth())
    s = ev.summary
    assert s["spalling"]["in_scope"] >= 2 and s["crack"]["in_scope"] >= 1
    assert s["spalling"]["recall"] >= 0.9 and s["crack"]["recall"] >= 0.9
    assert s["false_per_10m2"] <= 1.0
    for m in ev.matches:
        if m.kind == "spalling" and m.found and m.in_scope:
            assert m.position_error_m <= 0.05
            assert m.area_rel_error <= 0.06
            assert m.max_depth_rel_error <= 0.24
            assert m.volume_rel_error <= 0.19

    files = write_outputs(tmp_path / "out", result, {"trajectory": str(tum)})
    geo = json.loads(files["geojson"].read_text())
    assert geo["type"] == "FeatureCollection" and len(geo["features"]) == len(result.defects)
    for f in geo["features"]:
        lon, lat = f["geometry"]["coordinates"][0][0][:2]
        assert abs(lat - 40.8194) < 0.001 and abs(lon + 73.9499) < 0.001
    pc = import_open3d().t.io.read_point_cloud(str(files["map"]))
    assert len(pc.point.positions) == len(result.surface)
    cls = pc.point["class"].numpy().ravel()
    assert set(np.unique(cls)) >= {1, 2}
    assert len(files["csv"].read_text().splitlines()) == len(result.defects) + 1

    from bridgescan.report import write_report
    from bridgescan.review import load_outputs, write_recording

    outputs = load_outputs(tmp_path / "out")
    rrd = write_recording(outputs)
    verify = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stderr
    html = write_report(outputs).read_text()
    assert html.count("data:image/png;base64") >= len(result.defects) + 3


@pytest.mark.slow
def test_stereo_registration_finds_the_defects(scan_log):
    log_dir, tum = scan_log
    result = register(log_dir, tum, "oracle", RegistrationConfig())
    ev = evaluate(result, FlightLog.open(log_dir).defects_truth())
    assert ev.summary["spalling"]["recall"] >= 0.9 and ev.summary["crack"]["recall"] >= 0.9
    assert ev.summary["false_per_10m2"] <= 1.0
    assert ev.summary["spalling"]["position_error_m_max"] <= 0.05


def test_bad_inputs_name_the_file(tmp_path, scan_log):
    log_dir, tum = scan_log
    bad = tmp_path / "detections.jsonl"
    bad.write_text('{"t_ns": 1, "camera": "cam0"}\n{"broken\n')
    with pytest.raises(ValueError, match=r"detections\.jsonl"):
        register(log_dir, tum, bad)
    far = tmp_path / "far.tum"
    far.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n")
    with pytest.raises(LogError, match="trajectory"):
        register(log_dir, far, "oracle")
