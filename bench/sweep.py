"""zraster against Mesa's llvmpipe along knobs the benchmark does not choose.

    python -m bench.sweep [--quick] [--reps N] [--out DIR]
    python -m bench.sweep --hash [--quick]

A base scene -- a wall of 10,000 tiles (125 x 80), each a slightly bulged patch of 2 x 2
quads placed by translate/rotate/scale, 100 materials, one point light, filling a
1280x720 view -- and, one knob at a time, scenes that differ from it in one respect:
materials, screen coverage, overdraw, triangle size, transforms, how meshes are written,
lights, samples, encoding -- and a few scenes that turn several knobs at once. For each
point it alternates zraster's warm frame (a loaded Scene to RGB8, all cores) and
llvmpipe's (bench.speed's: the same world-space triangles, readback included), --reps times, and prints the ratio of the medians beside the range of
the pairs' ratios (how noisy the run was); for a few points also a cold first frame of
each in a fresh process (bench.speed.cold_starts). Then per knob the worst and the median
ratio. With --out DIR it writes the tables as the sweep section at the end of
DIR/performance.md and its plot as DIR/images/sweep.png (build/ by default, docs/ for the
tracked ones).

--hash renders every point in linear and in sRGB encoding and prints each image's SHA-256
(no timing, no llvmpipe): the same list before and after a change to the core is the
proof that no image moved.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as bench.speed: no spinning BLAS pool
import numpy as np  # noqa: E402

import zraster  # noqa: E402

from bench import speed  # noqa: E402

SECTION = speed.SWEEP_SECTION
FOV_Y_DEG = 50.0
EYE_DISTANCE = 10.0


@dataclass(frozen=True)
class Point:
    """One scene of the sweep: the base scene's values unless a knob changes one."""
    materials: int = 100
    coverage: float = 1.0      # share of the screen's area the wall covers
    layers: int = 1            # walls one behind the other, each covering the same pixels
    grid: tuple = (125, 80)    # tiles across and down
    quads: int = 2             # quads along a tile's side
    transform: str = "trs"     # "trs" or "matrix"
    meshes: str = "shared"     # "shared" (one named mesh), "own" (each tile its own copy), "world"
    light: str = "point"       # "point", "directional" or "area"
    lights: int = 1
    samples: int = 1
    encoding: str = "linear"


BASE = Point()


def knobs() -> dict[str, list[tuple[str, Point]]]:
    """The sweep: per knob, (label, point) with one field changed from BASE."""
    return {
        "materials": [(f"{m:,}", replace(BASE, materials=m)) for m in (1, 100, 10_000)],
        "screen coverage": [(f"{c:.0%}", replace(BASE, coverage=c)) for c in (1 / 16, 1 / 4, 1.0)],
        "overdraw": [(f"{n} wall{'s' if n > 1 else ''}", replace(BASE, layers=n)) for n in (1, 2, 4, 8)],
        "triangle size": [("2 triangles, full screen", replace(BASE, grid=(1, 1), quads=1)),
                          ("16x9 tiles of 1 quad", replace(BASE, grid=(16, 9), quads=1)),
                          ("tiles of 1 quad", replace(BASE, quads=1)),
                          ("tiles of 2x2 quads", BASE),
                          ("tiles of 8x8 quads", replace(BASE, quads=8))],
        "transforms": [("translate/rotate/scale", BASE), ("4x4 matrix", replace(BASE, transform="matrix"))],
        "meshes": [("one named mesh, shared", BASE), ("each tile its own mesh", replace(BASE, meshes="own")),
                   ("each its own, in world space", replace(BASE, meshes="world"))],
        "lights": [(f"{n} {kind}", replace(BASE, light=kind, lights=n))
                   for kind in ("point", "directional", "area") for n in (1, 8, 32)],
        "samples": [(str(n), replace(BASE, samples=n)) for n in (1, 4, 16)],
        "encoding": [("linear", BASE), ("srgb", replace(BASE, encoding="srgb"))],
    }


# Scenes that turn several knobs at once, as scenes that were not written for the sweep do:
# a wall of cubes each its own material, lit by 5 lights, 4 samples, sRGB; 200 patches, each
# its own mesh and material, under 2 lights.
COMBINED = [("3,000 tiles, own materials, 5 lights, 4 samples, srgb",
             replace(BASE, grid=(60, 50), quads=1, materials=3000, lights=5, samples=4, encoding="srgb")),
            ("200 patches of 8x8 quads, own meshes and materials, 2 lights",
             replace(BASE, grid=(20, 10), quads=8, materials=200, meshes="own", lights=2))]


def points() -> list[tuple[str, str, Point]]:
    """(knob, label, point) of every knob's points, then the combined ones."""
    return [(knob, label, p) for knob, pts in knobs().items() for label, p in pts] + \
        [("combined", label, p) for label, p in COMBINED]


# Points that also get a cold first frame: the base, and the ones a cold start may feel most.
COLD = {("materials", "100"), ("materials", "10,000"), ("triangle size", "tiles of 8x8 quads"),
        ("lights", "32 point"), ("combined", COMBINED[0][0])}
COLD_QUICK = {("materials", "100")}


def tile(quads: int) -> dict:
    """A unit patch of quads x quads, bulged toward +z so normals vary, with its exact normals."""
    n = quads + 1
    s = np.linspace(0.0, 1.0, n)
    X, Y = np.meshgrid(s, s)
    x, y = X.ravel(), Y.ravel()
    bulge = 0.15
    z = bulge * np.sin(np.pi * x) * np.sin(np.pi * y)
    normals = np.c_[-bulge * np.pi * np.cos(np.pi * x) * np.sin(np.pi * y),
                    -bulge * np.pi * np.sin(np.pi * x) * np.cos(np.pi * y), np.ones(n * n)]
    a = (np.arange(quads)[None, :] + n * np.arange(quads)[:, None]).ravel()
    triangles = np.concatenate([np.c_[a, a + 1, a + n + 1], np.c_[a, a + n + 1, a + n]]).astype(np.uint32)
    return {"positions": np.c_[x, y, z], "triangles": triangles, "normals": normals}


def materials(count: int) -> list[dict]:
    rng = np.random.default_rng(3)
    return [{"color": [float(c) for c in rng.uniform(0.2, 1.0, 3)], "ks": 0.3,
             "ns": int(rng.choice([8, 16, 32, 64]))} for _ in range(count)]


def lights(kind: str, count: int) -> list[dict]:
    """count lights of a kind in front of the wall, their intensities summing to 0.9."""
    out = []
    for i in range(count):
        angle = 2 * np.pi * (i + 0.25) / count
        at = [3.0 * np.cos(angle), 2.0 * np.sin(angle), 0.6 * EYE_DISTANCE]
        share = 0.9 / count
        if kind == "point":
            out.append({"type": "point", "position": at, "intensity": share})
        elif kind == "directional":
            out.append({"type": "directional", "direction": [-v for v in at], "intensity": share})
        else:
            out.append({"type": "area", "position": at, "u": [1.0, 0.0, 0.0], "v": [0.0, 1.0, 0.0],
                        "samples": [2, 2], "intensity": share})
    return out


def trs_matrix(translate, rotate_deg, scale) -> np.ndarray:
    """T * Rz * Ry * Rx * S, the scene format's composition."""
    rx, ry, rz = np.radians(rotate_deg)
    c, s = np.cos, np.sin
    Rx = np.array([[1, 0, 0], [0, c(rx), -s(rx)], [0, s(rx), c(rx)]])
    Ry = np.array([[c(ry), 0, s(ry)], [0, 1, 0], [-s(ry), 0, c(ry)]])
    Rz = np.array([[c(rz), -s(rz), 0], [s(rz), c(rz), 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3] = Rz @ Ry @ Rx @ np.diag(scale)
    m[:3, 3] = translate
    return m


def wall_objects(p: Point, aspect: float, depth: float, mesh, palette: list[dict], rng) -> list[dict]:
    """One wall of tiles at z = -depth, filling p.coverage of the screen's area."""
    gx, gy = p.grid
    height = 2 * (EYE_DISTANCE + depth) * np.tan(np.radians(FOV_Y_DEG / 2)) * np.sqrt(p.coverage)
    width = height * aspect
    cw, ch = width / gx, height / gy
    objects = []
    for j in range(gy):
        for i in range(gx):
            translate = [-width / 2 + i * cw, -height / 2 + j * ch, -depth]
            rotate = [float(v) for v in rng.uniform(-8, 8, 2)] + [0.0]
            scale = [cw, ch, min(cw, ch)]
            if p.transform == "trs":
                transform = {"translate": translate, "rotate_deg": rotate, "scale": scale}
            else:
                transform = trs_matrix(translate, rotate, scale).tolist()
            objects.append({"mesh": mesh, "transform": transform, "material": palette[len(objects) % len(palette)]})
    return objects


def scene(p: Point, width: int, height: int) -> dict:
    """The scene of a point: the walls farthest first, so that llvmpipe's depth test cannot
    spare it the shading of the walls behind (zraster shades the nearest sample only)."""
    rng = np.random.default_rng(4)
    palette = materials(p.materials)
    mesh = tile(p.quads)
    objects = []
    for layer in reversed(range(p.layers)):
        objects += wall_objects(p, width / height, 0.3 * EYE_DISTANCE * layer,
                                "tile" if p.meshes == "shared" else mesh, palette, rng)
    doc = {"width": width, "height": height, "ambient": 0.1, "background": [0.05, 0.05, 0.08],
           "camera": {"eye": [0, 0, EYE_DISTANCE], "fov_y_deg": FOV_Y_DEG, "near": 0.5, "far": 100},
           "lights": lights(p.light, p.lights), "objects": objects,
           "render": {"samples": p.samples, "encoding": p.encoding}}
    if p.meshes == "shared":
        doc["meshes"] = {"tile": mesh}
    elif p.meshes == "own":
        for o in objects:
            o["mesh"] = {k: v.copy() for k, v in mesh.items()}
    else:
        doc = speed.as_meshes(doc, world=True)
    return doc


def size(quick: bool) -> tuple[int, int]:
    return (480, 270) if quick else (1280, 720)


def gl_frame_inputs(doc: dict, samples: int) -> dict:
    """llvmpipe's arrays; with n x n samples a pixel it draws n times the width and height,
    shading every sample as zraster does (its box filter is left out, in llvmpipe's favour)."""
    gl = speed.gl_inputs(doc)
    gl["size"] = gl["size"] * {1: 1, 4: 2, 16: 4}[samples]
    return gl


def measure_point(doc: dict, samples: int, reps: int) -> dict:
    loaded = zraster.load(doc)
    gl = speed.Llvmpipe(gl_frame_inputs(doc, samples))
    zraster.render(loaded)
    gl.frame()
    z, g = [], []
    for _ in range(reps):  # alternating: drift on a shared machine hits both alike
        t = time.perf_counter()
        zraster.render(loaded)
        z.append(time.perf_counter() - t)
        t = time.perf_counter()
        gl.frame()
        g.append(time.perf_counter() - t)
    gl.ctx.release()
    pairs = [a / b for a, b in zip(z, g)]
    out = {"triangles": loaded.triangle_count, "zraster": statistics.median(z), "llvmpipe": statistics.median(g),
           "pair_low": min(pairs), "pair_high": max(pairs)}
    if loaded.triangle_count >= SCALING_TRIANGLES:
        one, all_cores = alternate(reps, lambda: zraster.render(loaded, threads=1), lambda: zraster.render(loaded))
        out["speedup"] = statistics.median(one) / statistics.median(all_cores)
    return out


# Points of this many triangles or more also get the speed-up from one thread to all cores.
SCALING_TRIANGLES = 100_000


def alternate(reps: int, *calls) -> list[list[float]]:
    """Each call's times over reps alternating rounds, after one unmeasured round."""
    for call in calls:
        call()
    times = [[] for _ in calls]
    for _ in range(reps):
        for call, mine in zip(calls, times):
            t = time.perf_counter()
            call()
            mine.append(time.perf_counter() - t)
    return times


def light_cost(width: int, height: int, reps: int) -> dict:
    """What a sample costs per point light, on one thread: the base scene with 8 point lights
    against it with 1, per sample shaded and added light; beside it, what the square roots and
    divisions of that lighting need alone (normalizing L and H: two of each per sample and
    light), timed as numpy's vector loops over arrays in cache."""
    one, eight = (zraster.load(scene(replace(BASE, lights=n), width, height)) for n in (1, 8))
    samples = zraster.render_result(one).stats.samples_shaded
    t1, t8 = alternate(reps, lambda: zraster.render(one, threads=1), lambda: zraster.render(eight, threads=1))
    x = np.random.default_rng(5).uniform(0.5, 2.0, 1 << 14)
    out = np.empty_like(x)
    sqrt_t, div_t = alternate(max(reps, 50), lambda: np.sqrt(x, out=out), lambda: np.divide(1.0, x, out=out))
    need = 2 * (min(sqrt_t) + min(div_t)) / x.size
    return {"per_sample_light": (statistics.median(t8) - statistics.median(t1)) / (7 * samples), "needed": need}


def measure(quick: bool, reps: int) -> list[dict]:
    width, height = size(quick)
    cold = COLD_QUICK if quick else COLD
    rows = []
    for knob, label, p in points():
        doc = scene(p, width, height)
        row = {"knob": knob, "point": label, **measure_point(doc, p.samples, reps)}
        if (knob, label) in cold:
            cz, _, cg = speed.cold_starts(doc)
            row["cold"] = cz / cg
        rows.append(row)
        print(f"  {knob}: {label}: {row['zraster'] / row['llvmpipe']:.2f}", file=sys.stderr, flush=True)
    return rows, light_cost(width, height, reps)


def report(rows: list[dict], light: dict) -> str:
    lines = ["| knob | point | triangles | zraster ms | llvmpipe ms | ratio | pairs' ratios | cold ratio "
             "| 1 thread / all |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        cold = f"{r['cold']:.2f}" if "cold" in r else ""
        speedup = f"{r['speedup']:.2f}" if "speedup" in r else ""
        lines.append(f"| {r['knob']} | {r['point']} | {r['triangles']:,} | {r['zraster'] * 1e3:.1f} | "
                     f"{r['llvmpipe'] * 1e3:.1f} | {r['zraster'] / r['llvmpipe']:.2f} | "
                     f"{r['pair_low']:.2f}-{r['pair_high']:.2f} | {cold} | {speedup} |")
    lines += ["", "| knob | worst ratio | at | median ratio |", "| --- | ---: | --- | ---: |"]
    for knob in dict.fromkeys(r["knob"] for r in rows):
        mine = [r for r in rows if r["knob"] == knob]
        worst = max(mine, key=lambda r: r["zraster"] / r["llvmpipe"])
        lines.append(f"| {knob} | {worst['zraster'] / worst['llvmpipe']:.2f} | {worst['point']} | "
                     f"{statistics.median(r['zraster'] / r['llvmpipe'] for r in mine):.2f} |")
    spread = statistics.median((r["pair_high"] - r["pair_low"]) / (r["zraster"] / r["llvmpipe"]) for r in rows)
    lines += ["", f"Noise: the median point's pairs' ratios spread over {spread:.0%} of its ratio.",
              "", f"Lighting, one thread: {light['per_sample_light'] * 1e9:.2f} ns per sample and point light (the "
              f"base with 8 point lights against 1), where its two square roots and two divisions alone need "
              f"{light['needed'] * 1e9:.2f} ns: {light['per_sample_light'] / light['needed']:.2f} times that."]
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    """Each point's warm ratio, its pairs' range and its cold ratio, against the targets."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 0.28 * len(rows) + 1.2))
    y = np.arange(len(rows))[::-1]
    ratio = np.array([r["zraster"] / r["llvmpipe"] for r in rows])
    spread = np.array([[q - r["pair_low"], r["pair_high"] - q] for r, q in zip(rows, ratio)]).T
    ax.barh(y, ratio, xerr=spread, color="tab:blue", alpha=0.8, error_kw={"lw": 1, "alpha": 0.6},
            label="warm frame (pairs' range)")
    cold = [(yi, r["cold"]) for yi, r in zip(y, rows) if "cold" in r]
    if cold:
        ax.plot([c for _, c in cold], [yi for yi, _ in cold], "D", color="tab:orange", label="cold first frame")
    for x, style, label in ((0.35, "--", "target 0.35"), (0.25, ":", "goal 0.25")):
        ax.axvline(x, color="black", ls=style, lw=1, label=label)
    ax.set_yticks(y, [f"{r['knob']}: {r['point']}" for r in rows], fontsize=8)
    ax.set_xlabel("zraster's frame / llvmpipe's (median; lower is faster)")
    ax.set_xlim(0, max(1.0, float(ratio.max()) * 1.1))
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.suptitle("zraster against Mesa llvmpipe along the sweep's knobs")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def section(text: str, command: str, quick: bool) -> str:
    width, height = size(quick)
    return (f"{SECTION}\n\nMade by `{command}`: a base scene and, one knob at a time, scenes that differ from it "
            f"in one respect, at {width}x{height}. The base is a wall of 125 x 80 tiles filling the view, each a "
            "slightly bulged patch of 2 x 2 quads (80,000 triangles) placed by translate/rotate/scale from one "
            "named mesh, 100 materials (neighbours differ), one point light, 1 sample, linear. Overdraw stacks "
            "walls farthest first, each covering the same pixels; lights are spread in front of the wall (an "
            "area light is 2 x 2 points); with 4 or 16 samples llvmpipe draws at 2 or 4 times the width and "
            "height (every sample shaded, as zraster does; its box filter is not timed). The ratio is zraster's "
            "warm frame over llvmpipe's, medians of the alternating runs; 'pairs' ratios' is the range of the "
            "runs' own ratios; 'combined' scenes turn several knobs at once; a cold ratio is bench.speed's cold first frame (fresh processes, medians of 5); "
            f"'1 thread / all' is a frame on one thread over one on every core, for the points of "
            f"{SCALING_TRIANGLES:,} triangles or more.\n\n"
            "![each point's ratio against llvmpipe](images/sweep.png)\n\n"
            f"{text}\n")


def write_section(path: Path, body: str) -> None:
    """The sweep's section replaces an earlier one at the end of the file, or is appended."""
    old = path.read_text() if path.is_file() else ""
    kept = old.split(SECTION)[0].rstrip("\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text((kept + "\n\n" if kept else "") + body)


def hashes(quick: bool) -> list[tuple[str, str]]:
    """(name, SHA-256 of the RGB8 image) of every point, in linear and in sRGB encoding."""
    width, height = size(quick)
    out = []
    for knob, label, p in points():
        for encoding in ("linear", "srgb"):
            image = zraster.render(scene(replace(p, encoding=encoding), width, height))
            out.append((f"{width}x{height} {knob}: {label} ({encoding})",
                        hashlib.sha256(np.ascontiguousarray(image).tobytes()).hexdigest()))
    return out


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.sweep")
    p.add_argument("--quick", action="store_true", help="480x270, 3 reps, one cold point: under 2 minutes")
    p.add_argument("--reps", type=int, default=None, help="alternating runs per point (default 7, 3 with --quick)")
    p.add_argument("--out", type=Path, default=Path("build"),
                   help="write the sweep section of DIR/performance.md (default build/; docs updates the tracked one)")
    p.add_argument("--hash", action="store_true", help="print every point's image hash instead of timing")
    args = p.parse_args(argv)
    if args.hash:
        for name, digest in hashes(args.quick):
            print(digest, name)
        return 0
    reps = args.reps or (3 if args.quick else 7)
    rows, light = measure(args.quick, reps)
    text = report(rows, light)
    print(text)
    plot(rows, args.out / "images" / "sweep.png")
    command = "python -m bench.sweep" + (" --quick" if args.quick else "") + f" --reps {reps} --out {args.out}"
    write_section(args.out / "performance.md", section(text, command, args.quick))
    print(f"wrote {args.out / 'performance.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
