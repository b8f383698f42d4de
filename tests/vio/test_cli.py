"""`bridgescan vio` and `bridgescan eval-traj`."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from bridgescan.cli import app
from flightlog import FlightLog, Trajectory, read_tum, write_tum


def test_vio_command_writes_trajectory_covariances_and_timings(euroc_short, tmp_path):
    out = tmp_path / "run" / "traj.tum"
    res = CliRunner().invoke(app, ["vio", str(euroc_short), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "real-time factor" in res.output
    traj = read_tum(out)
    assert len(traj) >= 25
    assert (out.parent / "traj.vio.npz").is_file() and (out.parent / "traj.timings.csv").is_file()
    cfg = tmp_path / "vio.yaml"
    cfg.write_text("msckf:\n  max_clones: 8\nzupt:\n  enabled: false\n")
    res = CliRunner().invoke(
        app, ["vio", str(euroc_short), "--out", str(tmp_path / "b.tum"), "--config", str(cfg), "-q"]
    )
    assert res.exit_code == 0, res.output
    bad = tmp_path / "bad.yaml"
    bad.write_text("msckf:\n  max_clonez: 8\n")
    res = CliRunner().invoke(app, ["vio", str(euroc_short), "--config", str(bad)])
    assert res.exit_code == 2 and "max_clonez" in res.output
    res = CliRunner().invoke(app, ["vio", str(euroc_short), "--config", str(cfg), "--print-options"])
    assert res.exit_code == 0
    (tmp_path / "all.yaml").write_text(res.output)
    from vio import VioOptions

    assert VioOptions.from_yaml(tmp_path / "all.yaml").msckf.max_clones == 8
    res = CliRunner().invoke(app, ["vio", str(tmp_path / "missing")])
    assert res.exit_code == 2 and "not found" in res.output


def test_eval_traj_json_against_a_log_and_a_tum_file(euroc_short, tmp_path):
    gt = FlightLog.open(euroc_short).groundtruth.trajectory.slice_time(0, 2**62)
    gt = Trajectory(gt.t_ns[:200], gt.p_world_body[:200], gt.q_world_body[:200])
    # An estimate that is the ground truth moved rigidly plus 1 cm of noise: APE after alignment ~ 1 cm.
    rng = np.random.default_rng(0)
    T = np.eye(4)
    T[:3, 3] = [5.0, -2.0, 1.0]
    est = Trajectory.from_matrices(gt.t_ns, T @ gt.matrices())
    est.p_world_body = est.p_world_body + rng.normal(0, 0.01 / np.sqrt(3), est.p_world_body.shape)
    write_tum(tmp_path / "est.tum", est)
    write_tum(tmp_path / "gt.tum", gt)
    res = CliRunner().invoke(
        app,
        [
            "eval-traj",
            str(tmp_path / "est.tum"),
            str(tmp_path / "gt.tum"),
            "--json",
            "--rpe-unit",
            "frames",
            "--rpe-delta",
            "20",
        ],
    )
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert 0.005 < d["ape_rmse_m"] < 0.015 and d["matched_poses"] == 200
    assert np.isfinite(d["rpe_trans_rmse_m"]) and d["rpe_unit"] == "frames"
    res = CliRunner().invoke(
        app, ["eval-traj", str(tmp_path / "est.tum"), str(tmp_path / "gt.tum"), "--no-align", "--json"]
    )
    assert json.loads(res.output)["ape_rmse_m"] > 5.0
    res = CliRunner().invoke(app, ["eval-traj", str(tmp_path / "est.tum"), str(euroc_short)])
    assert res.exit_code == 0 and "APE RMSE" in res.output
    res = CliRunner().invoke(app, ["eval-traj", str(tmp_path / "nope.tum"), str(tmp_path / "gt.tum")])
    assert res.exit_code == 2 and "not found" in res.output
