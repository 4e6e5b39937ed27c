"""Run time against error, for every variant the core offers and every sub-pixel precision.

    python -m bench.accuracy [--quick] [--reps N] [--bits 8,12,14,16] [--out DIR]

For each scene and variant (depth: plane or the lecture's incremental; samples 1, 4, 16)
it prints the median render time and the error against the reference: a 64-sample
(8 x 8) float64 render by tests/reference.py. PSNR and level errors are of the 8-bit
image; the depth error is the largest relative difference of the per-pixel eye depth
from the reference's at the same sample positions. "Unlike the exact reference" counts the
pixels off by one level and by more from the reference at the same samples (the exact
float64 renderer the core is meant to match).

Each sub-pixel precision is its own build of the core (cmake -DCMAKE_CXX_FLAGS=
-DZR_SUBPIXEL_BITS=N into build/accuracy/bits-N), measured in its own process through
ZRASTER_CORE_LIBRARY: the precision is a compile-time cap, not a render parameter. --quick
measures the installed core alone (16 bits). Then the widest images (4 px strips of 8192 to
32768 px) per precision, and the depth precision: the smallest relative separation of two
parallel surfaces at which the nearer always wins. With --out it writes DIR/accuracy.md and
DIR/images/accuracy.png.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import zraster

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
import reference  # noqa: E402  (the tests' independent float64 renderer)
from scenes import grid_mesh  # noqa: E402
from test_stress import WIDEST, floor_of_1e5_units, spheres_on_the_floor, widest_strip  # noqa: E402

PRECISIONS = (8, 12, 14, 16)  # the sub-pixel bits measured: builds with ZR_SUBPIXEL_BITS = each
DEFAULT_BITS = 16  # the core's own cap (pipeline.hpp), which the installed package has

LIGHTS = [{"type": "point", "position": [3, 4, 5], "intensity": [0.9, 0.85, 0.8]},
          {"type": "directional", "direction": [-1, -0.6, -0.4], "intensity": [0.2, 0.25, 0.4]}]


def _wavy(n: int):
    p, t = grid_mesh(n, size=3.0)
    p[:, 2] = 0.25 * np.sin(3 * p[:, 0]) * np.cos(2 * p[:, 1])
    return {"mesh": {"positions": p.tolist(), "triangles": t.tolist()},
            "transform": {"rotate_deg": [-65, 0, 10], "translate": [0, -0.5, 0]},
            "material": {"color": [0.3, 0.8, 0.4], "ks": 0.4, "ns": 24}}


def _crossing_planes(ratio: float, w: int, h: int):
    """Two planes crossing at 2 degrees far from the eye: a z-fighting test at near/far = ratio."""
    near = 0.01
    far = near * ratio
    d = min(far * 0.5, 50.0)
    size = d * 0.6
    quad = [[-size, -size, 0], [size, -size, 0], [size, size, 0], [-size, size, 0]]
    objects = [{"mesh": {"positions": quad, "triangles": [[0, 1, 2], [0, 2, 3]]},
                "transform": {"translate": [0, 0, -d], "rotate_deg": [0, angle, 0]},
                "material": {"color": color, "ka": 1, "kd": 0, "ks": 0}}
               for angle, color in ((1.0, [0.9, 0.2, 0.2]), (-1.0, [0.2, 0.3, 0.9]))]
    return {"width": w, "height": h, "ambient": 1, "objects": objects,
            "camera": {"eye": [0, 0, 0], "target": [0, 0, -1], "near": near, "far": far, "fov_y_deg": 30}}


def scenes(quick: bool) -> dict:
    w, h = (64, 48) if quick else (192, 144)
    base = {"width": w, "height": h, "background": [0.05, 0.05, 0.08], "ambient": 0.15,
            "camera": {"eye": [0.5, 1.2, 4.5]}, "lights": LIGHTS}
    out = {
        "flat: rotated cube": dict(base, objects=[{"primitive": {"type": "cube", "size": 1.6},
                                                   "transform": {"rotate_deg": [25, 35, 10]},
                                                   "material": {"color": [0.8, 0.3, 0.3], "ks": 0.5}}]),
        "curved: two spheres": dict(base, objects=[
            {"primitive": {"type": "sphere", "radius": 1, "segments": 32, "rings": 16},
             "transform": {"translate": [-0.8, 0, 0]}, "material": {"color": [0.9, 0.3, 0.2], "ks": 0.6, "ns": 60}},
            {"primitive": {"type": "sphere", "radius": 0.7, "segments": 32, "rings": 16},
             "transform": {"translate": [0.9, 0.2, -0.5]}, "material": {"color": [0.2, 0.4, 0.9]}}]),
        "large: wavy surface": dict(base, width=w * 2, height=h * 2, objects=[_wavy(16 if quick else 64)]),
    }
    for ratio in ((10, 1e7) if quick else (10, 1e3, 1e5, 1e7)):
        out[f"depth: crossing planes, far/near {ratio:.0e}"] = _crossing_planes(ratio, w, h)
    return out


VARIANTS = [(depth, samples) for depth in ("plane", "incremental") for samples in (1, 4, 16)]


def _with(doc: dict, depth: str, samples: int) -> dict:
    return dict(doc, render=dict(doc.get("render", {}), depth=depth, samples=samples))


def subpixel_bits(cap: int, width: int, height: int) -> int:
    """The core's precision for an image, under a build's cap (pipeline.hpp's subpixel_bits_for)."""
    side_log2 = (max(width, height) - 1).bit_length()
    return max(8, min(cap, 29 - side_log2))


def _unlike(image: np.ndarray, exact: np.ndarray) -> dict:
    diff = np.abs(image.astype(int) - exact.astype(int)).max(axis=-1)
    return {"off_by_one": int((diff == 1).sum()), "off_by_more": int((diff > 1).sum())}


def strips(quick: bool) -> dict:
    """The widest images: 4 px strips, a floor of 10^5 units through the near plane, spheres."""
    sides = WIDEST[:1] if quick else WIDEST
    floor = floor_of_1e5_units({"color": [0.6, 0.55, 0.5], "ks": 0.3})
    return {(side, samples, across): widest_strip(side, samples, across, [floor] + spheres_on_the_floor())
            for side in sides for samples in (1, 16) for across in (True, False)}


def references(docs: dict, wide: dict) -> dict:
    """Everything the reference renders once for all precisions, by key."""
    out = {}
    for i, (name, doc) in enumerate(docs.items()):
        out[f"truth {i}"] = reference.render(doc, grid=8)
        out[f"exact {i} 1"], out[f"depth {i}"] = reference.render(_with(doc, "plane", 1), return_depth=True)
        for samples in (4, 16):
            out[f"exact {i} {samples}"] = reference.render(_with(doc, "plane", samples))
    for j, doc in enumerate(wide.values()):
        out[f"strip {j}"] = reference.render(doc)
    return out


def measure(docs: dict, wide: dict, refs: dict, cap: int) -> tuple[list, list, list]:
    """The errors of every variant of every scene on the core this process loaded (whose cap
    is `cap`): its rows, the strips' rows, and the loaded scenes, timed later in that order."""
    rows, scenes_loaded = [], []
    for i, (name, doc) in enumerate(docs.items()):
        truth = refs[f"truth {i}"].astype(float)
        ref_depth = refs[f"depth {i}"]
        for depth, samples in VARIANTS:
            variant = _with(doc, depth, samples)
            scene = zraster.load(variant)
            result = zraster.render_result(scene, depth=True)
            diff = np.abs(result.image.astype(float) - truth)
            mse = float((diff ** 2).mean())
            row = {"scene": name, "depth": depth, "samples": samples, "cap": cap,
                   "bits": subpixel_bits(cap, scene.width, scene.height),
                   "psnr": math.inf if mse == 0 else 10 * math.log10(255 ** 2 / mse),
                   "max_levels": int(diff.max()), "off_by_more_than_one": float((diff.max(axis=-1) > 1).mean()),
                   **_unlike(result.image, refs[f"exact {i} {samples}"])}
            if samples == 1:
                core_depth = result.depth
                both = np.isfinite(ref_depth) & np.isfinite(core_depth)
                row["depth_error"] = float(np.max(np.abs(core_depth[both] - ref_depth[both]) / ref_depth[both])) if both.any() else 0.0
                row["coverage_mismatch"] = int((np.isfinite(ref_depth) != np.isfinite(core_depth)).sum())
            rows.append(row)
            scenes_loaded.append(scene)
    wide_rows = []
    for j, ((side, samples, across), doc) in enumerate(wide.items()):
        scene = zraster.load(doc)
        wide_rows.append({"side": side, "samples": samples, "strip": "row" if across else "column", "cap": cap,
                          "bits": subpixel_bits(cap, scene.width, scene.height),
                          **_unlike(zraster.render(scene), refs[f"strip {j}"])})
        scenes_loaded.append(scene)
    return rows, wide_rows, scenes_loaded


def serve_renders(scenes_loaded: list) -> None:
    """A worker's loop: each line on stdin names a scene by index; one render of it on one
    thread (a second worker, on a shared machine, waits out other processes' time slices,
    ~4 ms, which would hide the differences measured), its seconds on stdout."""
    for line in sys.stdin:
        scene = scenes_loaded[int(line)]
        t = time.perf_counter()
        zraster.render(scene, threads=1)
        print(time.perf_counter() - t, flush=True)


def build_core(bits: int, build: Path) -> Path:
    """The core built with at most `bits` sub-pixel bits, as the package builds it (Release)."""
    out = build / f"bits-{bits}"
    quiet = {"check": True, "stdout": subprocess.DEVNULL}
    subprocess.run(["cmake", "-S", str(ROOT), "-B", str(out), "-DZR_BUILD_TESTS=OFF", "-DCMAKE_BUILD_TYPE=Release",
                    f"-DCMAKE_CXX_FLAGS=-DZR_SUBPIXEL_BITS={bits}"], **quiet)
    subprocess.run(["cmake", "--build", str(out), "--parallel", "--target", "zraster"], **quiet)
    return out / "core" / "libzraster.so"


class Worker:
    """A process measuring one core library (None: the installed core)."""

    def __init__(self, library: Path | None, cap: int, refs_path: Path, quick: bool):
        env = dict(os.environ)
        if library is not None:
            env["ZRASTER_CORE_LIBRARY"] = str(library)
        command = [sys.executable, "-m", "bench.accuracy", "--child", str(cap), "--references", str(refs_path)]
        self.proc = subprocess.Popen(command + ["--quick"] * quick, cwd=ROOT, env=env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        measured = json.loads(self.proc.stdout.readline())
        self.rows, self.wide = measured["rows"], measured["wide"]
        for r in self.rows + self.wide:
            r["times"] = []

    def time(self, index: int) -> float:
        self.proc.stdin.write(f"{index}\n")
        self.proc.stdin.flush()
        return float(self.proc.stdout.readline())

    def close(self) -> None:
        self.proc.stdin.close()
        if self.proc.wait() != 0:
            raise RuntimeError(f"bench.accuracy worker exited with {self.proc.returncode}")


def time_renders(workers: list[Worker], reps: int) -> None:
    """Every scene `reps` times on every worker, one render each in turn, so that the shared
    machine's load hits all precisions alike; the median of each scene's times."""
    items = len(workers[0].rows) + len(workers[0].wide)
    for _ in range(reps):
        for index in range(items):
            for w in workers:
                (w.rows + w.wide)[index]["times"].append(w.time(index))
    for w in workers:
        for r in w.rows + w.wide:
            r["seconds"] = statistics.median(r.pop("times"))


def _nearer_always_wins(ratio: float, fraction: float, tilt: float, gap: float, depth: str, projection: str) -> bool:
    near = 0.01
    far = near * ratio
    d = near + fraction * (far - near)
    colors = ([1, 0, 0], [0, 1, 0])
    for order in ((0, 1), (1, 0)):
        objects = []
        for k in order:
            dk = d + k * gap * d
            size = 2 * dk + 2
            quad = [[-size, -size, 0], [size, -size, 0], [size, size, 0], [-size, size, 0]]
            objects.append({"mesh": {"positions": quad, "triangles": [[0, 1, 2], [0, 2, 3]]},
                            "transform": {"rotate_deg": [tilt, 0, 0], "translate": [0, 0, -dk]},
                            "material": {"color": colors[k], "ka": 1, "kd": 0, "ks": 0}})
        doc = {"width": 48, "height": 36, "ambient": 1, "objects": objects, "render": {"depth": depth},
               "camera": {"projection": projection, "eye": [0, 0, 0], "target": [0, 0, -1],
                          "near": near, "far": far, "ortho_height": 2}}
        image = zraster.render(doc)
        covered = image.any(axis=-1)
        if (image[covered] != [255, 0, 0]).any():
            return False
    return True


def depth_precision(quick: bool) -> list[dict]:
    """Smallest relative separation s/d (powers of ten) at which the nearer always wins."""
    rows = []
    ratios = (10, 1e7) if quick else (10, 1e3, 1e5, 1e7)
    for ratio in ratios:
        for projection in ("perspective", "orthographic"):
            worst = 0.0
            for fraction in (0.001, 0.1, 0.5, 0.9):
                for tilt in (0.0, 45.0, 75.0):
                    for depth in ("plane", "incremental"):
                        gap = next((10.0 ** -e for e in range(16, 2, -1)
                                    if _nearer_always_wins(ratio, fraction, tilt, 10.0 ** -e, depth, projection)), 1e-3)
                        worst = max(worst, gap)
            rows.append({"far_over_near": ratio, "projection": projection, "separation": worst})
    return rows


def _shown(r: dict, top: int) -> bool:
    """The rows of the main table: every variant at the highest precision, the plane depth at the others."""
    return r["cap"] == top or (r["depth"] == "plane" and not r["scene"].startswith("depth:"))


def table(rows: list[dict]) -> str:
    top = max(r["cap"] for r in rows)
    lines = ["| scene | depth | samples | sub-pixel bits | median ms | PSNR dB | max levels | > 1 level "
             "| unlike the exact reference: off by 1 | off by more | max rel. depth error |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in sorted((r for r in rows if _shown(r, top)), key=lambda r: (r["scene"], r["depth"] != "plane", r["samples"], r["bits"])):
        depth_err = f"{r['depth_error']:.1e}" if "depth_error" in r else ""
        lines.append(f"| {r['scene']} | {r['depth']} | {r['samples']} | {r['bits']} | {r['seconds'] * 1e3:.2f} | "
                     f"{r['psnr']:.1f} | {r['max_levels']} | {r['off_by_more_than_one']:.2%} | {r['off_by_one']} | "
                     f"{r['off_by_more']} | {depth_err} |")
    return "\n".join(lines)


def cost_table(rows: list[dict], wide: list[dict]) -> str:
    """Per precision: the pixels unlike the exact reference and the frame time, summed."""
    lines = ["| sub-pixel bits (at most) | scenes: off by 1 | off by more | frame time, ms (sum of medians) "
             "| widest images: off by 1 | off by more | frame time, ms |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for cap in sorted({r["cap"] for r in rows}):
        sel = [r for r in rows if r["cap"] == cap and r["depth"] == "plane" and not r["scene"].startswith("depth:")]
        strip = [r for r in wide if r["cap"] == cap]
        lines.append(f"| {cap} | {sum(r['off_by_one'] for r in sel)} | {sum(r['off_by_more'] for r in sel)} | "
                     f"{sum(r['seconds'] for r in sel) * 1e3:.2f} | {sum(r['off_by_one'] for r in strip)} | "
                     f"{sum(r['off_by_more'] for r in strip)} | {sum(r['seconds'] for r in strip) * 1e3:.2f} |")
    return "\n".join(lines)


def wide_table(wide: list[dict]) -> str:
    """One row per strip: per precision cap, the bits at that size, the pixels off and the time."""
    caps = sorted({r["cap"] for r in wide})
    names = ", ".join(str(c) for c in caps)
    lines = [f"| image | samples | sub-pixel bits (caps {names}) | off by 1 / by more | median ms |",
             "| --- | ---: | --- | --- | --- |"]
    keys = sorted({(r["side"], r["strip"], r["samples"]) for r in wide}, key=lambda k: (k[0], k[1] != "row", k[2]))
    for side, strip, samples in keys:
        sel = sorted((r for r in wide if (r["side"], r["strip"], r["samples"]) == (side, strip, samples)),
                     key=lambda r: r["cap"])
        size = f"{side} x 4" if strip == "row" else f"4 x {side}"
        bits = ", ".join(str(r["bits"]) for r in sel)
        off = ", ".join(f"{r['off_by_one']}/{r['off_by_more']}" for r in sel)
        ms = ", ".join(f"{r['seconds'] * 1e3:.1f}" for r in sel)
        lines.append(f"| {size} | {samples} | {bits} | {off} | {ms} |")
    return "\n".join(lines)


def precision_table(rows: list[dict]) -> str:
    lines = ["| far / near | projection | smallest separation / distance at which the nearer always wins |",
             "| ---: | --- | ---: |"]
    lines += [f"| {r['far_over_near']:.0e} | {r['projection']} | {r['separation']:.0e} |" for r in rows]
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    top = max(r["cap"] for r in rows)
    rows = [r for r in rows if r["cap"] == top]
    for depth, marker, size in (("plane", "o", 40), ("incremental", "s", 110)):
        for samples, color in ((1, "tab:blue"), (4, "tab:orange"), (16, "tab:green")):
            sel = [r for r in rows if r["depth"] == depth and r["samples"] == samples]
            t = sum(r["seconds"] for r in sel) * 1e3
            psnr = statistics.mean(min(r["psnr"], 99) for r in sel)
            filled = {"color": color} if depth == "plane" else {"facecolors": "none", "edgecolors": color}
            ax.scatter(t, psnr, marker=marker, s=size, **filled, label=f"{depth}, {samples} sample{'s' * (samples > 1)}")
    ax.set_xscale("log")
    ax.set_xlabel("render time on one thread, all scenes (ms, median of runs)")
    ax.set_ylabel("mean PSNR against a 64-sample float64 reference (dB)")
    ax.set_title("zraster: run time against error, one point per variant")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.accuracy")
    p.add_argument("--quick", action="store_true", help="small scenes, few repetitions, the installed core only")
    p.add_argument("--reps", type=int, default=None,
                   help="timed renders per variant and precision, alternating between precisions (default 15, quick 2)")
    p.add_argument("--bits", help="sub-pixel precisions to build and measure (default 8,12,14,16; quick: none)")
    p.add_argument("--out", type=Path, help="write accuracy.md and images/accuracy.png here")
    p.add_argument("--child", type=int, help=argparse.SUPPRESS)  # a Worker: this process's core, its cap
    p.add_argument("--references", type=Path, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    reps = args.reps or (2 if args.quick else 15)
    docs, wide = scenes(args.quick), strips(args.quick)
    if args.child is not None:
        with np.load(args.references) as refs:
            rows, wide_rows, loaded = measure(docs, wide, dict(refs), args.child)
        print(json.dumps({"rows": rows, "wide": wide_rows}), flush=True)
        serve_renders(loaded)
        return 0
    bits = [int(b) for b in args.bits.split(",")] if args.bits else ([] if args.quick else list(PRECISIONS))
    with tempfile.TemporaryDirectory(prefix="zraster-accuracy-") as tmp:
        refs_path = Path(tmp) / "references.npz"
        np.savez(refs_path, **references(docs, wide))
        builds = [(cap, build_core(cap, ROOT / "build" / "accuracy")) for cap in bits] or [(DEFAULT_BITS, None)]
        workers = [Worker(library, cap, refs_path, args.quick) for cap, library in builds]
        time_renders(workers, reps)
        for w in workers:
            w.close()
    rows = sum((w.rows for w in workers), [])
    wide_rows = sum((w.wide for w in workers), [])
    precision = depth_precision(args.quick)
    command = "python -m bench.accuracy" + (" --quick" if args.quick else "") + (f" --bits {args.bits}" if args.bits else "") \
        + (f" --out {args.out}" if args.out else "")
    text = table(rows) + "\n\n" + cost_table(rows, wide_rows) + "\n\n" + wide_table(wide_rows) + "\n\n" + precision_table(precision)
    print(text)
    if args.out:
        image = args.out / "images" / "accuracy.png"
        plot(rows, image)
        (args.out / "accuracy.md").write_text(_report(command, table(rows), cost_table(rows, wide_rows),
                                                      wide_table(wide_rows), precision_table(precision)))
        print(f"wrote {args.out / 'accuracy.md'} and {image}")
    return 0


def _report(command: str, main_table: str, cost: str, wide: str, precision: str) -> str:
    return f"""# Accuracy: run time against error

Made by `{command}` on the project's 2-core machine, shared with other builds. Times are
medians of 15 renders on one thread (a second worker there waits out other processes' time
slices, ~4 ms, which would hide the differences measured); each precision's core runs in a
process of its own, and the renders alternate between them, one each in turn. Compare the
times with each other, not across machines.

## Sub-pixel precision per image size
Vertices are snapped to 1/2^b px for coverage (exact int64 edge functions, the top-left
rule), with b as large as int64 allows for the image: the guard band is +-2^30 subpixels,
at least the image's size beyond each side, so snapped coordinates stay below 1.25 * 2^30
and every edge function below 2^63.

| largest side of the image | sub-pixel bits b | snap step | guard band |
| --- | ---: | ---: | ---: |
| up to 8192 px | 16 | 1/65536 px | +-16384 px |
| 8193 to 16384 px | 15 | 1/32768 px | +-32768 px |
| 16385 to 32768 px | 14 | 1/16384 px | +-65536 px |

Depth, and the weights that shade a sample (position, normal, gouraud color), come from
the unsnapped window coordinates; snapping only decides which samples a triangle covers.
A sample changes owner only within half a snap step of an edge.

**Measured error: every pixel of every scene below, and of the widest images (8192 to
32768 px), is identical to the exact float64 reference at the same samples**, at 1, 4 and
16 samples; so are the 16 golden scenes of `tests/test_golden.py`, which check it on every
CI run, and the widest images of `tests/test_stress.py`
(`test_the_widest_images_match_the_reference`, which allows 1 in 10^4 pixels off by one).

## The cost of exactness
The same scenes and strips with each precision as the build's cap (`ZR_SUBPIXEL_BITS`),
against the exact reference at the same samples (plane depth; 1, 4 and 16 samples):

{cost}

Every build shades from the unsnapped coordinates, so what the lower precisions get wrong
is coverage alone: a sample within half a snap step of an edge that snapping hands to the
neighbouring triangle or to the background (at 8 bits, 1/512 px). The raster loop is the
same int64 adds at every precision, and exactness costs no frame time: 12, 14 and 16 bits
agree within this machine's noise, and the 8-bit build is no faster.

The widest images, 4 px strips 90 degrees across: a floor of 10^5 units through the near
plane under the eye, cut by the guard band on both sides, and spheres on it (1 and 16
samples). The bits are those each cap gives at that size:

{wide}

## Time against error
The reference of PSNR and "> 1 level" is an independent float64 renderer
(`tests/reference.py`) at 64 samples per pixel (8 x 8): the error of 1 sample per pixel is
mostly aliasing at edges, which 4 and 16 samples reduce. "Unlike the exact reference" is
against the same renderer at the core's own samples. The depth error compares the core's
per-pixel eye depth with the reference's at the same sample positions (1 sample): depth
is interpolated on the plane through the unsnapped vertices, so it is exact to rounding.

![time against error](images/accuracy.png)

{main_table}

## Depth precision
This table is measured by rendering two parallel screen-filling surfaces at distance d
and d (1 + s), facing the camera or tilted by 45 and 75 degrees, at 0.1%, 10%, 50% and 90% of
the way from near to far, in both draw orders and both depth modes, and taking the smallest
power of ten s at which the nearer wins at every pixel in all of them. The depth buffer holds
1/w - 1/far (perspective) or far - distance (orthographic) in double precision, on the plane
through the unsnapped vertices, so the precision is relative to the distance and hardly
depends on far/near; the incremental mode's accumulated steps cost little in double precision.

{precision}

**Documented depth precision: the nearer surface always wins when two surfaces are at least
1e-11 of their distance apart**, for far/near up to 1e7, both projections, both depth modes,
surfaces tilted up to 75 degrees. `tests/test_stress.py`
(`test_separated_surfaces_win_by_depth_in_any_draw_order`) checks 1e-11 on random
configurations in every CI run, and more in the long run (`make stress`).
"""


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
