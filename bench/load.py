"""Load on the real service: many clients on loopback, bounded in time and requests.

    python -m bench.load [--clients 16] [--seconds 20] [--requests 4000] [--out DIR]

Starts `zraster serve` on a free loopback port, then CLIENTS threads, each with its own kept-alive
connection, send a mix of small renders, heavy renders and conversions until SECONDS pass or
REQUESTS are sent. It prints throughput, p50/p95/p99 latency per kind, every non-200 answer
(there must be none), how busy the server kept the cores (its CPU seconds per wall second,
out of the machine's cores) and its memory. Then it checks memory over many renders: RSS after
the first 100 renders against RSS after RENDERS (default 5000) varied ones. It writes DIR/service.md
(DIR: build by default, --out docs for the tracked one).
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import httpx

from bench.server import start_server

CLK = os.sysconf("SC_CLK_TCK")


def small(rng: random.Random) -> dict:
    return {"width": rng.choice([32, 64, 96]), "height": rng.choice([32, 48, 64]), "ambient": 0.2,
            "lights": [{"type": "point", "position": [2, 3, 4]}],
            "objects": [{"primitive": {"type": rng.choice(["cube", "sphere", "pyramid"])},
                         "transform": {"rotate_deg": [rng.uniform(0, 90), rng.uniform(0, 90), 0]}}],
            "render": {"shading": rng.choice(["phong", "gouraud", "flat"])}}


def heavy(rng: random.Random) -> dict:
    return {"width": 640, "height": 480, "ambient": 0.1,
            "lights": [{"type": "point", "position": [4, 6, 5]}, {"type": "directional", "direction": [-1, -1, -0.5]}],
            "objects": [{"primitive": {"type": "sphere", "segments": 96, "rings": 48},
                         "transform": {"translate": [x, 0, 0]}, "material": {"ks": 0.5, "ns": 40}}
                        for x in (-1.2, 1.2)],
            "render": {"samples": rng.choice([4, 16]), "encoding": "srgb"}}


def conversion(rng: random.Random) -> dict:
    return {"from": "rgb", "to": rng.choice(["lab", "yiq", "hsv", "xyz", "dominant"]),
            "values": [[rng.random(), rng.random(), rng.random()] for _ in range(rng.choice([1, 100, 1000]))]}


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK  # utime + stime


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def drive(url: str, clients: int, seconds: float, requests: int, pid: int) -> dict:
    latencies = defaultdict(list)
    failures = []
    sent = [0]
    lock = threading.Lock()
    deadline = time.monotonic() + seconds

    def client(seed: int):
        rng = random.Random(seed)
        with httpx.Client(timeout=120) as http:
            while time.monotonic() < deadline:
                with lock:
                    if sent[0] >= requests:
                        return
                    sent[0] += 1
                kind = rng.choices(["small", "heavy", "convert"], weights=[6, 1, 3])[0]
                path, doc = ("/convert", conversion(rng)) if kind == "convert" else ("/render", (small if kind == "small" else heavy)(rng))
                start = time.perf_counter()
                r = http.post(url + path, json=doc)
                elapsed = time.perf_counter() - start
                with lock:
                    latencies[kind].append(elapsed)
                    if r.status_code != 200:
                        failures.append((kind, r.status_code, r.text[:200]))

    cpu0, wall0 = cpu_seconds(pid), time.perf_counter()
    threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - wall0
    busy = (cpu_seconds(pid) - cpu0) / wall
    return {"latencies": latencies, "failures": failures, "wall": wall, "busy_cores": busy, "rss_mib": rss_mib(pid)}


def memory_over_renders(url: str, renders: int, pid: int) -> tuple[float, float]:
    rng = random.Random(7)
    with httpx.Client(timeout=60) as http:
        after_100 = None
        for i in range(renders):
            r = http.post(url + "/render", json=small(rng) if i % 10 else heavy(rng) | {"width": 320, "height": 240})
            if r.status_code != 200:
                raise RuntimeError(f"render {i}: {r.status_code} {r.text[:200]}")
            if i == 99:
                after_100 = rss_mib(pid)
    return after_100, rss_mib(pid)


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.load")
    p.add_argument("--clients", type=int, default=16)
    p.add_argument("--seconds", type=float, default=20)
    p.add_argument("--requests", type=int, default=4000)
    p.add_argument("--renders", type=int, default=5000, help="renders for the memory check")
    p.add_argument("--out", type=Path, default=Path("build"),
                   help="write DIR/service.md (default build/; docs updates the tracked one)")
    args = p.parse_args(argv)
    proc, url = start_server()
    try:
        r = drive(url, args.clients, args.seconds, args.requests, proc.pid)
        before, after = memory_over_renders(url, args.renders, proc.pid)
    finally:
        proc.terminate()
        proc.wait(10)
    total = sum(len(v) for v in r["latencies"].values())
    lines = [f"{args.clients} clients, {r['wall']:.1f} s, {total} requests: {total / r['wall']:.0f} requests/s; "
             f"errors: {len(r['failures'])}; server CPU {r['busy_cores']:.2f} cores busy of {os.cpu_count()}; "
             f"server RSS {r['rss_mib']:.0f} MiB", "",
             "| kind | requests | p50 ms | p95 ms | p99 ms |", "| --- | ---: | ---: | ---: | ---: |"]
    for kind in ("small", "heavy", "convert"):
        v = r["latencies"].get(kind, [])
        if v:
            lines.append(f"| {kind} | {len(v)} | {statistics.median(v) * 1e3:.1f} | {pct(v, 0.95) * 1e3:.1f} | {pct(v, 0.99) * 1e3:.1f} |")
    growth = (after - before) / before
    lines += ["", f"Memory: RSS {before:.1f} MiB after 100 renders, {after:.1f} MiB after {args.renders}: {growth:+.1%}."]
    for f in r["failures"][:10]:
        lines.append(f"failure: {f}")
    text = "\n".join(lines)
    print(text)
    cmd = "python -m bench.load " + " ".join(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "service.md").write_text(
        f"# The service under load\n\nMade by `{cmd}` on the project's 2-core machine: the real uvicorn server "
        "on loopback, clients with kept-alive connections in one process beside it. Small renders are "
        "32-96 px primitives, heavy ones 640x480 spheres at 4 or 16 samples, conversions 1 to 1000 colors.\n\n"
        f"{text}\n")
    return 1 if r["failures"] or growth > 0.05 else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
