"""The length of a crack region's centreline on its plane raster.

A crack region's cells form a band several cells wide (the crack's pixels from many views, each
cast with its own pose error), and the plain skeleton of such a band grows a side branch at every
bump of its edge, an arm wherever a few views' pixels stray, and a loop round every pinhole: read as
the crack's length, the demo's 1.25 m crack in a 6 cm band measured 2.9 m. Here the skeleton is a
graph (networkx): each piece's trunk is its longest path, its links weighed by the band's
half-width (so that it keeps to the band's thick middle), and a side branch counts only where it
is longer than `branch_radii` half-widths of the band (the distance transform's 90th percentile on
the skeleton) plus the spur: shorter ones are pruned, shortest first, until none is. Holes smaller
than a disc of the band's half-width are filled first, and pieces shorter than two spurs are
dropped unless they are all there is. The trunk runs to the band's ends, not to the centres of its
end caps: a band ends where the crack tapers below a pixel, near its tips (cutting a half-width
off each end read the oracle scans' cracks 3% shorter still, README). Lengths are along the
8-connected links with Kulpa's weights, as in `registration.raster.skeleton_length_px`.

Not told apart: a real branch shorter than the test (one of the oracle scans' branches, 8 cm off a
2-4 cm band, is dropped) and an arm at the band's very end, which reads as the crack's
continuation.
"""

from __future__ import annotations

import cv2
import networkx as nx
import numpy as np

from registration.raster import KULPA_DIAG, KULPA_ORTH, thin


def fill_small_holes(mask: np.ndarray, max_area_px: float) -> np.ndarray:
    """The mask with its holes (4-connected background pieces not touching the border) of at most
    `max_area_px` pixels filled."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    background = np.pad(1 - m, 1, constant_values=1)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(background, connectivity=4)
    outside = labels[0, 0]
    small = [j for j in range(1, n) if j != outside and stats[j, cv2.CC_STAT_AREA] <= max_area_px]
    out = m.copy()
    if small:
        out[np.isin(labels[1:-1, 1:-1], small)] = 1
    return out


def skeleton_graph(skel: np.ndarray) -> nx.Graph:
    """The skeleton's pixels (row, col) linked to their 8-neighbours, weighted by Kulpa's weights;
    a diagonal link only where no orthogonal pair of links already joins its two pixels."""
    s = np.asarray(skel) > 0
    g = nx.Graph()
    rows, cols = np.nonzero(s)
    g.add_nodes_from(zip(rows.tolist(), cols.tolist(), strict=True))
    h, w = s.shape

    def on(r: int, c: int) -> bool:
        return 0 <= r < h and 0 <= c < w and bool(s[r, c])

    for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
        for dr, dc in ((0, 1), (1, 0)):
            if on(r + dr, c + dc):
                g.add_edge((r, c), (r + dr, c + dc), weight=KULPA_ORTH)
        for dc in (1, -1):
            if on(r + 1, c + dc) and not (on(r, c + dc) or on(r + 1, c)):
                g.add_edge((r, c), (r + 1, c + dc), weight=KULPA_DIAG)
    return g


def _terminal_branches(g: nx.Graph) -> list[tuple[float, list, tuple]]:
    """(length, pixels from the end up to but not including the junction, junction) of every branch
    that runs from an end pixel (degree 1) to a junction (degree 3 or more)."""
    out = []
    for end in (v for v, d in g.degree() if d == 1):
        path, length, prev, cur = [end], 0.0, None, end
        while True:
            nxt = [u for u in g.neighbors(cur) if u != prev]
            if len(nxt) != 1:
                break  # an isolated pixel, or the far end of a plain line
            length += g.edges[cur, nxt[0]]["weight"]
            prev, cur = cur, nxt[0]
            if g.degree(cur) >= 3:
                out.append((length, path, cur))
                break
            if g.degree(cur) == 1:
                break  # a plain line: no junction
            path.append(cur)
    return out


def _trunk_ends(g: nx.Graph, radius: np.ndarray) -> set:
    """The two ends of each connected piece's trunk: its longest path with each link weighed by the
    band's half-width there (a double sweep of shortest paths), so that the trunk keeps to the
    band's thick middle and a thin arm near its end does not become its end."""

    def weight(u, v, d) -> float:
        return d["weight"] * 0.5 * (float(radius[u]) + float(radius[v]))

    out = set()
    for piece in nx.connected_components(g):
        dist = nx.single_source_dijkstra_path_length(g, next(iter(piece)), weight=weight)
        a = max(dist, key=dist.get)
        dist = nx.single_source_dijkstra_path_length(g, a, weight=weight)
        out |= {a, max(dist, key=dist.get)}
    return out


def _radius(mask: np.ndarray) -> np.ndarray:
    """Each pixel's distance to the band's edge (pixels; the raster's border counts as edge)."""
    return cv2.distanceTransform(np.pad(mask, 1), cv2.DIST_L2, 5)[1:-1, 1:-1]


def centreline_length_px(mask: np.ndarray, spur_px: float, branch_radii: float = 5.0) -> float:
    """Length (pixels) of the centreline of the band `mask` (uint8 0/1): its skeleton's trunks
    (each piece's longest path, weighed by the band's width) and the side branches longer than
    `branch_radii` half-widths of the band plus `spur_px`; pieces shorter than two spurs count only
    when they are all there is."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    if not m.any():
        return 0.0
    skel = thin(m)
    half_width = float(np.percentile(_radius(m)[skel > 0], 90)) if skel.any() else 0.0
    m = fill_small_holes(m, np.pi * half_width**2)
    radius, skel = _radius(m), thin(m)
    g = skeleton_graph(skel)
    trunk_ends = _trunk_ends(g, radius)
    min_branch = branch_radii * half_width + spur_px
    while True:
        spurs = [b for b in _terminal_branches(g) if b[0] < min_branch and b[1][0] not in trunk_ends]
        if not spurs:
            break
        g.remove_nodes_from(min(spurs, key=lambda b: b[0])[1])
    lengths = sorted((g.subgraph(c).size(weight="weight") for c in nx.connected_components(g)), reverse=True)
    if not lengths:
        return 0.0
    return float(lengths[0] + sum(x for x in lengths[1:] if x >= 2 * spur_px))
