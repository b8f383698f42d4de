"""A defect the map's coverage cuts is marked at the coverage edge (registration/coverage.py), and
the evaluation leaves such defects out of its error figures and places a crack region by the part
of the crack it covers (registration/evaluate.py)."""

import numpy as np
from scipy.spatial import cKDTree

from flightlog import DefectTruth
from registration.config import CoverageConfig
from registration.coverage import (
    at_coverage_edge,
    longest_gap,
    mapped_on_plane,
    ring_mapped,
    ring_points_uv,
)
from registration.evaluate import (
    Evaluation,
    EvaluationConfig,
    Match,
    crack_part_centroid,
    mapped_share,
    summarize,
)
from registration.relief import plane_of
from tests.registration.test_evaluate import _crack, _face_without_disc, _round_spall, _seen_cells


def _disc(x_m: float, radius_m: float, n: int = 48) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([x_m + radius_m * np.cos(a), radius_m * np.sin(a), np.zeros(n)], axis=1)


def _face(x0: float, x1: float, hole_at: tuple[float, float] | None = None, hole_m: float = 0.03) -> cKDTree:
    """Classified map cells on a 1 cm grid of the face z = 0 from x0 to x1 (m), 60 cm high; a
    hole `hole_m` across at `hole_at` (a patch of the face no view matched)."""
    xs, ys = np.meshgrid(np.arange(x0, x1 + 1e-9, 0.01), np.arange(-0.3, 0.301, 0.01))
    keep = (
        np.ones(xs.shape, bool)
        if hole_at is None
        else np.hypot(xs - hole_at[0], ys - hole_at[1]) > hole_m / 2
    )
    return cKDTree(np.stack([xs[keep], ys[keep], np.zeros(keep.sum())], axis=1))


def _share(*args) -> float:
    return ring_mapped(*args)[0]


def test_the_ring_runs_its_distance_outside_the_outline():
    outline = _disc(0.0, 0.10)[:, :2]
    ring = ring_points_uv(outline, 0.04, 0.01)
    r = np.hypot(ring[:, 0], ring[:, 1])
    assert np.all(np.abs(r - 0.14) <= 0.006)  # half a ring step of raster
    spacing = np.linalg.norm(np.diff(ring, axis=0), axis=1)
    assert len(ring) >= 0.8 * 2 * np.pi * 0.14 / 0.01 and np.median(spacing) <= 0.012
    assert np.ptp(np.arctan2(ring[:, 1], ring[:, 0])) > 6.0  # all the way round


def test_a_spall_the_map_cuts_is_at_the_coverage_edge():
    cfg = CoverageConfig()
    face = _face(-0.6, 0.3, hole_at=(-0.16, 0.0))  # the map ends at x = 0.3 m
    normal = np.array([0.0, 0.0, 1.0])
    whole = _disc(0.0, 0.10)  # 16 cm of face around it on the map, a small hole under its ring
    assert _share(whole, normal, np.zeros(3), face, cfg) >= 0.95
    cut = _disc(0.25, 0.10)  # its mapped part: it runs on past the map's edge
    share = _share(cut, normal, np.array([0.25, 0, 0]), face, cfg)
    assert share < cfg.min_share
    # a region is made of map cells: where the map cuts it, its outline runs along the map's edge
    assert _share(_disc(0.20, 0.10), normal, np.array([0.2, 0, 0]), face, cfg) < cfg.min_share
    # an outline 3 cm short of the edge: whole (the ring, 4 cm out, is within 2 cm of the map)
    assert _share(_disc(0.17, 0.10), normal, np.array([0.17, 0, 0]), face, cfg) >= cfg.min_share
    # another surface 5 cm in front of the face does not map the face's ring
    off = cKDTree(face.data + np.array([0.0, 0.0, 0.05]))
    assert _share(whole, normal, np.zeros(3), off, cfg) == 0.0


def test_the_share_of_a_true_defect_the_map_has():
    cfg = EvaluationConfig()
    crack = _crack(1.0)
    assert mapped_share(crack, _seen_cells(-0.1, 1.1), cfg) > 0.99
    half = mapped_share(crack, _seen_cells(-0.1, 0.5), cfg)  # 3 cm tolerance past the edge
    assert 0.5 <= half <= 0.56
    # a map whose face the trajectory put 3.5 cm off the true one (its cells along the crack): whole;
    # another surface 10 cm in front of it maps none of it
    for offset_m, share in ((0.035, 1.0), (0.10, 0.0)):
        moved = cKDTree(_seen_cells(-0.1, 1.1).data + np.array([0.0, 0.0, offset_m]))
        assert mapped_share(crack, moved, cfg) == share
    spall = _round_spall(0.0)  # 6 cm across: the ring runs 10 cm from its centre
    assert mapped_share(spall, _face(-0.3, 0.3), cfg) == 1.0
    assert 0.4 < mapped_share(spall, _face(-0.3, -0.015), cfg) < 0.6  # the map stops at its middle
    # its cavity unmapped (walls and floor no view matched), the face around it mapped: whole
    assert mapped_share(spall, _face_without_disc(0.06), cfg) == 1.0
    # a map whose face the trajectory put 2.5 cm off the true one still has its surroundings
    off = cKDTree(_face(-0.3, 0.3).data + np.array([0.0, 0.0, 0.025]))
    assert mapped_share(spall, off, cfg) == 1.0
    assert mapped_share(spall, None, cfg) == 0.0


def test_defects_cut_by_the_coverage_count_for_recall_but_not_for_the_errors():
    def spall(tid: str, area: float, cut: bool, flagged: bool) -> Match:
        m = Match(tid, "spalling", True, True, region_id="S" + tid, position_error_m=0.01)
        m.area_rel_error, m.cut_by_coverage, m.flagged_at_edge = area, cut, flagged
        return m

    matches = [
        spall("a", 0.02, False, False),
        spall("b", -0.04, False, False),
        spall("c", -0.86, True, True),  # 40% of it mapped: its area is a lower bound
        Match("d", "spalling", True, False),  # missed
    ]
    matches[2].position_error_m = 0.07
    s = summarize(Evaluation(matches, [], 10.0))["spalling"]
    assert s["recall"] == 0.75 and s["found"] == 3
    assert s["cut_by_coverage"] == 1 and s["cut_flagged"] == 1 and s["whole_flagged"] == 0
    assert s["area_rel_error_median"] == 0.03
    assert s["position_error_m_max"] == 0.01


def test_a_curved_crack_is_placed_by_the_centroid_of_the_part_a_region_covers():
    """An arc of a crack: its centroid lies 9 cm off its line. A region over it, placed right, is
    0 cm off; over half of it, compared with about that half; shifted 3 cm, 3 cm off."""
    a = np.linspace(0, np.pi, 200)
    line = np.stack([0.3 * np.cos(a), 0.3 * np.sin(a), np.zeros_like(a)], axis=1)
    crack = DefectTruth(
        "c", "crack", "pier1", line.mean(0).tolist(), [0, 0, 1], 0.001, 0.94, polylines_world=[line.tolist()]
    )
    cells = line[::4]
    centroid = cells.mean(axis=0)
    assert cKDTree(line).query(centroid)[0] > 0.08  # the old rule's reading
    part = crack_part_centroid(crack, cells, 0.05)
    assert np.linalg.norm(centroid - part) < 0.005
    half = cells[: len(cells) // 2]
    # (the part runs on near_m past the half's end: 2.4 cm here, against 9 cm to the whole's centroid)
    assert np.linalg.norm(half.mean(axis=0) - crack_part_centroid(crack, half, 0.05)) < 0.03
    shift = np.array([0.0, 0.03, 0.0])
    part = crack_part_centroid(crack, cells + shift, 0.05)
    assert 0.02 < np.linalg.norm(centroid + shift - part) < 0.04
    assert crack_part_centroid(crack, cells + np.array([0, 0, 0.5]), 0.05) is None


def test_the_longest_unmapped_stretch_of_a_closed_ring():
    assert longest_gap(np.array([1, 0, 0, 1, 0, 1], bool)) == 2
    assert longest_gap(np.array([0, 0, 1, 1, 0, 0, 0], bool)) == 5  # round the ring's end
    assert longest_gap(np.ones(4, bool)) == 0 and longest_gap(np.zeros(4, bool)) == 4


def _band(x0: float, x1: float, half_width_m: float = 0.01) -> np.ndarray:
    """A crack region's outline: a band along x on the face z = 0."""
    w = half_width_m
    return np.array([[x0, -w, 0], [x1, -w, 0], [x1, w, 0], [x0, w, 0]])


def test_a_crack_the_map_cuts_at_one_end_leaves_a_long_stretch_of_its_ring_unmapped():
    """Its ring runs along both long sides of the band: the end cap off the map is a small share of
    it, so the share alone passes it; the stretch does not."""
    cfg = CoverageConfig()
    face = _face(-0.6, 0.3, hole_at=(0.0, 0.05), hole_m=0.065)  # the map ends at x = 0.3 m
    normal = np.array([0.0, 0.0, 1.0])
    cut = _band(-0.5, 0.29)  # its region ends at the map's edge
    share, gap = ring_mapped(cut, normal, np.array([-0.1, 0, 0]), face, cfg)
    assert share >= cfg.min_share and gap >= cfg.max_gap_m and at_coverage_edge(share, gap, cfg)
    assert not at_coverage_edge(share, gap, cfg.model_copy(update={"max_gap_m": None}))
    whole = _band(-0.5, 0.15)  # ends 15 cm inside the map; the hole on its ring leaves a short gap
    share, gap = ring_mapped(whole, normal, np.array([-0.18, 0, 0]), face, cfg)
    assert share >= cfg.min_share and 0 < gap < cfg.max_gap_m and not at_coverage_edge(share, gap, cfg)
    assert ring_mapped(np.zeros((0, 3)), normal, np.zeros(3), face, cfg) == (0.0, float("inf"))


def test_a_point_is_mapped_by_a_cell_off_the_plane_but_not_by_one_beside_it():
    """A map a trajectory error set 4 cm off the face still maps it; 4 cm along the face it does not."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    cells = cKDTree(np.array([[0.0, 0.0, 0.04], [1.0, 0.04, 0.0]]))
    points = plane.to_2d(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.5, 0.0]]))
    assert mapped_on_plane(points, plane, cells, 0.03, 0.06).tolist() == [True, False, False]
    assert mapped_on_plane(points, plane, cells, 0.05, 0.06).tolist() == [True, True, False]
    assert mapped_on_plane(points, plane, cells, 0.03, 0.03).tolist() == [False, False, False]
