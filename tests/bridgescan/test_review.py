"""The Rerun recording of a registration (bridgescan/review): written from a real output folder
(a three-frame simulated scan of a spall), accepted by `rerun rrd verify`, in the map's world
frame; a missing input gives an error naming it."""

import json
import subprocess
import sys

import numpy as np
import pytest

from flightlog import LogError


def test_recording_verifies(outputs_dir, tmp_path):
    from bridgescan.review import load_outputs, write_recording

    o = load_outputs(outputs_dir)
    assert o.log is not None and o.traj is not None and len(o.defects) >= 1
    rrd = write_recording(o, tmp_path / "inspection.rrd")
    assert rrd.stat().st_size > 10_000
    verify = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stderr


def test_trajectory_follows_the_recorded_world_alignment(outputs_dir, tmp_path):
    """A trajectory in the VIO frame is shown moved by registration.json's T_world_vio."""
    from bridgescan.review import load_outputs

    summary = json.loads((outputs_dir / "registration.json").read_text())
    base = load_outputs(outputs_dir)
    T = np.eye(4)
    T[:3, 3] = (1.0, -2.0, 0.5)
    summary["world_alignment"] = dict(summary["world_alignment"] or {}, T_world_vio=T.tolist())
    moved = tmp_path / "out"
    moved.mkdir()
    (moved / "registration.json").write_text(json.dumps(summary))
    (moved / "map.ply").write_bytes((outputs_dir / "map.ply").read_bytes())
    o = load_outputs(moved)
    assert np.allclose(o.traj.p_world_body, base.traj.p_world_body + T[:3, 3])


def test_missing_or_broken_inputs_are_named(outputs_dir, tmp_path):
    from bridgescan.review import load_outputs

    with pytest.raises(LogError, match=r"registration\.json"):
        load_outputs(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "registration.json").write_text("{not json")
    with pytest.raises(LogError, match=r"registration\.json"):
        load_outputs(broken)
    nomap = tmp_path / "nomap"
    nomap.mkdir()
    (nomap / "registration.json").write_text((outputs_dir / "registration.json").read_text())
    with pytest.raises(LogError, match=r"map\.ply"):
        load_outputs(nomap)
