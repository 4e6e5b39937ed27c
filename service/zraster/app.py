"""The HTTP service: POST /render, POST /convert, GET /healthz, GET /version.

Built by ``create_app`` (uvicorn: ``zraster.app:create_app --factory``). Bodies are
read by an async dependency that enforces the size limit; the routes are plain
``def`` so rendering runs in the threadpool, and the core releases the GIL, so
concurrent renders use every core while the event loop stays free.
"""

from __future__ import annotations

import asyncio
import gc
import importlib.resources
import json
import os
import re
import threading
import time
import zlib
from contextlib import asynccontextmanager, contextmanager
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np
from fastapi import Depends, FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import HTMLResponse, JSONResponse, Response
from starlette.requests import ClientDisconnect

from . import __version__, image, schema
from ._kept import KeptMappings
from ._core import CORE_VERSION
from .color import convert
from .diagram import chromaticity_png
from .image import FORMATS, PNG_COMPRESSION, ImageWriter, depth_png, encode
from ._core import RenderCancelled
from .render import Cancel, render_result
from .scene import Limits, SceneError, SceneTooLarge, load, parse_json

FAST_JSON_BYTES = 1 << 16  # a body this big is read into a kept mapping


@dataclass(frozen=True)
class Settings:
    """Limits of one server; each can be set by ZRASTER_<NAME> in the environment."""

    max_body_bytes: int = 128 * 1024 * 1024
    max_side: int = 8192
    max_samples: int = 4096 * 4096  # width * height * render.samples
    max_triangles: int = 4_000_000
    render_threads: int = 0  # the core's workers per render; 0 = one per core
    render_timeout_ms: int = 60_000  # reading + rendering a scene for longer is stopped: 504
    max_concurrent_renders: int = max(1, os.cpu_count() or 1)  # each uses every core already
    queue_wait_ms: int = 10_000  # how long a request waits for a render slot before a 503

    @classmethod
    def from_env(cls, env=os.environ) -> "Settings":
        values = {}
        for f in fields(cls):
            raw = env.get(f"ZRASTER_{f.name.upper()}")
            if raw is None:
                continue
            try:
                values[f.name] = int(raw)
            except ValueError:
                raise ValueError(f"ZRASTER_{f.name.upper()}: expected an integer, got {raw!r}") from None
            lowest = 0 if f.name in ("render_threads", "queue_wait_ms") else 1
            if values[f.name] < lowest:
                raise ValueError(f"ZRASTER_{f.name.upper()}: must be >= {lowest}, got {raw}")
        return cls(**values)

    def limits(self) -> Limits:
        return Limits(self.max_side, self.max_samples, self.max_triangles)


class ApiError(Exception):
    def __init__(self, status: int, error: str, message: str, field: str | None = None,
                 headers: dict | None = None):
        super().__init__(message)
        self.status, self.error, self.message, self.field, self.headers = status, error, message, field, headers


def _error(status: int, error: str, message: str, field: str | None = None,
           headers: dict | None = None) -> JSONResponse:
    body = {"error": error, "message": message}
    if field:
        body["field"] = field
    return JSONResponse(body, status_code=status, headers=headers)


_PATH = re.compile(r"^([A-Za-z_][\w.\[\]]*): ")


def _field_of(message: str) -> str | None:
    """The JSON path a SceneError or conversion message starts with."""
    match = _PATH.match(message)
    return match.group(1) if match and match.group(1) != "scene" else None


def _refuse_declared_excess(request: Request, *, required: bool) -> int:
    """The body limit, after refusing a declared Content-Length beyond it (and a missing one if required)."""
    cap = request.app.state.settings.max_body_bytes
    declared = request.headers.get("content-length")
    if declared is None or not declared.isdigit():
        if required:
            raise ApiError(411, "length_required", "a multipart body needs a Content-Length")
    elif int(declared) > cap:
        raise ApiError(413, "too_large", f"the body of {declared} bytes exceeds the limit of {cap} bytes")
    return cap


# A big body is read into a kept mapping, not joined into fresh memory: glibc maps any block
# over 32 MiB afresh (_reuse_freed_memory), and the 58 MB body of a 1M-triangle scene in
# JSON lists faulted in ~14k pages per request (POST /render 274 -> 226 ms, medians of 9
# alternating between two servers). Mappings for two bodies at a time are kept.
_BODIES = KeptMappings(2, 1 << 30, "the request body")


async def _chunks(request: Request):
    """The body as it arrives; a client gone before its end is a 499 (and no traceback in the log)."""
    try:
        async for chunk in request.stream():
            yield chunk
    except ClientDisconnect:
        raise ApiError(499, "client_gone", "the client closed the connection before the body ended") from None


async def _read_json(request: Request, *, in_place: bool) -> bytes | memoryview:
    """The JSON request body, refused early when it is not JSON or is too large; in_place:
    one of FAST_JSON_BYTES or more with a Content-Length arrives as a memoryview of a
    kept mapping, for load to read where it is."""
    content_type = request.headers.get("content-type", "")
    media = content_type.split(";")[0].strip().lower()
    if media != "application/json" and not media.endswith("+json"):
        raise ApiError(415, "unsupported_media_type",
                       f"the body must be JSON (Content-Type: application/json), got {content_type or 'no Content-Type'}")
    cap = _refuse_declared_excess(request, required=False)
    declared = request.headers.get("content-length", "")
    if in_place and declared.isdigit() and int(declared) >= FAST_JSON_BYTES:
        return await _read_into_kept(request, int(declared))
    chunks, size = [], 0
    async for chunk in _chunks(request):
        chunks.append(chunk)
        size += len(chunk)
        if size > cap:
            raise ApiError(413, "too_large", f"the body exceeds the limit of {cap} bytes")
    return b"".join(chunks)  # one copy


async def _read_into_kept(request: Request, length: int) -> memoryview:
    """A body of Content-Length length (within the limit), in a kept mapping."""
    body, size = memoryview(_BODIES.lend(length, np.uint8)), 0
    async for chunk in _chunks(request):
        if size + len(chunk) > length:
            raise ApiError(422, "invalid_request", f"body: longer than its Content-Length of {length} bytes")
        body[size:size + len(chunk)] = chunk
        size += len(chunk)
    if size != length:  # past it, a kept mapping holds an earlier body
        raise ApiError(422, "invalid_request", f"body: {size} bytes, fewer than its Content-Length of {length}")
    return body


async def json_body(request: Request) -> bytes:
    """The request body, refused early when it is not JSON or is too large."""
    return await _read_json(request, in_place=False)


async def scene_body(request: Request) -> tuple[bytes | memoryview, dict]:
    """The scene JSON and any mesh files: a JSON body, or multipart/form-data with a part
    named scene and one part per mesh file (objects name them as {"mesh": {"file": ...}})."""
    media = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media != "multipart/form-data":
        return await _read_json(request, in_place=True), {}
    cap = _refuse_declared_excess(request, required=True)  # the form parser reads all it is given
    try:
        form = await request.form(max_files=256, max_fields=256, max_part_size=cap)
    except Exception as e:  # malformed multipart: starlette raises its own HTTP errors
        raise ApiError(422, "invalid_request", f"body: not readable multipart/form-data ({getattr(e, 'detail', e)})") from None
    parts = {}
    for name, value in form.multi_items():
        parts[name] = await value.read() if hasattr(value, "read") else str(value).encode()
    await form.close()
    if "scene" not in parts:
        raise ApiError(422, "invalid_request", "scene: a multipart body needs a part named scene", "scene")
    scene = parts.pop("scene")
    return scene, parts


async def watched_body(request: Request, body=Depends(scene_body)):
    """The scene, its files, and a Cancel that is set when the client goes away first."""
    cancel = Cancel()

    async def watch():
        while not cancel.is_set:
            if await request.is_disconnected():
                cancel.set()
                request.state.client_gone = True
                return
            await asyncio.sleep(0.1)

    task = asyncio.create_task(watch())  # only after the body is read: it listens on receive()
    try:
        yield body[0], body[1], cancel
    finally:
        task.cancel()


def _convert_request(body: bytes, keys: tuple[str, ...]) -> dict:
    """A conversion-style body: exactly these keys, values a list of lists."""
    try:
        doc = parse_json(body)
    except SceneError as e:
        raise ApiError(422, "invalid_request", str(e).replace("scene: ", "body: ", 1)) from None
    if not isinstance(doc, dict):
        raise ApiError(422, "invalid_request", f"body: expected an object with {', '.join(keys)}")
    for key in doc:
        if key not in keys:
            raise ApiError(422, "invalid_request", f"{key}: unknown field (known: {', '.join(keys)})", key)
    for key in keys:
        if key not in doc:
            raise ApiError(422, "invalid_request", f"{key}: required", key)
    values = doc["values"]
    if not isinstance(values, list):
        raise ApiError(422, "invalid_request", "values: expected a list of colors", "values")
    for i, row in enumerate(values):
        if not isinstance(row, list):
            raise ApiError(422, "invalid_request", f"values[{i}]: expected a list of components", f"values[{i}]")
    return doc


def _server_timing(parse: float, stats, encode_s: float) -> str:
    parts = [("parse", parse), ("setup", stats.seconds_setup), ("cull_clip", stats.seconds_cull_clip),
             ("raster", stats.seconds_raster), ("shade", stats.seconds_shade),
             ("resolve", stats.seconds_resolve), ("encode", stats.seconds_on_rows + encode_s)]
    return ", ".join(f"{name};dur={seconds * 1e3:.3f}" for name, seconds in parts)


def _openapi(app: FastAPI) -> dict:
    if app.openapi_schema is None:
        doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        doc.setdefault("components", {}).setdefault("schemas", {}).update(schema.components())
        app.openapi_schema = doc
    return app.openapi_schema


def _json_request(name: str, multipart: bool = False) -> dict:
    ref = {"$ref": f"#/components/schemas/{name}"}
    content = {"application/json": {"schema": ref}}
    if multipart:
        content["multipart/form-data"] = {"schema": {
            "type": "object", "required": ["scene"],
            "properties": {"scene": {"type": "string", "description": "the scene JSON"}},
            "additionalProperties": {"type": "string", "format": "binary",
                                     "description": "a mesh file (.obj, .stl, .ply, .glb) named by {\"mesh\": {\"file\": ...}}"}}}
    return {"requestBody": {"required": True, "content": content}}


ERRORS = {status: {"description": text, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}
          for status, text in ((411, "A multipart body without Content-Length"),
                               (413, "The body or the scene exceeds a limit"),
                               (415, "The body is not JSON"),
                               (422, "The request breaks the format; field names the culprit"))}
RENDER_ERRORS = {**ERRORS, **{status: {"description": text, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}
                              for status, text in ((503, "Every render slot is busy: retry after Retry-After seconds"),
                                                   (504, "Reading and rendering the scene exceeded the time budget and were stopped"))}}


def _reuse_freed_memory() -> None:
    """Let glibc keep freed memory for the next request (elsewhere the allocator's defaults stand).

    By default it hands every freed block over a few MiB straight back to the kernel, so
    each request's body, text and arrays land on fresh pages the kernel must fault in and
    zero: 9400 page faults (~15 ms) for a 19 MB body. With blocks up to 32 MiB served from
    the heap, and up to 256 MiB of freed heap kept, the next request reuses them; the
    process's memory stays at its high-water mark instead."""
    import ctypes
    import platform

    if platform.libc_ver()[0] == "glibc":
        mallopt = ctypes.CDLL(None).mallopt
        m_trim_threshold, m_mmap_threshold = -1, -3  # malloc.h
        mallopt(m_mmap_threshold, 32 << 20)
        mallopt(m_trim_threshold, 256 << 20)


@contextmanager
def _startup_heap_frozen():
    """Leave the objects alive at start-up (modules, the app: never garbage) out of the
    garbage collections while the app runs.

    A scene of many objects is read into dicts and records by the hundred thousand, and
    the collector's passes over the older generations scanned the whole start-up heap
    again each time: POST /render of 10k cubes took 221 ms instead of 187 (medians of four
    alternating pairs of servers; the 400k spheres' 34 ms are the same). What requests
    allocate is collected as before. Unfrozen at shutdown, so that the interpreter's exit
    frees them (nanobind, OpenImageIO's binding, reports what it does not)."""
    image.load_encoder()  # loaded now rather than in the first request, and frozen with the rest
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings.from_env()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.settings = settings
        app.state.started = time.time()
        _reuse_freed_memory()
        with _startup_heap_frozen():
            yield

    app = FastAPI(title="zraster", version=__version__, lifespan=lifespan,
                  description="Render a JSON scene to an image with the lecture's z-buffer pipeline; "
                              "convert colors between models.")
    app.state.settings = settings
    app.openapi = lambda: _openapi(app)
    # Bounds the renders in flight, parsing included, so a burst of heavy scenes waits
    # instead of exhausting memory; a request that cannot get a slot in time gets a 503.
    slots = threading.BoundedSemaphore(settings.max_concurrent_renders)

    @contextmanager
    def render_slot():
        if not slots.acquire(timeout=settings.queue_wait_ms / 1000):
            raise ApiError(503, "busy", f"all {settings.max_concurrent_renders} render slots are busy; retry shortly",
                           headers={"Retry-After": "1"})
        try:
            yield
        finally:
            slots.release()

    @contextmanager
    def time_budget(request: Request, cancel: Cancel):
        """Reading the scene and rendering it, stopped when together they outrun the budget."""
        timer = threading.Timer(settings.render_timeout_ms / 1000, cancel.set)
        timer.start()
        try:
            yield
        except RenderCancelled:
            if getattr(request.state, "client_gone", False):  # nobody is listening: stop, say so in the log
                raise ApiError(499, "client_gone", "the client closed the connection; the render was stopped") from None
            raise ApiError(504, "render_timeout", f"reading and rendering the scene took longer than the budget of "
                                                  f"{settings.render_timeout_ms} ms and was stopped") from None
        finally:
            timer.cancel()

    @app.exception_handler(ApiError)
    async def api_error(request: Request, e: ApiError):
        return _error(e.status, e.error, e.message, e.field, e.headers)

    @app.exception_handler(SceneTooLarge)
    async def too_large(request: Request, e: SceneTooLarge):
        return _error(413, "too_large", str(e), _field_of(str(e)))

    @app.exception_handler(SceneError)
    async def bad_scene(request: Request, e: SceneError):
        return _error(422, "invalid_scene", str(e), _field_of(str(e)))

    @app.exception_handler(RequestValidationError)
    async def bad_request(request: Request, e: RequestValidationError):
        first = e.errors()[0]
        field = ".".join(str(p) for p in first.get("loc", ()))
        return _error(422, "invalid_request", f"{field}: {first.get('msg', 'invalid')}", field)

    @app.exception_handler(MemoryError)
    async def no_memory(request: Request, e: MemoryError):
        return _error(503, "no_memory", "the server has not enough memory for this render now")

    @app.post("/render", response_class=Response, openapi_extra=_json_request("Scene", multipart=True),
              responses={200: {"description": "The rendered image",
                               "content": {media: {} for media in FORMATS.values()}}, **RENDER_ERRORS},
              summary="Render a scene to PNG, EXR (linear float) or TIFF")
    def render_route(request: Request, watched=Depends(watched_body),
                     format: Literal["png", "exr", "tiff"] = Query("png", description="png, exr or tiff"),
                     compression: int = Query(PNG_COMPRESSION, ge=0, le=9,
                                              description="PNG zlib level: 0 fastest .. 9 smallest"),
                     aov: Literal["color", "depth", "faces"] = Query(
                         "color", description="color; depth: eye-space depth as float EXR (inf where empty) "
                                              "or 16-bit PNG (0 at near, 65535 at far and where empty); faces: "
                                              "every face, green where the cull mode keeps it, red where it culls it")):
        body, files, cancel = watched
        if aov == "depth" and format == "tiff":
            raise ApiError(422, "invalid_request", "query.aov: depth is written as exr or png, not tiff", "query.aov")
        threads = min(settings.render_threads, 256)
        with render_slot(), time_budget(request, cancel):
            start = time.perf_counter()
            scene = load(body, settings.limits(), files=files, cancel=cancel)
            parsed = time.perf_counter()
            if format == "exr" or aov == "depth":
                result = render_result(scene, cancel=cancel, threads=threads, linear=format == "exr" and aov != "depth",
                                       depth=aov == "depth", debug_faces=aov == "faces")
                rendered = time.perf_counter()
                if aov == "depth":
                    pixels = (result.depth.astype(np.float32) if format == "exr"
                              else depth_png(result.depth, scene.camera.near, scene.camera.far))
                else:
                    pixels = result.linear
                data = encode(pixels, format, compression=compression)
            else:  # 8-bit rows are encoded as they become final, while the core renders the rest
                with ImageWriter(format, scene.width, scene.height, compression=compression) as out:
                    result = render_result(scene, cancel=cancel, threads=threads, debug_faces=aov == "faces",
                                           on_rows=out.write)
                    rendered = time.perf_counter()
                    data = out.finish()
            encoded = time.perf_counter() - rendered
        headers = {"Server-Timing": _server_timing(parsed - start, result.stats, encoded),
                   "X-Zraster-Stats": json.dumps(result.stats.as_dict())}
        return Response(data, media_type=FORMATS[format], headers=headers)

    @app.post("/convert", openapi_extra=_json_request("ConvertRequest"),
              responses={200: {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/ConvertResponse"}}}},
                         **ERRORS},
              summary="Convert colors between color models")
    def convert_route(body: bytes = Depends(json_body)) -> JSONResponse:
        doc = _convert_request(body, ("from", "to", "values"))
        values = doc["values"]
        try:
            out = convert(values, doc["from"], doc["to"])
        except ValueError as e:
            raise ApiError(422, "invalid_request", str(e), _field_of(str(e))) from None
        return JSONResponse({"values": out.tolist()})

    @app.post("/convert/diagram", response_class=Response, openapi_extra=_json_request("DiagramRequest"),
              responses={200: {"description": "The CIE 1931 xy diagram as PNG", "content": {"image/png": {}}},
                         **ERRORS},
              summary="Draw colors on the CIE 1931 chromaticity diagram with the sRGB gamut")
    def diagram_route(body: bytes = Depends(json_body)) -> Response:
        doc = _convert_request(body, ("from", "values"))
        try:
            data = chromaticity_png(doc["values"], doc["from"])
        except ValueError as e:
            raise ApiError(422, "invalid_request", str(e), _field_of(str(e))) from None
        return Response(data, media_type="image/png")

    static = importlib.resources.files("zraster") / "static"
    examples = importlib.resources.files("zraster") / "examples"

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def playground() -> HTMLResponse:
        return HTMLResponse((static / "index.html").read_text(encoding="utf-8"))

    @app.get("/static/{name}", include_in_schema=False)
    def static_file(name: str) -> Response:
        media = {"app.js": "text/javascript", "style.css": "text/css"}.get(name)
        if media is None:  # only the page's own files, never a path from the request
            return _error(404, "not_found", f"no static file {name!r}")
        return Response((static / name).read_bytes(), media_type=media)

    @app.get("/examples", summary="The example scenes, by name")
    def example_scenes() -> dict:
        return {p.name[:-5]: json.loads(p.read_text(encoding="utf-8"))
                for p in sorted(examples.iterdir(), key=lambda p: p.name) if p.name.endswith(".json")}

    @app.get("/healthz", summary="Liveness")
    def healthz() -> dict:
        return {"status": "ok"}

    @app.get("/version", summary="Package, core and zlib versions")
    def version() -> dict:
        # zlib: the one PNGs are deflated with, "...zlib-ng" where `zraster serve` preloaded the package's
        return {"package": __version__, "core": CORE_VERSION, "zlib": zlib.ZLIB_RUNTIME_VERSION}

    return app
