"""Fixtures shared by the test files: a real uvicorn server on a free loopback port."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time

import httpx
import pytest


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def server():
    port = _free_port()
    # One core worker per render, so that two requests at once can only use both cores
    # if the GIL is released around the core.
    log = tempfile.TemporaryFile()  # a file, not a pipe: a full pipe would stall the server
    proc = subprocess.Popen([sys.executable, "-m", "zraster", "serve", "--port", str(port), "--render-threads", "1",
                             "--max-side", "2048", "--max-triangles", "200000", "--log-level", "warning"],
                            stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ))
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while True:
        try:
            if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            log.seek(0)
            raise RuntimeError("server did not start: " + log.read().decode(errors="replace"))
        time.sleep(0.1)
    yield url
    proc.terminate()
    proc.wait(timeout=10)


