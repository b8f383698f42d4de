"""Ground truth of the world's defects and distractors as `flightlog.DefectsTruth` (world ENU, m)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from flightlog import DefectsTruth, DefectTruth, DistractorTruth
from sim.world.defects import max_extent, polygon_area, polygon_centroid
from sim.world.mesh import grid_volume_m3

if TYPE_CHECKING:
    from sim.world.world import BridgeWorld


def _l(a: np.ndarray) -> list:
    return np.asarray(a, dtype=np.float64).round(7).tolist()


def defects_truth(world: BridgeWorld) -> DefectsTruth:
    out = DefectsTruth(world_seed=world.config.seed)
    for s in world.spalls:
        f = world.faces[s.face]
        poly = s.outline_uv(128)
        g = world._spall_geometry[s.id]
        sub_u, sub_v, sub_d = g["us"], g["vs"], g["depth"]
        area = polygon_area(poly)
        volume = grid_volume_m3(sub_u, sub_v, sub_d)
        out.defects.append(
            DefectTruth(
                id=s.id,
                kind="spalling",
                element=f.element,
                centroid_world=_l(f.to_world(*polygon_centroid(poly))),
                normal_world=_l(f.normal),
                area_m2=area,
                extent_m=max_extent(poly),
                outline_world=_l(f.to_world(poly[:, 0], poly[:, 1])),
                max_depth_m=float(sub_d.max()),
                mean_depth_m=volume / area,
                volume_m3=volume,
                rebar_exposed=bool(s.rebar),
            )
        )
    for c in world.cracks:
        f = world.faces[c.face]
        lens, widths = c.segment_widths()
        length = float(lens.sum())
        pts = np.concatenate([b.uv_m for b in c.branches])
        mids = np.concatenate([0.5 * (b.uv_m[1:] + b.uv_m[:-1]) for b in c.branches])
        centre = (mids * lens[:, None]).sum(0) / length
        out.defects.append(
            DefectTruth(
                id=c.id,
                kind="crack",
                element=f.element,
                centroid_world=_l(f.to_world(*centre)),
                normal_world=_l(f.normal),
                area_m2=float((lens * widths).sum()),
                extent_m=max_extent(pts),
                polylines_world=[_l(f.to_world(b.uv_m[:, 0], b.uv_m[:, 1])) for b in c.branches],
                widths_m=[np.asarray(b.width_m).round(7).tolist() for b in c.branches],
                length_m=length,
                max_width_m=float(max(b.width_m.max() for b in c.branches)),
                mean_width_m=float((lens * widths).sum() / length),
            )
        )
    for d in world.distractors:
        f = world.faces[d.face]
        o = d.outline_uv()
        out.distractors.append(
            DistractorTruth(
                id=d.id,
                kind=d.kind,
                element=f.element,
                centroid_world=_l(f.to_world(*d.center_uv_m)),
                outline_world=_l(f.to_world(o[:, 0], o[:, 1])),
            )
        )
    return out
