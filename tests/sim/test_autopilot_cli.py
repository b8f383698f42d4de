"""`python -m sim`: prints where it listens, takes fault flags, records a flight log with
--log, reports bad input clearly, and exits cleanly on Ctrl-C (SIGINT)."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.testing import GroundStation

pytestmark = pytest.mark.timeout(180)
REPO = Path(__file__).resolve().parents[2]


def _start(*args: str) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + 60
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        m = re.search(r"listening on udp ([\d.]+):(\d+)", line)
        if m:
            return proc, int(m.group(2))
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError("python -m sim did not report its address")


def _stop(proc: subprocess.Popen) -> str:
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert "SITL stopped" in out
    return out


def test_cli_listens_takes_faults_and_stops_on_ctrl_c(udp_port: int) -> None:
    proc, port = _start(
        "--port",
        str(udp_port),
        "--lockstep",
        "--max-speedup",
        "5",
        "--seed",
        "3",
        "--gps-loss",
        "--wind",
        "3",
        "--wind-from",
        "90",
        "--battery-drain",
        "2",
    )
    try:
        assert port == udp_port
        with GroundStation("127.0.0.1", port) as gcs:
            gcs.wait_msg("HEARTBEAT", timeout=15)
            assert gcs.wait_msg("GPS_RAW_INT", timeout=10).fix_type < 2  # --gps-loss
            gcs.send(gcs.conn.mav.param_request_read_encode(1, 1, b"SIM_WIND_SPD", -1))
            assert gcs.wait_msg("PARAM_VALUE", lambda m: m.param_id == "SIM_WIND_SPD", 5).param_value == 3.0
            gcs.send(gcs.conn.mav.param_request_read_encode(1, 1, b"SIM_BATT_DRAIN", -1))
            assert gcs.wait_msg("PARAM_VALUE", lambda m: m.param_id == "SIM_BATT_DRAIN", 5).param_value == 2.0
            assert gcs.arm() == mav.MAV_RESULT_FAILED
    finally:
        if proc.poll() is None:
            _stop(proc)


def test_cli_log_records_a_flight_log(udp_port: int, tmp_path: Path) -> None:
    from flightlog import FlightLog

    log_dir = tmp_path / "log"
    proc, port = _start(
        "--port", str(udp_port), "--lockstep", "--max-speedup", "4", "--log", str(log_dir), "--log-no-images"
    )
    with GroundStation("127.0.0.1", port) as gcs:
        gcs.wait_ready(30)
        assert gcs.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
        assert gcs.arm() == mav.MAV_RESULT_ACCEPTED
        assert gcs.takeoff(5.0) == mav.MAV_RESULT_ACCEPTED
        gcs.wait_until(lambda: gcs.relative_alt_m > 4.0, 60, "take-off")
    _stop(proc)
    log = FlightLog(log_dir)
    assert len(log.imu) > 1000
    gt = log.groundtruth
    assert gt.trajectory.p_world_body[:, 2].max() > 3.0  # the take-off is in the ground truth


def test_cli_reports_bad_input(tmp_path: Path, udp_port: int) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "sim", "--config", str(tmp_path / "missing.yaml")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "missing.yaml" in r.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("clock: {physics_rate_hz: 150}\n")
    r = subprocess.run(
        [sys.executable, "-m", "sim", "--config", str(bad)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "bad.yaml" in r.stderr and "physics_rate_hz" in r.stderr
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", udp_port))
        r = subprocess.run(
            [sys.executable, "-m", "sim", "--port", str(udp_port)],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert r.returncode == 2 and f"cannot listen on udp 127.0.0.1:{udp_port}" in r.stderr


def test_sitl_api_in_a_subprocess(udp_port: int) -> None:
    from sim.autopilot.server import MavlinkConfig
    from sim.clock import ClockConfig, ClockMode
    from sim.config import SimConfig
    from sim.sitl import Sitl

    cfg = SimConfig(
        seed=5, clock=ClockConfig(mode=ClockMode.LOCKSTEP, speedup=5.0), mavlink=MavlinkConfig(port=udp_port)
    )
    with Sitl(cfg, subprocess=True) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        assert sitl.address == ("127.0.0.1", udp_port)
        gcs.wait_ready(30)
        assert gcs.set_mode("LOITER") == mav.MAV_RESULT_ACCEPTED
        gcs.wait_msg("HEARTBEAT", lambda m: m.custom_mode == 5, timeout=5)


def test_print_config_round_trips(tmp_path: Path) -> None:
    from sim.config import SimConfig

    r = subprocess.run(
        [sys.executable, "-m", "sim", "--print-config", "--lockstep", "--seed", "9", "--loss", "5"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    path = tmp_path / "sim.yaml"
    path.write_text(r.stdout)
    cfg = SimConfig.from_yaml(path)
    assert cfg.seed == 9 and cfg.clock.mode.value == "lockstep" and cfg.faults.packet_loss_pct == 5.0
