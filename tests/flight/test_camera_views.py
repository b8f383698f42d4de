"""Planning camera, head orientation conventions, GSD with incidence, and ray-cast views."""

from __future__ import annotations

import numpy as np
import pytest

from flight import PlanningCamera, inspection_20mp_camera, sim_stereo_camera, structure_from_dict
from flight.camera import R_world_cam, look_direction, yaw_pitch_towards
from flight.planner.geometry import StructureGeometry
from flight.planner.surfaces import sample_cells, target_surfaces
from flight.planner.views import CameraPoses, ViewCriteria, count_views, worst_gsd


def test_presets_and_gsd():
    sim = sim_stereo_camera()
    assert (sim.width_px, sim.height_px) == (752, 480)
    assert sim.f_px == pytest.approx(457.3, abs=0.5)
    assert sim.standoff_for_gsd(0.003) == pytest.approx(1.37, abs=0.01)  # "about 1.4 m at 3 mm/px"
    cam = inspection_20mp_camera()
    assert cam.width_px * cam.height_px > 19.9e6
    assert cam.gsd_at(3.648) == pytest.approx(0.001)


def test_camera_from_a_flight_log_sensor_yaml(euroc_micro):
    cam = PlanningCamera.from_sensor_yaml(euroc_micro / "mav0" / "cam0" / "sensor.yaml")
    assert (cam.width_px, cam.height_px) == (752, 480)
    assert cam.fx_px == pytest.approx(458.654, abs=0.01)


@pytest.mark.parametrize(
    ("yaw", "pitch", "axis"),
    [
        (0.0, 0.0, [1, 0, 0]),
        (np.pi / 2, 0.0, [0, 1, 0]),
        (0.3, np.pi / 2, [0, 0, 1]),
        (0.0, -np.pi / 4, [1, 0, -1]),
    ],
)
def test_optical_axis_and_frames(yaw, pitch, axis):
    R = R_world_cam(yaw, pitch)[0]
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    np.testing.assert_allclose(R[:, 2], axis, atol=1e-12)  # camera z forward
    np.testing.assert_allclose(look_direction(yaw, pitch)[0], axis, atol=1e-12)
    assert R[2, 0] == pytest.approx(0.0, abs=1e-12)  # roll 0: image x stays horizontal
    assert np.linalg.det(R) == pytest.approx(1.0)
    y, p = yaw_pitch_towards(axis[None])
    if abs(pitch) < np.pi / 2 - 1e-9:
        assert y[0] == pytest.approx(yaw)
    assert p[0] == pytest.approx(pitch)


def test_worst_gsd_fronto_parallel_and_tilted():
    cam = PlanningCamera(width_px=1000, height_px=1000, fx_px=500, fy_px=500)
    # fronto-parallel plane 2 m ahead: 2/500 m per pixel everywhere in the image
    p = np.array([[0.0, 0.0, 2.0], [0.8, 0.5, 2.0]])
    T = np.tile(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), (2, 1, 1))
    np.testing.assert_allclose(worst_gsd(cam, p, T), 2.0 / 500, rtol=1e-9)
    # a plane tilted 60 deg about the image x axis, on the axis: stretched by 1 / cos 60
    th = np.radians(60)
    T = np.array([[[1.0, 0.0], [0.0, np.cos(th)], [0.0, np.sin(th)]]])
    assert worst_gsd(cam, p[:1], T)[0] == pytest.approx(2.0 / 500 / np.cos(th), rel=1e-9)


WALL = {
    "name": "wall",
    "anchor": {"lat_deg": 40.0, "lon_deg": -73.0, "alt_m": 10.0},
    "elements": [
        {
            "name": "w",
            "kind": "abutment",
            "footprint": [[0, 0], [10, 0], [10, 1], [0, 1]],
            "base_z_m": 0.0,
            "top_z_m": 4.0,
        }
    ],
}


def test_views_count_frustum_gsd_incidence_and_occlusion():
    s = structure_from_dict(WALL)
    g = StructureGeometry(s)
    surfaces = target_surfaces(s)
    cells = sample_cells(s, g, surfaces, 0.1, 1.0)
    cam = sim_stereo_camera()
    pinhole = cam.model_copy(update={"distortion": (0.0, 0.0, 0.0, 0.0)})
    south = next(x.index for x in surfaces if np.allclose(x.normal, [0, -1, 0]))
    # one camera 1.3 m south of the wall at x=5, z=2, looking north
    poses = CameraPoses(
        np.array([[5.0, -1.3, 2.0]]), np.array([np.pi / 2]), np.array([0.0]), np.zeros(1, int)
    )
    crit = ViewCriteria(gsd_max_m=0.003, max_incidence_rad=np.radians(60))
    v = count_views(g, pinhole, cells, poses, crit)
    seen = v > 0
    assert np.all(cells.surface[seen] == south)
    # without distortion, what it sees is the image footprint on the wall (2.1 x 1.35 m at 1.3 m)
    fw, fh = pinhole.footprint_m(1.3)
    assert cells.area[seen].sum() == pytest.approx(fw * fh, rel=0.15)
    # the barrel lens's edge pixels are coarser than 3 mm: only a rounded central part counts,
    # inside the sharp rectangle (0.67 x 0.65 m) and most of it
    v = count_views(g, cam, cells, poses, crit)
    seen = v > 0
    sw, sh = cam.sharp_footprint_m(1.3, 0.003)
    assert 0.65 * sw * sh <= cells.area[seen].sum() <= 1.05 * sw * sh
    p = cells.p[seen]
    assert np.all(np.abs(p[:, 0] - 5.0) <= sw / 2 + 0.1) and np.all(np.abs(p[:, 2] - 2.0) <= sh / 2 + 0.1)
    # at 2 m the GSD (2 / 457 = 4.4 mm) is too coarse: nothing counts
    far = CameraPoses(np.array([[5.0, -2.0, 2.0]]), np.array([np.pi / 2]), np.array([0.0]), np.zeros(1, int))
    assert count_views(g, cam, cells, far, crit).sum() == 0
    # from the north side, the wall hides the south face
    behind = CameraPoses(
        np.array([[5.0, 2.3, 2.0]]), np.array([-np.pi / 2]), np.array([0.0]), np.zeros(1, int)
    )
    v2 = count_views(g, cam, cells, behind, crit)
    assert not np.any(v2[cells.surface == south])
