"""zraster: a small, exact z-buffer renderer and color converter around a C++ core.

    import zraster
    image = zraster.render({"width": 64, "height": 48, "objects": [...]})   # (48, 64, 3) uint8
    png = zraster.render_png("scene.json")
    yiq = zraster.convert([1, 0, 0], "rgb", "yiq")
"""

from __future__ import annotations

from ._core import CORE_VERSION, CoreError, RenderCancelled
from .color import SPACES, convert
from . import image
from .image import decode, encode
from .render import Cancel, RenderResult, Stats, render, render_encoded, render_result
from .scene import Limits, Scene, SceneError, SceneTooLarge, load

__version__ = CORE_VERSION  # one version for the package and the core (CMakeLists.txt, pyproject.toml)


def render_png(scene, *, compression: int = image.PNG_COMPRESSION, threads: int = 0) -> bytes:
    """The scene rendered and encoded as PNG by OpenImageIO (compression: zlib level 0 .. 9).
    Rows are encoded as they become final, while the core renders the rest."""
    return render_encoded(scene, "png", compression=compression, threads=threads)[0]


__all__ = ["CORE_VERSION", "Cancel", "CoreError", "Limits", "RenderCancelled", "RenderResult", "SPACES", "Scene", "SceneError",
           "SceneTooLarge", "Stats",
           "convert", "decode", "encode", "load", "render", "render_png", "render_result"]
