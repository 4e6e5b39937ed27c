"""Every class of bad scene input fails with a SceneError that names the JSON path."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import zraster
from scenes import lit_spheres

MESH = {"positions": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "triangles": [[0, 1, 2]]}


def with_(path, value, doc=None):
    """A copy of a valid scene with one field set (path like 'objects.0.mesh.triangles')."""
    doc = copy.deepcopy(doc or {"width": 16, "height": 16, "objects": [{"mesh": copy.deepcopy(MESH)}],
                                "lights": [{"type": "point", "position": [0, 0, 3]}]})
    *parents, last = path.split(".")
    node = doc
    for key in parents:
        node = node[int(key)] if key.isdigit() else node.setdefault(key, {})
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return doc


CASES = [
    # (scene, message the error must contain)
    (with_("colour", [1, 0, 0]), "colour: unknown field"),
    (with_("objects.0.material.shine", 3), "objects[0].material.shine: unknown field"),
    (with_("lights.0.direction", [0, 0, 1]), "lights[0].direction: unknown field"),
    (with_("objects.0.mesh.triangles", [[0, 1, 2], [0, 1, 40]]),
     "objects[0].mesh.triangles[1]: index 40 out of range (3 positions)"),
    (with_("objects.0.mesh.triangles", [[0, -1, 2]]), "objects[0].mesh.triangles[0]: index -1 is negative"),
    (with_("objects.0.mesh.triangles", [[0, 1.5, 2]]), "objects[0].mesh.triangles[0][1]: expected an integer index, got 1.5"),
    (with_("objects.0.mesh.triangles", [[0, 1, 2**40]]), "index 1099511627776 out of range"),
    (with_("objects.0.mesh.positions", [[0, 0, 0], [1, 0], [0, 1, 0]]), "objects[0].mesh.positions[1]: every row must be 3 numbers, got 2"),
    (with_("objects.0.mesh.positions", [[0, 0, 0], [1, 0, "x"], [0, 1, 0]]), "objects[0].mesh.positions[1][2]: expected a number, got a string"),
    (with_("objects.0.mesh.positions", [[0, 0, 0], [1, 0, True], [0, 1, 0]]), "objects[0].mesh.positions[1][2]: expected a number, got a boolean"),
    (with_("objects.0.mesh.positions", [[0, 0, 0], [1, 0, float("nan")], [0, 1, 0]]), "objects[0].mesh.positions[1]: NaN or infinity"),
    (with_("objects.0.mesh.normals", [[0, 0, 1]]), "objects[0].mesh.normals: 1 normals for 3 positions"),
    (with_("objects.0.mesh", {"positions": [[0, 0, 0]]}), "objects[0].mesh.triangles: required"),
    (with_("objects.0.primitive", {"type": "cube"}), "objects[0]: needs exactly one of mesh or primitive"),
    (with_("objects.0", {"material": {}}), "objects[0]: needs exactly one of mesh or primitive"),
    (with_("objects.0", {"primitive": {"type": "torus"}}), "objects[0].primitive.type: expected one of cube, sphere, pyramid, plane, got 'torus'"),
    (with_("objects.0", {"primitive": {"type": "cube", "radius": 1}}), "objects[0].primitive.radius: unknown field"),
    (with_("objects.0", {"primitive": {"type": "sphere", "segments": 2}}), "objects[0].primitive.segments: must be 3 .. 4096, got 2"),
    (with_("objects.0", {"primitive": {"type": "sphere", "rings": 8.5}}), "objects[0].primitive.rings: expected an integer, got 8.5"),
    (with_("objects.0", {"primitive": {"type": "cube", "size": 0}}), "objects[0].primitive.size: must be > 0"),
    (with_("objects.0.transform", {"scale": [1, 0, 1]}), "objects[0].transform.scale: must not be zero"),
    (with_("objects.0.transform", {"matrix": [[1, 0, 0, 0]] * 3 + [[0, 0, 0, 1]]}), "objects[0].transform.matrix: singular"),
    # a scale whose cube underflows (or overflows): the matrix has no inverse in doubles
    (with_("objects.0.transform", {"scale": 1e-150}), "objects[0].transform: the model matrix is singular in doubles"),
    (with_("objects.0.transform", {"scale": [1e200, 1e200, 1], "rotate_deg": [0, 30, 0]}),
     "objects[0].transform: the model matrix is singular in doubles (determinant inf)"),
    (with_("objects.0.transform", [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]), "objects[0].transform[3]: an affine matrix"),
    (with_("objects.0.transform", {"matrix": [[1, 0, 0, 0]] * 4, "translate": [0, 0, 0]}), "matrix cannot be combined"),
    (with_("objects.0.transform", [[1, 0, 0]]), "objects[0].transform: expected 4 rows of 4 numbers"),
    (with_("objects.0.material", {"ka": -0.1}), "objects[0].material.ka: must be >= 0, got -0.1"),
    (with_("objects.0.material", {"color": [1, 1]}), "objects[0].material.color: expected 3 numbers, got 2"),
    (with_("width", 0), "width: must be 1 .. 32768, got 0"),
    (with_("width", 64.0), "width: expected an integer, got 64.0"),
    (with_("height", True), "height: expected an integer, got true"),
    (with_("background", [0, 0, 2]), "background: each channel must be in [0, 1]"),
    (with_("ambient", "bright"), "ambient: expected a number, got a string"),
    (with_("camera.projection", "fisheye"), "camera.projection: expected one of perspective, orthographic, got 'fisheye'"),
    (with_("camera.eye", [0, 0, 0]), "camera.target: equals eye"),
    (with_("camera.up", [0, 0, 2]), "camera.up: parallel to the view direction"),
    (with_("camera.fov_y_deg", 180), "camera.fov_y_deg: must be < 180, got 180"),
    (with_("camera.near", 0), "camera.near: must be > 0, got 0"),
    (with_("camera", {"near": 5, "far": 1}), "camera.far: must be > near (5), got 1"),
    (with_("camera", {"ortho_height": -1}), "camera.ortho_height: must be > 0"),
    (with_("lights.0", {"type": "spot", "position": [0, 0, 1]}), "lights[0].type: expected one of point, directional, area, got 'spot'"),
    (with_("lights.0", {"type": "point"}), "lights[0].position: required for a point light"),
    (with_("lights.0", {"type": "directional", "direction": [0, 0, 0]}), "lights[0].direction: must not be [0, 0, 0]"),
    (with_("lights.0", {"type": "directional", "direction": [0, 0, -1], "position": [0, 0, 1]}), "lights[0].position: unknown field"),
    (with_("lights.0", {"type": "area", "position": [0, 0, 1], "u": [1, 0, 0], "samples": [0, 4]}), "lights[0].samples[0]: must be 1 .. 1024, got 0"),
    (with_("lights.0.intensity", [1, -1, 1]), "lights[0].intensity[1]: must be >= 0, got -1"),
    (with_("lights", {"type": "point"}), "lights: expected a list, got an object"),
    (with_("render.samples", 3), "render.samples: expected 1, 4 or 16, got 3"),
    (with_("render.shading", "toon"), "render.shading: expected one of phong, gouraud, flat, got 'toon'"),
    (with_("render.cull", None), "render.cull: expected one of back, front, none, got null"),
    (with_("render.depth", "w"), "render.depth: expected one of plane, incremental, got 'w'"),
    ([1, 2, 3], "scene: expected an object, got a list"),
]


@pytest.mark.parametrize("doc,message", CASES, ids=[m[:40] for _, m in CASES])
def test_bad_scene_names_the_field(doc, message):
    with pytest.raises(zraster.SceneError) as e:
        zraster.load(doc)
    assert message in str(e.value)
    assert isinstance(e.value, ValueError)


@pytest.mark.parametrize("text,message", [
    ('{"width": NaN}', "scene: NaN is not a number in JSON"),
    ('{"width": Infinity}', "scene: Infinity is not a number in JSON"),
    ('{"ambient": 1e999}', "ambient: NaN or infinity is not allowed"),
    ('{"objects": [{"mesh": {"positions": [[0, 0, -1e999]], "triangles": []}}]}',
     "objects[0].mesh.positions[0]: NaN or infinity is not allowed"),
    ('{"objects": [{"mesh": {"positions": [[0, 0, false]], "triangles": []}}]}',
     "objects[0].mesh.positions[0][2]: expected a number, got a boolean"),
    ('{"objects": [{"primitive": {"type": "cube"}, "transform": [[1%s, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], '
     '[0, 0, 0, 1]]}]}' % ("0" * 400), "objects[0].transform[0][0]: an integer too large for a double"),
    ('{"width": 4, "width": 8}', "scene: duplicate key 'width'"),
    ('{"width": 4,', "scene: invalid JSON at line 1"),
    (b'{"width": 4 \xff}', "scene: not UTF-8"),
])
def test_bad_json_text_is_a_scene_error(text, message):
    with pytest.raises(zraster.SceneError) as e:
        zraster.load(text)
    assert message in str(e.value)


def test_numpy_arrays_are_checked_too():
    doc = with_("objects.0.mesh.positions", np.array([[0, 0, 0], [1, 0, np.inf], [0, 1, 0]]))
    with pytest.raises(zraster.SceneError, match=r"positions\[1\]: NaN or infinity"):
        zraster.load(doc)
    doc = with_("objects.0.mesh.positions", np.ones((3, 3), dtype=bool))
    with pytest.raises(zraster.SceneError, match=r"positions\[0\]\[0\]: expected a number, got a boolean"):
        zraster.load(doc)


def test_finite_values_whose_sum_overflows_are_finite():
    # The check sums first: a sum that overflows must not be taken for an infinity.
    huge = np.full((3, 3), 1e308)
    assert zraster.load(with_("objects.0.mesh.positions", huge)).objects[0].positions.max() == 1e308
    huge[2, 0] = -np.inf
    with pytest.raises(zraster.SceneError, match=r"positions\[2\]: NaN or infinity"):
        zraster.load(with_("objects.0.mesh.positions", huge))


def test_a_missing_file_is_a_scene_error(tmp_path):
    with pytest.raises(zraster.SceneError, match="cannot read"):
        zraster.load(tmp_path / "nope.json")


def test_scene_accepts_dict_text_bytes_path_and_scene(tmp_path):
    doc = lit_spheres(24, 16)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(doc))
    expected = zraster.render(doc)
    for form in (json.dumps(doc), json.dumps(doc).encode(), str(path), path, zraster.load(doc)):
        np.testing.assert_array_equal(zraster.render(form), expected)


def test_loaded_scene_arrays_go_to_c_without_copy():
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float64)
    triangles = np.array([[0, 1, 2]], dtype=np.uint32)
    scene = zraster.load({"objects": [{"mesh": {"positions": positions, "triangles": triangles}}]})
    assert scene.objects[0].positions is positions
    assert scene.objects[0].triangles is triangles


def test_validation_survives_python_optimize_mode(tmp_path):
    # Checks are explicit raises, not asserts, so python -O keeps them.
    code = ("import zraster\n"
            "try:\n    zraster.load({'width': 0})\nexcept zraster.SceneError as e:\n    print('ok', e)\n")
    out = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.stdout.startswith("ok width:"), out.stderr


# ---- binary arrays ----------------------------------------------------------------

def _b64(arr) -> dict:
    import base64
    a = np.ascontiguousarray(arr)
    return {"dtype": a.dtype.name, "shape": list(a.shape), "base64": base64.b64encode(a.astype(a.dtype.newbyteorder("<")).tobytes()).decode()}


def test_binary_arrays_render_like_their_json_twins():
    from scenes import lit_spheres
    p, t, n = zraster.scene.primitive_mesh(1, [1, 20, 10])
    n32 = n.astype(np.float32)
    twin = dict(lit_spheres(48, 36), objects=[{"mesh": {"positions": p.tolist(), "triangles": t.tolist(),
                                                        "normals": n32.astype(np.float64).tolist()}}])
    binary = dict(lit_spheres(48, 36), objects=[{"mesh": {"positions": _b64(p), "triangles": _b64(t),
                                                          "normals": _b64(n32)}}])
    np.testing.assert_array_equal(zraster.render(json.dumps(binary)), zraster.render(twin))
    loaded = zraster.load(json.dumps(binary)).objects[0]
    np.testing.assert_array_equal(loaded.positions, p)
    np.testing.assert_array_equal(loaded.triangles, t)


@pytest.mark.parametrize("array,message", [
    ({"dtype": "float16", "shape": [1, 3], "base64": ""}, "positions.dtype: expected one of float32, float64, uint32, int32, uint64, int64, got 'float16'"),
    ({"dtype": "float64", "shape": [1, 4], "base64": ""}, "positions.shape: expected [N, 3]"),
    ({"dtype": "float64", "shape": [1, 3], "base64": "!!"}, "positions.base64: not valid base64"),
    ({"dtype": "float64", "shape": [2, 3], "base64": "AAAA"}, "positions.base64: 3 bytes, but 2 x 3 float64 need 48"),
    ({"dtype": "float64", "shape": [1, 3]}, "positions.base64: required in a binary array"),
    ({"dtype": "float64", "shape": [1, 3], "base64": "", "order": "C"}, "positions.order: unknown field"),
])
def test_bad_binary_arrays_name_the_field(array, message):
    with pytest.raises(zraster.SceneError) as e:
        zraster.load({"objects": [{"mesh": {"positions": array, "triangles": []}}]})
    assert f"objects[0].mesh.{message}" in str(e.value)


def test_binary_arrays_are_checked_like_lists():
    bad = _b64(np.array([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]]))
    with pytest.raises(zraster.SceneError, match=r"positions\[1\]: NaN or infinity"):
        zraster.load({"objects": [{"mesh": {"positions": bad, "triangles": [[0, 1, 2]]}}]})
    out_of_range = _b64(np.array([[0, 1, 7]], dtype=np.uint32))
    with pytest.raises(zraster.SceneError, match=r"triangles\[0\]: index 7 out of range \(3 positions\)"):
        zraster.load({"objects": [{"mesh": {"positions": [[0, 0, 0]] * 3, "triangles": out_of_range}}]})


# Any JSON value anywhere: a scene or a SceneError (a 422), never another exception (a 500).
FULL = {"width": 16, "height": 12, "background": [0.1, 0.2, 0.3], "ambient": 0.1,
        "camera": {"eye": [0, 0, 4], "target": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 50},
        "lights": [{"type": "point", "position": [0, 0, 3], "intensity": 0.9},
                   {"type": "directional", "direction": [0, 0, 1]},
                   {"type": "area", "position": [0, 2, 2], "u": [1, 0, 0], "v": [0, 1, 0], "samples": [2, 2]}],
        "objects": [{"mesh": dict(MESH, normals=[[0, 0, 1]] * 3),
                     "transform": {"translate": [0, 0, 0], "rotate_deg": [0, 10, 0], "scale": 1},
                     "material": {"color": [1, 0, 0], "ka": 0.1, "kd": 0.7, "ks": 0.2, "ns": 8}},
                    {"primitive": {"type": "sphere", "radius": 0.5, "segments": 8, "rings": 4},
                     "transform": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
                    {"mesh": {"positions": {"dtype": "float32", "shape": [3, 3],
                                            "base64": "AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAA"},
                              "triangles": [[0, 1, 2]]}}],
        "render": {"cull": "back", "shading": "phong", "specular": "blinn", "samples": 1, "encoding": "srgb",
                   "depth": "plane"}}


def _paths(node, prefix=()):
    if prefix:
        yield prefix
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in items:
        yield from _paths(child, prefix + (key,))


JSON_VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.integers(min_value=10**300, max_value=10**400),
              st.floats(), st.text(max_size=8),
              st.sampled_from([-0.0, 1e308, 5e-324, 1e-400, 2**63, 2**64, -2**63 - 1, 10**400, -10**400])),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12)


@settings(max_examples=int(os.environ.get("ZRASTER_STRESS_EXAMPLES", "25")) * 16, deadline=None,
          derandomize=os.environ.get("ZRASTER_STRESS_RANDOM") is None, suppress_health_check=list(HealthCheck))
@given(st.sampled_from(list(_paths(FULL))), JSON_VALUES, st.booleans())
def test_any_value_anywhere_is_a_scene_or_a_scene_error(path, value, as_text):
    doc = copy.deepcopy(FULL)
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    try:
        scene = zraster.load(json.dumps(doc) if as_text else doc)
    except zraster.SceneError:
        return
    assert zraster.render(scene).shape == (scene.height, scene.width, 3)
