"""Defects only on the structure: prism distances and faces, structure.yaml errors, regions filtered."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from registration.structure_mask import Prism, StructureMask, read_structure

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [0.0, 2.0]])


def test_prism_distance_inside_on_faces_and_off():
    pr = Prism("pier", SQUARE, 0.0, 5.0)
    p = np.array(
        [
            [0.5, 1.0, 2.0],  # inside
            [1.0, 1.0, 3.0],  # on the east face
            [1.4, 1.0, 3.0],  # 0.4 m east of it
            [0.5, 1.0, -0.3],  # 0.3 m below the base (the ground under it)
            [2.0, 3.0, 6.0],  # off a corner: (1, 1, 1)
        ]
    )
    np.testing.assert_allclose(pr.distance_m(p), [0.0, 0.0, 0.4, 0.3, np.sqrt(3.0)], atol=1e-12)


def test_mask_keeps_the_structure_and_drops_the_ground(tmp_path):
    path = tmp_path / "structure.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "t",
                "elements": [
                    {"name": "pier1", "kind": "pier", "footprint": SQUARE.tolist(),
                     "base_z_m": 0.0, "top_z_m": 5.0},
                    {"name": "deck", "kind": "deck", "footprint": [[-5, -1], [6, -1], [6, 3], [-5, 3]],
                     "base_z_m": 5.0, "top_z_m": 5.5},
                ],
            }
        )
    )  # fmt: skip
    mask = StructureMask(read_structure(path), tolerance_m=0.3)
    on = mask.on_structure(np.array([[1.05, 1.0, 2.0], [-3.0, 0.0, 4.9], [3.0, 1.0, 0.0], [-2.0, 2.0, 1.0]]))
    assert on.tolist() == [True, True, False, False]  # pier face, deck underside, ground, air


@pytest.mark.parametrize("footprint", [SQUARE, SQUARE[::-1]], ids=["ccw", "cw"])
def test_prism_faces_point_outwards_whichever_way_the_footprint_runs(footprint):
    pr = Prism("pier", footprint, 0.0, 5.0)
    faces = pr.faces
    normals = {tuple(np.round(n, 6)) for n, _ in faces}
    assert normals == {(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)}
    east = next(dist for n, dist in faces if n[0] > 0.5)
    top = next(dist for n, dist in faces if n[2] > 0.5)
    assert east(np.array([1.2, 1.0, 2.0])) == pytest.approx(0.2)
    assert east(np.array([1.0, 2.5, 2.0])) == pytest.approx(0.5)  # past the face's end
    assert top(np.array([0.5, 1.0, 5.1])) == pytest.approx(0.1)
    assert top(np.array([1.3, 1.0, 5.4])) == pytest.approx(0.5)  # off the top's edge


def test_a_surface_must_face_the_way_the_structure_does():
    """The pier's east face and its foot: a surface facing east is on it; the ground beside it
    (facing up, within the tolerance of the pier's base), and the map's 45 degree bevel where the
    two meet, are not; the pier's top faces up."""
    mask = StructureMask([Prism("pier", SQUARE, 0.0, 5.0)], tolerance_m=0.3)
    up, east = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    bevel = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    foot = np.array([1.05, 1.0, -0.05])
    assert mask.on_face(foot, east, 30.0)
    assert mask.on_face(foot, east + 0.5 * up, 30.0)  # 27 degrees off
    assert not mask.on_face(foot, bevel, 30.0)
    assert not mask.on_face(np.array([1.2, 1.0, 0.0]), up, 30.0)  # the ground at the foot
    assert mask.on_face(np.array([0.5, 1.0, 5.02]), up, 30.0)  # the pier's top
    assert not mask.on_face(np.array([2.0, 1.0, 2.0]), east, 30.0)  # 1 m off the face
    assert mask.on_face(foot, bevel, 50.0)  # the angle is the setting's


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        ({"elements": []}, "no elements"),
        ({"elements": [{"name": "p", "footprint": [[0, 0], [1, 0], [1, 1]], "top_z_m": 1.0}]}, "'p'"),
    ],
)
def test_bad_structure_files_name_the_problem(tmp_path, doc, needle):
    path = tmp_path / "structure.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match=needle):
        read_structure(path)
    with pytest.raises(ValueError, match="cannot read"):
        read_structure(tmp_path / "missing.yaml")


def test_the_pipeline_drops_a_defect_on_no_face_of_the_structure():
    """What `register` does with each measured defect: one on the bevel at the pier's foot is
    dropped, one on the face kept; without a structure or with the check off, both are kept."""
    from types import SimpleNamespace

    from registration.config import RegistrationConfig
    from registration.pipeline import _faces_structure

    mask = StructureMask([Prism("pier", SQUARE, 0.0, 5.0)], tolerance_m=0.3)

    def defect(rid: str, p: list[float], n: list[float]) -> SimpleNamespace:
        return SimpleNamespace(id=rid, centroid_world=np.array(p), normal_world=np.array(n))

    on_face = defect("S001", [1.0, 1.0, 0.1], [1.0, 0.0, 0.0])
    bevel = defect("S002", [1.03, 1.0, 0.0], [0.6, 0.0, 0.8])
    cfg = RegistrationConfig()
    assert _faces_structure(on_face, mask, cfg) and not _faces_structure(bevel, mask, cfg)
    assert _faces_structure(bevel, None, cfg)
    off = RegistrationConfig.model_validate({"structure": {"max_normal_angle_deg": None}})
    assert _faces_structure(bevel, mask, off)
