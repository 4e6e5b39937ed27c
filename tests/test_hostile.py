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
        reply = s.recv(4096)  # before the body: a server that waited for it would time out here
    assert reply.startswith(b"HTTP/1.1 413")


def test_a_client_gone_before_its_body_ended_leaves_no_traceback(tmp_path):
    log_path = tmp_path / "server.log"
    with open(log_path, "wb") as log:
        proc, url = start_server("--max-body-bytes", "2000000", log=log)
        try:
            port = int(url.rsplit(":", 1)[1])
            for declared in (1000, 500_000):  # a small body and a big one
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
    done, begun, others_served = {}, threading.Event(), threading.Event()

    def trickle():
        with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
            s.sendall(b"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                      + f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode())
            s.sendall(body[:5])
            begun.set()
            others_served.wait(30)  # the rest only once the others were answered (30 s: a hang guard)
            s.sendall(body[5:])
            done["slow"] = s.recv(64)

    t = threading.Thread(target=trickle)
    t.start()
    assert begun.wait(30)
    for _ in range(5):  # served while the slow body is still unfinished
        assert post(url, b'{"width": 8, "height": 8}').status_code == 200
    assert "slow" not in done
    others_served.set()
    t.join(30)
    assert done["slow"].startswith(b"HTTP/1.1 200")


# ---- huge integers: Python's int-digit limit is a 422 wherever they come, never a 500 ----

BIG = "9" * 5000


@pytest.mark.parametrize("path,body", [
    ("/render", f'{{"width": {BIG}}}'),
    ("/render", f'{{"width": 8, "height": 8, "render": {{"samples": {BIG}}}}}'),
    ("/render", f'{{"lights": [{{"type": "point", "intensity": {BIG}}}]}}'),
    ("/render", f'{{"lights": [{{"type": "area", "samples": [{BIG}, 2]}}]}}'),
    ("/render", f'{{"objects": [{{"primitive": {{"type": "sphere", "segments": {BIG}}}}}]}}'),
    ("/render", f'{{"objects": [{{"mesh": {{"positions": [[0,0,0],[1,0,0],[0,1,0]], "triangles": [[0,1,{BIG}]]}}}}]}}'),
    ("/render", f'{{"camera": {{"eye": [{BIG}, 0, 0]}}}}'),
    ("/convert", f'{{"from": "rgb", "to": "yiq", "values": [[{BIG}, 0, 0]]}}'),
    ("/convert/diagram", f'{{"from": "rgb", "values": [[0, -{BIG}, 0]]}}'),
])
def test_an_integer_of_5000_digits_in_a_body_is_a_422(small_server, path, body):
    r = post(small_server[1], body.encode(), path)
    assert r.status_code == 422, r.text[:300]


def test_an_integer_of_5000_digits_elsewhere_is_a_4xx(small_server):
    url = small_server[1]
    r = httpx.post(url + f"/render?compression={BIG}", json={"width": 8, "height": 8}, timeout=30)
    assert r.status_code == 422 and r.json()["field"] == "query.compression"
    r = httpx.post(url + "/render", files={"scene": (None, f'{{"width": {BIG}}}')}, timeout=30)
    assert r.status_code == 422, r.text[:300]
    port = small_server[0]
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(b"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                  + f"Content-Length: {BIG}\r\n\r\n{{}}".encode())
        assert s.recv(4096).split(b"\r\n", 1)[0] in (b"HTTP/1.1 413 Request Entity Too Large", b"HTTP/1.1 400 Bad Request")


# ---- /convert is bounded before it is parsed ------------------------------------------------

def test_convert_bodies_and_rows_over_their_limits_are_413():
    proc, url = start_server("--max-convert-bytes", "100000", "--max-convert-rows", "1000")
    try:
        rows = json.dumps({"from": "rgb", "to": "yiq", "values": [[0, 0, 0]] * 1001}).encode()
        r = post(url, rows, "/convert")
        assert r.status_code == 413 and r.json()["field"] == "values" and "1001 colors" in r.json()["message"]
        r = post(url, b'{"from": "rgb", "to": "yiq", "values": []' + b" " * 100_000 + b"}", "/convert")
        assert r.status_code == 413 and "100000 bytes" in r.json()["message"]
        assert post(url, json.dumps({"from": "rgb", "to": "yiq", "values": [[1, 0, 0]] * 1000}).encode(),
                    "/convert").status_code == 200
    finally:
        proc.terminate()
        proc.wait(10)


# ---- connections: a limit, and timeouts on headers, bodies and idle keep-alive ---------------

@pytest.fixture(scope="module")
def guarded_server():
    proc, url = start_server("--max-connections", "16", "--header-timeout-ms", "500", "--body-timeout-ms", "1000",
                             "--keepalive-timeout-ms", "500")
    yield int(url.rsplit(":", 1)[1]), url
    proc.terminate()
    proc.wait(10)
    assert proc.returncode in (0, -15)


def read_all(s: socket.socket) -> bytes:
    out = b""
    while chunk := s.recv(65536):
        out += chunk
    return out


def test_headers_that_trickle_in_are_cut_off(guarded_server):
    port, url = guarded_server
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:  # 30 s: a hang guard only
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        try:
            for _ in range(40):  # a header byte every 0.1 s, for longer than the 0.5 s allowed
                s.sendall(b"X")
                time.sleep(0.1)
        except (BrokenPipeError, ConnectionResetError):
            pass
        reply = read_all(s)
    assert reply.startswith(b"HTTP/1.1 408")


def test_a_connection_that_never_speaks_is_closed(guarded_server):
    with socket.create_connection(("127.0.0.1", guarded_server[0]), timeout=30) as s:  # a hang guard only
        assert read_all(s).startswith(b"HTTP/1.1 408")


def test_an_idle_keep_alive_connection_is_closed(guarded_server):
    with socket.create_connection(("127.0.0.1", guarded_server[0]), timeout=30) as s:  # a hang guard only
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        reply = read_all(s)  # ends when the server closes the idle connection
    assert reply.startswith(b"HTTP/1.1 200") and reply.count(b"HTTP/1.1") == 1


def test_a_body_that_trickles_in_past_the_body_timeout_is_408(guarded_server):
    with socket.create_connection(("127.0.0.1", guarded_server[0]), timeout=30) as s:  # a hang guard only
        s.sendall(b"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{")
        reply = b""
        try:
            for _ in range(30):
                s.sendall(b" ")
                time.sleep(0.1)
                s.setblocking(False)
                try:
                    reply += s.recv(4096)
                except BlockingIOError:
                    pass
                s.setblocking(True)
                if reply:
                    break
        except (BrokenPipeError, ConnectionResetError):
            pass
        reply += read_all(s) if not reply else b""
    assert reply.startswith(b"HTTP/1.1 408") and b"body_timeout" in reply


def test_headers_past_64_kib_are_refused(guarded_server):
    with socket.create_connection(("127.0.0.1", guarded_server[0]), timeout=30) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n" + b"X-Pad: " + b"a" * 70_000 + b"\r\n\r\n")
        assert read_all(s).startswith(b"HTTP/1.1 400")


def test_past_the_connection_limit_a_newcomer_closes_the_longest_idle_connection(guarded_server):
    port, url = guarded_server
    idle = [socket.create_connection(("127.0.0.1", port), timeout=30) for _ in range(16)]  # 30 s: hang guards
    try:
        time.sleep(0.1)
        with httpx.Client(timeout=30) as probe:  # a liveness probe gets in
            assert probe.get(url + "/healthz").status_code == 200
        assert read_all(idle[0]) == b""  # the oldest idle one was closed for it
    finally:
        for s in idle:
            s.close()


def test_past_the_connection_limit_with_every_connection_busy_a_newcomer_is_503(guarded_server):
    port, url = guarded_server
    busy = []
    try:
        for _ in range(16):  # each in the middle of a request: headers sent, body still to come
            s = socket.create_connection(("127.0.0.1", port), timeout=30)
            s.sendall(b"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{")
            busy.append(s)
        time.sleep(0.2)
        with socket.create_connection(("127.0.0.1", port), timeout=30) as extra:
            assert read_all(extra).startswith(b"HTTP/1.1 503")
    finally:
        for s in busy:
            s.close()


def test_a_stalled_multipart_upload_spools_nothing_to_disk(tmp_path, monkeypatch):
    spool = tmp_path / "tmp"
    spool.mkdir()
    monkeypatch.setenv("TMPDIR", str(spool))
    proc, url = start_server("--body-timeout-ms", "1500")
    try:
        port = int(url.rsplit(":", 1)[1])
        boundary = "zr-boundary"
        head = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"scene\"\r\n\r\n{{}}\r\n"
                f"--{boundary}\r\nContent-Disposition: form-data; name=\"big.obj\"; filename=\"big.obj\"\r\n\r\n").encode()
        with socket.create_connection(("127.0.0.1", port), timeout=30) as s:  # a hang guard only
            s.sendall(f"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary={boundary}\r\n"
                      f"Content-Length: {len(head) + 20_000_000}\r\n\r\n".encode() + head + b"v 0 0 0\n" * 1_000_000)
            assert list(spool.iterdir()) == []  # 8 MB arrived and nothing was written to disk
            reply = read_all(s)
        assert reply.startswith(b"HTTP/1.1 408")
    finally:
        proc.terminate()
        proc.wait(10)


# ---- memory is given back -------------------------------------------------------------------

def resident_mib(pid: int) -> float:
    import os
    return int(open(f"/proc/{pid}/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def settled_mib(pid: int, idle: float) -> float:
    """Resident memory once the server has given back what it will: it does so a second after
    its last work ends (30 s: a hang guard)."""
    deadline = time.monotonic() + 30
    while resident_mib(pid) - idle >= 100 and time.monotonic() < deadline:
        time.sleep(0.1)
    return resident_mib(pid)


def test_memory_is_given_back_after_big_requests():
    # A million colors leave ~150 MiB of small freed blocks in the work thread's arena, which
    # glibc keeps; past trim_above_bytes over idle, once the server is quiet, they are given
    # back (malloc_trim), with the memory the idle workspaces keep.
    proc, url = start_server("--trim-above-bytes", str(32 << 20), "--max-side", "8192", "--max-convert-rows", "1000000",
                             "--max-convert-bytes", str(64 << 20))
    try:
        assert httpx.post(url + "/convert", json={"from": "rgb", "to": "yiq", "values": [[1, 0, 0]]}).status_code == 200
        assert httpx.post(url + "/render", json={"width": 64, "height": 64}, timeout=60).status_code == 200
        idle = resident_mib(proc.pid)
        colors = json.dumps({"from": "rgb", "to": "hsv", "values": [[0.1234567, 0.7654321, 0.5]] * 1_000_000})
        r = httpx.post(url + "/convert", content=colors, headers={"content-type": "application/json"}, timeout=120)
        assert r.status_code == 200
        after_convert = settled_mib(proc.pid, idle)
        big = {"width": 4000, "height": 4000, "objects": [{"primitive": {"type": "sphere", "segments": 256, "rings": 128}}]}
        assert httpx.post(url + "/render", json=big, params={"format": "exr"}, timeout=120).status_code == 200
        after_render = settled_mib(proc.pid, idle)
    finally:
        proc.terminate()
        proc.wait(10)
    print(f"\nidle {idle:.0f} MiB; after a million colors {after_convert:.0f}, after a 4000x4000 EXR {after_render:.0f}")
    assert after_convert - idle < 100 and after_render - idle < 100


def test_bodies_held_at_once_are_bounded():
    # A stalled upload holds its declared length until its body timeout; the next body past
    # the sum is a 503 at once, a small one still renders.
    proc, url = start_server("--max-bodies-bytes", "1000000", "--body-timeout-ms", "20000")
    try:
        port = int(url.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port), timeout=30) as stalled:
            stalled.sendall(b"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                            b"Content-Length: 900000\r\n\r\n{")
            time.sleep(0.2)
            r = post(url, b'{"width": 8, "height": 8}' + b" " * 200_000)
            assert r.status_code == 503 and r.json()["error"] == "busy" and r.headers["retry-after"] == "1"
            assert post(url, b'{"width": 8, "height": 8}').status_code == 200
        deadline = time.monotonic() + 30  # a hang guard only: the stalled body is given back when it leaves
        while post(url, b'{"width": 8, "height": 8}' + b" " * 200_000).status_code == 503:
            assert time.monotonic() < deadline
            time.sleep(0.1)
    finally:
        proc.terminate()
        proc.wait(10)
