"""An independent float64 reference renderer, written from the scene format alone.

It shares no code with the core: its own camera matrices, transforms, near-plane
clipping, exact (unsnapped) float64 edge functions with the top-left rule, eye-space
depth, perspective-correct interpolation and the lighting formula, vectorized with
numpy. Only the primitives' meshes come from zraster (the contract says they are
conveniences, not pixel-exact). Slow, small scenes only.
"""

from __future__ import annotations

import math

import numpy as np

import zraster


# ---- the document, with the contract's defaults ---------------------------------

def _rgb(value, default):
    if value is None:
        value = default
    return np.full(3, float(value)) if np.isscalar(value) else np.asarray(value, float)


def _normalize(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, v / np.where(n > 0, n, 1), 0.0)


def look_at(eye, target, up):
    f = _normalize(np.subtract(target, eye))
    s = _normalize(np.cross(f, up))
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_deg, aspect, near, far):
    t = 1 / math.tan(math.radians(fov_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = t / aspect, t
    m[2, 2], m[2, 3] = -(far + near) / (far - near), -2 * far * near / (far - near)
    m[3, 2] = -1
    return m


def ortho(height, aspect, near, far):
    h, w = height / 2, height / 2 * aspect
    m = np.eye(4)
    m[0, 0], m[1, 1], m[2, 2] = 1 / w, 1 / h, -2 / (far - near)
    m[2, 3] = -(far + near) / (far - near)
    return m


def model_matrix(t):
    if t is None:
        return np.eye(4)
    if isinstance(t, list):
        return np.asarray(t, float)
    if "matrix" in t:
        return np.asarray(t["matrix"], float)
    ax, ay, az = (math.radians(a) for a in t.get("rotate_deg", [0, 0, 0]))
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    rz = np.array([[math.cos(az), -math.sin(az), 0], [math.sin(az), math.cos(az), 0], [0, 0, 1]])
    s = t.get("scale", 1)
    s = [s] * 3 if np.isscalar(s) else s
    m = np.eye(4)
    m[:3, :3] = rz @ ry @ rx @ np.diag(s)
    m[:3, 3] = t.get("translate", [0, 0, 0])
    return m


PRIMITIVE_CODES = {"cube": 0, "sphere": 1, "pyramid": 2, "plane": 3}
PRIMITIVE_DEFAULTS = {"cube": ("size",), "sphere": ("radius", "segments", "rings"),
                      "pyramid": ("base", "height"), "plane": ("size",)}
DEFAULT_VALUES = {"size": 2.0, "radius": 1.0, "segments": 32, "rings": 16, "base": 2.0, "height": 2.0}


def mesh_of(obj):
    if "mesh" in obj:
        m = obj["mesh"]
        p = np.asarray(m["positions"], float).reshape(-1, 3)
        t = np.asarray(m["triangles"], int).reshape(-1, 3)
        n = np.asarray(m["normals"], float).reshape(-1, 3) if m.get("normals") is not None else None
        if n is None:  # area-weighted average of adjacent face normals
            face = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
            n = np.zeros_like(p)
            for k in range(3):
                np.add.at(n, t[:, k], face)
        return p, t, n
    prim = obj["primitive"]
    params = [float(prim.get(k, DEFAULT_VALUES[k])) for k in PRIMITIVE_DEFAULTS[prim["type"]]]
    p, t, n = zraster.scene.primitive_mesh(PRIMITIVE_CODES[prim["type"]], params)
    return np.array(p), np.array(t, int), np.array(n)


def lights_of(doc):
    out = []  # (directional, position or to-light, intensity)
    for l in doc.get("lights", []):
        inten = _rgb(l.get("intensity"), 1.0)
        if l["type"] == "point":
            out.append((False, np.asarray(l["position"], float), inten))
        elif l["type"] == "directional":
            out.append((True, _normalize(-np.asarray(l["direction"], float)), inten))
        else:
            nu, nv = l.get("samples", [4, 4])
            u, v = np.asarray(l["u"], float), np.asarray(l.get("v", [0, 0, 0]), float)
            for a in range(nu):
                for b in range(nv):
                    pos = np.asarray(l["position"], float) + ((a + .5) / nu - .5) * u + ((b + .5) / nv - .5) * v
                    out.append((False, pos, inten / (nu * nv)))
    return out


# ---- lighting -------------------------------------------------------------------

def illuminate(P, N, mat, ctx):
    """I = ka Ia C + sum Il [kd C max(0, N.L) + ks S], vectorized over rows of P, N."""
    C = np.asarray(mat.get("color", [1, 1, 1]), float)
    ka, kd, ks, ns = (float(mat.get(k, d)) for k, d in (("ka", .1), ("kd", .7), ("ks", .2), ("ns", 32)))
    V = np.broadcast_to(ctx["to_eye"], P.shape) if ctx["ortho"] else _normalize(ctx["eye"] - P)
    I = np.tile(ka * ctx["ambient"] * C, (len(P), 1))
    for directional, where, inten in ctx["lights"]:
        L = np.broadcast_to(where, P.shape) if directional else _normalize(where - P)
        ndl = np.sum(N * L, axis=1)
        lit = ndl > 0
        if ctx["specular"] == "blinn":
            base = np.sum(N * _normalize(L + V), axis=1)
        else:
            R = 2 * ndl[:, None] * N - L
            base = np.sum(R * V, axis=1)
        S = np.power(np.maximum(0.0, base), ns)
        term = kd * C[None, :] * ndl[:, None] + ks * S[:, None]
        I += np.where(lit[:, None], inten[None, :] * term, 0.0)
    return I


# ---- the pipeline ---------------------------------------------------------------

def _clip_near(poly):
    """Sutherland-Hodgman against z >= -w; poly is a list of attribute dicts."""
    out = []
    for i, a in enumerate(poly):
        b = poly[(i + 1) % len(poly)]
        da, db = a["clip"][2] + a["clip"][3], b["clip"][2] + b["clip"][3]
        if da >= 0:
            out.append(a)
        if (da >= 0) != (db >= 0):
            t = da / (da - db)
            out.append({k: a[k] + t * (b[k] - a[k]) for k in a})
    return out


def render(doc, return_linear=False, grid=None, return_depth=False):
    """The image (and on request the linear image and per-pixel eye depth).

    grid overrides the samples per pixel side (8 gives the 64-sample ground truth).
    """
    W, H = doc.get("width", 512), doc.get("height", 512)
    cam = doc.get("camera", {})
    eye = np.asarray(cam.get("eye", [0, 0, 5]), float)
    target = np.asarray(cam.get("target", [0, 0, 0]), float)
    up = np.asarray(cam.get("up", [0, 1, 0]), float)
    near, far = cam.get("near", 0.1), cam.get("far", 100.0)
    is_ortho = cam.get("projection", "perspective") == "orthographic"
    view = look_at(eye, target, up)
    proj = (ortho(cam.get("ortho_height", 2.0), W / H, near, far) if is_ortho
            else perspective(cam.get("fov_y_deg", 45.0), W / H, near, far))
    r = doc.get("render", {})
    cull, shading = r.get("cull", "back"), r.get("shading", "phong")
    n = grid or {1: 1, 4: 2, 16: 4}[r.get("samples", 1)]
    ctx = {"eye": eye, "to_eye": _normalize(eye - target), "ortho": is_ortho,
           "ambient": _rgb(doc.get("ambient"), 0.0), "lights": lights_of(doc),
           "specular": r.get("specular", "blinn")}

    pieces = []  # (vertex dicts, back, material, flat color)
    for obj in doc.get("objects", []):
        p, tris, normals = mesh_of(obj)
        M = model_matrix(obj.get("transform"))
        Nm = np.linalg.inv(M[:3, :3]).T
        mat = obj.get("material", {})
        world = (M[:3, :3] @ p.T).T + M[:3, 3]
        clip = (proj @ view @ np.c_[world, np.ones(len(world))].T).T
        nw = _normalize((Nm @ normals.T).T)
        for tri in tris:
            c = clip[tri]
            det = np.linalg.det(np.stack([c[:, 0], c[:, 1], c[:, 3]], axis=0).T)
            if det == 0:
                continue
            back = det < 0
            if (cull == "back" and back) or (cull == "front" and not back):
                continue
            sign = -1.0 if back else 1.0
            flat = None
            if shading == "flat":
                fn = _normalize(Nm @ np.cross(p[tri[1]] - p[tri[0]], p[tri[2]] - p[tri[0]]))
                flat = illuminate(world[tri].mean(axis=0)[None], sign * fn[None], mat, ctx)[0]
            verts = []
            for k in tri:
                v = {"clip": clip[k], "world": world[k], "normal": nw[k]}
                if shading == "gouraud":
                    v["color"] = illuminate(world[k][None], sign * nw[k][None], mat, ctx)[0]
                verts.append(v)
            poly = _clip_near(verts)
            for j in range(1, len(poly) - 1):
                pieces.append(([poly[0], poly[j], poly[j + 1]], back, mat, flat))

    sw, sh = W * n, H * n
    zbuf = np.full((sh, sw), np.inf)
    owner = np.full((sh, sw), -1)
    weights = np.zeros((sh, sw, 3))
    sx = (np.arange(sw) + 0.5) / n
    sy = (np.arange(sh) + 0.5) / n
    for index, (verts, back, mat, flat) in enumerate(pieces):
        c = np.array([v["clip"] for v in verts])
        wx = (c[:, 0] / c[:, 3] + 1) * W / 2
        wy = (1 - c[:, 1] / c[:, 3]) * H / 2
        order = [0, 1, 2]
        area = (wx[1] - wx[0]) * (wy[2] - wy[0]) - (wy[1] - wy[0]) * (wx[2] - wx[0])
        if area == 0:
            continue
        if area < 0:
            order = [0, 2, 1]
            area = -area
        x, y, cw = wx[order], wy[order], c[order, 3]
        i0 = max(0, int(np.ceil(x.min() * n - 0.5)))
        i1 = min(sw - 1, int(np.floor(x.max() * n - 0.5)))
        j0 = max(0, int(np.ceil(y.min() * n - 0.5)))
        j1 = min(sh - 1, int(np.floor(y.max() * n - 0.5)))
        if i0 > i1 or j0 > j1:
            continue
        PX, PY = np.meshgrid(sx[i0:i1 + 1], sy[j0:j1 + 1])
        inside = np.ones(PX.shape, bool)
        E = []
        for a, b in ((1, 2), (2, 0), (0, 1)):
            dx, dy = x[b] - x[a], y[b] - y[a]
            e = dx * (PY - y[a]) - dy * (PX - x[a])
            top_left = (dy == 0 and dx > 0) or dy < 0
            inside &= (e > 0) | ((e == 0) & top_left)
            E.append(e)
        b = np.stack(E, axis=-1) / area
        if is_ortho:  # eye depth is affine in the window
            eye_depth = -np.array([(view @ np.r_[verts[k]["world"], 1])[2] for k in order])
            depth = b @ eye_depth
            persp = b
        else:
            inv = b / cw
            depth = 1 / inv.sum(axis=-1)
            persp = inv * depth[..., None]
        zone = (slice(j0, j1 + 1), slice(i0, i1 + 1))
        win = inside & (depth <= far) & (depth < zbuf[zone])
        zbuf[zone] = np.where(win, depth, zbuf[zone])
        owner[zone] = np.where(win, index, owner[zone])
        perm = np.empty(3, int)
        perm[order] = [0, 1, 2]
        weights[zone] = np.where(win[..., None], persp[..., perm], weights[zone])

    background = np.asarray(doc.get("background", [0, 0, 0]), float)
    color = np.tile(background, (sh, sw, 1))
    flat_owner, flat_color, flat_weights = owner.ravel(), color.reshape(-1, 3), weights.reshape(-1, 3)
    drawn = np.flatnonzero(flat_owner >= 0)
    drawn = drawn[np.argsort(flat_owner[drawn], kind="stable")]
    groups = np.split(drawn, np.flatnonzero(np.diff(flat_owner[drawn])) + 1) if drawn.size else []
    for sel in groups:  # the samples each piece owns
        verts, back, mat, flat = pieces[flat_owner[sel[0]]]
        w = flat_weights[sel]
        if shading == "flat":
            flat_color[sel] = flat
        elif shading == "gouraud":
            flat_color[sel] = w @ np.array([v["color"] for v in verts])
        else:
            P = w @ np.array([v["world"] for v in verts])
            N = _normalize(w @ np.array([v["normal"] for v in verts]))
            flat_color[sel] = illuminate(P, -N if back else N, mat, ctx)
    linear = color.reshape(H, n, W, n, 3).mean(axis=(1, 3))
    c = np.clip(linear, 0, 1)
    if r.get("encoding", "linear") == "srgb":
        c = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    image = np.floor(255 * c + 0.5).astype(np.uint8)
    out = [image]
    if return_linear:
        out.append(linear)
    if return_depth:
        out.append(zbuf.reshape(H, n, W, n).min(axis=(1, 3)))
    return tuple(out) if len(out) > 1 else image
