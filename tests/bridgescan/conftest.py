"""Fixtures of the bridgescan tests."""

import importlib.util
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def outputs_dir(tmp_path_factory):
    """A real registration output folder: bench/registration_scans.py's three-frame simulated scan
    of a spall, registered (one per test module)."""
    spec = importlib.util.spec_from_file_location(
        "registration_scans", REPO / "bench" / "registration_scans.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules["registration_scans"] = mod
    spec.loader.exec_module(mod)
    return mod.small_outputs(tmp_path_factory.mktemp("outputs"))
