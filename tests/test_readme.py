"""Every shell and Python example in README.md, run as written against a real `zraster serve`.

Each block runs in its own tmp_path (with the repository's examples/ beside it), its URLs pointed
at the server's port and `.venv/bin/` at this environment's; a line `#> TEXT` in a block is what
the block prints; every image the block writes must exist and not be blank. Blocks of `make`
commands alone (which install and run everything) are what `make test` itself is, so not run here."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import zraster
from bench.server import start_server

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")
BLOCKS = [(m.group(1), m.group(2)) for m in re.finditer(r"^```(sh|python)\n(.*?)^```", README, re.S | re.M)]
RUN = [(lang, code) for lang, code in BLOCKS
       if not all(line.startswith("make ") for line in code.splitlines() if line.strip())]
IMAGE = re.compile(r"\bout/[\w./-]+\.(?:png|exr|tiff?)\b")
WRITES = re.compile(r"""(?:-o |--out |open\(")([^\s"']+)""")


@pytest.fixture(scope="module")
def default_server():
    """`zraster serve` with its default limits, on a free loopback port: what the README describes."""
    proc, url = start_server()
    yield url
    proc.terminate()
    proc.wait(timeout=10)


def blank(path: Path) -> bool:
    """Blank: fewer than 1% of the pixels unlike the most common one (an all-black render is blank)."""
    pixels = zraster.decode(path.read_bytes(), path.suffix[1:])
    flat = pixels.reshape(-1, pixels.shape[-1] if pixels.ndim == 3 else 1)
    _, counts = np.unique(flat, axis=0, return_counts=True)
    return flat.shape[0] - counts.max() < 0.01 * flat.shape[0]


def run_block(lang: str, code: str, url: str, cwd: Path) -> str:
    code = code.replace("http://127.0.0.1:8000", url).replace(".venv/bin/", str(Path(sys.executable).parent) + "/")
    (cwd / "examples").symlink_to(ROOT / "examples")
    command = ["bash", "-euo", "pipefail", "-c", code] if lang == "sh" else [sys.executable, "-c", code]
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, f"the README's {lang} block failed:\n{code}\n{done.stdout}\n{done.stderr}"
    return done.stdout


def test_the_readme_has_runnable_examples_for_http_python_and_the_cli():
    assert len([1 for lang, _ in RUN if lang == "sh"]) >= 4 and len([1 for lang, _ in RUN if lang == "python"]) >= 3
    assert BLOCKS[0] == ("sh", BLOCKS[0][1]) and BLOCKS[0][1].startswith("make serve") and "make test" in BLOCKS[0][1]


def test_every_example_writes_into_the_ignored_out_folder():
    written = [path for _, code in RUN for path in WRITES.findall(code)]
    assert written and all(path.startswith("out/") for path in written), written
    assert "out/" in (ROOT / ".gitignore").read_text().splitlines()


@pytest.mark.parametrize("lang,code", RUN, ids=[f"{i}-{lang}" for i, (lang, _) in enumerate(RUN)])
def test_a_readme_example_runs_and_makes_what_it_says(lang, code, default_server, tmp_path):
    stdout = run_block(lang, code, default_server, tmp_path)
    printed = [line.strip() for line in stdout.splitlines()]
    for expected in (line[3:].strip() for line in code.splitlines() if line.startswith("#> ")):
        assert expected in printed, f"expected {expected!r} among what the block printed: {printed}"
    for name in IMAGE.findall(code):
        path = tmp_path / name
        assert path.is_file(), f"{name} was not written"
        assert not blank(path), f"{name} is blank"
    images = [p for p in (tmp_path / "out").rglob("*") if p.suffix in (".png", ".exr", ".tif", ".tiff")]
    assert all(not blank(p) for p in images), [p.name for p in images if blank(p)]
