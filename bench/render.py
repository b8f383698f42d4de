"""Stereo rendering speed: pairs/s and rays/s at 752x480, and where the time goes.

    python bench/render.py [--frames 30] [--threads 2]

Renders a short scripted inspection (a pier face at 1.5 m, the deck underside, a
wide view) after one warm-up pass that bakes the textures in view, and times
it. Baseline, measured in the same run on the same rays: open3d's cast_rays
against a single box (the least any ray-cast renderer pays here), and against
the bridge. Goal: >= 20 pairs/s on 2 cores (a 20 Hz flight records in real time).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.spatial.transform import Rotation

from flightlog import import_open3d
from sim.sensors import StereoConfig, StereoRenderer
from sim.sensors.renderer import RenderTimings
from sim.world import BridgeWorld


def inspection_poses(world: BridgeWorld, n: int) -> list[np.ndarray]:
    """Head poses (4x4) along three short passes, n in all."""
    pier = next(f for f in world.faces if f.name == "pier1/-y")
    deck = world.element("deck")
    poses = []
    for k in range(n):
        s = k / max(n - 1, 1)
        T = np.eye(4)
        if k < n * 0.45:  # along the pier face, 1.5 m off, looking at it
            T[:3, :3] = Rotation.from_euler("ZY", [np.pi / 2, 0.0]).as_matrix()
            T[:3, 3] = pier.to_world(np.array(0.2 + 0.5 * s), np.array(1.5 + 2 * s)) + 1.5 * pier.normal
        elif k < n * 0.9:  # under the deck between girders, looking up
            T[:3, :3] = Rotation.from_euler("ZY", [0.0, -np.pi / 2]).as_matrix()  # pitch up 90 deg
            T[:3, 3] = [deck.x0 + 2 + 6 * s, (deck.y0 + deck.y1) / 2, deck.z0 - 1.5]
        else:  # a wide view of the bridge
            T[:3, :3] = Rotation.from_euler("ZY", [1.0, 0.1]).as_matrix()
            T[:3, 3] = [0.0, 0.0, 2.5]
        poses.append(T)
    return poses


def rays_of(renderer: StereoRenderer, T_world_head: np.ndarray) -> np.ndarray:
    out = []
    for name, cal in renderer.calibrations.items():
        T = T_world_head @ cal.T_body_cam
        d = (renderer.rays[name].dirs_cam @ T[:3, :3].T).astype(np.float32)
        r = np.empty((len(d), 6), np.float32)
        r[:, :3] = T[:3, 3]
        r[:, 3:] = d
        out.append(r)
    return np.concatenate(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--scale", type=float, default=1.0, help="camera resolution factor (StereoConfig.scaled)")
    ap.add_argument("--save", type=Path, help="write a PNG of views (image, depth, labels)")
    args = ap.parse_args()
    console = Console()
    with console.status("building the world"):
        world = BridgeWorld()
        renderer = StereoRenderer(world, StereoConfig().scaled(args.scale), threads=args.threads)
    poses = inspection_poses(world, args.frames)
    with console.status("warm-up pass (baking the textures in view)"):
        t0 = time.perf_counter()
        for T in poses:
            renderer.render(T)
        warm_s = time.perf_counter() - t0
    o3d = import_open3d()
    box = o3d.t.geometry.TriangleMesh.from_legacy(o3d.geometry.TriangleMesh.create_box(4.0, 4.0, 4.0))
    box_scene = o3d.t.geometry.RaycastingScene()
    box_scene.add_triangles(box)
    box_rays = []
    for T in poses:  # the same ray bundles, from inside-out of a box around each camera
        r = rays_of(renderer, T)
        r[:, :3] = 2.0
        box_rays.append(o3d.core.Tensor(r))
    bridge_rays = [o3d.core.Tensor(rays_of(renderer, T)) for T in poses]
    renderer.timings = RenderTimings()
    t_box = t_bridge = t_render = 0.0
    for T, rb, rw in zip(poses, box_rays, bridge_rays, strict=True):
        t = time.perf_counter()
        box_scene.cast_rays(rb)
        t_box += time.perf_counter() - t
        t = time.perf_counter()
        world.scene.cast_rays(rw)
        t_bridge += time.perf_counter() - t
        t = time.perf_counter()
        renderer.render(T)
        t_render += time.perf_counter() - t
    n = len(poses)
    tm = renderer.timings
    rays_per_pair = tm.rays / n
    table = Table(
        title=f"stereo rendering, {renderer.calibrations['cam0'].width}x"
        f"{renderer.calibrations['cam0'].height}, {n} pairs, {args.threads} threads"
    )
    for c in ("what", "ms / pair", "pairs / s", "Mrays / s", "vs box cast"):
        table.add_column(c, justify="right" if c != "what" else "left")

    def row(name: str, seconds: float) -> None:
        per = seconds / n
        table.add_row(
            name,
            f"{per * 1e3:.1f}",
            f"{1 / per:.2f}",
            f"{rays_per_pair / per / 1e6:.2f}",
            f"{per / (t_box / n):.2f}x",
        )

    row("baseline: cast_rays, one box", t_box)
    row("cast_rays, the bridge", t_bridge)
    row("render (total)", t_render)
    row("  ray casting", tm.cast_s)
    row("  texturing", tm.shade_s)
    row("  sensor (exposure, noise)", tm.sensor_s)
    console.print(table)
    total = tm.cast_s + tm.shade_s + tm.sensor_s
    console.print(
        f"share of render time: ray casting {tm.cast_s / total:.0%}, texturing {tm.shade_s / total:.0%}, "
        f"sensor {tm.sensor_s / total:.0%}; warm-up (baking) {warm_s:.1f} s; "
        f"texture memory {world.atlas.committed_bytes / 1e6:.0f} MB"
    )
    goal = 20.0
    achieved = n / t_render
    console.print(
        f"goal {goal:.0f} pairs/s: {'met' if achieved >= goal else 'NOT met'} ({achieved:.2f} pairs/s); "
        f"the box baseline alone reaches {n / t_box:.1f} pairs/s on this machine now"
    )
    if args.save is not None:
        save_contact_sheet(renderer, [poses[0], poses[n // 2], poses[-1]], args.save)
        console.print(f"views: {args.save}")
    renderer.close()


def save_contact_sheet(renderer: StereoRenderer, poses: list[np.ndarray], path: Path) -> None:
    """cam0 image, cam1 image, ground-truth depth and labels of a few poses, as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(poses), 4, figsize=(16, 2.6 * len(poses)), squeeze=False)
    for row, T in zip(axes, poses, strict=True):
        for _ in range(4):  # let the auto-exposure settle
            views = renderer.render(T)
        c0, c1 = views["cam0"], views["cam1"]
        row[0].imshow(c0.image, cmap="gray", vmin=0, vmax=255)
        row[1].imshow(c1.image, cmap="gray", vmin=0, vmax=255)
        d = np.where(c0.depth_m > 0, c0.depth_m, np.nan)
        im = row[2].imshow(d, cmap="viridis")
        fig.colorbar(im, ax=row[2], fraction=0.03, label="depth m")
        row[3].imshow(c0.labels, cmap="brg", vmin=0, vmax=2, interpolation="nearest")
        for ax, title in zip(row, ("cam0", "cam1", "depth (cam0)", "labels: crack, spalling"), strict=True):
            ax.set_title(title, fontsize=9)
            ax.axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


if __name__ == "__main__":
    main()
