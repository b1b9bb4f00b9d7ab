// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/shear_warp.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <string>
#include <type_traits>

#include "shearcast/error.hpp"
#include "shearcast/parallel.hpp"
#include "shearcast/shading.hpp"


namespace shearcast {

namespace {

constexpr int kAlphaTable = 4096;  // opacity-correction table segments
constexpr float kAlphaScale = static_cast<float>(kAlphaTable) / 65535.0f;
constexpr int kBand = 8;           // intermediate scanlines per work item
constexpr int kMaxIntermediate = 16384;
constexpr double kEdge = 1e-6;     // tolerance at the volume's faces (voxel units)

double now_ms() {
    using clock = std::chrono::steady_clock;
    return std::chrono::duration<double, std::milli>(clock::now().time_since_epoch()).count();
}

Vec3 column(const Mat3& m, int c) { return {m.m[0][c], m.m[1][c], m.m[2][c]}; }

bool same_lighting(const Lighting& a, const Lighting& b) {
    auto eq = [](const Vec3& x, const Vec3& y) { return x.x == y.x && x.y == y.y && x.z == y.z; };
    return a.enabled == b.enabled && a.ambient == b.ambient && a.diffuse == b.diffuse &&
           a.specular == b.specular && a.shininess == b.shininess && eq(a.to_light, b.to_light) &&
           eq(a.to_viewer, b.to_viewer);
}

// Crop box and clip planes as per-scanline u intervals (index space, inclusive centres).
struct Clip {
    bool active = false;
    double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};  // per index axis
    double crop_lo[3] = {0, 0, 0}, crop_hi[3] = {0, 0, 0};  // the crop box as given
    std::vector<ClipPlane> planes;

    Clip(const RenderParams& p, const VolumeGrid& g) {
        const int dims[3] = {g.nx, g.ny, g.nz};
        for (int a = 0; a < 3; ++a) {
            crop_lo[a] = p.crop[2 * a];
            crop_hi[a] = p.crop[2 * a + 1];
            lo[a] = std::max(0.0, std::ceil(p.crop[2 * a] - kEdge));
            hi[a] = std::min(dims[a] - 1.0, std::floor(p.crop[2 * a + 1] + kEdge));
            if (lo[a] > 0.0 || hi[a] < dims[a] - 1.0) active = true;
        }
        planes = p.clip_planes;
        if (!planes.empty()) active = true;
    }

    // Kept voxels [ul, uh] of the scanline (v, w) of frame f; false when none.
    bool row(const AxisFrame& f, int v, int w, int& ul, int& uh) const {
        const int au = f.axes[0], av = f.axes[1], aw = f.axes[2];
        if (v < lo[av] || v > hi[av] || w < lo[aw] || w > hi[aw]) return false;
        double l = lo[au], h = hi[au];
        for (const ClipPlane& p : planes) {
            const double coef[3] = {p.a, p.b, p.c};
            const double cu = coef[au];
            const double rest = coef[av] * v + coef[aw] * w + p.d;  // kept: cu u + rest >= 0
            if (cu > 0.0) {
                l = std::max(l, std::ceil(-rest / cu - kEdge));
            } else if (cu < 0.0) {
                h = std::min(h, std::floor(rest / -cu + kEdge));
            } else if (rest < 0.0) {
                return false;
            }
        }
        if (l > h) return false;
        ul = static_cast<int>(l);
        uh = static_cast<int>(h);
        return true;
    }

    // Post-classification samples anywhere between voxels: is the point (u, v, w) of frame f
    // (permuted index space) inside the crop box and on the kept side of every plane?
    bool keeps(const AxisFrame& f, double u, double v, double w) const {
        double p[3];
        p[f.axes[0]] = u;
        p[f.axes[1]] = v;
        p[f.axes[2]] = w;
        for (int a = 0; a < 3; ++a) {
            if (p[a] < crop_lo[a] - kEdge || p[a] > crop_hi[a] + kEdge) return false;
        }
        for (const ClipPlane& c : planes) {
            if (c.a * p[0] + c.b * p[1] + c.c * p[2] + c.d < 0.0) return false;
        }
        return true;
    }
};

// Opaque-pixel links of one intermediate scanline (Lacroute & Levoy 1994 §4.2): next[x] == x
// for a pixel still accumulating; an opaque pixel points further right, and find() compresses
// the path (path halving) so runs of opaque pixels are crossed in amortized O(1).
inline int find_live(int* next, int x) {
    while (next[x] != x) {
        next[x] = next[next[x]];
        x = next[x];
    }
    return x;
}

// A run of stored voxels [u0, u1) of one voxel scanline and the intermediate pixels
// [x0, x1) whose footprints touch it.
struct Span {
    int x0, x1, u0, u1;
};

// A classified voxel after per-frame opacity correction and shading: premultiplied
// (r, g, b, a) as one 4-float vector (GCC/Clang vector extension: one SSE register on x86-64,
// plain scalar code elsewhere), so the bilinear combination and "over" are 4-wide.
typedef float Shaded __attribute__((vector_size(16)));

// Per-worker scratch, kept across frames (resized only when the volume's axis changes).
template <typename Row>
struct Scratch {
    // The voxel scanlines, dense (index u + 1): two of one slice (pre-classification), or two
    // of each of the two slices around a sample plane (post-classification).
    std::vector<Row> row[4];
    std::vector<Span> spans[2];
    std::vector<Span> merged;
};

}  // namespace

// ---------------------------------------------------------------------------------------
// Factorization

void ShearWarpFactorization::slice_map(double w, double& a_u, double& a_v, double& b,
                                       double& c) const {
    if (projection == Projection::parallel) {
        a_u = 1.0 / supersample_u;
        a_v = 1.0 / supersample_v;
        b = x_min + (w - w_ref) * shear_u;
        c = y_min + (w - w_ref) * shear_v;
    } else {
        const double inv_s = (w - eye.z) / (w_ref - eye.z);  // 1 / s(w)
        a_u = inv_s / supersample_u;
        a_v = inv_s / supersample_v;
        b = eye.x + (x_min - eye.x) * inv_s;
        c = eye.y + (y_min - eye.y) * inv_s;
    }
}

double ShearWarpFactorization::slice_distance(double u, double v, int w) const {
    if (projection == Projection::parallel) return sample_distance;
    // The ray from the eye through (u, v, w), per unit of w: its length in mm.
    const double dw = w - eye.z;
    const Vec3 d = (u - eye.x) * step_u + (v - eye.y) * step_v + dw * step_w;
    return length(d) / std::fabs(dw);
}

ShearWarpFactorization factor_view(const VolumeGrid& grid, const ViewSpec& view,
                                   double supersample_u, double supersample_v) {
    grid.validate();
    view.validate();
    for (double ss : {supersample_u, supersample_v}) {
        if (!(ss >= 0.25 && ss <= 16.0)) {
            throw ParameterError("supersample must be in [0.25, 16], got " + std::to_string(ss));
        }
    }
    const Mat3& lin = view.index_to_eye.linear;
    const Vec3 off = view.index_to_eye.offset;
    const Mat3 inv = lin.inverse();
    const int dims[3] = {grid.nx, grid.ny, grid.nz};

    ShearWarpFactorization f;
    f.projection = view.projection;
    f.supersample_u = supersample_u;
    f.supersample_v = supersample_v;

    // Principal axis: the index axis most parallel to the rays (the central ray for
    // perspective, among the axes whose slab of slices does not contain the eye).
    Vec3 dir, eye_idx;
    int axis = -1;
    if (view.projection == Projection::parallel) {
        dir = inv * Vec3{0.0, 0.0, 1.0};
        axis = 0;
        for (int a = 1; a < 3; ++a) {
            if (std::fabs(dir[a]) > std::fabs(dir[axis])) axis = a;
        }
    } else {
        eye_idx = inv * (-1.0 * off);
        const Vec3 centre{0.5 * (grid.nx - 1), 0.5 * (grid.ny - 1), 0.5 * (grid.nz - 1)};
        dir = centre - eye_idx;
        for (int a = 0; a < 3; ++a) {
            const bool outside = eye_idx[a] < -kEdge || eye_idx[a] > dims[a] - 1 + kEdge;
            if (outside && (axis < 0 || std::fabs(dir[a]) > std::fabs(dir[axis]))) axis = a;
        }
        if (axis < 0) {
            throw ParameterError("perspective shear-warp needs the eye outside the volume");
        }
        for (int n = 0; n < 8; ++n) {
            const Vec3 corner{(n & 1) ? grid.nx - 1.0 : 0.0, (n & 2) ? grid.ny - 1.0 : 0.0,
                              (n & 4) ? grid.nz - 1.0 : 0.0};
            if (!((lin * corner + off).z > 0.0)) {
                throw ParameterError(
                    "perspective shear-warp needs the whole volume in front of the eye");
            }
        }
    }
    f.frame = AxisFrame::of(grid, axis);
    const int* ax = f.frame.axes;
    auto perm = [&](const Vec3& p) { return Vec3{p[ax[0]], p[ax[1]], p[ax[2]]}; };
    const int nu = f.frame.n[0], nv = f.frame.n[1], nw = f.frame.n[2];
    f.step_u = column(lin, ax[0]);
    f.step_v = column(lin, ax[1]);
    f.step_w = column(lin, ax[2]);

    // Shear (parallel) or eye (perspective), slice order and sample distance.
    const Vec3 d = perm(dir);
    if (view.projection == Projection::parallel) {
        f.forward = d.z > 0.0;
        f.shear_u = d.x / d.z;
        f.shear_v = d.y / d.z;
        f.sample_distance = 1.0 / std::fabs(d.z);  // |M_lin d / d_w| with M_lin d = (0, 0, 1)
    } else {
        f.eye = perm(eye_idx);
        f.forward = f.eye.z < 0.0;
        f.sample_distance = length(lin * ((1.0 / std::fabs(d.z)) * dir));
    }
    f.w_ref = f.forward ? 0 : nw - 1;

    // Extent of the volume's projection on the plane w = w_ref.
    double xmin = std::numeric_limits<double>::infinity(), xmax = -xmin, ymin = xmin, ymax = -xmin;
    for (int n = 0; n < 8; ++n) {
        using F = ShearWarpFactorization;
        const double u = (n & 1) ? F::box_hi(nu) : F::box_lo(nu);
        const double v = (n & 2) ? F::box_hi(nv) : F::box_lo(nv);
        const double w = (n & 4) ? nw - 1.0 : 0.0;  // slices: the samples are at the centres
        double x, y;
        if (view.projection == Projection::parallel) {
            x = u - (w - f.w_ref) * f.shear_u;
            y = v - (w - f.w_ref) * f.shear_v;
        } else {
            const double s = (f.w_ref - f.eye.z) / (w - f.eye.z);
            x = f.eye.x + s * (u - f.eye.x);
            y = f.eye.y + s * (v - f.eye.y);
        }
        xmin = std::min(xmin, x);
        xmax = std::max(xmax, x);
        ymin = std::min(ymin, y);
        ymax = std::max(ymax, y);
    }
    f.x_min = xmin;
    f.y_min = ymin;
    const double wd = std::ceil(supersample_u * (xmax - xmin) - 1e-9) + 1.0;
    const double ht = std::ceil(supersample_v * (ymax - ymin) - 1e-9) + 1.0;
    if (!(wd <= kMaxIntermediate && ht <= kMaxIntermediate)) {
        throw ParameterError("the intermediate image would exceed 16384 pixels per side (" +
                             std::to_string(wd) + " x " + std::to_string(ht) +
                             "); lower supersample or move the eye away");
    }
    f.width = static_cast<int>(wd);
    f.height = static_cast<int>(ht);

    // Warp: intermediate (X, Y, 1) -> eye space is affine (the plane point mapped by M) ...
    Vec3 origin;
    origin[ax[0]] = xmin;
    origin[ax[1]] = ymin;
    origin[ax[2]] = f.w_ref;
    const Vec3 cx = (1.0 / supersample_u) * column(lin, ax[0]);
    const Vec3 cy = (1.0 / supersample_v) * column(lin, ax[1]);
    const Vec3 c1 = lin * origin + off;
    Mat3 e;  // rows: eye x, y, z as functions of (X, Y, 1)
    for (int r = 0; r < 3; ++r) {
        e.m[r][0] = cx[r];
        e.m[r][1] = cy[r];
        e.m[r][2] = c1[r];
    }
    // ... then to output pixel centres, by the image-plane mapping of view.hpp.
    const double hx = 0.5 * view.width - 0.5, hy = 0.5 * view.height - 0.5;
    Mat3 m;
    for (int c = 0; c < 3; ++c) {
        if (view.projection == Projection::parallel) {
            m.m[0][c] = e.m[0][c] / view.pixel_size;
            m.m[1][c] = e.m[1][c] / view.pixel_size;
            m.m[2][c] = c == 2 ? 1.0 : 0.0;
        } else {
            m.m[0][c] = view.focal * e.m[0][c] + hx * e.m[2][c];
            m.m[1][c] = view.focal * e.m[1][c] + hy * e.m[2][c];
            m.m[2][c] = e.m[2][c];
        }
    }
    if (view.projection == Projection::parallel) {
        m.m[0][2] += hx;
        m.m[1][2] += hy;
    }
    if (!(std::fabs(m.determinant()) > 0.0)) throw ParameterError("the view collapses the volume");
    Mat3 g = m.inverse();
    if (view.projection == Projection::parallel) {
        // The inverse of an affine map is affine: its last row is exactly (0, 0, 1), which
        // the cofactor inverse only gets to within rounding (s * det != 1). The warp tests
        // for it exactly to take its affine paths (no per-pixel division, the pyramid).
        g.m[2][0] = 0.0;
        g.m[2][1] = 0.0;
        g.m[2][2] = 1.0;
    }
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) f.out_to_intermediate.m[r][c] = g.m[r][c];
    return f;
}

// ---------------------------------------------------------------------------------------
// Renderer state

struct ShearWarp::Frame {
    ShearWarpFactorization f;
    Mode mode = Mode::composite;
    float max_opacity = 0.95f;
    const float* shade = nullptr;                // kNormalCount x 2
    // Uniform transfer-function colour: per normal the shaded colour at opacity 1,
    // (r (k / 255) + spec, g .., b .., 1), so a voxel is alpha' times one load.
    const void* shade_rgb = nullptr;
    const float* alpha[2] = {nullptr, nullptr};  // parallel: corrected opacity, whole / half slice
    // Parallel with compact records: alpha[h] looked up once per frame at the opacity of
    // every value, indexed by the value (q_top + 1 entries); null otherwise.
    const float* alpha_direct[2] = {nullptr, nullptr};
    const float* depth = nullptr;                // perspective: optical depth -ln(1 - alpha)
    double reference_length = 1.0;               // mm
    const ClassifiedRle* crle = nullptr;
    const CompactRle* compact = nullptr;
    const ClassifiedVoxel* by_value = nullptr;   // compact records: q -> opacity, colour
    const ValueRle* vrle = nullptr;
    std::uint16_t fill = 0;                      // value of missing voxels (value modes)
    const Clip* clip = nullptr;

    // Post-classification (Sweeney & Mueller 2002): `samples` planes per slice distance,
    // `planes` in all; cells to skip; the volume read in place with the permuted strides.
    int samples = 1, planes = 0;
    const CellRuns* cells = nullptr;
    const std::uint16_t* q = nullptr;
    const std::uint16_t* normal = nullptr;       // NormalField, volume order
    const std::uint16_t* magnitude = nullptr;
    float magnitude_scale = 0.0f;
    const float* units = nullptr;                // kNormalCount x 4 unit normals (0 for none)
    std::size_t stride[3] = {1, 1, 1};           // volume strides of u, v, w
    const TransferTable* table = nullptr;        // uncorrected (perspective, value modes)
    const TransferTable* post_table[2] = {nullptr, nullptr};  // parallel: whole / half weight
    bool gradient_opacity = false;

    // Sample plane p: the slices wa, wb around it (traversal order), the fraction t of wb, its
    // position w and whether it weighs half (the first and last plane of the box [0, nw - 1]).
    struct Plane {
        int wa, wb, wc;  // wc: the cell slab min(wa, wb)
        float t;
        double w;
        bool half;
    };
    Plane plane(int p) const {
        const int nw = f.frame.n[2];
        if (nw == 1) return {0, 0, 0, 0.0f, 0.0, false};
        int k = p / samples, j = p % samples;
        if (k >= nw - 1) k = nw - 2, j = samples;  // the last plane: t = 1
        const double t = static_cast<double>(j) / samples;
        Plane pl;
        pl.wa = f.forward ? k : nw - 1 - k;
        pl.wb = f.forward ? pl.wa + 1 : pl.wa - 1;
        pl.wc = std::min(pl.wa, pl.wb);
        pl.t = static_cast<float>(t);
        pl.w = f.forward ? k + t : nw - 1 - k - t;
        pl.half = p == 0 || p == planes - 1;
        return pl;
    }

    // The slab weight h of slice w (shear_warp.hpp): the box [0, n - 1] between voxel centres
    // gives the first and last slice half a slice distance each; one slice is a whole slab.
    bool half_slice(int w) const {
        const int nw = f.frame.n[2];
        return nw > 1 && (w == 0 || w == nw - 1);
    }
};

// Per-frame buffers kept across frames: reallocated only when a size grows.
struct ShearWarp::Workspace {
    std::vector<Shaded> image;                      // intermediate image, premultiplied RGBA
    std::vector<int> links;                         // opaque-pixel links, (width + 1) per scanline
    std::vector<float> values;                      // mip/minip: the extremum per pixel
    std::vector<Scratch<Shaded>> scratch;           // per worker (composite)
    // A worker's copy of the shading tables (composite_bands' WorkerSetup): (k, spec) per
    // normal (Frame::shade) and, for a uniform colour, the shaded colour (Frame::shade_rgb).
    struct ShadeTables {
        std::vector<float> ks;
        std::vector<Shaded> rgb;
        std::uint64_t generation = 0;  // the lighting (ShearWarp::shade_generation_) of ks
        std::uint32_t colour = 0;      // the colour rgb was built for
        bool rgb_valid = false;
    };
    std::vector<ShadeTables> tables;                // per worker
    std::vector<float> alpha_direct;                // Frame::alpha_direct, 2 x (q_top + 1)
    std::vector<std::uint8_t> alpha_filled;         // which alpha-table entries a frame computed
    std::vector<Scratch<std::uint16_t>> value_scratch;  // per worker (mip/minip)
    // Post-classification leaves its gathered voxels in `scratch`; pre-classification needs
    // blank rows, so the first pre frame after a post frame refills them.
    bool scratch_dirty = false;
};

ShearWarp::ShearWarp(VolumeGrid grid, Affine3 index_to_world, double value_scale, int threads)
    : grid_(grid), index_to_world_(index_to_world), value_scale_(value_scale) {
    grid_.validate();
    if (!std::isfinite(value_scale) || !(value_scale > 0.0)) {
        throw ParameterError("value_scale must be finite and positive, got " +
                             std::to_string(value_scale));
    }
    if (!(std::fabs(index_to_world.linear.determinant()) > 1e-12)) {
        throw VolumeError("the volume's affine is singular");
    }
    const double t0 = now_ms();
    normals_ = compute_normals(grid_, index_to_world_.linear, value_scale_, threads);
    q_top_ = normals_.q_top;  // found by the gradient bound's scan of the volume
    gradient_ms_ = now_ms() - t0;
    // Spacings: the lengths of the affine's columns (mm per index step).
    double lo = std::numeric_limits<double>::infinity(), hi = 0.0;
    for (int a = 0; a < 3; ++a) {
        const double len = length(column(index_to_world_.linear, a));
        lo = std::min(lo, len);
        hi = std::max(hi, len);
    }
    anisotropy_ = hi / lo;
    min_spacing_ = lo;
}

const char* classification_name(Classification c) {
    switch (c) {
        case Classification::pre: return "pre";
        case Classification::post: return "post";
        default: return "auto";
    }
}

Classification parse_classification(const std::string& name) {
    if (name == "pre") return Classification::pre;
    if (name == "post") return Classification::post;
    if (name == "auto") return Classification::automatic;
    throw ParameterError("classification must be one of pre, post, auto; got '" + name + "'");
}

void ShearWarp::set_classification(Classification c) {
    if (c != Classification::pre && c != Classification::post && c != Classification::automatic) {
        throw ParameterError("classification must be one of pre, post, auto");
    }
    std::lock_guard<std::mutex> lock(mutex_);
    classification_ = c;
}

void ShearWarp::set_slice_samples(int n) {
    if (n < 0 || n > kMaxSliceSamples) {
        throw ParameterError("slice_samples must be 1, 2, 3, 4 or 0 (automatic), got " +
                             std::to_string(n));
    }
    std::lock_guard<std::mutex> lock(mutex_);
    slice_samples_ = n;
}

bool ShearWarp::post_classified() const {
    return classification_ == Classification::post ||
           (classification_ == Classification::automatic && anisotropy_ >= kAutoPostAnisotropy);
}

int ShearWarp::slice_samples_for(const ShearWarpFactorization& f) const {
    if (!post_classified()) return 1;
    if (slice_samples_ > 0) return slice_samples_;
    const int n = static_cast<int>(std::ceil(length(f.step_w) / min_spacing_ - 1e-6));
    return std::min(kMaxSliceSamples, std::max(kMinAutoSliceSamples, n));
}

ShearWarp::~ShearWarp() = default;

void ShearWarp::set_transfer(const TransferTable& table) {
    if (table.entries() < 2) throw ParameterError("transfer table is empty");
    std::lock_guard<std::mutex> lock(mutex_);
    classifier_.reset();
    for (auto& c : classified_) c.reset();
    for (auto& c : compact_) c.reset();
    for (auto& side : values_)
        for (auto& v : side) v.reset();
    for (auto& kind : cells_)
        for (auto& c : kind) c.reset();
    post_step_ = -1.0;
    table_ = table;
    has_table_ = true;
    encode_ms_ = 0.0;
}

void ShearWarp::set_supersample(double s) {
    if (!(s == 0.0 || (s >= 0.25 && s <= 16.0))) {
        throw ParameterError("supersample must be 0 (automatic) or in [0.25, 16], got " +
                             std::to_string(s));
    }
    std::lock_guard<std::mutex> lock(mutex_);
    supersample_ = s;
}

const Classifier& ShearWarp::classifier() {
    if (!has_table_) throw RenderError("set_transfer must be called before rendering");
    if (!classifier_) classifier_ = std::make_unique<Classifier>(table_, normals_, q_top_);
    return *classifier_;
}

namespace {

// The encoding of `axis` in `slots`, built on first use: z from the volume (`encode_z()`),
// the other two from z (derive_encoding: the same records without classifying again), so
// any axis first builds z. The time goes to `encode_ms`.
template <typename Voxel, typename EncodeZ>
const RleVolume<Voxel>& lazy_encoding(std::shared_ptr<RleVolume<Voxel>> (&slots)[3], int axis,
                                      int threads, double& encode_ms, EncodeZ&& encode_z) {
    if (!slots[axis]) {
        const double t0 = now_ms();
        auto& z = slots[2];
        if (!z) z = std::make_shared<RleVolume<Voxel>>(encode_z());
        if (axis != 2) {
            slots[axis] = std::make_shared<RleVolume<Voxel>>(
                derive_encoding(std::shared_ptr<const RleVolume<Voxel>>(z), axis, threads));
        }
        encode_ms += now_ms() - t0;
    }
    return *slots[axis];
}

}  // namespace

const ClassifiedRle& ShearWarp::classified(int axis, int threads) {
    const Classifier& c = classifier();
    return lazy_encoding(classified_, axis, threads, encode_ms_,
                         [&] { return encode_classified(grid_, c, threads); });
}

const CompactRle& ShearWarp::compact(int axis, int threads) {
    const Classifier& c = classifier();
    return lazy_encoding(compact_, axis, threads, encode_ms_,
                         [&] { return encode_compact(grid_, c, threads); });
}

bool ShearWarp::compact_records() { return !classifier().gradient_opacity(); }

const ValueRle& ShearWarp::values(int axis, bool max, int threads) {
    if (!has_table_) throw RenderError("set_transfer must be called before rendering");
    // The hot mask is needed only for z (the other axes are derived), so it is not kept.
    return lazy_encoding(values_[max ? 1 : 0], axis, threads, encode_ms_, [&] {
        return encode_values(grid_, hot_mask(grid_, visible_range(table_), max, threads), threads);
    });
}

// As classified(): the z cell runs from the volume, the other axes derived from them.
const CellRuns& ShearWarp::cells(int axis, CellKind kind, int threads) {
    if (!has_table_) throw RenderError("set_transfer must be called before rendering");
    auto& kind_slots = cells_[static_cast<int>(kind)];
    if (!kind_slots[axis]) {
        const double t0 = now_ms();
        auto& z = kind_slots[2];
        if (!z) z = std::make_unique<CellRuns>(encode_cells(grid_, table_, kind, q_top_, threads));
        if (axis != 2) {
            kind_slots[axis] = std::make_unique<CellRuns>(derive_cells(*z, grid_, axis, threads));
        }
        encode_ms_ += now_ms() - t0;
    }
    return *kind_slots[axis];
}

void ShearWarp::prepare(Mode mode, int threads) {
    std::lock_guard<std::mutex> lock(mutex_);
    const bool post = post_classified();
    for (int a = 0; a < 3; ++a) {
        if (mode == Mode::composite) {
            if (post) cells(a, CellKind::composite, threads);
            else if (compact_records()) compact(a, threads);
            else classified(a, threads);
        } else if (mode == Mode::mip || mode == Mode::minip) {
            if (post) cells(a, mode == Mode::mip ? CellKind::mip : CellKind::minip, threads);
            else values(a, mode == Mode::mip, threads);
        } else {
            throw ParameterError(std::string("shear-warp does not support mode '") +
                                 mode_name(mode) + "' (composite, mip, minip)");
        }
    }
}

std::size_t ShearWarp::encoding_bytes(int axis) const {
    if (axis < 0 || axis > 2) throw ParameterError("axis must be 0, 1 or 2");
    std::lock_guard<std::mutex> lock(mutex_);
    std::size_t b = classified_[axis] ? classified_[axis]->bytes() : 0;
    b += compact_[axis] ? compact_[axis]->bytes() : 0;
    for (const auto& side : values_) b += side[axis] ? side[axis]->bytes() : 0;
    for (const auto& kind : cells_) b += kind[axis] ? kind[axis]->bytes() : 0;
    return b;
}

std::size_t ShearWarp::memory_bytes() const {
    std::size_t b = normals_.bytes();
    for (int a = 0; a < 3; ++a) b += encoding_bytes(a);
    return b;
}

std::vector<ClassifiedVoxel> ShearWarp::decode_classified(int axis) {
    std::lock_guard<std::mutex> lock(mutex_);
    AxisFrame::of(grid_, axis);  // validates the axis
    if (compact_records()) return decode(compact(axis, 0), grid_, classifier());
    return decode(classified(axis, 0), grid_);
}

std::vector<ClassifiedVoxel> ShearWarp::classify_dense_volume() {
    std::lock_guard<std::mutex> lock(mutex_);
    return classify_dense(grid_, classifier(), 0);
}

std::vector<std::uint16_t> ShearWarp::decode_values(int axis, bool max, std::uint16_t fill) {
    std::lock_guard<std::mutex> lock(mutex_);
    AxisFrame::of(grid_, axis);
    return decode(values(axis, max, 0), grid_, fill);
}

std::vector<std::uint8_t> ShearWarp::value_mask(bool max) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!has_table_) throw RenderError("set_transfer must be called before rendering");
    return hot_mask(grid_, visible_range(table_), max, 0);
}

void auto_supersample(const VolumeGrid& grid, const ViewSpec& view, double& supersample_u,
                      double& supersample_v) {
    const ShearWarpFactorization f1 = factor_view(grid, view, 1.0, 1.0);
    // Output pixel pitch along each intermediate axis, in voxels: 1 / |grad X| over output
    // pixel coordinates (the Jacobian of the inverse warp at the image centre, and the worst
    // of the corners for perspective).
    double need[2] = {1.0, 1.0};
    const double pts[5][2] = {{0.5 * view.width, 0.5 * view.height}, {0.0, 0.0},
                              {view.width - 1.0, 0.0}, {0.0, view.height - 1.0},
                              {view.width - 1.0, view.height - 1.0}};
    const int n_pts = view.projection == Projection::parallel ? 1 : 5;
    for (int p = 0; p < n_pts; ++p) {
        double x0, y0, x1, y1, x2, y2;
        const double px = pts[p][0], py = pts[p][1];
        if (!f1.out_to_intermediate.apply(px, py, x0, y0) ||
            !f1.out_to_intermediate.apply(px + 1, py, x1, y1) ||
            !f1.out_to_intermediate.apply(px, py + 1, x2, y2)) {
            continue;
        }
        const double gx = std::hypot(x1 - x0, x2 - x0), gy = std::hypot(y1 - y0, y2 - y0);
        if (gx > 0.0) need[0] = std::max(need[0], 1.0 / gx);
        if (gy > 0.0) need[1] = std::max(need[1], 1.0 / gy);
    }
    // No coarser than the smallest spacing: a voxel step along u or v in mm over the finest
    // step of the three axes.
    const double fine = std::min({length(f1.step_u), length(f1.step_v), length(f1.step_w)});
    need[0] = std::max(need[0], length(f1.step_u) / fine);
    need[1] = std::max(need[1], length(f1.step_v) / fine);
    // Quantize up to quarter steps (fewer distinct intermediate sizes while a view moves) and
    // bound the cost: the intermediate image grows by S_u S_v.
    for (double& s : need) s = std::min(kMaxAutoSupersample, std::ceil(4.0 * s - 1e-6) / 4.0);
    supersample_u = need[0];
    supersample_v = need[1];
}

ShearWarpFactorization ShearWarp::factorization(const ViewSpec& view) const {
    double su = supersample_, sv = supersample_;
    if (supersample_ == 0.0) auto_supersample(grid_, view, su, sv);
    return factor_view(grid_, view, su, sv);
}

// ---------------------------------------------------------------------------------------
// Compositing

namespace {

using Frame = ShearWarp::Frame;

// Union of the two sorted span lists (pixel intervals only).
inline void merge_spans(const std::vector<Span>& s0, const std::vector<Span>& s1,
                        std::vector<Span>& out) {
    out.clear();
    std::size_t i = 0, j = 0;
    while (i < s0.size() || j < s1.size()) {
        const Span& s = (j >= s1.size() || (i < s0.size() && s0[i].x0 <= s1[j].x0)) ? s0[i++] : s1[j++];
        if (!out.empty() && s.x0 <= out.back().x1) {
            out.back().x1 = std::max(out.back().x1, s.x1);
        } else {
            out.push_back(s);
        }
    }
}

// Bilinear footprint of a sample at u in a scanline of n voxels: the left voxel and the
// weight of the right one. At u = n - 1 the right voxel is the scratch row's padding entry
// (index n) with weight 0, so no clamp is needed inside the box [0, n - 1]. A one-voxel axis
// is the box [-0.5, 0.5] with the voxel's value throughout.
inline bool footprint(double u, int n, int& u0, float& fu) {
    if (u < ShearWarpFactorization::box_lo(n) - kEdge ||
        u > ShearWarpFactorization::box_hi(n) + kEdge) {
        return false;
    }
    if (n == 1) {
        u0 = 0;
        fu = 0.0f;
        return true;
    }
    u0 = ifloor(u);
    u0 = u0 < 0 ? 0 : (u0 > n - 1 ? n - 1 : u0);
    fu = static_cast<float>(u - u0);
    fu = fu < 0.0f ? 0.0f : (fu > 1.0f ? 1.0f : fu);
    return true;
}

// The two voxel scanlines v0, v0 + 1 of `slice` that feed an intermediate scanline at v
// (weight fv of the second); false when v is outside the volume or both store nothing.
template <typename Voxel>
inline bool feeding_rows(const RleSlice<Voxel>& slice, double v, int nv, int& v0, float& fv) {
    if (!footprint(v, nv, v0, fv)) return false;
    const std::size_t v_end = std::min<std::size_t>(static_cast<std::size_t>(v0) + 2, nv);
    return slice.row_runs[static_cast<std::size_t>(v0)] != slice.row_runs[v_end];
}

// Slice w and its two voxel scanlines feeding intermediate scanline y (feeding_rows), or
// null when they store nothing for it.
template <typename M>
inline const RleSlice<typename M::Voxel>* feeding_slice(const Frame& fr, int w, double v,
                                                        int& v0, float& fv) {
    const auto& slice = M::rle(fr).slices[static_cast<std::size_t>(w)];
    return feeding_rows(slice, v, fr.f.frame.n[1], v0, fv) ? &slice : nullptr;
}

// Row v's stored voxels [hu0, hu1) (its hull) cut to the kept interval [ul, uh]; false when
// none is left.
template <typename Voxel>
inline bool kept_hull(const RleSlice<Voxel>& slice, std::size_t v, int ul, int uh, int& hu0,
                      int& hu1) {
    hu0 = std::max<int>(slice.row_hull[2 * v], ul);
    hu1 = std::min<int>(slice.row_hull[2 * v + 1], uh + 1);
    return hu0 < hu1;
}

// The pixels [x0, x1) of [x_lo, x_hi) whose footprint [floor(u), floor(u) + 1] touches voxels
// [u0, u1): with S_u = 1 (Unit) pixel x samples u = x + ib (+ the fraction), else
// u = a x + b, inv_a = 1 / a. False when there are none.
template <bool Unit>
inline bool touching_pixels(int u0, int u1, int ib, double b, double inv_a, int x_lo, int x_hi,
                            int& x0, int& x1) {
    x0 = std::max(x_lo, Unit ? u0 - 1 - ib : ifloor((u0 - 1 - b) * inv_a));
    x1 = std::min(x_hi, Unit ? u1 - ib : ifloor((u1 - b) * inv_a) + 1);
    return x0 < x1;
}

// Stretches of live pixels of [x0, x1): fn(xs, xe) from a live pixel up to the next opaque one.
template <typename Fn>
inline void for_live(int* links, int x0, int x1, Fn&& fn) {
    int xs = find_live(links, x0);
    while (xs < x1) {
        int xe = xs + 1;
        while (xe < x1 && links[xe] == xe) ++xe;
        fn(xs, xe);
        xs = xe < x1 ? find_live(links, xe) : x1;
    }
}

// A linearly interpolated lookup in a table of kAlphaTable + 2 entries over alpha * 65535.
inline float alpha_lookup(const float* table, std::uint16_t alpha) {
    const float x = alpha * kAlphaScale;
    const int i = static_cast<int>(x);
    return table[i] + (x - i) * (table[i + 1] - table[i]);
}

// Opacity correction, parallel projection: every ray has the same slice distance, so the
// corrected opacity is a per-frame table (one for whole slices, one for the half-weight first
// and last slice), looked up at the record's stored opacity (classified records).
struct TableCorrection {
    const float* table;
    float operator()(std::uint16_t alpha, int) const { return alpha_lookup(table, alpha); }
};
// The same lookups done once per frame for every value (Frame::alpha_direct), indexed by the
// record's value (compact records): one load.
struct DirectCorrection {
    const float* direct;
    float operator()(std::uint16_t q, int) const { return direct[q]; }
};

// Opacity correction, perspective: the slice distance of the ray through voxel u of one voxel
// scanline, s(u) = sqrt(A u^2 + B u + C) (the ray's direction per unit w, in mm), so
// alpha' = 1 - exp(-tau(alpha) h s(u) / ref) with tau from the per-frame optical-depth table.
struct RayCorrection {
    const float* depth;
    double A, B, C, k;  // k = h / (reference length)
    float operator()(std::uint16_t alpha, int u) const {
        const double e = k * std::sqrt((A * u + B) * u + C);
        return 1.0f - std::exp(-alpha_lookup(depth, alpha) * static_cast<float>(e));
    }
};

// Front-to-back "over" of premultiplied sample s into pixel x; a pixel whose opacity reaches
// max_ray_opacity is linked out of every later slice (early ray termination, Lacroute & Levoy
// 1994 §4.2).
// (max_opacity by value: a float the loops keep in a register, which a load from the frame
// after every store to the image, a float array it might alias, would not be.)
inline void over(float max_opacity, Shaded* img, int* links, int x, const Shaded& s) {
    Shaded& p = img[x];
    p += (1.0f - p[3]) * s;
    if (p[3] >= max_opacity) links[x] = x + 1;
}

// Compositing modes of the one scanline skeleton below (STYLE §4): what the voxel scanlines
// hold, how live pixels are found, how a resampled sample is folded into its pixel.
// Composite: classified voxels, opacity-corrected and shaded into premultiplied colour as
// they are gathered, "over", early ray termination through the opaque-pixel links.
// `Compact`: the records are CompactVoxels (value and normal; opacity and colour per value
// from the frame's by_value table, the parallel opacity tables indexed by value), else
// ClassifiedVoxels. The same floats either way.
template <bool Perspective, bool Uniform, bool Compact>
struct CompositeMode {
    static constexpr bool kPost = false;
    static constexpr bool kLinks = true;  // opaque-pixel links (early ray termination)
    using Voxel = typename std::conditional<Compact, CompactVoxel, ClassifiedVoxel>::type;
    using Row = Shaded;
    using Pixel = Shaded;
    using Correction = typename std::conditional<
        Perspective, RayCorrection,
        typename std::conditional<Compact, DirectCorrection, TableCorrection>::type>::type;

    static const RleVolume<Voxel>& rle(const Frame& fr) {
        if constexpr (Compact) {
            return *fr.compact;
        } else {
            return *fr.crle;
        }
    }
    static Row blank(const Frame&) { return Shaded{}; }

    static Correction correction(const Frame& fr, int v, int w) {
        if constexpr (Perspective) {
            const ShearWarpFactorization& f = fr.f;
            const Vec3 c0 = (-f.eye.x) * f.step_u + (v - f.eye.y) * f.step_v + (w - f.eye.z) * f.step_w;
            const double h = fr.half_slice(w) ? 0.5 : 1.0;
            return {fr.depth, dot(f.step_u, f.step_u), 2.0 * dot(f.step_u, c0), dot(c0, c0),
                    h / (std::fabs(w - f.eye.z) * fr.reference_length)};
        } else {
            (void)v;
            const int h = fr.half_slice(w) ? 1 : 0;
            if constexpr (Compact) {
                return {fr.alpha_direct[h]};
            } else {
                return {fr.alpha[h]};
            }
        }
    }

    // One classified voxel, opacity-corrected and shaded (premultiplied colour).
    template <typename C>
    static Row convert(const Frame& fr, const C& corr, const Voxel& vx, int u) {
        float a;
        if constexpr (!Compact) {
            a = corr(vx.alpha, u);
        } else if constexpr (Perspective) {
            a = corr(fr.by_value[vx.q].alpha, u);
        } else {
            a = corr(vx.q, u);  // the parallel tables are indexed by value
        }
        if constexpr (Uniform) return a * static_cast<const Shaded*>(fr.shade_rgb)[vx.normal];
        const float* s = fr.shade + 2 * vx.normal;
        const float k = s[0] * a * (1.0f / 255.0f), spec = s[1] * a;
        if constexpr (Compact) {
            const ClassifiedVoxel& c = fr.by_value[vx.q];
            return Shaded{c.r * k + spec, c.g * k + spec, c.b * k + spec, a};
        } else {
            return Shaded{vx.r * k + spec, vx.g * k + spec, vx.b * k + spec, a};
        }
    }

    template <typename Fn>
    static void live(int* links, int x0, int x1, Fn&& fn) {
        for_live(links, x0, x1, fn);
    }
    static int first(int* links, int x) { return find_live(links, x); }
    static int next(int* links, int x) { return find_live(links, x + 1); }

    static Shaded sample(const Row* r0, const Row* r1, int u, const float* wt) {
        return wt[0] * r0[u] + wt[1] * r0[u + 1] + wt[2] * r1[u] + wt[3] * r1[u + 1];
    }
    // "Over" of one resampled premultiplied sample; an opaque pixel is linked out of every
    // later slice (early ray termination, Lacroute & Levoy 1994 §4.2).
    static void fold(float max_opacity, Pixel* img, int* links, int x, const Shaded& s) {
        if (s[3] > 0.0f) over(max_opacity, img, links, x, s);
    }
};

// mip (Max) / minip: quantized values, every pixel live, the extremum of the resampled value.
template <bool Max>
struct ExtremumMode {
    static constexpr bool kPost = false;
    static constexpr bool kLinks = false;
    using Voxel = std::uint16_t;
    using Row = std::uint16_t;
    using Pixel = float;
    struct Correction {};

    static const RleVolume<Voxel>& rle(const Frame& fr) { return *fr.vrle; }
    static Row blank(const Frame& fr) { return fr.fill; }
    static Correction correction(const Frame&, int, int) { return {}; }
    static Row convert(const Frame&, const Correction&, Voxel q, int) { return q; }

    template <typename Fn>
    static void live(int*, int x0, int x1, Fn&& fn) {
        fn(x0, x1);
    }
    static int first(int*, int x) { return x; }
    static int next(int*, int x) { return x + 1; }

    static float sample(const Row* r0, const Row* r1, int u, const float* wt) {
        return wt[0] * static_cast<float>(r0[u]) + wt[1] * static_cast<float>(r0[u + 1]) +
               wt[2] * static_cast<float>(r1[u]) + wt[3] * static_cast<float>(r1[u + 1]);
    }
    static void fold(float, Pixel* values, int*, int x, float q) {
        float& m = values[x];
        m = Max ? std::max(m, q) : std::min(m, q);
    }
};

// The shear-warp scanline skeleton (Lacroute & Levoy 1994 §4.2), one for every mode: fold
// slice w into intermediate scanline y. `Unit`: parallel projection with S_u = 1, so pixel x
// samples u = x + b and reads voxels x + floor(b) and + 1 with the same bilinear weights for
// every pixel of the slice (no per-pixel footprint arithmetic).
template <typename M, bool Unit>
void scanline(const Frame& fr, Scratch<typename M::Row>& sc, int w, int y, double a_u,
              double a_v, double b, double c, int x_lo, int x_hi, typename M::Pixel* img,
              int* links) {
    using Row = typename M::Row;
    using Voxel = typename M::Voxel;
    const ShearWarpFactorization& f = fr.f;
    const int nu = f.frame.n[0], nv = f.frame.n[1];
    int v0;
    float fv;
    const RleSlice<Voxel>* feeding = feeding_slice<M>(fr, w, a_v * y + c, v0, fv);
    if (feeding == nullptr) return;
    const RleSlice<Voxel>& slice = *feeding;

    // Gather the runs of both scanlines that reach live pixels: convert the voxels those
    // pixels read into the dense scratch rows and record the pixel spans. Voxels that only
    // feed opaque pixels are never touched (early ray termination).
    const int ib = Unit ? ifloor(b) : 0;
    const double inv_a = 1.0 / a_u;
    bool any = false;
    for (int s = 0; s < 2; ++s) {
        sc.spans[s].clear();
        const int v = v0 + s;
        int ul = 0, uh = nu - 1;
        if (v >= nv || (fr.clip->active && !fr.clip->row(f.frame, v, w, ul, uh))) continue;
        Row* row = sc.row[s].data() + 1;  // row[u], u in [-1, nu]
        const typename M::Correction corr = M::correction(fr, v, w);
        const std::uint16_t* runs = slice.row_run_data[static_cast<std::size_t>(v)];
        const Voxel* vox = slice.row_voxel_data[static_cast<std::size_t>(v)];
        int cq = -1, cur = -2;  // no link answer yet (see below)
        if constexpr (M::kLinks) {
            // The whole row: when every pixel its stored voxels can reach is opaque, none of
            // its runs is walked.
            int hu0, hu1, hx0, hx1;
            if (!kept_hull(slice, static_cast<std::size_t>(v), ul, uh, hu0, hu1)) continue;
            if (!touching_pixels<Unit>(hu0, hu1, ib, b, inv_a, x_lo, x_hi, hx0, hx1)) continue;
            cq = hx0;
            cur = find_live(links, hx0);
            if (cur >= hx1) continue;
        }
        int u = 0;
        const int p_end = slice.row_pairs(static_cast<std::size_t>(v));
        for (int p = 0; p < p_end; p += 2) {
            u += runs[p];
            const int count = runs[p + 1];
            const Voxel* first = vox - u;  // first[uu] is the record of voxel uu
            vox += count;
            const int run_end = u + count;
            // Clip the run [u, run_end) to the kept interval [ul, uh].
            const int u0 = std::max(u, ul), u1 = std::min(run_end, uh + 1);
            u = run_end;
            if (u0 >= u1) continue;
            // Pixels whose footprint touches the run.
            int x0, x1;
            if (!touching_pixels<Unit>(u0, u1, ib, b, inv_a, x_lo, x_hi, x0, x1)) continue;
            auto gather = [&](int xs, int xe) {
                // Voxels read by pixels [xs, xe): floor(u(xs)) .. floor(u(xe - 1)) + 1.
                const int ua = std::max(u0, Unit ? xs + ib : ifloor(a_u * xs + b));
                const int ub = std::min(u1, Unit ? xe + ib + 1 : ifloor(a_u * (xe - 1) + b) + 2);
                if (ua >= ub) return;
                for (int uu = ua; uu < ub; ++uu) row[uu] = M::convert(fr, corr, first[uu], uu);
                sc.spans[s].push_back({xs, xe, ua, ub});
                any = true;
            };
            if constexpr (M::kLinks) {
                // The stretches of live pixels of [x0, x1), as for_live() finds them, but
                // remembering the last answer: `cur` is the first live pixel at or after
                // `cq`, so a run whose pixels all lie in [cq, cur) is behind opaque pixels
                // and costs one comparison instead of a link walk (most runs once the
                // surface is reached).
                if (!(x0 >= cq && x0 <= cur)) {
                    cq = x0;
                    cur = find_live(links, x0);
                }
                if (cur >= x1) continue;
                int xs = cur;
                for (;;) {
                    int xe = xs + 1;
                    while (xe < x1 && links[xe] == xe) ++xe;
                    gather(xs, xe);
                    if (xe >= x1) {
                        cq = cur = x1 - 1;  // live: the stretch reached it
                        break;
                    }
                    cq = xe;
                    xs = cur = find_live(links, xe);
                    if (xs >= x1) break;
                }
            } else {
                M::live(links, x0, x1, gather);
            }
        }
    }
    if (!any) return;
    merge_spans(sc.spans[0], sc.spans[1], sc.merged);

    // Resample: every live pixel takes the bilinear combination of its 4 voxels around (u, v).
    const float max_opacity = fr.max_opacity;
    const Row* r0 = sc.row[0].data() + 1;
    const Row* r1 = sc.row[1].data() + 1;
    if (Unit) {
        const float fu = static_cast<float>(b - ib);
        const float wt[4] = {(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv};
        for (const Span& span : sc.merged) {
            for (int x = M::first(links, span.x0); x < span.x1; x = M::next(links, x)) {
                M::fold(max_opacity, img, links, x, M::sample(r0, r1, x + ib, wt));
            }
        }
    } else {
        for (const Span& span : sc.merged) {
            for (int x = M::first(links, span.x0); x < span.x1; x = M::next(links, x)) {
                int u0;
                float fu;
                if (!footprint(a_u * x + b, nu, u0, fu)) continue;
                const float wt[4] = {(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv};
                M::fold(max_opacity, img, links, x, M::sample(r0, r1, u0, wt));
            }
        }
    }

    // Restore the scratch rows to blank (transparent / the missing value).
    const Row blank = M::blank(fr);
    for (int s = 0; s < 2; ++s) {
        Row* row = sc.row[s].data() + 1;
        for (const Span& span : sc.spans[s]) std::fill(row + span.u0, row + span.u1, blank);
    }
}

// One voxel scanline of a slice read in increasing u (the merged walk of unit_scanline):
// [us, ue) is the current run of stored voxels clipped to the kept interval, `rec[u]` the
// record of its voxel u; us = ue = kNoRun once no run is left.
constexpr int kNoRun = std::numeric_limits<int>::max();

template <typename Voxel>
struct RunCursor {
    // Only us and ue are read before start(): a row without a cursor stores nothing.
    const std::uint16_t* run;  // the next (skip, count) pair
    const std::uint16_t* run_end;
    const Voxel* vox;          // the next run's first record
    const Voxel* rec;
    int u;                     // end of the last run read (unclipped)
    int us = kNoRun, ue = kNoRun;
    int ul, uh1;               // kept voxels [ul, uh1)

    // Start at the first run of a row: its pairs [run, run_end), records from vox, kept
    // voxels [ul, uh1).
    void start(const std::uint16_t* r, const std::uint16_t* r_end, const Voxel* v, int lo, int hi1) {
        run = r;
        run_end = r_end;
        vox = v;
        rec = nullptr;
        u = 0;
        ul = lo;
        uh1 = hi1;
        advance();
    }

    // The next run that keeps a voxel.
    void advance() {
        while (run != run_end) {
            const int s = u + run[0], e = s + run[1];
            rec = vox - s;
            vox += run[1];
            run += 2;
            u = e;
            if (s >= uh1) break;
            us = std::max(s, ul);
            ue = std::min(e, uh1);
            if (us < ue) return;
        }
        us = ue = kNoRun;
    }
    // Move to the run holding voxel uu or, when uu is transparent, the next one (the run walk
    // out of line: the compositing loop keeps its registers).
    void seek(int uu) {
        if (uu >= ue) walk(uu);
    }
    __attribute__((noinline)) void walk(int uu) {
        do advance();
        while (uu >= ue);
    }
};

// The scanline skeleton's unit fast path for composite modes (parallel, S_u = 1): the same
// pixels, voxels and arithmetic as scanline<M, true>, hence the same image, in one pass
// that walks both voxel scanlines' runs and the scanline's live pixels together (as VolPack
// does, Lacroute's thesis §4.2) instead of gathering the voxels into scratch rows, listing
// and merging pixel spans and restoring the rows: at ~2.6 composited pixels per scanline
// and slice that fixed cost was most of the compositing. A voxel is converted when a live
// pixel reads it (once per run of consecutive live pixels: the right voxels of a pixel are
// the left ones of the next); a stretch of pixels that reads no stored voxel is jumped over.
template <typename M>
void unit_scanline(const Frame& fr, int w, int y, double a_v, double b, double c, int x_lo,
                   int x_hi, typename M::Pixel* img, int* links) {
    using Voxel = typename M::Voxel;
    using Row = typename M::Row;
    const ShearWarpFactorization& f = fr.f;
    const int nu = f.frame.n[0], nv = f.frame.n[1];
    int v0;
    float fv;
    const RleSlice<Voxel>* feeding = feeding_slice<M>(fr, w, a_v * y + c, v0, fv);
    if (feeding == nullptr) return;
    const RleSlice<Voxel>& slice = *feeding;

    // Pixel x reads voxels x + ib and x + ib + 1 of both scanlines, with the same weights.
    const int ib = ifloor(b);
    RunCursor<Voxel> row[2];
    int x_start = kNoRun, x_end = x_lo;
    for (int s = 0; s < 2; ++s) {
        const int v = v0 + s;
        int ul = 0, uh = nu - 1;
        if (v >= nv || (fr.clip->active && !fr.clip->row(f.frame, v, w, ul, uh))) continue;
        // The row's hull: when every pixel its stored voxels can reach is opaque, none of its
        // runs is walked.
        const std::size_t vi = static_cast<std::size_t>(v);
        int hu0, hu1, hx0, hx1;
        if (!kept_hull(slice, vi, ul, uh, hu0, hu1)) continue;
        if (!touching_pixels<true>(hu0, hu1, ib, 0.0, 0.0, x_lo, x_hi, hx0, hx1)) continue;
        const int first_live = find_live(links, hx0);
        if (first_live >= hx1) continue;
        row[s].start(slice.row_run_data[vi], slice.row_run_data[vi] + slice.row_pairs(vi),
                     slice.row_voxel_data[vi], ul, uh + 1);
        x_start = std::min(x_start, first_live);
        x_end = std::max(x_end, hx1);
    }
    if (x_start >= x_end) return;

    const typename M::Correction corr = M::correction(fr, v0, w);
    const float fu = static_cast<float>(b - ib);
    const float wt[4] = {(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv};
    // The converted voxel uu of a scanline whose cursor has been moved to it (0: transparent).
    auto value = [&](const RunCursor<Voxel>& r, int uu) {
        return uu >= r.us ? M::convert(fr, corr, r.rec[uu], uu) : M::blank(fr);
    };
    const float max_opacity = fr.max_opacity;
    // Pixels [x, xe) whose right voxels are stored (In0, In1) or transparent in each scanline
    // throughout, so the loop tests neither cursor: l0, l1 are the left voxels of pixel x.
    // Returns false when it stopped at an opaque pixel, with x the pixel after the last one
    // composited and l0, l1 its left voxels.
    auto stretch = [&](auto in0, auto in1, int& x, int xe, Row& l0, Row& l1) {
        // rec0[x]: the right voxel of pixel x (only formed for a scanline that has a run here).
        const Voxel* rec0 = nullptr;
        const Voxel* rec1 = nullptr;
        if constexpr (decltype(in0)::value) rec0 = row[0].rec + ib + 1;
        if constexpr (decltype(in1)::value) rec1 = row[1].rec + ib + 1;
        for (;;) {
            Row r0{}, r1{};
            if constexpr (decltype(in0)::value) r0 = M::convert(fr, corr, rec0[x], x + ib + 1);
            if constexpr (decltype(in1)::value) r1 = M::convert(fr, corr, rec1[x], x + ib + 1);
            // "Over" without the mode's test for an empty sample: these read stored voxels, and
            // a zero sample (every opacity corrected to 0) leaves the pixel exactly as it is.
            over(max_opacity, img, links, x, wt[0] * l0 + wt[1] * r0 + wt[2] * l1 + wt[3] * r1);
            ++x;
            l0 = r0;
            l1 = r1;
            if (links[x] != x) return false;
            if (x >= xe) return true;
        }
    };
    using Yes = std::true_type;
    using No = std::false_type;
    int x = x_start;
    while (x < x_end) {
        // x is live: find the first stored voxel either scanline holds from its left voxel on.
        const int u = x + ib;
        row[0].seek(u);
        row[1].seek(u);
        const int next = std::min(row[0].us, row[1].us);
        if (next > u + 1) {
            // Pixel x reads no stored voxel: on to the first live pixel that can.
            if (next >= x_end + 1 + ib) break;
            x = find_live(links, next - 1 - ib);
            continue;
        }
        // Consecutive live pixels that read stored voxels, in stretches over which neither
        // scanline's right voxel changes from stored to transparent or back; the right voxels
        // of one pixel are the left voxels of the next.
        Row l0 = value(row[0], u), l1 = value(row[1], u);
        for (;;) {
            const int ur = x + ib + 1;  // the right voxels of pixel x
            row[0].seek(ur);
            row[1].seek(ur);
            const bool in0 = ur >= row[0].us, in1 = ur >= row[1].us;
            // The first voxel from ur on where either scanline changes, and the pixels before
            // it (at least x: that voxel lies beyond ur).
            const int change = std::min(in0 ? row[0].ue : row[0].us, in1 ? row[1].ue : row[1].us);
            const int xe = std::min(x_end, change - 1 - ib);
            bool live;
            if (in0 && in1) {
                live = stretch(Yes{}, Yes{}, x, xe, l0, l1);
            } else if (in0) {
                live = stretch(Yes{}, No{}, x, xe, l0, l1);
            } else if (in1) {
                live = stretch(No{}, Yes{}, x, xe, l0, l1);
            } else {
                // Both right voxels transparent: after pixel x, pixels read nothing stored
                // until the next stored voxel (`change`), which the outer loop jumps to.
                live = stretch(No{}, No{}, x, x + 1, l0, l1) && xe == x;
            }
            if (!live || x >= x_end) break;
        }
        x = find_live(links, x);
    }
}

// ---------------------------------------------------------------------------------------
// Post-classification (Sweeney & Mueller 2002): sample planes between slices, classified per
// sample. Scratch rows hold (q, gradient) per voxel as one 4-float vector, so the trilinear
// combination is 4-wide.

// Cell coordinate of a sample at u on an axis of n voxels: the cell c in [0, max(n - 2, 0)]
// and the weight f of voxel c + 1 (0 along a one-voxel axis, whose box is [-0.5, 0.5]).
inline void cell_coord(double u, int n, int& c, float& f) {
    if (n == 1) {
        c = 0;
        f = 0.0f;
        return;
    }
    c = ifloor(u);
    c = c < 0 ? 0 : (c > n - 2 ? n - 2 : c);
    f = static_cast<float>(u - c);
    f = f < 0.0f ? 0.0f : (f > 1.0f ? 1.0f : f);
}

// Composite: classify the interpolated value, correct its opacity for the plane distance,
// shade with the interpolated gradient, "over" with early ray termination.
template <bool Perspective>
struct PostCompositeMode {
    static constexpr bool kPost = true;
    static constexpr bool kGradient = true;
    using Row = Shaded;
    using Pixel = Shaded;

    // Per plane and scanline: the opacity correction (parallel: the table of the plane's
    // weight; perspective: s(u) = sqrt(A u^2 + B u + C) mm per unit w, k = h / (S |w - E_w| ref)).
    struct Correction {
        const TransferTable* table;
        double A, B, C, k;
    };
    static Correction correction(const Frame& fr, double v, double w, bool half) {
        if constexpr (Perspective) {
            const ShearWarpFactorization& f = fr.f;
            const Vec3 c0 = (-f.eye.x) * f.step_u + (v - f.eye.y) * f.step_v + (w - f.eye.z) * f.step_w;
            const double h = half ? 0.5 : 1.0;
            return {fr.table, dot(f.step_u, f.step_u), 2.0 * dot(f.step_u, c0), dot(c0, c0),
                    h / (fr.samples * std::fabs(w - f.eye.z) * fr.reference_length)};
        } else {
            (void)v, (void)w;
            return {fr.post_table[half ? 1 : 0], 0.0, 0.0, 0.0, 0.0};
        }
    }

    template <typename Fn>
    static void live(int* links, int x0, int x1, Fn&& fn) {
        for_live(links, x0, x1, fn);
    }

    // Classify, correct, shade and composite one interpolated sample s = (q, g) at u.
    static void fold(const Frame& fr, const Correction& corr, Pixel* img, int* links, int x,
                     const Shaded& s, double u) {
        float rgba[4];
        corr.table->lookup(s[0], rgba);
        float a = rgba[3];
        if (!(a > 0.0f)) return;
        if constexpr (Perspective) {
            const double e = corr.k * std::sqrt((corr.A * u + corr.B) * u + corr.C);
            const float x_a = a * static_cast<float>(kAlphaTable);
            const int i = std::min(static_cast<int>(x_a), kAlphaTable);
            const float tau = fr.depth[i] + (x_a - i) * (fr.depth[i + 1] - fr.depth[i]);
            a = 1.0f - std::exp(-tau * static_cast<float>(e));
        } else {
            (void)u;
        }
        if (fr.gradient_opacity) {
            a *= corr.table->gradient_factor(std::sqrt(s[1] * s[1] + s[2] * s[2] + s[3] * s[3]));
            if (!(a > 0.0f)) return;
        }
        const float* sh = fr.shade + 2 * encode_normal(s[1], s[2], s[3]);
        const float k = sh[0] * a, spec = sh[1] * a;
        over(fr.max_opacity, img, links, x, Shaded{rgba[0] * k + spec, rgba[1] * k + spec, rgba[2] * k + spec, a});
    }
};

// mip (Max) / minip: the extremum of the interpolated values; every pixel live.
template <bool Max>
struct PostExtremumMode {
    static constexpr bool kPost = true;
    static constexpr bool kGradient = false;
    using Row = Shaded;
    using Pixel = float;
    struct Correction {};
    static Correction correction(const Frame&, double, double, bool) { return {}; }

    template <typename Fn>
    static void live(int*, int x0, int x1, Fn&& fn) {
        fn(x0, x1);
    }
    static void fold(const Frame&, const Correction&, Pixel* values, int*, int x, const Shaded& s,
                     double) {
        float& m = values[x];
        m = Max ? std::max(m, s[0]) : std::min(m, s[0]);
    }
};

// Gather voxels [u0, u1) of the voxel scanline starting at volume index `base` into `row`
// (index u + 1): the value and, when the mode needs it, the gradient (quantized direction
// times magnitude, value units per mm).
template <typename M>
inline void gather_post(const Frame& fr, std::size_t base, int u0, int u1, Shaded* row) {
    const std::size_t su = fr.stride[0];
    for (int u = u0; u < u1; ++u) {
        const std::size_t i = base + static_cast<std::size_t>(u) * su;
        const float q = static_cast<float>(fr.q[i]);
        if constexpr (M::kGradient) {
            const float m = fr.magnitude_scale * static_cast<float>(fr.magnitude[i]);
            const float* n = fr.units + 4 * static_cast<std::size_t>(fr.normal[i]);
            row[u] = Shaded{q, n[0] * m, n[1] * m, n[2] * m};
        } else {
            row[u] = Shaded{q, 0.0f, 0.0f, 0.0f};
        }
    }
}

// The scanline skeleton of post-classification (templated on the mode like scanline<> above):
// fold sample plane `pl` into intermediate scanline y. The cell row under the plane's v is
// walked run by run of visible cells; for the live pixels whose sample falls in a run, the
// voxels they read (two scanlines of each of the two slices) are gathered into the scratch
// rows and every pixel takes the trilinear sample at (u, v, w) of its sheared ray.
template <typename M>
void post_scanline(const Frame& fr, Scratch<Shaded>& sc, const Frame::Plane& pl, int y,
                   double a_u, double a_v, double b, double c, int x_lo, int x_hi,
                   typename M::Pixel* img, int* links) {
    const ShearWarpFactorization& f = fr.f;
    const int nu = f.frame.n[0], nv = f.frame.n[1];
    const double v = a_v * y + c;
    if (v < ShearWarpFactorization::box_lo(nv) - kEdge ||
        v > ShearWarpFactorization::box_hi(nv) + kEdge) {
        return;
    }
    int vc;
    float fv;
    cell_coord(v, nv, vc, fv);
    const CellSlab& slab = fr.cells->slabs[static_cast<std::size_t>(pl.wc)];
    const std::uint32_t p0 = slab.row_runs[static_cast<std::size_t>(vc)];
    const std::uint32_t p1 = slab.row_runs[static_cast<std::size_t>(vc) + 1];
    if (p0 == p1) return;

    // Volume index of voxel u = 0 of the four voxel scanlines: (vc, vc + 1) of slices wa, wb.
    const std::size_t sv = fr.stride[1], sw = fr.stride[2];
    const int v1 = nv > 1 ? vc + 1 : vc;
    const std::size_t bases[4] = {vc * sv + pl.wa * sw, v1 * sv + pl.wa * sw,
                                  vc * sv + pl.wb * sw, v1 * sv + pl.wb * sw};
    Shaded* rows[4];
    for (int r = 0; r < 4; ++r) rows[r] = sc.row[r].data() + 1;
    const typename M::Correction corr = M::correction(fr, v, pl.w, pl.half);
    const float t = pl.t;
    const float w00 = (1 - t) * (1 - fv), w01 = (1 - t) * fv, w10 = t * (1 - fv), w11 = t * fv;
    const double inv_a = 1.0 / a_u;
    const bool clip = fr.clip->active;
    for (std::uint32_t p = p0; p < p1; p += 2) {
        const int c0 = slab.runs[p], c1 = slab.runs[p + 1];
        // Pixels whose sample can fall in cells [c0, c1) (one more either side for rounding;
        // the per-pixel cell test below decides).
        const int xs = std::max(x_lo, ifloor((c0 - b) * inv_a));
        const int xe = std::min(x_hi, ifloor((c1 + 1 - b) * inv_a) + 2);
        if (xs >= xe) continue;
        M::live(links, xs, xe, [&](int ls, int le) {
            int ca, cb;
            float fu;
            cell_coord(a_u * ls + b, nu, ca, fu);
            cell_coord(a_u * (le - 1) + b, nu, cb, fu);
            ca = std::max(ca, c0);
            cb = std::min(cb, c1 - 1);
            if (ca > cb) return;
            // The voxels these pixels read: cells ca .. cb and their right neighbours.
            const int ub = std::min(cb + 2, nu);
            for (int r = 0; r < 4; ++r) gather_post<M>(fr, bases[r], ca, ub, rows[r]);
            for (int x = ls; x < le; ++x) {
                const double u = a_u * x + b;
                int cu;
                cell_coord(u, nu, cu, fu);
                if (cu < ca || cu > cb) continue;
                if (clip && !fr.clip->keeps(f.frame, u, v, pl.w)) continue;
                const float g = 1.0f - fu;
                const Shaded s = w00 * (g * rows[0][cu] + fu * rows[0][cu + 1]) +
                                 w01 * (g * rows[1][cu] + fu * rows[1][cu + 1]) +
                                 w10 * (g * rows[2][cu] + fu * rows[2][cu + 1]) +
                                 w11 * (g * rows[3][cu] + fu * rows[3][cu + 1]);
                M::fold(fr, corr, img, links, x, s, u);
            }
        });
    }
}

// Range of intermediate pixels x whose sample u = a x + b lies in the box of n voxels.
inline void pixel_range(double a, double b, int n, int width, int& x_lo, int& x_hi) {
    x_lo = std::max(0, static_cast<int>(std::ceil((ShearWarpFactorization::box_lo(n) - kEdge - b) / a)));
    x_hi = std::min(width, static_cast<int>(std::floor((ShearWarpFactorization::box_hi(n) + kEdge - b) / a)) + 1);
}

// Work each worker of composite_bands does before its first band, on its own copy of the
// frame (the shading tables: each worker fills its own copy, so no band waits for another
// worker and none reads table lines another core has just written; the copies are equal,
// so which worker composites a band does not change a byte).
struct WorkerSetup {
    void (*call)(const void*, int worker, ShearWarp::Frame& frame) = nullptr;
    const void* ctx = nullptr;
    template <typename F>
    static WorkerSetup of(const F& f) {
        return {[](const void* c, int worker, ShearWarp::Frame& frame) {
                    (*static_cast<const F*>(c))(worker, frame);
                },
                &f};
    }
};

// All slices front to back into the intermediate scanlines of every band: bands of kBand
// scanlines handed out dynamically (Lacroute 1995); each band owns its rows of `img` (cleared
// to `init`) and, for composite, its opaque-pixel links. A scanline depends only on itself.
template <typename M, bool Unit>
void composite_bands(const Frame& fr, std::vector<Scratch<typename M::Row>>& scratch,
                     typename M::Pixel* img, typename M::Pixel init, int* link_base,
                     int threads, const WorkerSetup* setup = nullptr) {
    const ShearWarpFactorization& f = fr.f;
    const int iw = f.width, ih = f.height, nu = f.frame.n[0], nw = f.frame.n[2];
    constexpr bool kLinks = std::is_same<typename M::Pixel, Shaded>::value;
    // Pre-classification visits the slices, post-classification the sample planes: each
    // one's slice map and pixel range, the same for every band, computed once (into the
    // calling thread's table, grown and never shrunk, which the workers read).
    struct Step {
        Frame::Plane pl;
        int w, x_lo, x_hi;
        double a_u, a_v, b, c;
    };
    const int steps = M::kPost ? fr.planes : nw;
    thread_local std::vector<Step> step_table;
    if (step_table.size() < static_cast<std::size_t>(steps)) step_table.resize(static_cast<std::size_t>(steps));
    for (int step = 0; step < steps; ++step) {
        Step& st = step_table[static_cast<std::size_t>(step)];
        st.w = f.forward ? step : nw - 1 - step;
        st.pl = Frame::Plane{};
        if constexpr (M::kPost) st.pl = fr.plane(step);
        f.slice_map(M::kPost ? st.pl.w : static_cast<double>(st.w), st.a_u, st.a_v, st.b, st.c);
        pixel_range(st.a_u, st.b, nu, iw, st.x_lo, st.x_hi);
    }
    const Step* table = step_table.data();
    // The links of a scanline with no opaque pixel (l[x] = x), copied into every band's rows
    // (a memcpy instead of a loop storing one int at a time).
    thread_local std::vector<int> identity;
    if (kLinks && identity.size() < static_cast<std::size_t>(iw) + 1) {
        identity.resize(static_cast<std::size_t>(iw) + 1);
        for (std::size_t x = 0; x < identity.size(); ++x) identity[x] = static_cast<int>(x);
    }
    const int* no_links = identity.data();
    const long bands = (ih + kBand - 1) / kBand;
    // A band of the frame `wfr` (the worker's copy when there is a WorkerSetup: only its
    // shading tables differ from `fr`'s).
    auto run_band = [&](long band, int worker, const Frame& wfr) {
        Scratch<typename M::Row>& sc = scratch[static_cast<std::size_t>(worker)];
        const int y0 = static_cast<int>(band) * kBand, y1 = std::min(ih, y0 + kBand);
        std::fill(img + static_cast<std::size_t>(y0) * iw, img + static_cast<std::size_t>(y1) * iw,
                  init);
        if (kLinks) {
            for (int y = y0; y < y1; ++y) {
                std::memcpy(link_base + static_cast<std::size_t>(y) * (iw + 1), no_links,
                            (static_cast<std::size_t>(iw) + 1) * sizeof(int));
            }
        }
        bool done[kBand] = {};
        for (int step = 0; step < steps; ++step) {
            const Step& st = table[step];
            const int w = st.w, x_lo = st.x_lo, x_hi = st.x_hi;
            const double a_u = st.a_u, a_v = st.a_v, b = st.b, c = st.c;
            const Frame::Plane& pl = st.pl;
            // Pre-classification: the voxel rows the band's scanlines read (v grows with y)
            // store nothing in this slice: no scanline call (the row index is a prefix sum).
            bool no_voxels = false;
            if constexpr (!M::kPost) {
                const int nv = f.frame.n[1];
                const int vlo = std::max(0, ifloor(a_v * y0 + c));
                const int vhi = std::min(nv - 1, ifloor(a_v * (y1 - 1) + c) + 1);
                const auto& runs = M::rle(wfr).slices[static_cast<std::size_t>(w)].row_runs;
                no_voxels = vlo > vhi || runs[static_cast<std::size_t>(vlo)] == runs[static_cast<std::size_t>(vhi) + 1];
            }
            if (x_lo >= x_hi || no_voxels) continue;
            bool any_live = !kLinks;
            for (int y = y0; y < y1; ++y) {
                int* l = kLinks ? link_base + static_cast<std::size_t>(y) * (iw + 1) : nullptr;
                if (kLinks) {
                    // A scanline whose pixels are all opaque is finished.
                    if (done[y - y0]) continue;
                    if (find_live(l, 0) >= iw) {
                        done[y - y0] = true;
                        continue;
                    }
                    any_live = true;
                }
                if constexpr (M::kPost) {
                    post_scanline<M>(wfr, sc, pl, y, a_u, a_v, b, c, x_lo, x_hi,
                                     img + static_cast<std::size_t>(y) * iw, l);
                } else if constexpr (Unit && M::kLinks) {
                    unit_scanline<M>(wfr, w, y, a_v, b, c, x_lo, x_hi,
                                     img + static_cast<std::size_t>(y) * iw, l);
                } else {
                    scanline<M, Unit>(wfr, sc, w, y, a_u, a_v, b, c, x_lo, x_hi,
                                      img + static_cast<std::size_t>(y) * iw, l);
                }
            }
            if (!any_live) break;  // every scanline of the band is opaque
        }
    };
    if (setup == nullptr) {
        parallel_for(bands, threads, [&](long band, int worker) { run_band(band, worker, fr); });
        return;
    }
    // Each worker's copy of the frame, set up before its first band (the calling thread's
    // table, grown and never shrunk; one entry per worker parallel_for can use).
    struct WorkerFrame {
        Frame frame;
        bool ready = false;
    };
    thread_local std::vector<WorkerFrame> frames;
    const std::size_t workers = static_cast<std::size_t>(std::max(1, resolve_threads(threads)));
    if (frames.size() < workers) frames.resize(workers);
    for (std::size_t w = 0; w < workers; ++w) frames[w].ready = false;
    WorkerFrame* wf = frames.data();
    parallel_for(bands, threads, [&](long band, int worker) {
        WorkerFrame& mine = wf[worker];
        if (!mine.ready) {
            mine.frame = fr;
            setup->call(setup->ctx, worker, mine.frame);
            mine.ready = true;
        }
        run_band(band, worker, mine.frame);
    });
}

// Size every worker's scratch rows for scanlines of nu voxels (index -1 .. nu), all `blank`;
// `refill` when the blank value changed since the last frame (mip <-> minip).
template <typename Row>
void size_scratch(std::vector<Scratch<Row>>& scratch, int threads, int nu, Row blank, bool refill) {
    scratch.resize(static_cast<std::size_t>(threads));
    for (auto& s : scratch) {
        for (auto& row : s.row) {
            if (refill || row.size() < static_cast<std::size_t>(nu) + 2) {
                row.assign(static_cast<std::size_t>(nu) + 2, blank);
            }
        }
    }
}

// Unit directions of the quantized normals' cell centres (computed once).
const std::vector<float>& normal_directions() {
    static const std::vector<float> units = [] {
        std::vector<float> u(3 * static_cast<std::size_t>(kZeroNormal));
        for (int n = 0; n < kZeroNormal; ++n) decode_normal(n, u.data() + 3 * n);
        return u;
    }();
    return units;
}

// The same unit directions as three arrays (x, y, z), for the shading table's vector loop.
struct NormalsSoA {
    std::vector<float> x, y, z;
};
const NormalsSoA& normal_directions_soa() {
    static const NormalsSoA soa = [] {
        const std::vector<float>& u = normal_directions();
        NormalsSoA t;
        for (int n = 0; n < kZeroNormal; ++n) {
            t.x.push_back(u[3 * static_cast<std::size_t>(n)]);
            t.y.push_back(u[3 * static_cast<std::size_t>(n) + 1]);
            t.z.push_back(u[3 * static_cast<std::size_t>(n) + 2]);
        }
        return t;
    }();
    return soa;
}

// The same unit directions, 4 floats per normal index and a zero vector for kZeroNormal: the
// post-classified gather rebuilds gradients as direction * magnitude.
const std::vector<float>& post_units() {
    static const std::vector<float> units = [] {
        std::vector<float> u(4 * static_cast<std::size_t>(kNormalCount), 0.0f);
        for (int n = 0; n < kZeroNormal; ++n) decode_normal(n, u.data() + 4 * n);
        return u;
    }();
    return units;
}

// ln(1 - n / kAlphaTable) for n < kAlphaTable (computed once): the opacity-correction table
// of a view is then one exp per entry.
const std::vector<double>& log_transmittance() {
    static const std::vector<double> table = [] {
        std::vector<double> t(kAlphaTable);
        for (int n = 0; n < kAlphaTable; ++n) t[static_cast<std::size_t>(n)] = std::log1p(-static_cast<double>(n) / kAlphaTable);
        return t;
    }();
    return table;
}

// f(std::integral_constant<int, n>) for n in [N, 16], f(std::integral_constant<int, -1>)
// for any other n (the shading table's exponent, unrolled when small).
template <int N, typename F>
void with_exponent(int n, F&& f) {
    if constexpr (N > 16) {
        f(std::integral_constant<int, -1>{});
    } else if (n == N) {
        f(std::integral_constant<int, N>{});
    } else {
        with_exponent<N + 1>(n, f);
    }
}

// x^n for a small non-negative integer n, by squaring.
inline float ipow(float x, int n) {
    float r = 1.0f;
    while (n > 0) {
        if (n & 1) r *= x;
        x *= x;
        n >>= 1;
    }
    return r;
}

}  // namespace

void ShearWarp::render(const ViewSpec& view, const RenderParams& params,
                       float* out_premultiplied_rgba) {
    if (out_premultiplied_rgba == nullptr) throw ParameterError("output buffer is null");
    draw(view, params, out_premultiplied_rgba, nullptr);
}

void ShearWarp::render_rgba8(const ViewSpec& view, const RenderParams& params,
                             std::uint8_t* out_rgba8) {
    if (out_rgba8 == nullptr) throw ParameterError("output buffer is null");
    draw(view, params, nullptr, out_rgba8);
}

void ShearWarp::draw(const ViewSpec& view, const RenderParams& params, float* out_premultiplied_rgba,
                     std::uint8_t* out_rgba8) {
    view.validate();
    params.validate();
    if (params.mode != Mode::composite && params.mode != Mode::mip && params.mode != Mode::minip) {
        throw ParameterError(std::string("shear-warp does not support mode '") +
                             mode_name(params.mode) + "'; use composite, mip or minip");
    }
    std::lock_guard<std::mutex> lock(mutex_);
    if (!has_table_) throw RenderError("set_transfer must be called before rendering");
    const int threads = resolve_threads(params.threads);
    const double encode_before = encode_ms_;
    last_encode_ms_ = 0.0;

    // Set up the frame: factorization, encodings of the principal axis, per-frame tables.
    Frame fr;
    fr.f = factorization(view);
    fr.mode = params.mode;
    // At least the smallest positive float (a positive max_ray_opacity below it would round
    // to 0): every pixel "over" reaches then has a positive opacity, so linking at this
    // threshold is linking at 0, and a zero sample never links a pixel (the unit scanline's
    // stretches composite without testing for one).
    fr.max_opacity = std::max(static_cast<float>(params.max_ray_opacity),
                              std::numeric_limits<float>::denorm_min());
    const Clip clip(params, grid_);
    fr.clip = &clip;
    const ShearWarpFactorization& f = fr.f;
    const int axis = f.frame.axis;
    const int iw = f.width, ih = f.height, nu = f.frame.n[0];
    // The intermediate image, kept across frames (16-byte aligned: one Shaded per pixel).
    if (!workspace_) workspace_ = std::make_unique<Workspace>();
    workspace_->image.resize(static_cast<std::size_t>(iw) * ih);
    float* image = reinterpret_cast<float*>(workspace_->image.data());

    // Post-classification: sample planes per slice distance, the volume and its normals read
    // in place through the permuted strides.
    const bool post = post_classified();
    const int nw = f.frame.n[2];
    if (post) {
        fr.samples = nw > 1 ? slice_samples_for(f) : 1;
        fr.planes = nw > 1 ? (nw - 1) * fr.samples + 1 : 1;
        fr.q = grid_.data;
        fr.normal = normals_.normal.data();
        fr.magnitude = normals_.magnitude.data();
        fr.magnitude_scale = normals_.magnitude_scale;
        fr.units = post_units().data();
        const std::size_t strides[3] = {1, grid_.stride_y(), grid_.stride_z()};
        for (int a = 0; a < 3; ++a) fr.stride[a] = strides[f.frame.axes[a]];
        fr.table = &table_;
        fr.gradient_opacity = table_.has_gradient_opacity();
    }

    if (params.mode == Mode::composite) {
        if (post) fr.cells = &cells(axis, CellKind::composite, threads);
        else if (compact_records()) {
            fr.compact = &compact(axis, threads);
            fr.by_value = classifier().by_value().data();
        }
        else fr.crle = &classified(axis, threads);
        fr.reference_length = table_.reference_length();
        if (post && f.projection == Projection::parallel) {
            // Opacity correction for the plane distance (s / S), whole and half weight: the
            // transfer table corrected once per view (Sweeney & Mueller 2002 §4).
            const double step = f.sample_distance / fr.samples;
            if (step != post_step_) {
                post_tables_ = {table_.corrected(step), table_.corrected(0.5 * step)};
                post_step_ = step;
            }
            fr.post_table[0] = &post_tables_[0];
            fr.post_table[1] = &post_tables_[1];
        } else if (f.projection == Projection::parallel) {
            // Opacity correction for this view's slice distance (Lacroute & Levoy 1994 §4.3),
            // for whole slices and for the half-weight first and last slice.
            const double exponent = f.sample_distance / table_.reference_length();
            // The view changes the exponent every frame: 1 - (1 - al)^e as
            // -expm1(e ln(1 - al)) from a fixed table of logarithms, one exp per entry instead
            // of a pow (the same float after rounding). The half-weight table follows from the
            // whole one: 1 - (1 - al)^(e/2) = 1 - sqrt(1 - t) = t / (1 + sqrt(1 - t)) for
            // t = 1 - (1 - al)^e (no cancellation; a sqrt instead of a second expm1).
            const std::vector<double>& log_t = log_transmittance();
            alpha_table_.resize(2 * (kAlphaTable + 2));
            float* whole = alpha_table_.data();
            float* half = alpha_table_.data() + (kAlphaTable + 2);
            auto entry = [&](int n) {
                if (n < kAlphaTable) {
                    const double t = -std::expm1(exponent * log_t[static_cast<std::size_t>(n)]);
                    whole[n] = static_cast<float>(t);
                    half[n] = static_cast<float>(t / (1.0 + std::sqrt(1.0 - t)));
                } else {
                    whole[n] = half[n] = 1.0f;
                }
            };
            fr.alpha[0] = whole;
            fr.alpha[1] = half;
            // Compact records (no gradient opacity): a voxel's opacity is its value's
            // (Classifier), at most q_top + 1 distinct ones: correct each once here instead of
            // per gathered voxel (the same lookup, so the same floats), and compute only the
            // table entries those lookups read (for 8-bit data at most 512 of the 4097).
            if (fr.compact != nullptr) {
                const std::vector<ClassifiedVoxel>& by_value = classifier().by_value();
                Workspace& ws = *workspace_;
                ws.alpha_filled.assign(kAlphaTable + 2, 0);
                for (const ClassifiedVoxel& v : by_value) {
                    const int n = static_cast<int>(v.alpha * kAlphaScale);  // as alpha_lookup
                    for (int m = n; m <= n + 1; ++m) {
                        if (!ws.alpha_filled[static_cast<std::size_t>(m)]) entry(m);
                        ws.alpha_filled[static_cast<std::size_t>(m)] = 1;
                    }
                }
                alpha_exponent_ = -1.0;  // the table is filled only where read
                const std::size_t values = by_value.size();
                ws.alpha_direct.resize(2 * values);
                for (int h = 0; h < 2; ++h) {
                    float* d = ws.alpha_direct.data() + h * values;
                    for (std::size_t q = 0; q < values; ++q) d[q] = alpha_lookup(fr.alpha[h], by_value[q].alpha);
                    fr.alpha_direct[h] = d;
                }
            } else if (exponent != alpha_exponent_) {
                for (int n = 0; n < kAlphaTable + 2; ++n) entry(n);
                alpha_exponent_ = exponent;
            }
        } else {
            // Perspective: every ray has its own slice distance; per voxel from optical depths.
            if (depth_table_.empty()) {
                depth_table_.resize(kAlphaTable + 2);
                for (int n = 0; n <= kAlphaTable; ++n) {
                    const double al = static_cast<double>(n) / kAlphaTable;
                    // alpha 1 is opaque: exp(-30) is 1e-13, below every threshold.
                    depth_table_[n] = al >= 1.0 ? 30.0f : static_cast<float>(std::min(30.0, -std::log1p(-al)));
                }
                depth_table_[kAlphaTable + 1] = depth_table_[kAlphaTable];
            }
            fr.depth = depth_table_.data();
        }
        // Pre-classification with a uniform transfer-function colour: the colour folds into a
        // per-normal table of shaded colour at opacity 1 (Frame::shade_rgb), filled with the
        // shading table in the same pass, or alone when only the colour changed.
        const Classifier* uniform_cl = nullptr;
        if (!post && classifier().uniform_colour()) uniform_cl = &classifier();
        const bool uniform = uniform_cl != nullptr;
        float rgb[3] = {0.0f, 0.0f, 0.0f};
        std::uint32_t colour = 0;
        if (uniform) {
            const std::uint8_t* c = uniform_cl->colour();
            rgb[0] = c[0], rgb[1] = c[1], rgb[2] = c[2];
            colour = c[0] | c[1] << 8 | c[2] << 16;
        }
        // (r k / 255 + spec, g .., b .., 1) as one vector expression: lane by lane the same
        // float operations, and 0 k + (0 spec + 1) is exactly 1 in the last lane.
        const Shaded rgb_v = {rgb[0], rgb[1], rgb[2], 0.0f};
        const Shaded spec_lanes = {1.0f, 1.0f, 1.0f, 0.0f}, alpha_lane = {0.0f, 0.0f, 0.0f, 1.0f};
        auto put_rgb_of = [&](Shaded* shade_rgb, int n, float k_lit, float spec) {
            const float k = k_lit * (1.0f / 255.0f);
            shade_rgb[n] = rgb_v * k + (spec * spec_lanes + alpha_lane);
        };
        // Shading table over the quantized normals (shading.hpp's model, two-sided), rebuilt
        // when the lighting changed (every frame under a headlight): each worker of the
        // compositing region fills its own copy before its first band (WorkerSetup).
        if (!shade_valid_ || !same_lighting(shade_lighting_, params.lighting)) {
            ++shade_generation_;
            shade_lighting_ = params.lighting;
            shade_valid_ = true;
        }
        const std::uint64_t generation = shade_generation_;
        const ShadingSetup sh(params.lighting, /*specular_table=*/false);  // ours below
        // Below this |n.h| the specular term is < 1e-5 (invisible in 8 bits): skip pow().
        const float spec_cut = sh.ks > 0.0f && sh.shininess > 0.0f
                                   ? std::pow(1e-5f / sh.ks, 1.0f / sh.shininess)
                                   : 0.0f;
        const std::vector<float>& units = normal_directions();
        // The table is rebuilt every frame under a headlight: integer exponents (the usual
        // case) take a few multiplications instead of powf.
        const bool integer_shininess =
            sh.shininess >= 0.0f && sh.shininess <= 256.0f && sh.shininess == std::floor(sh.shininess);
        const int shininess_n = integer_shininess ? static_cast<int>(sh.shininess) : 0;
        const NormalsSoA& soa = normal_directions_soa();
        // Four normals at a time (the same float operations as the scalar loop below, lane by
        // lane; x^n by squaring with the same steps, unrolled for exponents up to 16): k and
        // spec interleaved into the table by two shuffles, and the uniform-colour entries as
        // four (r, g, b, 1) rows transposed from four lanes. (Copies in the lambda: the stores
        // to the tables would make every captured reference a reload.)
        typedef int Int4 __attribute__((vector_size(16)));
        const float ka = sh.ka, kd = sh.kd, ks = sh.ks, cut = spec_cut;
        const Shaded lx = Shaded{} + sh.l[0], ly = Shaded{} + sh.l[1], lz = Shaded{} + sh.l[2];
        const Shaded hx = Shaded{} + sh.h[0], hy = Shaded{} + sh.h[1], hz = Shaded{} + sh.h[2];
        const float *sx = soa.x.data(), *sy = soa.y.data(), *sz = soa.z.data();
        const float r0 = rgb[0], g0 = rgb[1], b0 = rgb[2];
        auto shade_four = [=](auto exponent, int n, float* table, Shaded* shade_rgb) {
            constexpr int kExponent = decltype(exponent)::value;  // < 0: shininess_n
            const Int4 abs_mask = Int4{} + 0x7fffffff;
            Shaded x, y, z;
            std::memcpy(&x, sx + n, sizeof x);
            std::memcpy(&y, sy + n, sizeof y);
            std::memcpy(&z, sz + n, sizeof z);
            const Shaded ndotl = reinterpret_cast<Shaded>(reinterpret_cast<Int4>(x * lx + y * ly + z * lz) & abs_mask);
            const Shaded ndoth = reinterpret_cast<Shaded>(reinterpret_cast<Int4>(x * hx + y * hy + z * hz) & abs_mask);
            const Shaded k = ka + kd * ndotl;
            Shaded r = Shaded{} + 1.0f, b = ndoth;
            for (int e = kExponent >= 0 ? kExponent : shininess_n; e > 0; e >>= 1) {
                if (e & 1) r *= b;
                b *= b;
            }
            const Shaded spec = ks > 0.0f ? (ndoth >= cut ? ks * r : Shaded{}) : Shaded{};
            const Shaded ks01 = __builtin_shuffle(k, spec, Int4{0, 4, 1, 5});
            const Shaded ks23 = __builtin_shuffle(k, spec, Int4{2, 6, 3, 7});
            std::memcpy(table + 2 * static_cast<std::size_t>(n), &ks01, sizeof ks01);
            std::memcpy(table + 2 * static_cast<std::size_t>(n) + 4, &ks23, sizeof ks23);
            if (shade_rgb != nullptr) {
                // Lane c of put_rgb_of: rgb[c] (k / 255) + (spec 1 + 0); the last lane
                // 0 k + (spec 0 + 1) is exactly 1.
                const Shaded kk = k * (1.0f / 255.0f), sp = spec * 1.0f + 0.0f, one = Shaded{} + 1.0f;
                const Shaded cr = r0 * kk + sp, cg = g0 * kk + sp, cb = b0 * kk + sp;
                const Shaded rg01 = __builtin_shuffle(cr, cg, Int4{0, 4, 1, 5});
                const Shaded b101 = __builtin_shuffle(cb, one, Int4{0, 4, 1, 5});
                const Shaded rg23 = __builtin_shuffle(cr, cg, Int4{2, 6, 3, 7});
                const Shaded b123 = __builtin_shuffle(cb, one, Int4{2, 6, 3, 7});
                shade_rgb[n] = __builtin_shuffle(rg01, b101, Int4{0, 1, 4, 5});
                shade_rgb[n + 1] = __builtin_shuffle(rg01, b101, Int4{2, 3, 6, 7});
                shade_rgb[n + 2] = __builtin_shuffle(rg23, b123, Int4{0, 1, 4, 5});
                shade_rgb[n + 3] = __builtin_shuffle(rg23, b123, Int4{2, 3, 6, 7});
            }
        };
        // The whole table (k, spec per normal; and the uniform colour's, unless null).
        auto fill_tables = [&](float* table, Shaded* shade_rgb) {
            int n = 0;
            if (sh.enabled && integer_shininess) {
                const int end = kZeroNormal / 4 * 4;
                with_exponent<0>(shininess_n, [=](auto exponent) {
                    for (int m = 0; m < end; m += 4) shade_four(exponent, m, table, shade_rgb);
                });
                n = end;
            }
            for (; n < kNormalCount; ++n) {
                float k = 1.0f, spec = 0.0f;
                if (sh.enabled) {
                    k = sh.ka + sh.kd;
                    if (n < kZeroNormal) {
                        const float* nn = units.data() + 3 * n;
                        const float ndotl = std::fabs(nn[0] * sh.l[0] + nn[1] * sh.l[1] + nn[2] * sh.l[2]);
                        const float ndoth = std::fabs(nn[0] * sh.h[0] + nn[1] * sh.h[1] + nn[2] * sh.h[2]);
                        k = sh.ka + sh.kd * ndotl;
                        spec = sh.ks > 0.0f && ndoth >= spec_cut
                                   ? sh.ks * (integer_shininess ? ipow(ndoth, shininess_n)
                                                                : std::pow(ndoth, sh.shininess))
                                   : 0.0f;
                    }
                }
                table[2 * n] = k;
                table[2 * n + 1] = spec;
                if (shade_rgb != nullptr) put_rgb_of(shade_rgb, n, k, spec);
            }
        };
        // A worker's copy of the tables, brought up to this frame's lighting and colour (the
        // copies are the same bytes: the same code on the same inputs).
        Workspace& ws = *workspace_;
        const std::size_t workers = static_cast<std::size_t>(std::max(1, resolve_threads(threads)));  // as composite_bands
        if (ws.tables.size() < workers) ws.tables.resize(workers);
        auto worker_tables = [&](int worker, Frame& wf) {
            Workspace::ShadeTables& t = ws.tables[static_cast<std::size_t>(worker)];
            if (t.generation != generation) {
                t.ks.resize(2 * static_cast<std::size_t>(kNormalCount));
                if (uniform) t.rgb.resize(kNormalCount);
                t.generation = 0;  // stays invalid if filling throws
                fill_tables(t.ks.data(), uniform ? t.rgb.data() : nullptr);
                t.generation = generation;
                t.rgb_valid = uniform;
                t.colour = colour;
            } else if (uniform && !(t.rgb_valid && t.colour == colour)) {
                t.rgb.resize(kNormalCount);  // the colour alone changed
                for (int n = 0; n < kNormalCount; ++n) {
                    put_rgb_of(t.rgb.data(), n, t.ks[2 * static_cast<std::size_t>(n)],
                               t.ks[2 * static_cast<std::size_t>(n) + 1]);
                }
                t.rgb_valid = true;
                t.colour = colour;
            }
            wf.shade = t.ks.data();
            if (uniform) wf.shade_rgb = t.rgb.data();
        };
        const WorkerSetup setup = WorkerSetup::of(worker_tables);
        const WorkerSetup* st = &setup;
        // Composite: bands of intermediate scanlines, all slices front to back per band.
        ws.links.resize(static_cast<std::size_t>(iw + 1) * ih);
        size_scratch(ws.scratch, threads, nu, Shaded{}, ws.scratch_dirty && !post);
        ws.scratch_dirty = post;
        Shaded* img = reinterpret_cast<Shaded*>(image);
        int* links = ws.links.data();
        if (post) {
            if (f.projection == Projection::perspective) {
                composite_bands<PostCompositeMode<true>, false>(fr, ws.scratch, img, Shaded{}, links, threads, st);
            } else {
                composite_bands<PostCompositeMode<false>, false>(fr, ws.scratch, img, Shaded{}, links, threads, st);
            }
        } else {
            // A uniform transfer-function colour folds into the shading table (per normal,
            // in each worker's copy when the lighting or the colour changed), so converting a
            // voxel is its opacity times one load. The mode's
            // three switches (uniform colour, compact records, the projection) and the unit
            // fast path, each a compile-time constant of the band loop.
            auto bands = [&](auto perspective, auto unit) {
                constexpr bool P = decltype(perspective)::value, U = decltype(unit)::value;
                const bool compact_rle = fr.compact != nullptr;
                if (uniform && compact_rle) composite_bands<CompositeMode<P, true, true>, U>(fr, ws.scratch, img, Shaded{}, links, threads, st);
                else if (uniform) composite_bands<CompositeMode<P, true, false>, U>(fr, ws.scratch, img, Shaded{}, links, threads, st);
                else if (compact_rle) composite_bands<CompositeMode<P, false, true>, U>(fr, ws.scratch, img, Shaded{}, links, threads, st);
                else composite_bands<CompositeMode<P, false, false>, U>(fr, ws.scratch, img, Shaded{}, links, threads, st);
            };
            using Yes = std::true_type;
            using No = std::false_type;
            if (f.projection == Projection::perspective) bands(Yes{}, No{});
            else if (f.supersample_u == 1.0 && nu > 1) bands(No{}, Yes{});
            else bands(No{}, No{});
        }
    } else {
        // mip / minip: extremum of the resampled value, classified at the end.
        Workspace& ws = *workspace_;
        const bool max = params.mode == Mode::mip;
        const float none = max ? -1.0f : std::numeric_limits<float>::infinity();
        ws.values.resize(static_cast<std::size_t>(iw) * ih);
        float* value = ws.values.data();
        const bool unit = f.projection == Projection::parallel && f.supersample_u == 1.0 && nu > 1;
        if (post) {
            fr.cells = &cells(axis, max ? CellKind::mip : CellKind::minip, threads);
            size_scratch(ws.scratch, threads, nu, Shaded{}, false);
            ws.scratch_dirty = true;
            if (max) composite_bands<PostExtremumMode<true>, false>(fr, ws.scratch, value, none, nullptr, threads);
            else composite_bands<PostExtremumMode<false>, false>(fr, ws.scratch, value, none, nullptr, threads);
        } else {
        fr.vrle = &values(axis, max, threads);
        fr.fill = max ? 0 : 65535;
        const bool refill = ws.value_scratch.empty() || ws.value_scratch[0].row[0].empty() ||
                            ws.value_scratch[0].row[0][0] != fr.fill;
        size_scratch<std::uint16_t>(ws.value_scratch, threads, nu, fr.fill, refill);
        if (max) {
            if (unit) composite_bands<ExtremumMode<true>, true>(fr, ws.value_scratch, value, none, nullptr, threads);
            else composite_bands<ExtremumMode<true>, false>(fr, ws.value_scratch, value, none, nullptr, threads);
        } else {
            if (unit) composite_bands<ExtremumMode<false>, true>(fr, ws.value_scratch, value, none, nullptr, threads);
            else composite_bands<ExtremumMode<false>, false>(fr, ws.value_scratch, value, none, nullptr, threads);
        }
        }
        // Classify the extrema with the uncorrected table, unshaded (as the ray caster does).
        parallel_for(ih, threads, [&](long y, int) {
            for (int x = 0; x < iw; ++x) {
                const std::size_t n = static_cast<std::size_t>(y) * iw + x;
                const float q = value[n];
                float* p = image + 4 * n;
                if (max ? q < 0.0f : !(q < none)) {
                    p[0] = p[1] = p[2] = p[3] = 0.0f;
                    continue;
                }
                float rgba[4];
                table_.lookup(q, rgba);
                p[0] = rgba[0] * rgba[3];
                p[1] = rgba[1] * rgba[3];
                p[2] = rgba[2] * rgba[3];
                p[3] = rgba[3];
            }
        });
    }

    last_encode_ms_ = encode_ms_ - encode_before;

    // Warp the intermediate image to the output: floats, or composed over the background row
    // by row (the same bytes as compose_rgba8 of the floats).
    if (out_rgba8 != nullptr) {
        const Compositor compositor(params.background);
        warp_image_rgba8(image, iw, ih, f.out_to_intermediate, compositor, out_rgba8, view.width,
                         view.height, prefilter_, threads);
    } else {
        warp_image(image, iw, ih, f.out_to_intermediate, out_premultiplied_rgba, view.width,
                   view.height, prefilter_, threads);
    }
}

}  // namespace shearcast
