"""Sensor models: rendered depth and labels against analytic geometry, textures, exposure, blur, IMU."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.sensors import StereoConfig, StereoRenderer
from sim.sensors.camera import CameraRays
from sim.sensors.head import head_state
from sim.sensors.imu import ImuConfig, ImuModel
from sim.sensors.trajectory import ScriptedTrajectory
from sim.world import BridgeWorld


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
