"""Mesh files are bounded by what they declare before anything of that size is allocated,
and only their geometry is read: the same arrays as trimesh.load, no image decoded."""

from __future__ import annotations

import io
import json
import struct
import tracemalloc

import numpy as np
import pytest
import trimesh
from fastapi.testclient import TestClient

import zraster
from zraster.app import Settings, create_app
from bench.attack import glb  # the attacks' GLB writer
from zraster.mesh_files import MAX_GLB_JSON_BYTES, MAX_GLB_NODES, MeshFileError, MeshFileTooLarge, read_mesh_file

SHAPES = {"icosphere": trimesh.creation.icosphere(subdivisions=2), "box": trimesh.creation.box(),
          "cylinder": trimesh.creation.cylinder(0.5, 2, sections=17), "torus": trimesh.creation.torus(1, 0.3)}


def three_placed() -> trimesh.Scene:
    scene = trimesh.Scene()
    for i, mesh in enumerate(list(SHAPES.values())[:3]):
        scene.add_geometry(mesh, transform=trimesh.transformations.translation_matrix([i, 0, 0])
                           @ trimesh.transformations.rotation_matrix(0.3 * i, [0, 1, 0]))
    return scene


def exported(thing, kind: str, **kw) -> bytes:
    data = thing.export(file_type=kind, **kw)
    return data.encode() if isinstance(data, str) else data


def chunks_of(data: bytes) -> tuple[dict, bytes]:
    n = struct.unpack_from("<I", data, 12)[0]
    header = json.loads(data[20:20 + n])
    return header, data[20 + n + 8:]


@pytest.mark.parametrize("kind", ["obj", "glb", "ply", "stl"])
@pytest.mark.parametrize("name", [*SHAPES, "three placed"])
def test_the_arrays_are_trimeshs_as_stored(kind, name):
    thing = three_placed() if name == "three placed" else SHAPES[name]
    data = exported(thing, kind)
    expected = trimesh.load(io.BytesIO(data), file_type=kind, process=False, force="mesh")
    positions, triangles, normals = read_mesh_file(f"m.{kind}", data, max_triangles=10**6)
    assert normals is None  # derived by the core, as before
    assert positions.dtype == np.float64 and positions.flags.c_contiguous and triangles.flags.c_contiguous
    np.testing.assert_array_equal(positions, expected.vertices)
    np.testing.assert_array_equal(triangles, expected.faces)


@pytest.mark.parametrize("data,kind", [
    (exported(SHAPES["icosphere"], "ply", encoding="ascii"), "ply"),
    (trimesh.exchange.stl.export_stl_ascii(SHAPES["icosphere"]).encode(), "stl"),
])
def test_text_ply_and_stl_too(data, kind):
    expected = trimesh.load(io.BytesIO(data), file_type=kind, process=False, force="mesh")
    positions, triangles, _ = read_mesh_file(f"m.{kind}", data, max_triangles=10**6)
    np.testing.assert_array_equal(positions, expected.vertices)
    np.testing.assert_array_equal(triangles, expected.faces)


BOMB = glb({"asset": {"version": "2.0"}, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
            "accessors": [{"componentType": 5126, "type": "VEC3", "count": 10_000_000}]})


def test_a_420_byte_glb_declaring_ten_million_positions_allocates_nothing_of_that_size():
    assert len(BOMB) < 420
    tracemalloc.start()
    try:
        with pytest.raises(MeshFileTooLarge, match=r"'bomb.glb': declares 10000000 vertices, over the limit of 3000000"):
            read_mesh_file("bomb.glb", BOMB, max_triangles=1_000_000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20  # trimesh zero-filled 120 MB here, then copied it


def test_a_bufferless_accessor_within_the_limits_is_zeros_as_trimesh_reads_it():
    small = BOMB.replace(b"10000000", b"9       ")
    positions, triangles, _ = read_mesh_file("zeros.glb", small, max_triangles=10)
    assert positions.shape == (9, 3) and not positions.any() and triangles.tolist() == [[0, 1, 2], [3, 4, 5], [6, 7, 8]]


def test_an_unused_accessor_is_never_filled():
    header, binary = chunks_of(exported(SHAPES["box"], "glb"))
    header["accessors"].append({"componentType": 5126, "type": "MAT4", "count": 10**8})  # 6.4 GB of zeros
    positions, triangles, _ = read_mesh_file("box.glb", glb(header, binary), max_triangles=100)
    assert positions.shape == (8, 3) and triangles.shape == (12, 3)


def test_embedded_images_are_never_decoded(monkeypatch):
    import PIL.Image

    header, binary = chunks_of(exported(SHAPES["box"], "glb"))
    png = io.BytesIO()
    PIL.Image.new("RGB", (64, 64), (200, 10, 10)).save(png, format="PNG")
    header["bufferViews"].append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(png.getvalue())})
    binary += png.getvalue()
    header["buffers"][0]["byteLength"] = len(binary)
    header["images"] = [{"bufferView": len(header["bufferViews"]) - 1, "mimeType": "image/png"}]
    header["textures"] = [{"source": 0}]
    header["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    header["meshes"][0]["primitives"][0]["material"] = 0
    data = glb(header, binary)
    opened = []
    real_open = PIL.Image.open
    monkeypatch.setattr(PIL.Image, "open", lambda *a, **k: opened.append(a) or real_open(*a, **k))
    trimesh.load(io.BytesIO(data), file_type="glb", process=False, force="mesh")
    assert opened  # trimesh alone decodes it
    opened.clear()
    positions, _, _ = read_mesh_file("textured.glb", data, max_triangles=100)
    assert opened == [] and positions.shape == (8, 3)


def box_glb(edit) -> bytes:
    header, binary = chunks_of(exported(SHAPES["box"], "glb"))
    edit(header)
    return glb(header, binary)


@pytest.mark.parametrize("edit,message", [
    (lambda h: h["bufferViews"][0].update(byteLength=10**9), r"bufferViews\[0\]: bytes 0 \.\. 1000000000 lie past its buffer"),
    (lambda h: h["accessors"][1].update(count=200), r"accessors\[1\]: declares 200 items"),
    (lambda h: h["accessors"][1].update(byteOffset=4096), r"accessors\[1\]: declares 8 items"),
    (lambda h: h["accessors"][1].update(sparse={"count": 10**6, "indices": {"bufferView": 0, "componentType": 5125},
                                                "values": {"bufferView": 0}}), r"sparse\.count: 1000000 values for 8 items"),
    (lambda h: h["accessors"][1].update(sparse={"count": 8, "indices": {"bufferView": 0, "byteOffset": 10**7,
                                                                         "componentType": 5125},
                                                "values": {"bufferView": 0}}), r"sparse\.indices: 8 items lie past"),
    (lambda h: h["buffers"][0].update(uri="file:///etc/passwd"), r"only the GLB's own BIN chunk is read, never a uri"),
    (lambda h: h["meshes"][0]["primitives"][0].update(mode=7), r"mode: 7 is no primitive mode"),
    (lambda h: h["nodes"][0].update(children=[10**6]), r"children: expected indices of nodes"),
])
def test_lying_glb_sizes_are_named_errors(edit, message):
    data = box_glb(edit)
    with pytest.raises(MeshFileError, match=message):
        read_mesh_file("box.glb", data, max_triangles=100)


def test_an_integer_of_5000_digits_in_the_json_chunk_is_a_named_error():
    header, binary = chunks_of(exported(SHAPES["box"], "glb"))
    header["accessors"][1]["count"] = 123456789
    text = json.dumps(header).encode().replace(b"123456789", b"9" * 5000)
    with pytest.raises(MeshFileError, match="its JSON chunk is not valid JSON"):
        read_mesh_file("box.glb", glb(text, binary), max_triangles=100)


def test_a_mesh_placed_by_many_nodes_counts_every_placement():
    def place_many(h):
        h["nodes"] = [{"mesh": 0}] * 1000
        h["scenes"] = [{"nodes": list(range(1000))}]

    with pytest.raises(MeshFileTooLarge, match=r"declares 100\d\d triangles, over the limit of 10000"):
        read_mesh_file("many.glb", box_glb(place_many), max_triangles=10_000)  # 12 a box, 12000 in all


def test_too_many_nodes_are_refused_before_trimesh_walks_them():
    with pytest.raises(MeshFileTooLarge, match=f"over the limit of {MAX_GLB_NODES}"):
        read_mesh_file("nodes.glb", box_glb(lambda h: h.update(nodes=[{}] * (MAX_GLB_NODES + 1))), max_triangles=100)


def test_a_json_chunk_past_its_limit_is_refused_before_it_is_parsed():
    header, binary = chunks_of(exported(SHAPES["box"], "glb"))
    text = json.dumps(header).encode()
    text = text[:-1] + b',"extras": "' + b"x" * MAX_GLB_JSON_BYTES + b'"}'
    with pytest.raises(MeshFileTooLarge, match=f"declares a JSON chunk of \\d+ bytes, over the limit of {MAX_GLB_JSON_BYTES}"):
        read_mesh_file("big.glb", glb(text, binary), max_triangles=100)


def test_binary_stl_triangle_count_against_the_limit_and_the_file_size():
    data = exported(SHAPES["icosphere"], "stl")  # 320 triangles
    with pytest.raises(MeshFileTooLarge, match="declares 320 triangles, over the limit of 100"):
        read_mesh_file("ball.stl", data, max_triangles=100)
    lying = data[:80] + struct.pack("<I", 10**9) + data[84:]
    with pytest.raises(MeshFileError, match="must be 84 \\+ 50 x its 1000000000 triangles"):
        read_mesh_file("ball.stl", lying, max_triangles=10**10)


def test_ply_header_counts_against_the_limit_and_the_file_size():
    data = exported(SHAPES["icosphere"], "ply")  # 162 vertices, 320 faces
    with pytest.raises(MeshFileTooLarge, match="declares 162 vertices, over the limit of 100"):
        read_mesh_file("ball.ply", data, max_triangles=1000, max_vertices=100)
    lying = data.replace(b"element vertex 162", b"element vertex 999999999")
    with pytest.raises(MeshFileError, match="its header declares \\d+ bytes of elements or more"):
        read_mesh_file("ball.ply", lying, max_triangles=10**10, max_vertices=10**10)
    with pytest.raises(MeshFileError, match="a count of"):
        read_mesh_file("ball.ply", data.replace(b"element vertex 162", b"element vertex " + b"9" * 5000),
                       max_triangles=None)


def test_obj_face_lines_against_the_limit():
    data = exported(SHAPES["icosphere"], "obj")
    with pytest.raises(MeshFileTooLarge, match="declares 320 triangles, over the limit of 300"):
        read_mesh_file("ball.obj", data, max_triangles=300, max_vertices=10**6)
    with pytest.raises(MeshFileTooLarge, match="declares 162 vertices, over the limit of 100"):
        read_mesh_file("ball.obj", data, max_triangles=1000, max_vertices=100)


def test_a_set_cancel_stops_before_reading():
    cancel = zraster.Cancel()
    cancel.set()
    with pytest.raises(zraster.RenderCancelled):
        read_mesh_file("ball.glb", exported(SHAPES["box"], "glb"), max_triangles=100, cancel=cancel)


def test_the_service_refuses_a_glb_bomb_with_a_413():
    scene = {"width": 32, "height": 32, "objects": [{"mesh": {"file": "bomb.glb"}}]}
    with TestClient(create_app(Settings(max_triangles=1_000_000))) as client:
        r = client.post("/render", files={"scene": (None, json.dumps(scene)), "bomb.glb": ("bomb.glb", BOMB)})
    assert r.status_code == 413 and "declares 10000000 vertices" in r.json()["message"], r.text
