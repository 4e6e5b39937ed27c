// Internal types shared by the pipeline stages. Everything a render needs lives
// in one Frame owned by the zr_render call, so calls never share state.
#pragma once

#include "zraster.h"

#include <glm/glm.hpp>

#include <cstdint>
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

// Sub-pixel precision of window coordinates: 8 bits, as D3D's 16.8 fixed point.
constexpr int kSubpixelBits = 8;
constexpr int64_t kSubpixel = int64_t(1) << kSubpixelBits;
// Window coordinates stay within +-2^21 px, so edge functions fit in int64.
constexpr double kGuardPixels = double(1 << 21);
constexpr uint32_t kNoTriangle = 0xffffffffu;

// Which planes a clip-space point is beyond (clip.cpp's outcode).
enum : unsigned {
    kNear = 1, kFar = 2, kLeft = 4, kRight = 8, kBottom = 16, kTop = 32,
    kGuard = 64,  // beyond the guard band: fixed point would overflow
};
constexpr unsigned kFrustum = kNear | kFar | kLeft | kRight | kBottom | kTop;

// Zero stays zero (a zero normal gets ambient light only); huge vectors do not overflow.
dvec3 safe_normalize(dvec3 v);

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

std::vector<PointLight> expand_lights(const zr_light *lights, uint64_t n);

// ---- the per-call render state -------------------------------------------
// A vertex as the rasterizer and the shader see it; near/guard clipping adds more.
struct Vertex {
    dvec4 clip;
    dvec3 world;
    dvec3 normal;     // world space, unit or zero
    dvec3 color[2];   // gouraud: lit front [0] and flipped-normal back [1]
    uint8_t lit = 0;  // bit s set when color[s] is valid
    uint8_t code = 0;            // outcode of clip
    bool projected = false;
    bool representable = false;  // finite and within the fixed-point range once projected
    int64_t X = 0, Y = 0;  // window position in 1/kSubpixel px, snapped: coverage
    double x = 0, y = 0;   // the same, unsnapped, in px: the depth plane
    double inv_w = 1;      // 1/w, perspective-correct weights
    double depth = 0;      // screen-linear depth, 0 at the far plane, larger = nearer
};

struct Triangle {
    uint32_t v[3];   // counter-clockwise in window space (y down) after setup
    uint32_t object;
    uint32_t face;   // index into Frame::flat_color under flat shading
    bool back;       // a drawn back face: lit with its normal flipped
    bool culled = false;  // debug_faces: a face the cull mode would have removed
    // Set by setup_triangles: the samples the bounding box covers (k: columns,
    // r: rows; empty when k0 > k1).
    int32_t k0 = 0, k1 = -1, r0 = 0, r1 = -1;
    // The depth plane through the unsnapped vertices, q = q0 + dq_dx (x - x0) + dq_dy (y - y0)
    // in px: snapping moves coverage by 1/512 px at most, but never the depth of a surface.
    double x0 = 0, y0 = 0, q0 = 0, dq_dx = 0, dq_dy = 0;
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
    uint64_t fragments_tested = 0, fragments_passed = 0, samples_shaded = 0;
    LightingCount lighting;
    uint64_t cleared = 0;
    double seconds_raster = 0, seconds_shade = 0, seconds_resolve = 0;
};

struct Frame {
    const zr_scene &scene;
    Camera camera;
    std::vector<PointLight> lights;
    dvec3 ambient, background;
    int width, height;
    int n;            // samples per pixel side: 1, 2 or 4
    int sw, sh;       // sample grid size: width*n x height*n
    double guard;     // |x|, |y| <= guard * w keeps window coordinates in range

    int band_rows;    // pixel rows per band
    int threads;      // workers for the bands
    bool depth_test;  // false: a lone convex object, whose visible faces never overlap

    std::vector<Vertex> vertices;
    std::vector<Triangle> triangles;
    std::vector<dvec3> flat_color;
    std::vector<std::vector<uint32_t>> bins;  // per band, its triangles in scene order

    zr_stats stats{};
    LightingCount lighting;  // of the serial stages: flat faces, gouraud vertices

    explicit Frame(const zr_scene &s) : scene(s) {}
};

// ---- stages, in pipeline order -------------------------------------------
void check_scene(const zr_scene &s);                       // render.cpp
// Appends the object's vertices to f.vertices; false when its bounds miss the view volume.
bool transform_object(Frame &f, uint32_t object, dmat3 &normal_to_world);  // transform.cpp
void cull_and_clip_object(Frame &f, uint32_t object, uint32_t first_vertex,
                          const dmat3 &normal_to_world);                   // clip.cpp
bool project_vertex(const Frame &f, Vertex &v);            // clip.cpp
unsigned outcode(const dvec4 &c, double guard);            // clip.cpp
void setup_triangles(Frame &f);                            // raster.cpp: orientation, bounds, bins
void raster_band(const Frame &f, Band &b, bool keep_depth); // raster.cpp
void shade_band(const Frame &f, Band &b, const zr_target &target);  // shade.cpp
void resolve_band(const Frame &f, const Band &b, const zr_target &target);  // shade.cpp
void clear_band(const Frame &f, const Band &b, const zr_target &target);    // shade.cpp

// Lighting helpers the clipper and the shader share.
dvec3 illuminate(const Frame &f, const zr_material &m, dvec3 position, dvec3 normal, LightingCount &count);
dvec3 vertex_color(const Frame &f, const zr_material &m, Vertex &v, bool back, LightingCount &count);

}  // namespace zr
