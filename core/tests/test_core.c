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
                            sizeof(zr_json_rows), sizeof(zr_json_span), sizeof(zr_json_primitive)};
    for (int i = 0; i < 11; ++i) CHECK(zr_struct_size(i) == sizes[i]);
    CHECK(zr_struct_size(11) == 0);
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

/* Only a "base64" key's long string value without escapes is found, quotes included. */
static void test_base64_strings_are_found(void) {
    const char *text = "{\"a\": \"\\\"base64\\\": \\\"QUJD\\\"\", \"base64\" : \"QUJDRA==\", "
                       "\"base64\": \"QU\\/J\", [\"base64\", \"QUJD\"], \"base64\":\"QQ\"}";
    zr_json_span spans[4];
    uint64_t n = 0;
    zr_error err;
    CHECK(zr_json_find_base64(text, strlen(text), 3, spans, 4, &n, &err) == ZR_OK && n == 1);
    CHECK(n == 1 && strncmp(text + spans[0].begin, "\"QUJDRA==\"", spans[0].end - spans[0].begin) == 0 &&
          spans[0].end - spans[0].begin == 10);
    CHECK(zr_json_find_base64(text, strlen(text), 3, NULL, 0, &n, &err) == ZR_OK && n == 0);
    CHECK(zr_json_find_base64(text, strlen(text), 3, spans, 4, NULL, &err) == ZR_INVALID);
}

/* The top-level "objects" list of primitives is read whole, numbers as Python's json
 * gives them; a list with anything else in it is not read at all. */
static void test_a_list_of_primitives_is_read(void) {
    const char *text = "{\"camera\": {\"objects\": [1]}, \"objects\" : [{\"primitive\": {\"size\": 2, \"type\": \"cube\"}},"
                       " {\"material\": {\"ka\": 0.5, \"color\": [1, 0, 1e-3]}, \"primitive\": {\"type\": \"sphere\","
                       " \"segments\": 9}, \"transform\": {\"scale\": -2, \"rotate_deg\": [0, 90.5, 0]}}], \"width\": 8}";
    const char *list = strstr(text, "[{");
    zr_json_primitive o[3];
    zr_json_span span;
    uint64_t n = 0;
    zr_error err;
    CHECK(zr_json_read_primitives(text, strlen(text), &span, o, 3, &n, &err) == ZR_OK && n == 2);
    CHECK(span.begin == (uint64_t)(list - text) && text[span.end - 1] == ']' && text[span.end] == ',');
    CHECK(o[0].type == ZR_CUBE && o[0].given == 1 && o[0].integers == 1 && o[0].size == 2);
    CHECK(o[1].type == ZR_SPHERE && o[1].given == (1u << 2 | 1u << 7 | 1u << 8 | 1u << 9 | 1u << 10));
    CHECK(o[1].integers == (1u << 2 | 1u << 8) && o[1].segments == 9);
    CHECK(o[1].scale[0] == -2 && o[1].scale[2] == -2 && o[1].rotate_deg[1] == 90.5 && o[1].color[2] == 1e-3);
    CHECK(o[1].ka == 0.5 && o[1].kd == 0 && o[1].size == 0);
    CHECK(zr_json_read_primitives(text, strlen(text), &span, o, 1, &n, &err) == ZR_OK && n == 0 && span.end == 0);
    const char *others[] = {
        "{\"objects\": [{\"primitive\": {\"type\": \"cube\", \"type\": \"cube\"}}]}",
        "{\"objects\": [{\"primitive\": {\"type\": \"cub\\u0065\"}}]}",
        "{\"objects\": [{\"primitive\": {\"type\": \"cube\"}, \"transform\": {\"matrix\": []}}]}",
        "{\"objects\": [{\"primitive\": {\"type\": \"cube\", \"size\": 1e400}}]}",
        "{\"objects\": [{\"primitive\": {\"type\": \"cube\", \"size\": 9223372036854775808}}]}",
        "{\"objects\": [{\"mesh\": {}}]}",
        "{\"objects\": [{\"transform\": {}}]}",
        "{\"objects\": [], \"objects\": []}",
        "[{\"objects\": []}]",
    };
    for (size_t i = 0; i < sizeof others / sizeof *others; ++i) {
        n = 1;
        CHECK(zr_json_read_primitives(others[i], strlen(others[i]), &span, o, 3, &n, &err) == ZR_OK);
        CHECK(n == 0 && span.begin == 0 && span.end == 0);
    }
    CHECK(zr_json_read_primitives(text, strlen(text), NULL, o, 3, &n, &err) == ZR_INVALID);
}

/* Standard base64 of n bytes, for the decoder's round trips. */
static size_t encode_base64(const uint8_t *in, size_t n, char *out) {
    static const char *alphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    size_t o = 0;
    for (size_t i = 0; i < n; i += 3) {
        uint32_t g = (uint32_t)in[i] << 16 | (i + 1 < n ? (uint32_t)in[i + 1] << 8 : 0) | (i + 2 < n ? in[i + 2] : 0);
        out[o++] = alphabet[g >> 18], out[o++] = alphabet[g >> 12 & 63];
        out[o++] = i + 1 < n ? alphabet[g >> 6 & 63] : '=';
        out[o++] = i + 2 < n ? alphabet[g & 63] : '=';
    }
    return o;
}

/* Strings decoded at once give each its bytes, whatever the workers, a long string
 * shared among them included; one that is not canonical is left to the binding. */
static void test_base64_spans_are_decoded(void) {
    enum { LONG = 300001 }; /* > 64 KiB of text: cut into runs */
    const size_t sizes[4] = {LONG, 2, 0, 7};
    uint8_t *bytes = malloc(LONG);
    char *text = malloc(4 * LONG + 64);
    zr_json_span spans[5];
    uint64_t offsets[5], written[5];
    size_t at = 0, capacity = 0;
    for (size_t i = 0; i < LONG; ++i) bytes[i] = (uint8_t)(i * 2654435761u >> 13);
    for (int k = 0; k < 4; ++k) {
        spans[k].begin = at;
        text[at++] = '"';
        at += encode_base64(bytes + k, sizes[k], text + at);
        text[at++] = '"';
        spans[k].end = at;
        text[at++] = ',';
        offsets[k] = capacity;
        capacity += (spans[k].end - spans[k].begin - 2) / 4 * 3 + 5; /* room between them */
    }
    memcpy(text + at, "\"QUJ*\"", 6); /* not base64 */
    spans[4].begin = at, spans[4].end = at + 6, offsets[4] = capacity;
    at += 6, capacity += 3;
    uint8_t *out = malloc(capacity);
    for (int threads = 0; threads <= 3; ++threads) {
        memset(out, 0xAB, capacity);
        zr_error err;
        CHECK(zr_base64_decode_spans(text, at, spans, 5, out, capacity, offsets, written, threads, &err) == ZR_OK);
        for (int k = 0; k < 4; ++k)
            CHECK(written[k] == sizes[k] && memcmp(out + offsets[k], bytes + k, sizes[k]) == 0 &&
                  out[offsets[k] + sizes[k]] == 0xAB);
        CHECK(written[4] == UINT64_MAX);
    }
    zr_error err;
    uint64_t late[2] = {offsets[1], offsets[0]}; /* the second overlaps the first */
    CHECK(zr_base64_decode_spans(text, at, spans, 2, out, capacity, late, written, 1, &err) == ZR_INVALID);
    CHECK(zr_base64_decode_spans(text, at, spans, 1, out, offsets[1] - 6, offsets, written, 1, &err) == ZR_INVALID);
    CHECK(zr_base64_decode_spans(text, spans[0].end - 1, spans, 1, out, capacity, offsets, written, 1, &err) ==
          ZR_INVALID);
    CHECK(zr_base64_decode_spans(text, at, spans, 5, out, capacity, offsets, written, -1, &err) == ZR_INVALID);
    free(bytes), free(text), free(out);
}

/* Wherever the workers' parts begin (inside a string that looks like rows, inside an
 * array, between them), they find what one worker finds, with the same values. */
static void test_rows_are_found_alike_by_any_workers(void) {
    char text[4096];
    size_t at = 0;
    at += (size_t)sprintf(text + at, "{\"s\": \"[[1, 2, 3], [4, 5, 6]] \\\" [[7, 8, 9]]\", \"a\": [");
    for (int i = 0; i < 60; ++i) at += (size_t)sprintf(text + at, "%s[%d, %d.5, -%d]", i ? ", " : "", i, i, i);
    at += (size_t)sprintf(text + at, "], \"t\": \"x\", \"b\": [[[1, 2, 3], [1, 2, 3]], [[4, 5, 6]]], \"c\": [[1, 2], [3, 4, 5]]}");
    uint64_t one[8][5], values_one[2048], values[2048];
    zr_json_rows arrays[8];
    uint64_t n_one = 0, n = 0;
    zr_error err;
    CHECK(zr_json_find_rows(text, at, 1, arrays, 8, &n_one, values_one, 2048, 1, &err) == ZR_OK && n_one == 3);
    for (uint64_t i = 0; i < n_one; ++i)
        one[i][0] = arrays[i].begin, one[i][1] = arrays[i].end, one[i][2] = arrays[i].rows, one[i][3] = arrays[i].first,
        one[i][4] = (uint64_t)arrays[i].integers;
    CHECK(n_one == 3 && arrays[0].rows == 60 && !arrays[0].integers && arrays[1].rows == 2 && arrays[2].rows == 1);
    CHECK(zr_json_find_rows(text, at, 1, arrays, 8, &n, values, 2048, -1, &err) == ZR_INVALID);
    CHECK(zr_json_find_rows(text, at, 1, arrays, 8, &n, values, 2048, 257, &err) == ZR_INVALID);
    for (int threads = 2; threads <= 256; threads += threads < 64 ? 1 : 64) {
        CHECK(zr_json_find_rows(text, at, 1, arrays, 8, &n, values, 2048, threads, &err) == ZR_OK && n == n_one);
        for (uint64_t i = 0; i < n && i < n_one; ++i)
            CHECK(arrays[i].begin == one[i][0] && arrays[i].end == one[i][1] && arrays[i].rows == one[i][2] &&
                  (uint64_t)arrays[i].integers == one[i][4] && arrays[i].first <= arrays[i].begin / 2 &&
                  memcmp(values + arrays[i].first, values_one + one[i][3], 24 * one[i][2]) == 0);
    }
}

/* An array written again byte for byte (a mesh for each of its instances) has the
 * first one's slots; one that differs in a single character has its own. So for strings. */
static void test_repeated_rows_have_the_first_ones_slots(void) {
    static char rows[3][4096], text[16384], strings[8192];
    static uint64_t values[8192];
    for (int k = 0; k < 3; ++k) {
        size_t at = 0;
        for (int i = 0; i < 100; ++i) /* over 1 KiB: looked for again */
            at += (size_t)sprintf(rows[k] + at, "%s[%d, %d.5, -%d]", i ? ", " : "[", i + (k == 1 ? 100 : 0), i, i);
        sprintf(rows[k] + at, "]");
    }
    rows[2][strlen(rows[2]) - 3] = '8'; /* the last row's -99 is -98 */
    const size_t length = (size_t)sprintf(text, "{\"a\": %s, \"b\": %s, \"c\": %s, \"d\": %s}", rows[0], rows[1],
                                          rows[0], rows[2]);
    zr_json_rows arrays[8];
    uint64_t n = 0;
    zr_error err;
    CHECK(zr_json_find_rows(text, length, 1, arrays, 8, &n, values, 8192, 1, &err) == ZR_OK && n == 4);
    CHECK(arrays[2].first == arrays[0].first && arrays[2].rows == 100 && arrays[2].end - arrays[2].begin == strlen(rows[0]));
    CHECK(arrays[1].first != arrays[0].first && arrays[3].first != arrays[0].first);
    double last[2];
    memcpy(&last[0], &values[arrays[0].first + 299], 8), memcpy(&last[1], &values[arrays[3].first + 299], 8);
    CHECK(last[0] == -99 && last[1] == -98);

    /* "AAA...", "BBB...", "AAA...", "AAA...B" of 1200 characters, then "QUJD" twice */
    const char fill[4] = {'A', 'B', 'A', 'A'};
    zr_json_span spans[6];
    size_t at = 0;
    for (int k = 0; k < 4; ++k) {
        spans[k].begin = at;
        strings[at++] = '"';
        memset(strings + at, fill[k], 1200), at += 1200;
        if (k == 3) strings[at - 1] = 'B';
        strings[at++] = '"', spans[k].end = at, strings[at++] = ' ';
    }
    for (int k = 4; k < 6; ++k) spans[k].begin = at, at += (size_t)sprintf(strings + at, "\"QUJD\""), spans[k].end = at;
    uint64_t first[6];
    CHECK(zr_json_first_alike(strings, at, spans, 6, first, &err) == ZR_OK);
    CHECK(first[0] == 0 && first[1] == 1 && first[2] == 0 && first[3] == 3);
    CHECK(first[4] == 4 && first[5] == 5); /* under 1 KiB: never compared */
    spans[5].end = at + 1;
    CHECK(zr_json_first_alike(strings, at, spans, 6, first, &err) == ZR_INVALID);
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
    test_base64_strings_are_found();
    test_a_list_of_primitives_is_read();
    test_base64_spans_are_decoded();
    test_rows_are_found_alike_by_any_workers();
    test_repeated_rows_have_the_first_ones_slots();
    test_convert_white_to_yiq();
    test_the_first_bad_row_of_a_batch_is_reported();
    test_sphere_counts();
    test_tiny_and_huge_worlds_render_alike();
    if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
    else printf("core tests passed\n");
    return failures ? 1 : 0;
}
