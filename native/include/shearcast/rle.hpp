// SPDX-License-Identifier: BSD-3-Clause
// Run-length encoded volumes for the shear-warp renderer (Lacroute & Levoy 1994 §4.1,
// "run-length encoded volume"; Lacroute's thesis CSL-TR-95-678 §3.3).
//
// Frames. The volume is indexed (i, j, k) = (x, y, z), i fastest in memory. For a principal
// axis c the encoding is stored in the permuted frame (u, v, w):
//     w = axis c (the slice axis), u = the smaller of the two remaining axes, v = the larger:
//     c = 0 (x): u = y, v = z;   c = 1 (y): u = x, v = z;   c = 2 (z): u = x, v = y.
// (Not the cyclic permutation of the paper: keeping u the fastest remaining memory axis makes
// building the y and z encodings cache friendly; the factorization handles any permutation.)
// A slice w holds nv voxel scanlines along u. Each scanline is a list of (skip, count) pairs:
// `skip` transparent voxels, then `count` stored voxels whose records follow one another in
// the slice's voxel array; voxels after the last pair are transparent.
//
// Two kinds of encoding:
//   * classified (composite mode): a voxel is stored when its opacity is non-zero; the record
//     holds opacity per reference length (uncorrected, gradient opacity folded in), the
//     transfer function's colour, a quantized normal (octahedral, 128 x 128, plus one index for
//     a vanishing gradient) and the gradient magnitude. Pre-classification, as in the paper.
//   * value (mip/minip): a voxel's quantized value is stored when any voxel of its 3x3x3
//     neighbourhood is "hot" (mip: q > v_lo, minip: q < v_hi, the open range of values that can
//     be visible). Every bilinear footprint that can produce a visible value then has all four
//     corners stored, so skipping the rest is exact (see docs/shear_warp.md).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "shearcast/buffer.hpp"
#include "shearcast/classify.hpp"
#include "shearcast/gradient.hpp"
#include "shearcast/volume.hpp"

namespace shearcast {

// One classified voxel (8 bytes).
struct ClassifiedVoxel {
    std::uint16_t alpha = 0;   // opacity per reference length, * 65535 (0: transparent)
    std::uint16_t normal = 0;  // octahedral normal index, kZeroNormal for no gradient
    std::uint8_t r = 0, g = 0, b = 0;  // transfer-function colour * 255
    std::uint8_t gmag = 0;     // |gradient| / max |gradient| * 255
};
static_assert(sizeof(ClassifiedVoxel) == 8, "ClassifiedVoxel must stay 8 bytes");

inline bool operator==(const ClassifiedVoxel& a, const ClassifiedVoxel& b) {
    return a.alpha == b.alpha && a.normal == b.normal && a.r == b.r && a.g == b.g &&
           a.b == b.b && a.gmag == b.gmag;
}

// One classified voxel of an encoding whose opacity depends on the value alone (a transfer
// function without gradient opacity, the usual case): its value and its normal (4 bytes).
// Opacity and colour are the Classifier's by_value()[q], so the record holds exactly what a
// ClassifiedVoxel would, in half the memory; the renderer's per-frame opacity table is then
// indexed by q instead of by the stored opacity.
struct CompactVoxel {
    std::uint16_t q = 0;       // quantized value
    std::uint16_t normal = 0;  // octahedral normal index, kZeroNormal for no gradient
};
static_assert(sizeof(CompactVoxel) == 4, "CompactVoxel must stay 4 bytes");

// Octahedral normal quantization (Meyer et al. 2010): 128 x 128 cells over the unit sphere.
constexpr int kNormalSide = 128;
constexpr int kZeroNormal = kNormalSide * kNormalSide;  // the gradient vanishes
constexpr int kNormalCount = kZeroNormal + 1;

// Index of the cell holding direction g (any length; g = 0 gives kZeroNormal). Inline: it
// runs once per voxel when the normals are built and per sample under post-classification.
inline int encode_normal(float gx, float gy, float gz) {
    const float l1 = std::fabs(gx) + std::fabs(gy) + std::fabs(gz);
    if (l1 == 0.0f) return kZeroNormal;
    float px = gx / l1, py = gy / l1;
    // Fold the lower hemisphere over the diagonals of the octahedron.
    if (gz < 0.0f) {
        const float ox = (1.0f - std::fabs(py)) * (px >= 0.0f ? 1.0f : -1.0f);
        const float oy = (1.0f - std::fabs(px)) * (py >= 0.0f ? 1.0f : -1.0f);
        px = ox;
        py = oy;
    }
    constexpr float half = kNormalSide / 2;
    const int ix = std::min(kNormalSide - 1, std::max(0, static_cast<int>((px + 1.0f) * half)));
    const int iy = std::min(kNormalSide - 1, std::max(0, static_cast<int>((py + 1.0f) * half)));
    return iy * kNormalSide + ix;
}
// Unit direction at the centre of cell `index` (< kZeroNormal).
void decode_normal(int index, float out[3]);

// Permuted frame of principal axis c: axes[0] = u, axes[1] = v, axes[2] = w (index axes).
struct AxisFrame {
    int axis = 2;
    int axes[3] = {0, 1, 2};
    int n[3] = {0, 0, 0};  // nu, nv, nw

    static AxisFrame of(const VolumeGrid& grid, int axis);
};

template <typename Voxel>
struct RleSlice {
    std::vector<std::uint32_t> row_runs;    // nv + 1: index of each row's first pair (a prefix sum)
    std::vector<std::uint32_t> row_voxels;  // nv + 1: index of each row's first stored voxel
    std::vector<std::uint16_t> runs;        // (skip, count) pairs (empty when borrowed)
    std::vector<Voxel> voxels;              // stored records (empty when borrowed)
    // 2 nv: per row [first stored voxel, one past the last stored voxel), (0, 0) when the
    // row stores none: the renderer skips a row whose pixels there are all opaque.
    std::vector<std::uint16_t> row_hull;
    // nv: where each row's pairs and records are, in runs / voxels or, for a slice whose
    // rows are another encoding's (the y encoding borrows the z encoding's), in that one's.
    // The renderer reads rows only through these.
    std::vector<const std::uint16_t*> row_run_data;
    std::vector<const Voxel*> row_voxel_data;

    int row_pairs(std::size_t v) const { return static_cast<int>(row_runs[v + 1] - row_runs[v]); }
    // Point row_run_data / row_voxel_data into this slice's own runs and voxels (once they
    // are final: no later change may reallocate them).
    void own_rows() {
        const std::size_t nv = row_runs.size() - 1;
        row_run_data.resize(nv);
        row_voxel_data.resize(nv);
        for (std::size_t v = 0; v < nv; ++v) {
            row_run_data[v] = runs.data() + row_runs[v];
            row_voxel_data[v] = voxels.data() + row_voxels[v];
        }
    }
    std::size_t bytes() const {
        return row_runs.size() * 4 + row_voxels.size() * 4 + runs.size() * 2 +
               voxels.size() * sizeof(Voxel) + row_hull.size() * 2 +
               (row_run_data.size() + row_voxel_data.size()) * sizeof(void*);
    }
};

template <typename Voxel>
struct RleVolume {
    AxisFrame frame;
    std::vector<RleSlice<Voxel>> slices;  // nw slices
    std::size_t stored = 0;               // number of stored voxels
    // The encoding whose rows this one's slices borrow (kept alive with it), or null.
    std::shared_ptr<const RleVolume> base;

    // Bytes of this encoding's own structures (a borrowed encoding's rows are its base's).
    std::size_t bytes() const {
        std::size_t b = 0;
        for (const auto& s : slices) b += s.bytes();
        return b;
    }
};

using ClassifiedRle = RleVolume<ClassifiedVoxel>;
using CompactRle = RleVolume<CompactVoxel>;
using ValueRle = RleVolume<std::uint16_t>;

// The view- and transfer-function-independent part of classification, computed once per
// volume: per voxel the quantized normal of its patient-space gradient (gradient.hpp's central
// differences) and the gradient magnitude (16 bits over the analytic bound of
// compute_gradients). 4 bytes per voxel, so the three encodings never redo the normals.
struct NormalField {
    VoxelBuffer<std::uint16_t> normal;     // octahedral index, kZeroNormal for no gradient
    VoxelBuffer<std::uint16_t> magnitude;  // |gradient| / magnitude_scale, rounded
    float magnitude_scale = 0.0f;          // value units per mm per count
    float max_magnitude = 0.0f;            // largest |gradient| that occurs
    std::uint16_t q_top = 0;               // largest quantized value of the volume

    std::size_t bytes() const { return normal.size() * 2 + magnitude.size() * 2; }
};

// Normals and magnitudes of `grid` (index_to_world: the affine's linear part). Throws like
// compute_gradients.
NormalField compute_normals(const VolumeGrid& grid, const Mat3& index_to_world, double value_scale,
                            int threads);

// Per-voxel classification: the transfer table sampled at every quantized value of the
// volume (so classifying is one load), plus gradient-dependent parts. Shared by the encoder
// and by classify_dense() (the oracle the round-trip test compares the decoded RLE with).
class Classifier {
  public:
    Classifier(const TransferTable& table, const NormalField& normals, std::uint16_t q_top);

    // Classify voxel `index` (linear, volume order) with quantized value q.
    inline ClassifiedVoxel classify(std::uint16_t q, std::size_t index) const {
        ClassifiedVoxel v = by_value_[q];
        if (v.alpha == 0) return ClassifiedVoxel{};
        const float mag = normals_.magnitude_scale * normals_.magnitude[index];
        if (gradient_opacity_) {
            const float a = alpha_[q] * table_.gradient_factor(mag);
            v.alpha = static_cast<std::uint16_t>(a * 65535.0f + 0.5f);
            if (v.alpha == 0) return ClassifiedVoxel{};
        }
        v.normal = normals_.normal[index];
        const float m = mag * gmag_scale_ + 0.5f;
        v.gmag = static_cast<std::uint8_t>(m > 255.0f ? 255.0f : m);
        return v;
    }

    // The compact record of voxel `index` (value q); false for a transparent voxel. Only
    // without gradient opacity (then classify() is by_value()[q] plus this normal and gmag).
    inline bool compact(std::uint16_t q, std::size_t index, CompactVoxel& out) const {
        if (by_value_[q].alpha == 0) return false;
        out.q = q;
        out.normal = normals_.normal[index];
        return true;
    }

    // Whether every visible value has the same colour (then a voxel's colour is colour()):
    // the renderer folds it into its per-frame shading table.
    bool uniform_colour() const { return uniform_colour_; }
    // Without gradient opacity a voxel's record is by_value()[q] plus its normal: its
    // opacity is one of these.
    bool gradient_opacity() const { return gradient_opacity_; }
    const std::vector<ClassifiedVoxel>& by_value() const { return by_value_; }
    const std::uint8_t* colour() const { return colour_; }

  private:
    const TransferTable& table_;
    const NormalField& normals_;
    bool uniform_colour_ = true;
    std::uint8_t colour_[3] = {0, 0, 0};
    std::vector<ClassifiedVoxel> by_value_;  // q -> alpha, colour (normal unset)
    std::vector<float> alpha_;               // q -> table alpha (for gradient opacity)
    bool gradient_opacity_ = false;
    float gmag_scale_ = 0.0f;
};

// Open range of visible values for value modes: a value v can have non-zero alpha only if
// v > lo (mip) and only if v < hi (minip). lo = -1 / hi = 65536 when everything may be visible;
// lo = +inf-like (65536) when nothing is visible.
struct VisibleRange {
    double lo = -1.0;
    double hi = 65536.0;
    bool any = true;
};
VisibleRange visible_range(const TransferTable& table);

// Cell runs for post-classification (Sweeney & Mueller 2002, "Shear-Warp Deluxe" §3): a cell
// is the box [i, i + 1] x [j, j + 1] x [k, k + 1] between 8 voxel centres (one voxel wide, with
// offset 0, along an axis of one voxel), the footprint of every trilinear sample inside it. A
// cell is visible when the value range [min, max] of its 8 corners can be visible: composite
// `TransferTable::any_visible(min, max)` (exact: a trilinear value lies in the corners' range),
// mip `max > lo`, minip `min < hi` (VisibleRange), so skipping invisible cells is exact.
enum class CellKind { composite = 0, mip = 1, minip = 2 };

// The visible cells of one principal axis as runs: per cell slab wc (between slices wc and
// wc + 1) and cell row vc, (first, end) pairs of visible cells along u.
struct CellSlab {
    std::vector<std::uint32_t> row_runs;  // ncv + 1: index of each row's first pair
    std::vector<std::uint16_t> runs;      // (first, end) pairs, end exclusive
};
struct CellRuns {
    AxisFrame frame;
    int nc[3] = {0, 0, 0};         // cells per permuted axis: max(n - 1, 1)
    std::vector<CellSlab> slabs;   // nc[2] slabs
    std::size_t visible = 0;       // number of visible cells

    std::size_t bytes() const {
        std::size_t b = 0;
        for (const auto& s : slabs) b += s.row_runs.size() * 4 + s.runs.size() * 2;
        return b;
    }
};
// The visible cells of axis 2 (z slabs, cell rows along x) from the volume, whose values are
// at most q_top. Threads split the slabs.
CellRuns encode_cells(const VolumeGrid& grid, const TransferTable& table, CellKind kind,
                      std::uint16_t q_top, int threads);
// Axis 0 or 1 from the z cell runs (regrouped rows for y, each z slab transposed for x), as
// derive_encoding does for voxels.
CellRuns derive_cells(const CellRuns& z, const VolumeGrid& grid, int axis, int threads);

// The classified encoding of axis 2 (z slices, scanlines along x), built from the volume.
// Threads split the slices.
ClassifiedRle encode_classified(const VolumeGrid& grid, const Classifier& classifier,
                                int threads);

// The same with compact records (classifier.gradient_opacity() must be false; throws
// RenderError otherwise): the same stored voxels, runs and hulls.
CompactRle encode_compact(const VolumeGrid& grid, const Classifier& classifier, int threads);

// The value encoding of axis 2: `keep` is a dense per-voxel mask (volume order, non-zero =
// store), typically hot_mask() below.
ValueRle encode_values(const VolumeGrid& grid, const std::vector<std::uint8_t>& keep,
                       int threads);

// The encoding of axis 0 or 1 from the axis-2 encoding `z`: the same stored voxels and
// records in the other axis's order, without classifying again. Axis 1 borrows z's rows (a y
// slice's row z is z slice z's row y: no copy; the result keeps `z` alive), axis 0 transposes
// each z slice into storage of its own. Equal to encoding that axis from the volume.
template <typename Voxel>
RleVolume<Voxel> derive_encoding(const std::shared_ptr<const RleVolume<Voxel>>& z, int axis,
                                 int threads);

// The 3x3x3 dilation of {q > range.lo} (max = true) or {q < range.hi} (max = false).
std::vector<std::uint8_t> hot_mask(const VolumeGrid& grid, const VisibleRange& range, bool max,
                                   int threads);

// Dense classification in volume order (the round-trip oracle).
std::vector<ClassifiedVoxel> classify_dense(const VolumeGrid& grid, const Classifier& classifier,
                                            int threads);

// Decode an encoding back to a dense array in volume order (transparent/missing voxels are
// ClassifiedVoxel{} / `fill`).
std::vector<ClassifiedVoxel> decode(const ClassifiedRle& rle, const VolumeGrid& grid);
// A compact encoding as the classified voxels its records stand for: by_value()[q] with the
// record's normal and the voxel's gradient magnitude (as classify() gives it).
std::vector<ClassifiedVoxel> decode(const CompactRle& rle, const VolumeGrid& grid,
                                    const Classifier& classifier);
std::vector<std::uint16_t> decode(const ValueRle& rle, const VolumeGrid& grid, std::uint16_t fill);

}  // namespace shearcast
