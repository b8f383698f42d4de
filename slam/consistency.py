"""Pairwise consistency maximisation (PCM, Mangelson et al. 2018, as in Kimera-RPGO).

Two loops (j1 -> i1) and (j2 -> i2) are consistent when the cycle
Z_a * O(i1 -> i2) * Z_b^-1 * O(j2 -> j1) is the identity within its covariance
(chi-square on the Mahalanobis distance of its log). Each loop must also agree with the
odometry between its own key frames. The accepted loops are the largest set of mutually
consistent loops: a maximum clique of the consistency graph (networkx, exact up to a
size, greedy beyond), updated incrementally.
"""

from __future__ import annotations

import networkx as nx
from gtsam import Pose3

from slam.config import BackendConfig
from slam.drift import OdometryChain
from slam.poses import compose_cov, inverse_cov, mahalanobis2, pose_error
from slam.verification import LoopMeasurement


def odometry_consistency2(loop: LoopMeasurement, chain: OdometryChain) -> float:
    """Squared Mahalanobis distance between the loop and the odometry between its key frames."""
    D, cov_D = chain.relative(loop.old_id, loop.query_id)
    return mahalanobis2(pose_error(D, loop.T_old_query), cov_D + loop.covariance)


def pairwise_consistency2(a: LoopMeasurement, b: LoopMeasurement, chain: OdometryChain) -> float:
    """Squared Mahalanobis distance of the cycle a, odometry(i_a -> i_b), b^-1, odometry(j_b -> j_a)."""
    O_i, cov_Oi = chain.relative(a.query_id, b.query_id)
    O_j, cov_Oj = chain.relative(b.old_id, a.old_id)
    C1 = a.T_old_query.compose(O_i)
    cov1 = compose_cov(a.T_old_query, a.covariance, O_i, cov_Oi)
    Zb_inv = b.T_old_query.inverse()
    C2 = C1.compose(Zb_inv)
    cov2 = compose_cov(C1, cov1, Zb_inv, inverse_cov(b.T_old_query, b.covariance))
    C3 = C2.compose(O_j)
    cov3 = compose_cov(C2, cov2, O_j, cov_Oj)
    return mahalanobis2(pose_error(Pose3(), C3), cov3)


class PairwiseConsistency:
    """Keeps the consistency graph of all loops seen and a maximum clique of it, incrementally.

    When loop v arrives, the new maximum clique either is the old one, or contains v and
    lies within v's neighbours: omega(G + v) = max(omega(G), 1 + omega(G[N(v)])). If v is
    consistent with the whole current clique it simply joins it.
    """

    def __init__(self, chain: OdometryChain, cfg: BackendConfig | None = None):
        self.chain = chain
        self.cfg = cfg or BackendConfig()
        self.loops: list[LoopMeasurement] = []
        self.graph = nx.Graph()
        self.rejected_by_odometry: set[int] = set()
        self._clique: set[int] = set()

    def add(self, loop: LoopMeasurement) -> int:
        """Add a loop; returns its index. Edges to earlier loops are computed once."""
        k = len(self.loops)
        self.loops.append(loop)
        if odometry_consistency2(loop, self.chain) > self.cfg.pcm_odometry_chi2_6dof:
            self.rejected_by_odometry.add(k)
            return k
        self.graph.add_node(k)
        for other in list(self.graph.nodes):
            if (
                other != k
                and pairwise_consistency2(self.loops[other], loop, self.chain) <= self.cfg.pcm_chi2_6dof
            ):
                self.graph.add_edge(other, k)
        self._update_clique(k)
        return k

    def _update_clique(self, v: int) -> None:
        neighbours = set(self.graph.neighbors(v))
        if self._clique <= neighbours:
            self._clique = self._clique | {v}
            return
        if len(neighbours) < len(self._clique):
            return  # a clique through v has at most |N(v)| + 1 <= |C| members
        adjacency = {n: set(self.graph.neighbors(n)) & neighbours for n in neighbours}
        if len(neighbours) <= self.cfg.pcm_exact_max_loops:
            best, _ = nx.max_weight_clique(nx.Graph(adjacency), weight=None)
            best = set(best)
        else:
            best = _greedy_clique(adjacency)
        if len(best) + 1 > len(self._clique):
            self._clique = best | {v}

    def inliers(self) -> set[int]:
        """Indices of the loops in the maximum consistent set (a lone loop is not enough)."""
        return set(self._clique) if len(self._clique) >= 2 else set()


def _greedy_clique(adjacency: dict[int, set[int]], n_seeds: int = 10) -> set[int]:
    """A large clique grown greedily from the highest-degree nodes (heuristic, as Kimera-RPGO's default)."""
    best: set[int] = set()
    for seed in sorted(adjacency, key=lambda n: -len(adjacency[n]))[:n_seeds]:
        clique, cand = {seed}, set(adjacency[seed])
        while cand:
            n = max(cand, key=lambda c: (len(adjacency[c] & cand), -c))
            clique.add(n)
            cand &= adjacency[n]
        if len(clique) > len(best):
            best = clique
    return best
