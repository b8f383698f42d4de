"""Sensor models: rendered depth and labels against analytic geometry, textures, exposure, blur, IMU."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flightlog import import_open3d
from sim.sensors import StereoConfig, StereoRenderer
from sim.sensors.camera import CameraRays
from sim.sensors.head import head_state
from sim.sensors.imu import ImuConfig, ImuModel
from sim.sensors.raycast import PrimaryRayCaster
from sim.sensors.surfaces import PlanarSurfaces
from sim.sensors.trajectory import ScriptedTrajectory
from sim.world import BridgeWorld, WorldConfig
from sim.world.world import MISS


@pytest.fixture(scope="module")
def world() -> BridgeWorld:
    return BridgeWorld()


@pytest.fixture(scope="module")
def renderer(world):
    r = StereoRenderer(world, seed=3)
    yield r
    r.close()


def head_looking_at(target: np.ndarray, normal: np.ndarray, standoff_m: float) -> np.ndarray:
    """Head pose (4x4) `standoff_m` out along a surface normal, cam0 looking straight at the target."""
    n = np.asarray(normal, dtype=float)
    if abs(n[2]) < 0.5:
        R = Rotation.from_euler("ZY", [np.arctan2(-n[1], -n[0]), 0.0])
    else:
        pitch = np.pi / 2 if n[2] < 0 else -np.pi / 2  # look up at an underside, down at a top
        R = Rotation.from_euler("ZY", [0.0, -pitch])
    cam0_in_head = StereoConfig().calibrations()["cam0"].T_body_cam[:3, 3]
    T = np.eye(4)
    T[:3, :3] = R.as_matrix()
    T[:3, 3] = np.asarray(target) + standoff_m * n - R.apply(cam0_in_head) + R.apply([0, 0, 0])
    return T


def face_named(world, name):
    return next(f for f in world.faces if f.name == name)


def test_rays_follow_the_distortion_model():
    cal = StereoConfig().calibrations()["cam0"]
    rays = CameraRays(cal)
    px = cal.project(rays.dirs_cam[::101])
    u, v = np.meshgrid(np.arange(cal.width), np.arange(cal.height))
    expect = np.stack([u.ravel(), v.ravel()], 1)[::101]
    assert np.abs(px - expect).max() < 1e-6
    assert abs(float(np.median(rays.pixel_angle_rad)) - 1 / 458.0) < 2e-4


def test_depth_of_a_pier_face_equals_the_analytic_distance(world, renderer):
    f = face_named(world, "pier1/-y")
    target = f.to_world(np.array(f.size_u_m / 2), np.array(2.5))
    T = head_looking_at(target, f.normal, 1.5)
    view = renderer.render(T)["cam0"]
    cal = renderer.calibrations["cam0"]
    T_wc = T @ cal.T_body_cam
    d_w = renderer.rays["cam0"].dirs_cam @ T_wc[:3, :3].T
    c = T_wc[:3, 3]
    t = ((f.origin - c) @ f.normal) / (d_w @ f.normal)
    u, v = f.to_surface(c + t[:, None] * d_w)
    on_face = (u > 0.005) & (u < f.size_u_m - 0.005) & (v > 0.005) & (v < f.size_v_m - 0.005) & (t > 0)
    for s in world.spalls:
        if s.face == f.index:
            u0, v0, u1, v1 = s.bbox(pad_m=0.01)
            on_face &= ~((u > u0) & (u < u1) & (v > v0) & (v < v1))
    z_true = t * renderer.rays["cam0"].dirs_cam[:, 2]
    z = view.depth_m.ravel()
    assert on_face.sum() > 50_000
    err = np.abs(z[on_face] - z_true[on_face])
    assert err.max() < 1e-3
    assert 1.4 < np.median(z_true[on_face]) < 1.7


def _spall_view(world, renderer, min_extent):
    s = None
    truth = {d.id: d for d in world.defects_truth().defects}
    for sp in world.spalls:
        d = truth[sp.id]
        if d.extent_m >= min_extent and abs(d.normal_world[2]) < 0.5:
            s = sp
            break
    d = truth[s.id]
    T = head_looking_at(np.asarray(d.centroid_world), np.asarray(d.normal_world), 1.5)
    return s, d, T


def _project(renderer, T_world_head, pts_world, cam="cam0"):
    cal = renderer.calibrations[cam]
    T_cw = np.linalg.inv(T_world_head @ cal.T_body_cam)
    p = np.asarray(pts_world) @ T_cw[:3, :3].T + T_cw[:3, 3]
    return cal.project(p)


def test_spall_label_mask_lands_on_its_projected_outline(world, renderer):
    _, d, T = _spall_view(world, renderer, 0.1)
    views = renderer.render(T)
    for cam in ("cam0", "cam1"):
        labels = views[cam].labels
        px = _project(renderer, T, d.outline_world, cam)
        poly = np.zeros(labels.shape, np.uint8)
        cv2.fillPoly(poly, [np.round(px * 16).astype(np.int32).reshape(-1, 1, 2)], 1, cv2.LINE_8, 4)
        spall = labels == 2
        assert spall.sum() > 500
        outside = cv2.distanceTransform((1 - poly).astype(np.uint8), cv2.DIST_L2, 5)
        inside = cv2.distanceTransform(poly, cv2.DIST_L2, 5)
        assert outside[spall].max() <= 1.5  # no labelled pixel further than ~1 px outside the outline
        assert spall[inside > 1.5].all()  # every pixel more than ~1 px inside is labelled


@pytest.mark.parametrize("standoff_m", [1.5, 3.0, 5.0])
def test_spall_labels_cover_its_opening_at_any_distance(world, renderer, standoff_m):
    """Farther away the labels come from coarser mip levels; a spall's label is the majority of the
    texels there (not any of them), so its labelled area stays the opening's."""
    _, d, _ = _spall_view(world, renderer, 0.1)
    T = head_looking_at(np.asarray(d.centroid_world), np.asarray(d.normal_world), standoff_m)
    labels = renderer.render(T)["cam0"].labels
    px = _project(renderer, T, d.outline_world)
    poly = np.zeros((labels.shape[0] * 16, labels.shape[1] * 16), np.uint8)  # the outline's area in px
    cv2.fillPoly(poly, [np.round(px * 16 + 7.5).astype(np.int32).reshape(-1, 1, 2)], 1)
    area_px = poly.sum() / 256.0
    assert area_px > 40
    near = cv2.dilate(cv2.resize(poly, labels.shape[::-1], interpolation=cv2.INTER_AREA), np.ones((7, 7)))
    assert ((labels == 2) & (near > 0)).sum() / area_px == pytest.approx(1.0, abs=0.04)  # not other spalls


def test_crack_labels_follow_the_crack_and_it_darkens_the_image(world, renderer):
    truth = world.defects_truth()
    crack = next(
        c
        for c in truth.of_kind("crack")
        if c.max_width_m >= 0.0015 and abs(c.normal_world[2]) < 0.5 and c.extent_m < 1.0
    )
    T = head_looking_at(np.asarray(crack.centroid_world), np.asarray(crack.normal_world), 1.5)
    view = renderer.render(T)["cam0"]
    line = np.zeros(view.labels.shape, np.uint8)
    for poly in crack.polylines_world:
        px = _project(renderer, T, poly)
        cv2.polylines(
            line, [np.round(px * 16).astype(np.int32).reshape(-1, 1, 2)], False, 1, 1, cv2.LINE_8, 4
        )
    dist = cv2.distanceTransform((1 - line).astype(np.uint8), cv2.DIST_L2, 5)
    on = (view.labels == 1) & (dist < 25)  # other cracks may be in view further away
    assert on.sum() > 100
    assert np.quantile(dist[on], 0.99) <= 1.5 and dist[on].max() <= 2.5
    near = (dist <= 0.5) & (line > 0)
    assert on[near].mean() > 0.9
    ring = (dist >= 4) & (dist <= 7) & (view.labels == 0)
    assert view.radiance[on].mean() < 0.9 * view.radiance[ring].mean()


def test_subpixel_crack_darkens_by_its_covered_share(world):
    """Area-coverage anti-aliasing: a crack much thinner than a texel still darkens it proportionally."""
    from sim.world.texture import band_coverage

    cov = band_coverage(np.array([0.0, 0.0005, 0.00095, 0.0015]), 0.0003, 0.002)
    np.testing.assert_allclose(cov, [0.15, 0.15, 0.1, 0.0], atol=1e-6)
    # Summed over texels across the crack, the coverage equals width / texel wherever the crack lies.
    for offset in (0.0, 0.0003, 0.0007):
        x = np.arange(-5, 6) * 0.002 + offset
        assert band_coverage(x, 0.0004, 0.002).sum() == pytest.approx(0.2, abs=1e-6)


def test_the_same_surface_looks_the_same_in_both_cameras(world, renderer):
    f = face_named(world, "pier2/-y")
    T = head_looking_at(f.to_world(np.array(f.size_u_m / 2), np.array(3.0)), f.normal, 2.0)
    views = renderer.render(T)
    z = views["cam0"].depth_m.ravel()
    ok = np.nonzero(z > 0)[0][::37]
    cal0 = renderer.calibrations["cam0"]
    p_c0 = renderer.rays["cam0"].dirs_cam[ok] * (z[ok] / renderer.rays["cam0"].dirs_cam[ok, 2])[:, None]
    T_wc0 = T @ cal0.T_body_cam
    p_w = p_c0 @ T_wc0[:3, :3].T + T_wc0[:3, 3]
    px1 = _project(renderer, T, p_w, "cam1")
    inside = (px1[:, 0] > 1) & (px1[:, 0] < 750) & (px1[:, 1] > 1) & (px1[:, 1] < 478)
    r1 = cv2.remap(
        views["cam1"].radiance,
        px1[inside, 0].astype(np.float32).reshape(-1, 1),
        px1[inside, 1].astype(np.float32).reshape(-1, 1),
        cv2.INTER_LINEAR,
    ).ravel()
    r0 = views["cam0"].radiance.ravel()[ok][inside]
    assert inside.sum() > 2000
    assert np.corrcoef(r0, r1)[0, 1] > 0.85


def test_texture_is_rich_enough_for_corner_tracking(world, renderer):
    f = face_named(world, "pier1/-y")
    for standoff in (1.0, 3.0, 5.0):
        T = head_looking_at(f.to_world(np.array(f.size_u_m / 2), np.array(2.5)), f.normal, standoff)
        img = renderer.render(T)["cam0"].image
        corners = cv2.goodFeaturesToTrack(img, 300, 0.01, 10)
        assert corners is not None and len(corners) >= 100, standoff


def test_auto_exposure_adapts_to_shade_under_the_deck(world):
    r = StereoRenderer(world, seed=1)
    deck = world.element("deck")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZY", [0.0, -np.pi / 2]).as_matrix()
    T[:3, 3] = [(deck.x0 + deck.x1) / 2 - 2.0, (deck.y0 + deck.y1) / 2, deck.z0 - 2.5]
    sunny = np.eye(4)
    sunny[:3, :3] = Rotation.from_euler("ZY", [np.pi / 2, 0.0]).as_matrix()
    sunny[:3, 3] = [0.0, 0.0, 2.0]
    r.render(sunny)
    bright_exposure = r.response.scale
    first = r.render(T)["cam0"].image.mean()
    for _ in range(9):
        last = r.render(T)["cam0"].image.mean()
    r.close()
    assert first < 0.7 * r.config.exposure.target_dn  # the shade is dark before the camera adapts
    assert abs(last - r.config.exposure.target_dn) < 0.25 * r.config.exposure.target_dn
    assert r.response.scale > 2 * bright_exposure


def test_motion_blur_smears_the_image(world):
    f = face_named(world, "pier1/-y")
    T = head_looking_at(f.to_world(np.array(f.size_u_m / 2), np.array(2.5)), f.normal, 1.5)
    sharp_cfg = StereoConfig()
    sharp_cfg.exposure.auto = False
    sharp_cfg.exposure.fixed_exposure_s = 0.008
    sharp_cfg.exposure.noise = False
    blur_cfg = sharp_cfg.model_copy(update={"motion_blur": True})
    v = np.array([2.5, 0.0, 0.0])
    imgs = []
    for cfg in (sharp_cfg, blur_cfg):
        r = StereoRenderer(world, cfg)
        imgs.append(r.render(T, v, np.zeros(3))["cam0"].image.astype(np.float32))
        r.close()
    gx = [np.abs(np.diff(i, axis=1)).mean() for i in imgs]
    assert gx[1] < 0.7 * gx[0]


def test_head_kinematics_match_finite_differences():
    traj = ScriptedTrajectory()
    t0, h = traj.t0_ns + 1_234_000_000, 1_000_000  # 1 ms
    s = [head_state(traj.snapshot(t0 + k * h)) for k in (-1, 0, 1)]
    dt = h * 1e-9
    v_num = (s[2].p_world - s[0].p_world) / (2 * dt)
    a_num = (s[2].p_world - 2 * s[1].p_world + s[0].p_world) / dt**2
    np.testing.assert_allclose(s[1].v_world, v_num, atol=1e-5)
    np.testing.assert_allclose(s[1].a_world, a_num, atol=2e-3)
    w_num = (s[0].R_world_head.inv() * s[2].R_world_head).as_rotvec() / (2 * dt)
    np.testing.assert_allclose(s[1].omega_head, w_num, atol=1e-5)
    # Roll stays 0 (earth-stabilised), whatever the vehicle does.
    yaw_pitch_roll = s[1].R_world_head.as_euler("ZYX")
    assert abs(yaw_pitch_roll[2]) < 1e-9


def test_imu_noise_matches_the_configured_densities():
    cfg = ImuConfig()
    imu = ImuModel(cfg, seed=5)
    head = head_state(
        ScriptedTrajectory(
            amplitude_m=(0, 0, 0),
            yaw_amplitude_rad=0,
            tilt_amplitude_rad=0,
            gimbal_pitch_amplitude_rad=0,
            gimbal_yaw_amplitude_rad=0,
        ).snapshot(0)
    )
    n = 40_000
    s = [imu.sample(head) for _ in range(n)]
    gyro = np.array([x.gyro_rad_s - x.gyro_true_rad_s - x.gyro_bias_rad_s for x in s])
    acc = np.array([x.accel_m_s2 - x.accel_true_m_s2 - x.accel_bias_m_s2 for x in s])
    bg = np.diff(np.array([x.gyro_bias_rad_s for x in s]), axis=0)
    ba = np.diff(np.array([x.accel_bias_m_s2 for x in s]), axis=0)
    rate = cfg.rate_hz
    for est, want in (
        (gyro.std(0), cfg.gyroscope_noise_density * np.sqrt(rate)),
        (acc.std(0), cfg.accelerometer_noise_density * np.sqrt(rate)),
        (bg.std(0), cfg.gyroscope_random_walk / np.sqrt(rate)),
        (ba.std(0), cfg.accelerometer_random_walk / np.sqrt(rate)),
    ):
        np.testing.assert_allclose(est, want, rtol=0.1)
    # Gravity: at rest the accelerometer reads +g up in the level head frame.
    np.testing.assert_allclose(s[0].accel_true_m_s2, [0, 0, cfg.gravity_m_s2], atol=1e-9)


def test_a_crack_thinner_than_a_pixel_still_darkens_its_pixels(world, renderer):
    truth = world.defects_truth()
    fine = [c for c in truth.of_kind("crack") if c.max_width_m < 0.001 and abs(c.normal_world[2]) < 0.5]
    assert fine
    crack = max(fine, key=lambda c: c.max_width_m)
    T = head_looking_at(np.asarray(crack.centroid_world), np.asarray(crack.normal_world), 1.5)
    view = renderer.render(T)["cam0"]
    gsd_m = 1.5 / 458.0
    on, off, expect = [], [], []
    for poly, widths in zip(crack.polylines_world, crack.widths_m, strict=True):
        px = _project(renderer, T, poly).astype(np.float32)
        tangent = np.gradient(px, axis=0)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1)
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
        inside = (px[:, 0] > 8) & (px[:, 0] < 744) & (px[:, 1] > 8) & (px[:, 1] < 472)

        def sample(p):
            return cv2.remap(view.radiance, p[:, :1], p[:, 1:], cv2.INTER_LINEAR).ravel()

        on.append(sample(px)[inside])
        off.append(0.5 * (sample(px + 4 * normal) + sample(px - 4 * normal))[inside])
        expect.append(np.asarray(widths)[inside] / gsd_m)
    on, off, expect = np.concatenate(on), np.concatenate(off), np.concatenate(expect)
    assert len(on) > 50 and expect.mean() < 0.35  # well under a pixel wide
    darkening = 1.0 - on.mean() / off.mean()
    # Area coverage: about (width / pixel) x (1 - crack albedo ratio), spread by the filtering.
    assert darkening > 0.3 * expect.mean() * (1 - world.config.texture.crack_interior_albedo_ratio)
    assert darkening < 1.5 * expect.mean()


def test_scaled_cameras_keep_the_field_of_view():
    full, half = StereoConfig(), StereoConfig().scaled(0.5)
    assert half.resolution == (376, 240)
    c_full, c_half = full.calibrations()["cam0"], half.calibrations()["cam0"]
    corner = np.array([[0.3, -0.2, 1.0]])
    np.testing.assert_allclose((c_half.project(corner) + 0.5) * 2, c_full.project(corner) + 0.5, atol=1e-9)
    np.testing.assert_array_equal(c_half.T_body_cam, c_full.T_body_cam)


# ------------------------------------------------------------ sparse primary rays
def _free_head_poses(world: BridgeWorld, n: int, seed: int) -> list[np.ndarray]:
    """Random head poses around and under the bridge, outside every element, some close to a face."""
    rng = np.random.default_rng(seed)
    deck = world.element("deck")
    poses = []
    while len(poses) < n:
        if len(poses) % 3 == 2:  # close-up of a random face point, slanted
            f = world.faces[int(rng.integers(len(world.faces)))]
            if f.material != "concrete":
                continue
            target = f.to_world(np.array(rng.uniform(0, f.size_u_m)), np.array(rng.uniform(0, f.size_v_m)))
            p = target + rng.uniform(0.3, 2.0) * f.normal + rng.normal(0, 0.3, 3)
            look = target - p
        else:
            p = np.array(
                [
                    rng.uniform(deck.x0 - 6, deck.x1 + 6),
                    rng.uniform(deck.y0 - 8, deck.y1 + 8),
                    rng.uniform(0.3, deck.z1 + 4),
                ]
            )
            look = rng.normal(size=3)
        if any(el.contains(p, 0.2)[0] for el in world.elements):
            continue
        yaw = np.arctan2(look[1], look[0])
        pitch = -np.arctan2(look[2], np.hypot(look[0], look[1]))
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("ZY", [yaw, np.clip(pitch, -1.5, 1.5)]).as_matrix()
        T[:3, 3] = p
        poses.append(T)
    return poses


def _faces_of(world, triangle: np.ndarray) -> np.ndarray:
    return np.where(triangle == MISS, -1, world.tri_face[np.minimum(triangle, len(world.tri_face) - 1)])


@pytest.mark.parametrize("seed", [0, 7])
def test_sparse_casting_equals_casting_every_pixel(world, seed):
    """Interpolated pixels hit the same face at the same distance as casting each pixel would."""
    w = world if seed == 0 else BridgeWorld(WorldConfig.for_seed(seed))
    cfg = StereoConfig().scaled(0.5)
    rays = {n: CameraRays(c) for n, c in cfg.calibrations().items()}
    every = PrimaryRayCaster(w, rays, block_px=1)
    cast_share = []
    for block in (4, 8):
        sparse = PrimaryRayCaster(w, rays, block_px=block)
        for T in _free_head_poses(w, 24, seed + block):
            poses = {n: T @ c.T_body_cam for n, c in cfg.calibrations().items()}
            a, b = sparse.cast(poses), every.cast(poses)
            cast_share.append(sparse.rays_cast / sum(len(r.z) for r in rays.values()))
            for n in poses:
                fa, fb = _faces_of(w, a[n].triangle), _faces_of(w, b[n].triangle)
                # a ray exactly through an edge shared by two faces may go either way
                assert np.count_nonzero(fa != fb) <= 2, (block, n, T[:3, 3])
                hit = (fa == fb) & (fa >= 0)
                np.testing.assert_allclose(a[n].t_hit[hit], b[n].t_hit[hit], rtol=0, atol=2e-5)
    assert np.median(cast_share) < 0.5  # and most pixels were interpolated


class _MeshWorld:
    """The part of BridgeWorld the ray caster uses, for a hand-made mesh (one face per part)."""

    def __init__(self, parts: list[tuple[np.ndarray, np.ndarray]]):
        o3d = import_open3d()
        self.vertices = np.concatenate([v for v, _ in parts])
        offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
        self.triangles = np.concatenate([t + o for (_, t), o in zip(parts, offsets, strict=True)])
        self.tri_face = np.concatenate([np.full(len(t), k, np.int32) for k, (_, t) in enumerate(parts)])
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(self.vertices.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(self.triangles.astype(np.int32))
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(mesh)

    def cast_rays_first(self, rays):
        res = self.scene.cast_rays(import_open3d().core.Tensor.from_numpy(np.ascontiguousarray(rays)))
        return res["t_hit"].numpy(), res["primitive_ids"].numpy()


def _box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[(hi if b >> k & 1 else lo)[k] for k in range(3)] for b in range(8)])
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    t = np.array([[a, b, c] for a, b, c, d in quads] + [[a, c, d] for a, b, c, d in quads])
    return v, t


def test_thin_and_small_occluders_inside_a_block_are_not_missed():
    """A wire thinner than a pixel and a box smaller than a block, in front of a wall, between the rays
    through the block corners: the interpolation must notice them."""
    wall = (np.array([[-5.0, -5, 6], [5, -5, 6], [-5, 5, 6], [5, 5, 6]]), np.array([[0, 1, 3], [0, 3, 2]]))
    wire = _box([-3, 0.1001, 2.0], [3, 0.1031, 2.003])  # 3 mm at 2 m: under a pixel (4.4 mm)
    pebble = _box([0.3, -0.3, 3.0], [0.32, -0.28, 3.02])  # 2 cm at 3 m: 3 px
    slab = _box([-0.45, 0.31, 4.0], [-0.3, 0.33, 5.0])  # seen edge-on, 2 cm wide
    w = _MeshWorld([wall, wire, pebble, slab])
    cal = StereoConfig().calibrations()["cam0"]
    rays = {"cam0": CameraRays(cal)}
    T = np.eye(4)  # the camera at the origin looking along +z at the wall
    every = PrimaryRayCaster(w, rays, block_px=1).cast({"cam0": T})["cam0"]
    for block in (8, 16):
        sparse = PrimaryRayCaster(w, rays, block_px=block)
        got = sparse.cast({"cam0": T})["cam0"]
        fa, fb = _faces_of(w, got.triangle), _faces_of(w, every.triangle)
        for face in (1, 2, 3):
            assert np.count_nonzero(fb == face) > 4  # each occluder is seen by some pixels
        np.testing.assert_array_equal(fa, fb)
        hit = fb >= 0
        np.testing.assert_allclose(got.t_hit[hit], every.t_hit[hit], rtol=0, atol=2e-5)
        assert sparse.rays_cast < 0.25 * len(got.t_hit)  # the open wall was interpolated


def test_planar_surfaces_of_the_bridge(world):
    s = PlanarSurfaces.from_mesh(world.vertices, world.triangles, world.tri_face)
    spall_faces = {sp.face for sp in world.spalls}
    for f in world.faces:
        tris = np.nonzero(world.tri_face == f.index)[0]
        comps = set(s.tri_component[tris]) - {-1}
        if f.material == "rebar":
            assert not comps  # curved: occluder groups only
            continue
        if f.material == "ground":
            assert comps  # planar pieces along the stream banks
            continue
        rects = []
        for c in comps:
            u, v = f.to_surface(s.polygon[c, : s.polygon_size[c]])
            rects.append((u.min(), u.max(), v.min(), v.max()))
        # one polygon is the face's rectangle, with the holes of its spall depressions covered
        rects.sort(key=lambda r: (r[1] - r[0]) * (r[3] - r[2]))
        np.testing.assert_allclose(rects[-1], [0, f.size_u_m, 0, f.size_v_m], atol=1e-7, err_msg=f.name)
        if f.index in spall_faces:  # the depressions' facets are not interpolated; flat rims may be
            assert np.count_nonzero(s.tri_component[tris] < 0) > 0
            boxes = [sp.bbox(pad_m=3 * sp.mesh_step_m) for sp in world.spalls if sp.face == f.index]
            for u0, u1, v0, v1 in rects[:-1]:
                assert any(b[0] <= u0 and u1 <= b[2] and b[1] <= v0 and v1 <= b[3] for b in boxes), f.name
        else:
            assert len(rects) == 1, f.name
    # every spall depression lies in an occluder group's box
    lo, hi = s.group_box[:, 0], s.group_box[:, 1]
    for sp in world.spalls:
        f = world.faces[sp.face]
        c = f.to_world(np.array(sp.center_uv_m[0]), np.array(sp.center_uv_m[1]), 0.002)
        assert np.any(np.all((lo <= c + 1e-9) & (c - 1e-9 <= hi), axis=1)), sp.id


def test_a_lightmap_snapshot_never_sees_an_offset_without_its_data(world):
    """The shading pass reads the packed lightmaps without the GIL while another thread may append
    one: a snapshot taken before an append keeps that face unlit (it is baked on the next
    attempt), and every offset a snapshot shows lies inside its own data."""
    from sim.sensors.shading import SurfaceShader

    shader = SurfaceShader(world)
    lit = [f for f in range(len(shader.separate_light)) if shader.separate_light[f]][:2]
    assert len(lit) == 2
    shader._add_lightmap(lit[0])
    before = shader.lightmaps()
    shader._add_lightmap(lit[1])
    after = shader.lightmaps()
    assert before[0][lit[1]] == -1 and after[0][lit[1]] >= 0
    for off, w, h, _, data in (before, after):
        for f in np.nonzero(off >= 0)[0]:
            assert off[f] + w[f] * h[f] <= len(data)


def test_a_bad_pixel_in_the_first_frame_does_not_set_the_exposure(world):
    """Auto-exposure primes on the first frame's mean radiance: a NaN or infinite pixel there
    must not leave every later image black."""
    from sim.sensors.camera import ExposureConfig
    from sim.sensors.exposure import SensorResponse

    rng = np.random.default_rng(0)
    rad = rng.uniform(0.5, 1.5, (48, 64)).astype(np.float32)
    good = SensorResponse(ExposureConfig(), seed=1)
    good.prime(rad)
    bad = rad.copy()
    bad[3, 4], bad[10, 11] = np.nan, np.inf
    r = SensorResponse(ExposureConfig(), seed=1)
    r.prime([bad])
    assert np.isfinite(r.scale) and r.scale == pytest.approx(good.scale, rel=1e-3)
    img = r.to_dn(rad, np.ones_like(rad))
    assert 20 < img.mean() < 230
    r.update(float("nan"))  # a metering step that went wrong keeps the exposure
    assert r.scale == pytest.approx(good.scale, rel=1e-3)
