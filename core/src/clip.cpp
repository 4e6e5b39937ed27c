// Clip/cull stage: back-face detection, view-volume rejection, near-plane and
// guard-band clipping, and projection to fixed-point window coordinates.
#include "parallel.hpp"
#include "pipeline.hpp"

#include <algorithm>
#include <cmath>

namespace zr {

namespace {

// Fresh triangle slots are faulted in this many at a time (64 KiB), ahead of the writes:
// one call for 16 pages costs ~3/4 of their faults one by one.
constexpr uint64_t kPopulateSlots = 2048;

double determinant_xyw(const dvec3 &a, const dvec3 &b, const dvec3 &c) {
    return a.x * (b.y * c.z - c.y * b.z) - a.y * (b.x * c.z - c.x * b.z) + a.z * (b.x * c.y - c.x * b.y);
}

// Each vertex scaled by the power of two that brings its largest coordinate near 1: exact,
// and it leaves the sign alone, as (x, y, w) and s (x, y, w) are the same point for s > 0.
dvec3 unit_scaled(const Vertex &v) {
    const double m = std::max({std::fabs(v.cx), std::fabs(v.cy), std::fabs(v.cw)});
    if (!(m > 0) || !std::isfinite(m)) return dvec3(v.cx, v.cy, v.cw);
    const int e = -std::ilogb(m);
    return dvec3(std::scalbn(v.cx, e), std::scalbn(v.cy, e), std::scalbn(v.cw, e));
}

// det[x y w] of the clip-space vertices: > 0 is counter-clockwise in NDC, a front
// face. It is the lecture's C of the face plane in viewing coordinates, up to a
// positive factor, and keeps its meaning for triangles that cross the near plane.
double facing_determinant(const Vertex &a, const Vertex &b, const Vertex &c) {
    const double det = determinant_xyw(dvec3(a.cx, a.cy, a.cw), dvec3(b.cx, b.cy, b.cw), dvec3(c.cx, c.cy, c.cw));
    if (det != 0 && std::isfinite(det)) return det;
    // A product of three coordinates leaves the doubles' range for scenes beyond ~1e±100
    // units: the same product of the rescaled vertices has the same sign.
    return determinant_xyw(unit_scaled(a), unit_scaled(b), unit_scaled(c));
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
// A polygon vertex: its attributes, and its gouraud color on the side being drawn.
struct Corner {
    dvec4 clip;
    dvec3 world, normal, color;
    uint32_t index;  // in Frame::vertices; kNoTriangle for a vertex made by clipping
};

Corner intersect(const Corner &p, const Corner &q, int plane, double guard) {
    const Corner &a = clip_before(p.clip, q.clip) ? p : q;
    const Corner &b = &a == &p ? q : p;
    double da = plane_distance(plane, a.clip, guard), db = plane_distance(plane, b.clip, guard);
    double t = da / (da - db);
    Corner c;
    c.clip = a.clip + t * (b.clip - a.clip);
    c.world = a.world + t * (b.world - a.world);
    c.normal = a.normal + t * (b.normal - a.normal);
    c.color = a.color + t * (b.color - a.color);
    c.index = kNoTriangle;
    return c;
}

struct Polygon {
    Corner c[8];
    int n = 0;
};

// Sutherland-Hodgman against one plane; attributes are linear in clip space.
void clip_polygon(Polygon &poly, int plane, double guard) {
    Polygon out;
    for (int i = 0; i < poly.n; ++i) {
        const Corner &a = poly.c[i], &b = poly.c[(i + 1) % poly.n];
        bool a_in = plane_distance(plane, a.clip, guard) >= 0;
        bool b_in = plane_distance(plane, b.clip, guard) >= 0;
        if (a_in) out.c[out.n++] = a;
        if (a_in != b_in) out.c[out.n++] = intersect(a, b, plane, guard);
    }
    poly = out;
}


// A triangle crossing the near plane or the guard band, and the slot naming its fan.
struct Clipped {
    uint64_t t, slot;
};

// The counts of one share of the triangles, summed into the stats at the end.
struct Counts {
    uint64_t edge_on = 0, culled = 0, outside = 0, clipped = 0, drawn = 0;
    LightingCount lighting;
};

// The placed objects along the triangle sequence, from triangle t on.
PlacedCursor<uint64_t> objects_from(const Frame &f, uint64_t t) {
    return PlacedCursor<uint64_t>(f.placed, &Placed::first_triangle, t);
}

const uint32_t *source_triangle(const Frame &f, const Placed &at, uint64_t t) {
    return f.scene.objects[at.object].triangles + 3 * (t - at.first_triangle);
}

// Back-face detection and the view volume for one triangle.
uint8_t classify(const Frame &f, const Placed &at, uint64_t t, Counts &c) {
    const uint32_t *tri = source_triangle(f, at, t);
    const Vertex &a = f.vertices[at.first_vertex + tri[0]], &b = f.vertices[at.first_vertex + tri[1]],
                 &d = f.vertices[at.first_vertex + tri[2]];
    double det = facing_determinant(a, b, d);
    if (det == 0 || std::isnan(det)) {
        c.edge_on++;
        return kDrop;
    }
    bool back = det < 0;
    int cull = f.scene.cull;
    bool culled = (cull == ZR_CULL_BACK && back) || (cull == ZR_CULL_FRONT && !back);
    if (culled) {
        c.culled++;
        if (!f.scene.debug_faces) return kDrop;  // the debug view draws it, in red
    }
    if (a.code & b.code & d.code & kFrustum) {
        c.outside++;
        return kDrop;
    }
    uint8_t flags = uint8_t((back ? kBack : 0) | (culled ? kCulled : 0));
    if ((a.code | b.code | d.code) & (kNear | kGuard)) return flags | kClip;
    if (!(a.representable && b.representable && d.representable)) {  // overflowed input
        c.outside++;
        return kDrop;
    }
    return flags | kKeep;
}

// The near plane and the guard band cut the triangle into a convex polygon: its
// new vertices go to the end of Frame::vertices, its fan to the end of Frame::triangles.
int clip_triangle(Frame &f, const Placed &at, uint64_t t, uint8_t kind) {
    const uint32_t *tri = source_triangle(f, at, t);
    const int side = (kind & kBack) ? 1 : 0;
    const bool gouraud = f.scene.shading == ZR_SHADE_GOURAUD;
    Polygon poly;
    unsigned any = 0;
    for (int k = 0; k < 3; ++k) {
        uint32_t i = at.first_vertex + tri[k];
        const VertexRest &r = f.rest[i];
        const dvec3 color = gouraud ? f.vertex_color[i].side[side] : dvec3(0);
        poly.c[k] = {clip_position(f.vertices[i], r), r.world, r.normal, color, i};
        any |= f.vertices[i].code;
    }
    poly.n = 3;
    if (any & kNear) clip_polygon(poly, 0, f.guard);
    if (any & kGuard)
        for (int plane = 1; plane <= 4 && poly.n >= 3; ++plane) clip_polygon(poly, plane, f.guard);
    if (poly.n < 3) return 0;
    for (int k = 0; k < poly.n; ++k) {
        Corner &c = poly.c[k];
        if (c.index != kNoTriangle) continue;  // an original vertex inside every plane: projected
        Vertex v;
        VertexRest r;
        v.cx = c.clip.x, v.cy = c.clip.y, r.cz = c.clip.z, v.cw = c.clip.w;
        r.world = c.world, r.normal = c.normal;
        v.code = uint8_t(outcode_of(c.clip.x, c.clip.y, c.clip.z, c.clip.w, f.guard));
        project_vertex(f, v, r);  // sets the rest
        c.index = uint32_t(f.vertices.size());
        f.vertices.push_back(v);
        f.rest.push_back(r);
        if (gouraud) f.vertex_color.push_back({{c.color, c.color}});
    }
    for (int k = 0; k < poly.n; ++k)
        if (!f.vertices[poly.c[k].index].representable) return -1;  // clip-space values overflowed
    for (int k = 1; k + 1 < poly.n; ++k) {  // a fan over the clipped polygon
        Triangle out{};
        out.v[0] = poly.c[0].index, out.v[1] = poly.c[k].index, out.v[2] = poly.c[k + 1].index;
        out.object = at.object;
        out.back = (kind & kBack) != 0;
        out.culled = (kind & kCulled) != 0;
        f.triangles.push_back(out);
    }
    return poly.n - 2;
}

// Flat shading lights a face once, at its centroid with its own normal (flipped on a back
// face): that point, and the normal before normalizing (the lighting lanes normalize it).
struct FacePoint {
    dvec3 centroid, normal;
};

FacePoint flat_point(const Frame &f, const Placed &at, uint64_t t, bool back) {
    const zr_object &o = f.scene.objects[at.object];
    const uint32_t *tri = source_triangle(f, at, t);
    const double *p = o.positions;
    dvec3 p0(p[3 * tri[0]], p[3 * tri[0] + 1], p[3 * tri[0] + 2]);
    dvec3 p1(p[3 * tri[1]], p[3 * tri[1] + 1], p[3 * tri[1] + 2]);
    dvec3 p2(p[3 * tri[2]], p[3 * tri[2] + 1], p[3 * tri[2] + 2]);
    dvec3 n = at.normal_to_world * glm::cross(p1 - p0, p2 - p0);
    dvec3 centroid = (f.rest[at.first_vertex + tri[0]].world + f.rest[at.first_vertex + tri[1]].world +
                      f.rest[at.first_vertex + tri[2]].world) / 3.0;
    return {centroid, back ? -n : n};
}

// Gouraud lights each vertex once per side some drawn face needs.
void light_vertices(Frame &f, const std::vector<uint8_t> &sides) {
    f.vertex_color.resize(f.vertices.size());
    uint64_t evaluations = 0, specular = 0;  // integer sums: the same for any split
    parallel_for(f.threads, f.vertices.size(), 16384, [&](size_t begin, size_t end) {
        LightingCount local;
        if (begin == end) return;
        PlacedCursor<uint32_t> objects(f.placed, &Placed::first_vertex, begin);
        LightQueue lit(f, local, true);
        for (size_t i = begin; i < end; ++i) {
            const zr_material &m = f.scene.objects[objects(i).object].material;
            const VertexRest &r = f.rest[i];
            for (int s = 0; s < 2; ++s)
                if (sides[i] & (1u << s)) lit.add(m, r.world, s ? -r.normal : r.normal, &f.vertex_color[i].side[s]);
        }
        lit.flush();
        __atomic_fetch_add(&evaluations, local.evaluations, __ATOMIC_RELAXED);
        __atomic_fetch_add(&specular, local.specular, __ATOMIC_RELAXED);
    });
    f.lighting.evaluations += evaluations;
    f.lighting.specular += specular;
}

}  // namespace

bool project_vertex(const Frame &f, Vertex &v, VertexRest &r) {
    r.inv_w = 1.0 / v.cw;
    const double x = window_x(v.cx, r.inv_w, half_window(f, f.width)), y = window_y(v.cy, r.inv_w, half_window(f, f.height));
    v.depth = f.camera.ortho ? ortho_depth(f, r.world.x, r.world.y, r.world.z)
                             : perspective_depth(r.inv_w, 1.0 / f.camera.far_plane);
    v.representable = representable_at(x, y, v.depth, r.inv_w);
    v.X = v.representable ? int32_t(round_half_away(x)) : 0;
    v.Y = v.representable ? int32_t(round_half_away(y)) : 0;
    v.x = to_pixels(f, x), v.y = to_pixels(f, y);
    return v.representable;
}

void cull_and_clip(Frame &f) {
    const uint64_t total = f.placed.empty() ? 0
        : f.placed.back().first_triangle + f.scene.objects[f.placed.back().object].n_triangles;
    // Fixed shares: results never depend on them, only the balance does.
    const uint64_t n_shares = std::max<uint64_t>(1, std::min<uint64_t>(uint64_t(f.threads) * kPiecesPerWorker, total / 16384));
    f.shares.assign(n_shares, Share{});
    for (uint64_t c = 0; c < n_shares; ++c) {
        f.shares[c].begin = total * c / n_shares, f.shares[c].end = total * (c + 1) / n_shares;
        f.shares[c].bands.assign(f.bin_start.size() - 1, 0);
    }
    std::vector<Counts> counts(n_shares);
    std::vector<std::vector<Clipped>> to_clip(n_shares);
    const bool gouraud = f.scene.shading == ZR_SHADE_GOURAUD, flat = f.scene.shading == ZR_SHADE_FLAT;
    std::vector<uint8_t> sides(gouraud ? f.vertices.size() : 0);
    // A share's drawn and clipped triangles fill the slots from its first on, in order:
    // the shares write without waiting for each other, and the slots left at a share's
    // end by dropped faces, and by faces whose box holds no sample, are not touched here
    // (about half the pages when back faces are culled; a quarter of a 1M-triangle mesh
    // finer than the pixels), only where the transform kept normal sums. Fans of clipped
    // triangles go after the slots; transform_objects reserved room for some.
    const bool fresh = f.fresh_slots;
    f.kind.resize(total);
    f.triangles.resize(total);
    f.band_span.reserve(f.triangles.capacity());
    f.band_span.resize(total);
    if (flat) f.flat_color.resize(total);

    // 1. Classify every triangle; set up the ones drawn as they are and count their bands.
    //    Gouraud marks the vertex sides it will need lit.
    parallel_for(f.threads, n_shares, 1, [&](size_t c0, size_t c1) {
        for (size_t c = c0; c < c1; ++c) {
            Share &share = f.shares[c];
            Counts count;  // local: the shares' counts side by side would share cache lines
            if (share.begin == share.end) continue;
            LightQueue faces(f, count.lighting, false);
            auto objects = objects_from(f, share.begin);
            uint64_t slot = share.begin, populated = share.begin;
            if (fresh) populate(&f.kind[share.begin], share.end - share.begin);
            for (uint64_t t = share.begin; t < share.end; ++t) {
                if (t % 65536 == 0) check_cancel(f.scene);
                const Placed &at = objects(t);
                if (t + kAhead < at.first_triangle + f.scene.objects[at.object].n_triangles)
                    prefetch_corners(f, source_triangle(f, at, t + kAhead), at.first_vertex, false);
                const uint8_t k = classify(f, at, t, count);
                f.kind[t] = k;
                if (k == kDrop) continue;
                if (k & kClip) to_clip[c].push_back({t, slot++});
                const uint32_t *tri = source_triangle(f, at, t);
                if (gouraud) {
                    uint8_t bit = uint8_t((k & kBack) ? 2 : 1);
                    for (int i = 0; i < 3; ++i) {  // most are set already: read first, write once
                        uint8_t &side = sides[at.first_vertex + tri[i]];
                        if (!(__atomic_load_n(&side, __ATOMIC_RELAXED) & bit)) __atomic_fetch_or(&side, bit, __ATOMIC_RELAXED);
                    }
                }
                if (!(k & kKeep)) continue;
                if (fresh && slot >= populated) {  // fresh slots faulted in a run at a time, ahead of the writes
                    populated = std::min(share.end, slot + kPopulateSlots);
                    populate(&f.triangles[slot], (populated - slot) * sizeof(Triangle));
                }
                Triangle &out = f.triangles[slot];
                for (int i = 0; i < 3; ++i) out.v[i] = at.first_vertex + tri[i];
                out.object = at.object;
                out.back = (k & kBack) != 0;
                out.culled = (k & kCulled) != 0;
                count.drawn++;
                const uint32_t span = setup_triangle(f, out, share);
                if (span == kNoBands && !flat) {  // a box with no sample in it: its slot goes to the next
                    f.kind[t] = kDrop;            // as bin_triangles counts the slots
                    continue;
                }
                f.band_span[slot] = span;
                if (flat) {
                    const FacePoint p = flat_point(f, at, t, k & kBack);
                    faces.add(f.scene.objects[at.object].material, p.centroid, p.normal, &f.flat_color[slot]);
                }
                ++slot;
            }
            faces.flush();
            counts[c] = count;
        }
    });
    if (gouraud) light_vertices(f, sides);

    // 2. Clip the few triangles that cross the near plane or the guard band, in order;
    //    a clipped triangle's slot names its fan: v[0] the first fan slot, v[1] the count.
    for (uint64_t c = 0; c < n_shares; ++c)
        for (const auto [t, slot] : to_clip[c]) {
            check_cancel(f.scene);
            counts[c].clipped++;
            const Placed &at = objects_from(f, t)(t);
            const uint64_t first = f.triangles.size();
            int n = clip_triangle(f, at, t, f.kind[t]);
            if (n < 0) {
                f.triangles.resize(first);
                counts[c].outside++;
                n = 0;
            }
            if (first + uint64_t(n) >= kNoTriangle) throw Invalid("objects: too many triangles after clipping");
            f.triangles[slot].v[0] = uint32_t(first), f.triangles[slot].v[1] = uint32_t(n);
            counts[c].drawn += uint64_t(n);
            dvec3 color(0);
            if (n > 0 && flat) {
                const FacePoint p = flat_point(f, at, t, f.kind[t] & kBack);
                color = illuminate(f, f.scene.objects[at.object].material, p.centroid, safe_normalize(p.normal),
                                   counts[c].lighting);
            }
            for (uint64_t i = first; i < first + uint64_t(n); ++i) {
                if (flat) f.flat_color.push_back(color);
                f.band_span.push_back(setup_triangle(f, f.triangles[i], f.shares[c]));
            }
        }
    bin_triangles(f);

    for (const Counts &c : counts) {
        f.stats.triangles_edge_on += c.edge_on;
        f.stats.triangles_culled += c.culled;
        f.stats.triangles_outside += c.outside;
        f.stats.triangles_clipped += c.clipped;
        f.stats.triangles_rasterized += c.drawn;
        f.lighting.evaluations += c.lighting.evaluations;
        f.lighting.specular += c.lighting.specular;
    }
}

}  // namespace zr
