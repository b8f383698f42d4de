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


def test_a_spall_is_in_view_within_its_depth_of_the_map():
    cfg = EvaluationConfig()
    cells = _seen_cells(-0.2, 0.2)
    spall = DefectTruth("s", "spalling", "pier1", [0, 0, 0.045], [0, 0, 1], 0.01, 0.1, max_depth_m=0.02)
    assert in_view(spall, cells, cfg)  # the map is the cavity's floor: 3 cm + 2 cm of depth
    spall.centroid_world = [0, 0, 0.06]
    assert not in_view(spall, cells, cfg)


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
