// SPDX-License-Identifier: BSD-3-Clause
// Ray casting (Levoy 1988, "Display of Surfaces from Volume Data" §2-4; Levoy 1990,
// "Efficient Ray Tracing of Volume Data" for early ray termination and empty-space skipping).
//
// Frames. Rays are set up in voxel index space (i, j, k), where the volume is the box
// [0, n - 1] per axis between voxel centres and lines stay lines under any affine (anisotropic
// spacing, direction cosines, an uncorrected gantry tilt's shear). An axis of one voxel would
// give the box no thickness, so there the box is [-0.5, 0.5]: a single slice (one DICOM image)
// is a slab one voxel thick, seen head-on with one reference length of opacity, as
// shear-warp composites it once. With E = index_to_eye^-1
// (docs/architecture.md, "View"):
//   parallel:    o = E (x_p, y_p, 0),  d ~ E_lin (0, 0, 1)
//   perspective: o = E (0, 0, 0),      d ~ E_lin (px + .5 - w/2, py + .5 - h/2, focal)
// and d is scaled so that the ray parameter t is patient-space millimetres:
// |L d| = 1 with L the linear part of index_to_world. Samples sit on the lattice
// t = m * step (m integer) measured from the eye plane (parallel) or the eye (perspective),
// so clipping or skipping never moves a sample, only decides which samples are taken.
//
// Clipping. The ray interval is the intersection of the slabs [max(box_lo, crop_lo),
// min(box_hi, crop_hi)] per axis, the volume box as above (Kay & Kajiya 1986) and the half-spaces
// a i + b j + c k + d >= 0 of the clip planes; perspective rays also start at t >= 0.
//
// Sampling and classification. The quantized value q is interpolated trilinearly and then
// classified (post-classification, Engel et al. 2001) with a transfer table whose opacity is
// corrected once per frame for the sample distance: alpha' = 1 - (1 - alpha)^(step / ref)
// (classify.hpp). Gradients (gradient.hpp, patient space) are interpolated trilinearly from
// per-voxel records that keep each voxel's value beside its gradient, computed lazily the
// first time a frame needs them, in one of two forms:
//   packed   4 bytes: the value's 12 bits, the gradient's direction on a 127 x 127
//            octahedral grid and its length in eighth-octave steps (gradient.hpp). Shaded
//            composite and isosurface frames without gradient opacity read these for volumes
//            whose quantized values fit 12 bits (CT in HU, most MR): a sample's corners read
//            half the cache lines of the exact records, which is what a frame of a volume
//            larger than the cache waits for (a 512 x 512 x 300 CT's records: 315 MB against
//            629 MB). Each corner is decoded to (q, gx, gy, gz) and interpolated as below, so
//            the interpolation still weighs corners by their gradients' lengths; against the
//            brute-force reference the images differ by about 5e-4 on average.
//   exact    8 bytes, (q, gx, gy, gz) as int16: gradient opacity (whose factor depends on the
//            gradient's length) and volumes with larger values. A shaded sample reads one
//            16-byte corner pair per (y, z) corner and interpolates value and gradient as one
//            4-wide vector (SSE2, the x86-64 baseline; a scalar loop elsewhere, the same
//            arithmetic). On CPUs with AVX2 (detected at run time; the build itself targets
//            any x86-64) the single-ray march interpolates two corner pairs per 8-wide vector.
// Every path does the same float operations lane by lane (no FMA), so packets and single
// rays give bit-identical images for either form.
//
// Modes (one ray-march skeleton, templated on the mode; dispatched once per frame):
//   composite   front-to-back "over" in premultiplied colour (Levoy 1988 §4; Porter & Duff
//               1984): C += (1 - A) a c,  A += (1 - A) a; shaded with Phong (shading.hpp);
//               early ray termination once A >= max_ray_opacity (default 0.95).
//   mip, minip  the maximum (minimum) of the interpolated value along the ray, classified
//               afterwards with the *uncorrected* table: colour and alpha of the transfer
//               function at that value, unshaded; the per-reference-length opacity becomes
//               the pixel's alpha. Rays that miss the volume are transparent.
//   average     the mean interpolated value along the ray inside the clipped volume, classified
//               like mip (a radiograph-like projection).
//   isosurface  the first sample with q >= iso_value; the crossing is refined by linear
//               interpolation between it and the previous sample, shaded with the gradient
//               there, coloured by the transfer function at iso_value, alpha 1. A ray whose
//               first sample is already >= iso_value hits at its entry (a cut face).
//
// Empty-space skipping (Levoy 1990 §3, with a flat grid of min-max blocks instead of an
// octree). Blocks of K_x x K_y x K_z voxels carry the min and max of q over the block dilated
// by one voxel (stats.hpp), so any trilinear sample at a position x with
// block * K - 1 <= x < (block + 1) * K per axis only interpolates values in [min, max]. K is
// about kBlock voxels of the smallest spacing along every axis, a power of two (so the block
// of a position is an exact product): 4 x 4 x 1 on a 0.45 x 0.45 x 5 mm CT, where cubes of 8
// voxels were 40 mm deep and a ray near the skull sampled most of them in vain. Each block is marked visible when the table can give that range a non-zero
// alpha (composite; alpha' = 0 exactly when alpha = 0, so the uncorrected table decides and
// the step does not matter) or when max >= iso_value (isosurface), and the chessboard
// distance to the nearest visible block is computed; both are kept across frames until the
// table, the mode or the iso value changes (a few ms per frame on 512^3). The march jumps over
// invisible blocks by whole steps of the sample lattice, so skipping changes speed, never the
// picture. From a block it samples or one next to a visible block, it walks on block by
// block along the ray (a 3D DDA, Amanatides & Woo 1987), sampling or skipping each, until a
// block far from visible ones (distance >= 2) hands it back to a cube jump. MIP (MinIP) skips blocks whose max (min) cannot beat the running extremum, which
// again never changes the result; average never skips.
//
// Ray intervals (parallel frames that skip by visibility: composite and isosurface). Once
// per frame, boxes around the boundary blocks (visible blocks next to a block that is not
// visible; two blocks per box edge along the finer axes) are projected onto the image
// (object order): each pixel gets the t range [enter, exit] of the boxes whose bounding
// rectangle holds its ray, which covers every point where its ray is in a visible block,
// unless the ray starts (ends) inside one. A ray whose first (last) sample lies far from
// visible blocks (distance >= 2) starts (ends) at the first (last) sample of its own
// lattice inside [enter, exit] widened by a sample, so no sample moves and none that can be
// visible is dropped; a ray with an empty interval is transparent without marching.
//
// Packets (composite frames, with or without gradient opacity, and MIP / MinIP, on CPUs with
// AVX2). The rays of 4 x 2 neighbouring pixels are marched together, one sample of each per
// step, one ray per lane of 8-wide vectors (the corners, table entries and specular terms
// gathered); on CPUs with AVX-512 (F, DQ, BW, VL), the rays of 4 x 4 pixels in 16-wide
// vectors with masks in mask registers, which halves the instructions per sample
// (raycast_packets.inc in src/ holds the marches once for both widths; set_packet_lanes
// below). Every ray of a frame samples the same lattice t = m * step, so the lanes' sample
// indices differ by constants. Each lane does the float operations of the single-ray march
// in the same order and stops where it stops, so the images are bit-identical to it (a
// native test compares every pixel of both widths with render_pixel, which marches
// one ray). Skipping in a packet: a step samples only the lanes whose sample lies in a
// visible block (the samples in other blocks are transparent, whichever of them are taken),
// and a step where every lane is far from visible blocks jumps to the nearest of the lanes'
// cube exits. Square packets keep the lanes' rays close together, so more of them sample in
// the same step (rows of 8 pixels were no faster than single rays at 256^2). MIP and MinIP
// packets sample the lanes whose block can still change their extremum and classify each
// lane's projection at the end (march_extremum).
//
// Threads. The image is cut into kTile x kTile tiles handed out by parallel_for; each pixel
// depends only on its own ray, so images are bit-identical for any thread count. Nothing is
// allocated per ray or per sample. Marching is bound by memory latency (pixels are often
// more than a voxel apart, so each sample touches fresh cache lines): the single-ray march
// prefetches the cell eight samples ahead, packets the lanes' cells three steps ahead.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include "shearcast/classify.hpp"
#include "shearcast/gradient.hpp"
#include "shearcast/math.hpp"
#include "shearcast/render_params.hpp"
#include "shearcast/view.hpp"
#include "shearcast/volume.hpp"

namespace shearcast {

// The packet width of composite, MIP and MinIP frames (packets are built with GCC; other
// compilers march one ray at a time, simd.hpp): 0 (the default) chooses per frame
// (raycast.cpp, packet_lanes: 16 lanes where the CPU has AVX-512, 8 for composite frames
// whose rays lie far apart in a volume larger than the caches, 8 with AVX2 alone); 1 (one
// ray at a time, as render_pixel), 8 or 16 (16 falls back to 8 without AVX-512) fix it.
// Images are the same for every width; tests and benchmarks set it to compare the paths.
// Returns the previous setting; throws ParameterError for another value. Process-wide, read
// once per frame.
int set_packet_lanes(int lanes);

class RayCaster {
  public:
    // Min-max block edge (voxels) along the axes of the smallest spacing; along an axis of
    // spacing s the edge is the largest power of two <= kBlock * smallest / s (at least 1),
    // so blocks are about as long in millimetres along every axis.
    static constexpr int kBlock = 4;
    static constexpr int kTile = 16;  // image tile edge, pixels
    // Blocks per box of boundary blocks along axes of about kBlock voxels of the smallest
    // spacing (raycast.cpp, ray intervals).
    static constexpr int kGroup = 2;

    // `grid` is not copied: its data must outlive the caster. Builds the min-max blocks
    // (one pass over the volume). Throws VolumeError for an unusable grid or a singular
    // affine, ParameterError for a non-positive value_scale.
    RayCaster(VolumeGrid grid, Affine3 index_to_world, double value_scale, int threads = 0);
    ~RayCaster();
    RayCaster(const RayCaster&) = delete;
    RayCaster& operator=(const RayCaster&) = delete;

    // Copy the transfer table used by the next frames.
    void set_transfer(const TransferTable& table);

    // Render `view` into `out_premultiplied_rgba` (height x width x 4 floats, premultiplied
    // RGBA, rows top to bottom). Throws ParameterError for bad parameters and RenderError
    // when no transfer table is set. Calls on one caster are serialized; separate casters
    // render concurrently.
    void render(const ViewSpec& view, const RenderParams& params, float* out_premultiplied_rgba);

    // Render `view` straight to `out_rgba8` (height x width x 4 bytes): the frame composed
    // over params.background, byte for byte compose_rgba8 of render()'s floats, each tile
    // composed by the thread that rendered it while its floats are in cache (they go to a
    // scratch image kept across frames). Throws as render().
    void render_rgba8(const ViewSpec& view, const RenderParams& params, std::uint8_t* out_rgba8);

    // Render the single pixel (px, py) of `view` into out[4], exactly as render() would
    // (for debugging one ray).
    void render_pixel(const ViewSpec& view, const RenderParams& params, int px, int py,
                      float out[4]);

    // Compute the per-voxel records the current transfer table's shaded frames read now
    // (otherwise done by the first frame that needs them): the value-normal records, or the
    // (value, gradient) records when the table has gradient opacity.
    void prepare_gradients(int threads = 0);

    // Bytes of acceleration structures: min-max blocks, their visibility and the per-voxel
    // records (gradient_bytes: 4 bytes per voxel for the value-normal records, 8 for the
    // (value, gradient) records of gradient opacity; each built when a frame first needs it).
    std::size_t memory_bytes() const;
    std::size_t gradient_bytes() const;

    const VolumeGrid& grid() const { return grid_; }

    // Everything one frame's rays read (an implementation detail of raycast.cpp).
    struct Frame;
    // A box of min-max blocks: block coordinates per axis, inclusive (see boundary_boxes_).
    struct BlockBox {
        std::int32_t lo[3], hi[3];
    };
    // A box's pixels (inclusive; empty when x0 > x1 or y0 > y1) and its range of t.
    struct PixelRect {
        int x0, x1, y0, y1;
        float t0, t1;
    };

  private:
    void setup_frame(const ViewSpec& view, const RenderParams& params, Frame& f);
    // render() and render_rgba8(): `out` always (floats), `out8` when the tiles are composed
    // to bytes.
    void draw(const ViewSpec& view, const RenderParams& params, float* out, std::uint8_t* out8);
    void ensure_gradients(int threads);
    void ensure_packed(int threads);

    VolumeGrid grid_;
    Affine3 index_to_world_;
    double value_scale_ = 1.0;
    TransferTable table_;
    bool has_table_ = false;
    int bx_ = 0, by_ = 0, bz_ = 0;               // block grid
    int block_[3] = {kBlock, kBlock, kBlock};    // block edge per axis (x, y, z), voxels
    std::vector<std::uint16_t> block_min_, block_max_;
    std::vector<std::uint8_t> block_distance_;   // distance to a visible block, see below
    // Boxes around the visible blocks that have a block that is not visible among their 26
    // neighbours (the grid's outside counts as visible), one per group of group_ blocks
    // ([0]) and of twice that ([1], for frames where blocks are small in the image): a ray
    // enters and leaves the visible blocks through these (ray intervals, raycast.cpp).
    // Computed with block_distance_.
    std::vector<BlockBox> boundary_boxes_[2];
    int group_[3] = {1, 1, 1};
    double block_mm_ = 1.0;  // kBlock x the smallest spacing: about a block's edge, mm
    // Per-frame scratch of parallel frames: each pixel's interval [enter, exit] of the ray
    // parameter covering its visible blocks (ray_intervals in raycast.cpp).
    std::vector<float> enter_, exit_;
    std::vector<PixelRect> rects_;
    std::vector<float> float_image_;  // render_rgba8's floats (grown, never shrunk)
    // What block_distance_ was computed for: it is kept across frames until the table, the
    // kind of mode (composite or isosurface) or the iso value changes.
    struct VisibilityKey {
        std::uint64_t table = 0;  // table_generation_
        Mode mode = Mode::composite;
        float iso = 0.0f;
        bool operator==(const VisibilityKey& o) const {
            return table == o.table && mode == o.mode && iso == o.iso;
        }
    };
    std::uint64_t table_generation_ = 0;         // bumped by set_transfer
    struct Corrected;                            // the table corrected for a step (raycast.cpp)
    std::unique_ptr<Corrected> corrected_;       // the last frames' one
    bool has_visibility_ = false;
    VisibilityKey visibility_key_;
    std::unique_ptr<GradientField> gradients_;   // lazily computed: gradient opacity
    std::unique_ptr<PackedGradientField> packed_;  // lazily computed: other shaded frames
    bool packable_ = false;  // the quantized values fit the packed records (<= kPackedMaxValue)
    std::mutex mutex_;                           // serializes frames and the lazy gradients
};

}  // namespace shearcast
