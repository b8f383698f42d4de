"""The simulated bridge world: geometry, defects, distractors, lighting and ray casting.

`BridgeWorld(WorldConfig())` builds everything from the configuration
(deterministic for a seed): elements, faces, defects placed on exposed
surfaces, the triangle mesh with real spall depressions and rebar, an open3d
`RaycastingScene`, and a texture atlas baked face by face on first use.
"""

from __future__ import annotations

import logging
import threading
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml

from flightlog import DefectsTruth, import_open3d
from sim.world.config import WorldConfig
from sim.world.defects import (
    Crack,
    Distractor,
    Spall,
    make_crack,
    make_spall,
    spall_rebar,
)
from sim.world.layout import GROUND_Z_M, Element, Face, box_faces, bridge_elements
from sim.world.mesh import MeshPart, face_mesh, flat_mesh, ground_mesh, rebar_mesh
from sim.world.texture import (
    _ALIGN,
    TILE_MARGIN,
    FaceLook,
    Lightmap,
    TextureAtlas,
    apply_distractors,
    concrete_albedo,
    crack_coverage,
    spall_appearance,
    sun_direction,
    tile_albedo,
)

log = logging.getLogger(__name__)

_SKY_MASK_ELEVATION_RAD = np.deg2rad(10.0)  # GNSS elevation mask for sky visibility
_ANTENNA_HEIGHT_M = 0.05
MISS = np.uint32(0xFFFFFFFF)  # open3d's RaycastingScene.INVALID_ID: the ray hit nothing
# Relative chance per m^2 that a defect lies on an element of this kind (piers, caps and girders
# take the most water and load; the abutments' large faces would otherwise get most defects).
_DEFECT_WEIGHT = {"pier": 2.0, "pier_cap": 2.5, "girder": 1.5, "deck": 1.0, "abutment": 0.4}


def _fibonacci_hemisphere(n: int, min_elevation_rad: float = 0.0) -> np.ndarray:
    """n unit vectors spread evenly over the upper hemisphere above `min_elevation_rad` (equal area)."""
    i = np.arange(n) + 0.5
    z0 = np.sin(min_elevation_rad)
    z = z0 + (1 - z0) * i / n
    phi = i * np.pi * (3 - np.sqrt(5))
    r = np.sqrt(1 - z**2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _cosine_hemisphere(n: int) -> np.ndarray:
    """n cosine-weighted directions about +z (stratified, fixed)."""
    i = np.arange(n) + 0.5
    r = np.sqrt(i / n)
    phi = i * np.pi * (3 - np.sqrt(5))
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - r**2)], axis=1)


class BridgeWorld:
    """A bridge, its surroundings and its defects. See the module docstring."""

    def __init__(self, config: WorldConfig | None = None):
        self.config = config or WorldConfig()
        cfg = self.config
        self._rng = np.random.default_rng([cfg.seed, 0xB41D6E])
        self.elements: list[Element] = bridge_elements(cfg.bridge)
        self.faces: list[Face] = []
        for el in self.elements:
            self.faces.extend(box_faces(el, len(self.faces)))
        self._add_ground_and_water()
        self.cracks: list[Crack] = []
        self.spalls: list[Spall] = []
        self.distractors: list[Distractor] = []
        self._rebar_grid = {f.index: self._draw_rebar_grid() for f in self.faces if f.defect_host}
        self._formwork_phase = {f.index: tuple(self._rng.uniform(0.2, 1.0, 2)) for f in self.faces}
        self._tie_phase = {f.index: tuple(self._rng.uniform(0.15, 0.45, 2)) for f in self.faces}
        self._place_defects()
        self._place_distractors()
        self._spall_geometry: dict[str, dict] = {}
        self.looks = self._make_looks()
        self._build_mesh()
        self.atlas = TextureAtlas(self.faces, self.looks)
        self.lightmaps: dict[int, Lightmap] = {}
        self._bake_lock = threading.RLock()

    # ------------------------------------------------------------ building
    def _add_ground_and_water(self) -> None:
        b = self.config.bridge
        h = b.ground_half_size_m
        cx, cy = b.center_x_m, b.south_edge_y_m + b.width_m / 2
        ground = Face(
            len(self.faces),
            "ground",
            "ground",
            "ground",
            "ground",
            np.array([cx - h, cy - h, GROUND_Z_M]),
            np.array([1.0, 0, 0]),
            np.array([0, 1.0, 0]),
            2 * h,
            2 * h,
        )
        self.faces.append(ground)
        self.channel_x_m: tuple[float, float] | None = None
        if b.channel_width_m > 0:
            span = b.length_m / (b.n_piers + 1)
            x_a = cx - b.length_m / 2
            centers = x_a + span * (np.arange(b.n_piers + 1) + 0.5)
            xc = float(centers[np.argmin(np.abs(centers - cx))])
            free = span - max(b.pier_length_x_m, b.cap_length_x_m * 0) - 2 * b.channel_bank_m - 0.4
            w = min(b.channel_width_m, free)
            if w > 0.2:
                self.channel_x_m = (xc - w / 2, xc + w / 2)
                x0 = xc - w / 2 - b.channel_bank_m
                water = Face(
                    len(self.faces),
                    "water",
                    "water",
                    "water",
                    "water",
                    np.array([x0, cy - h, b.water_level_z_m]),
                    np.array([1.0, 0, 0]),
                    np.array([0, 1.0, 0]),
                    w + 2 * b.channel_bank_m,
                    2 * h,
                )
                self.faces.append(water)

    def _draw_rebar_grid(self) -> dict:
        d = self.config.defects
        r = self._rng
        return {
            "cover_m": float(r.uniform(*d.rebar_cover_m)),
            "diameter_m": float(r.uniform(*d.rebar_diameter_m)),
            "spacing_m": float(r.uniform(*d.rebar_spacing_m)),
            "phase_m": tuple(r.uniform(0.0, 0.1, 2)),
        }

    def element(self, name: str) -> Element:
        for el in self.elements:
            if el.name == name:
                return el
        raise KeyError(name)

    def _exposed(
        self,
        face: Face,
        u: np.ndarray,
        v: np.ndarray,
        margin_m: float = 0.05,
        standoffs_m: tuple[float, ...] = (0.01,),
    ) -> np.ndarray:
        """Whether surface points are open to the air: the points `standoffs_m` out along the normal
        are inside no other element and above the ground."""
        base = face.to_world(np.asarray(u, float), np.asarray(v, float)).reshape(-1, 3)
        ok = np.ones(len(base), dtype=bool)
        for d in standoffs_m:
            p = base + d * face.normal
            for el in self.elements:
                if el.name != face.element:
                    ok &= ~el.contains(p, margin_m)
            ok &= p[:, 2] > GROUND_Z_M + margin_m
        return ok

    def _inspectable(self, face: Face, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Exposed, and seen from a viewpoint a drone may fly at (DefectConfig.inspection_*):
        straight out from the surface or offset to a side, clear of every element and above the
        ground and water. Defects go where a drone can look at them."""
        d = self.config.defects
        u, v = np.asarray(u, float).ravel(), np.asarray(v, float).ravel()
        ok_exposed = self._exposed(face, u, v)
        base = face.to_world(u, v).reshape(-1, 3) + d.inspection_height_m * face.normal
        ang = np.radians(np.arange(0.0, 360.0, 45.0))
        offsets = [np.zeros(3)] + [
            d.inspection_offset_m * (np.cos(a) * face.e_u + np.sin(a) * face.e_v) for a in ang
        ]
        floor = self._floor_z()
        seen = np.zeros(len(base), dtype=bool)
        for off in offsets:
            p = base + off
            clear = self._element_distance(p) >= d.inspection_clearance_m
            seen |= clear & (p[:, 2] >= floor + d.inspection_min_altitude_m)
        return ok_exposed & seen

    def _element_distance(self, p: np.ndarray) -> np.ndarray:
        """(N,) distance from points to the nearest element box (0 inside one)."""
        lo = np.array([[e.x0, e.y0, e.z0] for e in self.elements])
        hi = np.array([[e.x1, e.y1, e.z1] for e in self.elements])
        gap = np.maximum(np.maximum(lo[None] - p[:, None], p[:, None] - hi[None]), 0.0)
        return np.sqrt((gap**2).sum(-1)).min(axis=1)

    def _floor_z(self) -> float:
        """The highest of the ground and the water level (what a viewpoint keeps its altitude over)."""
        return max(GROUND_Z_M, self.config.bridge.water_level_z_m)

    def _host_faces(self) -> list[Face]:
        allowed = set(self.config.defects.on_elements)
        return [f for f in self.faces if f.defect_host and f.kind in allowed]

    def _exposed_samples(self) -> tuple[list[Face], list[np.ndarray]]:
        faces, samples = [], []
        for f in self._host_faces():
            m = self.config.defects.edge_margin_m
            us = np.arange(m, f.size_u_m - m, 0.1)
            vs = np.arange(m, f.size_v_m - m, 0.1)
            if not len(us) or not len(vs):
                continue
            U, V = np.meshgrid(us, vs)
            ok = self._inspectable(f, U.ravel(), V.ravel())
            if ok.any():
                faces.append(f)
                samples.append(np.stack([U.ravel()[ok], V.ravel()[ok]], 1))
        return faces, samples

    def _fits(self, face: Face, bbox: tuple[float, float, float, float], taken: list) -> bool:
        u0, v0, u1, v1 = bbox
        m = self.config.defects.edge_margin_m
        if u0 < m or v0 < m or u1 > face.size_u_m - m or v1 > face.size_v_m - m:
            return False
        uu, vv = np.meshgrid(np.linspace(u0, u1, 5), np.linspace(v0, v1, 5))
        if not self._inspectable(face, uu.ravel(), vv.ravel()).all():
            return False
        for f, (a0, b0, a1, b1) in taken:
            if f == face.index and not (u1 + 0.05 < a0 or a1 + 0.05 < u0 or v1 + 0.05 < b0 or b1 + 0.05 < v0):
                return False
        return True

    def _crack_heading(self, face: Face) -> float:
        r = self._rng
        vertical = abs(face.normal[2]) < 0.5
        if face.kind == "deck" and not vertical:  # underside: transverse cracks (across the bridge)
            along_y = 0.0 if abs(face.e_u[1]) > 0.5 else np.pi / 2
            return along_y + r.normal(0, 0.25)
        if vertical and (face.kind in ("girder", "pier_cap") or r.random() < 0.7):
            return np.pi / 2 + r.normal(0, 0.3)
        return float(r.uniform(0, np.pi))

    def _place_defects(self) -> None:
        d = self.config.defects
        r = self._rng
        faces, samples = self._exposed_samples()
        if not faces:
            return
        weights = np.array(
            [len(s) * _DEFECT_WEIGHT.get(f.kind, 1.0) for f, s in zip(faces, samples, strict=True)]
        )
        weights /= weights.sum()
        taken: list = []
        plan = (
            [("crack", False)] * d.n_cracks
            + [("crack", True)] * d.n_fine_cracks
            + [("spall", False)] * d.n_spalls
            + [("spall", True)] * d.n_small_spalls
        )
        counts = {"crack": 0, "spall": 0}
        for kind, small in plan:
            for _attempt in range(300):
                fi = int(r.choice(len(faces), p=weights))
                face, pts = faces[fi], samples[fi]
                centre = pts[int(r.integers(len(pts)))] + r.uniform(-0.05, 0.05, 2)
                ident = f"{kind}{counts[kind] + 1:02d}"
                if kind == "crack":
                    w_lo, w_hi = d.fine_crack_width_m if small else d.crack_width_m
                    width = float(np.exp(r.uniform(np.log(w_lo), np.log(w_hi))))
                    length = float(r.uniform(*d.crack_length_m))
                    heading = self._crack_heading(face)
                    room = (
                        0.9
                        * min(
                            face.size_u_m / max(abs(np.cos(heading)), 1e-3),
                            face.size_v_m / max(abs(np.sin(heading)), 1e-3),
                        )
                        - 2 * d.edge_margin_m
                    )
                    length = min(length, room)
                    if length < 0.15:
                        continue
                    start = centre - 0.5 * length * np.array([np.cos(heading), np.sin(heading)])
                    obj = make_crack(
                        r, ident, face.index, start, heading, length, width, d.crack_max_branches
                    )
                else:
                    e_lo, e_hi = d.small_spall_extent_m if small else d.spall_extent_m
                    room = min(face.size_u_m, face.size_v_m) - 2 * d.edge_margin_m
                    e_hi = min(e_hi, room)
                    if e_hi < e_lo:
                        continue
                    extent = float(np.exp(r.uniform(np.log(e_lo), np.log(e_hi))))
                    dep_hi = min(d.spall_depth_m[1], max(d.spall_depth_m[0], 0.22 * extent))
                    depth = float(r.uniform(d.spall_depth_m[0], dep_hi))
                    if small:
                        depth = float(r.uniform(d.spall_depth_m[0], min(0.012, dep_hi)))
                    obj = make_spall(r, ident, face.index, tuple(centre), extent, depth, d.spall_mesh_step_m)
                bbox = obj.bbox(pad_m=0.01)
                if not self._fits(face, bbox, taken):
                    continue
                taken.append((face.index, bbox))
                counts[kind] += 1
                if kind == "crack":
                    self.cracks.append(obj)
                else:
                    self._attach_rebar(obj)
                    self.spalls.append(obj)
                break
            else:
                log.warning("could not place a %s defect (no room left)", kind)
        self._bare_rebar(d.min_rebar_spalls)

    def _bare_rebar(self, wanted: int) -> None:
        """Deepen the largest spalls (as far as DefectConfig.spall_depth_m allows) until `wanted`
        of them lay reinforcement bare (a world without exposed rebar would not test it)."""
        d = self.config.defects
        for s in sorted(self.spalls, key=lambda s: -s.radius_m):
            if sum(bool(x.rebar) for x in self.spalls) >= wanted:
                return
            if s.rebar:
                continue
            g = self._rebar_grid[s.face]
            s.depth_m = max(s.depth_m, min(d.spall_depth_m[1], g["cover_m"] + 2 * g["diameter_m"] + 0.005))
            self._attach_rebar(s)

    def _attach_rebar(self, spall: Spall) -> None:
        g = self._rebar_grid[spall.face]
        us = np.linspace(*spall.bbox()[0::2], 64)
        vs = np.linspace(*spall.bbox()[1::2], 64)
        depth = spall.depth_grid(us, vs)
        bars = spall_rebar(
            spall, g["cover_m"], g["diameter_m"], g["spacing_m"], g["phase_m"], float(depth.max())
        )
        kept = []
        for axis, off, depth_c, rad in bars:
            if axis == "u":
                line = spall.depth_grid(us, np.array([off]))[0]
            else:
                line = spall.depth_grid(np.array([off]), vs)[:, 0]
            if line.max() > depth_c - rad * 0.6:
                kept.append((axis, off, depth_c, rad))
        spall.rebar = kept

    def _place_distractors(self) -> None:
        d = self.config.defects
        tex = self.config.texture
        r = self._rng
        n = 0
        for f in self._host_faces():
            if not self._has_formwork(f):
                continue
            pu, pv = tex.formwork_panel_m
            ph = self._formwork_phase[f.index]
            for u in np.arange(ph[0] % pu, f.size_u_m, pu):
                n += 1
                self.distractors.append(
                    Distractor(
                        f"joint{n:03d}",
                        "formwork_joint",
                        f.index,
                        (float(u), f.size_v_m / 2),
                        (0.0, f.size_v_m / 2),
                    )
                )
            for v in np.arange(ph[1] % pv, f.size_v_m, pv):
                n += 1
                self.distractors.append(
                    Distractor(
                        f"joint{n:03d}",
                        "formwork_joint",
                        f.index,
                        (f.size_u_m / 2, float(v)),
                        (f.size_u_m / 2, 0.0),
                    )
                )
        n = 0
        for f in self._host_faces():
            if not self._has_tie_holes(f):
                continue
            su, sv = tex.tie_hole_spacing_m
            ph = self._tie_phase[f.index]
            for u in np.arange(ph[0] % su, f.size_u_m, su):
                for v in np.arange(ph[1] % sv, f.size_v_m, sv):
                    if (
                        0.1 < u < f.size_u_m - 0.1
                        and 0.1 < v < f.size_v_m - 0.1
                        and self._exposed(f, u, v)[0]
                    ):
                        n += 1
                        rad = tex.tie_hole_diameter_m / 2
                        self.distractors.append(
                            Distractor(f"tie{n:03d}", "tie_hole", f.index, (float(u), float(v)), (rad, rad))
                        )
        faces, samples = self._exposed_samples()
        if not faces:
            return
        weights = np.array([len(s) for s in samples], dtype=float)
        weights /= weights.sum()
        for i in range(d.n_stains + d.n_markings):
            fi = int(r.choice(len(faces), p=weights))
            face, pts = faces[fi], samples[fi]
            c = pts[int(r.integers(len(pts)))]
            if i < d.n_stains:
                kind = str(r.choice(["stain", "stain", "efflorescence"]))
                hu = float(r.uniform(0.06, 0.35))
                hv = hu * (
                    float(r.uniform(1.5, 3.0)) if abs(face.normal[2]) < 0.5 else float(r.uniform(0.6, 1.5))
                )
                strength = -float(r.uniform(0.15, 0.4)) if kind == "stain" else float(r.uniform(0.2, 0.45))
                self.distractors.append(
                    Distractor(
                        f"{kind}{i + 1:02d}",
                        kind,
                        face.index,
                        (float(c[0]), float(c[1])),
                        (hu, hv),
                        strength=strength,
                        noise_seed=int(r.integers(1, 2**31 - 1)),
                    )
                )
            else:
                size = float(r.uniform(0.12, 0.3))
                shape = r.choice(["circle", "cross", "line", "arrow"])
                th = np.linspace(0, 2 * np.pi, 40)
                if shape == "circle":
                    strokes = [np.stack([c[0] + size * np.cos(th), c[1] + 0.8 * size * np.sin(th)], 1)]
                elif shape == "cross":
                    strokes = [
                        np.array([c - size, c + size]),
                        np.array([c + np.array([-size, size]), c + np.array([size, -size])]),
                    ]
                elif shape == "line":
                    dx = np.array([size, 0.0])
                    strokes = [np.array([c - dx, c + dx])]
                else:
                    strokes = [
                        np.array([c - np.array([size, 0.0]), c + np.array([size, 0.0])]),
                        c + size * np.array([[0.6, 0.4], [1.0, 0.0], [0.6, -0.4]]),
                    ]
                self.distractors.append(
                    Distractor(
                        f"marking{i - d.n_stains + 1:02d}",
                        "marking",
                        face.index,
                        (float(c[0]), float(c[1])),
                        (size * 1.1, size * 1.1),
                        strokes_uv_m=strokes,
                        stroke_width_m=float(r.uniform(0.01, 0.025)),
                        strength=float(r.choice([1.0, -1.0])),
                    )
                )

    @staticmethod
    def _has_formwork(face: Face) -> bool:
        return face.material == "concrete" and face.kind in ("pier", "pier_cap", "abutment", "deck")

    @staticmethod
    def _has_tie_holes(face: Face) -> bool:
        return (
            face.material == "concrete"
            and face.kind in ("pier", "pier_cap", "abutment")
            and abs(face.normal[2]) < 0.5
        )

    def _make_looks(self) -> list[FaceLook]:
        tex = self.config.texture
        r = self._rng
        el_albedo = {
            el.name: tex.base_albedo * (1 + tex.albedo_spread * r.uniform(-1, 1)) for el in self.elements
        }
        looks = []
        for f in self.faces:
            seed = int(r.integers(1, 2**31 - 1))
            if f.material == "concrete":
                looks.append(
                    FaceLook(
                        seed=seed,
                        base_albedo=el_albedo[f.element],
                        wrap=False,
                        texel_m=tex.texel_m,
                        baked_light=True,
                        cracks=[c for c in self.cracks if c.face == f.index],
                        spalls=[s for s in self.spalls if s.face == f.index],
                        distractors=[
                            d
                            for d in self.distractors
                            if d.face == f.index and d.kind in ("stain", "efflorescence", "marking")
                        ],
                        formwork=self._has_formwork(f),
                        tie_holes=self._has_tie_holes(f),
                        formwork_phase_m=self._formwork_phase[f.index],
                        tie_phase_m=self._tie_phase[f.index],
                    )
                )
            else:
                looks.append(self._tile_look(f.material, seed))
        return looks

    def _tile_look(self, material: str, seed: int) -> FaceLook:
        """A repeating texture (ground, water, road, rebar): a whole number of aligned texels per period."""
        tex = self.config.texture
        tile, texel = {
            "ground": (tex.ground_tile_m, tex.ground_texel_m),
            "water": (tex.ground_tile_m, tex.ground_texel_m),
            "road": (tex.road_tile_m, tex.ground_texel_m),
            "rebar": (tex.rebar_tile_m, tex.rebar_texel_m),
        }[material]
        n = max(_ALIGN, round(tile / texel / _ALIGN) * _ALIGN)
        return FaceLook(
            seed=seed,
            base_albedo=0.2,
            wrap=True,
            texel_m=tile / n,
            baked_light=False,
            cracks=[],
            spalls=[],
            distractors=[],
            formwork=False,
            tie_holes=False,
            material=material,
            tile_m=tile,
        )

    def _build_mesh(self) -> None:
        parts: list[MeshPart] = []
        b = self.config.bridge
        for f in list(self.faces):
            if f.material == "ground":
                if self.channel_x_m is not None:
                    x0, x1 = self.channel_x_m
                    bank = b.channel_bank_m
                    xb = [f.origin[0], x0 - bank, x0, x1, x1 + bank, f.origin[0] + f.size_u_m]
                    zb = [0.0, 0.0, -b.channel_depth_m, -b.channel_depth_m, 0.0, 0.0]
                    parts.append(ground_mesh(f, np.array(xb), np.array(zb)))
                else:
                    parts.append(flat_mesh(f))
                continue
            spalls = [s for s in self.spalls if s.face == f.index]
            if not spalls:
                parts.append(flat_mesh(f))
                continue
            part, patches = face_mesh(f, spalls)
            parts.append(part)
            for sid, (us, vs, depth) in patches.items():
                self._spall_geometry[sid] = {"us": us, "vs": vs, "depth": depth}
            bars = [(s, s.rebar) for s in spalls if s.rebar]
            if bars:
                rebar_face = Face(
                    len(self.faces),
                    f"{f.name}/rebar",
                    f.element,
                    "rebar",
                    "rebar",
                    f.origin,
                    f.e_u,
                    f.e_v,
                    f.size_u_m,
                    f.size_v_m,
                    host_face=f.index,
                )
                self.faces.append(rebar_face)
                self.looks.append(self._tile_look("rebar", int(self._rng.integers(1, 2**31 - 1))))
                for s, sb in bars:
                    rp = rebar_mesh(f, s, sb, rebar_face.index)
                    if rp is not None:
                        parts.append(rp)
        verts, tris, tri_face = [], [], []
        base = 0
        for p in parts:
            verts.append(p.vertices)
            tris.append(p.triangles + base)
            tri_face.append(np.full(len(p.triangles), p.face, dtype=np.int32))
            base += len(p.vertices)
        self.vertices = np.concatenate(verts)
        self.triangles = np.concatenate(tris).astype(np.int64)
        self.tri_face = np.concatenate(tri_face)
        o3d = import_open3d()
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(self.vertices.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(self.triangles.astype(np.int32))
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(mesh)

    # ------------------------------------------------------------ ray casting
    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t_hit (N,) float32, inf on a miss; triangle ids (N,) int64, -1 on a miss) of rays (N, 3)."""
        rays = np.empty((len(origins), 6), dtype=np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        return self.cast_rays(rays)

    def cast_rays(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like `cast` for an (N, 6) float32 array of origins and directions."""
        hits = self.cast_rays_full(rays)
        ids = hits["triangle"].astype(np.int64)
        ids[ids == MISS] = -1
        return hits["t_hit"], ids

    def cast_rays_first(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t_hit (N,) float32, inf on a miss; triangle ids (N,) uint32, `MISS` on a miss) of an (N, 6)
        float32 array of origins and unit directions: the renderer's path, without conversions."""
        o3d = import_open3d()
        res = self.scene.cast_rays(o3d.core.Tensor.from_numpy(np.ascontiguousarray(rays, dtype=np.float32)))
        return res["t_hit"].numpy(), res["primitive_ids"].numpy()

    def cast_rays_full(self, rays: np.ndarray) -> dict[str, np.ndarray]:
        """open3d's results as arrays: t_hit (N,) (inf: miss), triangle (N,) uint32 (`MISS` where nothing
        was hit), barycentric (N, 2) and triangle normal (N, 3)."""
        o3d = import_open3d()
        res = self.scene.cast_rays(o3d.core.Tensor.from_numpy(np.ascontiguousarray(rays, dtype=np.float32)))
        return {
            "t_hit": res["t_hit"].numpy(),
            "triangle": res["primitive_ids"].numpy(),
            "barycentric": res["primitive_uvs"].numpy(),
            "normal": res["primitive_normals"].numpy(),
        }

    def sky_visibility(self, p_world: np.ndarray) -> float:
        """Fraction of the sky above a 10 degree elevation mask that is open from `p_world`
        (1 open, 0 blocked): the GPS model's input (low under the deck)."""
        p = np.asarray(p_world, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"sky_visibility: position is not finite: {p}")
        if any(el.contains(p)[0] for el in self.elements):
            return 0.0
        dirs = self._sky_dirs
        # From just above the point (an antenna on the vehicle), so a vehicle on the ground sees the sky.
        t, _ = self.cast(np.tile(p + np.array([0.0, 0.0, _ANTENNA_HEIGHT_M]), (len(dirs), 1)), dirs)
        return float(np.mean(~np.isfinite(t)))

    @cached_property
    def _sky_dirs(self) -> np.ndarray:
        return _fibonacci_hemisphere(96, _SKY_MASK_ELEVATION_RAD)

    # -------------------------------------------------------------- lighting
    def lightmap(self, face_index: int) -> Lightmap:
        """Sun visibility and diffuse irradiance over a face (ray cast once, then cached)."""
        if face_index in self.lightmaps:
            return self.lightmaps[face_index]
        f = self.faces[face_index]
        if f.host_face >= 0:
            return self.lightmap(f.host_face)
        with self._bake_lock:
            if face_index not in self.lightmaps:
                self.lightmaps[face_index] = self._compute_lightmap(f)
        return self.lightmaps[face_index]

    def _compute_lightmap(self, f: Face) -> Lightmap:
        tex, light = self.config.texture, self.config.lighting
        texel = tex.ground_lightmap_texel_m if f.material in ("ground", "water") else tex.lightmap_texel_m
        nu = max(2, int(np.ceil(f.size_u_m / texel)))
        nv = max(2, int(np.ceil(f.size_v_m / texel)))
        U, V = np.meshgrid((np.arange(nu) + 0.5) * texel, (np.arange(nv) + 0.5) * texel)
        n = f.normal
        p = f.to_world(U.ravel(), V.ravel()) + 0.02 * n
        if f.material == "ground":  # follow the channel banks
            p[:, 2] = self._ground_z(p[:, 0]) + 0.02
        sun = sun_direction(light)
        cos_sun = float(max(n @ sun, 0.0))
        vis = np.zeros(len(p), dtype=np.float32)
        if cos_sun > 0:
            t, _ = self.cast(p, np.tile(sun, (len(p), 1)))
            vis = (~np.isfinite(t)).astype(np.float32)
        # Diffuse: cosine-weighted rays; open sky above the horizon, light bounced from the ground below it.
        local = _cosine_hemisphere(self.config.lighting.sky_rays)
        t1 = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        dirs = local[:, :1] * t1 + local[:, 1:2] * t2 + local[:, 2:3] * n
        up = dirs[dirs[:, 2] > 0]  # rays below the horizon only see the ground (bounce light)
        t, _ = self.cast(np.repeat(p, len(up), axis=0), np.tile(up, (len(p), 1)))
        sky = (~np.isfinite(t)).reshape(len(p), len(up)).sum(1).astype(np.float32) / len(dirs)
        bounce = light.ground_albedo * (
            light.sun_irradiance * np.sin(light.sun_elevation_rad) + light.sky_irradiance
        )
        diffuse = light.sky_irradiance * sky + 0.6 * bounce * (1.0 - sky)
        return Lightmap(texel, vis.reshape(nv, nu), diffuse.reshape(nv, nu).astype(np.float32), cos_sun)

    def _ground_z(self, x: np.ndarray) -> np.ndarray:
        if self.channel_x_m is None:
            return np.zeros_like(x)
        b = self.config.bridge
        x0, x1 = self.channel_x_m
        xb = [x0 - b.channel_bank_m, x0, x1, x1 + b.channel_bank_m]
        return np.interp(x, xb, [0.0, -b.channel_depth_m, -b.channel_depth_m, 0.0])

    # --------------------------------------------------------------- baking
    def ensure_baked(self, tiles: np.ndarray) -> None:
        """Bake these texture tiles if not done yet (thread-safe)."""
        todo = [int(t) for t in np.unique(tiles) if not self.atlas.baked[t]]
        if not todo:
            return
        with self._bake_lock:
            for t in todo:
                if not self.atlas.baked[t]:
                    self._bake_tile(t)

    def bake_all(self, progress=None) -> None:
        """Bake every tile (e.g. before a benchmark); `progress(done, total)` is called per tile."""
        n = len(self.atlas.baked)
        for t in range(n):
            if not self.atlas.baked[t]:
                self._bake_tile(t)
            if progress is not None:
                progress(t + 1, n)

    def _bake_tile(self, tile: int) -> None:
        fi, col0, row0 = self.atlas.tile_region(tile)
        f, look = self.faces[fi], self.looks[fi]
        tex, light = self.config.texture, self.config.lighting
        n = int(self.atlas.tile_texels[fi]) + TILE_MARGIN
        t = look.texel_m
        us = (col0 + np.arange(n) + 0.5) * t
        vs = (row0 + np.arange(n) + 0.5) * t
        labels = np.zeros((n, n), dtype=np.uint8)
        if look.wrap:
            rad = tile_albedo(look.material, look.seed, us, vs, look.tile_m)
            if look.material == "rebar":
                labels[:] = 2
            self.atlas.store_tile(tile, rad, labels)
            return
        lm = self.lightmap(fi)
        alb = concrete_albedo(look, f, us, vs, tex)
        apply_distractors(alb, look, us, vs, tex)
        sun_vis, diffuse = lm.upsample(us, vs)
        rad = alb * (light.sun_irradiance * lm.cos_sun * sun_vis + diffuse)
        cov, margin = crack_coverage(look.cracks, us, vs, t, tex.crack_margin_width_factor)
        rad *= (1.0 - cov * (1.0 - tex.crack_interior_albedo_ratio)) * (
            1.0 - tex.crack_margin_darkening * np.maximum(margin - cov, 0.0)
        )
        labels[cov > 0] = 1
        for s in look.spalls:
            u0, v0, u1, v1 = s.bbox(pad_m=t)
            iu = np.nonzero((us >= u0) & (us <= u1))[0]
            iv = np.nonzero((vs >= v0) & (vs <= v1))[0]
            if not len(iu) or not len(iv):
                continue
            bu, bv = slice(iu[0], iu[-1] + 1), slice(iv[0], iv[-1] + 1)
            res = spall_appearance(s, f, us[bu], vs[bv], look, light, sun_vis[bv, bu], diffuse[bv, bu], tex)
            if res is None:
                continue
            inside, srad, _ = res
            rad[bv, bu][inside] = srad[inside]
            labels[bv, bu][inside] = 2
        self.atlas.store_tile(tile, rad, labels)

    # ---------------------------------------------------------- descriptions
    def defects_truth(self) -> DefectsTruth:
        from sim.world.truth import defects_truth

        return defects_truth(self)

    def structure(self) -> dict:
        from sim.world.structure import structure_dict

        return structure_dict(self)

    def write_structure_yaml(self, path: Path | str) -> Path:
        path = Path(path)
        path.write_text(yaml.safe_dump(self.structure(), sort_keys=False))
        return path

    def description(self) -> dict:
        """The full world description (config, elements, defect summary): YAML-safe."""
        from sim.world.structure import world_description

        return world_description(self)

    def to_yaml(self, path: Path | str) -> Path:
        path = Path(path)
        path.write_text(yaml.safe_dump(self.description(), sort_keys=False))
        return path

    @classmethod
    def from_yaml(cls, path: Path | str) -> BridgeWorld:
        """Rebuild a world from a world YAML (its `world:` config, or a bare WorldConfig file)."""
        return cls(WorldConfig.from_yaml(path))
