"""The simulated bridge world: geometry, structure export, defects and their ground truth, sky visibility."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from sim.world import BridgeWorld, WorldConfig


@pytest.fixture(scope="module")
def world() -> BridgeWorld:
    return BridgeWorld()


def _ccw(poly) -> bool:
    p = np.asarray(poly)
    return float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1))) > 0


def test_default_bridge_has_every_element_kind(world):
    kinds = [e.kind for e in world.elements]
    assert kinds.count("pier") >= 2 and kinds.count("pier_cap") == kinds.count("pier")
    assert kinds.count("abutment") == 2 and kinds.count("deck") == 1 and kinds.count("girder") >= 2
    deck = world.element("deck")
    assert 20.0 <= deck.x1 - deck.x0 <= 24.0 and 6.5 <= deck.z0 <= 7.5
    assert world.channel_x_m is not None  # water under the middle span
    assert any(f.material == "water" for f in world.faces)


def test_default_bridge_is_open_to_a_drone(world):
    """Two deep edge girders with a bay a drone flies in (>= 2 x 1 m clearance + room), caps flush
    with the piers along the bridge and with the girders across it, a diaphragm over each cap."""
    g1, g2 = world.element("girder1"), world.element("girder2")
    deck = world.element("deck")
    assert g2.y0 - g1.y1 >= 4.5  # the bay under the deck
    assert g1.y0 == pytest.approx(deck.y0) and g2.y1 == pytest.approx(deck.y1)  # no deck overhang
    assert g1.z1 - g1.z0 >= 1.0  # deep girders
    for k in (1, 2):
        pier, cap, dia = (
            world.element(f"pier{k}"),
            world.element(f"pier{k}_cap"),
            world.element(f"pier{k}_diaphragm"),
        )
        assert (cap.x0, cap.x1) == pytest.approx((pier.x0, pier.x1))
        assert (dia.x0, dia.x1) == pytest.approx((pier.x0, pier.x1))
        assert (cap.y0, cap.y1) == pytest.approx((deck.y0, deck.y1))
        assert (dia.y0, dia.y1, dia.z0, dia.z1) == pytest.approx((g1.y1, g2.y0, cap.z1, deck.z0))
        assert dia.kind == "girder"


def test_structure_export_matches_the_planner_format(world, tmp_path):
    path = world.write_structure_yaml(tmp_path / "structure.yaml")
    s = yaml.safe_load(path.read_text())
    assert s["name"] == "default-bridge"
    assert s["anchor"] == {"lat_deg": 40.8194, "lon_deg": -73.9499, "alt_m": 20.0}
    assert s["ground_z_m"] == 0.0 and s["water"]["z_m"] < 0 and _ccw(s["water"]["footprint"])
    names = set()
    for el in s["elements"]:
        assert set(el) == {"name", "kind", "footprint", "base_z_m", "top_z_m", "inspect"}
        assert el["kind"] in {"pier", "pier_cap", "deck", "girder", "abutment"}
        assert el["top_z_m"] > el["base_z_m"] and _ccw(el["footprint"]) and len(el["footprint"]) >= 3
        names.add(el["name"])
    assert len(names) == len(s["elements"])
    # Piers stand on the ground, caps on piers, girders under the deck.
    by = {e["name"]: e for e in s["elements"]}
    assert by["pier1"]["base_z_m"] == 0.0 and by["pier1"]["top_z_m"] == pytest.approx(
        by["pier1_cap"]["base_z_m"]
    )
    assert by["girder1"]["top_z_m"] == pytest.approx(by["deck"]["base_z_m"])


def test_world_yaml_round_trip_rebuilds_the_same_world(world, tmp_path):
    path = world.to_yaml(tmp_path / "world.yaml")
    again = BridgeWorld.from_yaml(path)
    assert again.config == world.config
    a, b = world.defects_truth(), again.defects_truth()
    assert [d.id for d in a.defects] == [d.id for d in b.defects]
    np.testing.assert_allclose(a.defects[0].centroid_world, b.defects[0].centroid_world)
    cfg = tmp_path / "cfg.yaml"
    world.config.to_yaml(cfg)
    assert WorldConfig.from_yaml(cfg) == world.config


def test_bad_world_yaml_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("bridge: {length_m: -3}\n")
    with pytest.raises(ValueError, match=r"bad\.yaml"):
        WorldConfig.from_yaml(bad)
    bad.write_text("bridge: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        WorldConfig.from_yaml(bad)


def test_seeds_vary_the_world_and_repeat_exactly():
    c1, c2 = WorldConfig.for_seed(1), WorldConfig.for_seed(2)
    assert c1.bridge.length_m != c2.bridge.length_m
    assert 20.0 <= c1.bridge.length_m <= 24.0 and 6.6 <= c1.bridge.deck_underside_z_m <= 7.6
    for seed in range(1, 20):  # every variant keeps the inspectable layout
        b = WorldConfig.for_seed(seed).bridge
        assert b.n_girders == 2 and b.deck_overhang_m == 0.0 and b.diaphragms
        assert b.cap_length_x_m == b.pier_length_x_m and b.cap_width_y_m == b.width_m
        assert b.width_m - 2 * b.girder_width_m >= 4.5
    w1, w1b = BridgeWorld(c1), BridgeWorld(WorldConfig.for_seed(1))
    t1, t1b = w1.defects_truth(), w1b.defects_truth()
    assert [d.centroid_world for d in t1.defects] == [d.centroid_world for d in t1b.defects]
    assert WorldConfig.for_seed(0) == WorldConfig()


def test_defect_ground_truth_is_complete_and_in_range(world):
    truth = world.defects_truth()
    d_cfg = world.config.defects
    cracks, spalls = truth.of_kind("crack"), truth.of_kind("spalling")
    assert len(cracks) == d_cfg.n_cracks + d_cfg.n_fine_cracks
    assert len(spalls) == d_cfg.n_spalls + d_cfg.n_small_spalls
    for c in cracks:
        assert 0.0002 * 0.99 <= c.max_width_m <= 0.005 * 1.01
        assert c.length_m > 0.1 and c.area_m2 == pytest.approx(c.length_m * c.mean_width_m, rel=1e-6)
        assert all(len(p) == len(w) for p, w in zip(c.polylines_world, c.widths_m, strict=True))
    for s in spalls:
        assert 0.028 <= s.extent_m <= 0.62 and 0.003 <= s.max_depth_m <= 0.061
        assert 0 < s.volume_m3 < s.area_m2 * s.max_depth_m
        assert s.mean_depth_m == pytest.approx(s.volume_m3 / s.area_m2)
        assert len(s.outline_world) >= 32
        # The outline lies on the element's surface plane.
        pts = np.asarray(s.outline_world)
        dist = (pts - np.asarray(s.centroid_world)) @ np.asarray(s.normal_world)
        assert np.abs(dist).max() < 1e-6
    # A mix the detector can be tested on: visible ones and some below the limit at 1.5 m standoff.
    assert (
        sum(c.max_width_m >= 0.001 for c in cracks) >= 10 and sum(c.max_width_m < 0.001 for c in cracks) >= 3
    )
    assert sum(s.extent_m >= 0.05 for s in spalls) >= 8 and sum(s.extent_m < 0.05 for s in spalls) >= 2
    assert any(s.rebar_exposed for s in spalls)
    assert len({d.element for d in truth.defects}) >= 5
    on = {d.element for d in truth.defects}
    assert {"pier1", "pier2"} & on and {"girder1", "girder2"} & on
    assert sum(d.element == "deck" and d.normal_world[2] < -0.5 for d in truth.defects) >= 3  # underside
    kinds = {d.kind for d in truth.distractors}
    assert {"formwork_joint", "tie_hole", "stain", "efflorescence", "marking"} <= kinds


def test_defects_lie_where_a_drone_can_image_them(world):
    """Every defect's centroid has a viewpoint 1.1 m out (straight or 0.5 m to a side) with 1.05 m
    clearance from every element: none in the strips along re-entrant corners."""
    d = world.config.defects
    for t in world.defects_truth().defects:
        c, n = np.asarray(t.centroid_world), np.asarray(t.normal_world)
        face = next(f for f in world.faces if f.element == t.element and np.allclose(f.normal, n))
        ok = False
        for off in [np.zeros(3)] + [
            d.inspection_offset_m * (np.cos(a) * face.e_u + np.sin(a) * face.e_v)
            for a in np.radians(np.arange(0, 360, 45))
        ]:
            p = c + d.inspection_height_m * n + off
            dist = min(
                float(
                    np.linalg.norm(
                        np.maximum.reduce([[e.x0, e.y0, e.z0] - p, p - [e.x1, e.y1, e.z1], np.zeros(3)])
                    )
                )
                for e in world.elements
            )
            ok |= dist >= d.inspection_clearance_m - 1e-6 and p[2] >= 0.5
        assert ok, t.id


def test_spalls_are_real_depressions_in_the_mesh(world):
    """A ray along the inward normal through a spall goes deeper than the surface by the spall's depth."""
    for s in world.spalls[:6]:
        f = world.faces[s.face]
        g = world._spall_geometry[s.id]
        iv, iu = np.unravel_index(np.argmax(g["depth"]), g["depth"].shape)
        u, v = g["us"][iu], g["vs"][iv]
        origin = f.to_world(np.array([u]), np.array([v]))[0] + 1.0 * f.normal
        t, _ = world.cast(origin[None], -f.normal[None])
        if s.rebar:  # a bar may sit above the deepest point
            assert t[0] >= 1.0 - 1e-4
            continue
        assert t[0] - 1.0 == pytest.approx(g["depth"][iv, iu], abs=2e-4)
    truth = {d.id: d for d in world.defects_truth().defects}
    assert truth[world.spalls[0].id].max_depth_m == pytest.approx(
        world._spall_geometry[world.spalls[0].id]["depth"].max()
    )


def test_a_spall_depression_opens_on_its_outline(world):
    """The mesh leaves the face where the truth's outline is: the area the surface lies below the face
    (rays along the inward normal on a 0.5 mm grid) is the outline's, not a grid step's band more."""
    from matplotlib.path import Path as MplPath

    truth = {d.id: d for d in world.defects_truth().defects}
    for s in [s for s in world.spalls if not s.rebar][:5]:
        f, d = world.faces[s.face], truth[s.id]
        u0, v0, u1, v1 = s.bbox(pad_m=0.01)
        step = 0.0005
        U, V = np.meshgrid(np.arange(u0, u1, step), np.arange(v0, v1, step))
        origin = f.to_world(U.ravel(), V.ravel()) + 0.5 * f.normal
        t, _ = world.cast(origin, np.broadcast_to(-f.normal, origin.shape).copy())
        below = t - 0.5 > 1e-5
        inside = MplPath(s.outline_uv(512)).contains_points(np.stack([U.ravel(), V.ravel()], 1))
        assert below.sum() * step**2 == pytest.approx(d.area_m2, rel=0.02), s.id
        assert (below & inside).sum() / inside.sum() > 0.97, s.id  # and it is the outline's area


def test_sky_visibility_drops_under_the_deck(world):
    deck = world.element("deck")
    open_field = world.sky_visibility(np.array([0.0, 0.0, 2.0]))
    under = world.sky_visibility(np.array([(deck.x0 + deck.x1) / 2 + 1.0, (deck.y0 + deck.y1) / 2, 3.0]))
    assert open_field > 0.8 and under < 0.4 and under < open_field
    assert (
        world.sky_visibility(np.array([(deck.x0 + deck.x1) / 2, (deck.y0 + deck.y1) / 2, deck.z0 + 0.1]))
        == 0.0
    )
    with pytest.raises(ValueError, match="not finite"):
        world.sky_visibility(np.array([np.nan, 0.0, 1.0]))
