/* zraster.h — the z-buffer renderer and color models of zraster, as a plain C API.
 *
 * This header is the whole interface of the core and its manual. It is plain C
 * (C99 and C++), and the part between ZR_CDEF_BEGIN and ZR_CDEF_END is fed to
 * cffi unchanged, so it holds only typedefs, enums and prototypes.
 *
 * COORDINATES
 *   World space is right-handed. The camera is glm::lookAt(eye, target, up)
 *   and glm::perspective(fov_y, W/H, near, far) or glm::ortho(-h*W/H/2,
 *   h*W/H/2, -h/2, h/2, near, far) with h = ortho_height: OpenGL clip space.
 *   Window coordinates: x_w = (x_ndc + 1) * W/2, y_w = (1 - y_ndc) * H/2, so
 *   pixel (i, j) covers [i, i+1) x [j, j+1) and row 0 is the top of the image.
 *   Matrices are 4x4 row-major doubles (m[4*row + col]); points are columns.
 *
 * PIXELS
 *   rgb8 output: H rows of W pixels of 3 bytes (R, G, B), row 0 at the top,
 *   no padding: byte (j*W + i)*3 + c. Optional linear output: the same layout
 *   in float, the mean of the samples' unclamped intensities before encoding;
 *   optional depth: one double per pixel (see zr_target).
 *   Sampling, coverage (top-left rule), depth, lighting and encoding follow the
 *   zraster scene format, version 1.1 (docs/scene-format.md in the repository).
 *
 * OWNERSHIP
 *   The caller owns every buffer passed in or out; the core never keeps a
 *   pointer past the call that received it and never frees a caller's memory.
 *   Temporary memory of a call is freed before the call returns.
 *
 * ERRORS
 *   Every function that can fail returns a zr_status and, when err is not
 *   NULL, writes a NUL-terminated message into err->message. There is no
 *   global error state: calls on different threads never interfere. The core
 *   never aborts, never prints and never throws across this interface.
 *
 * THREADS
 *   The core has no mutable global or static state. Any number of calls may
 *   run at once on different threads, as long as they do not write the same
 *   output buffers. One call splits its image into bands of rows rendered by
 *   zr_scene.threads workers; the partition does not depend on the thread
 *   count, so neither does a single bit of the image. The one callback,
 *   zr_target.on_rows, runs on one of those workers, one call at a time.
 */
#ifndef ZRASTER_H
#define ZRASTER_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ZR_CDEF_BEGIN */

#define ZR_MAX_IMAGE_SIDE 32768
#define ZR_MESSAGE_SIZE 256

typedef enum zr_status {
    ZR_OK = 0,
    ZR_INVALID = 1,   /* an argument breaks the documented rules */
    ZR_NO_MEMORY = 2, /* an allocation failed; nothing was written */
    ZR_INTERNAL = 3,  /* a bug in the core; the message says where */
    ZR_CANCELLED = 4, /* zr_scene.cancel was set: the render stopped, its memory is freed */
    ZR_TOO_LARGE = 5  /* a valid scene over one of the caller's zr_limits */
} zr_status;

typedef struct zr_error {
    int32_t status;
    char message[256]; /* ZR_MESSAGE_SIZE */
} zr_error;

typedef enum zr_projection { ZR_PERSPECTIVE = 0, ZR_ORTHOGRAPHIC = 1 } zr_projection;
typedef enum zr_light_type { ZR_POINT = 0, ZR_DIRECTIONAL = 1, ZR_AREA = 2 } zr_light_type;
typedef enum zr_cull { ZR_CULL_BACK = 0, ZR_CULL_FRONT = 1, ZR_CULL_NONE = 2 } zr_cull;
typedef enum zr_shading { ZR_SHADE_PHONG = 0, ZR_SHADE_GOURAUD = 1, ZR_SHADE_FLAT = 2 } zr_shading;
typedef enum zr_specular { ZR_SPEC_BLINN = 0, ZR_SPEC_PHONG = 1 } zr_specular;
typedef enum zr_encoding { ZR_ENCODE_LINEAR = 0, ZR_ENCODE_SRGB = 1 } zr_encoding;
/* PLANE evaluates the depth plane at every sample; INCREMENTAL steps it as the
 * lecture does: z' = z - A/C along a span, z' = z - (A*dx + B)/C to the first
 * covered sample of the next row (dx = -1/m on a straight edge). */
typedef enum zr_depth_mode { ZR_DEPTH_PLANE = 0, ZR_DEPTH_INCREMENTAL = 1 } zr_depth_mode;

typedef enum zr_simd {
    ZR_SIMD_AUTO = 0,     /* the widest the CPU has */
    ZR_SIMD_BASELINE = 1, /* x86-64 SSE2, or plain C++ elsewhere */
    ZR_SIMD_AVX2 = 2,
    ZR_SIMD_AVX512 = 3    /* AVX-512F */
} zr_simd;

typedef struct zr_camera {
    int32_t projection;  /* zr_projection */
    double eye[3], target[3], up[3];
    double fov_y_deg;    /* perspective: 0 < fov < 180 */
    double ortho_height; /* orthographic: > 0 */
    double near_plane, far_plane; /* 0 < near < far */
} zr_camera;

typedef struct zr_light {
    int32_t type;        /* zr_light_type */
    int32_t samples[2];  /* area: nu, nv >= 1 */
    double position[3];  /* point, area (center) */
    double direction[3]; /* directional: the way the light travels */
    double u[3], v[3];   /* area: full edge vectors (v may be zero) */
    double intensity[3]; /* I_l per channel */
} zr_light;

typedef struct zr_material {
    double color[3];
    double ka, kd, ks, ns; /* all >= 0 */
} zr_material;

/* A triangle mesh placed in the world. Triangles run counter-clockwise seen
 * from the front. normals may be NULL: the core then uses the area-weighted
 * average of the adjacent face normals. */
typedef struct zr_object {
    const double *positions;   /* n_positions x 3 */
    const double *normals;     /* n_positions x 3, or NULL */
    const uint32_t *triangles; /* n_triangles x 3 indices into positions */
    uint64_t n_positions;
    uint64_t n_triangles;
    double matrix[16];         /* model matrix, row-major, affine, invertible */
    zr_material material;
    int32_t convex;            /* 1 if closed and convex, or a single convex polygon: alone in
                                  a scene with culling on, it needs no depth buffer */
} zr_object;

/* Opaque: see zr_workspace_new. */
typedef struct zr_workspace zr_workspace;

typedef struct zr_scene {
    int32_t width, height;  /* 1 .. ZR_MAX_IMAGE_SIDE */
    double background[3];
    double ambient[3];
    zr_camera camera;
    const zr_light *lights;
    uint64_t n_lights;
    const zr_object *objects;
    uint64_t n_objects; /* below 2^30; their positions, and their triangles, below 2^31 in all */
    int32_t cull;       /* zr_cull */
    int32_t shading;    /* zr_shading */
    int32_t specular;   /* zr_specular */
    int32_t samples;    /* 1, 4 or 16 per pixel */
    int32_t encoding;   /* zr_encoding */
    int32_t depth_mode; /* zr_depth_mode */
    int32_t threads;    /* workers: 0 = one per core; the image is the same for any count */
    const volatile int32_t *cancel; /* or NULL: set *cancel nonzero, from any thread, to stop
                                       the render between objects, bands or triangle batches */
    int32_t debug_faces; /* 1: draw every face, green where the cull mode keeps it and red where
                            it would be culled, shaded by |N.V|; 0: the normal image */
    int32_t simd;       /* zr_simd: the vector instructions the vertex transform and the
                           lighting may use; the image is the same bits on every path */
    zr_workspace *workspace; /* or NULL: memory kept from earlier renders (zr_workspace_new) */
} zr_scene;

/* What one render did: counts per pipeline stage and seconds per stage. */
typedef struct zr_stats {
    uint64_t triangles_in;        /* triangles of all objects */
    uint64_t objects_outside;     /* objects whose bounds miss the view volume */
    uint64_t triangles_outside;   /* wholly outside one plane of the view volume, or
                                     with clip coordinates that overflowed */
    uint64_t triangles_culled;    /* back faces (front faces with cull front) */
    uint64_t triangles_edge_on;   /* clip-space determinant exactly 0 */
    uint64_t triangles_clipped;   /* cut by the near plane or the guard band */
    uint64_t triangles_rasterized;/* pieces that reached the rasterizer */
    uint64_t fragments_tested;    /* covered samples that met the depth test */
    uint64_t fragments_passed;    /* of those, the ones nearer than before */
    uint64_t samples_shaded;      /* visible samples lit, each exactly once */
    uint64_t lights_expanded;     /* point lights after expanding area lights */
    uint64_t lighting_evaluations;/* calls of the illumination model (flat: one per
                                     triangle, gouraud: one per vertex and side) */
    uint64_t specular_evaluations;/* light-point pairs with ks > 0 and N.L > 0 */
    uint64_t bands_cleared;       /* bands no triangle touches: filled, not rendered */
    uint64_t depth_buffer;        /* 1 if a depth buffer was used, 0 if none was needed */
    uint64_t sample_buffer;       /* 1 if samples were summed in a buffer before the resolve;
                                     0 with one sample per pixel, stored as it is shaded */
    uint64_t simd;                /* the zr_simd path the transform and lighting ran on (never AUTO) */
    uint64_t memory_geometry;     /* bytes of the arrays transform, cull and setup filled
                                     (vertices, triangles, bins) */
    uint64_t memory_bands;        /* bytes of the workers' band buffers (depth, owner,
                                     samples), each sized for a full band */
    double seconds_setup;         /* lights, matrices, vertex transform */
    double seconds_cull_clip;     /* back faces, view volume, clipping */
    /* The bands are rasterized, shaded and resolved in parallel, and their rows given
     * to zr_target.on_rows: these four split that phase's wall time in proportion to
     * the workers' time in each. */
    double seconds_raster;        /* coverage and depth buffer */
    double seconds_shade;         /* illumination of the visible samples */
    double seconds_resolve;       /* sample averaging and encoding */
    double seconds_on_rows;       /* in the caller's on_rows */
} zr_stats;

/* Rows [begin, end) became final in every output. Called top to bottom, each row once,
 * never twice at once, on one of the render's threads while the others render on, so a
 * caller can encode the image meanwhile. A nonzero return stops the render, which then
 * returns ZR_CANCELLED. */
typedef int32_t (*zr_rows_fn)(void *user, int32_t begin, int32_t end);

/* Where a render writes; each buffer is W*H pixels, row 0 at the top. */
typedef struct zr_target {
    uint8_t *rgb8;  /* required: 3 bytes per pixel, the encoded image */
    float *linear;  /* or NULL: 3 floats per pixel, the unclamped mean intensity */
    double *depth;  /* or NULL: 1 double per pixel, the eye-space depth (distance
                       along the view direction) of the nearest surface among the
                       pixel's samples, +infinity where there is none */
    zr_rows_fn on_rows; /* or NULL */
    void *user;         /* given to on_rows */
} zr_target;

/* Render a scene. stats may be NULL. On failure the outputs are unspecified. */
int32_t zr_render(const zr_scene *scene, const zr_target *target, zr_stats *stats, zr_error *err);

/* A workspace keeps a render's big arrays (vertices, triangles, bins) for the next
 * render given it (zr_scene.workspace), and a read's parser and text for the next read
 * (zr_read_input.workspace), so a warm call does not wait for the kernel to hand out
 * and zero fresh pages. Between calls it keeps at most max_bytes of each; a call that
 * needed more frees the excess as it ends. One call at a time: a call given a
 * workspace another call is using fails with ZR_INVALID. The caller
 * owns it: zr_workspace_free(NULL) does nothing. */
int32_t zr_workspace_new(uint64_t max_bytes, zr_workspace **out, zr_error *err);
void zr_workspace_free(zr_workspace *workspace);

/* ---- Reading a scene --------------------------------------------------------
 * zr_read takes a scene in the zraster scene format (JSON text, version 1.1) and
 * builds a zr_scene from it, checking every rule of the format: the one reader of
 * every entry point. On failure the message starts with the JSON path of the
 * culprit, e.g. "objects[2].mesh.triangles[17]: index 40 out of range (30
 * positions)"; a scene over one of the caller's limits is ZR_TOO_LARGE.
 *
 * Arrays come as JSON lists of rows, as base64 ({"dtype", "shape": [N, 3],
 * "base64"}), or, from a caller in the same process, as bytes the caller lends:
 * {"dtype", "shape": [N, 3], "buffer": K} is input->buffers[K], N x 3 values of
 * that dtype in native byte order, row-major, read where they are when they are
 * the core's own types (float64 vectors, uint32 indices) and suitably aligned.
 * A mesh {"file": NAME} is asked of input->read_file, once per name.
 *
 * OWNERSHIP: the document owns what it parsed and decoded; it borrows the
 * caller's buffers and the mesh files' arrays, which must outlive it. The text
 * may be freed once zr_read returns. zr_document_free(NULL) does nothing. */

/* simdjson reads up to this many bytes past the text: give capacity >= length +
 * ZR_READ_PADDING (the bytes past the end may hold anything) and the text is read
 * in place, else from a copy. */
#define ZR_READ_PADDING 64

typedef enum zr_dtype {
    ZR_FLOAT32 = 0, ZR_FLOAT64 = 1, ZR_UINT32 = 2, ZR_INT32 = 3, ZR_UINT64 = 4, ZR_INT64 = 5
} zr_dtype;

typedef struct zr_buffer {
    const void *data;
    uint64_t size; /* bytes */
} zr_buffer;

/* A mesh file's geometry, as the caller's file reader gives it. */
typedef struct zr_mesh_file {
    const void *positions;  /* n_positions x 3 of vector_dtype */
    const void *normals;    /* the same, or NULL */
    const void *triangles;  /* n_triangles x 3 of index_dtype (an integer zr_dtype) */
    uint64_t n_positions, n_triangles;
    int32_t vector_dtype, index_dtype;
} zr_mesh_file;

/* Fill *mesh with the geometry of the mesh file `name` (NUL-terminated), in memory
 * that stays the caller's until the document is freed, and return ZR_OK; or return
 * ZR_INVALID or ZR_TOO_LARGE with a message in err (the reader prefixes its path).
 * max_triangles: how many the scene may still add (UINT64_MAX: no limit), so a file
 * that declares more can be refused before it is read. */
typedef int32_t (*zr_file_fn)(void *user, const char *name, uint64_t max_triangles, zr_mesh_file *mesh, zr_error *err);

/* What a caller accepts, checked from what the scene declares before it is spent;
 * 0 means no limit (beyond the core's own: ZR_MAX_IMAGE_SIDE). */
typedef struct zr_limits {
    uint64_t max_side;         /* width and height, pixels */
    uint64_t max_samples;      /* width * height * render.samples */
    uint64_t max_triangles;    /* every placement of a mesh counted */
    uint64_t max_light_points; /* point lights after expanding area lights */
    uint64_t max_lit_samples;  /* width * height * samples * light points */
} zr_limits;

typedef struct zr_read_input {
    const char *text;   /* UTF-8 JSON, length bytes; need not end in NUL */
    uint64_t length;
    uint64_t capacity;  /* bytes readable at text (see ZR_READ_PADDING), or 0 */
    const zr_buffer *buffers;
    uint64_t n_buffers;
    zr_file_fn read_file; /* or NULL: a scene naming a file is an error */
    void *user;           /* given to read_file */
    zr_limits limits;
    const volatile int32_t *cancel; /* or NULL: set nonzero to stop reading (ZR_CANCELLED) */
    zr_workspace *workspace;        /* or NULL: keeps the parser's memory for the next read */
} zr_read_input;

/* What one read did. */
typedef struct zr_read_stats {
    uint64_t meshes_read;      /* meshes read and checked: each inline one, each entry of
                                  "meshes" once however many objects place it, each file once */
    uint64_t files_read;       /* mesh files asked of read_file */
    uint64_t buffers_borrowed; /* arrays used where the caller lent them */
    uint64_t values_parsed;    /* numbers of JSON lists read into arrays */
    uint64_t bytes_decoded;    /* bytes of base64 arrays */
} zr_read_stats;

/* Opaque: a scene read by zr_read. */
typedef struct zr_document zr_document;

int32_t zr_read(const zr_read_input *input, zr_document **out, zr_error *err);

/* The document's scene, ready for zr_render once a copy has the caller's threads,
 * cancel, simd, debug_faces and workspace (all 0 here). Valid until the document is freed. */
const zr_scene *zr_document_scene(const zr_document *doc);
const zr_read_stats *zr_document_stats(const zr_document *doc);
void zr_document_free(zr_document *doc);

/* The built-in primitives, in object space, counter-clockwise from outside. */
typedef enum zr_primitive {
    ZR_CUBE = 0,    /* p[0] = edge length, centered on the origin */
    ZR_SPHERE = 1,  /* p[0] = radius, p[1] = segments >= 3, p[2] = rings >= 2 */
    ZR_PYRAMID = 2, /* p[0] = base edge, p[1] = height; base on y = 0 */
    ZR_PLANE = 3    /* p[0] = edge length, on y = 0 facing +y */
} zr_primitive;

/* Two calls: with positions, normals and triangles NULL it only writes the
 * counts; then call again with buffers of n_positions x 3 doubles (twice) and
 * n_triangles x 3 indices. */
int32_t zr_primitive_mesh(int32_t kind, const double params[3],
                          double *positions, double *normals, uint32_t *triangles,
                          uint64_t *n_positions, uint64_t *n_triangles, zr_error *err);

/* Color spaces of the scene format's "Color conversion" section. */
typedef enum zr_space {
    ZR_RGB = 0, ZR_SRGB = 1, ZR_XYZ = 2, ZR_XYY = 3, ZR_YIQ = 4, ZR_CMY = 5,
    ZR_CMYK = 6, ZR_HSV = 7, ZR_HLS = 8, ZR_LAB = 9,
    ZR_WAVELENGTH = 10, /* source only, 1 component: nm in [360, 830] */
    ZR_DOMINANT = 11,   /* target only: dominant wavelength, purity, Y */
    ZR_SPACE_COUNT = 12
} zr_space;

/* Components per color of a space (1, 3 or 4), or 0 for an unknown space. */
int32_t zr_space_components(int32_t space);

/* Convert n colors from src to dst in double precision. in holds
 * n * zr_space_components(src) values, out receives n * zr_space_components(dst).
 * in and out may be the same buffer only when both spaces have 3 components. */
int32_t zr_convert(int32_t src, int32_t dst, const double *in, uint64_t n,
                   double *out, zr_error *err);

/* The core's version, "MAJOR.MINOR.PATCH". */
const char *zr_version(void);

/* sizeof of the public structs, in this order: zr_error, zr_camera, zr_light,
 * zr_material, zr_object, zr_scene, zr_stats, zr_target, zr_buffer, zr_mesh_file,
 * zr_limits, zr_read_input, zr_read_stats; 0 past the end. Lets a binding that reads this header check that
 * it agrees with the compiled library. */
uint64_t zr_struct_size(int32_t index);

/* ZR_CDEF_END */

#ifdef __cplusplus
}
#endif

#endif /* ZRASTER_H */
