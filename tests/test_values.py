"""The scene model's types are values: built by keyword or position, immutable, compared
by their fields (or, holding arrays, by identity), printable and picklable (Dask sends
loaded scenes to its workers)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import zraster
from zraster.scene import Camera, Light, Limits, Material, RenderOptions, Scene

SCENE = {"width": 40, "height": 30, "ambient": 0.1, "camera": {"eye": [1, 2, 6], "fov_y_deg": 40},
         "lights": [{"type": "point", "position": [3, 4, 5], "intensity": [1, 0.8, 0.6]}],
         "objects": [{"primitive": {"type": "sphere", "radius": 1.2, "segments": 12, "rings": 8},
                      "material": {"color": [0.9, 0.3, 0.2], "ks": 0.5}},
                     {"mesh": {"positions": [[-2, -1, 0], [-1, -1, 0], [-2, 1, 0]], "triangles": [[0, 1, 2]]},
                      "transform": {"translate": [0, 0, 1]}}]}


def test_values_take_keywords_positions_and_defaults():
    assert Camera(eye=(1.0, 2.0, 3.0)).eye == (1.0, 2.0, 3.0)
    assert Camera("orthographic").projection == "orthographic"
    assert Camera().fov_y_deg == 45.0 and Material().ns == 32.0 and RenderOptions().samples == 1
    assert Light("point", (1.0, 1.0, 1.0), position=(0.0, 1.0, 0.0)).samples == (4, 4)
    assert Limits(max_side=64) == Limits(64, None, None)
    with pytest.raises(TypeError):
        Camera(fov=30)


def test_values_are_equal_by_their_fields_and_hash_alike():
    assert Camera(near=0.5) == Camera(near=0.5) and hash(Camera(near=0.5)) == hash(Camera(near=0.5))
    assert Camera(near=0.5) != Camera(near=0.25)
    assert Material() != RenderOptions() and Material() != (1.0, 1.0, 1.0)
    assert len({Material(), Material(), Material(ka=0.3)}) == 2


def test_types_holding_arrays_are_equal_only_to_themselves():
    a, b = zraster.load(SCENE), zraster.load(SCENE)
    assert a == a and a != b and a.objects[1] != b.objects[1]
    assert a.camera == b.camera and a.lights == b.lights  # plain values inside still compare by value
    assert len({a, b}) == 2
    result = zraster.render_result(a)
    assert result == result and result != zraster.render_result(a)


@pytest.mark.parametrize("value", [Camera(), Light("directional", (1.0, 1.0, 1.0), direction=(0.0, -1.0, 0.0)),
                                   Material(), RenderOptions(), Limits(), zraster.load({})])
def test_values_cannot_be_changed(value):
    name = type(value).__slots__[0]
    with pytest.raises(AttributeError, match="immutable"):
        setattr(value, name, 1)
    with pytest.raises(AttributeError, match="immutable"):
        delattr(value, name)
    with pytest.raises(AttributeError):
        value.extra = 1  # no field of that name, and no room for one


def test_a_value_prints_as_the_call_that_makes_it():
    assert repr(Material(ka=0.25)) == "Material(color=(1.0, 1.0, 1.0), ka=0.25, kd=0.7, ks=0.2, ns=32.0)"
    assert eval(repr(Camera(eye=(1.0, 2.0, 3.0)))) == Camera(eye=(1.0, 2.0, 3.0))  # noqa: S307
    assert repr(zraster.load(SCENE)).startswith("Scene(width=40, height=30, background=(0.0, 0.0, 0.0), camera=Camera(")


def test_a_loaded_scene_survives_pickling_and_copying_and_renders_the_same():
    scene = zraster.load(SCENE)
    image = zraster.render(scene)
    for again in (pickle.loads(pickle.dumps(scene)), copy.deepcopy(scene), copy.copy(scene)):
        assert type(again) is Scene and again.camera == scene.camera and again.render == scene.render
        for o, p in zip(scene.objects, again.objects):
            assert o.material == p.material and o.convex == p.convex
            np.testing.assert_array_equal(o.positions, p.positions)
            np.testing.assert_array_equal(o.matrix, p.matrix)
        np.testing.assert_array_equal(zraster.render(again), image)
    stats = zraster.render_result(scene).stats
    assert pickle.loads(pickle.dumps(stats)) == stats


def test_stats_list_every_field_of_the_core_in_order():
    stats = zraster.render_result(SCENE).stats
    fields = stats.as_dict()
    assert list(fields) == list(zraster.Stats.__slots__)
    assert fields["triangles_in"] == 12 * 2 * 7 + 1 and fields["simd"] in ("baseline", "avx2", "avx512")
    assert all(isinstance(v, int) for k, v in fields.items() if not k.startswith("seconds") and k != "simd")
    with pytest.raises(TypeError, match="Stats: expected exactly the fields"):
        zraster.Stats(**{k: v for k, v in fields.items() if k != "simd"})
    with pytest.raises(TypeError, match="Stats: expected exactly the fields"):
        zraster.Stats(**fields, extra=1)
