"""Start `zraster serve` on a free loopback port and wait until it answers (benchmarks and tests)."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(*args: str, log=subprocess.DEVNULL, port: int | None = None, timeout: float = 30):
    """(process, url) of a server started with these `zraster serve` arguments."""
    port = port or free_port()
    proc = subprocess.Popen([sys.executable, "-m", "zraster", "serve", "--port", str(port), "--log-level", "warning",
                             *args], stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout
    while True:
        try:
            if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"the server did not start (exit {proc.poll()})")
        time.sleep(0.1)
