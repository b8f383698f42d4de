"""The depth-edge detector (Canny seeds, region growing, step test, slit removal) against the Sobel
baseline on a noisy depth image with a known raised block, a smooth bowl and a narrow slit."""

import numpy as np

from registration.config import GeometricConfig
from registration.geometric import detect_depth_edges, edge_precision, sobel_edges, true_steps


def _scene(seed: int):
    rng = np.random.default_rng(seed)
    H, W = 240, 320
    gt = np.full((H, W), 1.5, np.float32)
    gt[60:140, 80:200] -= 0.012  # a block standing 12 mm proud: true step edges
    yy, xx = np.mgrid[:H, :W]
    r = np.hypot(xx - 250, yy - 180)
    gt += np.where(r < 30, 0.02 * (1 - (r / 30) ** 2), 0).astype(np.float32)  # a smooth bowl: no step
    gt[:, 40:43] += 0.015  # a slit 3 px wide
    noisy = gt + rng.normal(0, 0.003, gt.shape).astype(np.float32)
    speckle = rng.random(gt.shape) < 0.02
    noisy[speckle] += rng.normal(0, 0.02, int(speckle.sum())).astype(np.float32)
    noisy[rng.random(gt.shape) < 0.05] = np.nan  # stereo holes
    truth = true_steps(gt, 0.006)
    truth[:, 36:47] = False  # the slit's edges are not steps of the surface
    return noisy, truth


def test_geometric_beats_sobel_precision():
    for seed in (0, 1, 2):
        depth, truth = _scene(seed)
        edges = detect_depth_edges(depth)
        p_geo, r_geo = edge_precision(edges.mask, truth)
        p_sobel, _ = edge_precision(sobel_edges(depth), truth)
        assert p_geo > 0.95 and r_geo > 0.8, (seed, p_geo, r_geo)
        assert p_geo > p_sobel + 0.2, (seed, p_geo, p_sobel)
        assert edges.steps_m and abs(np.median(edges.steps_m) - 0.012) < 0.003


def test_thresholds_are_configurable():
    depth, _ = _scene(0)
    strict = detect_depth_edges(depth, GeometricConfig(step_m=0.02))  # above the 12 mm step
    assert not strict.mask.any()
    no_slit_removal = detect_depth_edges(depth, GeometricConfig(slit_max_width_px=0))
    slit_cols = no_slit_removal.mask[:, 30:50].any(axis=0).sum()
    assert slit_cols > 0 and not detect_depth_edges(depth).mask[:, 30:50].any()
