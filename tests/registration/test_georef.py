"""Georeferencing: the anchor from meta.yaml / mission.plan, ENU <-> WGS84 round trips, bad anchors."""

import json

import numpy as np
import pytest
import yaml

from flightlog import CameraCalibration, FlightLog, FlightLogWriter, ImuCalibration, LogError
from registration.georef import GeoAnchor, anchor_of


def _log(tmp_path, meta=None, plan=None):
    cam = CameraCalibration(np.eye(4), (64, 48), (50.0, 50.0, 32.0, 24.0))
    with FlightLogWriter(tmp_path / "log", {"cam0": cam}, ImuCalibration(), meta or {}) as w:
        w.write_frame(1, {"cam0": np.zeros((48, 64), np.uint8)})
        w.write_imu(1, np.zeros(3), np.zeros(3))
        if plan is not None:
            w.write_file("mission.plan", json.dumps(plan))
    return FlightLog.open(tmp_path / "log")


def test_round_trip_and_scale():
    a = GeoAnchor(40.8194, -73.9499, 20.0, "test")
    p = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 100.0, 5.0]])
    geo = a.to_wgs84(p)
    assert geo[0] == pytest.approx([40.8194, -73.9499, 20.0])
    assert (geo[1, 1] - a.lon_deg) * 111_320 * np.cos(np.radians(a.lat_deg)) == pytest.approx(100.0, rel=0.01)
    assert (geo[2, 0] - a.lat_deg) * 111_000 == pytest.approx(100.0, rel=0.01)
    back = a.to_world(geo[:, 0], geo[:, 1], geo[:, 2])
    assert np.allclose(back, p, atol=1e-6)


def test_anchor_from_meta_then_plan(tmp_path):
    meta = {"anchor": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0}}
    a = anchor_of(_log(tmp_path / "a", meta=meta))
    assert (a.lat_deg, a.lon_deg, a.alt_m, a.source) == (47.0, 8.0, 400.0, "meta.yaml")
    plan = {"mission": {"plannedHomePosition": [46.5, 7.5, 500.0]}}
    b = anchor_of(_log(tmp_path / "b", plan=plan))
    assert (b.lat_deg, b.lon_deg, b.alt_m, b.source) == (46.5, 7.5, 500.0, "mission.plan")


def test_bad_anchor_names_the_file(tmp_path):
    flight = _log(tmp_path, meta={"anchor": {"lat_deg": "north", "lon_deg": 8.0, "alt_m": 0.0}})
    with pytest.raises(LogError, match=r"meta\.yaml"):
        anchor_of(flight)
    with pytest.raises(LogError, match="no geodetic anchor"):
        anchor_of(_log(tmp_path / "none"))
    assert yaml.safe_load((tmp_path / "log" / "meta.yaml").read_text())["anchor"]["lat_deg"] == "north"
