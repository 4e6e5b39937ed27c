"""POST /render: a scene (JSON, or multipart with mesh files) to PNG, EXR or TIFF."""

from __future__ import annotations

import json
import time
from typing import Literal

import numpy as np
from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import Response

from ..image import FORMATS, PNG_COMPRESSION, ImageWriter, depth_png, encode
from ..render import Cancel, render_result
from ..scene import SceneError, load
from .deps import scene_body, settings_of, watching, work_of
from .errors import WORK_ERRORS, ApiError
from .settings import Settings

router = APIRouter()


def request_body(name: str, multipart: bool = False) -> dict:
    """The OpenAPI requestBody of a route whose body is read by a dependency."""
    ref = {"$ref": f"#/components/schemas/{name}"}
    content = {"application/json": {"schema": ref}}
    if multipart:
        content["multipart/form-data"] = {"schema": {
            "type": "object", "required": ["scene"],
            "properties": {"scene": {"type": "string", "description": "the scene JSON"}},
            "additionalProperties": {"type": "string", "format": "binary",
                                     "description": "a mesh file (.obj, .stl, .ply, .glb) named by {\"mesh\": {\"file\": ...}}"}}}
    return {"requestBody": {"required": True, "content": content}}


def _server_timing(parse: float, stats, encode_s: float) -> str:
    parts = [("parse", parse), ("setup", stats.seconds_setup), ("cull_clip", stats.seconds_cull_clip),
             ("raster", stats.seconds_raster), ("shade", stats.seconds_shade),
             ("resolve", stats.seconds_resolve), ("encode", stats.seconds_on_rows + encode_s)]
    return ", ".join(f"{name};dur={seconds * 1e3:.3f}" for name, seconds in parts)


class _Parts(dict):
    """A multipart request's mesh files by part name; a missing one says how to send it."""

    def __missing__(self, name: str):
        raise KeyError(f"send it as a multipart/form-data part named {name!r}")


def render_scene(body: bytes, files: dict, settings: Settings, cancel: Cancel, format: str, compression: int,
                 aov: str) -> tuple[bytes, dict]:
    """Read and render the scene, and encode the image: on a work thread, under the budget."""
    threads = min(settings.render_threads, 256)
    start = time.perf_counter()
    try:
        scene = load(body, settings.limits(), files=_Parts(files), cancel=cancel)
    except SceneError:
        raise
    except ValueError as e:  # load's input errors are ValueErrors (e.g. an integer past Python's digit limit)
        raise ApiError(422, "invalid_scene", f"scene: {e}"[:300]) from None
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
    return data, {"Server-Timing": _server_timing(parsed - start, result.stats, encoded),
                  "X-Zraster-Stats": json.dumps(result.stats.as_dict())}


@router.post("/render", response_class=Response, openapi_extra=request_body("Scene", multipart=True),
             responses={200: {"description": "The rendered image",
                              "content": {media: {} for media in FORMATS.values()}}, **WORK_ERRORS},
             summary="Render a scene to PNG, EXR (linear float) or TIFF")
async def render_route(request: Request, body=Depends(scene_body),
                       format: Literal["png", "exr", "tiff"] = Query("png", description="png, exr or tiff"),
                       compression: int = Query(PNG_COMPRESSION, ge=0, le=9,
                                                description="PNG zlib level: 0 fastest .. 9 smallest"),
                       aov: Literal["color", "depth", "faces"] = Query(
                           "color", description="color; depth: eye-space depth as float EXR (inf where empty) "
                                                "or 16-bit PNG (0 at near, 65535 at far and where empty); faces: "
                                                "every face, green where the cull mode keeps it, red where it culls it")):
    if aov == "depth" and format == "tiff":
        raise ApiError(422, "invalid_request", "query.aov: depth is written as exr or png, not tiff", "query.aov")
    scene, files = body
    async with watching(request) as cancel:
        data, headers = await work_of(request).run(
            request, cancel, "reading and rendering the scene", render_scene,
            scene, files, settings_of(request), cancel, format, compression, aov)
    return Response(data, media_type=FORMATS[format], headers=headers)
