"""zraster against Mesa's llvmpipe on the same CPU, in the same run.

    python -m bench.speed [--reps N] [--quick] [--out DIR]

Needs the `speed` extra (moderngl) and Debian's libegl1, libegl-mesa0, libgl1-mesa-dri.
For each scene it alternates zraster (the core's frame: a loaded Scene rendered to RGB8,
all cores) and llvmpipe (one draw of the same triangles with a GLSL shader of the scene
format's lighting, float color + depth, readback included), repeats, and prints medians
and ratios; then a cold first frame of each in a fresh process, zraster's thread scaling,
and POST /render end to end over real HTTP. With --out it writes DIR/performance.md and
DIR/images/speed.png (time against triangles and against pixels, log-log).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import zraster

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import reference  # noqa: E402  (its look_at and perspective, the same matrices as glm's)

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
uniform vec4 light_where[8];   // w = 1: point position; w = 0: direction toward the light
uniform vec3 light_intensity[8];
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


def _world_arrays(doc: dict):
    """Positions, normals and per-vertex material of every object, in world space."""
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
    return scene, np.vstack(parts).astype("f4"), np.vstack(index).astype("u4")


class Llvmpipe:
    def __init__(self, doc: dict):
        import moderngl
        self.ctx = moderngl.create_standalone_context(backend="egl")
        scene, vertices, index = _world_arrays(doc)
        self.scene = scene
        self.program = self.ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT)
        vbo = self.ctx.buffer(vertices.tobytes())
        ibo = self.ctx.buffer(index.tobytes())
        self.vao = self.ctx.vertex_array(self.program, [(vbo, "3f 3f 3f 4f", "in_pos", "in_normal", "in_color", "in_k")],
                                         index_buffer=ibo)
        W, H = scene.width, scene.height
        self.fbo = self.ctx.framebuffer(color_attachments=[self.ctx.texture((W, H), 4, dtype="f4")],
                                        depth_attachment=self.ctx.depth_texture((W, H)))
        cam = scene.camera
        vp = reference.perspective(cam.fov_y_deg, W / H, cam.near, cam.far) @ reference.look_at(
            np.array(cam.eye), np.array(cam.target), np.array(cam.up))
        self.program["view_proj"].write(vp.T.astype("f4").tobytes())
        self.program["eye"].value = tuple(cam.eye)
        self.program["ambient"].value = tuple(scene.ambient)
        where, inten = [], []
        for l in scene.lights:
            if l.type == "directional":
                d = -np.asarray(l.direction) / np.linalg.norm(l.direction)
                where.append((*d, 0.0))
            else:
                where.append((*l.position, 1.0))
            inten.append(tuple(l.intensity))
        self.program["n_lights"].value = len(where)
        if where:
            self.program["light_where"].write(np.array(where + [(0, 0, 0, 0)] * (8 - len(where)), "f4").tobytes())
            self.program["light_intensity"].write(np.array(inten + [(0, 0, 0)] * (8 - len(inten)), "f4").tobytes())
        self.ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)

    def frame(self) -> np.ndarray:
        self.fbo.use()
        bg = self.scene.background
        self.fbo.clear(*bg, 1.0, depth=1.0)
        self.vao.render()
        data = self.fbo.read(components=3, dtype="f4")
        W, H = self.scene.width, self.scene.height
        return np.frombuffer(data, "f4").reshape(H, W, 3)[::-1]


# ---- measurements -------------------------------------------------------------------

def _median(f, reps: int) -> float:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


COLD_ZRASTER = """
import json, sys, time
t = time.perf_counter()
import numpy as np, zraster
doc = json.load(open(sys.argv[1]))
zraster.render(doc)
print(time.perf_counter() - t)
"""

COLD_LLVMPIPE = """
import json, sys, time
t = time.perf_counter()
sys.path.insert(0, sys.argv[2])
from bench.speed import Llvmpipe
Llvmpipe(json.load(open(sys.argv[1]))).frame()
print(time.perf_counter() - t)
"""


def _cold(code: str, path: str) -> float:
    root = str(Path(__file__).resolve().parent.parent)
    out = subprocess.run([sys.executable, "-c", code, path, root], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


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


def measure(quick: bool, reps: int) -> dict:
    import httpx
    results = {"scenes": [], "scaling": [], "end_to_end": []}
    from bench.server import start_server
    proc, url = start_server("--max-side", "4096", "--max-triangles", "2000000")
    client = httpx.Client(timeout=120)  # one kept-alive connection, as a real client would use
    try:
        for name, original in scenes(quick).items():
            doc = _jsonable(original)
            body = json.dumps(doc).encode()
            binary_body = json.dumps(_jsonable(original, binary=True)).encode()
            t = time.perf_counter(); json.loads(body); parse = time.perf_counter() - t
            scene = zraster.load(doc)
            gl = Llvmpipe(doc)
            zraster.render(scene), gl.frame()  # warm both
            z_times, g_times = [], []
            for _ in range(reps):  # alternating
                z_times.append(_median(lambda: zraster.render(scene), 1))
                g_times.append(_median(gl.frame, 1))
            z, g = statistics.median(z_times), statistics.median(g_times)
            img_z = zraster.render_result(scene, linear=True).linear
            agree = float(np.mean(np.abs(np.clip(img_z, 0, 1) - np.clip(gl.frame(), 0, 1))))
            with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
                json.dump(doc, f)
            cold_z = statistics.median(_cold(COLD_ZRASTER, f.name) for _ in range(3))
            cold_g = statistics.median(_cold(COLD_LLVMPIPE, f.name) for _ in range(3))
            def post(data):
                return _median(lambda: client.post(url + "/render", content=data,
                                                   headers={"content-type": "application/json"}), max(3, reps // 2))
            e2e = post(body)
            e2e_binary = post(binary_body) if binary_body != body else None
            os.unlink(f.name)
            one = _median(lambda: zraster.render(scene, threads=1), max(3, reps // 2))
            two = _median(lambda: zraster.render(scene, threads=2), max(3, reps // 2))
            results["scenes"].append({"scene": name, "triangles": scene.triangle_count,
                                      "pixels": scene.width * scene.height, "zraster": z, "llvmpipe": g,
                                      "cold_zraster": cold_z, "cold_llvmpipe": cold_g, "json_load": parse,
                                      "mean_abs_difference": agree})
            results["scaling"].append({"scene": name, "one": one, "two": two})
            results["end_to_end"].append({"scene": name, "post_render": e2e, "post_render_binary": e2e_binary, "core": z,
                                          "json_bytes": len(body), "binary_bytes": len(binary_body)})
            del gl
    finally:
        client.close()
        proc.terminate()
        proc.wait(10)
    def floor():  # write an RGBA8 and a float depth 1080p buffer once
        np.empty((1080, 1920, 4), np.uint8).fill(0)
        np.empty((1080, 1920), np.float32).fill(1)
    results["memset_1080p"] = _median(floor, 9)
    empty = zraster.load({"width": 1920, "height": 1080})
    results["empty_1080p"] = _median(lambda: zraster.render(empty), 9)
    results["sweeps"] = sweeps(quick, max(3, reps // 2))
    return results


def sweeps(quick: bool, reps: int) -> dict:
    """Time against triangles (wavy surface at 512x512) and against pixels (3 spheres)."""
    out = {"triangles": [], "pixels": []}
    for n in ((2, 20, 100) if quick else (2, 7, 22, 71, 224, 707)):
        doc = _jsonable(wavy(n, 512, 512))
        scene = zraster.load(doc)
        gl = Llvmpipe(doc)
        gl.frame()
        out["triangles"].append((scene.triangle_count, _median(lambda: zraster.render(scene), reps), _median(gl.frame, reps)))
    for side in ((64, 128, 256) if quick else (256, 512, 1024, 2048, 4096)):
        doc = spheres(3, side, side, 0)
        scene = zraster.load(doc)
        gl = Llvmpipe(doc)
        gl.frame()
        out["pixels"].append((side * side, _median(lambda: zraster.render(scene), reps), _median(gl.frame, reps)))
    return out


def report(r: dict) -> str:
    lines = ["| scene | triangles | zraster frame ms | llvmpipe frame ms | ratio | zraster cold ms | llvmpipe cold ms | cold ratio | json.loads ms | mean abs diff |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for s in r["scenes"]:
        lines.append(f"| {s['scene']} | {s['triangles']} | {s['zraster'] * 1e3:.1f} | {s['llvmpipe'] * 1e3:.1f} | "
                     f"{s['zraster'] / s['llvmpipe']:.2f} | {s['cold_zraster'] * 1e3:.0f} | {s['cold_llvmpipe'] * 1e3:.0f} | "
                     f"{s['cold_zraster'] / s['cold_llvmpipe']:.2f} | {s['json_load'] * 1e3:.0f} | {s['mean_abs_difference']:.4f} |")
    lines += ["", "| scene | 1 thread ms | 2 threads ms | speed-up |", "| --- | ---: | ---: | ---: |"]
    lines += [f"| {s['scene']} | {s['one'] * 1e3:.1f} | {s['two'] * 1e3:.1f} | {s['one'] / s['two']:.2f} |" for s in r["scaling"]]
    lines += ["", "| scene | body | POST /render (JSON in, PNG out) ms | core frame ms | ratio |",
              "| --- | --- | ---: | ---: | ---: |"]
    for s in r["end_to_end"]:
        lines.append(f"| {s['scene']} | JSON lists, {s['json_bytes'] / 1e6:.1f} MB | {s['post_render'] * 1e3:.0f} | "
                     f"{s['core'] * 1e3:.1f} | {s['post_render'] / s['core']:.1f} |")
        if s["post_render_binary"] is not None:
            lines.append(f"| {s['scene']} | base64 arrays, {s['binary_bytes'] / 1e6:.1f} MB | {s['post_render_binary'] * 1e3:.0f} | "
                         f"{s['core'] * 1e3:.1f} | {s['post_render_binary'] / s['core']:.1f} |")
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
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    r = measure(args.quick, args.reps)
    text = report(r)
    print(text)
    if args.out:
        plot(r, args.out / "images" / "speed.png")
        cmd = "python -m bench.speed" + (" --quick" if args.quick else "") + f" --reps {args.reps} --out {args.out}"
        (args.out / "performance.md").write_text(
            f"# Performance: zraster against llvmpipe\n\nMade by `{cmd}` on the project's 2-core machine, both "
            "renderers in one run, alternating; medians. Absolute times drift on shared machines: read the ratios.\n"
            "llvmpipe draws the same world-space triangles with back-face culling and a GLSL shader of the scene "
            "format's Blinn-Phong lighting into a float color + depth framebuffer, readback included; zraster renders "
            "the loaded Scene to 8-bit RGB on all cores. 'mean abs diff' compares the two images (linear, clamped) "
            "as a check that both drew the same thing.\n\n"
            f"![time against triangles and pixels](images/speed.png)\n\n{text}\n")
        print(f"wrote {args.out / 'performance.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
