"""The world in the planner's structure format (docs/interfaces.md) and as a full YAML description."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sim.world.layout import GROUND_Z_M

if TYPE_CHECKING:
    from sim.world.world import BridgeWorld


def structure_dict(world: BridgeWorld) -> dict:
    """`structure.yaml`: every element a vertical prism (counter-clockwise footprint, base and top)."""
    cfg = world.config
    out: dict = {
        "name": cfg.name,
        "anchor": cfg.anchor.model_dump(),
        "ground_z_m": GROUND_Z_M,
    }
    water = next((f for f in world.faces if f.material == "water"), None)
    if water is not None:
        x0, y0 = float(water.origin[0]), float(water.origin[1])
        x1, y1 = x0 + water.size_u_m, y0 + water.size_v_m
        out["water"] = {"z_m": float(water.origin[2]), "footprint": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]}
    out["elements"] = [
        {
            "name": el.name,
            "kind": el.kind,
            "footprint": [[round(x, 6), round(y, 6)] for x, y in el.footprint()],
            "base_z_m": round(el.z0, 6),
            "top_z_m": round(el.z1, 6),
            "inspect": el.inspect,
        }
        for el in world.elements
    ]
    return out


def world_description(world: BridgeWorld) -> dict:
    """Config (enough to rebuild the world exactly), plus the derived elements and a defect summary."""
    truth = world.defects_truth()
    return {
        "world": world.config.model_dump(mode="json"),
        "structure": structure_dict(world),
        "faces": [
            {
                "name": f.name,
                "material": f.material,
                "origin": [float(v) for v in f.origin],
                "e_u": [float(v) for v in f.e_u],
                "e_v": [float(v) for v in f.e_v],
                "size_u_m": f.size_u_m,
                "size_v_m": f.size_v_m,
            }
            for f in world.faces
        ],
        "defects": [
            {
                "id": d.id,
                "kind": d.kind,
                "element": d.element,
                "extent_m": round(d.extent_m, 4),
                **(
                    {"max_width_m": round(d.max_width_m, 5), "length_m": round(d.length_m, 3)}
                    if d.kind == "crack"
                    else {
                        "max_depth_m": round(d.max_depth_m, 4),
                        "area_m2": round(d.area_m2, 5),
                        "rebar_exposed": d.rebar_exposed,
                    }
                ),
            }
            for d in truth.defects
        ],
        "distractor_counts": {
            k: sum(1 for d in truth.distractors if d.kind == k)
            for k in sorted({d.kind for d in truth.distractors})
        },
    }
