// Internal types shared by the pipeline stages. Everything a render needs lives
// in one Frame owned by the zr_render call, so calls never share state.
#pragma once

#include "memory.hpp"
#include "zraster.h"

#include <glm/glm.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace zr {

using glm::dmat3;
using glm::dmat4;
using glm::dvec3;
using glm::dvec4;

// Thrown inside the core for bad input; zr_render turns it into ZR_INVALID.
struct Invalid : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// Thrown where a render notices zr_scene.cancel; zr_render returns ZR_CANCELLED.
struct Cancelled : std::runtime_error {
    Cancelled() : std::runtime_error("cancelled") {}
};

// The caller may set *cancel from another thread: read it atomically.
inline void check_cancel(const zr_scene &s) {
    if (s.cancel && __atomic_load_n(s.cancel, __ATOMIC_RELAXED)) throw Cancelled();
}

// Sub-pixel precision of window coordinates, in bits: as many as int64 edge functions allow
// for the image's size, at most ZR_SUBPIXEL_BITS (a build option: bench.accuracy builds
// several), never below the contract's 8 (subpixel_bits_for).
#ifndef ZR_SUBPIXEL_BITS
#define ZR_SUBPIXEL_BITS 16
#endif
constexpr int kMaxSubpixelBits = ZR_SUBPIXEL_BITS;
static_assert(kMaxSubpixelBits >= 8 && kMaxSubpixelBits <= 16, "8 to 16 sub-pixel bits");
// The guard band is +-2^30 subpixels, whatever the precision: snapped coordinates then stay
// within kSubpixelLimit, the box [-L, L]^2 holds every vertex and sample, and an edge
// function, twice a triangle's area in that box, is at most (2L)^2 < 2^63, as is each product.
constexpr int kGuardLog2 = 30;
constexpr double kSubpixelLimit = 1.25 * double(int64_t(1) << kGuardLog2);  // room for clipping's rounding
static_assert(4.0 * kSubpixelLimit * kSubpixelLimit < 9.2e18 && kSubpixelLimit < 2147483647.0, "int64 edges, int32 vertices");
constexpr uint32_t kNoTriangle = 0xffffffffu;
// Triangle slots reserved for n triangles of the placed objects: theirs, and room for some fans.
inline uint64_t triangle_slots(uint64_t n) { return n + n / 8 + 64; }
// The image is drawn in bands of pixel rows.
constexpr int kBandRows = 16, kBandRowsLog2 = 4;
constexpr size_t kMaxBands = ZR_MAX_IMAGE_SIDE / kBandRows;
// Band spans are two 16-bit band numbers; this one, first 1 > last 0, holds none.
constexpr uint32_t kNoBands = 1;
static_assert(kMaxBands < 0xffff && kBandRows == 1 << kBandRowsLog2, "band numbers fit 16 bits");

// Which planes a clip-space point is beyond (outcode_of).
enum : unsigned {
    kNear = 1, kFar = 2, kLeft = 4, kRight = 8, kBottom = 16, kTop = 32,
    kGuard = 64,  // beyond the guard band: fixed point would overflow
};
constexpr unsigned kFrustum = kNear | kFar | kLeft | kRight | kBottom | kTop;

// Zero stays zero (a zero normal gets ambient light only); huge vectors do not overflow.
dvec3 safe_normalize_scaled(dvec3 v);  // transform.cpp: the lengths whose square is out of range
inline dvec3 safe_normalize(dvec3 v) {
    double length2 = glm::dot(v, v);
    if (length2 > 1e-280 && length2 < 1e280) return v * (1.0 / std::sqrt(length2));  // the usual case
    return safe_normalize_scaled(v);
}

// The lane loops (lighting, transform) are inlined into one copy per instruction set.
#define ZR_INLINE inline __attribute__((always_inline))

// safe_normalize of every lane: the usual lengths together, the rest one by one.
ZR_INLINE void normalize_lanes(int n, double *x, double *y, double *z) {
    int rare = 0;
    for (int i = 0; i < n; ++i) {  // no && here: a branch would keep the loop scalar
        double length2 = x[i] * x[i] + y[i] * y[i] + z[i] * z[i];
        bool usual = (length2 > 1e-280) & (length2 < 1e280);
        double inverse = 1.0 / std::sqrt(length2);  // for every lane, and then chosen
        double scale = usual ? inverse : 1.0;
        x[i] *= scale, y[i] *= scale, z[i] *= scale;
        rare += !usual;
    }
    if (!rare) return;
    for (int i = 0; i < n; ++i) {
        double length2 = x[i] * x[i] + y[i] * y[i] + z[i] * z[i];
        if (length2 > 1e-280 && length2 < 1e280) continue;
        dvec3 v = safe_normalize(dvec3(x[i], y[i], z[i]));
        x[i] = v.x, y[i] = v.y, z[i] = v.z;
    }
}

// ---- transform.cpp -------------------------------------------------------
struct Camera {
    dmat4 view, proj, view_proj;
    dvec3 eye;
    dvec3 to_eye;  // orthographic V: normalize(eye - target)
    bool ortho;
    double near_plane, far_plane;
};

Camera make_camera(const zr_camera &c, int width, int height);
dmat4 model_matrix(const double row_major[16]);
dmat3 normal_matrix(const dmat4 &model);

// ---- shade.cpp -----------------------------------------------------------
struct PointLight {
    bool directional;
    dvec3 position;   // point
    dvec3 to_light;   // directional: normalize(-direction)
    dvec3 intensity;
};

std::vector<PointLight> expand_lights(const zr_scene &scene);

// ---- the per-call render state -------------------------------------------
// A vertex in two parts at the same index: what back-face detection, setup and coverage
// read (Frame::vertices, one cache line), and the rest, which only clipping and shading
// read (Frame::rest). Reading the first line of 128-byte records costs here what reading
// all of them does (the line's neighbour comes along): split, the 1M-triangle frame's
// raster is ~3% faster, its cold first render ~3%. Near/guard clipping adds vertices to
// both. Every field is written when the vertex is made (BigVector does not zero).
struct alignas(64) Vertex {
    double cx, cy, cw;     // clip space x, y, w (z is in VertexRest)
    double x, y;           // window position in px, unsnapped: depth and shading weights
    double depth;          // screen-linear depth, 0 at the far plane, larger = nearer
    int32_t X, Y;          // window position in 1/Frame::subpixel px, snapped: coverage
    uint8_t code;          // outcode of its clip-space position
    bool representable;    // projected, finite and within the fixed-point range
};
static_assert(sizeof(Vertex) == 64, "one cache line");

struct alignas(64) VertexRest {
    double cz;             // clip space z
    double inv_w;          // 1/w, perspective-correct weights
    dvec3 world;
    dvec3 normal;          // world space, unit or zero
};
static_assert(sizeof(VertexRest) == 64, "one cache line");

inline dvec4 clip_position(const Vertex &v, const VertexRest &r) { return dvec4(v.cx, v.cy, r.cz, v.cw); }

// Gouraud: the vertex lit with its normal [0] and with the flipped normal [1].
struct VertexColor {
    dvec3 side[2];
};

// Half a cache line: the cull pass writes one per drawn face, raster and shading read them.
struct Triangle {
    uint32_t v[3];        // counter-clockwise in window space (y down) after setup
    uint32_t object : 30; // check_scene keeps objects below 2^30
    uint32_t back : 1;    // a drawn back face: lit with its normal flipped
    uint32_t culled : 1;  // debug_faces: a face the cull mode would have removed
    // Set by setup_triangle: the samples the bounding box covers (k: columns,
    // r: rows; empty when k0 > k1).
    int32_t k0, k1, r0, r1;
};
static_assert(sizeof(Triangle) == 32, "half a cache line");

// The depth plane through a triangle's unsnapped vertices, q = q0 + dq_dx (x - x0) +
// dq_dy (y - y0) in px with (x0, y0) = vertex v[0]'s (x, y): snapping moves coverage by
// half a subpixel at most, but never the depth of a surface. Made where the triangle is drawn.
struct DepthPlane {
    double q0, dq_dx, dq_dy;
};

// A fixed share of the placed objects' triangles, culled and binned by one worker at a
// time: per band, how many triangles it adds to the band's list.
struct Share {
    uint64_t begin = 0, end = 0;
    std::vector<uint64_t> bands;
};

// What the cull pass decided for a triangle (Frame::kind): dropped, drawn as it is, or
// clipped (its slot then names its fan: v[0] the first fan triangle, v[1] how many).
enum : uint8_t { kDrop = 0, kKeep = 1, kClip = 2, kBack = 4, kCulled = 8 };

// An object inside the view volume: where its vertices start in Frame::vertices and
// where its triangles start in the sequence of all such objects' triangles.
struct Placed {
    uint32_t object;
    uint32_t first_vertex;
    uint64_t first_triangle;
    dmat4 model;
    dmat3 normal_to_world;
};

// Walks the placed objects along the sequence of their vertices (key &Placed::first_vertex)
// or of their triangles (&Placed::first_triangle), forward from where it starts. Only
// constructed for an index that some placed object holds.
template <class Index>
class PlacedCursor {
  public:
    PlacedCursor(const std::vector<Placed> &placed, Index Placed::*first, uint64_t i)
        : placed_(placed), first_(first),
          at_(size_t(std::upper_bound(placed.begin(), placed.end(), i,
                                      [first](uint64_t j, const Placed &p) { return j < p.*first; }) -
                     placed.begin()) - 1) {}
    const Placed &operator()(uint64_t i) {
        while (at_ + 1 < placed_.size() && i >= placed_[at_ + 1].*first_) ++at_;
        return placed_[at_];
    }

  private:
    const std::vector<Placed> &placed_;
    Index Placed::*first_;
    size_t at_;
};

// Counts what the lighting did, per band or for the serial stages.
struct LightingCount {
    uint64_t evaluations = 0, specular = 0;
};

// One band of pixel rows, rasterized, shaded and resolved by one worker at a time;
// the band partition is fixed, so the image is the same for any number of threads.
struct Band {
    int row0 = 0, rows = 0;           // pixel rows [row0, row0 + rows)
    std::vector<double> depth;        // per sample of the band, -inf where nothing was drawn
    std::vector<uint32_t> owner;      // per sample, the nearest triangle
    std::vector<dvec3> pixel_sum;     // per pixel, the sum of its samples' intensities
    std::vector<dvec3> row_color;     // per sample of the row being shaded
    uint64_t fragments_tested = 0, fragments_passed = 0, samples_shaded = 0;
    LightingCount lighting;
    uint64_t cleared = 0;
    double seconds_raster = 0, seconds_shade = 0, seconds_resolve = 0;
};

// The big arrays of a render, lent by the zr_workspace when there is one.
struct Arrays {
    BigVector<Vertex> vertices;
    BigVector<VertexRest, 32> rest;       // per vertex, as vertices; 2 KiB off their page offset
    BigVector<dvec3> derived_normal;      // per vertex of objects without normals, when the slots lack room (normal_sums)
    BigVector<VertexColor> vertex_color;  // gouraud only, per vertex
    BigVector<uint8_t> kind;              // per triangle of the placed objects: clip.cpp's decision
    BigVector<Triangle> triangles;        // each share's drawn and clipped triangles from its begin; then fans
                                          // (before them, the transform's normal sums: normal_sums)
    BigVector<dvec3> flat_color;          // flat only, per triangle slot
    BigVector<uint32_t> band_span;        // per drawn triangle slot: its first band | last band << 16
    BigVector<uint32_t> bin;              // every band's triangles, one band after the other

    // Every array, for what is done to all of them.
    template <class Self, class Visit>
    static void each(Self &a, Visit visit) {
        visit(a.vertices), visit(a.rest), visit(a.derived_normal), visit(a.vertex_color), visit(a.kind);
        visit(a.triangles), visit(a.flat_color), visit(a.band_span), visit(a.bin);
    }
    void clear() { each(*this, [](auto &v) { v.clear(); }); }  // sizes to 0, memory kept
    // Bytes of the arrays, each counted by count(array): its size() or its capacity().
    template <class Count>
    size_t bytes(Count count) const {
        size_t total = 0;
        each(*this, [&](const auto &v) { total += count(v) * sizeof(v[0]); });
        return total;
    }
};

struct Frame : Arrays {
    const zr_scene &scene;
    Camera camera;
    std::vector<PointLight> lights;
    dvec3 ambient, background;
    int width, height;
    int n;            // samples per pixel side: 1, 2 or 4
    int n_shift;      // log2(n): divisions by n are shifts in the per-sample loops
    int subpixel_bits;  // window coordinates are snapped to 1/2^subpixel_bits px
    int64_t subpixel;   // 2^subpixel_bits
    int64_t step;     // subpixel / n: subpixels from one sample to the next
    int sw, sh;       // sample grid size: width*n x height*n
    bool fresh_slots; // Frame::triangles were reserved by this render, not lent by a workspace with room
    double guard;     // |x|, |y| <= guard * w keeps window coordinates in range

    int band_rows;    // pixel rows per band
    int band_shift;   // log2(band_rows * n): a sample row's band is row >> band_shift
    int threads;      // workers for the bands
    bool depth_test;  // false: a lone convex object, whose visible faces never overlap
    int simd;         // zr_simd path of the lighting, never ZR_SIMD_AUTO

    std::vector<uint32_t> alike;  // per object, the first with the same arrays (check_scene)
    std::vector<Placed> placed;
    // Per band, its triangles in scene order: bin[bin_start[b] .. bin_start[b + 1]).
    std::vector<uint64_t> bin_start;
    std::vector<Share> shares;

    zr_stats stats{};
    LightingCount lighting;  // of the serial stages: flat faces, gouraud vertices

    explicit Frame(const zr_scene &s) : scene(s) {}
};

// The hardware prefetcher follows addresses, not indices: loops that reach triangles and
// vertices through an index list (a mesh's, a band's bin, the owner buffer) ask for what
// an index names kAhead items ahead, and for the vertices of a triangle so named, read
// from the triangle once it has come, kAheadCorners items ahead. Waiting on memory was
// a third of a 1M-triangle frame.
constexpr uint64_t kAhead = 16, kAheadCorners = 8;

inline void prefetch_corners(const Frame &f, const uint32_t v[3], uint32_t base, bool shading) {
    for (int i = 0; i < 3; ++i) {
        __builtin_prefetch(&f.vertices[base + v[i]]);
        if (shading) __builtin_prefetch(&f.rest[base + v[i]]);
    }
}

// ---- from clip space to the window -----------------------------------------
// The arithmetic of outcodes and projection, for one vertex (outcode, project_vertex) and
// for the transform's lanes alike, so that both give the same bits. No branches: inlined
// into the lanes' loops, they still vectorize.

// Which planes the clip-space point (cx, cy, cz, cw) is beyond.
ZR_INLINE int64_t outcode_of(double cx, double cy, double cz, double cw, double guard) {
    return int64_t(cz < -cw) * kNear | int64_t(cz > cw) * kFar |  // inclusive near plane: z = -w is inside
           int64_t(cx < -cw) * kLeft | int64_t(cx > cw) * kRight | int64_t(cy < -cw) * kBottom |
           int64_t(cy > cw) * kTop | int64_t(!((std::fabs(cx) <= guard * cw) & (std::fabs(cy) <= guard * cw))) * kGuard;
}

// The depth buffer's value: far minus the distance along the view axis (orthographic), or
// 1/w - 1/far (perspective); 0 at the far plane, larger nearer.
ZR_INLINE double ortho_depth(const Frame &f, double wx, double wy, double wz) {
    const dmat4 &view = f.camera.view;
    return (view[0][2] * wx + view[1][2] * wy + view[2][2] * wz + view[3][2]) + f.camera.far_plane;
}
ZR_INLINE double perspective_depth(double inv_w, double inv_far) { return inv_w - inv_far; }

// The most sub-pixel bits for a width x height image that leave a guard band of at least
// the image's size beyond each side (2^kGuardLog2 subpixels >= 2 max(width, height) px):
// 16 up to 8192 px, 15 up to 16384, 14 up to 32768.
inline int subpixel_bits_for(int width, int height) {
    int side_log2 = 0;
    while ((int64_t(1) << side_log2) < std::max(width, height)) ++side_log2;
    return std::max(8, std::min(kMaxSubpixelBits, kGuardLog2 - 1 - side_log2));
}
// The guard band in clip space, |x|, |y| <= guard * w: window coordinates within +-2^(30 -
// bits) px, so within +-2^30 subpixels.
inline double guard_for(int bits, int width, int height) {
    return double((int64_t(1) << (kGuardLog2 + 1 - bits)) / std::max(width, height) - 1);
}

// Window x and y in 1/f.subpixel px, unsnapped, of a point with 1/w = inv_w; half is half
// the window's width or height in those units (half_window).
ZR_INLINE double half_window(const Frame &f, int pixels) { return pixels * 0.5 * double(f.subpixel); }
// Subpixels to px: exact, a power of two.
ZR_INLINE double to_pixels(const Frame &f, double subpixels) { return subpixels / double(f.subpixel); }
ZR_INLINE double window_x(double cx, double inv_w, double half) { return (cx * inv_w + 1.0) * half; }
ZR_INLINE double window_y(double cy, double inv_w, double half) { return (1.0 - cy * inv_w) * half; }

// Projected, finite and within the fixed-point range: inside the guard band this always
// holds; only overflowed input breaks it.
ZR_INLINE bool representable_at(double sx, double sy, double depth, double inv_w) {
    const double limit = kSubpixelLimit, most = std::numeric_limits<double>::max();  // edge functions below 2^63
    return (std::fabs(sx) <= limit) & (std::fabs(sy) <= limit) & (std::fabs(depth) <= most) &
           (std::fabs(inv_w) <= most) & (inv_w > 0);
}

// llround without the library call, for |x| < 2^31 (a representable coordinate, or 0):
// x - t is exact. int32 truncation, which SIMD has; 64 bits out, so lanes stay 64-bit wide.
ZR_INLINE int64_t round_half_away(double x) {
    const int64_t t = int32_t(x);  // toward zero
    const double rest = x - double(t);
    return t + int64_t(rest >= 0.5) - int64_t(rest <= -0.5);
}

// ---- stages, in pipeline order -------------------------------------------
// Checks the scene; returns, per object, the first object with the same arrays, or itself.
std::vector<uint32_t> check_scene(const zr_scene &s);  // render.cpp
// Every object's vertices to world and clip space; objects whose bounds miss the
// view volume are counted and left out of f.placed.
void transform_objects(Frame &f);                  // transform.cpp
// Back faces and the view volume; near/guard clipping; setup of what is left.
void cull_and_clip(Frame &f);                      // clip.cpp
bool project_vertex(const Frame &f, Vertex &v, VertexRest &r);  // clip.cpp
// Winds a triangle counter-clockwise, sets its bounds and counts it in the bands of its
// share it covers: its band_span, kNoBands when it covers no sample.
uint32_t setup_triangle(const Frame &f, Triangle &tri, Share &share);  // raster.cpp
void bin_triangles(Frame &f);                      // raster.cpp: the bands' lists from the shares
void raster_band(const Frame &f, Band &b, bool keep_depth);  // raster.cpp
void shade_band(const Frame &f, Band &b, const zr_target &target);  // shade.cpp
void resolve_band(const Frame &f, Band &b, const zr_target &target);  // shade.cpp
void clear_band(const Frame &f, const Band &b, const zr_target &target);    // shade.cpp

// Lighting helpers the clipper and the shader share.
dvec3 illuminate(const Frame &f, const zr_material &m, dvec3 position, dvec3 normal, LightingCount &count);

// Materials equal in every bit light alike: points of objects that share one are lit in
// the same lanes (10k cubes of one material: shading ~16 -> ~12 ms, batched per object).
inline bool same_material(const zr_material &a, const zr_material &b) {
    static_assert(sizeof(zr_material) == 7 * sizeof(double), "no padding between the values compared");
    return std::memcmp(&a, &b, sizeof(zr_material)) == 0;
}

// Points lit together in SIMD lanes, each into its own *to, with the same bits as
// illuminate(f, m, position, unit_normals ? normal : safe_normalize(normal)); lit when the
// batch is full, the material changes, or flush() is called (before the results are read).
constexpr int kLightBatch = 64;
class LightQueue {
  public:
    LightQueue(const Frame &f, LightingCount &count, bool unit_normals)
        : f_(f), count_(count), unit_normals_(unit_normals) {}
    void add(const zr_material &m, dvec3 position, dvec3 normal, dvec3 *to);
    void flush();

  private:
    const Frame &f_;
    LightingCount &count_;
    const bool unit_normals_;
    const zr_material *material_ = nullptr;
    int n_ = 0;
    dvec3 position_[kLightBatch], normal_[kLightBatch];
    dvec3 *out_[kLightBatch];
};

}  // namespace zr
