"""uvicorn's httptools protocol with a limit on open connections and a timeout on request headers.

uvicorn bounds an idle keep-alive connection (timeout_keep_alive) but neither how many
connections are open nor how long a request's line and headers may take: 20k idle
connections used every file descriptor, and a client sending a header byte now and then
held its connection for ever. Past max_connections a new connection closes the connection
that has been idle longest (waiting for its first request or its next one), so a new client
such as a liveness probe always gets in while idle connections flood the server; when every
connection is in the middle of a request, the new one is answered 503 and closed. Headers not
complete within header_timeout_ms close the connection (408).
"""

from __future__ import annotations

import resource
import time

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from .settings import Settings

_BUSY = (b"HTTP/1.1 503 Service Unavailable\r\ncontent-type: text/plain\r\nretry-after: 1\r\n"
         b"connection: close\r\ncontent-length: 27\r\n\r\ntoo many open connections\r\n")
_SLOW = (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: text/plain\r\nconnection: close\r\n"
         b"content-length: 36\r\n\r\nthe request headers came too slowly\r\n")


MAX_HEADER_BYTES = 64 * 1024  # a request line and headers past this are a 400, and the connection closed


class GuardedHttpTools(HttpToolsProtocol):
    """Its limits are the environment's (`zraster serve` sets it, and worker processes inherit it)."""

    settings: Settings = Settings.from_env()
    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self._header_timer, self._header_bytes, self._idle_since = None, 0, time.monotonic()
        if len(self.connections) > self.settings.max_connections and not self._close_longest_idle():
            transport.write(_BUSY)
            transport.close()
            return
        self._arm_header_timer()

    def _close_longest_idle(self) -> bool:
        idle = [c for c in self.connections if c is not self and getattr(c, "_idle_since", None) is not None
                and not c.transport.is_closing()]
        if not idle:
            return False
        min(idle, key=lambda c: c._idle_since).transport.close()
        return True

    def _arm_header_timer(self) -> None:
        self._disarm_header_timer()
        self._header_timer = self.loop.call_later(self.settings.header_timeout_ms / 1000, self._headers_too_slow)

    def _disarm_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _headers_too_slow(self) -> None:
        self._header_timer = None
        if not self.transport.is_closing():
            self.transport.write(_SLOW)
            self.transport.close()

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._header_bytes = 0
        if self._header_timer is None:  # a keep-alive connection's next request
            self._arm_header_timer()

    def _count_header_bytes(self, n: int) -> None:
        self._header_bytes += n
        if self._header_bytes > MAX_HEADER_BYTES:  # raised through the parser: uvicorn answers 400 and closes
            raise ValueError(f"request line and headers over {MAX_HEADER_BYTES} bytes")

    def on_url(self, url: bytes) -> None:
        self._count_header_bytes(len(url))
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._count_header_bytes(len(name) + len(value) + 4)
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._disarm_header_timer()
        self._idle_since = None  # in a request: never closed for a newcomer
        super().on_headers_complete()

    def on_response_complete(self) -> None:
        self._idle_since = time.monotonic()
        super().on_response_complete()

    def connection_lost(self, exc) -> None:
        self._disarm_header_timer()
        super().connection_lost(exc)


def raise_open_files_limit(connections: int) -> None:
    """The soft limit on open files raised towards the hard one, to hold `connections`
    sockets and the process's own files; refused when even the hard limit cannot."""
    need = connections + 256
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != resource.RLIM_INFINITY and soft < need:
        if hard != resource.RLIM_INFINITY and hard < need:
            raise ValueError(f"max_connections: {connections} connections need {need} open files, "
                             f"but the hard limit is {hard} (ulimit -n)")
        resource.setrlimit(resource.RLIMIT_NOFILE, (need, hard))
