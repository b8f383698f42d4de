"""Defects only on the structure: prism distances, structure.yaml errors, regions filtered."""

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
