"""Structure descriptions: the example loads; malformed files fail naming the file and field."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from flight import StructureError, load_structure, structure_from_dict
from flight.planner.geometry import StructureGeometry, triangulate_polygon
from flight.planner.surfaces import sample_cells, target_surfaces

GOOD = {
    "name": "t",
    "anchor": {"lat_deg": 40.0, "lon_deg": -73.0, "alt_m": 10.0},
    "elements": [
        {
            "name": "p",
            "kind": "pier",
            "footprint": [[0, 0], [1, 0], [1, 2], [0, 2]],
            "base_z_m": 0,
            "top_z_m": 5,
        },
        {
            "name": "d",
            "kind": "deck",
            "footprint": [[-1, -1], [3, -1], [3, 3], [-1, 3]],
            "base_z_m": 5,
            "top_z_m": 5.3,
        },
    ],
}


def _write(tmp_path, data) -> str:
    p = tmp_path / "structure.yaml"
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def test_example_bridge_loads(example_bridge):
    assert len(example_bridge.elements) == 11
    for el in example_bridge.elements:
        xy = el.footprint_xy
        area = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
        assert area > 0  # counter-clockwise
    _lo, hi = example_bridge.bounds()
    assert hi[2] == pytest.approx(6.75)


def test_default_bridge_from_sim_world_loads(default_bridge):
    kinds = {el.kind for el in default_bridge.elements}
    assert {"pier", "pier_cap", "deck", "girder", "abutment"} <= kinds


@pytest.mark.parametrize(
    ("mutate", "expect"),
    [
        (lambda d: d.pop("anchor"), "anchor: Field required"),
        (lambda d: d["anchor"].update(lat_deg=123), "anchor.lat_deg"),
        (lambda d: d["elements"][1].update(top_z_m=4.0), "elements[1] (d): top_z_m (4.0) must be above"),
        (lambda d: d["elements"][0].update(footprint=[[0, 0], [1, 0]]), "elements[0] (p).footprint"),
        (lambda d: d["elements"][0].update(footprint=[[0, 0], [1, 1], [1, 0], [0, 1]]), "cross"),
        (lambda d: d["elements"][0].update(kind="tower"), "elements[0] (p).kind"),
        (lambda d: d["elements"][0].update(base_z_m="low"), "elements[0] (p).base_z_m"),
        (lambda d: d["elements"][1].update(name="p"), "used twice"),
        (lambda d: d.update(elements=[]), "elements"),
        (lambda d: d["elements"][0].update(footprint=[[0, 0], [1, 0], [1, 0], [0, 2]]), "coincide"),
    ],
)
def test_malformed_structure_names_the_field(tmp_path, mutate, expect):
    import copy

    data = copy.deepcopy(GOOD)
    mutate(data)
    path = _write(tmp_path, data)
    with pytest.raises(StructureError) as exc:
        load_structure(path)
    assert str(path) in str(exc.value)
    assert expect in str(exc.value)


def test_yaml_syntax_error_gives_the_line(tmp_path):
    path = _write(tmp_path, "name: x\nanchor: {lat_deg: 1, lon_deg: 2\nelements: []\n")
    with pytest.raises(StructureError, match=r"not valid YAML at line \d+"):
        load_structure(path)


def test_missing_file_and_non_mapping(tmp_path):
    with pytest.raises(StructureError, match="cannot read"):
        load_structure(tmp_path / "nope.yaml")
    with pytest.raises(StructureError, match="expected a mapping"):
        load_structure(_write(tmp_path, "- 1\n- 2\n"))


def test_clockwise_footprint_is_reversed():
    import copy

    data = copy.deepcopy(GOOD)
    data["elements"][0]["footprint"] = [[0, 0], [0, 2], [1, 2], [1, 0]]
    s = structure_from_dict(data)
    xy = s.elements[0].footprint_xy
    area = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
    assert area == pytest.approx(2.0)


def test_round_trip_yaml(tmp_path, example_bridge):
    path = tmp_path / "s.yaml"
    example_bridge.to_yaml(path)
    again = load_structure(path)
    assert again.model_dump() == example_bridge.model_dump()


def test_triangulation_of_a_non_convex_footprint():
    L = np.array([[0, 0], [3, 0], [3, 1], [1, 1], [1, 3], [0, 3]], dtype=float)
    tris = triangulate_polygon(L)
    assert len(tris) == 4
    area = sum(
        0.5 * abs((L[b] - L[a])[0] * (L[c] - L[a])[1] - (L[b] - L[a])[1] * (L[c] - L[a])[0])
        for a, b, c in tris
    )
    assert area == pytest.approx(5.0)


def test_contact_faces_are_not_targets():
    s = structure_from_dict(GOOD)
    g = StructureGeometry(s)
    surfaces = target_surfaces(s)
    cells = sample_cells(s, g, surfaces, 0.25, 1.0)
    by_name = {surf.index: surf.name for surf in surfaces}
    names = {by_name[i] for i in np.unique(cells.surface)}
    assert "p.underside" not in names  # on the ground
    # the deck underside is a target, less the pier top it rests on (1 x 2 m of 4 x 4 m)
    deck_under = next(i for i, n in by_name.items() if n == "d.underside")
    area = cells.area[cells.surface == deck_under].sum()
    assert area == pytest.approx(16.0 - 2.0, abs=0.3)
    # pier walls are targets over their whole height (0-5 m)
    wall = cells.p[np.isin(cells.surface, [i for i, n in by_name.items() if n.startswith("p.wall")])]
    assert wall[:, 2].min() < 0.2 and wall[:, 2].max() > 4.8


def test_clearance_is_negative_inside_and_exact_outside():
    s = structure_from_dict(GOOD)
    g = StructureGeometry(s)
    c = g.clearance(np.array([[0.5, 1.0, 2.0], [3.0, 1.0, 2.0], [0.5, 1.0, 7.3]]))
    assert c[0] < 0
    assert c[1] == pytest.approx(2.0, abs=1e-4)
    assert c[2] == pytest.approx(2.0, abs=1e-4)
    # a segment through the pier is caught, one beside it is bounded correctly
    a = np.array([[-2.0, 1.0, 2.0], [-2.0, -0.5, 2.0]])
    b = np.array([[3.0, 1.0, 2.0], [3.0, -0.5, 2.0]])
    seg = g.segment_min_clearance(a, b)
    assert seg[0] < 0
    assert 0.5 - g.sample_step_m / 2 - 1e-6 <= seg[1] <= 0.5 + 1e-6
    fast = g.segment_min_clearance(a, b, refine_below=1.0)
    assert fast[0] < 0 and fast[1] == pytest.approx(seg[1], abs=1e-6)
