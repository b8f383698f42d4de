"""Collisions of the vehicle with the structure: a sphere of the vehicle's radius swept along the
path of its centre, against the world's mesh (spall depressions and rebar included; the ground
and the water are the dynamics' business and left out).

    detector = CollisionDetector(world)             # sim.world.BridgeWorld
    simulation = Simulation(config, collisions=detector)

`CollisionDetector.sweep(p0, p1)` gives the first contact along a segment, or None. It queries
the mesh only when the vehicle can have come within its radius since the last query (the
distance found then, less the path flown since), so far from the structure it costs nothing.
The simulation (sim/simulation.py) reacts like ArduCopter's crash check: STATUSTEXT
"Crash: hit <element>", motors off (disarmed), and the vehicle stops at the contact and falls,
sliding along what it touches.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from flightlog import import_open3d

if TYPE_CHECKING:
    from sim.world import BridgeWorld

NOT_STRUCTURE = ("ground", "water")  # face materials that are not obstacles here


class CollisionConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    # centre to rotor tip of the simulated quadrotor (sim.vehicle.airframe: 0.225 m arm + 0.127 m rotor)
    radius_m: float = Field(0.35, gt=0.0)
    sweep_step_fraction: float = Field(0.5, gt=0.0, le=1.0)  # sweep samples at most this x radius apart
    query_margin_m: float = Field(0.05, ge=0.0)  # query again once the budget falls below this


@dataclass
class Collision:
    """A contact of the vehicle with the structure."""

    t_ns: int
    element: str  # e.g. "pier1"
    face: str  # e.g. "pier1/+x"
    p_world: np.ndarray  # (3,) vehicle centre at the contact, m
    p_contact_world: np.ndarray  # (3,) the structure point touched
    speed_m_s: float  # speed into the surface at the contact
    normal_world: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) surface to vehicle

    def to_dict(self) -> dict:
        return {
            "t_ns": int(self.t_ns),
            "element": self.element,
            "face": self.face,
            "p_world_m": [round(float(v), 4) for v in self.p_world],
            "p_contact_world_m": [round(float(v), 4) for v in self.p_contact_world],
            "speed_m_s": round(float(self.speed_m_s), 3),
        }

    @property
    def message(self) -> str:
        """The STATUSTEXT (at most 50 characters)."""
        return f"Crash: hit {self.element} at {self.speed_m_s:.1f} m/s"[:50]


@dataclass
class Contact:
    """The nearest structure point to a vehicle position within reach of its radius."""

    distance_m: float
    point_world: np.ndarray  # (3,)
    normal_world: np.ndarray  # (3,) unit, from the structure towards the vehicle
    element: str
    face: str


class CollisionDetector:
    """Swept-sphere contacts of the vehicle against a world's structure (see the module docstring)."""

    def __init__(self, world: BridgeWorld, config: CollisionConfig | None = None):
        o3d = import_open3d()
        self.config = config or CollisionConfig()
        materials = np.array([f.material for f in world.faces])
        keep = ~np.isin(materials[world.tri_face], NOT_STRUCTURE)
        if not np.any(keep):
            raise ValueError("collision detection: the world has no structure to collide with")
        self._tri_face = world.tri_face[keep]
        tris = world.triangles[keep]
        used, inverse = np.unique(tris.ravel(), return_inverse=True)
        verts = world.vertices[used].astype(np.float32)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor(verts), o3d.core.Tensor(inverse.reshape(-1, 3).astype(np.uint32))
        )
        self._face_element = [f.element for f in world.faces]
        self._face_name = [f.name for f in world.faces]
        self._budget_m = -1.0  # distance the vehicle may still fly before the next query
        self.queries = 0

    @property
    def radius_m(self) -> float:
        return self.config.radius_m

    def nearest(self, p_world: np.ndarray) -> list[Contact]:
        """The nearest structure point to each of the positions (N, 3)."""
        o3d = import_open3d()
        p = np.asarray(p_world, dtype=np.float32).reshape(-1, 3)
        ans = self.scene.compute_closest_points(o3d.core.Tensor(p))
        self.queries += 1
        q = ans["points"].numpy().astype(np.float64)
        tri = ans["primitive_ids"].numpy().astype(np.int64)
        tri_n = ans["primitive_normals"].numpy().astype(np.float64)
        out = []
        for k in range(len(p)):
            d_vec = p[k].astype(np.float64) - q[k]
            dist = float(np.linalg.norm(d_vec))
            n = d_vec / dist if dist > 1e-9 else tri_n[k] / max(float(np.linalg.norm(tri_n[k])), 1e-12)
            face = int(self._tri_face[tri[k]])
            out.append(Contact(dist, q[k], n, self._face_element[face], self._face_name[face]))
        return out

    def sweep(self, p0: np.ndarray, p1: np.ndarray) -> Contact | None:
        """The first contact (distance below the radius) along the segment p0 -> p1, or None."""
        p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
        travel = float(np.linalg.norm(p1 - p0))
        self._budget_m -= travel
        if self._budget_m > self.config.query_margin_m:
            return None
        step = self.config.sweep_step_fraction * self.config.radius_m
        n = max(1, int(np.ceil(travel / step)))
        pts = p0 + np.linspace(0.0, 1.0, n + 1)[1:, None] * (p1 - p0)
        contacts = self.nearest(pts)
        for c in contacts:
            if c.distance_m < self.config.radius_m:
                self._budget_m = -1.0  # in contact: look again next step
                return c
        self._budget_m = contacts[-1].distance_m - self.config.radius_m
        return None

    def reset(self) -> None:
        """Forget the distance budget (after the vehicle was moved)."""
        self._budget_m = -1.0
