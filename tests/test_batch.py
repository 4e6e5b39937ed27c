"""Batch renders: local threads and a local Dask cluster give the same images as single renders."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

import zraster
from scenes import lit_spheres


def fifty_scenes(folder):
    paths = []
    for i in range(50):
        doc = lit_spheres(40 + i % 7, 30 + i % 5)
        doc["camera"] = {"eye": [np.cos(i / 8) * 5, 1.5, np.sin(i / 8) * 5]}  # a turntable
        path = folder / f"frame{i:02d}.json"
        path.write_text(json.dumps(doc))
        paths.append(path)
    return paths


def same_as_single(paths, out):
    for p in paths:
        np.testing.assert_array_equal(zraster.decode((out / (p.stem + ".png")).read_bytes()), zraster.render(p))


def test_local_batch_from_the_cli(tmp_path):
    paths = fifty_scenes(tmp_path)
    run = subprocess.run([sys.executable, "-m", "zraster", "batch", *map(str, paths), "--out", str(tmp_path / "out"),
                          "--quiet"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "wrote 50 images" in run.stdout
    same_as_single(paths, tmp_path / "out")


def test_batch_on_a_local_dask_cluster(tmp_path):
    from dask import distributed

    from zraster.batch import run

    paths = fifty_scenes(tmp_path)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  local_directory=str(tmp_path / "dask")) as cluster:
        run(paths, tmp_path / "out", address=cluster.scheduler_address, progress=False)
    same_as_single(paths, tmp_path / "out")


def test_a_bad_scene_is_named_before_any_work(tmp_path):
    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    good.write_text(json.dumps(lit_spheres(8, 8)))
    bad.write_text('{"width": -2}')
    run = subprocess.run([sys.executable, "-m", "zraster", "batch", str(good), str(bad), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True)
    assert run.returncode == 1 and f"{bad}: width: must be 1 .. 32768" in run.stderr
    assert not (tmp_path / "o" / "good.png").exists()
