"""Colors per second for rgb -> lab: zraster's core against the same conversion in numpy.

    python -m bench.color_speed [N]

Both run in this process, alternating, 7 times each; the medians and their ratio are printed.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

import zraster

EPS, KAPPA = 216 / 24389, 24389 / 27


def numpy_rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    m = zraster.convert(np.eye(3), "rgb", "xyz").T
    white = m.sum(axis=1)
    t = (rgb @ m.T) / white
    f = np.where(t > EPS, np.cbrt(t), (KAPPA * t + 16) / 116)
    return np.stack([116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]), 200 * (f[:, 1] - f[:, 2])], axis=1)


def main(argv: list[str]) -> None:
    n = int(argv[0]) if argv else 1_000_000
    rgb = np.random.default_rng(1).random((n, 3))
    core, ref = [], []
    for _ in range(7):
        t = time.perf_counter(); out = zraster.convert(rgb, "rgb", "lab"); core.append(time.perf_counter() - t)
        t = time.perf_counter(); want = numpy_rgb_to_lab(rgb); ref.append(time.perf_counter() - t)
    err = np.abs(out - want).max()
    c, r = statistics.median(core), statistics.median(ref)
    print(f"rgb->lab, {n} colors, median of 7")
    print(f"  zraster core: {c * 1e3:8.1f} ms  {n / c / 1e6:6.1f} M colors/s")
    print(f"  numpy:        {r * 1e3:8.1f} ms  {n / r / 1e6:6.1f} M colors/s")
    print(f"  ratio numpy/core: {r / c:.2f}   max |difference|: {err:.2e}")


if __name__ == "__main__":
    main(sys.argv[1:])
