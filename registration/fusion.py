"""TSDF fusion of stereo depth with the optimised poses (open3d VoxelBlockGrid, CPU) and the
surface map it yields: a triangle mesh whose vertices are the map's surface cells."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from flightlog import import_open3d
from registration.config import FusionConfig
from registration.frames import FrameDepth


@dataclass
class SurfaceMap:
    """The fused surface. Vertex i is surface cell i (about one voxel across)."""

    vertices_world: np.ndarray  # (N, 3) float64, m
    normals_world: np.ndarray  # (N, 3) unit, pointing towards the cameras (outward)
    colors: np.ndarray  # (N, 3) float32 in [0, 1]
    triangles: np.ndarray  # (M, 3) int32
    _scene: object = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.vertices_world)

    @cached_property
    def vertex_area_m2(self) -> np.ndarray:
        """Area of each cell: a third of the area of every triangle around the vertex (computed once:
        the map does not change)."""
        v, t = self.vertices_world, self.triangles
        a = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
        out = np.zeros(len(v))
        for k in range(3):
            np.add.at(out, t[:, k], a / 3.0)
        return out

    @property
    def area_m2(self) -> float:
        return float(self.vertex_area_m2.sum())

    def legacy_mesh(self):
        o3d = import_open3d()
        m = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(self.vertices_world),
            o3d.utility.Vector3iVector(self.triangles.astype(np.int32)),
        )
        m.vertex_normals = o3d.utility.Vector3dVector(self.normals_world)
        m.vertex_colors = o3d.utility.Vector3dVector(self.colors.astype(np.float64))
        return m

    @property
    def scene(self):
        """An open3d RaycastingScene of the mesh (built once)."""
        if self._scene is None:
            o3d = import_open3d()
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(self.vertices_world.astype(np.float32), self.triangles.astype(np.uint32))
            self._scene = scene
        return self._scene

    def cast(self, origins: np.ndarray, dirs: np.ndarray, grey: bool = False) -> dict[str, np.ndarray]:
        """Ray cast: t_hit (inf on a miss), the nearest vertex of the hit triangle (-1 on a miss) and the
        cosine between the ray and the surface normal (positive when facing the ray); with `grey`,
        also the map's grey level where the ray hits (0-1, barycentric over the triangle; NaN on a
        miss)."""
        o3d = import_open3d()
        rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
        ans = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = ans["t_hit"].numpy()
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        hit = np.isfinite(t)
        vid = np.full(len(t), -1, dtype=np.int64)
        cos = np.zeros(len(t), dtype=np.float32)
        out = {"t_hit": t, "vertex": vid, "cos_incidence": cos}
        if grey:
            out["grey"] = np.full(len(t), np.nan)
        if hit.any():
            uv = ans["primitive_uvs"].numpy()[hit]
            bary = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
            tri = self.triangles[prim[hit]]
            vid[hit] = tri[np.arange(len(tri)), np.argmax(bary, axis=1)]
            n = ans["primitive_normals"].numpy()[hit]
            cos[hit] = np.abs(np.sum(n * dirs[hit], axis=1))
            if grey:
                out["grey"][hit] = np.sum(self.colors[tri, 0] * bary, axis=1)
        return out

    def cast_from(
        self, T_world_cam: np.ndarray, dirs_cam: np.ndarray, grey: bool = False
    ) -> dict[str, np.ndarray]:
        """`cast` of rays from a camera at pose `T_world_cam`, directions `dirs_cam` in its frame."""
        d = dirs_cam @ T_world_cam[:3, :3].T
        return self.cast(np.broadcast_to(T_world_cam[:3, 3], d.shape), d, grey)


class TsdfFusion:
    """Integrates FrameDepth after FrameDepth; `surface()` extracts the map."""

    def __init__(self, cfg: FusionConfig, K_rect: np.ndarray, max_depth_m: float):
        o3d = import_open3d()
        self.o3d = o3d
        self.cfg = cfg
        self.max_depth_m = float(max_depth_m)
        self.device = o3d.core.Device("CPU:0")
        self.vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight", "color"),
            attr_dtypes=(o3d.core.float32, o3d.core.float32, o3d.core.float32),
            attr_channels=((1), (1), (3)),
            voxel_size=cfg.voxel_m,
            block_resolution=cfg.block_resolution,
            block_count=cfg.block_count,
            device=self.device,
        )
        self.K = o3d.core.Tensor(np.asarray(K_rect, dtype=np.float64))
        self.frames = 0
        self._cam_centres: list[np.ndarray] = []

    def integrate(self, frame: FrameDepth) -> None:
        o3d = self.o3d
        depth = np.nan_to_num(frame.depth_rect_m, nan=0.0).astype(np.float32)
        if not (depth > 0).any():
            return
        depth_img = o3d.t.geometry.Image(o3d.core.Tensor(depth[..., None]))
        gray = (frame.left_rect.astype(np.float32) / 255.0)[..., None]
        color_img = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(np.repeat(gray, 3, axis=2))))
        extrinsic = o3d.core.Tensor(np.linalg.inv(frame.T_world_rect))
        trunc = self.cfg.sdf_trunc_voxels
        try:
            blocks = self.vbg.compute_unique_block_coordinates(
                depth_img, self.K, extrinsic, 1.0, self.max_depth_m, trunc
            )
        except RuntimeError as exc:  # open3d aborts when no valid pixel in range touches a block
            if "No block is touched" not in str(exc):
                raise
            return
        self.vbg.integrate(blocks, depth_img, color_img, self.K, extrinsic, 1.0, self.max_depth_m, trunc)
        self.frames += 1
        self._cam_centres.append(frame.T_world_rect[:3, 3].copy())

    def surface(self) -> SurfaceMap:
        """The mesh at the zero crossing, small pieces removed, normals towards the cameras."""
        if self.frames == 0:
            raise ValueError("no depth was fused: every frame had empty depth")
        mesh = self.vbg.extract_triangle_mesh(weight_threshold=self.cfg.min_weight).to_legacy()
        if len(mesh.triangles) == 0:
            raise ValueError("the fused volume holds no surface (too few views of any place?)")
        mesh.remove_duplicated_vertices()
        mesh.remove_degenerate_triangles()
        if self.cfg.min_component_vertices > 0:
            clusters, counts, _ = mesh.cluster_connected_triangles()
            clusters, counts = np.asarray(clusters), np.asarray(counts)
            tri = np.asarray(mesh.triangles)
            # a cluster's vertex count is about half its triangle count
            small = counts[clusters] * 0.5 < self.cfg.min_component_vertices
            mesh.remove_triangles_by_mask(small)
            del tri
            mesh.remove_unreferenced_vertices()
        mesh = _canonical_order(mesh)
        mesh.compute_vertex_normals()
        v = np.asarray(mesh.vertices)
        n = np.asarray(mesh.vertex_normals)
        centres = np.asarray(self._cam_centres)
        from scipy.spatial import cKDTree

        _, near = cKDTree(centres).query(v)
        flip = np.sum((centres[near] - v) * n, axis=1) < 0
        n[flip] *= -1
        colors = (
            np.asarray(mesh.vertex_colors, dtype=np.float32)
            if mesh.has_vertex_colors()
            else np.full((len(v), 3), 0.5, np.float32)
        )
        return SurfaceMap(v.copy(), n.copy(), colors, np.asarray(mesh.triangles, dtype=np.int32).copy())


def _canonical_order(mesh):
    """The mesh with its vertices sorted by position and its triangles by their vertices (winding
    kept). The voxel block grid's parallel hash map hands out blocks in a different order on every
    run, and so the extracted mesh's order; everything downstream (cell ids, regions, sums) then
    depends only on the fused surface."""
    o3d = import_open3d()
    v = np.asarray(mesh.vertices)
    t = np.asarray(mesh.triangles, dtype=np.int64)
    order = np.lexsort(v.T[::-1])  # by x, then y, then z
    rank = np.empty(len(v), np.int64)
    rank[order] = np.arange(len(v))
    t = rank[t]
    first = np.argmin(t, axis=1)  # rotate each triangle to start at its lowest vertex
    t = np.take_along_axis(t, (first[:, None] + np.arange(3)) % 3, axis=1)
    t = t[np.lexsort(t.T[::-1])]
    out = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(v[order]), o3d.utility.Vector3iVector(t.astype(np.int32))
    )
    if mesh.has_vertex_colors():
        out.vertex_colors = o3d.utility.Vector3dVector(np.asarray(mesh.vertex_colors)[order])
    return out
