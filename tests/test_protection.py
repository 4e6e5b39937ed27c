"""Renders can be stopped: a Cancel from any thread, the service's time budget, its render slots."""

from __future__ import annotations

import json
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import trimesh
from fastapi.testclient import TestClient

import zraster

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # bench/ for the load helpers
from zraster.app import Settings, create_app

HEAVY = {"width": 1024, "height": 768, "ambient": 0.2, "lights": [{"type": "point", "position": [2, 3, 4]}],
         "objects": [{"primitive": {"type": "sphere", "segments": 64, "rings": 32}, "material": {"ks": 0.5}},
                     {"primitive": {"type": "cube"}, "transform": {"translate": [0, 0, -1]}}],
         "render": {"samples": 16}}


def test_a_set_cancel_stops_the_render_at_once():
    cancel = zraster.Cancel()
    cancel.set()
    start = time.perf_counter()
    with pytest.raises(zraster.RenderCancelled):
        zraster.render(HEAVY, cancel=cancel)
    assert time.perf_counter() - start < 1.0


def test_cancel_from_another_thread_stops_a_running_render():
    scene = zraster.load(HEAVY)
    start = time.perf_counter()
    full = zraster.render_result(scene)
    full_time = time.perf_counter() - start
    cancel = zraster.Cancel()
    threading.Timer(full_time / 10, cancel.set).start()
    start = time.perf_counter()
    with pytest.raises(zraster.RenderCancelled):
        zraster.render(scene, cancel=cancel)
    stopped = time.perf_counter() - start
    print(f"\nfull render {full_time:.3f} s, cancelled after {stopped:.3f} s")
    assert stopped < full_time * 0.8
    # A Cancel that is never set changes nothing.
    np.testing.assert_array_equal(zraster.render(scene, cancel=zraster.Cancel()), full.image)


# A scene that takes long to read, not to render: many objects of one triangle each.
MANY_SMALL = {"width": 32, "height": 32,
              "objects": [{"mesh": {"positions": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "triangles": [[0, 1, 2]]}}] * 30_000}


def test_a_cancel_stops_reading_a_scene_of_many_objects():
    # The first object's mesh file sets the Cancel as it is read: the reader stops within
    # the next thousand objects, long before the 30,000th.
    cancel = zraster.Cancel()
    read = []

    class Files(dict):
        def __getitem__(self, name):
            read.append(name)
            cancel.set()
            return trimesh.creation.box().export(file_type="obj").encode()

    doc = dict(MANY_SMALL, objects=[{"mesh": {"file": "box.obj"}}] + MANY_SMALL["objects"])
    assert len(zraster.load(dict(doc, objects=doc["objects"][1:])).objects) == 30_000
    with pytest.raises(zraster.RenderCancelled, match="reading the scene"):
        zraster.load(doc, files=Files(), cancel=cancel)
    assert read == ["box.obj"]


def test_service_time_budget_covers_reading_the_scene():
    body, json_type = json.dumps(MANY_SMALL), {"content-type": "application/json"}
    with TestClient(create_app(Settings())) as client:
        start = time.perf_counter()
        assert client.post("/render", content=body, headers=json_type).status_code == 200
        full = time.perf_counter() - start
    budget_ms = max(1, int(full * 100))  # a tenth of the whole request
    with TestClient(create_app(Settings(render_timeout_ms=budget_ms, max_concurrent_renders=1))) as client:
        start = time.perf_counter()
        r = client.post("/render", content=body, headers=json_type)
        stopped = time.perf_counter() - start
        assert r.status_code == 504 and r.json()["error"] == "render_timeout"
        assert f"{budget_ms} ms" in r.json()["message"] and "reading" in r.json()["message"]
        assert stopped < full * 0.7
        assert client.post("/render", json={"width": 8, "height": 8}).status_code == 200  # the slot came back


def test_service_time_budget_is_a_504():
    with TestClient(create_app(Settings(render_timeout_ms=1))) as client:
        r = client.post("/render", json=HEAVY)
        assert r.status_code == 504
        assert r.json()["error"] == "render_timeout" and "1 ms" in r.json()["message"]
        # The slot was given back: the next small render succeeds.
    with TestClient(create_app(Settings(render_timeout_ms=60_000, max_concurrent_renders=1))) as client:
        assert client.post("/render", json={"width": 8, "height": 8}).status_code == 200


def test_service_render_slots_answer_503_with_retry_after_when_full(monkeypatch):
    import zraster.app as app_module

    entered, release = threading.Event(), threading.Event()
    real = app_module.render_result

    def held(*args, **kwargs):  # keeps the one slot taken until the test lets go
        entered.set()
        release.wait(10)
        return real(*args, **kwargs)

    monkeypatch.setattr(app_module, "render_result", held)
    with TestClient(create_app(Settings(max_concurrent_renders=1, queue_wait_ms=0))) as client:
        with ThreadPoolExecutor(1) as pool:
            first = pool.submit(client.post, "/render", json={"width": 8, "height": 8})
            assert entered.wait(10)
            second = client.post("/render", json={"width": 8, "height": 8})
            release.set()
            assert first.result().status_code == 200
        assert second.status_code == 503
        assert second.headers["retry-after"] == "1" and second.json()["error"] == "busy"
        assert client.post("/render", json={"width": 8, "height": 8}).status_code == 200  # the slot came back


def test_a_client_that_disconnects_mid_render_leaves_no_work_running():
    import httpx
    from bench.load import cpu_seconds
    from bench.server import start_server

    slow = {"width": 1024, "height": 1024, "render": {"samples": 16},
            "lights": [{"type": "point", "position": [i % 5 - 2, i // 5 - 2, 4], "intensity": 0.05} for i in range(25)],
            "objects": [{"primitive": {"type": "sphere", "segments": 64, "rings": 32}, "material": {"ks": 0.5}},
                        {"primitive": {"type": "cube", "size": 3}, "transform": {"translate": [0, 0, -2]}}]}
    proc, url = start_server()
    try:
        with httpx.Client(timeout=60) as c:  # how long the whole render takes here
            start = time.perf_counter()
            assert c.post(url + "/render", json=slow).status_code == 200
            full = time.perf_counter() - start
        with pytest.raises(httpx.ReadTimeout):
            httpx.post(url + "/render", json=slow, timeout=min(0.3, full / 4))
        time.sleep(0.3)  # the server notices within ~0.1 s and the core within a band
        cpu = cpu_seconds(proc.pid)
        time.sleep(max(0.5, full / 2))
        busy = cpu_seconds(proc.pid) - cpu
        print(f"\nfull render {full:.2f} s; CPU after the client left: {busy:.2f} s")
        assert busy < 0.2 * max(0.5, full / 2) * 2  # near idle, not rendering on both cores
    finally:
        proc.terminate()
        proc.wait(10)
