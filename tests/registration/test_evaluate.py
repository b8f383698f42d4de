"""The evaluation's in-view rule: what counts as a defect the flight could have found."""

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from flight.mission.qgc_plan import PlanFileError
from flightlog import DefectTruth
from registration.evaluate import EvaluationConfig, in_view, plan_standoff_m, seen_length_m, views_within_gsd
from registration.vote import ViewRecord


def _crack(length_m: float = 1.0) -> DefectTruth:
    x = np.arange(0.0, length_m + 1e-9, 0.005)
    line = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    return DefectTruth(
        "c",
        "crack",
        "pier1",
        [length_m / 2, 0, 0],
        [0, 0, 1],
        0.001,
        length_m,
        polylines_world=[line.tolist()],
    )


def _seen_cells(x0: float, x1: float) -> cKDTree:
    """Map cells seen by enough views: a 1 cm grid on the face from x0 to x1 (m), 10 cm high."""
    xs, ys = np.meshgrid(np.arange(x0, x1 + 1e-9, 0.01), np.arange(-0.05, 0.051, 0.01))
    return cKDTree(np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1))


def test_a_crack_is_in_view_only_where_a_reportable_length_of_it_is_seen():
    cfg = EvaluationConfig()
    crack = _crack()
    # the map's edge 2 cm short of the crack's end: its last vertices are within the 3 cm tolerance,
    # but only ~1 cm of the crack lies there, shorter than any crack registration reports
    edge = _seen_cells(-0.30, -0.02)
    assert 0.0 < seen_length_m(crack, edge, cfg.view_tol_m) < cfg.min_crack_in_view_m
    assert not in_view(crack, edge, cfg)
    # 10 cm of it on the seen map
    part = _seen_cells(0.40, 0.50)
    assert 0.10 <= seen_length_m(crack, part, cfg.view_tol_m) <= 0.17
    assert in_view(crack, part, cfg)
    assert not in_view(crack, None, cfg)


def test_a_crack_is_in_view_only_where_its_seen_part_is_wide_enough():
    cfg = EvaluationConfig()
    crack = _crack()
    n = len(crack.polylines_world[0])
    # 2 mm wide over its first half, a 0.5 mm tail over the second (the scope: 1 mm)
    crack.widths_m = [np.where(np.arange(n) < n // 2, 0.002, 0.0005).tolist()]
    crack.max_width_m = 0.002
    wide, tail = _seen_cells(0.10, 0.30), _seen_cells(0.70, 0.90)
    assert seen_length_m(crack, tail, cfg.view_tol_m) >= 0.2  # seen, but thin there
    assert seen_length_m(crack, tail, cfg.view_tol_m, min_width_m=cfg.min_crack_width_m) == 0.0
    assert not in_view(crack, tail, cfg)
    assert seen_length_m(crack, wide, cfg.view_tol_m, min_width_m=cfg.min_crack_width_m) >= 0.2
    assert in_view(crack, wide, cfg)
    crack.widths_m = []  # a truth without widths: its whole length counts
    assert in_view(crack, tail, cfg)


def test_a_spall_is_in_view_within_its_depth_of_the_map():
    cfg = EvaluationConfig()
    cells = _seen_cells(-0.2, 0.2)
    spall = DefectTruth("s", "spalling", "pier1", [0, 0, 0.045], [0, 0, 1], 0.01, 0.1, max_depth_m=0.02)
    assert in_view(spall, cells, cfg)  # the map is the cavity's floor: 3 cm + 2 cm of depth
    spall.centroid_world = [0, 0, 0.06]
    assert not in_view(spall, cells, cfg)


def _round_spall(x_m: float, radius_m: float = 0.06) -> DefectTruth:
    a = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    outline = np.stack([x_m + radius_m * np.cos(a), radius_m * np.sin(a), np.zeros_like(a)], axis=1)
    return DefectTruth(
        "s", "spalling", "pier1", [x_m, 0, 0], [0, 0, 1], np.pi * radius_m**2, 2 * radius_m,
        outline_world=outline.tolist(), max_depth_m=0.01,
    )  # fmt: skip


def _face_without_disc(radius_m: float) -> cKDTree:
    """Seen cells on a 1 cm grid of the face, none within `radius_m` of the origin."""
    xs, ys = np.meshgrid(np.arange(-0.15, 0.151, 0.01), np.arange(-0.15, 0.151, 0.01))
    keep = np.hypot(xs, ys) >= radius_m
    return cKDTree(np.stack([xs[keep], ys[keep], np.zeros(keep.sum())], axis=1))


def test_a_spall_is_in_view_where_the_map_shows_most_of_its_opening():
    """A 12 cm spall whose map has a hole over its middle (its floor unmapped, or the map shifted
    by the trajectory) is in view when the cells around cover most of its opening; cells around
    its rim only do not make it so."""
    cfg = EvaluationConfig()
    spall = _round_spall(0.0)
    holed = _face_without_disc(0.045)  # cells 1.5 cm around cover 61% of the opening
    assert holed.query(spall.centroid_world)[0] > cfg.view_tol_m + spall.max_depth_m
    assert not in_view(spall, holed, EvaluationConfig(min_opening_seen=1.1))  # the centroid rule alone
    assert in_view(spall, holed, cfg)
    rim = _face_without_disc(0.065)  # cells beyond its outline: they cover 11% of it
    assert not in_view(spall, rim, cfg)
    assert in_view(spall, rim, EvaluationConfig(min_opening_seen=0.1))
    above = cKDTree(holed.data + np.array([0.0, 0.0, 0.05]))  # 5 cm off the face: another surface
    assert not in_view(spall, above, cfg)


def _view(index: int, cells: list[int], range_m: list[float]) -> ViewRecord:
    return ViewRecord(
        index,
        index,
        np.eye(4),
        np.array(cells, np.int32),
        np.ones(len(cells), np.int32),
        np.array(range_m, np.float32),
        np.zeros((0, 4)),
        np.zeros(0, np.int64),
    )


def test_views_count_towards_the_planned_gsd_by_their_range_at_each_cell():
    focal_px = 229.3
    planned = 1.166 / focal_px  # the demo plan's standoff in its half-resolution camera
    views = [
        _view(0, [0, 1, 2], [1.1, 1.3, 3.5]),  # cell 2 seen from 3.5 m: 15 mm/px
        _view(1, [0, 1, 2], [1.2, 1.9, 3.2]),  # cell 1 at 1.9 m: 8.3 mm/px, beyond 1.5 x planned
        _view(2, [2, 3], [3.0, 1.0]),
    ]
    n = views_within_gsd(views, 5, focal_px, 1.5 * planned)
    assert n.tolist() == [2, 1, 0, 1, 0]
    assert views_within_gsd(views, 5, focal_px, 1.0).tolist() == [2, 2, 3, 1, 0]


def test_the_planned_standoff_comes_from_the_mission_plan(tmp_path):
    mission = {"version": 2, "items": [], "plannedHomePosition": [40.8, -73.9, 20.0]}
    plan: dict = {"fileType": "Plan", "mission": mission}
    path = tmp_path / "mission.plan"
    path.write_text(json.dumps(plan))
    assert plan_standoff_m(path) is None  # a plan from elsewhere (QGroundControl): no GSD limit
    plan["bridgescan"] = {"summary": {"gsd_mm": 3.0, "standoff_m": 1.166}}
    path.write_text(json.dumps(plan))
    assert plan_standoff_m(path) == pytest.approx(1.166)
    assert plan_standoff_m(None) is None
    path.write_text(json.dumps(plan)[:-20])
    with pytest.raises(PlanFileError, match=r"mission\.plan"):
        plan_standoff_m(path)


def _looking_down(p_world, tilt_about_x_deg: float = 0.0) -> np.ndarray:
    """A camera pose above the face z = 0, looking down at it (camera x along world x)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    tilt = Rotation.from_euler("x", tilt_about_x_deg, degrees=True).as_matrix()
    T[:3, :3] = tilt @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = p_world
    return T


def test_the_trajectory_share_of_a_position_error_is_the_shift_its_poses_put_on_the_defect():
    """A view's estimated pose moved along the face by 3 cm puts the defect's texture 3 cm off (a
    crack's along it too: its position is its covered part's centroid), a 1 degree tilt at 2 m
    3.5 cm; a view from behind the face sees none."""
    from flightlog import CameraCalibration, Trajectory
    from registration.evaluate import pose_shift_m, true_camera_poses

    cam = CameraCalibration(np.eye(4), (200, 160), (150.0, 150.0, 100.0, 80.0))
    spall = DefectTruth("s", "spalling", "pier1", [0.5, 0, 0], [0, 0, 1], 0.01, 0.1)
    crack = _crack(1.0)  # along x through (0.5, 0, 0)
    true_pose = _looking_down([0.5, 0.0, 2.0])
    gt = Trajectory.from_matrices(np.array([0, 10**9]), np.stack([true_pose, true_pose]))

    def shift(d, T_est, T_true=true_pose):
        truth = Trajectory.from_matrices(np.array([0, 10**9]), np.stack([T_true, T_true]))
        view = _view(0, [], [])
        view.t_ns, view.T_world_cam = 5 * 10**8, T_est
        poses = true_camera_poses([view], truth, np.eye(4))
        np.testing.assert_allclose(poses[0], T_true, atol=1e-12)
        return pose_shift_m(d, [view], poses, cam, np.eye(4))

    assert shift(spall, true_pose) == pytest.approx(0.0, abs=1e-9)
    assert shift(crack, true_pose) == pytest.approx(0.0, abs=1e-9)
    across = _looking_down([0.5, 0.03, 2.0])
    along = _looking_down([0.53, 0.0, 2.0])
    assert shift(spall, across) == pytest.approx(0.03, abs=1e-6)
    assert shift(spall, along) == pytest.approx(0.03, abs=1e-6)
    assert shift(crack, across) == pytest.approx(0.03, abs=1e-6)
    assert shift(crack, along) == pytest.approx(0.03, abs=1e-6)
    assert shift(spall, _looking_down([0.5, 0.0, 2.0], 1.0)) == pytest.approx(
        2.0 * np.tan(np.radians(1.0)), rel=1e-3
    )
    behind = _looking_down([0.5, 0.0, -2.0])
    behind[:3, :3] = behind[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # looking up at the face's back
    assert shift(spall, behind, behind) is None
    assert pose_shift_m(spall, [], {}, cam, np.eye(4)) is None
    late = _view(1, [], [])
    late.t_ns, late.T_world_cam = 2 * 10**9, across  # after the ground truth ends: no true pose
    assert true_camera_poses([late], gt, np.eye(4)) == {}
    assert pose_shift_m(spall, [late], true_camera_poses([late], gt, np.eye(4)), cam, np.eye(4)) is None
