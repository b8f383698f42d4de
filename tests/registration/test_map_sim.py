"""End to end on simulated scans of a face of the bridge (sim/ world with real spall depressions
and cracks; the scan goes where the world has measurable defects): the trajectory in a VIO frame
tied to the world by the telemetry, map, multi-view vote with oracle evidence, measurements against
defects_gt.json in the map-relative and the world frame, and the files (PLY, GeoJSON, CSV, Rerun
recording, HTML report)."""

import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flightlog import FlightLog, LogError, Trajectory, import_open3d, read_tum, write_tum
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


# The VIO's frame: gravity-aligned with an arbitrary yaw and origin (vio/initializer.py).
T_VIO_WORLD = np.eye(4)
T_VIO_WORLD[:3, :3] = Rotation.from_euler("z", 0.7).as_matrix()
T_VIO_WORLD[:3, 3] = (-3.0, 5.0, -2.0)


def _scan(tmp_path_factory, kind: str, width_m: float, name: str):
    """A face scan where the world has measurable defects of `kind` (with telemetry), and the ground
    truth moved into a VIO frame (`vio.tum`)."""
    from sim.world import BridgeWorld, WorldConfig

    scans = _scans()
    world = BridgeWorld(WorldConfig())
    scan, ids = scans.best_face_scan(world.defects_truth(), kind, width_m, 1.4)
    log_dir, tum = scans.write_scan_log(world, scan, tmp_path_factory.mktemp(name) / "log")
    gt = read_tum(tum)
    vio = log_dir / "vio.tum"
    write_tum(vio, Trajectory.from_matrices(gt.t_ns, T_VIO_WORLD @ gt.matrices()))
    return log_dir, tum, vio, ids


@pytest.fixture(scope="module")
def scan_log(tmp_path_factory):
    return _scan(tmp_path_factory, "spalling", 2.0, "spall")


@pytest.fixture(scope="module")
def crack_log(tmp_path_factory):
    return _scan(tmp_path_factory, "crack", 1.4, "crack")


def _gt_config() -> RegistrationConfig:
    cfg = RegistrationConfig()
    cfg.depth.source = "groundtruth"
    # exact depth does not blur the depression's outline (4 mm raster), the cells are 1 cm: on it
    # the outline read seeds 0-3's spalls closer at the median, the cells at the worst (README)
    cfg.measure.segment_iou = 0.7
    return cfg


@pytest.mark.slow
def test_oracle_registration_meets_targets(scan_log, tmp_path):
    log_dir, _, vio, _ = scan_log
    result = register(log_dir, vio, "oracle", _gt_config())
    # The VIO frame is tied to the world through the telemetry (GPS with a 0.54 m bias, 0.3 m noise).
    a = result.alignment
    assert a.source == "telemetry" and a.georeferenced
    T_true = np.linalg.inv(T_VIO_WORLD)
    yaw = np.arctan2(a.T_world_vio[1, 0], a.T_world_vio[0, 0])
    assert abs(yaw - np.arctan2(T_true[1, 0], T_true[0, 0])) < 0.03
    assert np.linalg.norm(a.T_world_vio[:3, 3] - T_true[:3, 3]) < 1.0
    ev = evaluate(result, FlightLog.open(log_dir).defects_truth())
    s = ev.summary
    assert ev.frame == "map" and "SE(3)" in s["frames"]["position_error"]
    assert "telemetry" in s["frames"]["world_position_error"]
    assert s["spalling"]["in_scope"] >= 1
    assert s["spalling"]["recall"] >= 0.9
    assert s["false_per_10m2"] <= 1.0
    for m in ev.matches:
        if m.kind == "spalling" and m.found and m.in_scope:
            # the scan maps each spall and the face around it: none is marked at the coverage edge
            assert m.mapped_share >= 0.9 and not m.cut_by_coverage and not m.flagged_at_edge
            assert m.position_error_m <= 0.05  # map-relative
            assert 0.05 < m.world_position_error_m < 1.5  # absolute: the GPS bias is in it
            assert abs(m.area_rel_error) <= 0.06
            assert abs(m.max_depth_rel_error) <= 0.24
            assert abs(m.volume_rel_error) <= 0.19

    files = write_outputs(tmp_path / "out", result, {"trajectory": str(vio)})
    summary = json.loads(files["summary"].read_text())
    assert summary["world_alignment"]["source"] == "telemetry"
    assert len(summary["world_alignment"]["T_world_vio"]) == 4
    assert summary["world_alignment"]["sigma_yaw_rad"] > 0
    assert read_tum(summary["trajectory_world"]).t_ns.size == result.trajectory_world.t_ns.size
    geo = json.loads(files["geojson"].read_text())
    assert geo["type"] == "FeatureCollection" and len(geo["features"]) >= len(result.defects)
    for f in geo["features"]:
        if f["properties"]["class"] == "spalling":
            lon, lat = f["geometry"]["coordinates"][0][0][:2]
            assert abs(lat - 40.8194) < 0.001 and abs(lon + 73.9499) < 0.001
            assert f["properties"]["depth_source"] in ("groundtruth", "mesh")  # how depth was measured
    pc = import_open3d().t.io.read_point_cloud(str(files["map"]))
    assert len(pc.point.positions) == len(result.surface)
    cls = pc.point["class"].numpy().ravel()
    assert 2 in set(np.unique(cls))
    rows = len(result.defects) + len(result.depth_steps)
    assert len(files["csv"].read_text().splitlines()) == rows + 1

    from bridgescan.report import write_report
    from bridgescan.review import load_outputs, write_recording

    outputs = load_outputs(tmp_path / "out")
    # The review shows the trajectory in the map's world frame, not the VIO's.
    assert np.allclose(outputs.traj.p_world_body, result.trajectory_world.p_world_body, atol=1e-6)
    rrd = write_recording(outputs)
    verify = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stderr
    html = write_report(outputs).read_text()
    assert html.count("data:image/png;base64") >= len(result.defects) + 3
    assert re.search(r"\(groundtruth, \d+ layers, \d+% seen\)", html)  # how each depth was measured


@pytest.mark.slow
def test_without_telemetry_the_world_is_the_vio_frame(scan_log, tmp_path):
    log_dir, _, vio, _ = scan_log
    bare = tmp_path / "log"
    shutil.copytree(log_dir, bare, ignore=shutil.ignore_patterns("telemetry", "gimbal0"))
    cfg = _gt_config()
    cfg.geometric.enabled = False  # not what this test is about
    cfg.relief.enabled = False  # spall measurements from the fused mesh (the default: the views)
    result = register(bare, vio, "oracle", cfg)
    assert result.alignment.source == "vio" and result.anchor is None
    assert "no telemetry" in result.alignment.note
    assert all(d.lat_deg is None for d in result.defects)
    ev = evaluate(result, FlightLog.open(bare).defects_truth())
    assert ev.frame == "map" and ev.summary["spalling"]["recall"] >= 0.9
    assert ev.summary["spalling"]["position_error_m_max"] <= 0.05  # the map itself is as good
    assert ev.summary["spalling"]["world_position_error_m_max"] is None
    for m in ev.matches:
        if m.kind == "spalling" and m.found and m.in_scope:
            d = next(r for r in result.defects if r.id == m.region_id)
            assert d.extent_source != "relief"
            # the fused mesh's 1 cm voxels: the large deep spall06 reads +6.4% here; the default
            # (the views, test_oracle_registration_meets_targets) holds the 6% target
            assert abs(m.area_rel_error) <= 0.08 and abs(m.max_depth_rel_error) <= 0.24
            assert abs(m.volume_rel_error) <= 0.19
    assert "not available" in ev.summary["frames"]["world_position_error"]
    files = write_outputs(tmp_path / "out", result)
    geo = json.loads(files["geojson"].read_text())
    assert "not georeferenced" in geo["note"]
    assert json.loads(files["summary"].read_text())["world_alignment"]["source"] == "vio"


@pytest.mark.slow
def test_geometric_detector_finds_spalls_the_classifier_misses(scan_log, tmp_path):
    """The same scan with the spalls' labels erased (a classifier that cannot see them): the depth
    steps of their rims are reported as findings of their own; off, nothing is."""
    import cv2

    log_dir, _, vio, _ = scan_log
    blind = tmp_path / "log"
    shutil.copytree(log_dir, blind)
    for png in (blind / "mav0").glob("label*/data/*.png"):
        lab = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        lab[lab == 2] = 0
        cv2.imwrite(str(png), lab)
    truth = FlightLog.open(blind).defects_truth()
    cfg = _gt_config()
    result = register(blind, vio, "oracle", cfg)
    assert not [d for d in result.defects if d.kind == "spalling"]
    ev = evaluate(result, truth)
    assert len(ev.depth_steps_true) >= 1 and not ev.depth_steps_false
    for g in result.depth_steps:
        assert 0.006 <= g.step_m <= cfg.geometric.max_step_m and g.length_m >= 0.05
    files = write_outputs(tmp_path / "out", result)
    feats = json.loads(files["geojson"].read_text())["features"]
    steps = [f["properties"] for f in feats if f["properties"]["class"] == "depth_step"]
    assert len(steps) == len(result.depth_steps)
    for props, g in zip(steps, result.depth_steps, strict=True):  # georeferenced like the defects
        got = result.anchor.to_world(props["lat_deg"], props["lon_deg"], props["alt_m"])
        np.testing.assert_allclose(got, g.centroid_world, atol=1e-6)
    cfg.geometric.enabled = False
    off = register(blind, vio, "oracle", cfg)
    assert off.depth_steps == [] and off.edge_cells is None


@pytest.mark.slow
def test_stereo_registration_finds_the_defects(scan_log):
    log_dir, _, vio, _ = scan_log
    result = register(log_dir, vio, "oracle", RegistrationConfig())
    ev = evaluate(result, FlightLog.open(log_dir).defects_truth())
    assert ev.summary["spalling"]["recall"] >= 0.9
    assert ev.summary["false_per_10m2"] <= 1.0
    assert ev.summary["spalling"]["position_error_m_max"] <= 0.05
    # the depth and volume targets, from stereo images: the plane-sweep relief (each
    # view's stereo depth alone reads these 15-60 mm spalls 46% too shallow, volume 42% short)
    assert ev.summary["spalling"]["max_depth_rel_error_median"] <= 0.24
    assert ev.summary["spalling"]["volume_rel_error_median"] <= 0.19
    assert "sweep" in {d.depth_source for d in result.defects if d.kind == "spalling"}
    for d in result.defects:  # how well each relief depth is supported, for the report
        if d.depth_source in ("stereo", "sweep"):
            assert d.depth_layers >= 1 and 0.0 < d.depth_coverage <= 1.0
    assert ev.summary["depth_steps"]["false_per_10m2"] <= 1.0


@pytest.mark.slow
def test_registration_is_reproducible(scan_log):
    """The same log, trajectory and evidence give the same map and defects, run after run (open3d's
    parallel voxel hash map and RANSAC had made both vary)."""
    log_dir, _, vio, _ = scan_log
    a, b = (register(log_dir, vio, "oracle", _gt_config()) for _ in range(2))
    assert np.array_equal(a.surface.vertices_world, b.surface.vertices_world)
    assert np.array_equal(a.surface.triangles, b.surface.triangles)

    def figures(result):
        return [
            (d.id, d.kind, d.cells.tolist(), d.area_m2, d.max_depth_m, d.volume_m3, d.centroid_world.tolist())
            for d in result.defects
        ]

    assert figures(a) and figures(a) == figures(b)


@pytest.mark.slow
def test_cracks_found_and_measured(crack_log):
    log_dir, _, vio, _ = crack_log
    result = register(log_dir, vio, "oracle", _gt_config())
    ev = evaluate(result, FlightLog.open(log_dir).defects_truth())
    s = ev.summary
    assert s["crack"]["in_scope"] >= 1 and s["crack"]["recall"] >= 0.9
    assert s["false_per_10m2"] <= 1.0
    assert s["crack"]["position_error_m_max"] <= 0.05
    assert s["crack"]["length_rel_error_median"] <= 0.15
    # Width: the sub-pixel profile estimate against the binary one (one-pixel floor: 3.3 mm here).
    assert all(d.width_method in ("profile", "mixed") for d in result.defects if d.kind == "crack")
    cfg = _gt_config()
    cfg.measure.crack_width.method = "binary"
    cfg.geometric.enabled = False
    binary = evaluate(register(log_dir, vio, "oracle", cfg), FlightLog.open(log_dir).defects_truth())

    def width_err(e):
        return np.median(
            [abs(m.width_error_m) for m in e.matches if m.in_scope and m.width_error_m is not None]
        )

    assert width_err(ev) < width_err(binary)


def test_bad_inputs_name_the_file(tmp_path, scan_log):
    log_dir, tum, _, _ = scan_log
    bad = tmp_path / "detections.jsonl"
    bad.write_text('{"t_ns": 1, "camera": "cam0"}\n{"broken\n')
    with pytest.raises(ValueError, match=r"detections\.jsonl"):
        register(log_dir, tum, bad)
    far = tmp_path / "far.tum"
    far.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n")
    with pytest.raises(LogError, match="trajectory"):
        register(log_dir, far, "oracle")
