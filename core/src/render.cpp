// zr_render: checks the scene, then runs the stages in the lecture's order:
// transform, back-face detection and clipping, z-buffer rasterization, shading.
#include "checks.hpp"
#include "parallel.hpp"
#include "pipeline.hpp"
#include "status.hpp"
#include "workspace.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <mutex>
#include <string>
#include <utility>

namespace zr {

namespace {

// A render's use of its workspace: the arrays move into the frame, and back when the
// render ends, however it ends.
class Lease {
  public:
    Lease(zr_workspace *ws, Arrays &frame) : ws_(ws), frame_(frame) {
        if (!ws_) return;
        if (ws_->busy.exchange(true)) {
            ws_ = nullptr;
            throw Invalid("workspace: in use by another render");
        }
        std::swap(ws_->arrays, frame_);
    }
    ~Lease() {
        if (!ws_) return;
        Arrays kept;
        std::swap(kept, frame_);
        if (kept.bytes([](const auto &v) { return v.capacity(); }) <= ws_->max_bytes) {
            kept.clear();
            std::swap(ws_->arrays, kept);
        }
        ws_->busy = false;
    }
    Lease(const Lease &) = delete;
    Lease &operator=(const Lease &) = delete;

  private:
    zr_workspace *ws_;
    Arrays &frame_;
};

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point &start) {
    Clock::time_point now = Clock::now();
    double s = std::chrono::duration<double>(now - start).count();
    start = now;
    return s;
}

void require(bool ok, const std::string &message) {
    if (!ok) throw Invalid(message);
}

void check_camera(const zr_camera &c) {
    require(c.projection == ZR_PERSPECTIVE || c.projection == ZR_ORTHOGRAPHIC,
            "camera.projection: unknown value " + std::to_string(c.projection));
    require(finite(c.eye, 3) && finite(c.target, 3) && finite(c.up, 3),
            "camera: eye, target and up must be finite");
    require(std::isfinite(c.near_plane) && std::isfinite(c.far_plane) && c.near_plane > 0 &&
                c.far_plane > c.near_plane,
            "camera: need 0 < near < far");
    if (c.projection == ZR_PERSPECTIVE)
        require(c.fov_y_deg > 0 && c.fov_y_deg < 180, "camera.fov_y_deg: need 0 < fov < 180");
    else
        require(c.ortho_height > 0 && std::isfinite(c.ortho_height),
                "camera.ortho_height: must be > 0");
}

void check_light(const zr_light &l, uint64_t i) {
    std::string at = "lights[" + std::to_string(i) + "]";
    require(l.type == ZR_POINT || l.type == ZR_DIRECTIONAL || l.type == ZR_AREA,
            at + ".type: unknown value " + std::to_string(l.type));
    require(finite(l.position, 3) && finite(l.direction, 3) && finite(l.u, 3) &&
                finite(l.v, 3) && finite(l.intensity, 3),
            at + ": values must be finite");
    if (l.type == ZR_DIRECTIONAL)
        require(l.direction[0] != 0 || l.direction[1] != 0 || l.direction[2] != 0,
                at + ".direction: must not be zero");
    if (l.type == ZR_AREA)
        require(l.samples[0] >= 1 && l.samples[1] >= 1 && l.samples[0] <= 1024 &&
                    l.samples[1] <= 1024,
                at + ".samples: each must be 1 .. 1024");
}

// check(begin, end) over [0, n) in chunks on `workers`: true if it holds for every chunk.
template <class Check>
bool every_chunk(int workers, size_t n, Check check) {
    std::atomic<bool> ok{true};
    parallel_for(workers, n, size_t(1) << 18, [&](size_t begin, size_t end) {
        if (!check(begin, end)) ok = false;
    });
    return ok;
}

// The checks of object i, whose messages start with its path, written only for the check
// that fails (written for every check, they cost more than the checks).
struct ObjectChecks {
    uint64_t i;
    std::string at() const { return "objects[" + std::to_string(i) + "]"; }
    void operator()(bool ok, const char *message) const {
        if (!ok) throw Invalid(at() + message);
    }
};

// The finite values and the indices in range of an object's arrays.
void check_arrays(const zr_object &o, const ObjectChecks &require_of, int workers) {
    auto finite_values = [&](const double *v) {
        return every_chunk(workers, 3 * o.n_positions, [&](size_t b, size_t e) { return finite(v + b, e - b); });
    };
    require_of(finite_values(o.positions), ".positions: values must be finite");
    require_of(!o.normals || finite_values(o.normals), ".normals: values must be finite");
    if (!every_chunk(workers, 3 * o.n_triangles,
                     [&](size_t b, size_t e) { return all_below(o.triangles + b, e - b, o.n_positions); }))
        for (uint64_t t = 0;; ++t)  // the first one out of range, for the message
            if (o.triangles[t] >= o.n_positions)
                throw Invalid(require_of.at() + ".triangles[" + std::to_string(t / 3) + "]: index " +
                              std::to_string(o.triangles[t]) + " out of range (" +
                              std::to_string(o.n_positions) + " positions)");
}

// The arrays an object points into. Objects that share them, as a scene's spheres share
// one mesh, have them read once: the same arrays get the same verdict.
struct ObjectArrays {
    const double *positions, *normals;
    const uint32_t *triangles;
    uint64_t n_positions, n_triangles;

    bool operator==(const ObjectArrays &b) const {
        return positions == b.positions && normals == b.normals && triangles == b.triangles &&
               n_positions == b.n_positions && n_triangles == b.n_triangles;
    }
};

// Per object, the first object found with the same arrays, or itself. Earlier ones are
// looked up in a small table by address: a scene of a million distinct objects costs one
// short pass, and one that alternates a few shared meshes finds each again.
std::vector<uint32_t> first_alike(const zr_scene &s) {
    constexpr size_t kSlots = 64;
    struct Seen {
        bool used = false;
        ObjectArrays arrays;
        uint32_t object;
    } seen[kSlots];
    std::vector<uint32_t> first(s.n_objects);
    for (uint64_t i = 0; i < s.n_objects; ++i) {
        const zr_object &o = s.objects[i];
        const ObjectArrays a{o.positions, o.normals, o.triangles, o.n_positions, o.n_triangles};
        Seen &slot = seen[(uintptr_t(o.positions) >> 4) % kSlots];
        if (slot.used && slot.arrays == a) {
            first[i] = slot.object;
            continue;
        }
        first[i] = uint32_t(i), slot = {true, a, uint32_t(i)};
    }
    return first;
}

// workers: for the arrays of a lone big object (a scene of many is checked object by object);
// arrays: whether to read its arrays, false where an earlier object had the same ones read.
void check_object(const zr_object &o, uint64_t i, int workers, bool arrays) {
    const ObjectChecks require_of{i};
    require_of(o.n_positions == 0 || o.positions, ".positions: NULL");
    require_of(o.n_triangles == 0 || o.triangles, ".triangles: NULL");
    require_of(o.n_positions < (uint64_t(1) << 31), ".positions: too many");
    if (arrays) check_arrays(o, require_of, workers);
    require_of(finite(o.matrix, 16), ".matrix: values must be finite");
    require_of(o.matrix[12] == 0 && o.matrix[13] == 0 && o.matrix[14] == 0 && o.matrix[15] == 1,
               ".matrix: last row must be [0, 0, 0, 1] (affine)");
    const double det = glm::determinant(dmat3(model_matrix(o.matrix)));
    require_of(det != 0 && std::isfinite(det), ".matrix: not invertible in doubles (normals need its inverse)");
    const zr_material &m = o.material;
    require_of(finite(m.color, 3) && std::isfinite(m.ka) && std::isfinite(m.kd) && std::isfinite(m.ks) &&
                   std::isfinite(m.ns),
               ".material: values must be finite");
    require_of(m.color[0] >= 0 && m.color[1] >= 0 && m.color[2] >= 0 && m.ka >= 0 && m.kd >= 0 && m.ks >= 0 &&
                   m.ns >= 0,
               ".material: values must be >= 0");
}

// zr_target.on_rows: bands end out of order, and the rows given are those of the first
// bands that have all ended. The worker that finds rows to give keeps giving while more
// bands end, so one worker encodes while the others render, and none waits on a lock.
class FinalRows {
  public:
    FinalRows(const Frame &f, const zr_target &target, int bands)
        : target_(target), band_rows_(f.band_rows), height_(f.height), ended_(target.on_rows ? bands : 0) {}

    void band_ended(int i) {
        if (!target_.on_rows) return;
        std::unique_lock<std::mutex> lock(mutex_);
        ended_[size_t(i)] = true;
        if (giving_ || stopped_) return;  // the worker giving rows gives this band's too when it returns
        giving_ = true;
        for (;;) {
            while (prefix_ < ended_.size() && ended_[prefix_]) ++prefix_;
            const int32_t begin = given_, end = int32_t(std::min<size_t>(prefix_ * size_t(band_rows_), size_t(height_)));
            if (end == begin) break;
            given_ = end;
            lock.unlock();
            Clock::time_point start = Clock::now();
            const bool stop = target_.on_rows(target_.user, begin, end) != 0;
            lock.lock();
            seconds_ += std::chrono::duration<double>(Clock::now() - start).count();
            if (stop) {
                stopped_ = true;
                throw Cancelled();
            }
        }
        giving_ = false;
    }

    double seconds() const { return seconds_; }  // in on_rows, once the workers have ended

  private:
    const zr_target &target_;
    int band_rows_, height_;
    std::vector<bool> ended_;
    size_t prefix_ = 0;
    int32_t given_ = 0;
    double seconds_ = 0;
    bool giving_ = false, stopped_ = false;
    std::mutex mutex_;
};

// Every worker's buffers are sized for a full band before any is taken, so what they hold
// (stats.memory_bands) does not depend on which worker took which band.
void reserve_band_buffers(const Frame &f, Band &b, bool keep_depth) {
    const size_t samples = size_t(f.band_rows) * size_t(f.n) * size_t(f.sw);
    if (f.depth_test || keep_depth) b.depth.reserve(samples);
    b.owner.reserve(samples);
    if (f.n != 1) b.pixel_sum.reserve(size_t(f.band_rows) * size_t(f.width));
    b.row_color.reserve(size_t(f.sw));
}

// Rasterize, shade and resolve every band; workers take the next band until none is left.
void run_bands(Frame &f, const zr_target &target) {
    const int bands = int(f.bin_start.size()) - 1;
    const int workers = std::max(1, std::min(f.threads, bands));
    std::vector<Band> band(static_cast<size_t>(workers));  // one set of buffers per worker, reused
    if (f.bin_start.back() > f.bin_start.front())  // some band has a triangle to draw
        for (Band &b : band) reserve_band_buffers(f, b, target.depth != nullptr);
    std::atomic<int> next{0};
    FinalRows final_rows(f, target, bands);
    auto work = [&](Band &b) {
        try {
            for (int i = next++; i < bands; i = next++) {
                check_cancel(f.scene);
                b.row0 = i * f.band_rows;
                b.rows = std::min(f.band_rows, f.height - b.row0);
                Clock::time_point t0 = Clock::now();
                if (f.bin_start[size_t(i)] == f.bin_start[size_t(i) + 1]) {
                    clear_band(f, b, target);
                    b.cleared++;
                    b.seconds_resolve += std::chrono::duration<double>(Clock::now() - t0).count();
                } else {
                    raster_band(f, b, target.depth != nullptr);
                    Clock::time_point t1 = Clock::now();
                    shade_band(f, b, target);
                    Clock::time_point t2 = Clock::now();
                    resolve_band(f, b, target);
                    b.seconds_raster += std::chrono::duration<double>(t1 - t0).count();
                    b.seconds_shade += std::chrono::duration<double>(t2 - t1).count();
                    b.seconds_resolve += std::chrono::duration<double>(Clock::now() - t2).count();
                }
                final_rows.band_ended(i);
            }
        } catch (...) {
            next = bands;  // the others stop at their next band
            throw;
        }
    };
    Clock::time_point start = Clock::now();
    parallel_for(workers, size_t(workers), 1, [&](size_t begin, size_t end) {
        for (size_t w = begin; w < end; ++w) work(band[w]);
    });
    double wall = std::chrono::duration<double>(Clock::now() - start).count(), busy = 0;
    for (const Band &b : band) {
        f.stats.fragments_tested += b.fragments_tested;
        f.stats.fragments_passed += b.fragments_passed;
        f.stats.samples_shaded += b.samples_shaded;
        f.stats.lighting_evaluations += b.lighting.evaluations;
        f.stats.specular_evaluations += b.lighting.specular;
        f.stats.bands_cleared += b.cleared;
        busy += b.seconds_raster + b.seconds_shade + b.seconds_resolve;
    }
    for (const Band &b : band)
        f.stats.memory_bands += b.depth.capacity() * sizeof(double) + b.owner.capacity() * sizeof(uint32_t) +
                                (b.pixel_sum.capacity() + b.row_color.capacity()) * sizeof(dvec3);
    busy += final_rows.seconds();
    double scale = busy > 0 ? wall / busy : 0;
    for (const Band &b : band) {
        f.stats.seconds_raster += b.seconds_raster * scale;
        f.stats.seconds_shade += b.seconds_shade * scale;
        f.stats.seconds_resolve += b.seconds_resolve * scale;
    }
    f.stats.seconds_on_rows = final_rows.seconds() * scale;
}

// The lighting's instruction set: the one asked for, if this CPU has it.
int simd_path(int32_t wanted) {
#if defined(__x86_64__)
    const bool avx512 = __builtin_cpu_supports("avx512f"), avx2 = __builtin_cpu_supports("avx2");
#else
    const bool avx512 = false, avx2 = false;
#endif
    if (wanted == ZR_SIMD_AUTO) return avx512 ? ZR_SIMD_AVX512 : avx2 ? ZR_SIMD_AVX2 : ZR_SIMD_BASELINE;
    require(wanted != ZR_SIMD_AVX2 || avx2, "simd: this CPU has no AVX2");
    require(wanted != ZR_SIMD_AVX512 || avx512, "simd: this CPU has no AVX-512F");
    return wanted;
}

}  // namespace

std::vector<uint32_t> check_scene(const zr_scene &s) {
    require(s.width >= 1 && s.width <= ZR_MAX_IMAGE_SIDE && s.height >= 1 &&
                s.height <= ZR_MAX_IMAGE_SIDE,
            "width, height: must be 1 .. " + std::to_string(ZR_MAX_IMAGE_SIDE));
    require(s.samples == 1 || s.samples == 4 || s.samples == 16, "render.samples: must be 1, 4 or 16");
    require(s.cull >= ZR_CULL_BACK && s.cull <= ZR_CULL_NONE, "render.cull: unknown value");
    require(s.shading >= ZR_SHADE_PHONG && s.shading <= ZR_SHADE_FLAT, "render.shading: unknown value");
    require(s.specular == ZR_SPEC_BLINN || s.specular == ZR_SPEC_PHONG, "render.specular: unknown value");
    require(s.encoding == ZR_ENCODE_LINEAR || s.encoding == ZR_ENCODE_SRGB, "render.encoding: unknown value");
    require(s.depth_mode == ZR_DEPTH_PLANE || s.depth_mode == ZR_DEPTH_INCREMENTAL,
            "render.depth: unknown value");
    require(finite(s.background, 3) && finite(s.ambient, 3), "background, ambient: must be finite");
    require(s.threads >= 0 && s.threads <= 256, "threads: must be 0 (one per core) .. 256");
    require(s.debug_faces == 0 || s.debug_faces == 1, "debug_faces: must be 0 or 1");
    require(s.simd >= ZR_SIMD_AUTO && s.simd <= ZR_SIMD_AVX512, "simd: unknown value " + std::to_string(s.simd));
    check_camera(s.camera);
    require(s.n_lights == 0 || s.lights, "lights: NULL");
    require(s.n_objects == 0 || s.objects, "objects: NULL");
    require(s.n_objects < (uint64_t(1) << 30), "objects: more than 2^30");
    for (uint64_t i = 0; i < s.n_lights; ++i) check_light(s.lights[i], i);
    // A big scene's objects on every worker: a look at each, and a pass over each set of
    // arrays once (200 spheres of one mesh are no work for a second thread). The first bad
    // object is the one reported (parallel_for rethrows the first failing piece's).
    std::vector<uint32_t> alike = first_alike(s);
    uint64_t positions = 0, triangles = 0, work = s.n_objects;
    for (uint64_t i = 0; i < s.n_objects; ++i) {
        const zr_object &o = s.objects[i];
        positions += o.n_positions;
        triangles += o.n_triangles;
        if (alike[i] == i) work += o.n_positions + o.n_triangles;
    }
    const int workers = worth_threads(s.threads, work);
    parallel_for(workers, s.n_objects, 1, [&](size_t begin, size_t end) {
        for (size_t i = begin; i < end; ++i)
            check_object(s.objects[i], i, s.n_objects == 1 ? workers : 1, alike[i] == i);
    });
    require(positions < (uint64_t(1) << 31), "objects: more than 2^31 positions in all");
    require(triangles < (uint64_t(1) << 31), "objects: more than 2^31 triangles in all");
    return alike;
}

}  // namespace zr

extern "C" int32_t zr_render(const zr_scene *scene, const zr_target *target, zr_stats *stats,
                             zr_error *err) {
    return zr::guarded(err, [&] {
        if (!scene) throw zr::Invalid("scene: NULL");
        if (!target || !target->rgb8) throw zr::Invalid("target.rgb8: NULL");
        std::vector<uint32_t> alike = zr::check_scene(*scene);
        zr::Clock::time_point clock = zr::Clock::now();
        zr::Frame f(*scene);
        f.alike = std::move(alike);
        zr::Lease lease(scene->workspace, f);
        f.width = scene->width;
        f.height = scene->height;
        f.n = scene->samples == 16 ? 4 : scene->samples == 4 ? 2 : 1;
        f.n_shift = f.n == 4 ? 2 : f.n - 1;
        f.subpixel_bits = zr::subpixel_bits_for(f.width, f.height);
        f.subpixel = int64_t(1) << f.subpixel_bits;
        f.step = f.subpixel >> f.n_shift;
        f.sw = f.width * f.n;
        f.sh = f.height * f.n;
        f.guard = zr::guard_for(f.subpixel_bits, f.width, f.height);
        f.band_rows = zr::kBandRows;
        f.band_shift = zr::kBandRowsLog2 + f.n_shift;
        f.bin_start.assign(size_t((f.height + f.band_rows - 1) / f.band_rows) + 1, 0);
        f.depth_test = !(scene->n_objects == 1 && scene->objects[0].convex && scene->cull != ZR_CULL_NONE &&
                         !scene->debug_faces);
        f.threads = zr::worker_count(scene->threads);
        f.simd = zr::simd_path(scene->simd);
        f.stats.simd = uint64_t(f.simd);
        f.camera = zr::make_camera(scene->camera, f.width, f.height);
        f.lights = zr::expand_lights(*scene);
        f.ambient = zr::dvec3(scene->ambient[0], scene->ambient[1], scene->ambient[2]);
        f.background = zr::dvec3(scene->background[0], scene->background[1], scene->background[2]);
        f.stats.lights_expanded = f.lights.size();

        zr::transform_objects(f);
        f.stats.seconds_setup = zr::seconds_since(clock);
        zr::cull_and_clip(f);
        f.stats.seconds_cull_clip = zr::seconds_since(clock);
        f.stats.lighting_evaluations = f.lighting.evaluations;
        f.stats.specular_evaluations = f.lighting.specular;
        f.stats.memory_geometry = f.bytes([](const auto &v) { return v.size(); }) + f.bin_start.size() * sizeof(uint64_t);
        zr::run_bands(f, *target);
        f.stats.depth_buffer = f.depth_test && f.stats.bands_cleared + 1 < f.bin_start.size() ? 1 : 0;
        f.stats.sample_buffer = f.n > 1 && f.stats.bands_cleared + 1 < f.bin_start.size() ? 1 : 0;
        if (stats) *stats = f.stats;
    });
}

extern "C" int32_t zr_workspace_new(uint64_t max_bytes, zr_workspace **out, zr_error *err) {
    return zr::guarded(err, [&] {
        if (!out) throw zr::Invalid("out: NULL");
        *out = new zr_workspace;
        (*out)->max_bytes = max_bytes;
    });
}

extern "C" void zr_workspace_free(zr_workspace *workspace) { delete workspace; }

extern "C" const char *zr_version(void) { return ZR_CORE_VERSION; }

extern "C" uint64_t zr_struct_size(int32_t index) {
    switch (index) {
        case 0: return sizeof(zr_error);
        case 1: return sizeof(zr_camera);
        case 2: return sizeof(zr_light);
        case 3: return sizeof(zr_material);
        case 4: return sizeof(zr_object);
        case 5: return sizeof(zr_scene);
        case 6: return sizeof(zr_stats);
        case 7: return sizeof(zr_target);
        case 8: return sizeof(zr_buffer);
        case 9: return sizeof(zr_mesh_file);
        case 10: return sizeof(zr_limits);
        case 11: return sizeof(zr_read_input);
        case 12: return sizeof(zr_read_stats);
        default: return 0;
    }
}
