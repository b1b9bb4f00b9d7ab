// SPDX-License-Identifier: BSD-3-Clause
// Shear-warp volume rendering (Lacroute & Levoy, SIGGRAPH 1994; Lacroute's thesis,
// Stanford CSL-TR-95-678; Lacroute 1995 for the multiprocessor version).
//
// Factorization (paper §3, thesis §2.2-2.3). With M = view.index_to_eye (voxel index ->
// eye space, already including the volume's affine, so anisotropic spacing, direction and
// an uncorrected tilt fold in) the viewing transformation is factored as
//     M_view = M_warp * M_shear * P
// P permutes the index axes (i, j, k) to (u, v, w) with w the principal viewing axis (the
// index axis most parallel to the rays in index space, so |du/dw|, |dv/dw| <= 1) and u, v as in
// rle.hpp. M_shear maps slice w to the intermediate image, the plane w = w_ref of the front
// slice, along the rays; intermediate pixel (X, Y) is the ray through the plane point
// (x, y, w_ref) = (x_min + X / S, y_min + Y / S, w_ref), S the supersampling factor.
//   parallel:    d = M_lin^-1 (0, 0, 1) in index space, permuted; per slice a shear and a
//                translation:  u = x + (w - w_ref) d_u / d_w,  v = y + (w - w_ref) d_v / d_w.
//   perspective: rays leave the eye E = M^-1 (0, 0, 0) (index space, permuted); slice w is
//                scaled about E as well as translated (thesis §2.3):
//                u = E_u + (x - E_u) / s(w),  s(w) = (w_ref - E_w) / (w - E_w)  in (0, 1].
// Either way a slice is sampled at u(X) = a(w) X + b(w), v(Y) = a(w) Y + c(w): one affine map
// per slice, the same for every scanline. M_warp maps (X, Y) to output pixels: the point
// above is mapped by M and then projected (divided by eye z for perspective), a 2D affine
// (parallel) or projective (perspective) map, inverted for the warp (warp.hpp).
// Slices are visited front to back: increasing w when d_w > 0 (parallel) or E_w < 0
// (perspective), decreasing otherwise (views from behind). Exactly along an axis the shear is
// zero; at the 45-degree boundaries |shear| = 1 and the lowest axis index wins the tie.
//
// Compositing (paper §4). Per intermediate scanline Y and slice w the two voxel scanlines
// floor(v) and floor(v) + 1 of the run-length encoding are walked; each intermediate pixel
// takes the bilinear combination of its 4 voxels of the slice (weights from the fractional
// parts of u(X), v(Y)), shaded through a per-frame table over the quantized normals
// (shading.hpp's Phong model) and opacity-corrected for the sample distance between slices
// along the ray, s = |M_lin d| / |d_w| mm:  alpha' = 1 - (1 - alpha)^(h s / reference_length).
// Parallel: one s per view, a per-frame table. Perspective: s depends on the ray, so each voxel
// gets the s of the ray through it, exp(-h s/ref * tau) from a per-frame table of optical
// depths tau = -ln(1 - alpha). h is the slab weight: the volume is the box [0, n - 1] between
// voxel centres (as for the ray caster), so the first and last slice each stand for half a
// slice distance (h = 1/2) and the others for a whole one; n = 1 is a slab one voxel thick
// (h = 1).  Front-to-back "over":
// C += (1 - A) c,  A += (1 - A) a.  Transparent runs are skipped; a pixel whose A reaches
// max_ray_opacity is opaque and joins a path-compressed link chain (union-find) so later
// slices jump over opaque spans, and voxel runs that only feed opaque pixels are never touched
// (early ray termination, paper §4.2). mip/minip keep the max/min of the bilinearly
// resampled value and classify it at the end with the uncorrected table, unshaded, as the ray
// caster does; their encodings store values (rle.hpp).
//
// Threads (Lacroute 1995): intermediate scanline bands are handed out dynamically with
// parallel_for; a scanline depends only on itself, so images are bit-identical for any
// thread count and any band size.
//
// Post-classification (Sweeney & Mueller, "Shear-Warp Deluxe: The Shear-Warp Algorithm
// Revisited", VisSym 2002, §3-4): instead of compositing pre-classified voxels one sample per
// slice, S sample planes per slice distance are composited (w = w_ref + p / S along the
// traversal, p = 0 .. (nw - 1) S). A sample of plane p between slices w_a and w_b (fraction t)
// interpolates the quantized value and the gradient (reconstructed from the quantized normal
// and magnitude) bilinearly in both slices at the sheared ray's (u, v) and linearly between
// them (trilinear along the ray, as the ray caster samples), then classifies the value through
// the transfer table (opacity corrected for the plane distance s / S; the first and last plane
// weigh half), shades it with the same Phong model (the interpolated gradient quantized to a
// normal index of the per-frame shading table) and composites it front to back. Transparent
// regions are skipped with cell runs (rle.hpp): a cell whose 8 corners' value range is
// invisible is never sampled; early ray termination uses the same opaque-pixel links. mip and
// minip take the extremum over the same interpolated samples.
//
// Clipping. The crop box and clip planes (index space) remove voxels: per voxel scanline the
// kept voxels are one interval of u, intersected with the runs.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "shearcast/classify.hpp"
#include "shearcast/gradient.hpp"
#include "shearcast/math.hpp"
#include "shearcast/render_params.hpp"
#include "shearcast/rle.hpp"
#include "shearcast/view.hpp"
#include "shearcast/volume.hpp"
#include "shearcast/warp.hpp"

namespace shearcast {

// The factorization of one view (see the header comment).
struct ShearWarpFactorization {
    Projection projection = Projection::parallel;
    AxisFrame frame;          // principal axis and permutation
    bool forward = true;      // slices visited with increasing w
    int w_ref = 0;            // the front slice: the intermediate image's plane
    // S_u, S_v: intermediate pixels per voxel at w_ref along u (X) and v (Y); different when
    // the automatic choice supersamples only the coarse in-slice axis of thick-slice data.
    double supersample_u = 1.0, supersample_v = 1.0;
    double shear_u = 0.0, shear_v = 0.0;  // parallel: d_u / d_w, d_v / d_w
    Vec3 eye{};               // perspective: the eye in permuted index coordinates (u, v, w)
    double x_min = 0.0, y_min = 0.0;      // plane coordinates of intermediate pixel (0, 0)
    int width = 0, height = 0;            // intermediate image
    double sample_distance = 1.0;         // mm between consecutive slices along the (central) ray
    Vec3 step_u{}, step_v{}, step_w{};    // eye-space mm per index step along u, v, w
    Homography out_to_intermediate;       // the inverse warp

    // The volume box along a permuted axis of n voxels: [0, n - 1] between voxel centres, and
    // [-0.5, 0.5] for n = 1 (a single slice is a slab one voxel thick, as for the ray caster).
    static double box_lo(int n) { return n > 1 ? 0.0 : -0.5; }
    static double box_hi(int n) { return n > 1 ? n - 1.0 : 0.5; }

    // Slice w is sampled at u = a_u X + b, v = a_v Y + c (w fractional for the interpolated
    // sample planes of post-classification).
    void slice_map(double w, double& a_u, double& a_v, double& b, double& c) const;

    // mm along the ray from the slice w to the next one, for the ray through the index point
    // (u, v, w) of slice w (parallel: the same for every ray).
    double slice_distance(double u, double v, int w) const;
};

// Factor `view` for a volume of grid's size with S_u = supersample_u, S_v = supersample_v.
// Throws ParameterError for a perspective eye inside the volume, a volume not entirely in
// front of the eye, or an intermediate image larger than 16384 pixels per side.
ShearWarpFactorization factor_view(const VolumeGrid& grid, const ViewSpec& view,
                                   double supersample_u, double supersample_v);
inline ShearWarpFactorization factor_view(const VolumeGrid& grid, const ViewSpec& view,
                                          double supersample) {
    return factor_view(grid, view, supersample, supersample);
}

// The automatic supersampling (supersample = 0) of `view`: per in-slice axis, enough
// intermediate pixels that one is no coarser than the output pixel along that axis and no
// coarser than the volume's smallest spacing (so the 5 mm rows of thick-slice CT are resampled
// at the in-plane spacing before compositing instead of being magnified by the warp), each
// factor in [1, kMaxAutoSupersample].
constexpr double kMaxAutoSupersample = 8.0;
void auto_supersample(const VolumeGrid& grid, const ViewSpec& view, double& supersample_u,
                      double& supersample_v);

// Classification: "pre" (classified voxels, one sample per slice: Lacroute & Levoy 1994),
// "post" (interpolated sample planes classified per sample: Sweeney & Mueller 2002) or
// automatic: post when the volume's largest spacing is at least kAutoPostAnisotropy times its
// smallest (thick-slice data, where one sample per slice under-samples a sharp ramp along the
// ray), else pre.
enum class Classification { pre, post, automatic };
constexpr double kAutoPostAnisotropy = 2.5;
// slice_samples "auto": per view, enough sample planes that they are no further apart than the
// volume's smallest spacing (as auto_supersample does in-slice), at least 2 (Sweeney & Mueller
// 2002 §4: one plane per slice under-samples a sharp transfer function), at most 4.
constexpr int kMinAutoSliceSamples = 2;
constexpr int kMaxSliceSamples = 4;
const char* classification_name(Classification c);
// Throws ParameterError listing the choices for anything but "pre", "post", "auto".
Classification parse_classification(const std::string& name);

class ShearWarp {
  public:
    // `grid` is not copied: its data must outlive the renderer. Computes the gradients
    // (view- and transfer-function-independent). Throws VolumeError for an unusable grid or
    // a singular affine, ParameterError for a bad value_scale.
    ShearWarp(VolumeGrid grid, Affine3 index_to_world, double value_scale, int threads = 0);
    ~ShearWarp();
    ShearWarp(const ShearWarp&) = delete;
    ShearWarp& operator=(const ShearWarp&) = delete;

    // Copy the transfer table and drop the encodings (rebuilt lazily, per axis, on the next
    // frames that need them).
    void set_transfer(const TransferTable& table);

    // Build the encodings now (composite: all three classified ones; mip/minip: value ones).
    void prepare(Mode mode, int threads = 0);

    // Render into `out_premultiplied_rgba` (height x width x 4 floats). Throws
    // ParameterError for bad parameters or modes other than composite, mip and minip,
    // RenderError when no transfer table is set. Calls on one renderer are serialized.
    void render(const ViewSpec& view, const RenderParams& params, float* out_premultiplied_rgba);

    // Render straight to `out_rgba8` (height x width x 4 bytes): the frame composed over
    // params.background, byte for byte compose_rgba8 of render()'s floats, with the
    // compositing fused into the warp (no float image is written). Throws as render().
    void render_rgba8(const ViewSpec& view, const RenderParams& params, std::uint8_t* out_rgba8);

    // Intermediate-image supersampling S (intermediate pixels per voxel, both in-slice axes):
    // 1 is the classic algorithm; > 1 for high-resolution output; 0 (the default) = automatic
    // and anisotropic, per view and in-slice axis (auto_supersample above).
    double supersample() const { return supersample_; }
    void set_supersample(double s);

    // Classification (see Classification above; default automatic) and sample planes per
    // slice distance for post-classification (1 .. 4, 0 = automatic, per view: see
    // kMinAutoSliceSamples).
    // Setters throw ParameterError for other values.
    Classification classification() const { return classification_; }
    void set_classification(Classification c);
    int slice_samples() const { return slice_samples_; }
    void set_slice_samples(int n);
    // What frames use now: post-classified or not, and the sample planes per slice distance
    // of a view's factorization (1 for pre-classification).
    bool post_classified() const;
    int slice_samples_for(const ShearWarpFactorization& f) const;
    // Largest spacing over smallest (the automatic rule's measure).
    double anisotropy() const { return anisotropy_; }

    // Warp prefilter (area sampling when the intermediate image is larger than the output).
    bool prefilter() const { return prefilter_; }
    void set_prefilter(bool on) { prefilter_ = on; }

    // Bytes of acceleration structures: normals and encodings.
    std::size_t memory_bytes() const;
    // Bytes of the encodings of one axis (0 when not built): classified + value encodings.
    std::size_t encoding_bytes(int axis) const;
    std::size_t gradient_bytes() const { return normals_.bytes(); }
    // Milliseconds spent on gradients and normals (construction) and on encodings since
    // set_transfer.
    double gradient_ms() const { return gradient_ms_; }
    double encode_ms() const { return encode_ms_; }
    // Milliseconds of the last render() spent building encodings lazily (preprocessing, not
    // frame time: Renderer reports it as such).
    double last_encode_ms() const { return last_encode_ms_; }

    // The round-trip test: the classified volume the encoding of `axis` represents, and the
    // same classification computed densely (volume order, z-y-x).
    std::vector<ClassifiedVoxel> decode_classified(int axis);
    std::vector<ClassifiedVoxel> classify_dense_volume();
    // Values stored by the mip (max = true) or minip encoding of `axis`; missing = fill.
    std::vector<std::uint16_t> decode_values(int axis, bool max, std::uint16_t fill);
    std::vector<std::uint8_t> value_mask(bool max);

    ShearWarpFactorization factorization(const ViewSpec& view) const;
    const VolumeGrid& grid() const { return grid_; }

    struct Frame;      // per-frame tables (shear_warp.cpp)
    struct Workspace;  // per-frame buffers kept across frames (shear_warp.cpp)

  private:
    // render() (floats to `out_premultiplied_rgba`) or render_rgba8() (bytes to `out_rgba8`):
    // exactly one of them is non-null.
    void draw(const ViewSpec& view, const RenderParams& params, float* out_premultiplied_rgba,
              std::uint8_t* out_rgba8);
    const ClassifiedRle& classified(int axis, int threads);
    const CompactRle& compact(int axis, int threads);
    // Whether composite frames read compact records (no gradient opacity) rather than
    // classified ones.
    bool compact_records();
    const ValueRle& values(int axis, bool max, int threads);
    const Classifier& classifier();
    const CellRuns& cells(int axis, CellKind kind, int threads);

    VolumeGrid grid_;
    Affine3 index_to_world_;
    double value_scale_ = 1.0;
    std::uint16_t q_top_ = 0;
    NormalField normals_;  // quantized normals and gradient magnitudes (rle.hpp)
    TransferTable table_;
    bool has_table_ = false;
    std::unique_ptr<Classifier> classifier_;
    // shared: the y encodings borrow the z encodings' rows (derive_encoding)
    std::shared_ptr<ClassifiedRle> classified_[3];   // with gradient opacity
    std::shared_ptr<CompactRle> compact_[3];         // without (the usual case)
    std::shared_ptr<ValueRle> values_[2][3];          // [minip, mip][axis]
    std::unique_ptr<CellRuns> cells_[3][3];           // [CellKind][axis] (post-classification)
    Classification classification_ = Classification::automatic;
    int slice_samples_ = 0;
    double anisotropy_ = 1.0;
    double min_spacing_ = 1.0;
    std::vector<TransferTable> post_tables_;          // parallel post: whole / half plane weight
    double post_step_ = -1.0;
    double supersample_ = 1.0;
    bool prefilter_ = true;
    double gradient_ms_ = 0.0, encode_ms_ = 0.0, last_encode_ms_ = 0.0;
    // Per-frame tables cached across frames with the same lighting / sample distance.
    // The lighting of the shading tables (k = ka + kd |n.l|, spec per normal; one copy per
    // worker in the workspace), and its generation, advanced when the lighting changes.
    Lighting shade_lighting_;
    bool shade_valid_ = false;
    std::uint64_t shade_generation_ = 0;
    std::vector<float> alpha_table_;   // 2 x (kAlphaTable + 2): full and half slice weight
    double alpha_exponent_ = -1.0;
    std::vector<float> depth_table_;   // kAlphaTable + 2 optical depths -ln(1 - alpha)
    std::unique_ptr<Workspace> workspace_;
    mutable std::mutex mutex_;
};

}  // namespace shearcast
