"""One reader for every entry point: a dict, its JSON text, an HTTP body and the CLI give the
same message for a bad scene and the same bits for a good one; the reader's own rules
(numbers as JSON writes them, base64, named meshes, buffers lent, limits) one by one."""

from __future__ import annotations

import base64
import binascii
import collections
import copy
import enum
import json
import subprocess
import sys

import numpy as np
import orjson
import pytest
from fastapi.testclient import TestClient
from hypothesis import given, settings
from hypothesis import strategies as st

import zraster
from zraster import cli
from zraster.app import create_app
from scenes import lit_spheres

TRIANGLE = {"positions": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "triangles": [[0, 1, 2]]}
LIGHT = {"type": "point", "position": [1, 2, 4]}


def scene(**fields) -> dict:
    doc = {"width": 24, "height": 18, "ambient": 0.1, "lights": [LIGHT], "objects": [{"mesh": copy.deepcopy(TRIANGLE)}]}
    doc.update(fields)
    return doc


def b64(array: np.ndarray) -> dict:
    return {"dtype": array.dtype.name, "shape": list(array.shape), "base64": base64.b64encode(array.tobytes()).decode()}


BAD = [
    scene(colour=[1, 0, 0]),
    scene(width=0),
    scene(width=64.0),
    scene(height=True),
    scene(width=10**30),
    scene(background=[0, 0, 2]),
    scene(ambient="bright"),
    scene(camera={"projection": "fisheye"}),
    scene(camera={"eye": [0, 0, 0]}),
    scene(camera={"up": [0, 0, 2]}),
    scene(camera={"near": 5, "far": 1}),
    scene(camera={"fov_y_deg": 180}),
    scene(lights=[{"type": "spot"}]),
    scene(lights=[{"type": "point"}]),
    scene(lights=[{"type": "directional", "direction": [0, 0, 0]}]),
    scene(lights=[{"type": "area", "position": [0, 0, 1], "u": [1, 0, 0], "samples": [0, 4]}]),
    scene(lights=[{"type": "point", "position": [0, 0, 1], "intensity": [1, -1, 1]}]),
    scene(lights={"type": "point"}),
    scene(objects=[{"material": {}}]),
    scene(objects=[{"primitive": {"type": "torus"}}]),
    scene(objects=[{"primitive": {"type": "sphere", "segments": 2}}]),
    scene(objects=[{"primitive": {"type": "cube", "radius": 1}}]),
    scene(objects=[{"mesh": dict(TRIANGLE, triangles=[[0, 1, 3]])}]),
    scene(objects=[{"mesh": dict(TRIANGLE, triangles=[[0, -1, 2]])}]),
    scene(objects=[{"mesh": dict(TRIANGLE, triangles=[[0, 1.5, 2]])}]),
    scene(objects=[{"mesh": dict(TRIANGLE, positions=[[0, 0, 0], [1, 0], [0, 1, 0]])}]),
    scene(objects=[{"mesh": dict(TRIANGLE, positions=[[0, 0, 0], [1, 0, True], [0, 1, 0]])}]),
    scene(objects=[{"mesh": dict(TRIANGLE, normals=[[0, 0, 1]])}]),
    scene(objects=[{"mesh": {"positions": [[0, 0, 0]]}}]),
    scene(objects=[{"mesh": dict(TRIANGLE, positions={"dtype": "float16", "shape": [3, 3], "base64": ""})}]),
    scene(objects=[{"mesh": dict(TRIANGLE, positions={"dtype": "float64", "shape": [3, 3], "base64": "AAAA"})}]),
    scene(objects=[{"mesh": "ball"}]),
    scene(objects=[{"mesh": "ball"}], meshes={"ball": {"positions": [[0, 0, 0]], "triangles": [[0, 0, 1]]}}),
    scene(objects=[{"mesh": {"file": "ball.fbx"}}]),
    scene(objects=[{"mesh": TRIANGLE, "transform": {"scale": [1, 0, 1]}}]),
    scene(objects=[{"mesh": TRIANGLE, "transform": {"matrix": [[1, 0, 0, 0]] * 3 + [[0, 0, 0, 1]]}}]),
    scene(objects=[{"mesh": TRIANGLE, "transform": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]}]),
    scene(objects=[{"mesh": TRIANGLE, "transform": {"scale": 1e-150}}]),
    scene(objects=[{"mesh": TRIANGLE, "material": {"ka": -0.1}}]),
    scene(objects=[{"mesh": TRIANGLE, "material": {"color": [1, 1]}}]),
    scene(render={"samples": 3}),
    scene(render={"shading": "toon"}),
    scene(render={"cull": None}),
    scene(objects="all of them"),
]

SPHERE = zraster.scene.primitive_mesh(1, (1.0, 12.0, 8.0))
GOOD = [
    scene(),
    lit_spheres(40, 30),
    scene(objects=[{"primitive": {"type": kind}, "transform": {"translate": [x, 0, -2], "rotate_deg": [20, 30, 0]}}
                   for kind, x in (("cube", -2), ("pyramid", 0), ("plane", 2))], render={"samples": 4}),
    scene(camera={"projection": "orthographic", "ortho_height": 3}, render={"shading": "flat", "encoding": "srgb"}),
    scene(objects=[{"mesh": {"positions": SPHERE[0], "triangles": SPHERE[1], "normals": SPHERE[2]},
                    "material": {"color": [0.9, 0.4, 0.1], "ks": 0.6, "ns": 12}}], render={"shading": "gouraud"}),
    scene(objects=[{"mesh": {"positions": b64(SPHERE[0]), "triangles": b64(SPHERE[1].astype(np.int32)),
                             "normals": b64(SPHERE[2].astype(np.float32))}}]),
    scene(meshes={"ball": {"positions": SPHERE[0], "triangles": SPHERE[1]}},
          objects=[{"mesh": "ball", "transform": {"translate": [x, 0, 0], "scale": 0.4}} for x in (-1, 0, 1)]),
    scene(objects=[{"mesh": TRIANGLE, "transform": [[1, 0, 0, -0.5], [0, 2, 0, -0.5], [0, 0, 1, 0], [0, 0, 0, 1]]}],
          render={"cull": "none", "specular": "phong", "depth": "incremental"}),
    scene(lights=[{"type": "area", "position": [0, 2, 2], "u": [1, 0, 0], "v": [0, 1, 0], "samples": [2, 3]},
                  {"type": "directional", "direction": [0, -1, -1], "intensity": [0.2, 0.4, 0.6]}],
          objects=[{"primitive": {"type": "sphere", "radius": 0.8}}]),
    scene(background=[0.1, 0.2, 0.3], objects=[{"mesh": TRIANGLE, "material": {"color": [2, 0.5, 0], "ks": 0}}]),
]


def as_text(doc) -> str:
    return json.dumps(doc, default=lambda a: a.tolist())


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app()) as c:
        yield c


def cli_render(tmp_path, doc, capsys) -> tuple[int, str, np.ndarray | None]:
    path, out = tmp_path / "scene.json", tmp_path / "out.png"
    path.write_text(as_text(doc))
    out.unlink(missing_ok=True)
    status = cli.main(["render", str(path), "-o", str(out)])
    err = capsys.readouterr().err
    return status, err, zraster.decode(out.read_bytes()) if status == 0 else None


@pytest.mark.parametrize("doc", BAD, ids=range(len(BAD)))
def test_a_bad_scene_has_one_message_whichever_way_it_comes(doc, client, tmp_path, capsys):
    assert len(BAD) >= 25
    with pytest.raises(zraster.SceneError) as from_dict:
        zraster.load(doc)
    message = str(from_dict.value)
    with pytest.raises(zraster.SceneError) as from_text:
        zraster.load(as_text(doc))
    assert str(from_text.value) == message
    r = client.post("/render", content=as_text(doc), headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["message"] == message
    assert r.json().get("field") == from_dict.value.field
    status, err, _ = cli_render(tmp_path, doc, capsys)
    assert status == 1 and err.strip().endswith(": " + message)


@pytest.mark.parametrize("doc", GOOD, ids=range(len(GOOD)))
def test_a_good_scene_has_one_image_whichever_way_it_comes(doc, client, tmp_path, capsys):
    assert len(GOOD) >= 10
    image = zraster.render(doc)
    assert image.any()
    np.testing.assert_array_equal(zraster.render(as_text(doc)), image)
    r = client.post("/render", content=as_text(doc), headers={"content-type": "application/json"})
    assert r.status_code == 200, r.text
    np.testing.assert_array_equal(zraster.decode(r.content), image)
    status, err, from_cli = cli_render(tmp_path, doc, capsys)
    assert status == 0, err
    np.testing.assert_array_equal(from_cli, image)


def test_the_command_line_itself_says_the_same(tmp_path):
    doc = BAD[22]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    run = subprocess.run([sys.executable, "-m", "zraster", "render", str(path), "-o", str(tmp_path / "x.png")],
                         capture_output=True, text=True)
    with pytest.raises(zraster.SceneError) as e:
        zraster.load(doc)
    assert run.returncode == 1 and run.stderr.strip() == f"zraster render: {path}: {e.value}"


# ---- named meshes

def test_two_hundred_objects_placing_one_named_mesh_render_as_the_inline_copies_do(client):
    mesh = {"positions": SPHERE[0].tolist(), "triangles": SPHERE[1].tolist()}
    places = [{"transform": {"translate": [(i % 20) * 0.5 - 4.75, (i // 20) * 0.5 - 2.25, 0], "scale": 0.2},
               "material": {"color": [i / 200, 0.5, 1 - i / 200]}} for i in range(200)]
    base = dict(width=96, height=64, ambient=0.2, lights=[LIGHT], camera={"eye": [0, 0, 9]})
    named = dict(base, meshes={"ball": mesh}, objects=[dict(p, mesh="ball") for p in places])
    inline = dict(base, objects=[dict(p, mesh=mesh) for p in places])
    loaded = zraster.load(named)
    assert loaded.read_counts["meshes_read"] == 1 and zraster.load(inline).read_counts["meshes_read"] == 200
    assert all(o.positions is loaded.objects[0].positions for o in loaded.objects)
    image = zraster.render(named)
    assert image.any()
    np.testing.assert_array_equal(image, zraster.render(inline))
    bad = copy.deepcopy(named)
    bad["objects"][117]["mesh"] = "bal"
    r = client.post("/render", content=json.dumps(bad), headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["field"] == "objects[117].mesh"
    assert r.json()["message"] == "objects[117].mesh: no mesh named 'bal' in meshes"


def test_a_named_mesh_may_come_after_the_objects_and_go_unused():
    doc = {"width": 8, "height": 8, "objects": [{"mesh": "t"}], "meshes": {"t": TRIANGLE, "unused": TRIANGLE}}
    assert zraster.load(doc).objects[0].triangles.tolist() == [[0, 1, 2]]
    with pytest.raises(zraster.SceneError, match=r"^meshes\.t: expected an object, got a string"):
        zraster.load({"meshes": {"t": "u", "u": TRIANGLE}})


def test_every_placement_of_a_named_mesh_counts_toward_the_triangle_limit():
    doc = {"meshes": {"ball": {"positions": SPHERE[0], "triangles": SPHERE[1]}},
           "objects": [{"mesh": "ball"}] * 5}
    n = len(SPHERE[1])
    assert zraster.load(doc, zraster.Limits(max_triangles=5 * n)).triangle_count == 5 * n
    with pytest.raises(zraster.SceneTooLarge, match=rf"^objects\[4\]\.mesh: the scene exceeds the limit of {5 * n - 1}"):
        zraster.load(doc, zraster.Limits(max_triangles=5 * n - 1))


# ---- arrays lent from Python

def test_numpy_arrays_are_read_where_they_are():
    positions, triangles = np.array(TRIANGLE["positions"], dtype=np.float64), np.array([[0, 1, 2]], dtype=np.uint32)
    s = zraster.load({"objects": [{"mesh": {"positions": positions, "triangles": triangles}}] * 3})
    assert s.read_counts["buffers_borrowed"] == 6 and s.read_counts["values_parsed"] == 0
    assert all(o.positions is positions and o.triangles is triangles for o in s.objects)


def test_numpy_arrays_of_other_types_are_read_as_their_values():
    positions = np.array(TRIANGLE["positions"])  # int64
    triangles = np.array([[0, 1, 2]])  # int64
    big_endian = np.array(TRIANGLE["positions"], dtype=">f8")
    for p in (positions, big_endian, positions.astype(np.float16), np.asfortranarray(positions.astype(float))):
        o = zraster.load({"objects": [{"mesh": {"positions": p, "triangles": triangles}}]}).objects[0]
        np.testing.assert_array_equal(o.positions, positions)
        assert o.positions.dtype == np.float64 and o.triangles.dtype == np.uint32


def test_a_dict_that_json_cannot_write_says_what_and_where():
    with pytest.raises(zraster.SceneError, match=r"^objects\[0\]\.mesh\.positions\[1\]: NaN or infinity is not allowed"):
        zraster.load(scene(objects=[{"mesh": dict(TRIANGLE, positions=[[0, 0, 0], [float("nan"), 0, 0], [0, 1, 0]])}]))
    with pytest.raises(zraster.SceneError, match=r"^width: must be 1 \.\. 32768, got 1000000000"):
        zraster.load(scene(width=10**5000))
    with pytest.raises(zraster.SceneError, match=r"^ambient: an integer too large for a double"):
        zraster.load(scene(ambient=10**5000))
    with pytest.raises(zraster.SceneError, match="cannot be written as JSON"):
        zraster.load(scene(camera={"eye": {1, 2, 3}}))
    loop: list = []
    loop.append(loop)
    with pytest.raises(zraster.SceneError, match="contains itself"):
        zraster.load(scene(objects=loop))


class Shading(enum.Enum):
    FLAT = "flat"


class NamedShading(str, enum.Enum):
    FLAT = "flat"


def test_what_orjson_would_write_and_json_cannot_is_refused_as_before():
    for value in (Shading.FLAT, orjson.Fragment(b'"flat"')):
        message = f"^scene: cannot be written as JSON: {type(value).__name__} is not a JSON value"
        with pytest.raises(zraster.SceneError, match=message):
            zraster.load(scene(render={"shading": value}))
    flat = zraster.render(scene(render={"shading": "flat"}))
    for same in (NamedShading.FLAT, collections.OrderedDict(shading="flat")):
        doc = scene(render={"shading": same}) if isinstance(same, str) else scene(render=same)
        np.testing.assert_array_equal(zraster.render(doc), flat)


def test_a_nan_deep_in_a_dict_with_none_beside_it_names_its_field():
    # orjson writes NaN as null, which "normals" takes for none: the dict must not read as good
    doc = scene(objects=[{"mesh": dict(TRIANGLE, normals=None)}] * 3)
    assert zraster.scene._fast_json(doc) is not None and zraster.load(doc).objects[2].normals is None
    for nan in (float("nan"), float("-inf"), np.float64("nan")):
        bad = scene(objects=[{"mesh": dict(TRIANGLE, normals=None)}] * 3
                    + [{"mesh": TRIANGLE, "transform": {"translate": [0, nan, 0]}}])
        with pytest.raises(zraster.SceneError) as e:
            zraster.load(bad)
        assert str(e.value) == "objects[3].transform.translate[1]: NaN or infinity is not allowed"
        assert e.value.field == "objects[3].transform.translate[1]"
        with pytest.raises(zraster.SceneError, match=r"^objects\[0\]\.mesh\.normals: expected a list of \[x, y, z\] rows"):
            zraster.load(scene(objects=[{"mesh": dict(TRIANGLE, normals=nan)}]))


def test_a_dict_of_numpy_numbers_and_none_is_written_by_orjson():
    doc = scene(width=np.int64(24), ambient=np.float64(0.1), background=np.float32([0.1, 0.2, 0.3]),
                objects=[{"mesh": dict(TRIANGLE, normals=None), "transform": {"scale": np.float64(0.5)}}])
    assert zraster.scene._fast_json(doc) is not None
    np.testing.assert_array_equal(zraster.render(doc), zraster.render(as_text(doc)))


FLOAT = st.floats(allow_nan=False, allow_infinity=False)
SMALL = st.one_of(st.floats(-2, 2), st.integers(-2, 2), st.floats(-2, 2).map(np.float64),
                  st.floats(-2, 2, width=32).map(np.float32))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.lists(FLOAT, min_size=3, max_size=3), min_size=1, max_size=4))
def test_a_dict_of_floats_of_every_kind_reads_the_doubles_it_holds(rows):
    s = zraster.load({"objects": [{"mesh": {"positions": rows, "triangles": []}}]})
    positions = s.objects[0].positions
    assert positions.tolist() == rows and (np.signbit(positions) == np.signbit(rows)).all()


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(SMALL, min_size=12, max_size=12), st.floats(0.01, 1), st.floats(1, 200))
def test_a_dict_of_floats_of_every_kind_renders_the_bits_of_its_json_text(v, ks, ns):
    doc = scene(background=[abs(x) / 2 for x in v[:3]], camera={"eye": [v[3], v[4], 5]},
                lights=[{"type": "point", "position": [v[5], 2, 4], "intensity": [abs(x) / 2 for x in v[6:9]]}],
                objects=[{"mesh": TRIANGLE, "transform": {"translate": v[9:12], "rotate_deg": v[:3], "scale": ns / 100},
                          "material": {"ks": ks, "ns": ns}}])
    text = json.dumps(doc, default=float)
    try:
        image = zraster.render(doc)
    except zraster.SceneError as e:  # e.g. an eye on its target: the same message from the text
        with pytest.raises(zraster.SceneError) as from_text:
            zraster.render(text)
        assert str(from_text.value) == str(e)
        return
    np.testing.assert_array_equal(zraster.render(text), image)


# ---- numbers and base64, as JSON and RFC 4648 write them

NUMBER = st.one_of(
    st.integers(-2**63, 2**63 - 1).map(str),
    st.integers(-10**40, 10**40).map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.floats(allow_nan=False, allow_infinity=False).map(lambda x: f"{x:.17e}"),
    st.sampled_from(["-0", "-0.0", "0e5", "1E+2", "2.2250738585072014e-308", "5e-324", "1e-400", "-1e-400",
                     "123456789012345678901234567890e-20", "9007199254740993", "18446744073709551615"]))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(NUMBER, min_size=3, max_size=3))
def test_numbers_are_read_as_pythons_json_reads_them(tokens):
    text = '{"objects": [{"mesh": {"positions": [[%s]], "triangles": []}}], "ambient": [%s]}' % (
        ", ".join(tokens), ", ".join(t.lstrip("-") for t in tokens))
    expected = [float(x) for x in json.loads("[" + ", ".join(tokens) + "]")]
    s = zraster.load(text)
    assert s.objects[0].positions[0].tolist() == expected
    assert [np.copysign(1, x) for x in s.objects[0].positions[0]] == [np.copysign(1, x) for x in expected]
    assert s.ambient == tuple(abs(x) for x in expected)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.one_of(st.binary(max_size=48).map(lambda b: base64.b64encode(b).decode()),
                 st.text(alphabet="ABCDab01+/=\n -_", max_size=24)))
def test_base64_is_read_as_python_reads_it(text):
    try:
        raw = base64.b64decode(text, validate=True)
    except binascii.Error:
        raw = None
    rows = len(raw) // 24 if raw is not None else 1
    array = {"dtype": "float64", "shape": [rows, 3], "base64": text}
    doc = {"objects": [{"mesh": {"positions": array, "triangles": []}}]}
    if raw is None:
        with pytest.raises(zraster.SceneError, match=r"positions\.base64: not valid base64"):
            zraster.load(doc)
    elif len(raw) % 24:
        with pytest.raises(zraster.SceneError, match=rf"positions\.base64: {len(raw)} bytes, but {rows} x 3 float64"):
            zraster.load(doc)
    elif np.isfinite(np.frombuffer(raw)).all():
        assert zraster.load(doc).objects[0].positions.tobytes() == raw


def test_an_unrotated_transform_is_its_scale_and_translation_bit_for_bit():
    for scale in ([1, 1, 1], [2.5, 2.5, 2.5], [-3.0, 1e-300, 7], [0.1, 0.2, 0.3]):
        m = zraster.load(scene(objects=[{"mesh": TRIANGLE, "transform": {"scale": scale, "translate": [1, 2, 3]}}])).objects[0].matrix
        assert m.tolist() == [[scale[0], 0, 0, 1], [0, scale[1], 0, 2], [0, 0, scale[2], 3], [0, 0, 0, 1]]
