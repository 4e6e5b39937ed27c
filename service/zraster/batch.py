"""Many scenes to many images: on this machine's cores, or on a Dask cluster.

Scenes are validated here first, so a bad file is reported by name before any work is sent;
each worker renders a loaded Scene and sends back PNG bytes, which are written here, so the
workers need neither the scene files nor the output folder.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Iterable

from .image import encode
from .render import render
from .scene import SceneError, load


def render_png_of(scene) -> bytes:
    """One scene to PNG bytes with one core worker: the batch runs many of these at once."""
    return encode(render(scene, threads=1), "png")


def run(paths: Iterable[str | Path], out: str | Path, *, workers: int | None = None,
        address: str | None = None, progress: bool = True) -> list[Path]:
    """Render every scene file to out/<name>.png; address: a Dask scheduler, else local threads."""
    paths = [Path(p) for p in paths]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scenes = []
    for p in paths:
        try:
            scenes.append(load(p))
        except SceneError as e:
            raise SceneError(f"{p}: {e}") from None
    targets = [out / (p.stem + ".png") for p in paths]
    bar = _progress(len(scenes), progress)
    if address:
        from dask.distributed import Client, as_completed as dask_completed

        with Client(address) as client:
            futures = {client.submit(render_png_of, s, pure=False): t for s, t in zip(scenes, targets)}
            for future in dask_completed(futures):
                futures[future].write_bytes(future.result())
                bar.update(1)
    else:
        # The GIL is released in the core, so threads use every core with no pickling.
        with ThreadPoolExecutor(workers or os.cpu_count() or 1) as pool:
            futures = {pool.submit(render_png_of, s): t for s, t in zip(scenes, targets)}
            for future in as_completed(futures):
                futures[future].write_bytes(future.result())
                bar.update(1)
    bar.close()
    return targets


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="scene", disable=not enabled)
