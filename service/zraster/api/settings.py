"""The limits of one server: defaults, ZRASTER_<NAME> environment variables, `zraster serve` flags."""

from __future__ import annotations

import os
from dataclasses import dataclass, fields

from ..scene import Limits


@dataclass(frozen=True)
class Settings:
    """Limits of one server; each can be set by ZRASTER_<NAME> in the environment and by
    `zraster serve --<name>` (docs/deploy.md says what each protects and what it costs)."""

    # the request
    max_body_bytes: int = 128 * 1024 * 1024
    max_bodies_bytes: int = 512 * 1024 * 1024  # all the bodies being read at once: more is a 503
    max_convert_bytes: int = 8 * 1024 * 1024  # a /convert or /convert/diagram body
    max_convert_rows: int = 100_000  # colors in one /convert body
    # the scene's cost model (zraster.Limits)
    max_side: int = 8192
    max_samples: int = 4096 * 4096  # width * height * render.samples
    max_triangles: int = 4_000_000
    max_light_points: int = 1 << 20  # point lights after expanding area lights (80 bytes each)
    max_lit_samples: int = 2_000_000_000  # width * height * samples * light points
    # the work
    render_threads: int = 0  # the core's workers per render; 0 = one per core
    render_timeout_ms: int = 60_000  # reading + rendering a scene (or converting) for longer is stopped: 504
    max_concurrent_renders: int = max(1, os.cpu_count() or 1)  # each uses every core already
    queue_wait_ms: int = 10_000  # how long a request waits for a render slot before a 503
    trim_above_bytes: int = 256 * 1024 * 1024  # resident memory over idle given back after a request
    # the connections
    max_connections: int = 1000
    header_timeout_ms: int = 10_000  # a request's line and headers must arrive within this
    keepalive_timeout_ms: int = 5_000  # an idle keep-alive connection is closed after this
    body_timeout_ms: int = 60_000  # a request's whole body must arrive within this: else 408

    @classmethod
    def from_env(cls, env=os.environ) -> "Settings":
        values = {}
        for f in fields(cls):
            name = f"ZRASTER_{f.name.upper()}"
            raw = env.get(name)
            if raw is None:
                continue
            if not raw.strip().lstrip("-").isdigit() or len(raw.strip()) > 19:
                raise ValueError(f"{name}: expected an integer, got {raw[:40]!r}")
            values[f.name] = int(raw)
            lowest = 0 if f.name in ("render_threads", "queue_wait_ms", "trim_above_bytes") else 1
            if values[f.name] < lowest:
                raise ValueError(f"{name}: must be >= {lowest}, got {raw}")
        return cls(**values)

    def limits(self) -> Limits:
        return Limits(max_side=self.max_side, max_samples=self.max_samples, max_triangles=self.max_triangles,
                      max_light_points=self.max_light_points, max_lit_samples=self.max_lit_samples)


FLAGS = {  # the help of each `zraster serve` flag
    "max_body_bytes": "largest request body",
    "max_bodies_bytes": "all the request bodies being read at once; past it a new body is a 503",
    "max_convert_bytes": "largest /convert or /convert/diagram body",
    "max_convert_rows": "most colors in one /convert body",
    "max_side": "largest width or height",
    "max_samples": "largest width*height*samples",
    "max_triangles": "most triangles in a scene, mesh files included",
    "max_light_points": "most point lights after expanding area lights",
    "max_lit_samples": "largest width*height*samples*light points",
    "render_threads": "core workers per render, 0 = one per core",
    "render_timeout_ms": "stop reading + rendering a scene that runs longer: 504",
    "max_concurrent_renders": "renders and conversions in flight at once",
    "queue_wait_ms": "wait for a render slot before a 503",
    "trim_above_bytes": "give memory back to the system when this much over idle is resident after a request",
    "max_connections": "open connections at once; more are closed at once",
    "header_timeout_ms": "a request's line and headers must arrive within this",
    "keepalive_timeout_ms": "close a keep-alive connection idle for this long",
    "body_timeout_ms": "a request's whole body must arrive within this: 408",
}
