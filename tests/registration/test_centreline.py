"""The centreline length of a crack region's band (registration/centreline.py)."""

import cv2
import numpy as np
import pytest

from registration.centreline import centreline_length_px, fill_small_holes
from registration.raster import pruned_length_px, thin


def _wiggly_line(rng, n=60, step=6.0, x0=300.0, y0=150.0) -> np.ndarray:
    heading = np.pi / 2 + np.cumsum(rng.normal(0.0, 0.12, n))
    steps = step * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    start = np.array([x0, y0])
    return np.vstack([start, start + np.cumsum(steps, axis=0)])


def _length(line: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())


def _draw(mask: np.ndarray, line: np.ndarray, thickness: int) -> None:
    cv2.polylines(mask, [np.round(line).astype(np.int32)], False, 1, thickness)


@pytest.mark.parametrize("seed", range(6))
def test_a_wide_ragged_band_reads_its_centreline_not_its_edge(seed):
    """A 20 px band along a 350 px line, its edge bumped and armed (arms under 2 band widths), with
    pinholes: the length is the line's; the plain skeleton, less spurs, counts the arms too."""
    rng = np.random.default_rng(seed)
    line = _wiggly_line(rng)
    mask = np.zeros((600, 600), np.uint8)
    _draw(mask, line[2:-2], 20)  # its round caps end near the line's ends, as at a crack's tips
    for k in rng.choice(len(line) - 10, 24, replace=False) + 5:  # not at its ends: see the module
        tangent = line[k + 1] - line[k - 1]
        normal = np.array([-tangent[1], tangent[0]]) / np.linalg.norm(tangent)
        side = rng.choice([-1.0, 1.0])
        foot = line[k] + side * 9.0 * normal
        if rng.uniform() < 0.5:
            cv2.circle(mask, tuple(np.round(foot).astype(int)), int(rng.integers(3, 7)), 1, -1)
        else:  # an arm reaching 6 to 30 px beyond the edge
            tip = foot + side * rng.uniform(6.0, 30.0) * normal + rng.normal(0.0, 4.0, 2)
            _draw(mask, np.array([foot, tip]), 3)
    for k in rng.choice(len(line), 5, replace=False):
        cv2.circle(mask, tuple(np.round(line[k] + rng.normal(0, 3, 2)).astype(int)), 1, 0, -1)
    truth = _length(line)
    assert centreline_length_px(mask, 6) == pytest.approx(truth, rel=0.08)
    assert pruned_length_px(thin(mask), 6) > 1.25 * truth


def test_a_branch_longer_than_the_band_counts():
    rng = np.random.default_rng(3)
    main = _wiggly_line(rng, n=50)
    k = 25
    branch = main[k] + np.cumsum(np.tile([[6.0, 1.0]], (14, 1)), axis=0)  # ~85 px off the trunk
    branch = np.concatenate([main[k : k + 1], branch])
    mask = np.zeros((600, 600), np.uint8)
    _draw(mask, main, 4)
    _draw(mask, branch, 3)
    truth = _length(main) + _length(branch)
    assert centreline_length_px(mask, 6) == pytest.approx(truth, rel=0.08)


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 45.0, 80.0])
def test_a_thick_straight_line_keeps_its_length(angle_deg):
    m = np.zeros((300, 300), np.uint8)
    a = np.radians(angle_deg)
    d = 100 * np.array([np.cos(a), np.sin(a)])
    _draw(m, np.array([150 - d, 150 + d]), 5)
    assert centreline_length_px(m, 6) == pytest.approx(200.0, rel=0.06)


def test_a_closed_crack_counts_its_loop_and_small_pieces_only_when_alone():
    ring = np.zeros((200, 200), np.uint8)
    cv2.circle(ring, (100, 100), 60, 1, 3)
    assert centreline_length_px(ring, 6) == pytest.approx(2 * np.pi * 60, rel=0.06)
    with_dots = ring.copy()
    for x in (20, 30, 180):
        cv2.circle(with_dots, (x, 10), 2, 1, -1)  # specks: pieces shorter than two spurs
    assert centreline_length_px(with_dots, 6) == pytest.approx(centreline_length_px(ring, 6), abs=1e-9)
    short = np.zeros((50, 50), np.uint8)
    _draw(short, np.array([[20.0, 25.0], [28.0, 25.0]]), 2)  # a 8 px crack, alone
    assert 4.0 < centreline_length_px(short, 6) < 10.0
    assert centreline_length_px(np.zeros((10, 10), np.uint8), 6) == 0.0


def test_fill_small_holes_leaves_the_large_ones_and_the_outside():
    m = np.zeros((60, 60), np.uint8)
    m[10:50, 10:50] = 1
    m[20, 20] = 0  # a pinhole
    m[25:40, 25:40] = 0  # a large hole (225 px)
    f = fill_small_holes(m, 10)
    assert f[20, 20] == 1 and not f[30, 30] and not f[0, 0] and f.sum() == m.sum() + 1
