"""make attack: the hostile requests of issue 29, full size, against a real `zraster serve`
started under an address-space cap (prlimit --as), on 127.0.0.1 only.

For each attack it prints the answer, the seconds it took, the server's peak resident memory
over its idle level while it ran and what stayed resident over idle 2 s after, and the p95 of
/healthz polled meanwhile (every 50 ms on a connection of its own). It exits non-zero on any
500, a 200 past the time budget, a peak over idle above 1.5 GB, more than 300 MB kept over
idle, or a /healthz p95 above 0.5 s.

    python -m bench.attack [--budget-ms 10000] [--as-bytes 8589934592] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

from bench.server import free_port

PEAK_LIMIT_MB = 1500
KEPT_LIMIT_MB = 300  # resident over idle, 2 s after an attack
HEALTH_P95_LIMIT_S = 0.5
BIG = "9" * 5000


# ---- the server and what is measured around each attack ------------------------------------

def start(port: int, as_bytes: int, budget_ms: int, log) -> subprocess.Popen:
    cmd = ["prlimit", f"--as={as_bytes}", sys.executable, "-m", "zraster", "serve", "--port", str(port),
           "--log-level", "warning", "--render-timeout-ms", str(budget_ms)]
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            time.sleep(0.1)
        if proc.poll() is not None:
            break
    proc.kill()
    raise SystemExit(f"attack: the server did not start (exit {proc.poll()})")


def resident_mb(pid: int) -> float:
    try:
        return int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, IndexError):
        return 0.0


class Watch:
    """The peak resident memory of pid (VmHWM, reset first) and the /healthz latencies, polled
    by a process of its own (so that this one's work does not delay them), while an attack runs."""

    def __init__(self, pid: int, url: str):
        self.pid, self.url, self.peak, self.health = pid, url, 0.0, []

    def __enter__(self):
        Path(f"/proc/{self.pid}/clear_refs").write_text("5")  # resets the peak resident size
        self._poller = subprocess.Popen([sys.executable, "-m", "bench.attack", "--poll", self.url],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self._poller.stdout.readline()  # it has started
        return self

    def __exit__(self, *exc):
        out, _ = self._poller.communicate(b"", timeout=60)  # its stdin closes: it stops and reports
        self.health = json.loads(out)
        self.peak = peak_mb(self.pid)

    def p95(self) -> float:
        if not self.health:
            return 0.0
        ordered = sorted(self.health)
        return ordered[min(len(ordered) - 1, int(0.95 * len(ordered)))]


def peak_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1e3
    return 0.0


def poll(url: str) -> None:
    """GET /healthz every 50 ms until stdin closes; print the latencies (5 s for a failure)."""
    stop, latencies = threading.Event(), []
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    print("polling", flush=True)
    with httpx.Client(timeout=5) as c:
        while not stop.is_set():
            start = time.perf_counter()
            try:
                ok = c.get(url + "/healthz").status_code == 200
            except httpx.HTTPError as e:
                print(f"healthz: {type(e).__name__}: {e}", file=sys.stderr)
                ok = False
            latencies.append(time.perf_counter() - start if ok else 5.0)
            stop.wait(0.05)
    print(json.dumps(latencies))


# ---- bodies --------------------------------------------------------------------------------

def glb(header: dict | bytes, binary: bytes = b"") -> bytes:
    text = header if isinstance(header, bytes) else json.dumps(header).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    chunks = struct.pack("<II", len(text), 0x4E4F534A) + text
    if binary:
        chunks += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks


def bufferless_glb(count: int) -> bytes:
    return glb({"asset": {"version": "2.0"}, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
                "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
                "accessors": [{"componentType": 5126, "type": "VEC3", "count": count}]})


def triangle_glb(extra: dict | None = None, binary_extra: bytes = b"") -> tuple[dict, bytes]:
    """A GLB header and BIN chunk holding one triangle; more may be appended."""
    positions = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
    header = {"asset": {"version": "2.0"}, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
              "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
              "buffers": [{"byteLength": len(positions)}],
              "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(positions)}],
              "accessors": [{"bufferView": 0, "componentType": 5126, "type": "VEC3", "count": 3,
                             "min": [0, 0, 0], "max": [1, 1, 0]}]}
    return header, positions


def textured_glb(side: int = 12000) -> bytes:
    import PIL.Image

    header, binary = triangle_glb()
    images = []
    for color in ((200, 30, 30), (30, 30, 200)):
        png = io.BytesIO()
        PIL.Image.new("RGB", (side, side), color).save(png, format="PNG", compress_level=9)
        header["bufferViews"].append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(png.getvalue())})
        images.append({"bufferView": len(header["bufferViews"]) - 1, "mimeType": "image/png"})
        binary += png.getvalue()
        binary += b"\0" * (-len(binary) % 4)
    header["buffers"][0]["byteLength"] = len(binary)
    header["images"] = images
    header["textures"] = [{"source": 0}, {"source": 1}]
    header["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}},
                            "emissiveTexture": {"index": 1}}]
    header["meshes"][0]["primitives"][0]["material"] = 0
    return glb(header, binary)


def many_nodes_glb(n: int) -> bytes:
    header, binary = triangle_glb()
    header["nodes"] = [{"mesh": 0, "translation": [i * 1e-3, 0, 0]} for i in range(n)]
    header["scenes"] = [{"nodes": list(range(n))}]
    return glb(header, binary)


def sparse_glb(count: int) -> bytes:
    header, binary = triangle_glb()
    header["accessors"][0] = {"componentType": 5126, "type": "VEC3", "count": count,
                              "sparse": {"count": count, "indices": {"bufferView": 0, "componentType": 5125},
                                         "values": {"bufferView": 0}}}
    return glb(header, binary)


def lying_stl(declared: int) -> bytes:
    return b"\0" * 80 + struct.pack("<I", declared) + b"\0" * 50 * 4


def lying_ply(declared: int) -> bytes:
    return (f"ply\nformat binary_little_endian 1.0\nelement vertex {declared}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n").encode() + b"\0" * 64


def many_faces_obj(faces: int) -> bytes:
    return b"v 0 0 0\nv 1 0 0\nv 0 1 0\n" + b"f 1 2 3\n" * faces


def with_file(name: str, data: bytes) -> dict:
    scene = {"width": 64, "height": 64, "lights": [{"type": "point", "position": [0, 0, 5]}],
             "objects": [{"mesh": {"file": name}}]}
    return {"scene": (None, json.dumps(scene)), name: (name, data)}


def area_light(nu: int, nv: int, width: int, height: int, lights: int = 1) -> dict:
    return {"width": width, "height": height, "camera": {"eye": [0, 0, 3]},
            "lights": [{"type": "area", "position": [0, 2, 3], "u": [1, 0, 0], "v": [0, 0, 1], "samples": [nu, nv]}] * lights,
            "objects": [{"primitive": {"type": "plane", "size": 20}, "transform": {"rotate_deg": [90, 0, 0]},
                         "material": {"ks": 0.5}}]}


def point_lights(n: int, width: int, height: int) -> dict:
    return {"width": width, "height": height, "camera": {"eye": [0, 0, 3]},
            "lights": [{"type": "point", "position": [i % 100 * 0.01, i // 100 * 0.01, 3], "intensity": 1e-4}
                       for i in range(n)],
            "objects": [{"primitive": {"type": "plane", "size": 20}, "transform": {"rotate_deg": [90, 0, 0]}}]}


# ---- the attacks: each returns the answer (a status code, or what the server did) ------------

class Attacks:
    def __init__(self, url: str, port: int, budget_s: float):
        self.url, self.port, self.budget_s = url, port, budget_s
        self.http = httpx.Client(timeout=max(120.0, 3 * budget_s))

    def post(self, path: str, *, json_body=None, content: bytes | None = None, files=None, params=None):
        """The request built now (its body encoded), sent when the returned function is called."""
        if json_body is not None:
            content = json.dumps(json_body).encode()
        headers = {"content-type": "application/json"} if files is None else None
        request = self.http.build_request("POST", self.url + path, content=content, files=files, params=params,
                                          headers=headers)
        if files is not None:
            request.read()  # the multipart body encoded now
        return lambda: str(self.http.send(request).status_code)

    def raw(self, data: bytes, timeout: float = 60):
        def send() -> str:
            with socket.create_connection(("127.0.0.1", self.port), timeout=timeout) as s:
                s.sendall(data)
                reply = s.recv(64)
            return reply.split(b"\r\n", 1)[0].split(b" ")[1].decode() if reply.startswith(b"HTTP/") else "closed"
        return send

    # mesh files
    def glb_bufferless_1e7(self):
        return self.post("/render", files=with_file("bomb.glb", bufferless_glb(10**7)))

    def glb_bufferless_1e8(self):
        return self.post("/render", files=with_file("bomb.glb", bufferless_glb(10**8)))

    def glb_two_12000px_pngs(self):
        return self.post("/render", files=with_file("textured.glb", textured_glb()))

    def glb_300k_nodes(self):
        return self.post("/render", files=with_file("nodes.glb", many_nodes_glb(300_000)))

    def glb_sparse_1e9(self):
        return self.post("/render", files=with_file("sparse.glb", sparse_glb(10**9)))

    def stl_header_1e9_triangles(self):
        return self.post("/render", files=with_file("lying.stl", lying_stl(10**9)))

    def ply_header_1e9_vertices(self):
        return self.post("/render", files=with_file("lying.ply", lying_ply(10**9)))

    def obj_5m_faces(self):
        return self.post("/render", files=with_file("many.obj", many_faces_obj(5_000_000)))

    # lights
    def area_1024x1024_on_400x16(self):
        return self.post("/render", json_body=area_light(1024, 1024, 400, 16))

    def thirty_area_1024x1024_on_1x1(self):
        return self.post("/render", json_body=area_light(1024, 1024, 1, 1, lights=30))

    def line_light_4096x1_on_512x512(self):
        return self.post("/render", json_body=area_light(4096, 1, 512, 512))

    def points_100k_on_256x256(self):
        return self.post("/render", json_body=point_lights(100_000, 256, 256))

    def two_light_bombs_then_a_small_render(self):
        bombs = [self.post("/render", json_body=area_light(1024, 1024, 400, 16)) for _ in range(2)]
        small = self.post("/render", json_body={"width": 32, "height": 32})

        def send() -> str:
            answers = {}
            threads = [threading.Thread(target=lambda i=i: answers.__setitem__(i, bombs[i]())) for i in range(2)]
            for t in threads:
                t.start()
            time.sleep(0.5)
            third = small()
            for t in threads:
                t.join()
            return f"{answers[0]},{answers[1]};small {third}"
        return send

    # huge integers
    def int_5000_digits_width(self):
        return self.post("/render", content=f'{{"width": {BIG}}}'.encode())

    def int_5000_digits_light_intensity(self):
        return self.post("/render", content=f'{{"lights": [{{"type": "point", "intensity": {BIG}}}]}}'.encode())

    def int_5000_digits_area_samples(self):
        return self.post("/render", content=f'{{"lights": [{{"type": "area", "samples": [{BIG}, 4]}}]}}'.encode())

    def int_5000_digits_sphere_segments(self):
        return self.post("/render", content=f'{{"objects": [{{"primitive": {{"type": "sphere", "segments": {BIG}}}}}]}}'.encode())

    def int_5000_digits_triangle_index(self):
        return self.post("/render", content=(f'{{"objects": [{{"mesh": {{"positions": [[0,0,0],[1,0,0],[0,1,0]], '
                                            f'"triangles": [[0,1,{BIG}]]}}}}]}}').encode())

    def int_5000_digits_convert_value(self):
        return self.post("/convert", content=f'{{"from": "rgb", "to": "yiq", "values": [[{BIG}, 0, 0]]}}'.encode())

    def int_5000_digits_query(self):
        return self.post("/render", json_body={"width": 8, "height": 8}, params={"compression": BIG})

    def int_5000_digits_multipart_scene(self):
        return self.post("/render", files={"scene": (None, f'{{"width": 8, "height": {BIG}}}')})

    def int_5000_digits_content_length(self):
        return self.raw(f"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                        f"Content-Length: {BIG}\r\n\r\n{{}}".encode())

    # /convert
    def convert_126mb_body(self):
        values = b",".join([b"[0.123456789,0.987654321,0.5]"] * 4_200_000)
        return self.post("/convert", content=b'{"from": "rgb", "to": "yiq", "values": [' + values + b"]}")

    def convert_2m_short_rows(self):
        return self.post("/convert", content=b'{"from": "rgb", "to": "yiq", "values": [' +
                         b",".join([b"[0,0,0]"] * 2_000_000) + b"]}")

    # connections
    def slowloris_200_connections(self):
        def send() -> str:
            socks = []
            for _ in range(200):
                s = socket.create_connection(("127.0.0.1", self.port), timeout=60)
                s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
                socks.append(s)
            start, closed = time.monotonic(), 0
            try:
                while time.monotonic() - start < 30 and closed < len(socks):
                    closed = sum(_cut_off(s) for s in socks)
                    time.sleep(0.5)
            finally:
                for s in socks:
                    s.close()
            return f"{closed}/200 cut off"
        return send

    def idle_connections_3000(self):
        def send() -> str:
            soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
            resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, 8192), hard))
            socks = []
            try:
                for _ in range(3000):
                    socks.append(socket.create_connection(("127.0.0.1", self.port), timeout=30))
                time.sleep(1)
                closed = sum(_closed(s) for s in socks)
                with httpx.Client(timeout=30) as fresh:
                    probe = fresh.get(self.url + "/healthz").status_code
            finally:
                for s in socks:
                    s.close()
            return f"{closed} closed by the server; new {probe}"
        return send

    def stalled_multipart_upload(self):
        boundary = "zr"
        head = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"scene\"\r\n\r\n{{}}\r\n--{boundary}\r\n"
                f"Content-Disposition: form-data; name=\"big.obj\"; filename=\"big.obj\"\r\n\r\n").encode()
        return self.raw(f"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary={boundary}\r\n"
                        f"Content-Length: {len(head) + 120_000_000}\r\n\r\n".encode() + head + b"v 0 0 0\n" * 2_000_000,
                        timeout=120)

    def queued_renders_60(self):
        body = json.dumps({"width": 1024, "height": 768, "render": {"samples": 16},
                           "lights": [{"type": "point", "position": [2, 3, 4]}],
                           "objects": [{"primitive": {"type": "sphere", "segments": 64, "rings": 32}}]}).encode()

        def one(answers):
            with httpx.Client(timeout=120) as c:
                answers.append(c.post(self.url + "/render", content=body,
                                      headers={"content-type": "application/json"}).status_code)

        def send() -> str:
            answers = []
            threads = [threading.Thread(target=one, args=(answers,)) for _ in range(60)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            return ",".join(f"{n}x{code}" for code, n in sorted({c: answers.count(c) for c in answers}.items()))
        return send

    # at the limits (figures for docs/deploy.md)
    def at_max_samples_4096x4096(self):
        return self.post("/render", json_body={"width": 4096, "height": 4096, "lights": [{"type": "point", "position": [0, 0, 5]}],
                                               "objects": [{"primitive": {"type": "sphere", "segments": 512, "rings": 256}}]})

    def at_max_triangles_4m(self):
        import base64

        import numpy as np

        n = 1414  # a grid of 1414 x 1414 quads: 3.998M triangles
        xs = np.linspace(-1, 1, n + 1)
        X, Y = np.meshgrid(xs, xs)
        positions = np.c_[X.ravel(), Y.ravel(), 0.1 * np.sin(5 * X.ravel())]
        a = (np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]).ravel()
        triangles = np.concatenate([np.c_[a, a + 1, a + n + 2], np.c_[a, a + n + 2, a + n + 1]]).astype(np.uint32)

        def b64(x):
            return {"dtype": x.dtype.name, "shape": list(x.shape), "base64": base64.b64encode(x.tobytes()).decode()}

        return self.post("/render", json_body={"width": 1024, "height": 1024, "camera": {"eye": [0, -2, 2]},
                                               "lights": [{"type": "point", "position": [0, 0, 5]}],
                                               "objects": [{"mesh": {"positions": b64(positions), "triangles": b64(triangles)}}]})

    def at_max_samples_4096x4096_exr(self):
        return self.post("/render", params={"format": "exr"},
                         json_body={"width": 4096, "height": 4096, "lights": [{"type": "point", "position": [0, 0, 5]}],
                                    "objects": [{"primitive": {"type": "plane", "size": 4}}]})

    def at_max_light_points_1m(self):  # 1024 x 1024 points lighting one pixel
        return self.post("/render", json_body=area_light(1024, 1024, 1, 1))

    def at_max_body_128mib(self):
        return self.post("/render", content=b'{"width": 8, "height": 8' + b" " * (128 * 2**20 - 27) + b"}")

    def at_max_convert_rows_100k(self):
        return self.post("/convert", json_body={"from": "rgb", "to": "lab",
                                                "values": [[0.1234567890123, 0.9876543210987, 0.5]] * 100_000})

    def at_max_lit_samples(self):  # 476 x 64 x 1 x 65536 points: 2.0e9, every sample lit
        return self.post("/render", json_body=area_light(256, 256, 476, 64))


def _closed(s: socket.socket) -> bool:
    """Whether the server has closed an idle connection."""
    s.setblocking(False)
    try:
        return s.recv(64) == b""
    except BlockingIOError:
        return False
    except OSError:
        return True
    finally:
        s.setblocking(True)


def _cut_off(s: socket.socket) -> bool:
    """Whether the server has answered (a 408) or closed a connection that trickles its headers."""
    try:
        s.sendall(b"X")
        s.setblocking(False)
        s.recv(4096)
        return True
    except BlockingIOError:
        return False
    except OSError:
        return True
    finally:
        s.setblocking(True)


def verdict(status: str, seconds: float, peak: float, kept: float, p95: float, budget_s: float) -> str:
    problems = []
    if "500" in status.replace("5000", ""):
        problems.append("500")
    if status.startswith("200") and seconds > budget_s + 1:
        problems.append("200 past the budget")
    if peak > PEAK_LIMIT_MB:
        problems.append("memory")
    if kept > KEPT_LIMIT_MB:
        problems.append("memory kept")
    if p95 > HEALTH_P95_LIMIT_S:
        problems.append("healthz")
    return "FAIL: " + ", ".join(problems) if problems else "ok"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--budget-ms", type=int, default=10_000, help="the server's --render-timeout-ms")
    p.add_argument("--as-bytes", type=int, default=8 << 30, help="the server's address-space cap (prlimit --as)")
    p.add_argument("--only", nargs="*", help="run only these attacks")
    p.add_argument("--poll", help=argparse.SUPPRESS)  # the /healthz poller's own process
    args = p.parse_args(argv)
    if args.poll:
        poll(args.poll)
        return 0
    names = [n for n in vars(Attacks) if not n.startswith("_") and n not in ("post", "raw")]
    if args.only:
        names = [n for n in names if n in args.only]
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    log_path = Path(os.environ.get("ATTACK_LOG", "build/attack-server.log"))
    log_path.parent.mkdir(parents=True, exist_ok=True)
    budget_s = args.budget_ms / 1000
    failures = 0
    with open(log_path, "wb") as log:
        proc = start(port, args.as_bytes, args.budget_ms, log)
        try:
            attacks = Attacks(url, port, budget_s)
            httpx.post(url + "/render", json={"width": 64, "height": 64}, timeout=30)  # warm
            print(f"zraster serve under prlimit --as={args.as_bytes} (budget {args.budget_ms} ms), "
                  f"idle RSS {resident_mb(proc.pid):.0f} MB")
            print(f"{'attack':38} {'status':34} {'seconds':>8} {'peak MB':>8} {'after MB':>8} {'healthz p95':>12}  verdict")
            for name in names:
                send = getattr(attacks, name)()  # the request is built before the clock starts
                idle = resident_mb(proc.pid)
                with Watch(proc.pid, url) as watch:
                    start_s = time.perf_counter()
                    try:
                        status = send()
                    except (httpx.HTTPError, OSError) as e:
                        status = f"error {type(e).__name__}"
                    seconds = time.perf_counter() - start_s
                if proc.poll() is not None:
                    status += f" (server died {proc.returncode})"
                peak = max(0.0, watch.peak - idle)
                time.sleep(2)  # memory given back by now
                kept = max(0.0, resident_mb(proc.pid) - idle)
                v = verdict(status, seconds, peak, kept, watch.p95(), budget_s)
                if proc.poll() is not None:
                    v = "FAIL: server died"
                failures += v != "ok"
                print(f"{name:38} {status[:34]:34} {seconds:8.2f} {peak:8.0f} {kept:8.0f} {watch.p95() * 1e3:10.1f}ms  {v}",
                      flush=True)
                if proc.poll() is not None:
                    proc = start(port, args.as_bytes, args.budget_ms, log)
        finally:
            proc.terminate()
            proc.wait(30)
    print(f"{failures} of {len(names)} attacks failed" if failures else f"all {len(names)} attacks met the limits")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
