"""The CIE 1931 xy chromaticity diagram, with the sRGB gamut and any colors on it, as a PNG.

The axes have a fixed place in the picture, so a point's pixel is known from its xy alone:
see pixel_of(). The spectral locus is the core's colour-matching table, 360 to 830 nm.
"""

from __future__ import annotations

import io

import numpy as np

from .color import convert

SIZE_PX = 640          # the picture is SIZE_PX x SIZE_PX
AXES = (0.1, 0.08, 0.86, 0.86)  # left, bottom, width, height, as fractions of the picture
X_RANGE, Y_RANGE = (0.0, 0.8), (0.0, 0.9)
GAMUT_COLOR = "#ff00ff"


def pixel_of(x: float, y: float) -> tuple[float, float]:
    """Column and row (row 0 at the top) where chromaticity (x, y) is drawn."""
    left, bottom, width, height = AXES
    u = left + width * (x - X_RANGE[0]) / (X_RANGE[1] - X_RANGE[0])
    v = bottom + height * (y - Y_RANGE[0]) / (Y_RANGE[1] - Y_RANGE[0])
    return u * SIZE_PX, (1 - v) * SIZE_PX


def chromaticity_png(values=None, space: str = "rgb") -> bytes:
    """The diagram; values (colors of space) are marked by their xy."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = convert([] if values is None else values, space, "xyy").reshape(-1, 3)[:, :2]  # checks space too
    nm = np.arange(360.0, 831.0)
    locus = convert(nm[:, None], "wavelength", "xyy")[:, :2]
    primaries = convert(np.eye(3), "rgb", "xyy")[:, :2]

    fig = plt.figure(figsize=(SIZE_PX / 100, SIZE_PX / 100), dpi=100)
    ax = fig.add_axes(AXES)
    ax.set_xlim(*X_RANGE)
    ax.set_ylim(*Y_RANGE)
    ax.fill(locus[:, 0], locus[:, 1], color="#f2f2f2", zorder=0)
    ax.plot(np.r_[locus[:, 0], locus[0, 0]], np.r_[locus[:, 1], locus[0, 1]], color="black", lw=1)
    for wavelength in (460, 480, 500, 520, 540, 560, 580, 600, 620):
        x, y = locus[wavelength - 360]
        ax.annotate(f"{wavelength}", (x, y), fontsize=7, xytext=(4, 2), textcoords="offset points")
    ax.fill(primaries[:, 0], primaries[:, 1], fill=False, edgecolor=GAMUT_COLOR, lw=1.5, zorder=2)
    ax.scatter(primaries[:, 0], primaries[:, 1], s=40, color=GAMUT_COLOR, zorder=3, label="sRGB primaries")
    ax.scatter([0.3127], [0.3290], marker="+", s=60, color="black", zorder=3, label="D65")
    if len(points):
        ax.scatter(points[:, 0], points[:, 1], s=30, color="#1f77b4", edgecolor="black", zorder=4, label="colors")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title("CIE 1931 chromaticity, sRGB gamut", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=100)
    plt.close(fig)
    return out.getvalue()
