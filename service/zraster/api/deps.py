"""Dependencies of the routes: request bodies read within their size and time limits, and the
render slots, whose work runs on threads of its own under the time budget."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager

from fastapi import Request
from starlette.requests import ClientDisconnect

from .._core import RenderCancelled
from ..render import Cancel
from . import memory
from .errors import ApiError
from .settings import Settings

MAX_PARTS = 256
# A stopped render notices its Cancel within a row or a batch of lanes, but a mesh file's
# parsing or an encoder may not: past the budget by this much, the answer is a 504 anyway
# and the work's slot is given back only when the work has ended.
_GRACE_S = 0.5
_QUIET_S = 1.0  # seconds without new work before memory is given back


def settings_of(request: Request) -> Settings:
    return request.app.state.settings


def _declared_length(request: Request, cap: int, *, required: bool) -> int | None:
    """A Content-Length within cap (a longer one, however many digits, is a 413), or None."""
    declared = request.headers.get("content-length")
    if declared is None or not declared.isdigit():
        if required:
            raise ApiError(411, "length_required", "a multipart body needs a Content-Length")
        return None
    if len(declared) > 18 or int(declared) > cap:
        raise ApiError(413, "too_large", f"the body of {declared[:40]} bytes exceeds the limit of {cap} bytes")
    return int(declared)


class BodyMemory:
    """The bytes held by request bodies from their first byte to their response: a slow client
    may hold its body for the whole body timeout, and a read body waits for a slot, so all of
    them at once must not add up past max_bodies_bytes (503)."""

    def __init__(self, cap: int):
        self.cap, self.held = cap, 0

    @asynccontextmanager
    async def holding(self):
        """A hold(n) that takes n more bytes; all it took are given back on leaving."""
        taken = 0

        def hold(n: int) -> None:
            nonlocal taken
            if self.held + n > self.cap:
                raise ApiError(503, "busy", f"the request bodies in the server hold {self.held} bytes; {n} more "
                                            f"would pass the limit of {self.cap}; retry shortly",
                               headers={"Retry-After": "1"})
            self.held += n
            taken += n

        try:
            yield hold
        finally:
            self.held -= taken


async def _read_body(request: Request, cap: int, length: int | None, hold: Callable[[int], None]) -> bytes:
    """The whole body as bytes, once, within cap bytes, the body timeout (408) and the memory
    of all bodies (hold: 503)."""
    timeout_ms = settings_of(request).body_timeout_ms
    held = length or 0
    hold(held)  # a declared length is held from the start
    chunks, size = [], 0
    try:
        async with asyncio.timeout(timeout_ms / 1000):
            async for chunk in request.stream():
                size += len(chunk)
                if size > cap:
                    raise ApiError(413, "too_large", f"the body exceeds the limit of {cap} bytes")
                if length is not None and size > length:
                    raise ApiError(422, "invalid_request", f"body: longer than its Content-Length of {length} bytes")
                if size > held:
                    hold(size - held)
                    held = size
                chunks.append(chunk)
    except TimeoutError:
        raise ApiError(408, "body_timeout", f"the body did not arrive within {timeout_ms} ms") from None
    except ClientDisconnect:  # a 499, and no traceback in the log
        raise ApiError(499, "client_gone", "the client closed the connection before the body ended") from None
    if length is not None and size != length:
        raise ApiError(422, "invalid_request", f"body: {size} bytes, fewer than its Content-Length of {length}")
    return b"".join(chunks)


def _require_json(request: Request) -> None:
    content_type = request.headers.get("content-type", "")
    media = content_type.split(";")[0].strip().lower()
    if media != "application/json" and not media.endswith("+json"):
        raise ApiError(415, "unsupported_media_type",
                       f"the body must be JSON (Content-Type: application/json), got {content_type[:80] or 'no Content-Type'}")


async def convert_body(request: Request):
    """A /convert or /convert/diagram body: JSON within max_convert_bytes."""
    _require_json(request)
    cap = settings_of(request).max_convert_bytes
    length = _declared_length(request, cap, required=False)
    async with request.app.state.bodies.holding() as hold:
        yield await _read_body(request, cap, length, hold)


async def scene_body(request: Request):
    """The scene JSON and any mesh files: a JSON body, or multipart/form-data with a part
    named scene and one part per mesh file (objects name them as {"mesh": {"file": ...}}).
    Never parsed here: zraster.load reads the scene."""
    cap = settings_of(request).max_body_bytes
    content_type = request.headers.get("content-type", "")
    multipart = content_type.split(";")[0].strip().lower() == "multipart/form-data"
    if not multipart:
        _require_json(request)
    length = _declared_length(request, cap, required=multipart)
    async with request.app.state.bodies.holding() as hold:
        body = await _read_body(request, cap, length, hold)
        if not multipart:
            yield body, {}
            return
        hold(len(body))  # the parts are a copy
        parts = multipart_parts(body, content_type)
        del body
        if "scene" not in parts:
            raise ApiError(422, "invalid_request", "scene: a multipart body needs a part named scene", "scene")
        yield parts.pop("scene"), parts


def multipart_parts(body: bytes, content_type: str) -> dict[str, bytes]:
    """The parts of a multipart/form-data body held in memory, by name: nothing is spooled."""
    from python_multipart.multipart import MultipartParser, parse_options_header

    boundary = parse_options_header(content_type)[1].get(b"boundary")
    if not boundary:
        raise ApiError(422, "invalid_request", "body: multipart/form-data without a boundary")
    parts: dict[str, bytes] = {}
    part = {"headers": {}, "field": b"", "value": b"", "data": []}

    def header_end():
        part["headers"][part["field"].lower()] = part["value"]
        part["field"], part["value"] = b"", b""

    def part_end():
        disposition = parse_options_header(part["headers"].get(b"content-disposition", b""))[1]
        name = disposition.get(b"name", b"").decode("utf-8", "replace")
        if not name:
            raise ApiError(422, "invalid_request", "body: a multipart part without a name")
        if name in parts:
            raise ApiError(422, "invalid_request", f"body: two multipart parts named {name[:80]!r}")
        if len(parts) >= MAX_PARTS:
            raise ApiError(413, "too_large", f"body: more than {MAX_PARTS} multipart parts")
        parts[name] = b"".join(part["data"])
        part.update(headers={}, data=[])

    callbacks = {
        "on_header_field": lambda d, s, e: part.__setitem__("field", part["field"] + d[s:e]),
        "on_header_value": lambda d, s, e: part.__setitem__("value", part["value"] + d[s:e]),
        "on_header_end": header_end,
        "on_part_data": lambda d, s, e: part["data"].append(d[s:e]),
        "on_part_end": part_end,
    }
    parser = MultipartParser(boundary, callbacks, max_size=len(body))
    try:
        parser.write(body)
        parser.finalize()
    except ApiError:
        raise
    except Exception as e:  # python-multipart's own errors
        raise ApiError(422, "invalid_request", f"body: not readable multipart/form-data ({e})"[:300]) from None
    return parts


class Work:
    """The render slots: requests wait for one without holding a thread (asyncio), and the
    work itself runs on threads of its own, so /healthz never waits behind it."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.slots = asyncio.Semaphore(settings.max_concurrent_renders)
        self.pool = ThreadPoolExecutor(settings.max_concurrent_renders, thread_name_prefix="zraster-work")
        self.idle_rss = memory.resident_bytes()
        self.running = 0  # a counter the tests read: work on the pool now
        self.started = 0  # work ever started: tells a quiet spell from a busy one

    async def _slot(self) -> None:
        s = self.settings
        if not self.slots.locked():
            await self.slots.acquire()
            return
        try:
            await asyncio.wait_for(self.slots.acquire(), s.queue_wait_ms / 1000)
        except TimeoutError:
            raise ApiError(503, "busy", f"all {s.max_concurrent_renders} render slots are busy; retry shortly",
                           headers={"Retry-After": "1"}) from None

    async def run(self, request: Request, cancel: Cancel, what: str, fn: Callable, *args):
        """fn(*args) on a work thread once a slot is free, stopped (cancel set) past the time
        budget and answered 504 then, at the latest _GRACE_S after it, even if it ends in
        between; the slot is held until fn ends."""
        await self._slot()
        loop = asyncio.get_running_loop()
        budget_ms = self.settings.render_timeout_ms
        expired = asyncio.Event()
        timer = loop.call_later(budget_ms / 1000, lambda: (expired.set(), cancel.set()))
        self.running += 1
        self.started += 1
        future = loop.run_in_executor(self.pool, fn, *args)

        def ended(f):
            self.running -= 1
            timer.cancel()
            self.slots.release()
            if self.running == 0:
                loop.call_later(_QUIET_S, self._give_back_if_quiet, self.started)
            if not f.cancelled():
                f.exception()  # retrieved: one answered 504 already would warn in the log

        future.add_done_callback(ended)
        try:
            result = await asyncio.wait_for(asyncio.shield(future), budget_ms / 1000 + _GRACE_S)
        except (RenderCancelled, TimeoutError):
            result = None
            expired.set()
        if not expired.is_set():
            return result
        cancel.set()
        if getattr(request.state, "client_gone", False):  # nobody is listening: stop, say so in the log
            raise ApiError(499, "client_gone", f"the client closed the connection; {what} was stopped")
        raise ApiError(504, "render_timeout", f"{what} took longer than the budget of {budget_ms} ms and was stopped")

    def _give_back_if_quiet(self, started: int) -> None:
        """Memory back to the system once no work has started for _QUIET_S: requests one after
        another keep their warm memory, and a server left alone returns to its idle size."""
        if self.running == 0 and self.started == started:
            self.pool.submit(memory.give_back_if_over, self.idle_rss, self.settings.trim_above_bytes)

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


@asynccontextmanager
async def watching(request: Request):
    """A Cancel that is set when the client goes away (polled every 0.1 s once the body is read)."""
    cancel = Cancel()

    async def watch():
        while not cancel.is_set:
            if await request.is_disconnected():
                request.state.client_gone = True
                cancel.set()
                return
            await asyncio.sleep(0.1)

    task = asyncio.create_task(watch())
    try:
        yield cancel
    finally:
        task.cancel()


def work_of(request: Request) -> Work:
    return request.app.state.work
