"""The fast paths change no bit: SIMD copies of the lighting, workspaces, a cold import."""

from __future__ import annotations

import base64
import binascii
import gc
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import zraster
from zraster import _core
from zraster.render import _pack
from zraster.scene import Base64Text

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = int(os.environ.get("ZRASTER_STRESS_EXAMPLES", "25"))


def available_paths() -> list[str]:
    """The SIMD paths this CPU can run; "baseline" always."""
    doc = {"width": 4, "height": 4}
    paths = []
    for simd in ("baseline", "avx2", "avx512"):
        try:
            assert zraster.render_result(doc, simd=simd).stats.simd == simd
            paths.append(simd)
        except zraster.SceneError as e:
            assert "this CPU has no" in str(e)
    return paths


PATHS = available_paths()


def lit_mesh(seed: int, specular: str, projection: str, samples: int, shading: str = "phong") -> dict:
    rng = np.random.default_rng(seed)  # an odd seed views the mesh from outside, an even one from within it:
    positions = rng.uniform(-1, 1, (40, 3))  # vertices behind the near plane are clipped, not projected
    normals = rng.normal(size=(40, 3))
    normals[::7] = 0  # zero normals: ambient only
    normals[3] *= 1e-200  # tiny, but a direction
    triangles = rng.integers(0, 40, (80, 3))
    lights = [{"type": "point", "position": rng.uniform(-3, 3, 3).tolist(), "intensity": rng.uniform(0, 1, 3).tolist()},
              {"type": "directional", "direction": rng.normal(size=3).tolist()},
              {"type": "area", "position": [0, 3, 1], "u": [1, 0, 0], "v": [0, 0, 1], "samples": [2, 3]}]
    material = {"color": rng.uniform(0, 1, 3).tolist(), "ka": 0.3, "kd": 0.8,
                "ks": float(rng.choice([0.0, 0.6])), "ns": float(rng.choice([0.0, 1.0, 17.0, 12.75, 300.0]))}
    return {"width": 37, "height": 23, "ambient": 0.25, "lights": lights,
            "camera": {"projection": projection, "eye": [0.3, 0.2, 3 if seed % 2 else 0.4], "ortho_height": 3},
            "objects": [{"mesh": {"positions": positions, "normals": normals, "triangles": triangles},
                         "material": material}],
            "render": {"cull": "none", "specular": specular, "samples": samples, "shading": shading}}


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=os.environ.get("ZRASTER_STRESS_RANDOM") is None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["blinn", "phong"]), st.sampled_from(["perspective", "orthographic"]),
       st.sampled_from([1, 4]), st.sampled_from(["phong", "gouraud", "flat"]))
def test_every_simd_path_gives_the_same_bits(seed, specular, projection, samples, shading):
    # Vertices are transformed, and Phong samples, Gouraud vertices and flat faces lit, in the SIMD lanes.
    doc = lit_mesh(seed, specular, projection, samples, shading)
    base = zraster.render_result(doc, linear=True, depth=True, simd="baseline")
    assert base.stats.specular_evaluations <= base.stats.lighting_evaluations * base.stats.lights_expanded
    for simd in PATHS:
        other = zraster.render_result(doc, linear=True, depth=True, simd=simd, threads=2)
        np.testing.assert_array_equal(base.linear, other.linear)
        np.testing.assert_array_equal(base.depth, other.depth)
        np.testing.assert_array_equal(base.image, other.image)
        assert other.stats.lighting_evaluations == base.stats.lighting_evaluations
        assert other.stats.specular_evaluations == base.stats.specular_evaluations


def test_a_big_mesh_without_normals_is_the_same_on_any_number_of_threads():
    # Enough vertices that the face-normal sums split between workers and the vertex array
    # (over 16 MB) is written with streaming stores into a workspace's memory and with plain
    # ones into fresh memory, indices shuffled so that every block of faces reaches into
    # every worker's range.
    n = 380
    xs = np.linspace(-1.5, 1.5, n)
    X, Y = np.meshgrid(xs, xs)
    positions = np.c_[X.ravel(), Y.ravel(), 0.2 * np.sin(3 * X.ravel()) * np.cos(2 * Y.ravel())]
    a = (np.arange(n - 1)[None, :] + n * np.arange(n - 1)[:, None]).ravel()
    triangles = np.concatenate([np.c_[a, a + 1, a + n + 1], np.c_[a, a + n + 1, a + n]])
    order = np.random.default_rng(7).permutation(len(positions))
    triangles = np.argsort(order)[triangles]  # the same mesh, its vertices renumbered
    positions = positions[order]
    doc = {"width": 160, "height": 120, "ambient": 0.1, "camera": {"eye": [0, -2.5, 2.5]},
           "lights": [{"type": "point", "position": [2, -2, 3]}],
           "objects": [{"mesh": {"positions": positions, "triangles": triangles}, "material": {"ks": 0.5, "ns": 30}}]}
    first = zraster.render_result(doc, linear=True, threads=1)
    assert first.stats.samples_shaded > 10_000
    for threads in (2, 3, 5):
        np.testing.assert_array_equal(zraster.render_result(doc, linear=True, threads=threads).linear, first.linear)


def test_the_band_buffers_held_depend_on_the_workers_and_not_on_which_band_each_took():
    # 40 rows are bands of 16, 16 and 8 rows; one triangle lies in the short last band, the other in the first
    def scene(y: float) -> dict:
        return {"width": 64, "height": 40, "camera": {"projection": "orthographic"}, "ambient": 1,
                "objects": [{"mesh": {"positions": [[-0.5, y, 0], [0.5, y, 0], [0, y + 0.2, 0]],
                                      "triangles": [[0, 1, 2]]}}]}
    low, high = scene(-0.9), scene(0.7)
    drawn = [np.flatnonzero(zraster.render_result(d).image.any(axis=(1, 2))) for d in (low, high)]
    assert drawn[0].min() >= 32 and drawn[1].max() < 16
    one = {name: zraster.render_result(d, threads=1).stats.memory_bands for name, d in (("low", low), ("high", high))}
    assert one["low"] == one["high"] > 0
    for d in (low, high):  # whichever worker drew the one band, each holds a band's buffers
        assert {zraster.render_result(d, threads=2).stats.memory_bands for _ in range(20)} == {2 * one["low"]}


def test_the_widest_path_is_the_default_and_unknown_ones_are_refused():
    assert zraster.render_result({"width": 4, "height": 4}).stats.simd == PATHS[-1]
    with pytest.raises(ValueError, match="simd: expected one of auto, baseline, avx2, avx512"):
        zraster.render_result({"width": 4, "height": 4}, simd="sse9")
    with pytest.raises(ValueError, match="simd: expected one of"):
        zraster.render_result({"width": 4, "height": 4}, simd=["avx2"])


# ---- workspaces ---------------------------------------------------------------

def test_each_object_reaches_the_core_with_its_own_arrays_matrix_and_material():
    # Objects differing in every field, three sharing the cube's arrays: what zr_render reads, field by field.
    rng = np.random.default_rng(5)
    mesh = {"positions": rng.normal(size=(7, 3)), "normals": rng.normal(size=(7, 3)),
            "triangles": rng.integers(0, 7, (4, 3)).astype(np.uint32)}
    doc = {"objects": [{"mesh": mesh, "transform": {"rotate_deg": [10, 20, 30], "scale": [1, 2, 3]},
                        "material": {"color": [0.1, 0.2, 0.3], "ka": 0.4, "kd": 0.5, "ks": 0.6, "ns": 7}},
                       {"mesh": dict(mesh, normals=None)},
                       *({"primitive": {"type": "cube", "size": 1}, "transform": {"translate": [x, -x, 2 * x]},
                          "material": {"ks": x}} for x in (1, 2, 3))]}
    scene = zraster.load(doc)
    ffi, keep = _core.ffi, []
    packed = _pack(scene, keep, 1, None)
    assert packed.n_objects == 5
    address = lambda a: int(ffi.cast("uintptr_t", ffi.from_buffer(a)))  # noqa: E731
    for c, o in zip(packed.objects[0:5], scene.objects):
        assert int(ffi.cast("uintptr_t", c.positions)) == address(o.positions)
        assert int(ffi.cast("uintptr_t", c.triangles)) == address(o.triangles)
        assert c.normals == ffi.NULL if o.normals is None else int(ffi.cast("uintptr_t", c.normals)) == address(o.normals)
        assert (c.n_positions, c.n_triangles) == (len(o.positions), len(o.triangles))
        assert list(c.matrix) == o.matrix.ravel().tolist()
        m = o.material
        assert (list(c.material.color), c.material.ka, c.material.kd, c.material.ks, c.material.ns) == \
            (list(m.color), m.ka, m.kd, m.ks, m.ns)
        assert c.convex == int(o.convex)
    assert scene.objects[2].positions is scene.objects[4].positions and packed.objects[2].positions == packed.objects[4].positions
    assert [o.convex for o in scene.objects] == [False, False, True, True, True]


def raw_render(scene: zraster.Scene, workspace) -> tuple[int, str, np.ndarray]:
    """zr_render straight through cffi, with the workspace given (or ffi.NULL)."""
    ffi, lib = _core.ffi, _core.lib
    keep: list = []
    packed = _pack(scene, keep, 1, None)
    packed.workspace = workspace
    image = np.zeros((scene.height, scene.width, 3), np.uint8)
    target = ffi.new("zr_target *")
    target.rgb8 = ffi.from_buffer("uint8_t[]", image, require_writable=True)
    err = ffi.new("zr_error *")
    status = lib.zr_render(packed, target, ffi.NULL, err)
    return status, ffi.string(err.message).decode(), image


def new_workspace(max_bytes: int):
    ffi, lib = _core.ffi, _core.lib
    out, err = ffi.new("zr_workspace **"), ffi.new("zr_error *")
    _core.check(lib.zr_workspace_new(max_bytes, out, err), err)
    return ffi.gc(out[0], lib.zr_workspace_free)


def test_a_workspace_carries_no_state_from_one_render_to_the_next():
    gouraud, flat = lit_mesh(2, "phong", "orthographic", 4), lit_mesh(3, "blinn", "perspective", 1)
    gouraud["render"]["shading"], flat["render"]["shading"] = "gouraud", "flat"
    scenes = [lit_mesh(1, "blinn", "perspective", 1), gouraud, {"width": 9, "height": 5}, flat,
              lit_mesh(1, "blinn", "perspective", 1)]
    loaded = [zraster.load(d) for d in scenes]
    fresh = [raw_render(s, _core.ffi.NULL)[2] for s in loaded]
    for kept in (0, 1 << 30):  # freed after each render, or kept
        workspace = new_workspace(kept)
        for scene, expected in zip(loaded, fresh):
            status, message, image = raw_render(scene, workspace)
            assert status == _core.lib.ZR_OK, message
            np.testing.assert_array_equal(image, expected)


def test_a_workspace_serves_one_render_at_a_time():
    big = zraster.load({"width": 640, "height": 480, "lights": [{"type": "point", "position": [1, 2, 3]}],
                        "objects": [{"primitive": {"type": "sphere", "segments": 400, "rings": 300}}]})
    small = zraster.load({"width": 8, "height": 8, "objects": [{"primitive": {"type": "cube"}}]})
    expected = raw_render(small, _core.ffi.NULL)[2]
    workspace = new_workspace(1 << 30)
    done = threading.Event()
    outcomes = []

    def other():
        while not done.is_set():
            status, message, image = raw_render(small, workspace)
            outcomes.append(status == _core.lib.ZR_OK and np.array_equal(image, expected)
                            or (status == _core.lib.ZR_INVALID and message == "workspace: in use by another render"))
            if status == _core.lib.ZR_INVALID:
                outcomes.append("refused")

    thread = threading.Thread(target=other)
    thread.start()
    try:
        while True:  # until the big render has held the workspace once
            status, message, _ = raw_render(big, workspace)
            if status == _core.lib.ZR_OK:
                break
            assert message == "workspace: in use by another render"
    finally:
        done.set()
        thread.join()
    assert "refused" in outcomes  # the small renders ran while the big one held it ...
    assert all(o for o in outcomes)  # ... and every one was either refused or right


# ---- scenes read fast ---------------------------------------------------------

@pytest.mark.parametrize("radius", [1.0, 0.2, 0.37, 3.3e5, 1e-3, 1e-120, 1e120])
def test_every_sphere_is_the_cores_unit_sphere_placed_by_its_radius(radius):
    """Spheres share one mesh, the core's unit sphere, with the radius in the model matrix;
    where radius^3 would take the matrix out of what can be inverted, the positions are the
    core's own sphere of that radius instead. Either way the world has the same vertices."""
    from zraster.scene import primitive_mesh
    transform = {"translate": [1, 2, 3], "rotate_deg": [10, 20, 30], "scale": [1, 2, 0.5]}
    sphere = {"primitive": {"type": "sphere", "radius": radius, "segments": 40, "rings": 26}, "transform": transform}
    triangle = {"mesh": {"positions": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "triangles": [[0, 1, 2]]}, "transform": transform}
    # the second sphere, from the mesh the first one built, and a mesh under the same transform
    loaded, plain = zraster.load({"objects": [sphere, sphere, triangle]}).objects[1:]
    unit, core = primitive_mesh(1, (1.0, 40.0, 26.0)), primitive_mesh(1, (radius, 40.0, 26.0))
    np.testing.assert_array_equal(loaded.triangles, unit[1])
    np.testing.assert_array_equal(loaded.normals, unit[2])
    if 1e-90 < radius < 1e90:
        np.testing.assert_array_equal(loaded.positions, unit[0])
        np.testing.assert_array_equal(loaded.matrix[:3, :3], plain.matrix[:3, :3] * radius)
        np.testing.assert_array_equal(loaded.matrix[:, 3], plain.matrix[:, 3])
    else:
        np.testing.assert_array_equal(loaded.positions, core[0])
        np.testing.assert_array_equal(loaded.matrix, plain.matrix)
    world = loaded.positions @ loaded.matrix[:3, :3].T + loaded.matrix[:3, 3]
    np.testing.assert_allclose(world, core[0] @ plain.matrix[:3, :3].T + plain.matrix[:3, 3],
                               rtol=1e-14, atol=1e-14 * max(1.0, radius))


def test_a_spheres_radius_can_make_up_for_its_scale():
    """A scale of 1e-150 alone leaves a matrix with no inverse in doubles (its determinant
    underflows), and is refused; a sphere of radius 1e150 under it is the unit sphere at
    scale 1, and is drawn where the unit sphere is."""
    def doc(radius, scale):
        return {"width": 32, "height": 24, "camera": {"eye": [0, 0, 4]}, "lights": [{"type": "point", "position": [2, 2, 5]}],
                "objects": [{"primitive": {"type": "sphere", "radius": radius}, "transform": {"scale": scale}}]}
    with pytest.raises(zraster.SceneError, match=r"objects\[0\]\.transform: the model matrix is singular"):
        zraster.load(doc(1.0, 1e-150))
    big = zraster.render(doc(1e150, 1e-150))
    assert (big != 0).any()
    np.testing.assert_array_equal(big, zraster.render(doc(1.0, 1.0)))


def test_spheres_of_every_radius_share_one_mesh():
    doc = {"objects": [{"primitive": {"type": "sphere", "radius": r}} for r in (0.5, 1.0, 2.0)]}
    a, b, c = zraster.load(doc).objects
    assert a.positions is b.positions is c.positions and a.normals is b.normals
    assert [o.matrix[0, 0] for o in (a, b, c)] == [0.5, 1.0, 2.0]


# Number literals as a client may write them: ones the core reads as Python does ...
SAFE_NUMBER = st.one_of(
    st.integers(-2**63, 2**63 - 1).map(str),
    st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=False).map(repr),
    st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=False).map(lambda x: f"{x:.17e}"),
    st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=False).map(lambda x: f"{x:g}"),
    st.sampled_from(["-0", "-0.0", "0e5", "1E+2", "2.2250738585072014e-308", "9223372036854775807",
                     "-9223372036854775808", "0.1", "123456789012345678901234567890e-20"]))
# ... and ones it leaves to Python: beyond int64 or double, or not JSON numbers at all.
OTHER_TOKEN = st.sampled_from(["1e400", "-1e400", "1e-400", "5e-324", "9223372036854775808", "18446744073709551616",
                               "01", ".5", "1.", "+1", "NaN", "-", "1e", "true", "null", '"7"', "[1]", ""])
SPACE = st.sampled_from(["", " ", "\n\t ", "\r\n"])


@st.composite
def number_rows(draw):
    """A JSON array of rows: 3 safe numbers each, or (corrupt) with a token or a row length changed."""
    rows = draw(st.lists(st.lists(SAFE_NUMBER, min_size=3, max_size=3), min_size=64, max_size=70))
    corrupt = draw(st.booleans())
    if corrupt:
        i = draw(st.integers(0, len(rows) - 1))
        if draw(st.booleans()):
            rows[i][draw(st.integers(0, 2))] = draw(OTHER_TOKEN)
        else:
            rows[i] = rows[i][:draw(st.integers(0, 2))] if draw(st.booleans()) else rows[i] + ["1"]
    return rows, corrupt


def same_document(fast, slow) -> bool:
    """The fast parse equals the slow one, where a numpy array stands for a list of rows."""
    if isinstance(fast, np.ndarray):
        expected = np.asarray(slow)
        return fast.dtype == expected.dtype and fast.shape == expected.shape and \
            np.array_equal(fast.view(np.uint64), expected.view(np.uint64))  # -0.0 is not 0.0
    if isinstance(fast, dict):
        return isinstance(slow, dict) and fast.keys() == slow.keys() and all(same_document(fast[k], slow[k]) for k in fast)
    if isinstance(fast, list):
        return isinstance(slow, list) and len(fast) == len(slow) and all(map(same_document, fast, slow))
    if isinstance(fast, Base64Text):  # a big base64 string, decoded on the way
        return type(slow) is str and str(fast) == slow and bytes(fast.decoded) == base64.b64decode(slow, validate=True)
    return type(fast) is type(slow) and (fast == slow or fast != fast and slow != slow)


def read_as_json_does(text: str):
    """parse_scene_json gives parse_json's document, or its very error (then None)."""
    from zraster.scene import parse_json, parse_scene_json
    try:
        slow = parse_json(text.encode())
    except zraster.SceneError as e:
        with pytest.raises(zraster.SceneError) as fast_error:
            parse_scene_json(text.encode())
        assert str(fast_error.value) == str(e)
        return None
    fast = parse_scene_json(text.encode())
    assert same_document(fast, slow)
    assert same_document(parse_scene_json(text), slow)  # str input too
    return fast


@settings(max_examples=EXAMPLES * 4, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=os.environ.get("ZRASTER_STRESS_RANDOM") is None)
@given(number_rows(), SPACE, SPACE, st.sampled_from(['"[[1, 2, 3]]"', '"\\"[[1, 2, 3]]"', '"a\\\\"']), st.booleans())
def test_the_fast_json_path_reads_every_text_as_json_does(rows_corrupt, space, inner, string, three_deep):
    from zraster.scene import FAST_JSON_BYTES
    rows, corrupt = rows_corrupt
    array = "[" + space + ("," + space).join("[" + inner + ("," + inner).join(r) + inner + "]" for r in rows) + space + "]"
    if three_deep:
        array = "[" + array + "]"
    pad = "x" * FAST_JSON_BYTES  # a big text: the fast path runs
    text = '{"s": ' + string + ', "pad": "' + pad + '", "mesh": {"positions": ' + array + ', "more": [' + array + "]}}"
    fast = read_as_json_does(text)
    if fast is None:
        return
    positions = fast["mesh"]["positions"]
    if not corrupt:  # the core took it
        assert isinstance(positions[0] if three_deep else positions, np.ndarray)


def test_the_fast_json_path_takes_the_big_arrays_of_a_real_scene():
    from zraster.scene import _number_rows
    positions = np.random.default_rng(3).normal(size=(500, 3))
    triangles = np.arange(1500).reshape(500, 3) % 500
    text = json.dumps({"objects": [{"mesh": {"positions": positions.tolist(), "triangles": triangles.tolist()}}]}).encode()
    found = _number_rows(text)
    assert [a.dtype for _, _, a in found] == [np.float64, np.int64]
    np.testing.assert_array_equal(found[0][2], positions)  # repr round-trips: the same doubles
    np.testing.assert_array_equal(found[1][2], triangles)
    scene = zraster.load(text.replace(b'"objects"', b'"width": 64, "height": 48, "objects"') + b" " * (1 << 16))
    del found, text
    gc.collect()  # the arrays keep the memory they were parsed into mapped
    np.testing.assert_array_equal(scene.objects[0].positions, positions)
    np.testing.assert_array_equal(scene.objects[0].triangles, triangles)


def test_value_slots_that_cannot_be_mapped_are_a_memory_error():
    from zraster.scene import _value_slots
    with pytest.raises(MemoryError, match="cannot map"):  # the service answers it with a 503
        _value_slots(1 << 58)
    slots = _value_slots(1000)
    assert slots.shape == (1000,) and slots.dtype == np.uint64 and slots.flags.writeable


def test_a_kept_mapping_is_lent_again_only_once_no_array_over_it_is_left():
    from zraster._kept import KeptMappings
    kept = KeptMappings(2, 1 << 20, "a test")
    address = lambda a: a.__array_interface__["data"][0]
    first = kept.lend(1000, np.uint64)
    at = address(first)
    view = first[10:20].view(np.float64)  # as a scene's positions are
    del first
    second = kept.lend(1000, np.uint64)
    assert address(second) != at  # the view still uses the first mapping
    del view
    again = kept.lend(7000, np.uint8)
    assert address(again) == at and again.shape == (7000,)  # the first mapping, kept and free again
    kept.lend(5000, np.uint64)  # a third, bigger: the two biggest are kept
    kept.lend((1 << 20) + 1, np.uint8)  # beyond max_bytes: lent, not kept
    assert sorted(len(m) for m, _ in kept._kept) == [8000, 40000]
    with pytest.raises(MemoryError, match="cannot map .* for a test"):
        kept.lend(1 << 58, np.uint8)


def lists_scene(seed: int) -> tuple[bytes, np.ndarray, np.ndarray]:
    """A text big enough for the fast path, and the positions and triangles it holds."""
    rng = np.random.default_rng(seed)
    positions = rng.normal(size=(3000, 3))
    triangles = rng.integers(0, 3000, size=(4000, 3))
    doc = {"width": 32, "height": 24, "objects": [{"mesh": {"positions": positions.tolist(),
                                                           "triangles": triangles.tolist()}}]}
    return json.dumps(doc).encode(), positions, triangles


def test_a_memoryview_loads_as_its_bytes_do():
    text, positions, triangles = lists_scene(5)
    primitives = json.dumps({"width": 32, "height": 24, "objects": [{"primitive": {"type": "cube"}}] * 2000}).encode()
    for body in (text, primitives, b'{"width": 8, "height": 8}'):  # in place, in place but no array, copied
        for view in (memoryview(body), memoryview(bytearray(body)).cast("B", (len(body), 1))):
            np.testing.assert_array_equal(zraster.render(zraster.load(view)), zraster.render(body))
    spoiled = text[:-1]  # bad JSON: the same message, its position in the text
    with pytest.raises(zraster.SceneError) as from_bytes:
        zraster.load(spoiled)
    with pytest.raises(zraster.SceneError) as from_view:
        zraster.load(memoryview(spoiled))
    assert str(from_view.value) == str(from_bytes.value) and "line 1 column" in str(from_view.value)


def test_a_scene_alive_keeps_its_arrays_while_later_texts_load(monkeypatch):
    from zraster import scene as scene_module
    from zraster._kept import KeptMappings
    monkeypatch.setattr(scene_module, "_VALUE_SLOTS", KeptMappings(2, 1 << 30, "values"))
    text, positions, triangles = lists_scene(1)
    kept = zraster.load(text)
    for seed in (2, 3, 4):  # each loads while the first scene holds its slots
        other_text, other_positions, _ = lists_scene(seed)
        np.testing.assert_array_equal(zraster.load(other_text).objects[0].positions, other_positions)
    np.testing.assert_array_equal(kept.objects[0].positions, positions)
    np.testing.assert_array_equal(kept.objects[0].triangles, triangles)
    del kept
    again = zraster.load(text)  # into memory the earlier scenes used, written again
    np.testing.assert_array_equal(again.objects[0].positions, positions)
    np.testing.assert_array_equal(again.objects[0].triangles, triangles)


@st.composite
def base64_values(draw):
    """A "base64" value as JSON text: mostly big and canonical, or spoiled in a way the
    fast path must leave to json and binascii."""
    data = draw(st.binary(min_size=150, max_size=400))
    text = base64.b64encode(data).decode()
    spoil = draw(st.sampled_from(["", "escaped slash", "newline escape", "space", "star", "padding", "short", "number"]))
    if spoil == "escaped slash":
        text = text[:50] + "\\/" + text[50:]
    elif spoil == "newline escape":
        text = text[:40] + "\\n" + text[40:]
    elif spoil == "space":
        text = text[:60] + " " + text[60:]
    elif spoil == "star":
        text = text[:-8] + "*" + text[-7:]
    elif spoil == "padding":
        text = text.rstrip("=") + "==="
    elif spoil == "short":
        text = text[:8]
    return "12" if spoil == "number" else '"' + text + '"'


@settings(max_examples=EXAMPLES * 4, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=os.environ.get("ZRASTER_STRESS_RANDOM") is None)
@given(base64_values(), st.sampled_from(["", " ", "\n\t "]), st.sampled_from([
    '{"dtype": "uint32", "shape": [1, 3], "base64": %s}',  # where binary arrays have it
    '{"base64"%s: %s}',  # the spaces around the colon vary here instead
    '"\\"base64\\": %s"',  # inside a string: escaped quotes
    '"\\\\"base64": %s',  # an escaped backslash, then a real quote: not valid JSON
    '["base64", %s]',  # not a key
    '{"k": "x\\\\", "base64": %s}',  # a string ending in an escaped backslash, then the key
    '{"k": ["' + '", "'.join(["a"] * 400) + '"], "base64": %s}',  # many small strings before the key
    '{"a": "b" "base64": %s}',  # bad JSON around it
]), st.booleans())
def test_the_fast_path_reads_base64_strings_as_json_does(value, space, context, twice):
    from zraster.scene import FAST_JSON_BYTES
    if context.count("%s") == 2:
        part = context % (space, value)
    else:
        part = context.replace(": %s", ":" + space + "%s") % value
    text = '{"pad": "' + "x" * FAST_JSON_BYTES + '", "v": [' + part + (", " + part if twice else "") + "]}"
    read_as_json_does(text)


def test_a_scene_of_base64_arrays_loads_as_the_slow_path_does():
    rng = np.random.default_rng(11)
    positions, triangles = rng.normal(size=(300, 3)), rng.integers(0, 300, (400, 3)).astype(np.uint32)
    mesh = {key: {"dtype": a.dtype.name, "shape": list(a.shape), "base64": base64.b64encode(a.tobytes()).decode()}
            for key, a in (("positions", positions), ("normals", positions[::-1].copy()), ("triangles", triangles))}
    text = json.dumps({"width": 32, "height": 24, "objects": [{"mesh": mesh}] * 40}).encode()
    assert len(text) > (1 << 16)  # the fast path runs
    fast, slow = zraster.load(text), zraster.load(json.loads(text))
    for a, b in zip(fast.objects, slow.objects):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.normals, b.normals)
        np.testing.assert_array_equal(a.triangles, b.triangles)
    np.testing.assert_array_equal(fast.objects[0].positions, positions)
    spoiled = text.replace(mesh["triangles"]["base64"][:8].encode(), b"AAA*AAAA", 1)
    with pytest.raises(zraster.SceneError, match=r"objects\[0\]\.mesh\.triangles\.base64: not valid base64"):
        zraster.load(spoiled)


def _binary(a: np.ndarray) -> dict:
    return {"dtype": a.dtype.name, "shape": list(a.shape), "base64": base64.b64encode(a.tobytes()).decode()}


def _instances(form: str, fewer: bool = False) -> tuple[bytes, np.ndarray]:
    """A big text of one mesh written out for each of three instances, in lists or base64,
    and a fourth object with the same triangles but other positions: the first's in reverse
    order, or (fewer) only the first 400 of them."""
    rng = np.random.default_rng(21)
    positions = rng.normal(size=(500, 3))
    positions /= np.linalg.norm(positions, axis=1)[:, None]
    triangles = rng.integers(0, 500, (700, 3)).astype(np.uint32)
    write = _binary if form == "base64" else (lambda a: a.tolist())
    mesh = {"positions": write(positions), "normals": write(positions), "triangles": write(triangles)}
    objects = [{"mesh": mesh, "transform": {"translate": [x, 0.2 * x, -x]}} for x in (-1.5, 0.0, 1.5)]
    other = positions[:400] if fewer else positions[::-1]
    objects.append({"mesh": dict(mesh, positions=write(other), normals=write(other)),
                    "transform": {"translate": [0, 1.5, 0]}})
    text = json.dumps({"width": 48, "height": 32, "lights": [{"type": "point", "position": [2, 3, 4], "intensity": 1}],
                       "objects": objects}).encode()
    assert len(text) > (1 << 16)  # the fast path runs
    return text, triangles


@pytest.mark.parametrize("form", ["lists", "base64"])
def test_a_mesh_repeated_in_the_text_is_read_once_and_renders_as_copies_do(form):
    text, triangles = _instances(form)
    fast, slow = zraster.load(text), zraster.load(json.loads(text))  # json.loads: each object its own arrays
    first = fast.objects[0]
    for o in fast.objects[1:3]:  # one array each for all three instances, read-only as a primitive's mesh
        assert o.positions is first.positions and o.normals is first.positions and o.triangles is first.triangles
    assert not (first.positions.flags.writeable or first.triangles.flags.writeable)
    assert fast.objects[3].positions is not first.positions and fast.objects[3].triangles is first.triangles
    assert all(a.positions is not b.positions for a, b in zip(slow.objects, slow.objects[1:]))
    np.testing.assert_array_equal(first.triangles, triangles)
    fast_result, slow_result = zraster.render_result(fast), zraster.render_result(slow)
    counts = [{k: getattr(r.stats, k) for k in r.stats.__slots__ if not k.startswith("seconds_")}
              for r in (fast_result, slow_result)]
    assert counts[0] == counts[1] and counts[0]["triangles_rasterized"] > 100
    np.testing.assert_array_equal(fast_result.image, slow_result.image)


@pytest.mark.parametrize("form", ["lists", "base64"])
def test_triangles_repeated_for_fewer_positions_are_checked_again(form):
    text, triangles = _instances(form, fewer=True)
    bad = int(np.argmax((triangles >= 400).any(axis=1)))
    message = (f"objects[3].mesh.triangles[{bad}]: index {int(triangles[bad].max())} out of range (400 positions)")
    for doc in (text, json.loads(text)):
        with pytest.raises(zraster.SceneError) as e:
            zraster.load(doc)
        assert str(e.value) == message


@pytest.mark.parametrize("spoil", ["nan", "infinity", "huge but finite", "float32 infinity", "shape", "dtype",
                                   "index", "extra key"])
def test_binary_arrays_of_a_big_text_are_checked_as_the_slow_path_does(spoil):
    rng = np.random.default_rng(12)
    positions, triangles = rng.normal(size=(300, 3)), rng.integers(0, 300, (400, 3)).astype(np.uint32)
    bad = {"positions": positions.copy(), "triangles": triangles.copy()}
    if spoil in ("nan", "infinity", "huge but finite"):
        bad["positions"][7, 1] = {"nan": np.nan, "infinity": -np.inf, "huge but finite": 1.5e308}[spoil]
    elif spoil == "float32 infinity":
        bad["positions"] = bad["positions"].astype(np.float32)
        bad["positions"][9, 2] = np.inf
    elif spoil == "index":
        bad["triangles"][5, 2] = 300
    elif spoil == "dtype":
        bad["triangles"] = bad["triangles"].astype(np.float64)
    mesh = {key: _binary(a) for key, a in bad.items()}
    if spoil == "shape":
        mesh["positions"]["shape"] = [299, 3]
    elif spoil == "extra key":
        mesh["triangles"]["order"] = "C"
    good = {"mesh": {"positions": _binary(positions), "triangles": _binary(triangles)}}
    text = json.dumps({"width": 32, "height": 24, "objects": [good] * 20 + [{"mesh": mesh}]}).encode()
    assert len(text) > (1 << 16)  # the fast path runs, and hands the long strings on decoded
    outcome = []
    for doc in (text, json.loads(text)):
        try:
            outcome.append(zraster.load(doc).objects[20].positions.tolist())
        except zraster.SceneError as e:
            outcome.append(str(e))
    assert outcome[0] == outcome[1]
    if spoil == "huge but finite":
        assert outcome[0][7][1] == 1.5e308
    else:
        assert outcome[0].startswith("objects[20].mesh.")


@settings(max_examples=EXAMPLES * 8, deadline=None, derandomize=os.environ.get("ZRASTER_STRESS_RANDOM") is None)
@given(st.one_of(st.binary(max_size=64).map(lambda b: base64.b64encode(b).decode()),
                 st.text(alphabet="ABCDab01+/=\n -_*", max_size=24)))
def test_base64_is_decoded_exactly_as_python_does(text):
    from zraster.scene import _strict_b64decode
    try:
        expected = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        with pytest.raises((binascii.Error, ValueError)):
            _strict_b64decode(text)
        return
    assert bytes(_strict_b64decode(text)) == expected


def test_the_core_takes_canonical_base64_and_refuses_the_rest():
    core = _core_decode
    data = np.random.default_rng(5).integers(0, 256, 3 * 100_000 + 2, dtype=np.uint8).tobytes()
    assert core(base64.b64encode(data)) == data
    assert core(b"AB==") == b"\x00" and core(b"AAA=") == b"\x00\x00" and core(b"") == b""
    for other in (b"AAAA=", b"A===", b"====", b"AA=A", b"AAA", b"AA AA", b"AA\nAA==",  # Python decides these
                  b"AA*A" + b"AAAA" * 50, b"AAAA" * 50 + b"=AAA" + b"AAAA", b"AAAA" * 50 + b"A\x80AA"):
        assert core(other) is None


def test_the_core_agrees_with_python_on_every_byte_anywhere():
    # 40 characters: two blocks of 16 for the SIMD loop, then groups one at a time
    text = base64.b64encode(bytes(range(7, 37)))
    for at in range(len(text)):
        for byte in range(256):
            spoiled = text[:at] + bytes([byte]) + text[at + 1:]
            try:
                expected = base64.b64decode(spoiled, validate=True)
            except binascii.Error:
                expected = None
            assert _core_decode(spoiled) == expected, (at, byte)


def _core_decode(text: bytes):
    """What zr_base64_decode makes of text; None for text it refuses."""
    ffi, lib = _core.ffi, _core.lib
    out, written = bytearray(len(text)), ffi.new("uint64_t *")
    status = lib.zr_base64_decode(ffi.from_buffer(text), len(text), ffi.from_buffer(out), len(out), written, ffi.NULL)
    return bytes(out[:written[0]]) if status == lib.ZR_OK else None


@pytest.mark.parametrize("scale", [(1, 1, 1), (2.5, 2.5, 2.5), (-3.0, 1e-300, 7), (0.1, 0.2, 0.3)])
def test_an_unrotated_transform_is_its_scale_bit_for_bit(scale):
    from zraster.scene import compose_trs, rotation_scale
    shortcut = np.array(compose_trs([1, 2, 3], (0.0, 0.0, 0.0), scale))[:3, :3]
    general = np.array(rotation_scale((0.0, 0.0, 0.0), scale))
    assert np.array_equal(shortcut.view(np.uint64), general.view(np.uint64))  # -0.0 is not 0.0


# ---- a list of many primitives, read by the core ------------------------------

def assert_same_objects(fast: zraster.Scene, slow: zraster.Scene) -> None:
    """Every array bit for bit (-0.0 is not 0.0), every material and flag equal."""
    assert len(fast.objects) == len(slow.objects)
    for a, b in zip(fast.objects, slow.objects):
        for name in ("positions", "normals", "triangles", "matrix"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
        assert (a.material, a.convex) == (b.material, b.convex)


def load_both(text: str, limits=None):
    """load of the text (the fast path) and of json's document (the reader's own path):
    the same scene, or the same error (then None)."""
    from zraster.scene import parse_json
    try:
        slow = zraster.load(parse_json(text.encode()), limits)
    except zraster.SceneError as e:
        with pytest.raises(type(e)) as fast_error:
            zraster.load(text, limits)
        assert str(fast_error.value) == str(e)
        return None
    fast = zraster.load(text, limits)
    assert_same_objects(fast, slow)
    return fast


PLAIN = st.one_of(st.floats(0.01, 100), st.integers(1, 50))
NUMBER = st.one_of(PLAIN, st.sampled_from([9007199254740993, 1e-300, 2.5e300]))
VECTOR = st.lists(st.one_of(NUMBER, st.floats(-100, 100), st.sampled_from([0, -0.0])), min_size=3, max_size=3)
FIELDS = {"cube": ("size",), "sphere": ("radius", "segments", "rings"), "pyramid": ("base", "height"), "plane": ("size",)}


@st.composite
def primitive_objects(draw):
    """A primitive object in any of the forms the scene format allows."""
    kind = draw(st.sampled_from(sorted(FIELDS)))
    primitive = {"type": kind}
    for name in draw(st.lists(st.sampled_from(FIELDS[kind]), unique=True)):
        primitive[name] = draw(st.integers(3, 6) if name in ("segments", "rings") else NUMBER)
    o = {"primitive": primitive}
    parts = {"translate": VECTOR, "rotate_deg": st.one_of(VECTOR, st.just([0, 0, 0]), st.just([0.0, 1e-320, 0])),
             "scale": st.one_of(PLAIN, st.lists(st.one_of(PLAIN, PLAIN.map(lambda x: -x)), min_size=3, max_size=3)),
             "color": VECTOR.map(lambda v: [abs(x) for x in v]),
             "ka": NUMBER, "kd": NUMBER, "ks": st.one_of(NUMBER, st.just(0)), "ns": NUMBER}
    for part, names in (("transform", ("translate", "rotate_deg", "scale")), ("material", ("color", "ka", "kd", "ks", "ns"))):
        if draw(st.booleans()):
            o[part] = {name: draw(parts[name]) for name in draw(st.lists(st.sampled_from(names), unique=True))}
    return o


@settings(max_examples=EXAMPLES * 4, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=os.environ.get("ZRASTER_STRESS_RANDOM") is None)
@given(st.lists(primitive_objects(), min_size=1, max_size=12), st.sampled_from([None, -1, 0]),
       st.sampled_from([None, (", ", ": "), (",", ":")]), st.booleans(), st.booleans())
def test_a_list_of_primitives_loads_as_the_reader_reads_each_object(objects, cap, separators, first, small):
    from zraster.scene import FAST_JSON_BYTES, MIN_LISTED_PRIMITIVES
    if small:  # a text under FAST_JSON_BYTES, with just enough primitives for the core to read its list
        objects = (objects * MIN_LISTED_PRIMITIVES)[:max(len(objects), MIN_LISTED_PRIMITIVES)]
    limits = None
    if cap is not None:  # a triangle limit one short of the scene's, or just enough
        limits = zraster.Limits(max_triangles=zraster.load({"objects": objects}).triangle_count + cap)
    doc = {"width": 16, "height": 12, "objects": objects, "lights": [{"type": "point", "position": [1, 2, 3]}]}
    if first:  # "objects" before the other keys
        doc = {"objects": doc.pop("objects"), **doc}
    text = json.dumps(doc, separators=separators, indent=None if separators else 1)
    text += "" if small else " " * FAST_JSON_BYTES
    assert (load_both(text, limits) is None) == (cap == -1)


@pytest.mark.parametrize("at", [0, 5])
@pytest.mark.parametrize("kind, part, name, value, message", [
    ("cube", "primitive", "size", 0, r"primitive\.size: must be > 0, got 0"),
    ("pyramid", "primitive", "base", -2.5, r"primitive\.base: must be > 0"),
    ("sphere", "primitive", "radius", 0.0, r"primitive\.radius: must be > 0"),
    ("sphere", "primitive", "segments", 8.0, r"primitive\.segments: expected an integer, got 8\.0"),
    ("sphere", "primitive", "segments", 2, r"primitive\.segments: must be 3 \.\. 4096, got 2"),
    ("sphere", "primitive", "rings", 4097, r"primitive\.rings: must be 2 \.\. 4096, got 4097"),
    ("cube", "primitive", "height", 1, r"primitive\.height: unknown field"),  # a pyramid's
    ("plane", "transform", "scale", 0, r"transform\.scale: must not be zero"),
    ("cube", "transform", "scale", [1, -0.0, 1], r"transform\.scale: must not be zero"),
    ("cube", "transform", "scale", 1e-110, r"transform: the model matrix is singular"),
    ("sphere", "transform", "scale", [1e-200, 1e-200, 1], r"transform: the model matrix is singular"),
    ("cube", "material", "color", [0.5, -0.25, 0], r"material\.color\[1\]: must be >= 0"),
    ("pyramid", "material", "ka", -1, r"material\.ka: must be >= 0"),
    ("plane", "material", "ns", -0.5, r"material\.ns: must be >= 0"),
])
def test_one_broken_object_in_a_list_of_primitives_is_named_as_the_reader_names_it(at, kind, part, name, value, message):
    from zraster.scene import FAST_JSON_BYTES, PrimitiveList, parse_scene_json
    objects = [{"primitive": {"type": t}, "transform": {"translate": [i, 0, 0]}}
               for i, t in enumerate(["cube", "sphere", "pyramid", "plane"] * 2)]
    objects[at]["primitive"]["type"] = kind
    objects[at].setdefault(part, {})[name] = value
    text = json.dumps({"objects": objects}) + " " * FAST_JSON_BYTES
    assert isinstance(parse_scene_json(text)["objects"], PrimitiveList)  # the core read it
    assert load_both(text) is None  # the same error either way
    with pytest.raises(zraster.SceneError, match=rf"^objects\[{at}\]\.{message}"):
        zraster.load(text)


def test_the_core_reads_a_list_of_primitives_and_leaves_any_other_list_to_json():
    from zraster.scene import FAST_JSON_BYTES, PrimitiveList, _primitive_list, parse_scene_json
    objects = [{"primitive": {"type": "cube", "size": 0.5}, "transform": {"translate": [i, 0, -i]},
                "material": {"color": [0.1, 0.5, 1]}} for i in range(2000)]
    text = json.dumps({"width": 64, "height": 48, "objects": objects})
    assert len(text) > FAST_JSON_BYTES  # the fast path runs
    assert isinstance(parse_scene_json(text.encode())["objects"], PrimitiveList)
    scene = load_both(text)
    assert scene.objects[7].matrix[0, 3] == 7.0 and scene.objects[7].material.color == (0.1, 0.5, 1.0)
    assert all(o.positions is scene.objects[0].positions for o in scene.objects)  # one mesh for all
    cube = '{"primitive": {"type": "cube", "size": 0.5}'
    for other in (cube + ', "primitive": {"type": "cube"}}',  # a key twice
                  cube.replace('"type"', '"typ\\u0065"') + "}",  # an escape
                  cube + ', "transform": {"matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}',
                  cube + ', "transform": {"translate": [1, 2, 1e400]}}',  # a number only Python's float reads
                  cube + ', "transform": {"translate": [9223372036854775808, 0, 0]}}',
                  cube + ', "material": {"shine": 3}}',  # an unknown field
                  '{"primitive": {"type": "Cube"}}',
                  '{"mesh": {"positions": [[0, 0, 0]], "triangles": [[0, 0, 0]]}}'):
        spoiled = text.replace(text[text.index("{", 50):text.index("}}", 50) + 2], other, 1)
        assert spoiled != text
        assert _primitive_list(spoiled.encode()) is None, other
        load_both(spoiled)
    nested = json.dumps({"camera": {"objects": objects[:1]}, "objects": []}) + " " * FAST_JSON_BYTES
    assert parse_scene_json(nested.encode())["camera"]["objects"] == objects[:1]  # only the top level's list
    twice = text[:-1] + ', "objects": []}'
    assert _primitive_list(twice.encode()) is None
    with pytest.raises(zraster.SceneError, match="duplicate key 'objects'"):
        zraster.load(twice)


def test_a_small_text_has_its_list_read_by_the_core_from_some_primitives_on():
    from zraster.scene import FAST_JSON_BYTES, MIN_LISTED_PRIMITIVES, PrimitiveList, parse_scene_json
    for n in (MIN_LISTED_PRIMITIVES - 1, MIN_LISTED_PRIMITIVES):
        objects = [{"primitive": {"type": "sphere", "radius": 0.5 + i}, "transform": {"rotate_deg": [i, 0, 0]},
                    "material": {"ks": i / 100}} for i in range(n)]
        text = json.dumps({"width": 64, "height": 48, "objects": objects})
        assert len(text) < FAST_JSON_BYTES
        assert isinstance(parse_scene_json(text)["objects"], PrimitiveList) == (n == MIN_LISTED_PRIMITIVES)
        load_both(text)
        broken = text.replace('"radius": 0.5', '"radius": -0.5', 1)
        with pytest.raises(zraster.SceneError, match=r"^objects\[0\]\.primitive\.radius: must be > 0"):
            zraster.load(broken)


def test_a_list_past_the_triangle_limit_builds_no_mesh(monkeypatch):
    from zraster import scene
    from zraster.scene import FAST_JSON_BYTES
    built = []
    monkeypatch.setattr(scene, "primitive_mesh", lambda code, params: built.append(params) or (_ for _ in ()).throw(
        AssertionError("a mesh was built")))
    objects = [{"primitive": {"type": "sphere", "segments": 4096, "rings": 4096}}] * 3  # 100M triangles
    text = json.dumps({"objects": objects}) + " " * FAST_JSON_BYTES
    with pytest.raises(zraster.SceneTooLarge, match=r"^objects\[0\]\.primitive: the scene exceeds the limit of 1000 "):
        zraster.load(text, zraster.Limits(max_triangles=1000))
    assert built == []


def test_a_long_list_of_primitives_is_read_a_chunk_at_a_time_between_checks_of_the_cancel():
    from zraster.scene import FAST_JSON_BYTES

    class SetOnItsThirdLook:  # a Cancel that is set once it has been looked at twice
        looks = 0

        @property
        def is_set(self) -> bool:
            self.looks += 1
            return self.looks >= 3

    text = json.dumps({"objects": [{"primitive": {"type": "plane"}}] * 40_000}) + " " * FAST_JSON_BYTES
    cancel = SetOnItsThirdLook()
    with pytest.raises(zraster.RenderCancelled, match="reading the scene"):
        zraster.load(text, cancel=cancel)
    assert cancel.looks == 3  # before the list, then before each of its first two chunks


def test_each_field_of_a_primitive_read_by_the_core_has_its_bit():
    from zraster.scene import _LISTED_BIT, FAST_JSON_BYTES, _primitive_list
    values = {"size": 1, "radius": 2.5, "segments": 8, "rings": 4, "base": 3, "height": 4.5, "translate": [1, 2, 3],
              "rotate_deg": [4, 5, 6.5], "scale": 7, "color": [0.25, 0.5, 0.75], "ka": 1, "kd": 2, "ks": 3, "ns": 4.5}
    parts = {"translate": "transform", "rotate_deg": "transform", "scale": "transform", "color": "material",
             "ka": "material", "kd": "material", "ks": "material", "ns": "material"}
    objects = [{"primitive": {"type": "sphere", **({name: value} if name not in parts else {})},
                **({parts[name]: {name: value}} if name in parts else {})} for name, value in values.items()]
    text = json.dumps({"objects": objects}).encode() + b" " * FAST_JSON_BYTES
    records = _primitive_list(text)[2].records
    for r, (name, value) in zip(records, values.items()):
        assert r["given"] == _LISTED_BIT[name], name
        assert r["integers"] == (_LISTED_BIT[name] if all(type(v) is int for v in np.atleast_1d(value).tolist()) else 0)
        assert np.array_equal(r[name], np.broadcast_to(np.asarray(value, float), r[name].shape)), name
        assert r["type"] == _core.lib.ZR_SPHERE


# ---- a cold start -----------------------------------------------------------

def test_import_needs_no_c_parser_no_package_metadata_no_dataclasses_and_no_threading():
    modules = ('pycparser', 'importlib.metadata', 'OpenImageIO', 'dataclasses', 'threading')  # each costs 0.5 ms or more
    code = f"import sys, zraster; print(sorted(m for m in {modules!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd="/")
    assert out.stdout.strip() == "[]"


def test_one_version_for_the_package_the_core_and_the_build():
    pyproject = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M).group(1)
    cmake = re.search(r"project\(zraster VERSION (\S+)", (ROOT / "CMakeLists.txt").read_text()).group(1)
    assert zraster.__version__ == zraster.CORE_VERSION == pyproject == cmake


# ---- encoding rows while the rest renders ---------------------------------------------

def test_rows_reach_on_rows_once_each_top_to_bottom():
    doc = dict(lit_mesh(5, "blinn", "perspective", 4), width=61, height=203)  # 13 bands, the last short
    runs = []
    result = zraster.render_result(doc, threads=2, on_rows=lambda rows: runs.append(rows.copy()))
    assert runs and all(len(r) > 0 for r in runs)
    np.testing.assert_array_equal(np.concatenate(runs), result.image)
    plain = zraster.render_result(doc)
    np.testing.assert_array_equal(result.image, plain.image)
    assert result.stats.seconds_on_rows > 0 and plain.stats.seconds_on_rows == 0


def test_a_failing_on_rows_stops_the_render_and_is_raised():
    doc = dict(lit_mesh(6, "phong", "perspective", 16), width=300, height=400)
    calls = []

    def refuse(rows):
        calls.append(len(rows))
        raise OSError("disk full")

    for threads in (1, 2):
        calls.clear()
        with pytest.raises(OSError, match="disk full"):
            zraster.render_result(doc, threads=threads, on_rows=refuse)
        assert len(calls) == 1  # no row is given after the refusal
        assert threads == 2 or calls[0] < 400  # one worker: it stopped after its first band
    with pytest.raises(ValueError, match="on_rows: expected a callable or None"):
        zraster.render_result(doc, on_rows=3)
    np.testing.assert_array_equal(zraster.render_result(doc, on_rows=lambda rows: None).image, zraster.render(doc))


@pytest.mark.parametrize("fmt", ["png", "tiff"])
def test_an_image_written_rows_at_a_time_is_the_same_file(fmt):
    image = zraster.render(dict(lit_mesh(7, "blinn", "orthographic", 1), width=50, height=70))
    whole = zraster.encode(image, fmt)
    with zraster.image.ImageWriter(fmt, 50, 70) as out:
        for begin, end in ((0, 16), (16, 17), (17, 70)):
            out.write(image[begin:end])
        assert out.finish() == whole
    np.testing.assert_array_equal(zraster.decode(whole, fmt), image)
    assert zraster.render_png(dict(lit_mesh(7, "blinn", "orthographic", 1), width=50, height=70)) == \
        zraster.encode(image, "png")


def test_the_scratch_file_is_in_memory_only_where_there_is_room(monkeypatch, tmp_path):
    image = zraster.render(dict(lit_mesh(7, "blinn", "orthographic", 1), width=50, height=70))
    memory = tmp_path / "memory"
    memory.mkdir()
    monkeypatch.setattr(zraster.image, "_MEMORY_FS", str(memory))
    room = os.statvfs(memory).f_bavail * os.statvfs(memory).f_frsize
    assert zraster.image._scratch_dir(50, 70, 1) == (str(memory) if room >= 4 * 70 * 151 + (256 << 20) else None)
    side = int((room // 12) ** 0.5) + 1  # four times its rawest file would not fit
    assert zraster.image._scratch_dir(side, side, 1) is None
    with zraster.image.ImageWriter("png", 50, 70) as out:
        out.write(image)
        assert out.finish() == zraster.encode(image, "png")
        assert os.path.dirname(out._tmp.name) == (zraster.image._scratch_dir(50, 70, 1) or tempfile.gettempdir())
    assert list(memory.iterdir()) == []  # the scratch file and its folder are gone
    monkeypatch.setattr(zraster.image, "_MEMORY_FS", str(tmp_path / "none"))  # no such file system
    assert zraster.image._scratch_dir(50, 70, 1) is None
    assert zraster.encode(image, "png") == zraster.render_png(dict(lit_mesh(7, "blinn", "orthographic", 1), width=50, height=70))


def test_a_writer_given_no_rows_says_nothing(capfd):
    # A render that fails before its first rows (a timeout, a core-only scene error) must not
    # make libpng print "No IDATs written into file" into the service's log.
    for fmt in ("png", "tiff"):
        with zraster.image.ImageWriter(fmt, 8, 4):
            pass
    assert capfd.readouterr().err == ""


def test_an_image_writer_refuses_rows_that_do_not_fit():
    with zraster.image.ImageWriter("png", 8, 4) as out:
        with pytest.raises(ValueError, match=r"png: needs an \(H, 8, 3\) uint8 array, got uint8 of shape \(2, 9, 3\)"):
            out.write(np.zeros((2, 9, 3), np.uint8))
        with pytest.raises(ValueError, match="png: needs an .* uint8 array, got float32"):
            out.write(np.zeros((2, 8, 3), np.float32))
        out.write(np.zeros((3, 8, 3), np.uint8))
        with pytest.raises(ValueError, match="png: 3 of 4 rows written"):
            out.finish()
        with pytest.raises(ValueError, match="png: 5 rows written to an image of 4"):
            out.write(np.zeros((2, 8, 3), np.uint8))
    with pytest.raises(ValueError, match=r"png: needs an \(H, W, 3\) or \(H, W\) array, got shape \(5,\)"):
        zraster.encode(np.zeros(5, np.uint8))
