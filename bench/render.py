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
    """Head poses (4x4) along three short passes, n in all, all in free space."""
    pier = next(f for f in world.faces if f.name == "pier1/-y")
    deck = world.element("deck")
    y_mid, z_under = (deck.y0 + deck.y1) / 2, deck.z0 - 1.5
    x_lo, x_hi = _longest_free_run(world, deck.x0, deck.x1, y_mid, z_under, margin_m=1.0)
    poses = []
    for k in range(n):
        s = k / max(n - 1, 1)
        T = np.eye(4)
        if k < n * 0.45:  # along the pier face, 1.5 m off, looking at it
            T[:3, :3] = Rotation.from_euler("ZY", [np.pi / 2, 0.0]).as_matrix()
            T[:3, 3] = pier.to_world(np.array(0.2 + 0.5 * s), np.array(1.5 + 2 * s)) + 1.5 * pier.normal
        elif k < n * 0.9:  # under the deck between girders and pier caps, looking up
            T[:3, :3] = Rotation.from_euler("ZY", [0.0, -np.pi / 2]).as_matrix()  # pitch up 90 deg
            T[:3, 3] = [x_lo + (x_hi - x_lo) * s, y_mid, z_under]
        else:  # a wide view of the bridge
            T[:3, :3] = Rotation.from_euler("ZY", [1.0, 0.1]).as_matrix()
            T[:3, 3] = [0.0, 0.0, 2.5]
        if any(el.contains(T[:3, 3], 0.3)[0] for el in world.elements):
            raise RuntimeError(f"bench pose {k} lies inside the bridge: {T[:3, 3]}")
        poses.append(T)
    return poses


def _longest_free_run(
    world: BridgeWorld, x0: float, x1: float, y: float, z: float, margin_m: float
) -> tuple[float, float]:
    """The longest stretch of x in [x0, x1] along (y, z) clear of every element by margin_m."""
    cuts = sorted(
        (el.x0 - margin_m, el.x1 + margin_m)
        for el in world.elements
        if el.y0 - margin_m < y < el.y1 + margin_m and el.z0 - margin_m < z < el.z1 + margin_m
    )
    runs, a = [], x0
    for lo, hi in cuts:
        runs.append((a, min(lo, x1)))
        a = max(a, hi)
    runs.append((a, x1))
    best = max(runs, key=lambda r: r[1] - r[0])
    if best[1] <= best[0]:
        raise RuntimeError("bench: no free stretch under the deck")
    return best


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
    ap.add_argument("--block", type=int, default=StereoConfig().cast_block_px, help="cast_block_px")
    ap.add_argument("--save", type=Path, help="write a PNG of views (image, depth, labels)")
    args = ap.parse_args()
    console = Console(width=150)
    with console.status("building the world"):
        world = BridgeWorld()
        config = StereoConfig(cast_block_px=args.block).scaled(args.scale)
        renderer = StereoRenderer(world, config, threads=args.threads)
        every_cfg = config.model_copy(update={"cast_block_px": 1})
        every_pixel = StereoRenderer(world, every_cfg, threads=args.threads)
    poses = inspection_poses(world, args.frames)
    with console.status("warm-up pass (baking the textures in view, compiling)"):
        t0 = time.perf_counter()
        for T in poses:
            renderer.render(T)
        warm_s = time.perf_counter() - t0
        every_pixel.render(poses[0])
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
    wall = dict.fromkeys(("box", "bridge", "every", "render"), 0.0)
    cpu = dict(wall)

    def timed(key: str, fn, *a) -> None:
        t, c = time.perf_counter(), time.process_time()
        fn(*a)
        wall[key] += time.perf_counter() - t
        cpu[key] += time.process_time() - c

    for T, rb, rw in zip(poses, box_rays, bridge_rays, strict=True):  # interleaved: the same load for all
        timed("box", box_scene.cast_rays, rb)
        timed("bridge", world.scene.cast_rays, rw)
        timed("every", every_pixel.render, T)
        timed("render", renderer.render, T)
    n = len(poses)
    tm = renderer.timings
    rays_per_pair = tm.rays / n
    cal = renderer.calibrations["cam0"]
    table = Table(
        title=f"stereo rendering, {cal.width}x{cal.height}, {n} pairs, {args.threads} threads, "
        f"blocks of {args.block} px"
    )
    for c in ("what", "ms / pair", "pairs / s", "Mpixel rays / s", "vs box", "CPU ms / pair", "CPU vs box"):
        table.add_column(c, justify="right" if c != "what" else "left")

    def row(name: str, seconds: float, cpu_s: float) -> None:
        per, per_cpu = seconds / n, cpu_s / n
        table.add_row(
            name,
            f"{per * 1e3:.1f}",
            f"{1 / per:.2f}",
            f"{rays_per_pair / per / 1e6:.2f}",
            f"{per / (wall['box'] / n):.2f}x",
            f"{per_cpu * 1e3:.1f}",
            f"{per_cpu / (cpu['box'] / n):.2f}x",
        )

    row("baseline: cast_rays, one box", wall["box"], cpu["box"])
    row("cast_rays, the bridge", wall["bridge"], cpu["bridge"])
    row("render, every pixel cast", wall["every"], cpu["every"])
    row("render (total)", wall["render"], cpu["render"])
    row("  ray casting + interpolation", tm.cast_s, tm.cast_cpu_s)
    row("  texturing", tm.shade_s, tm.shade_cpu_s)
    row("  sensor (exposure, noise)", tm.sensor_s, tm.sensor_cpu_s)
    console.print(table)
    total = tm.cast_s + tm.shade_s + tm.sensor_s
    console.print(
        f"share of render time: ray casting {tm.cast_s / total:.0%}, texturing {tm.shade_s / total:.0%}, "
        f"sensor {tm.sensor_s / total:.0%}; open3d cast {tm.rays_cast / tm.rays:.1%} of the pixel rays "
        f"(the rest interpolated exactly); warm-up (baking, compiling) {warm_s:.1f} s; "
        f"texture memory {world.atlas.committed_bytes / 1e6:.0f} MB"
    )
    goal = 20.0
    achieved = n / wall["render"]
    cpu_bound = 2.0 * n / cpu["render"]  # both cores busy with the render alone
    console.print(
        f"goal {goal:.0f} pairs/s: {'met' if achieved >= goal else 'NOT met'} now ({achieved:.2f} pairs/s); "
        f"the box baseline alone reaches {n / wall['box']:.1f} pairs/s on this machine now. "
        f"CPU time per pair {cpu['render'] / n * 1e3:.1f} ms: at most {cpu_bound:.1f} pairs/s on 2 idle cores"
    )
    if args.save is not None:
        save_contact_sheet(renderer, [poses[0], poses[n // 2], poses[-1]], args.save)
        console.print(f"views: {args.save}")
    renderer.close()
    every_pixel.close()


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
