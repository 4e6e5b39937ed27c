"""The playground page and its files, the example scenes, /healthz and /version.

/healthz and /version are async and do no work: they never wait for a thread or a slot."""

from __future__ import annotations

import importlib.resources
import json
import zlib

from fastapi import APIRouter
from fastapi.responses import HTMLResponse, Response

from .. import __version__
from .._core import CORE_VERSION
from .errors import error_response

router = APIRouter()
_STATIC = importlib.resources.files("zraster") / "static"
_EXAMPLES = importlib.resources.files("zraster") / "examples"


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def playground() -> HTMLResponse:
    return HTMLResponse((_STATIC / "index.html").read_text(encoding="utf-8"))


@router.get("/static/{name}", include_in_schema=False)
def static_file(name: str) -> Response:
    media = {"app.js": "text/javascript", "style.css": "text/css"}.get(name)
    if media is None:  # only the page's own files, never a path from the request
        return error_response(404, "not_found", f"no static file {name[:80]!r}")
    return Response((_STATIC / name).read_bytes(), media_type=media)


@router.get("/examples", summary="The example scenes, by name")
def example_scenes() -> dict:
    return {p.name[:-5]: json.loads(p.read_text(encoding="utf-8"))
            for p in sorted(_EXAMPLES.iterdir(), key=lambda p: p.name) if p.name.endswith(".json")}


@router.get("/healthz", summary="Liveness")
async def healthz() -> dict:
    return {"status": "ok"}


@router.get("/version", summary="Package, core and zlib versions")
async def version() -> dict:
    # zlib: the one PNGs are deflated with, "...zlib-ng" where `zraster serve` preloaded the package's
    return {"package": __version__, "core": CORE_VERSION, "zlib": zlib.ZLIB_RUNTIME_VERSION}
