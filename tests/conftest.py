"""Fixtures shared by the test files: a real uvicorn server on a free loopback port."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings
from hypothesis.configuration import set_hypothesis_home_dir

# Tests write only to temporary folders: hypothesis keeps nothing in the tree.
set_hypothesis_home_dir(tempfile.mkdtemp(prefix="zraster-hypothesis-"))
settings.register_profile("zraster", database=None)
settings.load_profile("zraster")

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # bench/ holds the server helper
from bench.server import start_server  # noqa: E402


@pytest.fixture(scope="session")
def server_process():
    """(process, url) of the session's server. One core worker per render, so that two
    requests at once can only use both cores if the GIL is released around the core."""
    with tempfile.TemporaryFile() as log:  # a file, not a pipe: a full pipe would stall the server
        proc, url = start_server("--render-threads", "1", "--max-side", "2048", "--max-triangles", "200000", log=log)
        yield proc, url
        proc.terminate()
        proc.wait(timeout=10)


@pytest.fixture(scope="session")
def server(server_process):
    return server_process[1]
