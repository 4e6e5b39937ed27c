// Transform stage: camera and model matrices, vertices to world and clip space.
#include "parallel.hpp"
#include "pipeline.hpp"

#include <glm/gtc/matrix_transform.hpp>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

namespace zr {

dvec3 safe_normalize_scaled(dvec3 v) {
    double m = std::max({std::fabs(v.x), std::fabs(v.y), std::fabs(v.z)});
    if (!(m > 0) || !std::isfinite(m)) return dvec3(0);
    v /= m;  // scale first so the length neither overflows nor underflows
    return v / std::sqrt(glm::dot(v, v));
}

Camera make_camera(const zr_camera &c, int width, int height) {
    Camera cam;
    dvec3 eye(c.eye[0], c.eye[1], c.eye[2]);
    dvec3 target(c.target[0], c.target[1], c.target[2]);
    dvec3 up(c.up[0], c.up[1], c.up[2]);
    dvec3 forward = target - eye;
    if (forward == dvec3(0)) throw Invalid("camera: eye equals target");
    if (glm::cross(up, forward) == dvec3(0))
        throw Invalid("camera.up: parallel to the view direction (or zero)");
    double aspect = double(width) / double(height);
    cam.eye = eye;
    cam.to_eye = safe_normalize(eye - target);
    cam.ortho = c.projection == ZR_ORTHOGRAPHIC;
    cam.near_plane = c.near_plane;
    cam.far_plane = c.far_plane;
    cam.view = glm::lookAt(eye, target, up);
    if (cam.ortho) {
        double h = c.ortho_height / 2, w = h * aspect;
        cam.proj = glm::ortho(-w, w, -h, h, c.near_plane, c.far_plane);
    } else {
        cam.proj = glm::perspective(glm::radians(c.fov_y_deg), aspect, c.near_plane, c.far_plane);
    }
    cam.view_proj = cam.proj * cam.view;
    return cam;
}

dmat4 model_matrix(const double m[16]) {
    dmat4 out;  // glm is column-major: out[col][row]
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) out[c][r] = m[4 * r + c];
    return out;
}

dmat3 normal_matrix(const dmat4 &model) {
    return glm::transpose(glm::inverse(dmat3(model)));  // check_object made sure it has one
}

namespace {

// An object's bounds in object space.
struct Box {
    dvec3 lo, hi;
};

Box box_of(const double *p, uint64_t begin, uint64_t end) {
    Box b{dvec3(p[3 * begin], p[3 * begin + 1], p[3 * begin + 2]), {}};
    b.hi = b.lo;
    for (uint64_t i = begin + 1; i < end; ++i) {
        dvec3 q(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
        b.lo = glm::min(b.lo, q);
        b.hi = glm::max(b.hi, q);
    }
    return b;
}

// A big object's bounds, its positions shared out: min and max are exact, so the box is
// the same for any split.
Box shared_box_of(int threads, const zr_object &o) {
    std::vector<Box> part(size_t(threads) * kPiecesPerWorker);
    const uint64_t n = o.n_positions;
    parallel_for(threads, part.size(), 1, [&](size_t c0, size_t c1) {
        for (size_t c = c0; c < c1; ++c) part[c] = box_of(o.positions, n * c / part.size(), n * (c + 1) / part.size());
    });
    Box b = part[0];
    for (const Box &q : part) b.lo = glm::min(b.lo, q.lo), b.hi = glm::max(b.hi, q.hi);
    return b;
}

// A plane of the view volume that all eight corners of the box lie beyond.
bool box_outside(const dmat4 &to_clip, const Box &b) {
    unsigned all = 0x3f;
    for (int i = 0; i < 8; ++i) {
        dvec3 p((i & 1) ? b.hi.x : b.lo.x, (i & 2) ? b.hi.y : b.lo.y, (i & 4) ? b.hi.z : b.lo.z);
        dvec4 c = to_clip * dvec4(p, 1);
        unsigned out = (c.x > c.w) | (c.x < -c.w) << 1 | (c.y > c.w) << 2 |
                       (c.y < -c.w) << 3 | (c.z > c.w) << 4 | (c.z < -c.w) << 5;
        all &= out;
    }
    return all != 0;
}

// Area-weighted vertex normals, the sum of the adjacent faces' cross products, into
// n[i] (packed, not in the vertices: the sums stay in cache). Each worker owns a range of
// vertices and adds the faces of its vertices in face order, skipping the blocks of faces
// whose index range misses its own: the same bits for any number of workers. A face is
// crossed where it is added, not kept (a 1M-triangle mesh would keep 24 MB): only faces
// on the border of two ranges are crossed twice.
void face_weighted_normals(Frame &f, const zr_object &o, dvec3 *n, bool fresh) {
    constexpr uint64_t kBlock = 4096;
    const double *p = o.positions;
    const uint64_t blocks = (o.n_triangles + kBlock - 1) / kBlock;
    std::vector<std::pair<uint32_t, uint32_t>> range(blocks);  // lowest and highest index in a block
    parallel_for(f.threads, blocks, 16, [&](size_t b0, size_t b1) {
        for (size_t b = b0; b < b1; ++b) {
            uint32_t lo = UINT32_MAX, hi = 0;
            for (uint64_t i = 3 * b * kBlock; i < 3 * std::min(o.n_triangles, (b + 1) * kBlock); ++i)
                lo = std::min(lo, o.triangles[i]), hi = std::max(hi, o.triangles[i]);
            range[b] = {lo, hi};
        }
    });
    auto corner = [p](uint32_t i) { return dvec3(p[3 * i], p[3 * i + 1], p[3 * i + 2]); };
    // One piece per worker: a piece reads every block of faces that touches its range, all
    // of them when the indices are scattered.
    const size_t per_worker = (o.n_positions + size_t(f.threads) - 1) / size_t(f.threads);
    parallel_for(f.threads, o.n_positions, std::max<size_t>(65536, per_worker), [&](size_t begin, size_t end) {
        if (fresh) populate(n + begin, (end - begin) * sizeof(dvec3));
        auto mine = [&](uint32_t v) { return v >= begin && v < end; };
        // Sums are zeroed up to a block's highest index just before its faces add to them,
        // so a mesh whose indices run in order adds into lines still in cache, where zeroing
        // the whole range first left them in memory. Every vertex is zeroed before the
        // first face that names it, since any block naming it has zeroed up to it.
        size_t zeroed = begin;
        for (uint64_t b = 0; b < blocks; ++b) {
            if (range[b].second < begin || range[b].first >= end) continue;
            const size_t upto = std::min<size_t>(end, size_t(range[b].second) + 1);
            if (upto > zeroed) std::fill(n + zeroed, n + upto, dvec3(0)), zeroed = upto;
            for (uint64_t t = b * kBlock; t < std::min(o.n_triangles, (b + 1) * kBlock); ++t) {
                const uint32_t *tri = o.triangles + 3 * t;
                if (!mine(tri[0]) && !mine(tri[1]) && !mine(tri[2])) continue;
                const dvec3 a = corner(tri[0]), face = glm::cross(corner(tri[1]) - a, corner(tri[2]) - a);
                for (int k = 0; k < 3; ++k)
                    if (mine(tri[k])) n[tri[k]] += face;
            }
        }
        std::fill(n + zeroed, n + end, dvec3(0));  // the vertices no face names
    });
}

// Vertex arrays bigger than the caches are written whole before any later pass reads them:
// streaming stores skip reading each line in before overwriting it (half the traffic).
// Not into memory just allocated: the kernel zeroes each new page through the cache as it
// faults it in, so plain stores hit, where streaming ones would write the page out twice
// (a cold 400k-triangle render: transform ~10.4 ms streaming, ~8.8 ms not).
#if defined(__SSE2__)
ZR_INLINE void store_piece(void *to, __m128i piece, bool stream) {
    if (stream) _mm_stream_si128(static_cast<__m128i *>(to), piece);
    else _mm_store_si128(static_cast<__m128i *>(to), piece);
}
ZR_INLINE void store_piece(void *to, double lo, double hi, bool stream) {
    store_piece(to, _mm_castpd_si128(_mm_set_pd(hi, lo)), stream);
}
#endif

// The vertex written in its eight 16-byte pieces straight from the values: a Vertex built
// on the stack and copied out made each piece's load wait for the smaller stores that
// wrote it.
ZR_INLINE void store_vertex(Vertex &dst, VertexRest &rest, const Vertex &v, const VertexRest &r, bool stream) {
#if defined(__SSE2__)
    char *to = reinterpret_cast<char *>(&dst);
    store_piece(to, v.cx, v.cy, stream);
    store_piece(to + 16, v.cw, v.x, stream);
    store_piece(to + 32, v.y, v.depth, stream);
    store_piece(to + 48, _mm_set_epi32(0, int32_t(v.code) | int32_t(v.representable) << 8, v.Y, v.X), stream);
    char *more = reinterpret_cast<char *>(&rest);
    store_piece(more, r.cz, r.inv_w, stream);
    store_piece(more + 16, r.world.x, r.world.y, stream);
    store_piece(more + 32, r.world.z, r.normal.x, stream);
    store_piece(more + 48, r.normal.y, r.normal.z, stream);
#else
    (void)stream;
    dst = v, rest = r;
#endif
}
#if defined(__SSE2__)
static_assert(offsetof(Vertex, X) == 48 && offsetof(Vertex, Y) == 52 && offsetof(Vertex, code) == 56 &&
                  offsetof(Vertex, representable) == 57 && offsetof(VertexRest, inv_w) == 8 &&
                  offsetof(VertexRest, world) == 16,
              "store_vertex writes this layout");
#endif

constexpr int kVertexLanes = 16;  // vertices transformed together: the loops run across them

// n <= kVertexLanes vertices of one object, object-space positions p and normals nrm (three
// doubles each), to world and clip space, outcoded and projected into out[0 .. n) and
// rest[0 .. n). Each lane does the scalar operations of glm's matrix products and of
// project_vertex in their order, so that every copy gives the same bits; projected only
// where clipping will not cut them.
ZR_INLINE void transform_lanes_body(const Frame &f, const Placed &at, const double *p, const double *nrm, int n,
                                    Vertex *out, VertexRest *rest, bool stream) {
    const dmat4 &M = at.model, &VP = f.camera.view_proj;
    const dmat3 &N = at.normal_to_world;
    double px[kVertexLanes], py[kVertexLanes], pz[kVertexLanes], nx[kVertexLanes], ny[kVertexLanes], nz[kVertexLanes];
    for (int i = 0; i < n; ++i) {
        px[i] = p[3 * i], py[i] = p[3 * i + 1], pz[i] = p[3 * i + 2];
        nx[i] = nrm[3 * i], ny[i] = nrm[3 * i + 1], nz[i] = nrm[3 * i + 2];
    }
    double wx[kVertexLanes], wy[kVertexLanes], wz[kVertexLanes];
    double cx[kVertexLanes], cy[kVertexLanes], cz[kVertexLanes], cw[kVertexLanes];
    double tx[kVertexLanes], ty[kVertexLanes], tz[kVertexLanes];
    for (int i = 0; i < n; ++i) {  // mat4 * vec4 as glm adds it: (m0 x + m1 y) + (m2 z + m3 w), w = 1
        wx[i] = (M[0][0] * px[i] + M[1][0] * py[i]) + (M[2][0] * pz[i] + M[3][0] * 1.0);
        wy[i] = (M[0][1] * px[i] + M[1][1] * py[i]) + (M[2][1] * pz[i] + M[3][1] * 1.0);
        wz[i] = (M[0][2] * px[i] + M[1][2] * py[i]) + (M[2][2] * pz[i] + M[3][2] * 1.0);
        cx[i] = (VP[0][0] * wx[i] + VP[1][0] * wy[i]) + (VP[2][0] * wz[i] + VP[3][0] * 1.0);
        cy[i] = (VP[0][1] * wx[i] + VP[1][1] * wy[i]) + (VP[2][1] * wz[i] + VP[3][1] * 1.0);
        cz[i] = (VP[0][2] * wx[i] + VP[1][2] * wy[i]) + (VP[2][2] * wz[i] + VP[3][2] * 1.0);
        cw[i] = (VP[0][3] * wx[i] + VP[1][3] * wy[i]) + (VP[2][3] * wz[i] + VP[3][3] * 1.0);
        tx[i] = N[0][0] * nx[i] + N[1][0] * ny[i] + N[2][0] * nz[i];  // mat3 * vec3, left to right
        ty[i] = N[0][1] * nx[i] + N[1][1] * ny[i] + N[2][1] * nz[i];
        tz[i] = N[0][2] * nx[i] + N[1][2] * ny[i] + N[2][2] * nz[i];
    }
    normalize_lanes(n, tx, ty, tz);
    int64_t code[kVertexLanes], representable[kVertexLanes];  // all 64-bit lanes: the loop then vectorizes
    double inv_w[kVertexLanes], x[kVertexLanes], y[kVertexLanes], depth[kVertexLanes];
    int64_t X[kVertexLanes], Y[kVertexLanes];
    double iw[kVertexLanes], d[kVertexLanes];  // 1/w, and the depth in a loop per projection: no loop branches
    for (int i = 0; i < n; ++i) iw[i] = 1.0 / cw[i];
    if (f.camera.ortho)
        for (int i = 0; i < n; ++i) d[i] = ortho_depth(f, wx[i], wy[i], wz[i]);
    else
        for (int i = 0; i < n; ++i) d[i] = perspective_depth(iw[i], 1.0 / f.camera.far_plane);
    const double guard = f.guard, half_w = half_window(f, f.width), half_h = half_window(f, f.height);
    for (int i = 0; i < n; ++i) {  // outcode, then project_vertex's arithmetic where it applies
        const int64_t c = outcode_of(cx[i], cy[i], cz[i], cw[i], guard);
        const bool projected = !(c & (kNear | kGuard));
        const double sx = window_x(cx[i], iw[i], half_w), sy = window_y(cy[i], iw[i], half_h);
        const bool fits = projected & representable_at(sx, sy, d[i], iw[i]);
        code[i] = c;
        representable[i] = fits;
        inv_w[i] = projected ? iw[i] : 0.0, depth[i] = projected ? d[i] : 0.0;
        x[i] = projected ? to_pixels(f, sx) : 0.0, y[i] = projected ? to_pixels(f, sy) : 0.0;
        const double rx = fits ? sx : 0.0, ry = fits ? sy : 0.0;  // 0 where it does not fit
        X[i] = round_half_away(rx);
        Y[i] = round_half_away(ry);
    }
    for (int i = 0; i < n; ++i) {
        Vertex v;
        VertexRest r;
        v.cx = cx[i], v.cy = cy[i], v.cw = cw[i], r.cz = cz[i];
        v.x = x[i], v.y = y[i], v.depth = depth[i], r.inv_w = inv_w[i];
        v.X = int32_t(X[i]), v.Y = int32_t(Y[i]);
        v.code = uint8_t(code[i]), v.representable = representable[i] != 0;
        r.world = dvec3(wx[i], wy[i], wz[i]);
        r.normal = dvec3(tx[i], ty[i], tz[i]);
        store_vertex(out[i], rest[i], v, r, stream);
    }
}

void transform_lanes_baseline(const Frame &f, const Placed &at, const double *p, const double *nrm, int n, Vertex *out,
                              VertexRest *rest, bool stream) {
    transform_lanes_body(f, at, p, nrm, n, out, rest, stream);
}
#if defined(__x86_64__)
__attribute__((target("avx2"))) void transform_lanes_avx2(const Frame &f, const Placed &at, const double *p,
                                                           const double *nrm, int n, Vertex *out, VertexRest *rest,
                                                           bool stream) {
    transform_lanes_body(f, at, p, nrm, n, out, rest, stream);
}
__attribute__((target("avx512f"))) void transform_lanes_avx512(const Frame &f, const Placed &at, const double *p,
                                                               const double *nrm, int n, Vertex *out, VertexRest *rest,
                                                               bool stream) {
    transform_lanes_body(f, at, p, nrm, n, out, rest, stream);
}
#endif

void transform_lanes(const Frame &f, const Placed &at, const double *p, const double *nrm, int n, Vertex *out,
                     VertexRest *rest, bool stream) {
#if defined(__x86_64__)
    if (f.simd == ZR_SIMD_AVX512) return transform_lanes_avx512(f, at, p, nrm, n, out, rest, stream);
    if (f.simd == ZR_SIMD_AVX2) return transform_lanes_avx2(f, at, p, nrm, n, out, rest, stream);
#endif
    transform_lanes_baseline(f, at, p, nrm, n, out, rest, stream);
}

// Where the faces' normal sums of the objects without normals go: into the storage reserved
// for the drawn triangles' slots, which cull_and_clip fills only after the transform has read
// the sums, when it has the room (a mesh has about two triangles a vertex). Those pages are
// touched next anyway, where an array of the sums' own was a 1M-triangle mesh's 12 MB of
// fresh pages; packed, the sums stay in cache (summed in the vertices' records instead, a
// warm 1M-triangle frame took ~6% longer).
dvec3 *normal_sums(Frame &f, uint64_t vertices, uint64_t triangles, bool &fresh) {
    if (vertices * sizeof(dvec3) <= triangle_slots(triangles) * sizeof(Triangle)) {  // by the scene, not the workspace
        fresh = f.fresh_slots;
        return reinterpret_cast<dvec3 *>(f.triangles.data());
    }
    fresh = f.derived_normal.capacity() < vertices;
    f.derived_normal.resize(vertices);
    return f.derived_normal.data();
}

}  // namespace

// An object's box test and matrices cost about what transforming this many vertices does.
constexpr uint64_t kObjectWork = 32;

void transform_objects(Frame &f) {
    // Which objects lie outside, a pass over the positions of each set of arrays once: the
    // workers share out the small objects, and each big one's positions.
    auto big = [&](const zr_object &o) { return worth_threads(f.threads, o.n_positions) > 1; };
    uint64_t work = f.scene.n_objects;  // a look at each object, and the positions it is first to hold
    for (uint64_t i = 0; i < f.scene.n_objects; ++i)
        if (f.alike[i] == i) work += f.scene.objects[i].n_positions;
    std::vector<uint8_t> outside(f.scene.n_objects);
    // Objects sharing an earlier object's arrays take its box: kept per object only when
    // some do, so that a scene of distinct objects allocates nothing more.
    bool shared = false;
    for (uint64_t i = 0; i < f.scene.n_objects; ++i) shared |= f.alike[i] != i;
    std::vector<Box> box(shared ? f.scene.n_objects : 0);
    auto test = [&](size_t i, const Box &b) {
        outside[i] = box_outside(f.camera.view_proj * model_matrix(f.scene.objects[i].matrix), b);
        if (shared) box[i] = b;
    };
    parallel_for(worth_threads(f.threads, work), f.scene.n_objects, 1, [&](size_t begin, size_t end) {
        for (size_t i = begin; i < end; ++i) {
            const zr_object &o = f.scene.objects[i];
            if (o.n_positions == 0) outside[i] = 1;
            else if (!big(o) && f.alike[i] == i) test(i, box_of(o.positions, 0, o.n_positions));
        }
    });
    for (uint64_t i = 0; i < f.scene.n_objects; ++i) {
        const zr_object &o = f.scene.objects[i];
        if (big(o) && f.alike[i] == i) test(i, shared_box_of(f.threads, o));
    }
    // The objects placing arrays an earlier one holds take its box, and the placed objects
    // their matrices, shared out too: one by one, they keep a scene of many placements on
    // one core.
    const int per_object = worth_threads(f.threads, kObjectWork * f.scene.n_objects);
    parallel_for(per_object, f.scene.n_objects, 1, [&](size_t begin, size_t end) {
        for (size_t i = begin; i < end; ++i)
            if (f.scene.objects[i].n_positions > 0 && f.alike[i] != i) test(i, box[f.alike[i]]);
    });
    uint64_t vertices = 0, triangles = 0;
    f.placed.reserve(size_t(std::count(outside.begin(), outside.end(), 0)));  // grown, many placements move and fault in copies
    for (uint64_t i = 0; i < f.scene.n_objects; ++i) {
        const zr_object &o = f.scene.objects[i];
        f.stats.triangles_in += o.n_triangles;
        if (outside[i]) {
            f.stats.objects_outside++;
            f.stats.triangles_outside += o.n_triangles;
            continue;
        }
        f.placed.push_back({uint32_t(i), uint32_t(vertices), triangles, dmat4(), dmat3()});
        vertices += o.n_positions;
        triangles += o.n_triangles;
    }
    parallel_for(per_object, f.placed.size(), 1, [&](size_t begin, size_t end) {
        for (size_t p = begin; p < end; ++p) {
            Placed &at = f.placed[p];
            at.model = model_matrix(f.scene.objects[at.object].matrix);
            at.normal_to_world = normal_matrix(at.model);
        }
    });
    // Not lent by a workspace that had room.
    const bool fresh = f.vertices.capacity() < vertices || f.rest.capacity() < vertices;
    f.vertices.resize(vertices);
    f.rest.resize(vertices);
    f.fresh_slots = f.triangles.capacity() < triangle_slots(triangles);
    f.triangles.reserve(triangle_slots(triangles));
    f.derived_normal.clear();
    dvec3 *sums = nullptr;
    bool fresh_sums = false;
    for (const Placed &at : f.placed) {
        const zr_object &o = f.scene.objects[at.object];
        if (o.normals) continue;
        if (!sums) sums = normal_sums(f, vertices, triangles, fresh_sums);
        face_weighted_normals(f, o, sums + at.first_vertex, fresh_sums);
    }
    // Vertices are independent: the workers share them out across objects.
    const bool stream = !fresh && f.vertices.size() * (sizeof(Vertex) + sizeof(VertexRest)) > (size_t(16) << 20);
    parallel_for(f.threads, f.vertices.size(), 16384, [&](size_t begin, size_t end) {
        check_cancel(f.scene);
        if (begin == end) return;  // no objects placed: nothing to look up
        if (fresh) {  // each worker its own piece
            populate(&f.vertices[begin], (end - begin) * sizeof(Vertex));
            populate(&f.rest[begin], (end - begin) * sizeof(VertexRest));
        }
        PlacedCursor<uint32_t> objects(f.placed, &Placed::first_vertex, begin);
        for (size_t i = begin; i < end;) {
            const Placed &at = objects(i);
            const zr_object &o = f.scene.objects[at.object];
            const size_t first = i - at.first_vertex, run = std::min<size_t>(end - i, o.n_positions - first);
            const double *nrm = o.normals ? o.normals : &sums[at.first_vertex].x;
            for (size_t k = 0; k < run; k += kVertexLanes) {
                const int n = int(std::min<size_t>(kVertexLanes, run - k));
                transform_lanes(f, at, o.positions + 3 * (first + k), nrm + 3 * (first + k), n, &f.vertices[i + k],
                                &f.rest[i + k], stream);
            }
            i += run;
        }
#if defined(__SSE2__)
        _mm_sfence();  // streamed stores are weakly ordered: done before the workers join
#endif
    });
}

}  // namespace zr
