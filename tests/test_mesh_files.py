"""Meshes from files: .obj and .glb render the same pixels as the same mesh inline."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from fastapi.testclient import TestClient

import zraster
from scenes import lit_spheres
from zraster.app import Settings, create_app

MESH = trimesh.creation.icosphere(subdivisions=2)


def export(kind: str) -> bytes:
    data = MESH.export(file_type=kind)
    return data.encode() if isinstance(data, str) else data


def scene_with(mesh: dict) -> dict:
    return dict(lit_spheres(64, 48), objects=[{"mesh": mesh, "transform": {"rotate_deg": [10, 20, 0]},
                                              "material": {"color": [0.8, 0.5, 0.3], "ks": 0.4}}])


INLINE = scene_with({"positions": MESH.vertices.tolist(), "triangles": MESH.faces.tolist()})


@pytest.mark.parametrize("kind", ["obj", "glb", "ply"])
def test_a_file_beside_the_scene_renders_like_the_inline_mesh(tmp_path, kind):
    (tmp_path / f"ball.{kind}").write_bytes(export(kind))
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene_with({"file": f"ball.{kind}"})))
    expected = zraster.render(INLINE)
    np.testing.assert_array_equal(zraster.render(path), expected)
    out = tmp_path / "out.png"
    run = subprocess.run([sys.executable, "-m", "zraster", "render", str(path), "-o", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(zraster.decode(out.read_bytes()), expected)


@pytest.mark.parametrize("kind", ["obj", "glb"])
def test_multipart_render_with_mesh_parts(kind):
    with TestClient(create_app()) as client:
        r = client.post("/render", files={"scene": (None, json.dumps(scene_with({"file": f"ball.{kind}"}))),
                                          f"ball.{kind}": (f"ball.{kind}", export(kind))})
        assert r.status_code == 200, r.text
        np.testing.assert_array_equal(zraster.decode(r.content), zraster.render(INLINE))


def test_a_file_named_by_several_objects_is_read_once_for_all(tmp_path, monkeypatch):
    (tmp_path / "ball.obj").write_bytes(export("obj"))
    scene = scene_with({"file": "ball.obj"})
    scene["objects"] += [dict(scene["objects"][0], transform={"translate": [x, 0, -1]}) for x in (-1.5, 1.5)]
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    reads = []
    real_load = trimesh.load
    monkeypatch.setattr(trimesh, "load", lambda *a, **k: reads.append(a) or real_load(*a, **k))
    objects = zraster.load(path).objects
    assert len(reads) == 1
    assert all(o.positions is objects[0].positions and o.triangles is objects[0].triangles for o in objects)
    np.testing.assert_array_equal(objects[2].triangles, MESH.faces)


def test_the_service_never_reads_a_server_side_path(tmp_path):
    (tmp_path / "secret.obj").write_bytes(export("obj"))
    with TestClient(create_app()) as client:
        r = client.post("/render", json=scene_with({"file": str(tmp_path / "secret.obj")}))
        assert r.status_code == 422
        assert r.json()["field"] == "objects[0].mesh.file" and "no mesh file" in r.json()["message"]


def test_python_says_how_to_give_a_mesh_file():
    with pytest.raises(zraster.SceneError) as e:
        zraster.load(scene_with({"file": "ball.obj"}))
    assert e.value.field == "objects[0].mesh.file"
    assert str(e.value).endswith("no mesh file 'ball.obj' was given (pass it as files={'ball.obj': its bytes or path})")


@pytest.mark.parametrize("files,message", [
    ({"ball.obj": b"this is not an obj file\x00\xff"}, "cannot read 'ball.obj' as obj"),
    ({}, "no mesh file 'ball.obj' was given (send it as a multipart/form-data part named 'ball.obj')"),
])
def test_bad_or_missing_parts_are_422_naming_the_part(files, message):
    with TestClient(create_app()) as client:
        parts = {"scene": (None, json.dumps(scene_with({"file": "ball.obj"})))}
        parts.update({name: (name, data) for name, data in files.items()})
        r = client.post("/render", files=parts)
        assert r.status_code == 422 and message in r.json()["message"], r.text
        assert r.json()["field"] == "objects[0].mesh.file"


def test_multipart_without_a_scene_part_or_over_the_limit():
    with TestClient(create_app(Settings(max_body_bytes=10_000))) as client:
        r = client.post("/render", files={"ball.obj": ("ball.obj", b"v 0 0 0")})
        assert r.status_code == 422 and r.json()["field"] == "scene"
        r = client.post("/render", files={"scene": (None, "{}"), "big.obj": ("big.obj", b"v 0 0 0\n" * 5000)})
        assert r.status_code == 413


def test_unsupported_extension_is_named():
    with pytest.raises(zraster.SceneError, match=r"objects\[0\]\.mesh\.file: 'ball\.fbx' is not one of \.obj"):
        zraster.load(scene_with({"file": "ball.fbx"}), files={"ball.fbx": b""})
