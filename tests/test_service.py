"""The HTTP service: in process (TestClient) and as a real uvicorn server over loopback."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # bench/ for the load helpers
import numpy as np
import pytest
from fastapi.testclient import TestClient

import zraster
from scenes import lit_spheres
from zraster.app import Settings, create_app
from zraster import cli

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SMALL = Settings(max_body_bytes=200_000, max_side=512, max_samples=300_000, max_triangles=5_000)


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(SMALL)) as c:
        yield c


def post_json(client, path, body: bytes):
    return client.post(path, content=body, headers={"content-type": "application/json"})


# ---- in process -------------------------------------------------------------------

def test_render_png_decodes_to_the_same_pixels_as_render(client):
    doc = lit_spheres(80, 60)
    r = client.post("/render", json=doc)
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    np.testing.assert_array_equal(zraster.decode(r.content, "png"), zraster.render(doc))


def test_a_body_of_many_primitives_renders_as_its_document_does(client):
    body = many_cubes(300)
    r = post_json(client, "/render", body)
    assert r.status_code == 200, r.text
    image = zraster.decode(r.content, "png")
    np.testing.assert_array_equal(image, zraster.render(json.loads(body)))
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 20  # many cubes, each its own color


def test_render_statistics_headers(client):
    r = client.post("/render", json=lit_spheres(40, 30))
    stats = json.loads(r.headers["x-zraster-stats"])
    assert stats["triangles_in"] == 2 * 2 * 24 * 11 and stats["triangles_culled"] > 0
    stages = [part.split(";")[0] for part in r.headers["server-timing"].split(", ")]
    assert stages == ["parse", "setup", "cull_clip", "raster", "shade", "resolve", "encode"]
    assert all(float(part.split("dur=")[1]) >= 0 for part in r.headers["server-timing"].split(", "))


@pytest.mark.parametrize("fmt,media", [("exr", "image/x-exr"), ("tiff", "image/tiff")])
def test_exr_is_linear_float_and_tiff_is_8_bit(client, fmt, media):
    doc = dict(lit_spheres(40, 30), ambient=1.5)  # intensities above 1 survive in EXR
    r = client.post(f"/render?format={fmt}", json=doc)
    assert r.status_code == 200 and r.headers["content-type"] == media
    pixels = zraster.decode(r.content, fmt)
    expected = zraster.render_result(doc, linear=True)
    if fmt == "exr":
        assert pixels.dtype == np.float32 and pixels.max() > 1.0
        np.testing.assert_allclose(pixels, expected.linear, rtol=1e-6)
    else:
        np.testing.assert_array_equal(pixels, expected.image)


def test_convert(client):
    r = client.post("/convert", json={"from": "rgb", "to": "yiq", "values": [[1, 0, 0], [1, 1, 1]]})
    assert r.status_code == 200
    assert r.json() == {"values": [[0.299, 0.596, 0.211], [1.0, 0.0, 0.0]]}
    assert client.post("/convert", json={"from": "rgb", "to": "lab", "values": []}).json() == {"values": []}


def test_health_and_version(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/version").json() == {"package": zraster.__version__, "core": zraster.CORE_VERSION,
                                             "zlib": zlib.ZLIB_RUNTIME_VERSION}


def many_cubes(n: int, spoil: dict | None = None) -> bytes:
    """A body of n cubes, big enough for the core to read the list (one object spoiled)."""
    objects = [{"primitive": {"type": "cube", "size": 0.1}, "transform": {"translate": [i / n - 0.5, i % 7 / 10, 0]},
                "material": {"color": [i / n, 0.5, 1 - i / n]}} for i in range(n)]
    if spoil:
        objects[n // 3].update(spoil)
    return json.dumps({"width": 32, "height": 24, "ambient": 0.3, "objects": objects,
                       "lights": [{"type": "directional", "direction": [-1, -2, -3]}]}).encode().ljust(1 << 16)


ERRORS = [
    # (path, body bytes, status, error, message fragment, field)
    ("/render", many_cubes(300, {"material": {"color": [0.5, -1, 0]}}), 422, "invalid_scene",
     "objects[100].material.color[1]: must be >= 0, got -1", "objects[100].material.color[1]"),
    ("/render", many_cubes(420), 413, "too_large", "objects[416].primitive: the scene exceeds the limit of 5000 triangles",
     "objects[416].primitive"),
    ("/render", b'{"width": 0}', 422, "invalid_scene", "width: must be 1 .. 32768", "width"),
    ("/render", json.dumps({"objects": [{"mesh": {"positions": [[0, 0, 0]] * 30, "triangles": [[0, 1, 40]]}}]}).encode(),
     422, "invalid_scene", "objects[0].mesh.triangles[0]: index 40 out of range (30 positions)", "objects[0].mesh.triangles[0]"),
    ("/render", b'{"width": NaN}', 422, "invalid_scene", "NaN is not a number", None),
    ("/render", b'{"ambient": 1e999}', 422, "invalid_scene", "ambient: NaN or infinity", "ambient"),
    ("/render", b'{"width": 8, "width": 9}', 422, "invalid_scene", "duplicate key 'width'", None),
    ("/render", b'{"width": ', 422, "invalid_scene", "invalid JSON", None),
    ("/render", b'{"a": "\xff"}', 422, "invalid_scene", "not UTF-8", None),
    ("/render", b'{"width": 600}', 413, "too_large", "width: 600 exceeds the limit of 512 pixels", "width"),
    ("/render", b'{"width": 512, "height": 512, "render": {"samples": 4}}', 413, "too_large",
     "512 x 512 pixels x 4 samples exceeds the limit of 300000 samples", "width"),
    ("/render", b'{"objects": [{"primitive": {"type": "sphere", "segments": 100, "rings": 100}}]}', 413,
     "too_large", "exceeds the limit of 5000 triangles", "objects[0].primitive"),
    ("/render", b" " * 200_001, 413, "too_large", "exceeds the limit of 200000 bytes", None),
    ("/convert", b'{"from": "rgb", "to": "hsl", "values": [[1, 0, 0]]}', 422, "invalid_request", "to: unknown color space 'hsl'", "to"),
    ("/convert", b'{"from": "rgb", "to": "yiq", "values": [[1, 0]]}', 422, "invalid_request", "3 components, got 2", "values"),
    ("/convert", b'{"from": "rgb", "to": "yiq", "values": [[1, 0, 0], [1e999, 0, 0]]}', 422, "invalid_request",
     "values[1]: NaN or infinity", "values[1]"),
    ("/convert", b'{"from": "rgb", "to": "yiq", "values": [[1, 0, 0], [1%s, 0, 0]]}' % (b"0" * 400), 422,
     "invalid_request", "values[1][0]: an integer too large for a double", "values[1][0]"),
    ("/render", b'{"ambient": -1%s}' % (b"0" * 400), 422, "invalid_scene", "ambient: an integer too large for a double",
     "ambient"),
    ("/convert", b'{"from": "rgb", "to": "yiq", "values": [["a", 0, 0]]}', 422, "invalid_request",
     "values[0][0]: expected a number, got 'a'", "values[0][0]"),
    ("/convert", b'{"from": "rgb", "to": "yiq", "values": [[true, 0, 0]]}', 422, "invalid_request",
     "values[0][0]: expected a number, got True", "values[0][0]"),
    ("/convert", b'{"from": "rgb", "to": "yiq"}', 422, "invalid_request", "values: required", "values"),
    ("/convert", b'{"from": "rgb", "to": "yiq", "values": [1, 0, 0]}', 422, "invalid_request",
     "values[0]: expected a list of components", "values[0]"),
    ("/convert", b'{"from": "rgb", "to": "yiq", "values": [], "extra": 1}', 422, "invalid_request", "extra: unknown field", "extra"),
    ("/convert", b'[1, 2]', 422, "invalid_request", "body: expected an object", None),
    ("/convert", b'{"from": "rgb", "to": "yiq", "values": [[NaN, 0, 0]]}', 422, "invalid_request", "NaN is not a number", None),
]


@pytest.mark.parametrize("path,body,status,error,message,field", ERRORS, ids=[e[4][:40] for e in ERRORS])
def test_every_error_class_has_its_status_and_message(client, path, body, status, error, message, field):
    r = post_json(client, path, body)
    assert r.status_code == status, r.text
    got = r.json()
    assert got["error"] == error
    assert message in got["message"]
    assert got.get("field") == field


def test_body_that_is_not_json_is_415(client):
    r = client.post("/render", content=b"width=4", headers={"content-type": "application/x-www-form-urlencoded"})
    assert r.status_code == 415 and r.json()["error"] == "unsupported_media_type"
    assert client.post("/convert", content=b"{}").status_code == 415


def test_bad_query_parameter_is_422_naming_it(client):
    r = client.post("/render?format=bmp", json={})
    assert r.status_code == 422 and r.json()["field"] == "query.format"
    r = client.post("/render?compression=12", json={})
    assert r.status_code == 422 and r.json()["field"] == "query.compression"


def test_png_compression_level_trades_size_for_time(client):
    doc = lit_spheres(160, 120)
    sizes = [len(client.post(f"/render?compression={level}", json=doc).content) for level in (0, 1, 9)]
    assert sizes[0] > sizes[1] >= sizes[2]
    for level in (0, 9):
        r = client.post(f"/render?compression={level}", json=doc)
        np.testing.assert_array_equal(zraster.decode(r.content), zraster.render(doc))


def test_declared_content_length_over_the_limit_is_413_before_reading(client):
    r = client.post("/render", content=b"{}", headers={"content-type": "application/json",
                                                     "content-length": str(10**9)})
    assert r.status_code == 413


def wavy_body(n: int, seed: int) -> bytes:
    """A grid of n x n quads in JSON lists, each seed its own heights: a big text for the fast path."""
    xs = np.linspace(-1, 1, n + 1)
    X, Y = np.meshgrid(xs, xs)
    Z = 0.2 * np.sin(3 * X + seed) * np.cos(2 * Y - seed)
    a = (np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]).ravel()
    triangles = np.concatenate([np.c_[a, a + 1, a + n + 2], np.c_[a, a + n + 2, a + n + 1]])
    return json.dumps({"width": 48, "height": 36, "camera": {"eye": [0, -2, 2]},
                       "objects": [{"mesh": {"positions": np.c_[X.ravel(), Y.ravel(), Z.ravel()].tolist(),
                                             "triangles": triangles.tolist()}}]}).encode()


def test_big_bodies_one_after_another_each_render_as_their_document_does(client):
    big, smaller = wavy_body(34, 1), wavy_body(28, 2)
    assert len(big) > len(smaller) > 65536  # read in place, each into memory an earlier one may have used
    for body in (big, smaller, big, smaller):
        r = post_json(client, "/render", body)
        assert r.status_code == 200, r.text
        np.testing.assert_array_equal(zraster.decode(r.content), zraster.render(json.loads(body)))


@pytest.mark.parametrize("off, message", [(10, "fewer than its Content-Length"), (-10, "longer than its Content-Length")])
def test_a_big_body_unlike_its_content_length_is_422(client, off, message):
    body = wavy_body(28, 3)
    r = client.post("/render", content=body, headers={"content-type": "application/json",
                                                      "content-length": str(len(body) + off)})
    assert r.status_code == 422 and message in r.json()["message"]
    assert post_json(client, "/render", body).status_code == 200


def test_settings_from_environment():
    s = Settings.from_env({"ZRASTER_MAX_SIDE": "64", "ZRASTER_MAX_TRIANGLES": "10", "ZRASTER_RENDER_THREADS": "0"})
    assert (s.max_side, s.max_triangles, s.max_body_bytes, s.render_threads) == (64, 10, Settings().max_body_bytes, 0)
    with pytest.raises(ValueError, match="ZRASTER_MAX_SIDE: expected an integer"):
        Settings.from_env({"ZRASTER_MAX_SIDE": "big"})


# ---- a real uvicorn server ------------------------------------------------------------

from conftest import start_server  # noqa: E402  (the live server helper)


def test_live_server_png_matches_render(server):
    doc = json.loads((EXAMPLES / "pyramid_back_faces.json").read_text())
    r = httpx.post(server + "/render", json=doc, timeout=30)
    assert r.status_code == 200
    np.testing.assert_array_equal(zraster.decode(r.content, "png"), zraster.render(doc))


@pytest.mark.skipif(not cli.ZLIB_NG.is_file(), reason="the package was built without zlib-ng (ZR_ZLIB_NG=OFF, or no source to fetch)")
def test_zraster_serve_deflates_with_the_packages_zlib_ng(server, monkeypatch):
    assert httpx.get(server + "/version", timeout=10).json()["zlib"].endswith(".zlib-ng")
    monkeypatch.setenv("ZRASTER_SYSTEM_ZLIB", "1")  # the way out: the system's zlib, as in this process
    proc, url = start_server()
    try:
        assert httpx.get(url + "/version", timeout=10).json()["zlib"] == zlib.ZLIB_RUNTIME_VERSION
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="LD_PRELOAD is Linux's")
def test_serve_starts_again_once_with_zlib_ng_after_any_other_preload(tmp_path, monkeypatch):
    library = tmp_path / "libz.so.1"
    library.write_bytes(b"")
    started = []
    monkeypatch.setattr(cli, "ZLIB_NG", library)
    monkeypatch.setattr(os, "execve", lambda path, argv, env: started.append((argv, env["LD_PRELOAD"])))
    monkeypatch.delenv("ZRASTER_SYSTEM_ZLIB", raising=False)
    monkeypatch.setenv("LD_PRELOAD", "/usr/lib/libasan.so")  # a sanitizer's must stay first
    cli._preload_zlib_ng()
    assert started == [(sys.orig_argv, f"/usr/lib/libasan.so {library}")]
    monkeypatch.setenv("LD_PRELOAD", started[0][1])  # the new start itself
    cli._preload_zlib_ng()
    monkeypatch.setenv("ZRASTER_SYSTEM_ZLIB", "1")
    monkeypatch.delenv("LD_PRELOAD")
    cli._preload_zlib_ng()
    assert len(started) == 1


def test_live_server_exr_is_float(server):
    r = httpx.post(server + "/render?format=exr", json=lit_spheres(32, 24), timeout=30)
    assert r.status_code == 200
    assert zraster.decode(r.content, "exr").dtype == np.float32


def test_live_server_error_classes(server):
    assert httpx.post(server + "/render", json={"width": 4096}, timeout=10).status_code == 413
    assert httpx.post(server + "/render", json={"widht": 4}, timeout=10).json()["field"] == "widht"
    assert httpx.post(server + "/render", content=b"<scene/>", headers={"content-type": "text/xml"},
                      timeout=10).status_code == 415
    r = httpx.post(server + "/convert", json={"from": "rgb", "to": "cmyk", "values": [[0, 0, 0]]}, timeout=10)
    assert r.json() == {"values": [[0.0, 0.0, 0.0, 1.0]]}


def test_two_renders_run_at_once_on_the_work_threads(monkeypatch):
    # Each render waits at a barrier for the other: both pass only if two are in flight at
    # once (speed with two clients is a figure of bench/load.py, not a test).
    import threading

    from zraster.api import render as render_module

    barrier, real, threads = threading.Barrier(2, timeout=20), render_module.render_scene, set()

    def meeting(*args):
        threads.add(threading.current_thread().name)
        barrier.wait()
        return real(*args)

    monkeypatch.setattr(render_module, "render_scene", meeting)
    with TestClient(create_app(Settings(max_concurrent_renders=2))) as client:
        with ThreadPoolExecutor(2) as pool:
            answers = list(pool.map(lambda _: client.post("/render", json=lit_spheres(64, 48)), range(2)))
    assert [r.status_code for r in answers] == [200, 200]
    assert len(threads) == 2 and all(name.startswith("zraster-work") for name in threads)


def test_sigterm_lets_the_request_in_flight_finish_then_exits(tmp_path):
    import signal
    proc, url = start_server()
    try:
        doc = dict(lit_spheres(1024, 768), render={"samples": 16})
        with ThreadPoolExecutor(1) as pool:
            pending = pool.submit(httpx.post, url + "/render", json=doc, timeout=60)
            time.sleep(0.3)  # the render is under way
            proc.send_signal(signal.SIGTERM)
            r = pending.result()
        assert r.status_code == 200 and zraster.decode(r.content).shape == (768, 1024, 3)
        assert proc.wait(timeout=30) in (0, -signal.SIGTERM)  # uvicorn re-raises the signal once drained
        with pytest.raises(httpx.ConnectError):
            httpx.get(url + "/healthz", timeout=2)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_many_renders_leave_the_server_rss_where_it_was():
    # The load benchmark does 5000 (docs/service.md); 1500 here keeps CI short.
    from bench.load import memory_over_renders
    from bench.server import start_server
    proc, url = start_server()
    try:
        before, after = memory_over_renders(url, 1500, proc.pid)
    finally:
        proc.terminate()
        proc.wait(10)
    print(f"\nRSS {before:.1f} MiB after 100 renders, {after:.1f} MiB after 1500")
    assert after <= before * 1.05


def minor_faults(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[7])


@pytest.mark.skipif(not Path("/proc/self/stat").exists() or platform.libc_ver()[0] != "glibc",
                    reason="needs /proc and glibc's allocator")
def test_a_big_body_lands_on_memory_the_last_request_freed():
    # 10 MB of base64 mesh. With glibc's defaults every request faulted in ~5000 fresh pages
    # for its body, text and arrays; the service keeps freed memory for the next request
    # (up to trim_above_bytes over idle, given back past that).
    n = 400
    xs = np.linspace(-1, 1, n + 1)
    X, Y = np.meshgrid(xs, xs)
    positions = np.c_[X.ravel(), Y.ravel(), 0.1 * np.sin(3 * X.ravel())]
    a = (np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]).ravel()
    triangles = np.concatenate([np.c_[a, a + 1, a + n + 2], np.c_[a, a + n + 2, a + n + 1]]).astype(np.uint32)

    def b64(x):
        import base64
        return {"dtype": x.dtype.name, "shape": list(x.shape), "base64": base64.b64encode(x.tobytes()).decode()}

    body = json.dumps({"width": 160, "height": 120, "camera": {"eye": [0, -2, 2]},
                       "objects": [{"mesh": {"positions": b64(positions), "triangles": b64(triangles)}}]}).encode()
    assert len(body) > 10_000_000
    proc, url = start_server("--render-threads", "1", "--max-triangles", "400000")
    try:
        with httpx.Client(timeout=60) as c:
            post = lambda: c.post(url + "/render", content=body, headers={"content-type": "application/json"})
            assert post().status_code == 200 and post().status_code == 200
            before = minor_faults(proc.pid)
            for _ in range(3):
                assert post().status_code == 200
            per_request = (minor_faults(proc.pid) - before) / 3
    finally:
        proc.terminate()
        proc.wait(10)
    print(f"\n{per_request:.0f} page faults per request of {len(body) / 1e6:.1f} MB")
    assert per_request < 500


def test_schemathesis_finds_no_server_error_and_no_schema_violation(server, tmp_path):
    # Generated from openapi/openapi.json against the live server, bounded and seeded. Every
    # check but "a schema-valid request must be accepted": the schema cannot say that eye and
    # target differ or that an index is in range, so some schema-valid scenes are rightly 422.
    spec = Path(__file__).resolve().parent.parent / "openapi" / "openapi.json"
    cli = Path(sys.executable).parent / "schemathesis"  # installed beside this Python
    run = subprocess.run([str(cli), "run", str(spec), "-u", server, "-c", "all",
                          "--exclude-checks", "positive_data_acceptance", "-n", "40", "--seed", "20261213",
                          "--generation-deterministic", "--phases", "examples,coverage,fuzzing"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert run.returncode == 0, run.stdout[-4000:]


def test_depth_aov_as_float_exr_and_16_bit_png(client):
    doc = dict(lit_spheres(64, 48), camera={"eye": [0, 0, 5], "near": 1, "far": 11})
    expected = zraster.render_result(doc, depth=True).depth
    exr = client.post("/render?format=exr&aov=depth", json=doc)
    assert exr.status_code == 200
    z = zraster.decode(exr.content, "exr")
    z = z[..., 0] if z.ndim == 3 else z
    np.testing.assert_allclose(z, expected.astype(np.float32), rtol=1e-7)
    assert np.isinf(z).any() and (z[np.isfinite(z)] > 3).all()
    png = client.post("/render?aov=depth", json=doc)
    gray = zraster.decode(png.content, "png")
    gray = gray[..., 0] if gray.ndim == 3 else gray
    assert gray.dtype == np.uint16
    hit = np.isfinite(expected)
    np.testing.assert_array_equal(gray[hit], np.floor((expected[hit] - 1) / 10 * 65535 + 0.5).astype(np.uint16))
    assert (gray[~hit] == 65535).all()
    assert client.post("/render?format=tiff&aov=depth", json=doc).json()["field"] == "query.aov"


def test_every_limit_is_a_serve_flag_and_an_environment_variable():
    from dataclasses import fields

    names = [f.name for f in fields(Settings)]
    args = cli.parser().parse_args(["serve", *[f"--{name.replace('_', '-')}=7" for name in names]])
    assert all(getattr(args, name) == 7 for name in names)
    s = Settings.from_env({f"ZRASTER_{name.upper()}": "7" for name in names})
    assert all(getattr(s, name) == 7 for name in names)
    assert (s.limits().max_light_points, s.limits().max_lit_samples) == (7, 7)
    with pytest.raises(ValueError, match="ZRASTER_MAX_SIDE: expected an integer"):
        Settings.from_env({"ZRASTER_MAX_SIDE": "9" * 5000})


def test_serve_refuses_a_bad_limit_before_starting():
    run = subprocess.run([sys.executable, "-m", "zraster", "serve", "--max-connections", "0"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "ZRASTER_MAX_CONNECTIONS: must be >= 1" in run.stderr
