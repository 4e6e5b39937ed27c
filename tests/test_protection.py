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
    with pytest.raises(zraster.RenderCancelled):
        zraster.render(HEAVY, cancel=cancel)


def test_cancel_from_another_thread_stops_a_running_render():
    # Set once the first rows are final: the render stops before its last band.
    scene, cancel, given = zraster.load(HEAVY), zraster.Cancel(), []

    def rows(block):
        given.append(len(block))
        cancel.set()

    with pytest.raises(zraster.RenderCancelled):
        zraster.render_result(scene, cancel=cancel, on_rows=rows)
    assert 0 < sum(given) < HEAVY["height"]
    # A Cancel that is never set changes nothing.
    np.testing.assert_array_equal(zraster.render(scene, cancel=zraster.Cancel()), zraster.render(scene))


# One band of 16 rows lit by 65536 points: seconds of shading inside a single band, where a
# cancel was once noticed only before the band began.
ONE_BAND_MANY_LIGHTS = {"width": 400, "height": 16, "camera": {"eye": [0, 0, 3]},
                        "lights": [{"type": "area", "position": [0, 2, 3], "u": [1, 0, 0], "v": [0, 0, 1],
                                    "samples": [256, 256]}],
                        "objects": [{"primitive": {"type": "plane", "size": 20}, "transform": {"rotate_deg": [90, 0, 0]},
                                     "material": {"ks": 0.5}}],
                        "render": {"samples": 16}}


def test_a_cancel_stops_shading_inside_a_band():
    scene, cancel = zraster.load(ONE_BAND_MANY_LIGHTS), zraster.Cancel()
    timer = threading.Timer(0.2, cancel.set)
    timer.start()
    try:
        with pytest.raises(zraster.RenderCancelled):
            zraster.render_result(scene, cancel=cancel)  # ~1e10 lit samples: far longer than 0.2 s uncancelled
    finally:
        timer.cancel()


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


def test_a_set_cancel_stops_reading_a_scene():
    cancel = zraster.Cancel()
    cancel.set()
    with pytest.raises(zraster.RenderCancelled, match="reading the scene"):
        zraster.load(json.dumps(MANY_SMALL).encode(), cancel=cancel)


def test_service_time_budget_covers_reading_the_scene():
    body, json_type = json.dumps(MANY_SMALL), {"content-type": "application/json"}
    with TestClient(create_app(Settings(render_timeout_ms=1, max_concurrent_renders=1))) as client:
        r = client.post("/render", content=body, headers=json_type)
        assert r.status_code == 504 and r.json()["error"] == "render_timeout"
        assert "1 ms" in r.json()["message"] and "reading" in r.json()["message"]
    with TestClient(create_app(Settings(max_concurrent_renders=1))) as client:
        assert client.post("/render", json={"width": 8, "height": 8}).status_code == 200  # the slot came back


def test_service_time_budget_is_a_504_and_the_slot_comes_back():
    with TestClient(create_app(Settings(render_timeout_ms=1, max_concurrent_renders=1))) as client:
        r = client.post("/render", json=HEAVY)
        assert r.status_code == 504
        assert r.json()["error"] == "render_timeout" and "1 ms" in r.json()["message"]
        work = client.app.state.work
        deadline = time.monotonic() + 30  # a hang guard only: the stopped render ends within a band
        while work.running and time.monotonic() < deadline:
            time.sleep(0.01)
        assert work.running == 0


def test_convert_has_the_time_budget_too():
    colors = {"from": "rgb", "to": "lab", "values": [[0.25, 0.5, 0.75]] * 20_000}  # far more than 1 ms of parsing
    with TestClient(create_app(Settings(render_timeout_ms=1))) as client:
        r = client.post("/convert", json=colors)
        assert r.status_code == 504 and "converting the colors" in r.json()["message"]
    with TestClient(create_app(Settings())) as client:
        assert client.post("/convert", json=colors).status_code == 200


def test_work_that_ends_past_the_budget_is_a_504_not_a_late_200(monkeypatch):
    from zraster.api import render as render_module

    monkeypatch.setattr(render_module, "render_scene", lambda *args: time.sleep(0.2) or (b"", {}))
    with TestClient(create_app(Settings(render_timeout_ms=50))) as client:  # ends within the grace, yet late
        assert client.post("/render", json={"width": 8, "height": 8}).status_code == 504


def test_the_budget_answers_504_even_when_the_work_cannot_be_stopped(monkeypatch):
    # Work that never looks at its Cancel (a parser that cannot be interrupted) still gets
    # its 504 once the budget and the grace have passed; its slot is held until it ends.
    from zraster.api import render as render_module

    release = threading.Event()
    monkeypatch.setattr(render_module, "render_scene", lambda *args: release.wait(30) and (b"", {}))
    with TestClient(create_app(Settings(render_timeout_ms=50, max_concurrent_renders=1, queue_wait_ms=0))) as client:
        r = client.post("/render", json={"width": 8, "height": 8})
        assert r.status_code == 504
        assert client.post("/render", json={"width": 8, "height": 8}).status_code == 503  # still at work
        release.set()
        deadline = time.monotonic() + 30  # a hang guard only
        while client.app.state.work.running and time.monotonic() < deadline:
            time.sleep(0.01)
        monkeypatch.undo()
        assert client.post("/render", json={"width": 8, "height": 8}).status_code == 200


def test_service_render_slots_answer_503_with_retry_after_when_full(monkeypatch):
    from zraster.api import render as render_module

    entered, release = threading.Event(), threading.Event()
    real = render_module.render_scene

    def held(*args):  # keeps the one slot taken until the test lets go
        entered.set()
        release.wait(10)
        return real(*args)

    monkeypatch.setattr(render_module, "render_scene", held)
    with TestClient(create_app(Settings(max_concurrent_renders=1, queue_wait_ms=0))) as client:
        with ThreadPoolExecutor(1) as pool:
            first = pool.submit(client.post, "/render", json={"width": 8, "height": 8})
            assert entered.wait(10)
            second = client.post("/render", json={"width": 8, "height": 8})
            converting = client.post("/convert", json={"from": "rgb", "to": "yiq", "values": [[1, 0, 0]]})
            health = client.get("/healthz")
            release.set()
            assert first.result().status_code == 200
        assert second.status_code == 503 and converting.status_code == 503  # /convert takes a slot too
        assert second.headers["retry-after"] == "1" and second.json()["error"] == "busy"
        assert health.status_code == 200  # never behind the work
        assert client.post("/render", json={"width": 8, "height": 8}).status_code == 200  # the slot came back


def test_requests_queued_for_a_slot_hold_no_thread(monkeypatch):
    # 40 renders wait for the one slot while /healthz and /version answer: waiting is on the
    # event loop, so neither the work threads nor the threadpool are taken by the queue.
    from zraster.api import render as render_module

    entered, release = threading.Event(), threading.Event()
    real = render_module.render_scene

    def held(*args):
        entered.set()
        release.wait(30)
        return real(*args)

    monkeypatch.setattr(render_module, "render_scene", held)
    with TestClient(create_app(Settings(max_concurrent_renders=1, queue_wait_ms=60_000))) as client:
        with ThreadPoolExecutor(41) as pool:
            queued = [pool.submit(client.post, "/render", json={"width": 8, "height": 8}) for _ in range(40)]
            assert entered.wait(10)
            time.sleep(0.2)  # the others are waiting for the slot now
            work = client.app.state.work
            assert work.running == 1
            assert client.get("/healthz").status_code == 200 and client.get("/version").status_code == 200
            release.set()
            assert [f.result().status_code for f in queued] == [200] * 40


def test_a_client_that_disconnects_mid_render_leaves_no_work_running():
    # A real server in this process, so that the test reads its work counter: the render
    # would take minutes; the client leaves after 0.3 s and the work must end.
    import asyncio

    import httpx
    import uvicorn

    from zraster.api.connections import GuardedHttpTools

    slow = dict(ONE_BAND_MANY_LIGHTS, height=256, lights=[dict(ONE_BAND_MANY_LIGHTS["lights"][0], samples=[1024, 1024])])
    app = create_app(Settings(max_light_points=1 << 21, max_lit_samples=10**13))
    config = uvicorn.Config(app, host="127.0.0.1", port=0, http=GuardedHttpTools, log_level="warning")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=lambda: asyncio.run(server.serve()), daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 30
        while not server.started and time.monotonic() < deadline:
            time.sleep(0.05)
        port = server.servers[0].sockets[0].getsockname()[1]
        with pytest.raises(httpx.ReadTimeout):
            httpx.post(f"http://127.0.0.1:{port}/render", json=slow, timeout=0.3)
        work = app.state.work
        deadline = time.monotonic() + 30  # a hang guard only: the uncancelled render takes minutes
        while work.running and time.monotonic() < deadline:
            time.sleep(0.02)
        assert work.running == 0
    finally:
        server.should_exit = True
        thread.join(30)
