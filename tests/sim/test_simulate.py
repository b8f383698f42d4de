"""`bridgescan simulate` in reduced form: two short sorties (one layer of pier1's south and north
faces, the autopilot's item limit made small so the plan splits), a small camera at 1 Hz, lockstep
at up to 20x. Every sortie flies with a battery swap between them, into one log that flightlog
reads back whole. Bad inputs are refused before anything flies."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from bridgescan.cli import app
from flightlog import FlightLog


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    root = tmp_path_factory.mktemp("simulate")
    cfg = root / "flight.yaml"
    cfg.write_text(yaml.safe_dump({"vehicle": {"mission_item_limit": 40}}))
    sensors = root / "sensors.yaml"
    sensors.write_text(yaml.safe_dump({"stereo": {"rate_hz": 1.0}, "render_threads": 1}))
    out = root / "log"
    args = ["simulate", "--out", str(out), "--config", str(cfg), "--preset", "demo"]
    args += ["--faces", "south", "--faces", "north", "--heights", "1.4", "2.0"]
    args += ["--speedup", "20", "--camera-scale", "0.25", "--sensors", str(sensors)]
    result = CliRunner().invoke(app, args)
    return out, result


@pytest.mark.slow
def test_simulate_flies_every_sortie_into_one_log(simulated):
    out, result = simulated
    assert result.exit_code == 0, result.output
    log = FlightLog.open(out)
    meta = log.meta
    assert meta["complete"] and meta["planner_preset"] == "demo" and meta["collisions"] == []
    n = meta["planned_sorties"]
    assert n >= 2 and len(meta["flown_sorties"]) == n
    assert [s["after_sortie"] for s in meta["battery_swaps"]] == list(range(1, n))
    report = yaml.safe_load((out / "plan" / "flight" / "flight_report.yaml").read_text())
    assert report["ok"] and [s["outcome"] for s in report["sorties"]] == ["completed"] * n
    assert all(s["last_item"] == s["items_total"] - 1 for s in report["sorties"])  # each to its end
    # images, IMU, ground truth, telemetry, mission, defects
    pairs = log.stereo_pairs()
    assert len(pairs) > 40  # 1 Hz
    img = log.images("cam0").read(len(pairs) // 2)
    assert img.shape == (120, 188) and img.std() > 3
    assert log.read_depth_m("cam0", pairs[0].t_ns) is not None
    assert len(log.imu) > 200 * 40
    gt = log.groundtruth.trajectory
    assert gt.path_length_m() > 10.0 and gt.p_world_body[:, 2].max() > 1.0
    tel = log.table("telemetry")
    flying = tel["armed"] == 1
    assert (
        set(tel["mode"][flying]) >= {"AUTO"} and np.sum(np.diff(flying.astype(int)) == 1) == n
    )  # n take-offs
    assert json.loads(log.mission_plan_path.read_text())["fileType"] == "Plan"
    truth = log.defects_truth()
    assert truth is not None and len(truth.defects) > 20
    assert log.issues == []


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--elements", "nosuchpier"], "matches no"),
        (["--preset", "nosuchpreset"], "unknown 'nosuchpreset'"),
        (["--nav", "compass"], "not inspection or gnss"),
    ],
)
def test_bad_inputs_are_refused_before_flying(tmp_path, extra, message):
    out = tmp_path / "log"
    result = CliRunner().invoke(app, ["simulate", "--out", str(out), "--no-images", *extra])
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())
    assert not (out / "mav0").exists()


@pytest.mark.slow
def test_an_existing_log_is_not_overwritten(simulated):
    out, _ = simulated
    before = (out / "mav0" / "imu0" / "data.csv").stat().st_size
    result = CliRunner().invoke(app, ["simulate", "--out", str(out), "--no-images"])
    assert result.exit_code == 2 and "already holds a flight log" in result.output
    assert (out / "mav0" / "imu0" / "data.csv").stat().st_size == before


def test_simulate_inspection_raises_a_clear_error_on_bad_input(tmp_path):
    from sim.inspection import SimulateError, simulate_inspection

    with pytest.raises(SimulateError, match="camera_scale") as err:
        simulate_inspection(tmp_path / "log", camera_scale=0.0, progress=False)
    assert err.value.bad_input and err.value.log_dir is None
    with pytest.raises(SimulateError, match="faces: 'roof' matches no face") as err:
        simulate_inspection(tmp_path / "log", faces=["roof"], images=False, progress=False)
    assert err.value.bad_input and not (tmp_path / "log" / "mav0").exists()
