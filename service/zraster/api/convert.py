"""POST /convert and /convert/diagram: colors between color models, and on the CIE xy diagram."""

from __future__ import annotations

import json

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from .._core import RenderCancelled
from ..color import convert
from ..diagram import chromaticity_png
from ..render import Cancel
from .deps import convert_body, settings_of, watching, work_of
from .errors import WORK_ERRORS, ApiError, field_of
from .render import request_body
from .settings import Settings

router = APIRouter()
_ROWS_A_PIECE = 4096
_MAX_DIGITS = 4300  # Python's own int-digit limit: a longer integer is refused, not a 500


def _unique_keys(pairs):
    out = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _integer(text: str) -> int:
    if len(text.lstrip("-")) > _MAX_DIGITS:
        raise ValueError(f"an integer of {len(text.lstrip('-'))} digits (at most {_MAX_DIGITS})")
    return int(text)


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a number in JSON")


def parse_body(body: bytes):
    """JSON with no NaN or Infinity, no duplicate keys and no integer past 4300 digits: else a 422."""
    try:
        return json.loads(body, parse_constant=_refuse_constant, parse_int=_integer, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as e:
        raise ApiError(422, "invalid_request", f"body: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except UnicodeDecodeError as e:
        raise ApiError(422, "invalid_request", f"body: not UTF-8 ({e.reason} at byte {e.start})") from None
    except RecursionError:
        raise ApiError(422, "invalid_request", "body: JSON nested too deeply") from None
    except ValueError as e:
        raise ApiError(422, "invalid_request", f"body: {e}"[:300]) from None


def _refuse_many_rows(body: bytes, settings: Settings) -> None:
    """Refused before parsing: each color opens a list, so the brackets bound the rows."""
    rows = max(0, body.count(b"[") - 1)
    if rows > settings.max_convert_rows:
        raise ApiError(413, "too_large", f"values: {rows} colors or more, over the limit of "
                                         f"{settings.max_convert_rows}", "values")


def conversion_request(body: bytes, keys: tuple[str, ...]) -> dict:
    """A conversion-style body: exactly these keys, values a list of lists."""
    doc = parse_body(body)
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


def _check(cancel: Cancel) -> None:
    if cancel.is_set:
        raise RenderCancelled("conversion cancelled")


def converted(body: bytes, cancel: Cancel) -> bytes:
    """The conversion's JSON answer; stopped between its steps once cancel is set."""
    doc = conversion_request(body, ("from", "to", "values"))
    _check(cancel)
    try:
        out = convert(doc["values"], doc["from"], doc["to"])
    except ValueError as e:
        raise ApiError(422, "invalid_request", str(e), field_of(str(e))) from None
    _check(cancel)
    rows = out.tolist()
    # In pieces: one json.dumps of every row would hold the GIL, and /healthz, for its whole length.
    pieces = (json.dumps(rows[i:i + _ROWS_A_PIECE], separators=(",", ":"))[1:-1]
              for i in range(0, len(rows), _ROWS_A_PIECE))
    return ('{"values":[' + ",".join(pieces) + "]}").encode()


def diagram(body: bytes, cancel: Cancel) -> bytes:
    doc = conversion_request(body, ("from", "values"))
    _check(cancel)
    try:
        return chromaticity_png(doc["values"], doc["from"])
    except ValueError as e:
        raise ApiError(422, "invalid_request", str(e), field_of(str(e))) from None


@router.post("/convert", openapi_extra=request_body("ConvertRequest"), response_class=Response,
             responses={200: {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/ConvertResponse"}}}},
                        **WORK_ERRORS},
             summary="Convert colors between color models")
async def convert_route(request: Request, body: bytes = Depends(convert_body)) -> Response:
    _refuse_many_rows(body, settings_of(request))
    async with watching(request) as cancel:
        data = await work_of(request).run(request, cancel, "converting the colors", converted, body, cancel)
    return Response(data, media_type="application/json")


@router.post("/convert/diagram", response_class=Response, openapi_extra=request_body("DiagramRequest"),
             responses={200: {"description": "The CIE 1931 xy diagram as PNG", "content": {"image/png": {}}},
                        **WORK_ERRORS},
             summary="Draw colors on the CIE 1931 chromaticity diagram with the sRGB gamut")
async def diagram_route(request: Request, body: bytes = Depends(convert_body)) -> Response:
    _refuse_many_rows(body, settings_of(request))
    async with watching(request) as cancel:
        data = await work_of(request).run(request, cancel, "drawing the diagram", diagram, body, cancel)
    return Response(data, media_type="image/png")
