"""Where a cold first frame from a Python dict goes, step by step.

    python -m bench.cold [--quick] [--runs N] [--against DIR]

The sweep's base scene (bench.sweep.BASE: 10,000 objects placing one named mesh, its
arrays numpy's) is pickled; then each run is two fresh processes with Python and numpy up
and the dict in memory, as bench.speed's cold start has them. One times `import zraster`,
`zraster.load(dict)` (writing the dict's JSON text and the core's reading of it) and the
first render of the loaded Scene; the other `import zraster; zraster.render(dict)` as one,
bench.speed's cold first frame. Medians of --runs. --against DIR alternates each run with
the zraster package found in DIR (a copy of another build's installed package) and prints
the paired ratios.
"""

from __future__ import annotations

import argparse
import os
import pickle
import statistics
import subprocess
import sys
import tempfile

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as bench.speed: no spinning BLAS pool

from bench import speed, sweep  # noqa: E402

STEPS = """
import pickle, sys, time
import numpy as np
with open(sys.argv[1], "rb") as f:
    doc = pickle.load(f)
t0 = time.perf_counter()
import zraster
t1 = time.perf_counter()
scene = zraster.load(doc)
t2 = time.perf_counter()
zraster.render(scene)
t3 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2)
"""

NAMES = ("import zraster", "load(dict)", "first render")


def run(code: str, path: str, package_dir: str | None) -> list[float]:
    env = dict(os.environ)
    if package_dir:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (package_dir, env.get("PYTHONPATH")) if p)
    out = subprocess.run([sys.executable, "-c", code, path], capture_output=True, text=True, check=True, env=env)
    return [float(x) for x in out.stdout.split()]


def measure(path: str, runs: int, against: str | None) -> dict[str, list[list[float]]]:
    """Per build, per run: the steps' seconds and then the one-piece cold frame's."""
    builds = {"this": None} | ({"against": against} if against else {})
    out: dict[str, list[list[float]]] = {name: [] for name in builds}
    for _ in range(runs):
        for name, package_dir in builds.items():
            steps = run(STEPS, path, package_dir)
            out[name].append(steps + run(speed.COLD_ZRASTER, path, package_dir))
    return out


def report(times: dict[str, list[list[float]]]) -> str:
    lines = []
    for name, rows in times.items():
        medians = [statistics.median(column) * 1e3 for column in zip(*rows)]
        steps = "  ".join(f"{step} {ms:.1f} ms" for step, ms in zip(NAMES, medians))
        lines.append(f"{name}: {steps}  | import + render(dict) {medians[-1]:.1f} ms (medians of {len(rows)})")
    if "against" in times:
        pairs = zip(times["this"], times["against"])
        ratios = [[a / b for a, b in zip(this, other)] for this, other in pairs]
        paired = "  ".join(f"{step} {statistics.median(r):.2f}" for step, r in zip(NAMES + ("import + render(dict)",),
                                                                                    zip(*ratios)))
        lines.append(f"this / against, paired medians: {paired}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.cold")
    p.add_argument("--quick", action="store_true", help="the base scene at 480x270, 3 runs")
    p.add_argument("--runs", type=int, default=None, help="fresh-process runs per build (default 9, 3 with --quick)")
    p.add_argument("--against", help="a directory holding another build's zraster package, alternated with this one")
    args = p.parse_args(argv)
    width, height = sweep.size(args.quick)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.pickle")
        with open(path, "wb") as f:
            pickle.dump(sweep.scene(sweep.BASE, width, height), f)
        print(f"base scene of bench.sweep at {width}x{height}, fresh processes")
        print(report(measure(path, args.runs or (3 if args.quick else 9), args.against)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
