/* The core on its own, through the plain C header: ctest runs this. */
#include "zraster.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int failures = 0;
#define CHECK(cond)                                                       \
    do {                                                                  \
        if (!(cond)) {                                                    \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            failures++;                                                   \
        }                                                                 \
    } while (0)

static const double identity[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};

/* A quad of two triangles filling the orthographic view exactly. */
static const double quad_positions[] = {-1, -1, 0, 1, -1, 0, 1, 1, 0, -1, 1, 0};
static const uint32_t quad_triangles[] = {0, 1, 2, 0, 2, 3};

static zr_scene quad_scene(zr_object *object, int width, int height) {
    zr_scene s;
    memset(&s, 0, sizeof s);
    memset(object, 0, sizeof *object);
    object->positions = quad_positions;
    object->triangles = quad_triangles;
    object->n_positions = 4;
    object->n_triangles = 2;
    memcpy(object->matrix, identity, sizeof identity);
    object->material.color[0] = object->material.color[1] = object->material.color[2] = 1;
    object->material.ka = 1;
    s.width = width;
    s.height = height;
    s.ambient[0] = 0.5, s.ambient[1] = 0.25, s.ambient[2] = 1;
    s.camera.projection = ZR_ORTHOGRAPHIC;
    s.camera.eye[2] = 5;
    s.camera.up[1] = 1;
    s.camera.ortho_height = 2;
    s.camera.near_plane = 0.1;
    s.camera.far_plane = 100;
    s.objects = object;
    s.n_objects = 1;
    s.samples = 1;
    return s;
}

static void test_struct_sizes(void) {
    const size_t sizes[] = {sizeof(zr_error), sizeof(zr_camera), sizeof(zr_light), sizeof(zr_material),
                            sizeof(zr_object), sizeof(zr_scene), sizeof(zr_stats), sizeof(zr_target),
                            sizeof(zr_buffer), sizeof(zr_mesh_file), sizeof(zr_limits), sizeof(zr_read_input),
                            sizeof(zr_read_stats)};
    for (int i = 0; i < 13; ++i) CHECK(zr_struct_size(i) == sizes[i]);
    CHECK(zr_struct_size(13) == 0);
    CHECK(strlen(zr_version()) >= 5);
}

/* Orthographic view of width 2 * W/H: make it square so the quad fills it. */
static void test_quad_covers_every_pixel_once(void) {
    zr_object object;
    zr_scene s = quad_scene(&object, 37, 37);
    uint8_t *rgb = malloc(37 * 37 * 3);
    double *depth = malloc(37 * 37 * sizeof(double));
    zr_target target = {rgb, NULL, depth};
    zr_stats stats;
    zr_error err;
    CHECK(zr_render(&s, &target, &stats, &err) == ZR_OK);
    CHECK(fabs(depth[0] - 5.0) < 1e-12 && fabs(depth[37 * 37 - 1] - 5.0) < 1e-12); /* the quad is 5 away */
    CHECK(stats.fragments_tested == 37 * 37);
    CHECK(stats.samples_shaded == 37 * 37);
    CHECK(rgb[0] == 128 && rgb[1] == 64 && rgb[2] == 255); /* floor(255 I + 1/2) */
    free(rgb);
    free(depth);
}

static void test_bad_input_is_reported_not_fatal(void) {
    zr_object object;
    zr_scene s = quad_scene(&object, 8, 8);
    uint8_t rgb[8 * 8 * 3];
    zr_target target = {rgb, NULL, NULL};
    zr_error err;
    uint32_t bad[] = {0, 1, 9};
    object.triangles = bad;
    object.n_triangles = 1;
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID);
    CHECK(strstr(err.message, "objects[0].triangles[0]: index 9 out of range (4 positions)") != NULL);
    CHECK(zr_render(NULL, &target, NULL, &err) == ZR_INVALID);
    /* Every double that is not finite is found wherever it is; the largest and smallest finite pass. */
    double positions[12];
    const double odd[5] = {INFINITY, -INFINITY, NAN, -NAN, 1.0 / 0.0};
    uint32_t quad[6] = {0, 1, 2, 0, 2, 3};
    s = quad_scene(&object, 8, 8);
    object.positions = positions;
    object.triangles = quad;
    for (int at = 0; at < 12; ++at)
        for (int k = 0; k < 5; ++k) {
            memcpy(positions, quad_positions, sizeof positions);
            positions[at] = odd[k];
            CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID &&
                  strstr(err.message, "objects[0].positions: values must be finite") != NULL);
        }
    memcpy(positions, quad_positions, sizeof positions);
    positions[2] = 1.7976931348623157e308, positions[5] = -4.9e-324;
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_OK);
    quad[5] = 4; /* one past the last position */
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID && strstr(err.message, "triangles[1]: index 4") != NULL);
    quad[5] = 0xffffffffu;
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID && strstr(err.message, "index 4294967295") != NULL);
    /* A model matrix with no inverse in doubles (a scale of 1e-150: det 1e-450 underflows) is named. */
    s = quad_scene(&object, 8, 8);
    for (int i = 0; i < 3; ++i) object.matrix[5 * i] = 1e-150;
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID &&
          strstr(err.message, "objects[0].matrix: not invertible") != NULL);
    s = quad_scene(&object, 0, 8);
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID);
    CHECK(strstr(err.message, "width") != NULL);
    s = quad_scene(&object, 8, 8);
    s.camera.eye[2] = 0; /* eye = target */
    CHECK(zr_render(&s, &target, NULL, NULL) == ZR_INVALID);
    s = quad_scene(&object, 8, 8);
    s.n_objects = (uint64_t)1 << 30; /* refused before any object past the first is read */
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID && strstr(err.message, "objects: more than 2^30") != NULL);
}

/* A big scene is checked on every worker, object by object or a lone object in chunks;
   the first bad object or value is still the one reported, for any number of threads. */
static void test_a_big_scene_reports_its_first_fault(void) {
    enum { N = 300, P = 200000 }; /* P: 600 000 values, cut into chunks */
    zr_object objects[N], big;
    zr_scene s = quad_scene(&objects[0], 8, 8);
    uint8_t rgb[8 * 8 * 3];
    zr_target target = {rgb, NULL, NULL};
    zr_error err;
    double *many = malloc(3 * 300 * sizeof(double)), *nan_at_120 = malloc(3 * 300 * sizeof(double));
    for (int i = 0; i < 900; ++i) many[i] = nan_at_120[i] = (i % 7) * 0.1;
    nan_at_120[451] = NAN;
    for (int i = 0; i < N; ++i) {
        quad_scene(&objects[i], 8, 8);
        objects[i].positions = many, objects[i].n_positions = 300; /* 90 000 positions in all */
    }
    objects[120].positions = objects[250].positions = nan_at_120;
    s.objects = objects, s.n_objects = N;
    for (int threads = 0; threads <= 3; ++threads) {
        s.threads = threads;
        CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID &&
              strcmp(err.message, "objects[120].positions: values must be finite") == 0);
    }
    double *positions = malloc(3 * (size_t)P * sizeof(double));
    uint32_t *triangles = malloc(3 * (size_t)P * sizeof(uint32_t));
    for (int i = 0; i < 3 * P; ++i) positions[i] = (i % 5) * 0.25, triangles[i] = (uint32_t)(i % P);
    quad_scene(&big, 8, 8);
    big.positions = positions, big.n_positions = P, big.triangles = triangles, big.n_triangles = P;
    triangles[3 * 150000 + 1] = P + 5, triangles[3 * 90000 + 2] = P + 1; /* in two chunks: the first named */
    s.objects = &big, s.n_objects = 1;
    for (int threads = 0; threads <= 3; ++threads) {
        s.threads = threads;
        CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID &&
              strcmp(err.message, "objects[0].triangles[90000]: index 200001 out of range (200000 positions)") == 0);
    }
    positions[3 * P - 1] = INFINITY; /* the last value of the last chunk */
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID &&
          strcmp(err.message, "objects[0].positions: values must be finite") == 0);
    free(many), free(nan_at_120), free(positions), free(triangles);
}

/* Objects with the same arrays have them read once, and only those: the same pointers
   with other counts, or other arrays, are read again; every object's own fields are. */
static void test_shared_arrays_are_read_once_and_only_those(void) {
    zr_object objects[3];
    zr_scene s = quad_scene(&objects[0], 8, 8);
    uint8_t rgb[8 * 8 * 3];
    zr_target target = {rgb, NULL, NULL};
    zr_error err;
    double positions[3 * 5];
    memcpy(positions, quad_positions, sizeof quad_positions);
    positions[12] = NAN; /* a fifth position, past the first four */
    for (int i = 0; i < 3; ++i) quad_scene(&objects[i], 8, 8), objects[i].positions = positions;
    s.objects = objects, s.n_objects = 3;
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_OK);
    objects[2].n_positions = 5; /* the same pointer, one more position: read again */
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID &&
          strcmp(err.message, "objects[2].positions: values must be finite") == 0);
    objects[2].n_positions = 4, objects[1].n_positions = 3; /* quad_triangles names position 3 */
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID &&
          strcmp(err.message, "objects[1].triangles[1]: index 3 out of range (3 positions)") == 0);
    objects[1].n_positions = 4, objects[1].positions = quad_positions; /* 0 and 2 share, 1 between */
    objects[2].matrix[0] = 0;
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID &&
          strstr(err.message, "objects[2].matrix: not invertible") != NULL);
}

/* A workspace lends the same arrays to render after render: a big scene, then a small
 * one, then the big one again give exactly the images they give without it. */
static void test_workspace_reuse_changes_nothing(void) {
    zr_workspace *ws = NULL;
    zr_error err;
    CHECK(zr_workspace_new(1u << 30, NULL, &err) == ZR_INVALID);
    CHECK(zr_workspace_new(1u << 30, &ws, &err) == ZR_OK && ws != NULL);
    const int sides[3] = {64, 9, 64};
    uint8_t *fresh = malloc(64 * 64 * 3), *reused = malloc(64 * 64 * 3);
    for (int i = 0; i < 3; ++i) {
        zr_object object;
        zr_scene s = quad_scene(&object, sides[i], sides[i]);
        s.ambient[0] = 0.1 * (i + 1);
        zr_target a = {fresh, NULL, NULL}, b = {reused, NULL, NULL};
        CHECK(zr_render(&s, &a, NULL, &err) == ZR_OK);
        s.workspace = ws;
        CHECK(zr_render(&s, &b, NULL, &err) == ZR_OK);
        CHECK(memcmp(fresh, reused, (size_t)sides[i] * sides[i] * 3) == 0);
    }
    zr_workspace_free(ws);
    zr_workspace_free(NULL);
    free(fresh);
    free(reused);
}

/* Every SIMD path this CPU has gives the same bits; a path it lacks is an error, not a crash. */
static void test_simd_paths_agree(void) {
    zr_object object;
    zr_scene s = quad_scene(&object, 16, 16);
    zr_light light;
    memset(&light, 0, sizeof light);
    light.type = ZR_POINT;
    light.position[0] = 1, light.position[1] = 2, light.position[2] = 3;
    light.intensity[0] = light.intensity[1] = light.intensity[2] = 0.8;
    s.lights = &light;
    s.n_lights = 1;
    object.material.kd = 0.7, object.material.ks = 0.5, object.material.ns = 12.5;
    float base[16 * 16 * 3], other[16 * 16 * 3];
    uint8_t rgb[16 * 16 * 3];
    zr_stats stats;
    zr_error err;
    zr_target target = {rgb, base, NULL};
    s.simd = ZR_SIMD_BASELINE;
    CHECK(zr_render(&s, &target, &stats, &err) == ZR_OK && stats.simd == ZR_SIMD_BASELINE);
    target.linear = other;
    for (int path = ZR_SIMD_AVX2; path <= ZR_SIMD_AVX512; ++path) {
        s.simd = path;
        int32_t status = zr_render(&s, &target, &stats, &err);
        CHECK(status == ZR_OK || (status == ZR_INVALID && strstr(err.message, "this CPU has no")));
        if (status == ZR_OK) CHECK(stats.simd == (uint64_t)path && memcmp(base, other, sizeof base) == 0);
    }
    s.simd = 7;
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_INVALID && strstr(err.message, "simd") != NULL);
    s.simd = ZR_SIMD_AUTO;
    CHECK(zr_render(&s, &target, &stats, &err) == ZR_OK && stats.simd != ZR_SIMD_AUTO);
}

/* on_rows gets every row once, top to bottom, in runs; a nonzero return stops the render. */
typedef struct {
    int32_t next, calls, stop_after;
} Rows;

static int32_t count_rows(void *user, int32_t begin, int32_t end) {
    Rows *r = user;
    if (begin != r->next || end <= begin) failures++;
    r->next = end;
    return ++r->calls == r->stop_after;
}

static void test_rows_are_given_in_order(void) {
    zr_object object;
    zr_scene s = quad_scene(&object, 40, 37);
    uint8_t *rgb = malloc(40 * 37 * 3);
    Rows rows = {0, 0, 0};
    zr_target target = {rgb, NULL, NULL, count_rows, &rows};
    zr_error err;
    for (int threads = 1; threads <= 3; ++threads) {
        s.threads = threads;
        rows.next = rows.calls = 0;
        CHECK(zr_render(&s, &target, NULL, &err) == ZR_OK && rows.next == 37 && rows.calls >= 1);
    }
    s.threads = 1;
    rows.next = rows.calls = 0, rows.stop_after = 1;
    CHECK(zr_render(&s, &target, NULL, &err) == ZR_CANCELLED && rows.next > 0 && rows.next < 37 && rows.calls == 1);
    free(rgb);
}

static void test_convert_white_to_yiq(void) {
    double white[3] = {1, 1, 1}, yiq[3];
    zr_error err;
    CHECK(zr_convert(ZR_RGB, ZR_YIQ, white, 1, yiq, &err) == ZR_OK);
    CHECK(fabs(yiq[0] - 1) < 1e-12 && fabs(yiq[1]) < 1e-12 && fabs(yiq[2]) < 1e-12);
    CHECK(zr_convert(99, ZR_YIQ, white, 1, yiq, &err) == ZR_INVALID);
}

/* A batch is shared out in pieces among the cores; the first bad row is reported, whichever
   piece a worker took first. */
static void test_the_first_bad_row_of_a_batch_is_reported(void) {
    const uint64_t n = 600000;
    double *rgb = calloc(3 * n, sizeof(double)), *yiq = malloc(3 * n * sizeof(double));
    zr_error err;
    rgb[3 * 590000] = rgb[3 * 200000 + 1] = rgb[3 * 70001 + 2] = NAN;
    CHECK(zr_convert(ZR_RGB, ZR_YIQ, rgb, n, yiq, &err) == ZR_INVALID);
    CHECK(strcmp(err.message, "values[70001]: NaN or infinity") == 0);
    rgb[3 * 70001 + 2] = 0;
    CHECK(zr_convert(ZR_RGB, ZR_YIQ, rgb, n, yiq, &err) == ZR_INVALID);
    CHECK(strcmp(err.message, "values[200000]: NaN or infinity") == 0);
    free(rgb);
    free(yiq);
}

/* A scene text read by the core: its arrays in place where lent, its errors named by path. */
static int32_t no_files(void *user, const char *name, uint64_t max_triangles, zr_mesh_file *mesh, zr_error *err) {
    (void)user, (void)max_triangles, (void)mesh;
    snprintf(err->message, sizeof err->message, "no file %s here", name);
    return ZR_INVALID;
}

static int32_t read_text(const char *text, const zr_buffer *buffers, uint64_t n_buffers, zr_document **doc,
                         zr_error *err) {
    zr_read_input in;
    memset(&in, 0, sizeof in);
    in.text = text;
    in.length = strlen(text);
    in.buffers = buffers;
    in.n_buffers = n_buffers;
    in.read_file = no_files;
    in.limits.max_triangles = 100;
    return zr_read(&in, doc, err);
}

static void test_a_scene_text_is_read(void) {
    const double positions[] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    const zr_buffer buffer = {positions, sizeof positions};
    const char *text = "{\"width\": 8, \"height\": 4, \"meshes\": {\"t\": {\"positions\": "
                       "{\"dtype\": \"float64\", \"shape\": [3, 3], \"buffer\": 0}, \"triangles\": [[0, 1, 2]]}},"
                       " \"objects\": [{\"mesh\": \"t\"}, {\"mesh\": \"t\", \"transform\": {\"translate\": [1, 0, 0]}},"
                       " {\"primitive\": {\"type\": \"cube\"}}], \"lights\": [{\"type\": \"point\", \"position\": [0, 0, 3]}]}";
    zr_document *doc = NULL;
    zr_error err;
    CHECK(read_text(text, &buffer, 1, &doc, &err) == ZR_OK);
    const zr_scene *s = zr_document_scene(doc);
    CHECK(s && s->width == 8 && s->height == 4 && s->n_objects == 3 && s->n_lights == 1);
    CHECK(s->objects[0].positions == positions && s->objects[1].positions == positions); /* lent, not copied */
    CHECK(s->objects[1].matrix[3] == 1 && s->objects[2].convex == 1 && s->objects[2].n_triangles == 12);
    CHECK(zr_document_stats(doc)->meshes_read == 1 && zr_document_stats(doc)->buffers_borrowed == 1);
    uint8_t rgb[8 * 4 * 3];
    zr_target target = {rgb, NULL, NULL, NULL, NULL};
    CHECK(zr_render(s, &target, NULL, &err) == ZR_OK);
    zr_document_free(doc);
    zr_document_free(NULL);

    struct { const char *text; int32_t status; const char *message; } bad[] = {
        {"{\"width\": 0}", ZR_INVALID, "width: must be 1 .. 32768, got 0"},
        {"{\"objects\": [{\"mesh\": \"nope\"}]}", ZR_INVALID, "objects[0].mesh: no mesh named 'nope' in meshes"},
        {"{\"objects\": [{\"mesh\": {\"file\": \"a.obj\"}}]}", ZR_INVALID, "objects[0].mesh.file: no file a.obj here"},
        {"{\"objects\": [{\"primitive\": {\"type\": \"sphere\", \"segments\": 64, \"rings\": 32}}]}", ZR_TOO_LARGE,
         "objects[0].primitive: the scene exceeds the limit of 100 triangles"},
        {"{\"objects\": [{\"mesh\": {\"positions\": {\"dtype\": \"float64\", \"shape\": [3, 3], \"buffer\": 1},"
         " \"triangles\": []}}]}", ZR_INVALID, "objects[0].mesh.positions.buffer: no buffer 1 (the scene was given 1)"},
        {"{\"width\": 4,", ZR_INVALID, "scene: invalid JSON at line 1 column "},
    };
    for (size_t i = 0; i < sizeof bad / sizeof *bad; ++i) {
        doc = NULL;
        CHECK(read_text(bad[i].text, &buffer, 1, &doc, &err) == bad[i].status && doc == NULL);
        CHECK(strncmp(err.message, bad[i].message, strlen(bad[i].message)) == 0);
    }
    CHECK(zr_read(NULL, &doc, &err) == ZR_INVALID);
}

static void test_sphere_counts(void) {
    double p[3] = {1, 8, 4};
    uint64_t np = 0, nt = 0;
    CHECK(zr_primitive_mesh(ZR_SPHERE, p, NULL, NULL, NULL, &np, &nt, NULL) == ZR_OK);
    CHECK(np == 2 + 3 * 8 && nt == 2 * 8 + 2 * 2 * 8);
}

/* The quad seen in perspective, every length times 2^k: the same pixels. The facing
   determinant multiplies three clip coordinates, which at 2^-400 underflows. */
static uint64_t perspective_quad_samples(int k, uint64_t *edge_on) {
    double positions[12];
    for (int i = 0; i < 12; ++i) positions[i] = ldexp(quad_positions[i], k);
    zr_object object;
    zr_scene s = quad_scene(&object, 24, 24);
    object.positions = positions;
    s.camera.projection = ZR_PERSPECTIVE;
    s.camera.fov_y_deg = 60;
    s.camera.eye[2] = ldexp(5, k);
    s.camera.near_plane = ldexp(0.1, k);
    s.camera.far_plane = ldexp(100, k);
    uint8_t rgb[24 * 24 * 3];
    zr_target target = {rgb, NULL, NULL};
    zr_stats stats;
    zr_error err;
    CHECK(zr_render(&s, &target, &stats, &err) == ZR_OK);
    *edge_on = stats.triangles_edge_on;
    return stats.samples_shaded;
}

static void test_tiny_and_huge_worlds_render_alike(void) {
    uint64_t edge_on = 1;
    const uint64_t unit = perspective_quad_samples(0, &edge_on);
    CHECK(unit > 0 && edge_on == 0);
    for (int k = -480; k <= 480; k += 160) {
        CHECK(perspective_quad_samples(k, &edge_on) == unit);
        CHECK(edge_on == 0);
    }
}

int main(void) {
    test_struct_sizes();
    test_quad_covers_every_pixel_once();
    test_bad_input_is_reported_not_fatal();
    test_a_big_scene_reports_its_first_fault();
    test_shared_arrays_are_read_once_and_only_those();
    test_workspace_reuse_changes_nothing();
    test_simd_paths_agree();
    test_rows_are_given_in_order();
    test_a_scene_text_is_read();
    test_convert_white_to_yiq();
    test_the_first_bad_row_of_a_batch_is_reported();
    test_sphere_counts();
    test_tiny_and_huge_worlds_render_alike();
    if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
    else printf("core tests passed\n");
    return failures ? 1 : 0;
}
