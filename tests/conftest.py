"""Shared fixtures: the real data folder and free UDP ports."""

from __future__ import annotations

import random
import socket
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data (real EuRoC, CSSC and chessboard data); skips the test when absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} not present")
    return SHARED_DATA


@pytest.fixture(scope="session")
def euroc_micro(shared_data: Path) -> Path:
    return shared_data / "euroc_v101_micro"


def _free_udp_port() -> int:
    """A random free UDP port away from the MAVLink defaults (14540/14550)."""
    for _ in range(100):
        port = random.randint(20000, 60000)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError("no free UDP port found")


@pytest.fixture
def udp_port() -> int:
    return _free_udp_port()


@pytest.fixture
def udp_port_factory():
    return _free_udp_port
