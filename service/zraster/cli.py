"""The zraster command: serve, render, convert (also as python -m zraster)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

SUFFIXES = {".png": "png", ".exr": "exr", ".tif": "tiff", ".tiff": "tiff"}

# zlib-ng's zlib-compatible library, built into the package (CMakeLists.txt).
ZLIB_NG = Path(__file__).resolve().parent / "zlib-ng" / "libz.so.1"


def with_zlib_ng(env) -> dict:
    """env with the package's zlib-ng appended to LD_PRELOAD, after a sanitizer's, which must come first."""
    return dict(env, LD_PRELOAD=f"{env.get('LD_PRELOAD', '')} {ZLIB_NG}".strip())


def _preload_zlib_ng() -> None:
    """Start this command again with the package's zlib-ng preloaded in zlib's place (Linux):
    OpenImageIO's PNG writer, Python's zlib and every other zlib user of the process then
    share that one library, which deflates the service's PNGs faster and smaller. Left as it
    is where the package has none, with ZRASTER_SYSTEM_ZLIB=1, or if starting again fails."""
    if (not sys.platform.startswith("linux") or not ZLIB_NG.is_file() or os.environ.get("ZRASTER_SYSTEM_ZLIB") == "1"
            or any(c in str(ZLIB_NG) for c in " :")):  # LD_PRELOAD splits paths at both
        return
    if str(ZLIB_NG) in os.environ.get("LD_PRELOAD", "").replace(":", " ").split():
        return  # this is the new start
    try:
        os.execve(sys.executable, sys.orig_argv, with_zlib_ng(os.environ))
    except OSError:
        pass


def _serve(args) -> int:
    import uvicorn

    from .api.settings import FLAGS, Settings

    # Workers are separate processes: the limits reach them through the environment.
    for name in FLAGS:
        value = getattr(args, name)
        if value is not None:
            os.environ[f"ZRASTER_{name.upper()}"] = str(value)
    try:
        settings = Settings.from_env()  # refuse bad limits before starting
        from .api.connections import GuardedHttpTools, raise_open_files_limit
        raise_open_files_limit(settings.max_connections)
    except ValueError as e:
        print(f"zraster serve: {e}", file=sys.stderr)
        return 2
    GuardedHttpTools.settings = settings
    uvicorn.run("zraster.app:create_app", factory=True, host=args.host, port=args.port, workers=args.workers,
                log_level=args.log_level, http=GuardedHttpTools, timeout_keep_alive=settings.keepalive_timeout_ms / 1000,
                backlog=min(2048, settings.max_connections))
    return 0


def _render(args) -> int:
    import zraster

    out = Path(args.output)
    fmt = args.format or SUFFIXES.get(out.suffix.lower())
    if fmt is None:
        print(f"zraster render: cannot tell the format of {out.name}; use .png, .exr or .tiff, or --format",
              file=sys.stderr)
        return 2
    try:
        scene = zraster.load(args.scene)
        if fmt == "exr":
            result = zraster.render_result(scene, linear=True)
            data = zraster.encode(result.linear, fmt)
        else:
            data, result = zraster.render_encoded(scene, fmt)
    except zraster.SceneError as e:
        print(f"zraster render: {args.scene}: {e}", file=sys.stderr)
        return 1
    out.write_bytes(data)
    if args.stats:
        print(json.dumps(result.stats.as_dict(), indent=2))
    return 0


def _colors(args, command: str):
    """The numbers of the command line as colors of --from, or None after saying what is wrong."""
    import zraster

    k = zraster.color.components(args.src) if args.src in zraster.SPACES else 0
    if k == 0:
        print(f"zraster {command}: --from: unknown color space {args.src!r}; known: {', '.join(zraster.SPACES)}",
              file=sys.stderr)
        return None
    if len(args.values) % k:
        print(f"zraster {command}: a {args.src} color has {k} components; got {len(args.values)} numbers",
              file=sys.stderr)
        return None
    return [args.values[i:i + k] for i in range(0, len(args.values), k)]


def _convert(args) -> int:
    import zraster

    colors = _colors(args, "convert")
    if colors is None:
        return 2
    try:
        out = zraster.convert(colors, args.src, args.dst)
    except ValueError as e:
        print(f"zraster convert: {e}", file=sys.stderr)
        return 1
    for row in out:
        print(" ".join(repr(float(x)) for x in row))
    return 0


def _diagram(args) -> int:
    from .diagram import chromaticity_png

    colors = _colors(args, "diagram")
    if colors is None:
        return 2
    try:
        data = chromaticity_png(colors or None, args.src)
    except ValueError as e:
        print(f"zraster diagram: {e}", file=sys.stderr)
        return 1
    Path(args.output).write_bytes(data)
    return 0


def _batch(args) -> int:
    import zraster
    from .batch import run

    if args.engine == "dask" and not args.address:
        print("zraster batch: --engine dask needs --address of a scheduler", file=sys.stderr)
        return 2
    try:
        written = run(args.scenes, args.out, workers=args.workers,
                      address=args.address if args.engine == "dask" else None, progress=not args.quiet)
    except zraster.SceneError as e:
        print(f"zraster batch: {e}", file=sys.stderr)
        return 1
    print(f"wrote {len(written)} images to {args.out}")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="zraster", description="A small, exact z-buffer renderer and color converter.")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("serve", help="run the HTTP service")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--log-level", default="info")
    from .api.settings import FLAGS
    for name, text in FLAGS.items():
        s.add_argument(f"--{name.replace('_', '-')}", type=int, help=f"{text} (ZRASTER_{name.upper()})")
    s.set_defaults(run=_serve)

    r = sub.add_parser("render", help="render a scene file")
    r.add_argument("scene", help="scene .json file")
    r.add_argument("-o", "--output", required=True, help="image file: .png, .exr or .tiff")
    r.add_argument("--format", choices=["png", "exr", "tiff"], help="override the format the extension gives")
    r.add_argument("--stats", action="store_true", help="print the render statistics as JSON")
    r.set_defaults(run=_render)

    c = sub.add_parser("convert", help="convert colors, e.g. convert --from rgb --to yiq 1 0 0")
    c.add_argument("--from", dest="src", required=True)
    c.add_argument("--to", dest="dst", required=True)
    c.add_argument("values", nargs="+", type=float, help="the components of one or more colors")
    c.set_defaults(run=_convert)

    d = sub.add_parser("diagram", help="draw colors on the CIE 1931 chromaticity diagram")
    d.add_argument("--from", dest="src", default="rgb")
    d.add_argument("-o", "--output", required=True, help="PNG file")
    d.add_argument("values", nargs="*", type=float, help="the components of the colors to mark")
    d.set_defaults(run=_diagram)

    b = sub.add_parser("batch", help="render many scene files to DIR/<name>.png")
    b.add_argument("scenes", nargs="+", help="scene .json files")
    b.add_argument("--out", required=True, help="output folder")
    b.add_argument("--engine", choices=["local", "dask"], default="local",
                   help="local: threads on this machine's cores; dask: an existing Dask cluster")
    b.add_argument("--address", help="the Dask scheduler, e.g. tcp://10.0.0.5:8786")
    b.add_argument("--workers", type=int, help="local threads (default: one per core)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(run=_batch)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if argv is None and args.command == "serve":  # the command line's own process, which it can start again
        _preload_zlib_ng()
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
