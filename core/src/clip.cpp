// Clip/cull stage: back-face detection, view-volume rejection, near-plane and
// guard-band clipping, and projection to fixed-point window coordinates.
#include "pipeline.hpp"

#include <cmath>

namespace zr {

namespace {

}  // namespace

unsigned outcode(const dvec4 &c, double guard) {
    unsigned o = 0;
    if (c.z < -c.w) o |= kNear;  // inclusive near plane: z = -w is inside
    if (c.z > c.w) o |= kFar;
    if (c.x < -c.w) o |= kLeft;
    if (c.x > c.w) o |= kRight;
    if (c.y < -c.w) o |= kBottom;
    if (c.y > c.w) o |= kTop;
    if (!(std::fabs(c.x) <= guard * c.w && std::fabs(c.y) <= guard * c.w)) o |= kGuard;
    return o;
}

namespace {

// det[x y w] of the clip-space vertices: > 0 is counter-clockwise in NDC, a front
// face. It is the lecture's C of the face plane in viewing coordinates, up to a
// positive factor, and keeps its meaning for triangles that cross the near plane.
double facing_determinant(const dvec4 &a, const dvec4 &b, const dvec4 &c) {
    return a.x * (b.y * c.w - c.y * b.w) - a.y * (b.x * c.w - c.x * b.w) +
           a.w * (b.x * c.y - c.x * b.y);
}

// Signed distance of a clip-space point to a clipping plane (inside >= 0).
double plane_distance(int plane, const dvec4 &c, double guard) {
    switch (plane) {
        case 0: return c.z + c.w;
        case 1: return guard * c.w - c.x;
        case 2: return guard * c.w + c.x;
        case 3: return guard * c.w - c.y;
        default: return guard * c.w + c.y;
    }
}

bool clip_before(const dvec4 &a, const dvec4 &b) {
    if (a.x != b.x) return a.x < b.x;
    if (a.y != b.y) return a.y < b.y;
    if (a.z != b.z) return a.z < b.z;
    return a.w < b.w;
}

// Where edge ab meets the plane; computed from the edge's endpoints in a fixed
// order, so the two triangles sharing an edge get the bitwise same vertex.
Vertex intersect(const Vertex &p, const Vertex &q, int plane, double guard, int side) {
    const Vertex &a = clip_before(p.clip, q.clip) ? p : q;
    const Vertex &b = &a == &p ? q : p;
    double da = plane_distance(plane, a.clip, guard), db = plane_distance(plane, b.clip, guard);
    double t = da / (da - db);
    Vertex v;
    v.clip = a.clip + t * (b.clip - a.clip);
    v.world = a.world + t * (b.world - a.world);
    v.normal = a.normal + t * (b.normal - a.normal);
    v.color[side] = a.color[side] + t * (b.color[side] - a.color[side]);
    v.lit = uint8_t(1u << side);
    return v;
}

struct Polygon {
    Vertex v[8];
    uint32_t index[8];  // kNoTriangle for a vertex made by clipping
    int n = 0;
};

// Sutherland-Hodgman against one plane; attributes are linear in clip space.
void clip_polygon(Polygon &poly, int plane, double guard, int side) {
    Polygon out;
    for (int i = 0; i < poly.n; ++i) {
        const Vertex &a = poly.v[i], &b = poly.v[(i + 1) % poly.n];
        bool a_in = plane_distance(plane, a.clip, guard) >= 0;
        bool b_in = plane_distance(plane, b.clip, guard) >= 0;
        if (a_in) {
            out.v[out.n] = a;
            out.index[out.n++] = poly.index[i];
        }
        if (a_in != b_in) {
            out.v[out.n] = intersect(a, b, plane, guard, side);
            out.index[out.n++] = kNoTriangle;
        }
    }
    poly = out;
}

// Only vertices inside the near plane and the guard band are ever projected.
bool project_once(const Frame &f, Vertex &v) {
    return v.projected ? v.representable : project_vertex(f, v);
}

uint32_t add_vertex(Frame &f, Vertex v) {
    v.code = uint8_t(outcode(v.clip, f.guard));
    project_vertex(f, v);
    f.vertices.push_back(v);
    return uint32_t(f.vertices.size() - 1);
}

}  // namespace

bool project_vertex(const Frame &f, Vertex &v) {
    v.projected = true;
    v.inv_w = 1.0 / v.clip.w;
    double half_w = f.width * 0.5 * kSubpixel, half_h = f.height * 0.5 * kSubpixel;
    double x = (v.clip.x * v.inv_w + 1.0) * half_w, y = (1.0 - v.clip.y * v.inv_w) * half_h;
    if (f.camera.ortho) {
        const dmat4 &view = f.camera.view;  // depth = far - distance along the view axis
        double z_view = view[0][2] * v.world.x + view[1][2] * v.world.y +
                        view[2][2] * v.world.z + view[3][2];
        v.depth = z_view + f.camera.far_plane;
    } else {
        v.depth = v.inv_w - 1.0 / f.camera.far_plane;
    }
    // Inside the guard band this always holds; only overflowed input breaks it.
    const double limit = 1.5 * kGuardPixels * kSubpixel;  // keeps edge functions below 2^63
    v.representable = std::fabs(x) <= limit && std::fabs(y) <= limit && std::isfinite(v.depth) &&
                      std::isfinite(v.inv_w) && v.inv_w > 0;
    v.X = v.representable ? std::llround(x) : 0;
    v.Y = v.representable ? std::llround(y) : 0;
    v.x = x / kSubpixel, v.y = y / kSubpixel;
    return v.representable;
}

void cull_and_clip_object(Frame &f, uint32_t object, uint32_t first,
                          const dmat3 &normal_to_world) {
    const zr_object &o = f.scene.objects[object];
    const int cull = f.scene.cull;
    for (uint64_t t = 0; t < o.n_triangles; ++t) {
        if (t % 65536 == 65535) check_cancel(f.scene);
        const uint32_t *tri = o.triangles + 3 * t;
        uint32_t idx[3] = {first + tri[0], first + tri[1], first + tri[2]};
        const dvec4 &a = f.vertices[idx[0]].clip, &b = f.vertices[idx[1]].clip,
                    &c = f.vertices[idx[2]].clip;
        double det = facing_determinant(a, b, c);
        if (det == 0 || std::isnan(det)) {
            f.stats.triangles_edge_on++;
            continue;
        }
        bool back = det < 0;
        bool culled = (cull == ZR_CULL_BACK && back) || (cull == ZR_CULL_FRONT && !back);
        if (culled) {
            f.stats.triangles_culled++;
            if (!f.scene.debug_faces) continue;  // the debug view draws it, in red
        }
        unsigned oa = f.vertices[idx[0]].code, ob = f.vertices[idx[1]].code, oc = f.vertices[idx[2]].code;
        if (oa & ob & oc & kFrustum) {
            f.stats.triangles_outside++;
            continue;
        }

        Triangle out{{idx[0], idx[1], idx[2]}, object, 0, back};
        out.culled = culled;
        if (f.scene.shading == ZR_SHADE_FLAT) {
            const double *p = o.positions;
            dvec3 p0(p[3 * tri[0]], p[3 * tri[0] + 1], p[3 * tri[0] + 2]);
            dvec3 p1(p[3 * tri[1]], p[3 * tri[1] + 1], p[3 * tri[1] + 2]);
            dvec3 p2(p[3 * tri[2]], p[3 * tri[2] + 1], p[3 * tri[2] + 2]);
            dvec3 n = safe_normalize(normal_to_world * glm::cross(p1 - p0, p2 - p0));
            const Vertex &va = f.vertices[idx[0]], &vb = f.vertices[idx[1]],
                         &vc = f.vertices[idx[2]];
            dvec3 centroid = (va.world + vb.world + vc.world) / 3.0;
            f.flat_color.push_back(illuminate(f, o.material, centroid, back ? -n : n, f.lighting));
            out.face = uint32_t(f.flat_color.size() - 1);
        } else if (f.scene.shading == ZR_SHADE_GOURAUD) {
            for (uint32_t i : idx) vertex_color(f, o.material, f.vertices[i], back, f.lighting);
        }

        if (!((oa | ob | oc) & (kNear | kGuard))) {
            bool ok = true;
            for (uint32_t i : idx) ok &= project_once(f, f.vertices[i]);
            if (ok) f.triangles.push_back(out);
            else f.stats.triangles_outside++;
            continue;
        }
        f.stats.triangles_clipped++;
        Polygon poly;
        for (int k = 0; k < 3; ++k) {
            poly.v[k] = f.vertices[idx[k]];
            poly.index[k] = idx[k];
        }
        poly.n = 3;
        int side = back ? 1 : 0;
        unsigned any = oa | ob | oc;
        if (any & kNear) clip_polygon(poly, 0, f.guard, side);
        if (any & kGuard)
            for (int plane = 1; plane <= 4 && poly.n >= 3; ++plane)
                clip_polygon(poly, plane, f.guard, side);
        if (poly.n < 3) continue;
        bool ok = true;
        for (int k = 0; k < poly.n; ++k) {
            if (poly.index[k] == kNoTriangle) poly.index[k] = add_vertex(f, poly.v[k]);
            ok &= project_once(f, f.vertices[poly.index[k]]);
        }
        if (!ok) {  // clip-space values overflowed: nothing sensible to draw
            f.stats.triangles_outside++;
            continue;
        }
        for (int k = 1; k + 1 < poly.n; ++k) {  // a fan over the clipped polygon
            out.v[0] = poly.index[0];
            out.v[1] = poly.index[k];
            out.v[2] = poly.index[k + 1];
            f.triangles.push_back(out);
        }
    }
}

}  // namespace zr
