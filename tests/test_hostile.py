"""Hostile input over real HTTP: every answer is a clear 4xx, never a 500, a hang or a crash."""

from __future__ import annotations

import json
import socket
import threading
import time

import httpx
import pytest

from conftest import start_server


@pytest.fixture(scope="module")
def small_server():
    proc, url = start_server("--max-body-bytes", "2000000", "--max-triangles", "20000")
    yield int(url.rsplit(":", 1)[1]), url
    proc.terminate()
    proc.wait(10)
    assert proc.returncode in (0, -15)  # it never crashed


def post(url, body: bytes, path="/render"):
    return httpx.post(url + path, content=body, headers={"content-type": "application/json"}, timeout=30)


@pytest.mark.parametrize("body,status,fragment", [
    (b"[" * 100_000 + b"]" * 100_000, 422, "scene: expected an object, got a list"),
    (b'{"camera": {"eye": ' + b"[" * 100_000 + b"]" * 100_000 + b"}}", 422, "camera.eye: expected 3 numbers, got 1"),
    (b'{"objects": [{"mesh": {"positions": [[0,0,0]], "triangles": []}, "mesh": {}}]}', 422, "duplicate key 'mesh'"),
    (b'{"ambient": 1e400}', 422, "ambient: NaN or infinity"),
    (b'{"objects": [{"mesh": {"positions": [[0,0,0],[1,0,0],[0,1,0]], "triangles": [[0, 1, 4294967298]]}}]}',
     422, "index 4294967298 out of range (3 positions)"),
    (b'{"objects": [{"mesh": {"positions": [[0,0,0]], "triangles": [[0, 0, 99999999999999999999999]]}}]}',
     422, "triangles[0]: index 99999999999999999999999 out of range (1 positions)"),
    (b'{"width": "\xc3\x28"}', 422, "not UTF-8"),
    (b'{"width": 512, "height": 512, "camera": {"eye": [1e308, 1e308, 1e308]}}', 200, ""),
])
def test_hostile_bodies_get_clear_answers(small_server, body, status, fragment):
    r = post(small_server[1], body)
    assert r.status_code == status, r.text[:300]
    if fragment:
        assert fragment in r.json()["message"]


def test_a_scene_just_under_the_body_limit_with_too_many_triangles_is_413(small_server):
    n = 160_000  # ~1.9 MB of JSON, 8x the triangle limit
    body = json.dumps({"objects": [{"mesh": {"positions": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                                             "triangles": [[0, 1, 2]] * n}}]}, separators=(",", ":")).encode()
    assert len(body) < 2_000_000
    r = post(small_server[1], body)
    assert r.status_code == 413 and "20000 triangles" in r.json()["message"]


def test_a_huge_content_length_with_a_short_body_is_refused_at_once(small_server):
    port, url = small_server
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(b"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                  b"Content-Length: 1000000000\r\n\r\n{}")
        start = time.monotonic()
        reply = s.recv(4096)
    assert reply.startswith(b"HTTP/1.1 413") and time.monotonic() - start < 5


def test_a_client_gone_before_its_body_ended_leaves_no_traceback(tmp_path):
    log_path = tmp_path / "server.log"
    with open(log_path, "wb") as log:
        proc, url = start_server("--max-body-bytes", "2000000", log=log)
        try:
            port = int(url.rsplit(":", 1)[1])
            for declared in (1000, 500_000):  # joined, and read into a kept mapping
                with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
                    s.sendall(b"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                              + f"Content-Length: {declared}\r\n\r\n".encode() + b'{"width": 8,' + b" " * 300)
                    s.shutdown(socket.SHUT_WR)  # gone: the rest never comes
                    assert s.recv(4096) == b""  # nobody to answer
            assert post(url, b'{"width": 8, "height": 8}').status_code == 200
        finally:
            proc.terminate()
            proc.wait(10)
    assert proc.returncode in (0, -15)
    assert "Traceback" not in log_path.read_text(), log_path.read_text()


def test_a_slow_client_does_not_stall_the_others(small_server):
    port, url = small_server
    body = b'{"width": 16, "height": 16}'
    done = {}

    def trickle():
        with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
            s.sendall(b"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                      + f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode())
            for byte in body:  # one byte every 50 ms
                s.sendall(bytes([byte]))
                time.sleep(0.05)
            done["slow"] = s.recv(64)

    t = threading.Thread(target=trickle)
    t.start()
    time.sleep(0.2)
    start = time.monotonic()
    for _ in range(5):
        assert post(url, b'{"width": 8, "height": 8}').status_code == 200
    assert time.monotonic() - start < 5  # served while the slow body still trickles in
    t.join(30)
    assert done["slow"].startswith(b"HTTP/1.1 200")
