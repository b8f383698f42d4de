"""The demo, reduced (one pier face, the half-resolution camera), run as a user runs it: a report, a
Rerun recording that verifies, a georeferenced GeoJSON on the structure, and (with ground-truth
detections on the same flown log) the defects the flight saw, where they are."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymap3d
import pytest
import yaml

from bridgescan.pipeline.config import FRAME_STEP
from flight.config import PLANNER_PRESETS

REDUCED = ["--camera-scale", "0.5", "--elements", "pier1", "--faces", "west"]
DEMO_TIMEOUT_S = 2400  # the reduced demo takes ~7 min on 2 cores; CI machines have been 2x slower

# the module fixture runs the demo inside the first test's setup, which pytest-timeout counts
pytestmark = pytest.mark.timeout(DEMO_TIMEOUT_S + 1200)


def _demo(out: Path) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(
            [sys.executable, "-m", "bridgescan", "demo", "--out", str(out), *REDUCED],
            capture_output=True,
            text=True,
            timeout=DEMO_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired as e:  # say which stage it reached and how long each took
        stdout = e.stdout.decode(errors="replace") if isinstance(e.stdout, bytes) else e.stdout or ""
        stages = [line for line in stdout.splitlines() if line.startswith("[")]
        pytest.fail(f"demo still running after {DEMO_TIMEOUT_S} s; its stages:\n" + "\n".join(stages))


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("demo") / "out"
    run = _demo(out)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-4000:]
    return out, run


def _features_enu(geojson: dict, classes: tuple[str, ...] | None = None) -> list[tuple[str, np.ndarray]]:
    """(class, ENU position) of each feature (of `classes`, default all) from its lat/lon/alt."""
    a = geojson["anchor"]
    out = []
    for f in geojson["features"]:
        p = f["properties"]
        if classes is not None and p["class"] not in classes:
            continue
        e, n, u = pymap3d.geodetic2enu(
            p["lat_deg"], p["lon_deg"], p["alt_m"], a["lat_deg"], a["lon_deg"], a["alt_m"]
        )
        out.append((p["class"], np.array([e, n, u])))
    return out


@pytest.mark.slow
def test_demo_writes_report_recording_and_geojson(demo_run):
    out, run = demo_run
    assert "report:" in run.stdout
    report = (out / "report.html").read_text()
    assert "<table" in report and "spalling" in report

    verify = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(out / "inspection.rrd")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert verify.returncode == 0, verify.stdout + verify.stderr

    geojson = json.loads((out / "defects.geojson").read_text())
    assert geojson["type"] == "FeatureCollection" and "anchor" in geojson
    registration = json.loads((out / "registration.json").read_text())
    assert registration["world_alignment"]["georeferenced"]
    regions = [f for f in geojson["features"] if f["properties"]["class"] in ("crack", "spalling")]
    assert len(regions) == len(registration["defects"])
    # every region the classifier found lies on the structure the flight saw (pier1, 1.5 m away)
    pier = next(e for e in _structure(out)["elements"] if e["name"] == "pier1")
    lo, hi = np.min(pier["footprint"], axis=0), np.max(pier["footprint"], axis=0)
    for kind, p in _features_enu(geojson, ("crack", "spalling")):
        outside = np.maximum(np.maximum(lo - p[:2], p[:2] - hi), 0.0)
        assert np.linalg.norm(outside) < 0.5, (kind, p)

    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["slam"]["ape_rmse_m"] < 0.5


def _structure(out: Path) -> dict:
    return yaml.safe_load((out / "log" / "structure.yaml").read_text())


@pytest.mark.slow
def test_demo_flight_registers_the_true_defects_where_they_are(demo_run, tmp_path):
    """Registration and georeferencing on the demo's flown log, with ground-truth detections (the
    classifier is measured on its own, tests/deepinspect): the GeoJSON holds the spall the flight
    saw at its true position."""
    out, _ = demo_run
    oracle = tmp_path / "oracle"
    config = tmp_path / "registration.yaml"
    config.write_text(f"depth:\n  frame_step: {FRAME_STEP}\n")  # the frames the pipeline registers
    run = subprocess.run(
        [sys.executable, "-m", "bridgescan", "register", str(out / "log"),
         "--traj", str(out / "traj_slam.tum"), "--detections", "oracle",
         "--out", str(oracle), "--config", str(config), "--no-review", "--no-report"],
        capture_output=True,
        text=True,
        timeout=1200,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-4000:]
    found = _features_enu(json.loads((oracle / "defects.geojson").read_text()))
    # the spalls the flight saw: on the west face of pier1 inside the preset's band of heights
    # (the camera sees a little beyond it), large enough for this camera at 1.5 m
    z_lo, z_hi = PLANNER_PRESETS["demo"]["heights_m"]
    truth = json.loads((out / "log" / "defects_gt.json").read_text())
    expected = [
        d
        for d in truth["defects"]
        if d["kind"] == "spalling"
        and d["element"] == "pier1"
        and d["normal_world"][0] < -0.9
        and z_lo - 0.3 <= d["centroid_world"][2] <= z_hi + 0.3
        and d["extent_m"] >= 0.1
    ]
    assert expected, "the default world has a spall on the demo's face"
    for d in expected:
        c = np.array(d["centroid_world"])
        dist = [np.linalg.norm(p - c) for k, p in found if k == "spalling"]
        assert dist and min(dist) <= 0.3, (d["id"], found)  # absolute (GNSS-tied) world position


@pytest.mark.slow
def test_demo_second_run_resumes(demo_run):
    out, _ = demo_run
    run = _demo(out)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-4000:]
    for stage in ("simulate", "vio", "slam", "detect", "register", "review", "report", "evaluate"):
        assert f"[{stage}] up to date, skipped" in run.stdout, stage
