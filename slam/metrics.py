"""Trajectory error (evo) and loop-detection scores against ground truth."""

from __future__ import annotations

import copy
from collections.abc import Iterable

import numpy as np

from flightlog import Trajectory


def ate_rmse_m(estimate: Trajectory, reference: Trajectory, align: bool = True) -> float:
    """Absolute trajectory error (RMSE of translation, m) after SE(3) Umeyama alignment, via evo.

    The estimate is sampled at the reference's times within its span (interpolated).
    """
    from evo.core import metrics

    t = reference.t_ns[(reference.t_ns >= estimate.t_ns[0]) & (reference.t_ns <= estimate.t_ns[-1])]
    if len(t) < 3:
        raise ValueError("estimate and reference overlap in fewer than 3 poses")
    est = estimate.interpolate(t).to_evo() if not np.array_equal(t, estimate.t_ns) else estimate.to_evo()
    ref_traj = reference if np.array_equal(t, reference.t_ns) else reference.interpolate(t)
    ref = ref_traj.to_evo()
    if align:
        est = copy.deepcopy(est)
        est.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(metrics.StatisticsType.rmse))


def precision_recall(
    detected: Iterable[tuple[int, int]], truth: Iterable[tuple[int, int]], tolerance: int = 0
):
    """Precision and recall of detected key-frame pairs (old, query) against true pairs.

    A detection counts as true if a true pair lies within `tolerance` key frames in both
    indices; a true query key frame counts as recalled if any true detection covers it.
    """
    det = sorted({(int(a), int(b)) for a, b in detected})
    tru = sorted({(int(a), int(b)) for a, b in truth})
    if not tru:
        return (1.0 if not det else 0.0), 1.0
    tru_arr = np.asarray(tru)

    def near(pair):
        return np.any(
            (np.abs(tru_arr[:, 0] - pair[0]) <= tolerance) & (np.abs(tru_arr[:, 1] - pair[1]) <= tolerance)
        )

    true_det = [p for p in det if near(p)]
    precision = len(true_det) / len(det) if det else 1.0
    true_queries = {b for _, b in tru}
    recalled = {b for _, b in true_det}
    recall = len(recalled & true_queries) / len(true_queries)
    return precision, recall
