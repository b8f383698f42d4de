"""`bridgescan slam` and `bridgescan vocab train` on the real EuRoC micro log."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from bridgescan.cli import app
from flightlog import FlightLog, read_tum, write_tum
from slam import Vocabulary

runner = CliRunner()


def _vio_from_groundtruth(euroc_micro, path):
    log = FlightLog.open(euroc_micro)
    t = np.array([p.t_ns for p in log.stereo_pairs()], dtype=np.int64)
    gt = log.groundtruth.trajectory
    t = t[(t >= gt.t_ns[0]) & (t <= gt.t_ns[-1])]
    write_tum(path, gt.interpolate(t))
    return read_tum(path)


def test_slam_command_on_a_still_flight_keeps_the_trajectory(euroc_micro, tmp_path):
    vio = _vio_from_groundtruth(euroc_micro, tmp_path / "traj.tum")
    out = tmp_path / "traj_slam.tum"
    res = runner.invoke(
        app, ["slam", str(euroc_micro), "--vio", str(tmp_path / "traj.tum"), "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    slam = read_tum(out)
    assert np.array_equal(slam.t_ns, vio.t_ns)
    assert np.allclose(slam.p_world_body, vio.p_world_body, atol=1e-9)
    loops = json.loads((tmp_path / "traj_slam.loops.json").read_text())
    assert loops["accepted"] == [] and loops["keyframes"] >= 1
    assert (tmp_path / "traj_slam.g2o").is_file() and (tmp_path / "traj_slam.keyframes.tum").is_file()
    assert (tmp_path / "traj_slam.png").stat().st_size > 10_000


def test_slam_command_names_a_bad_trajectory_file(euroc_micro, tmp_path):
    bad = tmp_path / "traj.tum"
    bad.write_text("1403715273.262142976 0 0 0 0 0 0 1\n1403715273.312143104 nan 0 0 0 0 0 1\n")
    res = runner.invoke(app, ["slam", str(euroc_micro), "--vio", str(bad), "--out", str(tmp_path / "o.tum")])
    assert res.exit_code == 2
    assert "traj.tum" in res.output and "line 2" in res.output
    assert not (tmp_path / "o.tum").exists()


def test_slam_command_names_a_missing_log(tmp_path):
    (tmp_path / "traj.tum").write_text("1 0 0 0 0 0 0 1\n")
    res = runner.invoke(app, ["slam", str(tmp_path / "nolog"), "--vio", str(tmp_path / "traj.tum")])
    assert res.exit_code == 2 and "nolog" in res.output


def test_vocab_train_command_writes_a_loadable_vocabulary(euroc_micro, tmp_path):
    out = tmp_path / "vocab.npz"
    res = runner.invoke(
        app,
        ["vocab", "train", str(euroc_micro), "--out", str(out), "--words", "100", "--frame-step", "20", "-q"],
    )
    assert res.exit_code == 0, res.output
    v = Vocabulary.load(out)
    assert 50 <= len(v) <= 100 and v.sources == [str(euroc_micro)]
