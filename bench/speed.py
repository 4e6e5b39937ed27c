"""zraster against Mesa's llvmpipe on the same CPU, in the same run.

    python -m bench.speed [--reps N] [--quick] [--out DIR]

Needs the `speed` extra (moderngl) and Debian's libegl1, libegl-mesa0, libgl1-mesa-dri
(`scripts/install-system-deps.sh speed`). For each scene it alternates zraster (the core's
frame: a loaded Scene rendered to RGB8, all cores) and llvmpipe (one draw of the same
triangles with a GLSL shader of the scene format's lighting, float color + depth, readback
included), repeats, and prints medians and ratios. Then: a cold first frame of each in a
fresh process; 1 against 2 threads; each SIMD path; time and memory per stage; POST
/render end to end over real HTTP, with the scene as sent by a client (primitives, JSON
lists, base64 arrays); PNG levels at 1080p; an empty 1080p frame against a memset. With
--out DIR it writes DIR/performance.md and DIR/images/speed.png (log-log): build/ by default, docs/ for the tracked ones.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

# One BLAS thread: the matrix products that prepare llvmpipe's arrays would otherwise
# leave OpenBLAS's pool spinning for ~0.1 s, stealing a core from whichever renderer
# runs next (seen in perf as blas_thread_server). Set before numpy starts that pool.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

import zraster  # noqa: E402
from zraster.cli import ZLIB_NG, with_zlib_ng  # noqa: E402
from zraster.render import _pack  # noqa: E402  (timed alone: the binding's part of a render)

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import reference  # noqa: E402  (its look_at and perspective, the same matrices as glm's)

SWEEP_SECTION = "## Along the knobs: the sweep"  # bench.sweep's section at the end, kept when this rewrites the file

LIGHTS = [{"type": "point", "position": [5, 8, 10], "intensity": [0.9, 0.9, 0.85]},
          {"type": "directional", "direction": [-1, -1, -1], "intensity": 0.3}]


def spheres(n: int, width: int, height: int, spread: float, segments: int = 40, rings: int = 26) -> dict:
    rng = np.random.default_rng(1)
    objects = []
    for i in range(n):
        z = -spread * rng.uniform(0, 1) if n > 3 else -0.5 * i
        x = rng.uniform(-6, 6) if n > 3 else (i - 1) * 0.9
        y = rng.uniform(-3, 3) if n > 3 else 0.1 * i
        objects.append({"primitive": {"type": "sphere", "radius": float(rng.uniform(0.2, 0.6)) if n > 3 else 0.8,
                                      "segments": segments, "rings": rings},
                        "transform": {"translate": [float(x), float(y), float(z)]},
                        "material": {"color": [float(c) for c in rng.uniform(0.2, 1, 3)], "ks": 0.4, "ns": 40}})
    return {"width": width, "height": height, "ambient": 0.1, "background": [0.05, 0.05, 0.08],
            "camera": {"eye": [0, 0, 6 if n > 3 else 4], "fov_y_deg": 50}, "lights": LIGHTS, "objects": objects}


def cubes(per_side: int, width: int, height: int) -> dict:
    """A grid of small cubes, each its own object with its own color: a scene whose cost is
    in its objects, not its triangles."""
    rng = np.random.default_rng(2)
    objects = [{"primitive": {"type": "cube", "size": 0.7},
                "transform": {"translate": [i - per_side / 2, float(rng.uniform(0, 0.5)), j - per_side / 2]},
                "material": {"color": [float(c) for c in rng.uniform(0.2, 1, 3)]}}
               for i in range(per_side) for j in range(per_side)]
    return {"width": width, "height": height, "ambient": 0.15, "lights": LIGHTS, "objects": objects,
            "camera": {"eye": [0, 0.7 * per_side, 0.9 * per_side], "fov_y_deg": 55, "far": 5.0 * per_side}}


def wavy(quads_per_side: int, width: int, height: int) -> dict:
    n = quads_per_side
    xs = np.linspace(-2, 2, n + 1)
    X, Y = np.meshgrid(xs, xs)
    positions = np.c_[X.ravel(), Y.ravel(), 0.15 * np.sin(4 * X.ravel()) * np.cos(3 * Y.ravel())]
    a = (np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]).ravel()
    tris = np.concatenate([np.c_[a, a + 1, a + n + 2], np.c_[a, a + n + 2, a + n + 1]]).astype(np.uint32)
    return {"width": width, "height": height, "ambient": 0.1, "camera": {"eye": [0, -3.2, 2.6]},
            "lights": LIGHTS,
            "objects": [{"mesh": {"positions": positions, "triangles": tris},
                         "material": {"color": [0.3, 0.8, 0.4], "ks": 0.3, "ns": 24}}]}


def scenes(quick: bool) -> dict:
    if quick:
        return {"3 lit spheres": spheres(3, 200, 150, 0), "20 spheres": spheres(20, 320, 180, 30),
                "wavy surface": wavy(40, 320, 180)}
    return {"3 overlapping lit spheres (6k, 800x600)": spheres(3, 800, 600, 0),
            "200 spheres scattered in depth (400k, 1920x1080)": spheres(200, 1920, 1080, 30),
            "finely tessellated wavy surface (1M, 1280x720)": wavy(707, 1280, 720)}


# ---- llvmpipe -----------------------------------------------------------------------

VERTEX = """
#version 330
uniform mat4 view_proj;
in vec3 in_pos; in vec3 in_normal; in vec3 in_color; in vec4 in_k;
out vec3 v_pos; out vec3 v_normal; out vec3 v_color; out vec4 v_k;
void main() {
    v_pos = in_pos; v_normal = in_normal; v_color = in_color; v_k = in_k;
    gl_Position = view_proj * vec4(in_pos, 1.0);
}
"""

FRAGMENT = """
#version 330
uniform vec3 eye; uniform vec3 ambient; uniform int n_lights;
uniform vec4 light_where[LIGHTS];   // w = 1: point position; w = 0: direction toward the light
uniform vec3 light_intensity[LIGHTS];
in vec3 v_pos; in vec3 v_normal; in vec3 v_color; in vec4 v_k;
out vec4 color;
void main() {
    vec3 N = normalize(v_normal), V = normalize(eye - v_pos), C = v_color;
    vec3 I = v_k.x * ambient * C;
    for (int i = 0; i < n_lights; ++i) {
        vec3 L = light_where[i].w > 0.5 ? normalize(light_where[i].xyz - v_pos) : light_where[i].xyz;
        float ndl = dot(N, L);
        if (ndl <= 0.0) continue;
        float s = pow(max(0.0, dot(N, normalize(L + V))), v_k.w);
        I += light_intensity[i] * (v_k.y * C * ndl + v_k.z * s);
    }
    color = vec4(I, 1.0);
}
"""


def gl_inputs(doc: dict) -> dict:
    """What llvmpipe is given: world-space vertex and index arrays, camera and lights."""
    scene = zraster.load(doc)
    parts, index, offset = [], [], 0
    for o in scene.objects:
        m = o.matrix
        p = o.positions @ m[:3, :3].T + m[:3, 3]
        n = o.normals
        if n is None:  # zraster's rule: area-weighted face normals
            t = o.triangles.astype(np.int64)
            face = np.cross(o.positions[t[:, 1]] - o.positions[t[:, 0]], o.positions[t[:, 2]] - o.positions[t[:, 0]])
            n = np.zeros_like(o.positions)
            for k in range(3):
                np.add.at(n, t[:, k], face)
        n = n @ np.linalg.inv(m[:3, :3])
        mat = o.material
        per = np.tile([*mat.color, mat.ka, mat.kd, mat.ks, mat.ns], (len(p), 1))
        parts.append(np.hstack([p, n, per]))
        index.append(o.triangles.astype(np.uint32) + offset)
        offset += len(p)
    cam = scene.camera
    W, H = scene.width, scene.height
    vp = reference.perspective(cam.fov_y_deg, W / H, cam.near, cam.far) @ reference.look_at(
        np.array(cam.eye), np.array(cam.target), np.array(cam.up))
    where, intensity = [], []
    for light in scene.lights:
        if light.type == "directional":
            where.append((*(-np.asarray(light.direction) / np.linalg.norm(light.direction)), 0.0))
            intensity.append(tuple(light.intensity))
        else:
            for position, share in light_points(light):
                where.append((*position, 1.0))
                intensity.append(share)
    return {"vertices": np.vstack(parts).astype("f4"), "index": np.vstack(index).astype("u4"), "size": np.array([W, H]),
            "view_proj": vp.T.astype("f4"), "eye": np.array(cam.eye), "ambient": np.array(scene.ambient),
            "background": np.array(scene.background), "where": np.array(where, "f4").reshape(-1, 4),
            "intensity": np.array(intensity, "f4").reshape(-1, 3)}


def light_points(light) -> list[tuple[tuple, tuple]]:
    """(position, intensity) of the point lights a point or area light is: an area light is
    its nu x nv grid of points, each with its share (the scene format's rule)."""
    if light.type == "point":
        return [(tuple(light.position), tuple(light.intensity))]
    (nu, nv), p, u, v = light.samples, np.asarray(light.position), np.asarray(light.u), np.asarray(light.v)
    share = tuple(np.asarray(light.intensity) / (nu * nv))
    return [(tuple(p + ((a + 0.5) / nu - 0.5) * u + ((b + 0.5) / nv - 0.5) * v), share)
            for a in range(nu) for b in range(nv)]


class Llvmpipe:
    def __init__(self, gl: dict):
        import moderngl
        self.ctx = moderngl.create_standalone_context(backend="egl")
        capacity = max(8, len(gl["where"]))  # the shader's light arrays: 8, or as many as the scene has
        self.program = self.ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT.replace("LIGHTS", str(capacity)))
        vbo = self.ctx.buffer(gl["vertices"].tobytes())
        ibo = self.ctx.buffer(gl["index"].tobytes())
        self.vao = self.ctx.vertex_array(self.program, [(vbo, "3f 3f 3f 4f", "in_pos", "in_normal", "in_color", "in_k")],
                                         index_buffer=ibo)
        self.W, self.H = (int(v) for v in gl["size"])
        self.background = tuple(gl["background"])
        self.fbo = self.ctx.framebuffer(color_attachments=[self.ctx.texture((self.W, self.H), 4, dtype="f4")],
                                        depth_attachment=self.ctx.depth_texture((self.W, self.H)))
        self.program["view_proj"].write(gl["view_proj"].tobytes())
        self.program["eye"].value = tuple(gl["eye"])
        self.program["ambient"].value = tuple(gl["ambient"])
        n = len(gl["where"])
        self.program["n_lights"].value = n
        if n:
            self.program["light_where"].write(np.vstack([gl["where"], np.zeros((capacity - n, 4), "f4")]).tobytes())
            self.program["light_intensity"].write(np.vstack([gl["intensity"], np.zeros((capacity - n, 3), "f4")]).tobytes())
        self.ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)

    def frame(self) -> np.ndarray:
        self.fbo.use()
        self.fbo.clear(*self.background, 1.0, depth=1.0)
        self.vao.render()
        data = self.fbo.read(components=3, dtype="f4")
        return np.frombuffer(data, "f4").reshape(self.H, self.W, 3)[::-1]


# ---- measurements -------------------------------------------------------------------

def png_levels(image: np.ndarray, reps: int) -> list[tuple[int, float, int]]:
    """(level, median seconds, bytes) of the image as PNG, per zlib level."""
    return [(level, _median(lambda: zraster.encode(image, "png", compression=level), reps),
             len(zraster.encode(image, "png", compression=level))) for level in (0, 1, 2, 3, 6, 9)]


PNG_LEVELS = """
import json, sys, zlib
import numpy as np
import bench.speed as speed
print(json.dumps([zlib.ZLIB_RUNTIME_VERSION, speed.png_levels(np.load(sys.argv[1]), int(sys.argv[2]))]))
"""


def _median(f, reps: int) -> float:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


# A cold start in a fresh process, from the same point for both: Python and numpy are up
# and the scene is in memory, as arrays: zraster's document holding numpy arrays (as a
# caller of the Python bindings has them), llvmpipe's vertex arrays. Timed: importing the
# renderer, then setting up and drawing one frame. zraster is also timed from the document
# with its arrays in base64, whose decoding it then pays and llvmpipe never does.
COLD_ZRASTER = """
import pickle, sys, time
import numpy as np
with open(sys.argv[1], "rb") as f:
    doc = pickle.load(f)
t = time.perf_counter()
import zraster
zraster.render(doc)
print(time.perf_counter() - t)
"""

COLD_LLVMPIPE = """
import sys, time
import numpy as np
sys.path.insert(0, sys.argv[2])
gl = dict(np.load(sys.argv[1]))
import bench.speed as speed  # the shaders; moderngl is imported by Llvmpipe, timed
t = time.perf_counter()
speed.Llvmpipe(gl).frame()
print(time.perf_counter() - t)
"""


def _cold(code: str, path: str) -> float:
    root = str(Path(__file__).resolve().parent.parent)
    out = subprocess.run([sys.executable, "-c", code, path, root], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def cold_starts(original: dict) -> tuple[float, float, float]:
    """Medians of 5 cold first frames of zraster from arrays, of zraster from base64 and of
    llvmpipe, alternating."""
    import pickle

    with tempfile.TemporaryDirectory() as tmp:
        arrays, base64, gl = (os.path.join(tmp, name) for name in ("scene.pickle", "scene-base64.pickle", "gl.npz"))
        with open(arrays, "wb") as f:
            pickle.dump(original, f)
        with open(base64, "wb") as f:
            pickle.dump(_jsonable(original, binary=True), f)
        np.savez(gl, **gl_inputs(_jsonable(original)))
        z, b, g = [], [], []
        for _ in range(5):
            z.append(_cold(COLD_ZRASTER, arrays))
            b.append(_cold(COLD_ZRASTER, base64))
            g.append(_cold(COLD_LLVMPIPE, gl))
    return statistics.median(z), statistics.median(b), statistics.median(g)


def _jsonable(doc: dict, binary: bool = False) -> dict:
    """numpy arrays as JSON lists, or as the scene format's base64 binary arrays."""
    def conv(x):
        if isinstance(x, np.ndarray):
            if binary:
                import base64
                return {"dtype": x.dtype.name, "shape": list(x.shape), "base64": base64.b64encode(x.tobytes()).decode()}
            return x.tolist()
        if isinstance(x, dict):
            return {k: conv(v) for k, v in x.items()}
        if isinstance(x, list):
            return [conv(v) for v in x]
        return x
    return conv(doc)


def as_meshes(doc: dict, world: bool = False) -> dict:
    """The scene with every primitive written out as a mesh, as a client without them sends
    it: each object the same mesh (the primitive's) placed by its matrix, or (world) each
    its own mesh, its positions and normals already in the world."""
    scene = zraster.load(doc)
    objects = []
    for source, o in zip(doc["objects"], scene.objects):
        positions, normals, matrix = o.positions, o.normals, o.matrix
        if world:
            linear = matrix[:3, :3]
            positions = positions @ linear.T + matrix[:3, 3]
            normals = None if normals is None else normals @ np.linalg.inv(linear)  # by the inverse transpose
            matrix = np.eye(4)
        mesh = {"positions": positions, "triangles": o.triangles}
        if normals is not None:
            mesh["normals"] = normals
        objects.append({"mesh": mesh, "transform": matrix.tolist(), "material": source.get("material", {})})
    return dict(doc, objects=objects)


def bodies(original: dict) -> dict:
    """The request bodies a client may send for the scene. Written out as meshes, a scene
    of primitives repeats each one's mesh, which the service then reads once; so it is
    also sent with each mesh its own ("no mesh repeated"), which it must read whole."""
    out = {}
    forms = {"": original}
    if any("primitive" in o for o in original["objects"]):
        out["primitives"] = json.dumps(_jsonable(original)).encode()
        forms = {"": as_meshes(original), ", no mesh repeated": as_meshes(original, world=True)}
    for suffix, doc in forms.items():
        out["JSON lists" + suffix] = json.dumps(_jsonable(doc)).encode()
        out["base64 arrays" + suffix] = json.dumps(_jsonable(doc, binary=True)).encode()
    return out


LOAD_PEAK = """
import sys
import zraster
def peak():  # bytes of the process's peak resident memory
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) * 1024
body = open(sys.argv[1], "rb").read()
zraster.load(b'{"width": 8, "height": 8}')  # the reader's first use, untimed
before = peak()
scene = zraster.load(body)
print(peak() - before)
"""


def _load_peak_growth(body: bytes) -> int | None:
    """How much loading the body raises a fresh process's peak resident memory (Linux)."""
    if not os.path.exists("/proc/self/status"):
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "body.json")
        with open(path, "wb") as f:
            f.write(body)
        out = subprocess.run([sys.executable, "-c", LOAD_PEAK, path], capture_output=True, text=True, check=True)
    return int(out.stdout.strip().splitlines()[-1])


def stages(body: bytes) -> dict:
    """Seconds and memory per stage of a render, in process: parse + validate, the core's
    stages (from its stats), PNG encoding. Times are medians of 5 runs without tracing
    (tracemalloc slows Python several times). Memory: for parse + validate, how much the
    peak resident memory of a fresh process grows while it loads the body (every page
    touched, memory maps included, which tracemalloc does not see); for encoding, what one
    more, traced run allocated beyond what it started with, at its peak; for the core,
    what its arrays held (stats.memory_*)."""
    import tracemalloc

    def timed(f):
        t = time.perf_counter()
        out = f()
        return out, time.perf_counter() - t

    def traced(f):
        base = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        f()
        return tracemalloc.get_traced_memory()[1] - base

    runs = []
    for _ in range(5):
        scene, parse = timed(lambda: zraster.load(body))
        _, pack = timed(lambda: _pack(scene, 0, None))
        result = zraster.render_result(scene)
        _, encode = timed(lambda: zraster.encode(result.image, "png"))
        s = result.stats
        _, serial = timed(lambda: zraster.encode(zraster.render(scene), "png"))
        _, overlapped = timed(lambda: zraster.render_png(scene))
        runs.append((parse, pack, s.seconds_setup, s.seconds_cull_clip, s.seconds_raster, s.seconds_shade,
                     s.seconds_resolve, encode, serial, overlapped))
    parse, pack, setup, cull, raster, shade, resolve, encode, serial, overlapped = (statistics.median(c)
                                                                                    for c in zip(*runs))
    parse_mb = _load_peak_growth(body)
    tracemalloc.start()
    encode_mb = traced(lambda: zraster.encode(result.image, "png"))
    tracemalloc.stop()
    return {"parse + validate (zr_read)": (parse, parse_mb), "the binding: the scene's zr_scene copied": (pack, None),
            "transform": (setup, None),
            "cull, clip, setup, bin": (cull, s.memory_geometry), "raster + depth": (raster, None),
            "shade": (shade, s.memory_bands), "resolve": (resolve, None), "encode PNG": (encode, encode_mb),
            "render, then encode PNG": (serial, None),
            "render while encoding finished rows (render_png, as the service does)": (overlapped, None)}


def post_medians(port: int, client, url: str, body: bytes, query: str, reps: int) -> tuple[float, float]:
    """Medians of reps POST /render of body, by http.client and by httpx alternating, after
    one of each unmeasured (the server's first requests of a body: its memory is then reused)."""
    import http.client

    # Opened here: the server closes a connection left idle for 5 s.
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)

    def post():
        conn.request("POST", "/render" + query, body=body, headers={"content-type": "application/json"})
        r = conn.getresponse()
        data = r.read()
        assert r.status == 200, data[:300]

    def post_httpx():
        r = client.post(url + "/render" + query, content=body, headers={"content-type": "application/json"})
        assert r.status_code == 200, r.text[:300]
    post(), post_httpx()
    times = {post: [], post_httpx: []}
    for _ in range(reps):  # alternating
        for send, t in times.items():
            t.append(_median(send, 1))
    conn.close()
    return statistics.median(times[post]), statistics.median(times[post_httpx])


IN_PROCESS = """
import statistics, sys, time
import zraster
with open(sys.argv[1], "rb") as f:
    body = f.read()
compression, reps = int(sys.argv[2]), int(sys.argv[3])
serve = lambda: zraster.render_png(zraster.load(body), compression=compression)
serve()  # unmeasured, as the POSTs' first
times = []
for _ in range(reps):
    t = time.perf_counter()
    serve()
    times.append(time.perf_counter() - t)
print(statistics.median(times))
"""


def in_process(body: bytes, query: str, reps: int) -> float:
    """Median seconds of what the service does with body, without HTTP: zraster.load of the
    bytes, then render_png at the query's compression, in a process that has the server's
    zlib-ng preloaded, as `zraster serve` has."""
    compression = 0 if "compression=0" in query else zraster.image.PNG_COMPRESSION
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "body.json")
        with open(path, "wb") as f:
            f.write(body)
        out = subprocess.run([sys.executable, "-c", IN_PROCESS, path, str(compression), str(reps)],
                             capture_output=True, text=True, check=True, env=with_zlib_ng(os.environ))
    return float(out.stdout.strip().splitlines()[-1])


def measure(quick: bool, reps: int) -> dict:
    import httpx
    results = {"scenes": [], "scaling": [], "simd": [], "stages": [], "end_to_end": [], "reading": []}
    from bench.server import start_server
    proc, url = start_server("--max-side", "4096", "--max-triangles", "2000000", "--max-body-bytes", str(1 << 30))
    # Kept-alive connections, as a real client would use. The standard library's client
    # times the server; httpx, in Python throughout, adds its own parsing.
    port = int(url.rsplit(":", 1)[1])
    client = httpx.Client(timeout=120)
    cold = {name: cold_starts(original) for name, original in scenes(quick).items()}  # before this process grows
    try:
        for name, original in scenes(quick).items():
            doc = _jsonable(original)
            t = time.perf_counter(); json.loads(json.dumps(doc)); parse = time.perf_counter() - t
            scene = zraster.load(doc)
            gl_in = gl_inputs(doc)
            gl = Llvmpipe(gl_in)
            zraster.render(scene), gl.frame()  # warm both
            z_times, g_times = [], []
            for _ in range(reps):  # alternating
                z_times.append(_median(lambda: zraster.render(scene), 1))
                g_times.append(_median(gl.frame, 1))
            z, g = statistics.median(z_times), statistics.median(g_times)
            img_z = zraster.render_result(scene, linear=True).linear
            agree = float(np.mean(np.abs(np.clip(img_z, 0, 1) - np.clip(gl.frame(), 0, 1))))
            del gl
            cold_z, cold_b, cold_g = cold[name]
            results["scenes"].append({"scene": name, "triangles": scene.triangle_count,
                                      "pixels": scene.width * scene.height, "zraster": z, "llvmpipe": g,
                                      "cold_zraster": cold_z, "cold_zraster_base64": cold_b,
                                      "cold_llvmpipe": cold_g, "json_load": parse,
                                      "mean_abs_difference": agree})
            ones, twos = [], []
            for _ in range(reps):  # alternating, as above: drift hits both alike
                ones.append(_median(lambda: zraster.render(scene, threads=1), 1))
                twos.append(_median(lambda: zraster.render(scene, threads=2), 1))
            results["scaling"].append({"scene": name, "one": statistics.median(ones), "two": statistics.median(twos)})
            paths = {}
            for simd in ("baseline", "avx2", "avx512"):
                try:
                    zraster.render_result(scene, simd=simd)
                    paths[simd] = []
                except zraster.SceneError:
                    pass  # this CPU has no such instructions
            for _ in range(reps):  # alternating
                for simd, times in paths.items():
                    times.append(_median(lambda: zraster.render_result(scene, simd=simd), 1))
            results["simd"].append({"scene": name, "paths": {k: statistics.median(v) for k, v in paths.items()}})
            for form, body in bodies(original).items():
                for query in ("", "?compression=0") if form == "primitives" else ("",):
                    post, post_httpx = post_medians(port, client, url, body, query, reps)
                    results["end_to_end"].append({"scene": name, "body": form + (" " + query if query else ""),
                                                  "bytes": len(body), "core": z, "post_render": post,
                                                  "post_render_httpx": post_httpx,
                                                  "in_process": in_process(body, query, reps)})
                if scene.triangle_count >= 100_000 and "repeated" not in form:
                    results["stages"].append({"scene": name, "body": form, "stages": stages(body)})
        # A scene whose time is in its objects: reading each one in Python, not the core's work.
        name, doc = ("400 cubes", cubes(20, 320, 180)) if quick else \
            ("10k cubes, each its own object (120k triangles, 1920x1080)", cubes(100, 1920, 1080))
        body = json.dumps(doc).encode()
        scene = zraster.load(body)
        zraster.render(scene)
        z = _median(lambda: zraster.render(scene), reps)
        post, post_httpx = post_medians(port, client, url, body, "", reps)
        results["end_to_end"].append({"scene": name, "body": "primitives", "bytes": len(body), "core": z,
                                      "post_render": post, "post_render_httpx": post_httpx,
                                      "in_process": in_process(body, "", reps)})
        results["stages"].append({"scene": name, "body": "primitives", "stages": stages(body)})
        # Objects the bench does not choose to share: each its own inline mesh and material.
        name, wall = ("100 cubes, each its own inline mesh", cubes(10, 320, 180)) if quick else \
            ("3,025 cubes, each its own inline mesh and material (36k triangles, 1920x1080)", cubes(55, 1920, 1080))
        wall = as_meshes(wall, world=True)
        scene = zraster.load(wall)
        zraster.render(scene)
        z = _median(lambda: zraster.render(scene), reps)
        for form, binary in (("JSON lists", False), ("base64 arrays", True)):
            body = json.dumps(_jsonable(wall, binary)).encode()
            post, post_httpx = post_medians(port, client, url, body, "", reps)
            results["end_to_end"].append({"scene": name, "body": form, "bytes": len(body), "core": z,
                                          "post_render": post, "post_render_httpx": post_httpx,
                                          "in_process": in_process(body, "", reps)})
            if not binary:
                results["reading"].append({"what": f"{name}: zraster.load of its JSON text",
                                           "seconds": _median(lambda: zraster.load(body), reps)})
        surface = scenes(quick)[list(scenes(quick))[-1]]
        results["reading"].append({"what": f"{list(scenes(quick))[-1]}: zraster.load of a dict holding its numpy arrays",
                                   "seconds": _median(lambda: zraster.load(surface), reps)})
    finally:
        client.close()
        proc.terminate()
        proc.wait(10)
    results["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    def floor():  # write an RGBA8 and a float depth 1080p buffer once
        np.empty((1080, 1920, 4), np.uint8).fill(0)
        np.empty((1080, 1920), np.float32).fill(1)
    results["memset_1080p"] = _median(floor, 9)
    empty = zraster.load({"width": 1920, "height": 1080})
    results["empty_1080p"] = _median(lambda: zraster.render(empty), 9)
    image = zraster.render(scenes(False)["200 spheres scattered in depth (400k, 1920x1080)"]) if not quick else \
        zraster.render(next(iter(scenes(True).values())))
    n = max(3, reps // 2)
    results["png"] = {zlib.ZLIB_RUNTIME_VERSION: png_levels(image, n)}
    if ZLIB_NG.is_file():  # as zraster serve encodes: with the package's zlib-ng preloaded
        with tempfile.TemporaryDirectory() as tmp:
            np.save(os.path.join(tmp, "image.npy"), image)
            out = subprocess.run([sys.executable, "-c", PNG_LEVELS, os.path.join(tmp, "image.npy"), str(n)],
                                 env=with_zlib_ng(os.environ), cwd=Path(__file__).resolve().parent.parent,
                                 capture_output=True, text=True, check=True)
        version, levels = json.loads(out.stdout)
        results["png"][version] = [tuple(row) for row in levels]
    results["sweeps"] = sweeps(quick, max(3, reps // 2))
    return results


def sweeps(quick: bool, reps: int) -> dict:
    """Time against triangles (wavy surface at 512x512) and against pixels (3 spheres)."""
    out = {"triangles": [], "pixels": []}
    for n in ((2, 20, 100) if quick else (2, 7, 22, 71, 224, 707)):
        doc = _jsonable(wavy(n, 512, 512))
        scene = zraster.load(doc)
        gl = Llvmpipe(gl_inputs(doc))
        gl.frame()
        out["triangles"].append((scene.triangle_count, _median(lambda: zraster.render(scene), reps), _median(gl.frame, reps)))
        del gl
    for side in ((64, 128, 256) if quick else (256, 512, 1024, 2048, 4096)):
        doc = spheres(3, side, side, 0)
        scene = zraster.load(doc)
        gl = Llvmpipe(gl_inputs(doc))
        gl.frame()
        out["pixels"].append((side * side, _median(lambda: zraster.render(scene), reps), _median(gl.frame, reps)))
        del gl
    return out


def _mb(n) -> str:
    return "" if n is None else f"{n / 1e6:.1f}"


def report(r: dict) -> str:
    lines = ["| scene | triangles | zraster frame ms | llvmpipe frame ms | ratio | zraster cold ms | llvmpipe cold ms | cold ratio "
             "| zraster cold from base64 ms | its ratio | json.loads ms | mean abs diff |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for s in r["scenes"]:
        lines.append(f"| {s['scene']} | {s['triangles']} | {s['zraster'] * 1e3:.1f} | {s['llvmpipe'] * 1e3:.1f} | "
                     f"{s['zraster'] / s['llvmpipe']:.2f} | {s['cold_zraster'] * 1e3:.0f} | {s['cold_llvmpipe'] * 1e3:.0f} | "
                     f"{s['cold_zraster'] / s['cold_llvmpipe']:.2f} | {s['cold_zraster_base64'] * 1e3:.0f} | "
                     f"{s['cold_zraster_base64'] / s['cold_llvmpipe']:.2f} | {s['json_load'] * 1e3:.0f} | {s['mean_abs_difference']:.4f} |")
    lines += ["", "| scene | 1 thread ms | 2 threads ms | speed-up |", "| --- | ---: | ---: | ---: |"]
    lines += [f"| {s['scene']} | {s['one'] * 1e3:.1f} | {s['two'] * 1e3:.1f} | {s['one'] / s['two']:.2f} |" for s in r["scaling"]]
    names = ["baseline", "avx2", "avx512"]
    lines += ["", "| scene | " + " | ".join(f"{p} ms" for p in names) + " |", "| --- |" + " ---: |" * len(names)]
    for s in r["simd"]:
        lines.append(f"| {s['scene']} | " + " | ".join(f"{s['paths'][p] * 1e3:.1f}" if p in s["paths"] else "n/a"
                                                      for p in names) + " |")
    lines += ["", "POST /render to `zraster serve`, each client over one kept-alive HTTP connection: the scene as a "
                  "client sends it (primitives, or written out as meshes in JSON lists or base64 arrays: each sphere the primitive's mesh placed by its matrix, which the service reads once, or, no mesh repeated, each its own mesh in the world), PNG at the "
                  f"default zlib level {zraster.image.PNG_COMPRESSION} (zlib-ng, which the service preloads) unless "
                  "`?compression=0` (stored: ~10x the bytes). Medians of --reps requests "
                  "after one unmeasured, the two clients alternating. The ratio is the standard library's "
                  "`http.client`, which leaves the time to the server; httpx, written in Python throughout, adds its "
                  "own parsing of the request and the response. The core frame is the first table's (a frame timed "
                  "right after a request runs slower, as the server winds down, so alternating them would flatter "
                  "the ratio). 'In process' is what the service does with the body without HTTP: `zraster.load` of "
                  "the same bytes, then `render_png`, in a process with the server's zlib-ng; POST over it is what "
                  "HTTP and the server add.",
              "", "| scene | body | size MB | POST /render (JSON in, PNG out) ms | with httpx ms | core frame ms | ratio "
                  "| in process ms | POST / in process |",
              "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for s in r["end_to_end"]:
        lines.append(f"| {s['scene']} | {s['body']} | {s['bytes'] / 1e6:.1f} | {s['post_render'] * 1e3:.0f} | "
                     f"{s['post_render_httpx'] * 1e3:.0f} | {s['core'] * 1e3:.1f} | {s['post_render'] / s['core']:.2f} | "
                     f"{s['in_process'] * 1e3:.0f} | {s['post_render'] / s['in_process']:.2f} |")
    lines += ["", "Reading a scene in process, medians of --reps loads:", "", "| what | ms |", "| --- | ---: |"]
    lines += [f"| {s['what']} | {s['seconds'] * 1e3:.1f} |" for s in r["reading"]]
    for s in r["stages"]:
        lines += ["", f"Stages of {s['scene']}, sent as {s['body']} (in process, medians of 5 renders; memory of parse + validate: "
                      "how much loading the body raises a fresh process's peak resident memory, the scene's arrays "
                      "and the reader's parser included; of encoding: what tracemalloc sees Python allocate, not OpenImageIO's own buffers):", "",
                  "| stage | ms | memory MB |", "| --- | ---: | ---: |"]
        lines += [f"| {stage} | {sec * 1e3:.1f} | {_mb(mem)} |" for stage, (sec, mem) in s["stages"].items()]
    lines += ["", f"Peak resident memory of the benchmark process: {r['peak_rss_mb']:.0f} MB.",
              "", f"PNG of the 1080p frame by OpenImageIO, zlib level against time and size (the default is "
                  f"{zraster.image.PNG_COMPRESSION}), with the system's zlib and with the package's zlib-ng, which "
                  "`zraster serve` preloads:",
              "", "| level | " + " | ".join(f"{v} ms | kB" for v in r["png"]) + " |",
              "| ---: |" + " ---: | ---: |" * len(r["png"])]
    rows = zip(*r["png"].values())
    lines += [f"| {row[0][0]} | " + " | ".join(f"{sec * 1e3:.1f} | {size / 1e3:.0f}" for _, sec, size in row) + " |"
              for row in rows]
    lines += ["", f"Empty 1920x1080 scene: {r['empty_1080p'] * 1e3:.2f} ms; allocating and zeroing an RGBA8 + float "
                  f"depth 1080p buffer (numpy): {r['memset_1080p'] * 1e3:.2f} ms; ratio {r['empty_1080p'] / r['memset_1080p']:.1f}."]
    return "\n".join(lines)

def plot(r: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, label in ((axes[0], "triangles", "triangles (wavy surface, 512x512)"),
                           (axes[1], "pixels", "pixels (3 lit spheres)")):
        xs = [p[0] for p in r["sweeps"][key]]
        ax.loglog(xs, [p[1] * 1e3 for p in r["sweeps"][key]], "o-", label="zraster")
        ax.loglog(xs, [p[2] * 1e3 for p in r["sweeps"][key]], "s--", label="llvmpipe")
        ax.set_xlabel(label)
        ax.set_ylabel("frame time (ms, median)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle("zraster against Mesa llvmpipe, same machine, same run")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.speed")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--reps", type=int, default=7)
    p.add_argument("--out", type=Path, default=Path("build"),
                   help="write DIR/performance.md and DIR/images/speed.png (default build/; docs updates the tracked ones)")
    args = p.parse_args(argv)
    r = measure(args.quick, args.reps)
    text = report(r)
    print(text)
    plot(r, args.out / "images" / "speed.png")
    cmd = "python -m bench.speed" + (" --quick" if args.quick else "") + f" --reps {args.reps} --out {args.out}"
    path = args.out / "performance.md"
    sweep = path.read_text().partition(SWEEP_SECTION)[1:] if path.is_file() else ("", "")
    path.write_text(
        f"# Performance: zraster against llvmpipe\n\nMade by `{cmd}` on the project's 2-core machine, both "
        "renderers in one run, alternating; medians. Absolute times drift on shared machines: read the ratios.\n"
        "llvmpipe draws the same world-space triangles with back-face culling and a GLSL shader of the scene "
        "format's Blinn-Phong lighting into a float color + depth framebuffer, readback included; zraster renders "
        "the loaded Scene to 8-bit RGB on all cores. 'mean abs diff' compares the two images (linear, clamped) "
        "as a check that both drew the same thing. A cold start is a fresh process with Python and numpy up and "
        "the scene in memory as arrays (zraster: its document, primitives as they are and meshes as numpy arrays, "
        "as a caller of the Python bindings holds them; llvmpipe: its world-space vertex arrays), timed from "
        "importing the renderer to the first frame; 'zraster cold from base64' starts from the document with "
        "its mesh arrays in base64 instead, and so also decodes them. Every process "
        "runs with OPENBLAS_NUM_THREADS=1: "
        "without it numpy's OpenBLAS pool spins for ~0.1 s after numpy starts, on the cores a first render "
        "needs.\n\n"
        f"![time against triangles and pixels](images/speed.png)\n\n{text}\n" + ("\n" if sweep[0] else "") + "".join(sweep))
    print(f"wrote {args.out / 'performance.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
