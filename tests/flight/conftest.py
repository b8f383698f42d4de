"""Fixtures of the flight tests: the example bridge, sim/world's default bridge, and the SITL
in a child process (tests/flight/sitl_harness.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from flight import (
    FlightConfig,
    Structure,
    load_structure,
    plan_inspection,
    sim_stereo_camera,
    structure_from_dict,
)

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
EXAMPLE_BRIDGE = REPO / "flight" / "data" / "example_bridge.yaml"


class Sitl:
    """A running SITL; `inject(...)` and `swap_battery()` act on it."""

    def __init__(
        self, port: int, speedup: float = 6.0, params: dict | None = None, log_dir: Path | None = None
    ):
        cmd = [sys.executable, str(HERE / "sitl_harness.py"), "--port", str(port), "--speedup", str(speedup)]
        for k, v in (params or {}).items():
            cmd += ["--param", f"{k}={v}"]
        if log_dir is not None:
            cmd += ["--log", str(log_dir)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO)
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the SITL did not start")
        self.port = json.loads(line)["ready"]

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def _call(self, msg: dict) -> None:
        self.proc.stdin.write(json.dumps(msg) + "\n")
        self.proc.stdin.flush()
        self.proc.stdout.readline()

    def inject(self, **faults: object) -> None:
        self._call({"cmd": "inject", "faults": faults})

    def swap_battery(self) -> None:
        self._call({"cmd": "swap_battery"})

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(json.dumps({"cmd": "stop"}) + "\n")
                self.proc.stdin.flush()
                self.proc.wait(30)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5)


@pytest.fixture
def sitl_factory(udp_port_factory):
    started: list[Sitl] = []

    def make(**kwargs) -> Sitl:
        s = Sitl(udp_port_factory(), **kwargs)
        started.append(s)
        return s

    yield make
    for s in started:
        s.close()


@pytest.fixture(scope="session")
def example_bridge() -> Structure:
    return load_structure(EXAMPLE_BRIDGE)


@pytest.fixture(scope="session")
def default_bridge() -> Structure:
    """sim/world's default bridge, exported in the structure format."""
    from sim.world import BridgeWorld
    from sim.world.structure import structure_dict

    return structure_from_dict(structure_dict(BridgeWorld()), "sim/world default bridge")


@pytest.fixture(scope="session")
def one_pier(example_bridge: Structure) -> Structure:
    """A single pier of the example bridge: small enough to fly in a test."""
    d = example_bridge.model_dump()
    d["elements"] = [e for e in d["elements"] if e["name"] == "pier1"]
    d.pop("water", None)
    return Structure.model_validate(d)


def _small_config() -> FlightConfig:
    """A coarse, quick inspection (6 mm/px with the sim camera): few passes, short flights."""
    cfg = FlightConfig()
    cfg.planner.gsd_mm = 6.0
    cfg.planner.side_overlap = 0.3
    cfg.planner.inspection_speed_m_s = 2.0
    return cfg


@pytest.fixture(scope="session")
def planned_one_pier(one_pier: Structure):
    return plan_inspection(one_pier, sim_stereo_camera(), _small_config())


@pytest.fixture
def small_config() -> FlightConfig:
    return _small_config()


@pytest.fixture(scope="session")
def short_pier(example_bridge: Structure) -> Structure:
    """A low pier (0.9 x 1.8 m, 2.5 m tall) near home: a short flight for the recording test."""
    d = example_bridge.model_dump()
    pier = next(e for e in d["elements"] if e["name"] == "pier1")
    pier["footprint"] = [(4.0, 6.0), (4.9, 6.0), (4.9, 7.8), (4.0, 7.8)]
    pier["top_z_m"] = 2.5
    d["elements"] = [pier]
    d.pop("water", None)
    return Structure.model_validate(d)
