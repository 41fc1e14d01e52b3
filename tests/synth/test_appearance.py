"""Clothing, skin and hair: random outfits, textures, albedo per pixel."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.synth.appearance import REGIONS, Appearance, Texture, random_appearance
from semvol_cli.synth.lighting import Lighting, random_lighting
from semvol_cli.synth.raster import rasterize


# ------------------------------------------------------------------------------------ appearance
def test_random_appearance_is_deterministic_for_a_seed_and_varies_across_seeds():
    a = random_appearance(np.random.default_rng(5))
    b = random_appearance(np.random.default_rng(5))
    assert a == b
    outfits = {json.dumps(random_appearance(np.random.default_rng(s)).to_dict()) for s in range(8)}
    assert len(outfits) == 8
    kinds = {random_appearance(np.random.default_rng(s)).top.kind for s in range(40)}
    assert kinds == {"plain", "stripes", "checks", "noise"}


def test_appearance_and_lighting_round_trip_through_json():
    for seed in range(5):
        rng = np.random.default_rng(seed)
        app, light = random_appearance(rng), random_lighting(rng)
        assert Appearance.from_dict(json.loads(json.dumps(app.to_dict()))) == app
        assert Lighting.from_dict(json.loads(json.dumps(light.to_dict()))) == light
    assert set(app.to_dict()) == set(REGIONS) | {"matches_background", "sleeves", "legs"}


def test_clothing_can_be_dressed_in_the_background_colour_and_it_is_recorded():
    bg = (118.0, 134.0, 146.0)
    app = random_appearance(np.random.default_rng(0), background_bgr=bg, match_probability=1.0,
                            shading_level=0.8)
    assert app.matches_background == ("top", "trousers", "shoes")
    for name in app.matches_background:
        np.testing.assert_allclose(getattr(app, name).colour, np.array(bg) / 0.8)
    assert random_appearance(np.random.default_rng(0), match_probability=0.0).matches_background \
        == ()
    assert random_appearance(np.random.default_rng(0), background_bgr=None,
                             match_probability=1.0).matches_background == ()
    with pytest.raises(ParameterError, match="unknown regions"):
        Appearance(matches_background=("cape",))


def test_textures_follow_their_pattern():
    along = np.column_stack([np.zeros(400), np.zeros(400), np.linspace(0.0, 0.4, 400)])
    stripes = Texture(kind="stripes", colour=(200, 0, 0), colour2=(0, 0, 200), period_m=0.1)
    col = stripes.evaluate(along + 1e-4)
    first = col[:, 0] > 100
    np.testing.assert_array_equal(first, ((along[:, 2] + 1e-4) % 0.1) < 0.05)
    checks = Texture(kind="checks", colour=(200, 0, 0), colour2=(0, 0, 200), period_m=0.1)
    c = checks.evaluate(np.array([[0.01, 0.01, 0.01], [0.06, 0.01, 0.01], [0.06, 0.06, 0.01]]))
    assert c[0, 0] == 200 and c[1, 2] == 200 and c[2, 0] == 200
    noise = Texture(kind="noise", colour=(50, 50, 50), colour2=(150, 150, 150), period_m=0.05,
                    seed=3)
    n1 = noise.evaluate(along)
    assert n1.min() >= 50 and n1.max() <= 150 and n1.std() > 5
    assert np.abs(np.diff(n1[:, 0])).max() < 10  # smooth at 1 mm steps
    np.testing.assert_array_equal(n1, noise.evaluate(along))
    assert not np.array_equal(n1, dataclasses.replace(noise, seed=4).evaluate(along))
    plain = Texture(colour=(10, 20, 30))
    np.testing.assert_array_equal(plain.evaluate(along), np.tile([10, 20, 30], (400, 1)))
    with pytest.raises(ParameterError, match="kind"):
        Texture(kind="paisley")


def test_albedo_per_pixel_takes_each_pixels_region_texture(look_camera):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    verts = np.asarray(sphere.vertices) + [0.0, 0.0, 1.0]
    regions = np.where(verts[:, 2] > 1.0, REGIONS.index("top"), REGIONS.index("trousers"))
    app = Appearance(top=Texture(colour=(200, 10, 10)), trousers=Texture(colour=(10, 10, 200)))
    cam = look_camera(target=(0.0, 0.0, 1.0))
    fr = rasterize(cam, verts, np.asarray(sphere.faces))
    alb = app.pixel_albedo(fr, regions, verts)
    assert alb.shape == (cam.height, cam.width, 3)
    assert np.all(alb[~fr.mask] == 0)
    points = fr.interpolate(verts)
    up = alb.reshape(-1, 3)[fr.pixels()][:, 0] > 100
    clear = np.abs(points[:, 2] - 1.0) > 0.08  # a triangle from the border between regions
    assert clear.mean() > 0.7
    np.testing.assert_array_equal(up[clear], points[clear, 2] > 1.0)
    with pytest.raises(ShapeError, match="regions"):
        app.albedo(np.array([7]), np.zeros((1, 3)))


def test_clothing_regions_follow_the_cut_of_the_outfit():
    names = ("head", "neck", "torso", "pelvis", "upper_arm", "forearm", "hand", "thigh", "shin",
             "foot")
    body = np.arange(len(names))
    long_cut = Appearance().clothing_regions(body, names)
    assert [REGIONS[i] for i in long_cut] == ["skin", "skin", "top", "trousers", "top", "top",
                                              "skin", "trousers", "trousers", "shoes"]
    short = Appearance(sleeves="short", legs="short").clothing_regions(body, names)
    assert REGIONS[short[names.index("forearm")]] == "skin"
    assert REGIONS[short[names.index("shin")]] == "skin"
    # with rest-pose vertices the crown and the back of a head are hair, the face is not
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    head = np.asarray(sphere.vertices) + [0.0, 0.0, 1.6]
    labels = Appearance().clothing_regions(np.zeros(len(head), int), names, vertices=head)
    hair = labels == REGIONS.index("hair")
    assert np.all(hair[head[:, 2] > 1.68])
    face = (head[:, 1] < -0.07) & (np.abs(head[:, 2] - 1.6) < 0.03)
    assert face.any() and not np.any(hair[face])
    with pytest.raises(ParameterError, match="sleeves"):
        Appearance(sleeves="none")
