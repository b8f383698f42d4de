"""Bridge elements as vertical prisms (boxes here) and their planar faces.

Every face has an origin corner and in-plane unit axes `e_u`, `e_v` (m) with
`e_u x e_v` = outward normal, so a point on it has surface coordinates
u = (p - origin) . e_u, v = (p - origin) . e_v. Textures and defects live in
these coordinates, which makes them identical between frames and cameras.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np

from sim.world.config import BridgeGeometry

GROUND_Z_M = 0.0


@dataclass(frozen=True)
class Element:
    """An axis-aligned box x0..x1, y0..y1, z0..z1 (m, world ENU)."""

    name: str
    kind: str  # pier | pier_cap | deck | girder | abutment
    x0: float
    x1: float
    y0: float
    y1: float
    z0: float
    z1: float
    inspect: bool = True

    def footprint(self) -> list[list[float]]:
        """Counter-clockwise footprint polygon in world x/y."""
        return [[self.x0, self.y0], [self.x1, self.y0], [self.x1, self.y1], [self.x0, self.y1]]

    def contains(self, p: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        p = np.atleast_2d(p)
        return (
            (p[:, 0] > self.x0 - margin_m)
            & (p[:, 0] < self.x1 + margin_m)
            & (p[:, 1] > self.y0 - margin_m)
            & (p[:, 1] < self.y1 + margin_m)
            & (p[:, 2] > self.z0 - margin_m)
            & (p[:, 2] < self.z1 + margin_m)
        )


@dataclass
class Face:
    """A planar rectangle of the world with its own texture (surface coordinates in m)."""

    index: int
    name: str  # e.g. "pier1/+y"
    element: str
    kind: str  # element kind, or ground | water | road | rebar
    material: str  # concrete | ground | water | road | rebar
    origin: np.ndarray  # (3,) corner at u = v = 0
    e_u: np.ndarray  # (3,) unit
    e_v: np.ndarray  # (3,) unit
    size_u_m: float
    size_v_m: float
    defect_host: bool = False  # may carry defects and distractors
    host_face: int = -1  # rebar: the face whose lighting it shares
    holes: list = field(default_factory=list)  # (spall) depressions cut into this face

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.e_u, self.e_v)

    def to_world(self, u: np.ndarray, v: np.ndarray, depth_m: np.ndarray | float = 0.0) -> np.ndarray:
        """World points (N, 3) at surface coordinates u, v, `depth_m` below the surface."""
        u, v = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
        d = np.broadcast_to(np.asarray(depth_m, dtype=np.float64), u.shape)
        return self.origin + u[..., None] * self.e_u + v[..., None] * self.e_v - d[..., None] * self.normal

    def to_surface(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(p_world, dtype=np.float64) - self.origin
        return q @ self.e_u, q @ self.e_v


def bridge_elements(b: BridgeGeometry) -> list[Element]:
    """Deck, girders, pier caps, piers, diaphragms and abutments of a girder bridge along world x."""
    x_a, x_b = b.center_x_m - b.length_m / 2, b.center_x_m + b.length_m / 2
    y_a, y_b = b.south_edge_y_m, b.south_edge_y_m + b.width_m
    y_mid = (y_a + y_b) / 2
    z_deck0 = b.deck_underside_z_m
    z_deck1 = z_deck0 + b.deck_thickness_m
    z_gird0 = z_deck0 - b.girder_depth_m
    z_cap0 = z_gird0 - b.cap_depth_m
    if z_cap0 <= GROUND_Z_M + 0.5:
        raise ValueError("bridge geometry: girders and pier caps leave no room for the piers")
    if b.cap_width_y_m > b.width_m + 1e-9:
        raise ValueError(
            f"bridge geometry: cap_width_y_m ({b.cap_width_y_m}) is wider than the deck ({b.width_m})"
        )
    els = [Element("deck", "deck", x_a, x_b, y_a, y_b, z_deck0, z_deck1)]
    span = b.length_m / (b.n_piers + 1)
    for i in range(b.n_piers):
        xc = x_a + span * (i + 1)
        els.append(
            Element(
                f"pier{i + 1}_cap",
                "pier_cap",
                xc - b.cap_length_x_m / 2,
                xc + b.cap_length_x_m / 2,
                y_mid - b.cap_width_y_m / 2,
                y_mid + b.cap_width_y_m / 2,
                z_cap0,
                z_gird0,
            )
        )
        els.append(
            Element(
                f"pier{i + 1}",
                "pier",
                xc - b.pier_length_x_m / 2,
                xc + b.pier_length_x_m / 2,
                y_mid - b.pier_width_y_m / 2,
                y_mid + b.pier_width_y_m / 2,
                GROUND_Z_M,
                z_cap0,
            )
        )
    inner = b.width_m - 2 * b.deck_overhang_m - b.girder_width_m
    if inner <= (b.n_girders - 1) * b.girder_width_m:
        raise ValueError("bridge geometry: deck too narrow for its girders and overhang")
    girders = []
    for i in range(b.n_girders):
        yc = y_a + b.deck_overhang_m + b.girder_width_m / 2 + inner * i / (b.n_girders - 1)
        girders.append(
            Element(
                f"girder{i + 1}",
                "girder",
                x_a,
                x_b,
                yc - b.girder_width_m / 2,
                yc + b.girder_width_m / 2,
                z_gird0,
                z_deck0,
            )
        )
    els.extend(girders)
    if b.diaphragms:
        caps = [e for e in els if e.kind == "pier_cap"]
        for k, cap in enumerate(caps):
            for j, (left, right) in enumerate(pairwise(girders)):
                suffix = "" if len(girders) == 2 else str(j + 1)
                els.append(
                    Element(
                        f"pier{k + 1}_diaphragm{suffix}",
                        "girder",
                        cap.x0,
                        cap.x1,
                        left.y1,
                        right.y0,
                        z_gird0,
                        z_deck0,
                    )
                )
    half_w = b.width_m / 2 + b.abutment_extra_width_m / 2
    els.append(
        Element(
            "abutment_west",
            "abutment",
            x_a - b.abutment_length_x_m,
            x_a,
            y_mid - half_w,
            y_mid + half_w,
            GROUND_Z_M,
            z_deck1,
        )
    )
    els.append(
        Element(
            "abutment_east",
            "abutment",
            x_b,
            x_b + b.abutment_length_x_m,
            y_mid - half_w,
            y_mid + half_w,
            GROUND_Z_M,
            z_deck1,
        )
    )
    return els


_AXES = {
    "+x": (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "-x": (np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "+y": (np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "-y": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "+z": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),
    "-z": (np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])),
}


def box_faces(el: Element, start_index: int) -> list[Face]:
    """The visible faces of an element box (tops under other elements and bottoms on the ground left out)."""
    lo = np.array([el.x0, el.y0, el.z0])
    hi = np.array([el.x1, el.y1, el.z1])
    faces = []
    # An abutment's back faces the embankment behind it: not an inspection target.
    back_sides = (
        {"-x"}
        if el.kind == "abutment" and el.name.endswith("west")
        else {"+x"}
        if el.kind == "abutment"
        else set()
    )
    for side, (e_u, e_v) in _AXES.items():
        if side == "-z" and el.z0 <= GROUND_Z_M:
            continue
        if side == "+z" and el.kind in ("pier", "girder"):
            continue  # covered by the cap / deck
        n = np.cross(e_u, e_v)
        # Origin: the corner with the smallest u and v on the face's plane.
        corner = np.where(n != 0, np.where(n > 0, hi, lo), np.where(e_u + e_v < 0, hi, lo))
        size = hi - lo
        top = side == "+z"
        material = "road" if (top and el.kind == "deck") else "concrete"
        faces.append(
            Face(
                index=start_index + len(faces),
                name=f"{el.name}/{side}",
                element=el.name,
                kind=el.kind,
                material=material,
                origin=corner.astype(np.float64),
                e_u=e_u,
                e_v=e_v,
                size_u_m=float(abs(size @ e_u)),
                size_v_m=float(abs(size @ e_v)),
                defect_host=(material == "concrete" and not top and el.inspect and side not in back_sides),
            )
        )
    return faces
