"""Errors as JSON {"error", "message", "field"}: the exception handlers and their OpenAPI entries."""

from __future__ import annotations

import re

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from ..scene import SceneError, SceneTooLarge


class ApiError(Exception):
    def __init__(self, status: int, error: str, message: str, field: str | None = None,
                 headers: dict | None = None):
        super().__init__(message)
        self.status, self.error, self.message, self.field, self.headers = status, error, message, field, headers


def error_response(status: int, error: str, message: str, field: str | None = None,
                   headers: dict | None = None) -> JSONResponse:
    body = {"error": error, "message": message}
    if field:
        body["field"] = field
    return JSONResponse(body, status_code=status, headers=headers)


_PATH = re.compile(r"^([A-Za-z_][\w.\[\]]*): ")


def field_of(message: str) -> str | None:
    """The JSON path a SceneError or conversion message starts with."""
    match = _PATH.match(message)
    return match.group(1) if match and match.group(1) not in ("scene", "body") else None


def install_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def api_error(request: Request, e: ApiError):
        return error_response(e.status, e.error, e.message, e.field, e.headers)

    @app.exception_handler(SceneTooLarge)
    async def too_large(request: Request, e: SceneTooLarge):
        return error_response(413, "too_large", str(e), field_of(str(e)))

    @app.exception_handler(SceneError)
    async def bad_scene(request: Request, e: SceneError):
        return error_response(422, "invalid_scene", str(e), field_of(str(e)))

    @app.exception_handler(RequestValidationError)
    async def bad_request(request: Request, e: RequestValidationError):
        first = e.errors()[0]
        field = ".".join(str(p) for p in first.get("loc", ()))
        return error_response(422, "invalid_request", f"{field}: {first.get('msg', 'invalid')}", field)

    @app.exception_handler(MemoryError)
    async def no_memory(request: Request, e: MemoryError):
        return error_response(503, "no_memory", "the server has not enough memory for this request now")


def _responses(*pairs: tuple[int, str]) -> dict:
    return {status: {"description": text, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}
            for status, text in pairs}


ERRORS = _responses((408, "The body did not arrive within the body timeout"),
                    (411, "A multipart body without Content-Length"),
                    (413, "The body or the scene exceeds a limit"),
                    (415, "The body is not JSON"),
                    (422, "The request breaks the format; field names the culprit"))
WORK_ERRORS = {**ERRORS, **_responses((503, "Every render slot is busy: retry after Retry-After seconds"),
                                      (504, "The work exceeded the time budget and was stopped"))}
