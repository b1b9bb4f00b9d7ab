// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/rle.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "shearcast/error.hpp"
#include "shearcast/parallel.hpp"

#if defined(__SSE2__)
#include <emmintrin.h>
#elif defined(__SSE__)
#include <xmmintrin.h>
#endif

namespace shearcast {

void decode_normal(int index, float out[3]) {
    constexpr float half = kNormalSide / 2;
    float px = (static_cast<float>(index % kNormalSide) + 0.5f) / half - 1.0f;
    float py = (static_cast<float>(index / kNormalSide) + 0.5f) / half - 1.0f;
    const float z = 1.0f - std::fabs(px) - std::fabs(py);
    if (z < 0.0f) {
        const float ox = (1.0f - std::fabs(py)) * (px >= 0.0f ? 1.0f : -1.0f);
        const float oy = (1.0f - std::fabs(px)) * (py >= 0.0f ? 1.0f : -1.0f);
        px = ox;
        py = oy;
    }
    const float inv = 1.0f / std::sqrt(px * px + py * py + z * z);
    out[0] = px * inv;
    out[1] = py * inv;
    out[2] = z * inv;
}

AxisFrame AxisFrame::of(const VolumeGrid& grid, int axis) {
    if (axis < 0 || axis > 2) {
        throw ParameterError("axis must be 0, 1 or 2, got " + std::to_string(axis));
    }
    AxisFrame f;
    f.axis = axis;
    const int dims[3] = {grid.nx, grid.ny, grid.nz};
    int slot = 0;
    for (int a = 0; a < 3; ++a) {
        if (a != axis) f.axes[slot++] = a;
    }
    f.axes[2] = axis;
    for (int s = 0; s < 3; ++s) f.n[s] = dims[f.axes[s]];
    return f;
}

NormalField compute_normals(const VolumeGrid& grid, const Mat3& index_to_world, double value_scale,
                            int threads) {
    // grad_world = value_scale * L^-T d (gradient.hpp); a magnitude is at most sqrt(3) times
    // the per-component bound, which sets the 16-bit magnitude scale.
    const GradientSetup setup = gradient_setup(grid, index_to_world, value_scale, threads);
    const double bound = std::sqrt(3.0) * setup.bound;
    const std::size_t count = grid.voxel_count();

    NormalField field;
    field.q_top = setup.q_max;
    field.magnitude_scale = static_cast<float>(bound / 65535.0);
    const float inv_scale = 1.0f / field.magnitude_scale;
    // Not zero-filled: the parallel pass below writes every voxel first (buffer.hpp).
    field.normal.allocate(count);
    field.magnitude.allocate(count);
    std::vector<float> slice_max(static_cast<std::size_t>(grid.nz), 0.0f);
    const int nx = grid.nx;
    for_each_gradient(grid, setup.m, threads,
                      [&](int k, std::size_t first, const float* gxs, const float* gys,
                          const float* gzs) {
        std::uint16_t* nrm = field.normal.data() + first;
        std::uint16_t* mag = field.magnitude.data() + first;
        float mx = 0.0f;
        int i = 0;
        // Four voxels at a time: the same float operations as encode_normal() and the scalar
        // loop below, lane by lane (IEEE division, square root and truncation are exact), so
        // the same indices and magnitudes.
        typedef float F4 __attribute__((vector_size(16)));
        typedef int I4 __attribute__((vector_size(16)));
        const I4 abs_mask = I4{} + 0x7fffffff, sign_mask = I4{} + static_cast<int>(0x80000000u);
        auto fabs4 = [&](F4 v) { return reinterpret_cast<F4>(reinterpret_cast<I4>(v) & abs_mask); };
        F4 mx4 = F4{};
        for (; i + 4 <= nx; i += 4) {
            F4 gx, gy, gz;
            std::memcpy(&gx, gxs + i, sizeof(F4));
            std::memcpy(&gy, gys + i, sizeof(F4));
            std::memcpy(&gz, gzs + i, sizeof(F4));
            F4 len = gx * gx + gy * gy + gz * gz;
#if defined(__SSE__)
            // sqrtps: the IEEE square root of each lane, as std::sqrt (which, with errno
            // semantics, the compiler does not vectorize).
            len = _mm_sqrt_ps(len);
#else
            for (int j = 0; j < 4; ++j) len[j] = std::sqrt(len[j]);
#endif
            mx4 = len > mx4 ? len : mx4;
            const F4 l1 = fabs4(gx) + fabs4(gy) + fabs4(gz);
            const I4 zero = l1 == F4{};
            const F4 safe = zero ? F4{} + 1.0f : l1;
            F4 px = gx / safe, py = gy / safe;
            // Fold the lower hemisphere: (1 - |p_other|) with the sign of p (+1 for p >= 0).
            const F4 sx = reinterpret_cast<F4>((reinterpret_cast<I4>(F4{} + 1.0f)) |
                                               ((px >= F4{}) ? I4{} : sign_mask));
            const F4 sy = reinterpret_cast<F4>((reinterpret_cast<I4>(F4{} + 1.0f)) |
                                               ((py >= F4{}) ? I4{} : sign_mask));
            const F4 ox = (1.0f - fabs4(py)) * sx, oy = (1.0f - fabs4(px)) * sy;
            const I4 lower = gz < F4{};
            px = lower ? ox : px;
            py = lower ? oy : py;
            constexpr float half = kNormalSide / 2;
            I4 ix = __builtin_convertvector((px + 1.0f) * half, I4);
            I4 iy = __builtin_convertvector((py + 1.0f) * half, I4);
            ix = ix < 0 ? I4{} : ix;
            ix = ix > kNormalSide - 1 ? I4{} + (kNormalSide - 1) : ix;
            iy = iy < 0 ? I4{} : iy;
            iy = iy > kNormalSide - 1 ? I4{} + (kNormalSide - 1) : iy;
            const I4 index = zero ? I4{} + kZeroNormal : iy * kNormalSide + ix;
            const F4 sm = len * inv_scale + 0.5f;
            const F4 sc = sm > 65535.0f ? F4{} + 65535.0f : sm;
#if defined(__SSE2__)
            // Four 16-bit stores each: the index (<= kZeroNormal) packs as int16 directly;
            // the truncated magnitude (0 .. 65535) is biased by -32768 to pack without
            // saturation and unbiased with the sign bit (the same values as the casts below).
            const __m128i idx = reinterpret_cast<__m128i>(index);
            const __m128i bias = _mm_set1_epi32(32768), flip = _mm_set1_epi16(-32768);
            const __m128i m32 = _mm_sub_epi32(_mm_cvttps_epi32(reinterpret_cast<__m128>(sc)), bias);
            _mm_storel_epi64(reinterpret_cast<__m128i*>(nrm + i), _mm_packs_epi32(idx, idx));
            _mm_storel_epi64(reinterpret_cast<__m128i*>(mag + i),
                             _mm_xor_si128(_mm_packs_epi32(m32, m32), flip));
#else
            for (int j = 0; j < 4; ++j) {
                nrm[i + j] = static_cast<std::uint16_t>(index[j]);
                mag[i + j] = static_cast<std::uint16_t>(sc[j]);
            }
#endif
        }
        for (int j = 0; j < 4; ++j) mx = std::max(mx, mx4[j]);
        for (; i < nx; ++i) {
            const float gx = gxs[i], gy = gys[i], gz = gzs[i];
            const float len = std::sqrt(gx * gx + gy * gy + gz * gz);
            mx = std::max(mx, len);
            nrm[i] = static_cast<std::uint16_t>(encode_normal(gx, gy, gz));
            const float s = len * inv_scale + 0.5f;
            mag[i] = static_cast<std::uint16_t>(s > 65535.0f ? 65535.0f : s);
        }
        float& smax = slice_max[static_cast<std::size_t>(k)];
        smax = std::max(smax, mx);
    });
    field.max_magnitude = *std::max_element(slice_max.begin(), slice_max.end());
    return field;
}

Classifier::Classifier(const TransferTable& table, const NormalField& normals, std::uint16_t q_top)
    : table_(table), normals_(normals), gradient_opacity_(table.has_gradient_opacity()) {
    by_value_.resize(static_cast<std::size_t>(q_top) + 1);
    alpha_.resize(by_value_.size());
    for (std::size_t q = 0; q < by_value_.size(); ++q) {
        float rgba[4];
        table.lookup(static_cast<float>(q), rgba);
        ClassifiedVoxel& v = by_value_[q];
        v.alpha = static_cast<std::uint16_t>(rgba[3] * 65535.0f + 0.5f);
        v.r = static_cast<std::uint8_t>(rgba[0] * 255.0f + 0.5f);
        v.g = static_cast<std::uint8_t>(rgba[1] * 255.0f + 0.5f);
        v.b = static_cast<std::uint8_t>(rgba[2] * 255.0f + 0.5f);
        alpha_[q] = rgba[3];
    }
    bool first = true;
    for (const ClassifiedVoxel& v : by_value_) {
        if (v.alpha == 0) continue;
        if (first) {
            colour_[0] = v.r, colour_[1] = v.g, colour_[2] = v.b;
            first = false;
        } else if (v.r != colour_[0] || v.g != colour_[1] || v.b != colour_[2]) {
            uniform_colour_ = false;
        }
    }
    gmag_scale_ = normals.max_magnitude > 0.0f ? 255.0f / normals.max_magnitude : 0.0f;
}

VisibleRange visible_range(const TransferTable& table) {
    const int n = table.entries();
    int e_min = -1, e_max = -1;
    for (int e = 0; e < n; ++e) {
        if (table.rgba()[4 * e + 3] > 0.0f) {
            if (e_min < 0) e_min = e;
            e_max = e;
        }
    }
    VisibleRange r;
    if (e_min < 0) {
        r.any = false;
        r.lo = 65536.0;
        r.hi = -1.0;
        return r;
    }
    const double step = table.q_max() / (n - 1);
    r.lo = e_min == 0 ? -1.0 : (e_min - 1) * step;
    r.hi = e_max == n - 1 ? 65536.0 : (e_max + 1) * step;
    return r;
}

namespace {

// Per voxel scanline of an encoding: where its first stored voxel is and one past its last
// (0, 0 for none), from its runs.
template <typename Voxel>
void fill_row_hulls(RleSlice<Voxel>& s, int nv) {
    s.row_hull.assign(2 * static_cast<std::size_t>(nv), 0);
    for (int v = 0; v < nv; ++v) {
        const std::uint32_t p0 = s.row_runs[static_cast<std::size_t>(v)];
        const std::uint32_t p1 = s.row_runs[static_cast<std::size_t>(v) + 1];
        if (p0 == p1) continue;
        unsigned end = 0;
        for (std::uint32_t p = p0; p < p1; p += 2) end += s.runs[p] + s.runs[p + 1u];
        s.row_hull[2 * static_cast<std::size_t>(v)] = s.runs[p0];
        s.row_hull[2 * static_cast<std::size_t>(v) + 1] = static_cast<std::uint16_t>(end);
    }
}

// Per-worker rows of the z encoder, grown once.
template <typename Voxel>
struct ZScratch {
    std::vector<Voxel> records;          // one voxel row's records (store() writes every one)
    std::vector<std::uint64_t> stored;   // its stored voxels as bits
    std::vector<std::uint16_t> runs;     // the slice's runs and stored records so far, copied
    std::vector<Voxel> voxels;           // into the slice at exactly their size at its end
};

// First index >= i whose bit is `want` (1: stored, 0: not), or n.
inline int next_bit(const std::uint64_t* bits, int i, int n, bool want) {
    while (i < n) {
        std::uint64_t w = bits[i >> 6];
        if (!want) w = ~w;
        w >>= (i & 63);
        if (w != 0) return std::min(n, i + __builtin_ctzll(w));
        i = (i | 63) + 1;
    }
    return n;
}

// bits[i] = on(i) for i in [0, n), 64 to a word (no branch per element).
template <typename On>
inline void fill_bits(std::uint64_t* bits, int n, On&& on) {
    for (int i0 = 0; i0 < n; i0 += 64) {
        const int i1 = std::min(n, i0 + 64);
        std::uint64_t word = 0;
        for (int i = i0; i < i1; ++i) word |= static_cast<std::uint64_t>(on(i) ? 1 : 0) << (i - i0);
        bits[i0 >> 6] = word;
    }
}

// fn(a, e) for every maximal run [a, e) of set bits among the first n, in order.
template <typename Fn>
inline void for_each_set_run(const std::uint64_t* bits, int n, Fn&& fn) {
    for (int a = next_bit(bits, 0, n, true); a < n;) {
        const int e = next_bit(bits, a, n, false);
        fn(a, e);
        a = next_bit(bits, e, n, true);
    }
}

// The z encoding (axis 2: slices z, voxel scanlines along x), the one built from the volume;
// the other two are derived from it (derive_encoding). `store(q, index, Voxel&)` fills the
// record of voxel `index` and says whether it is stored. Each voxel row is contiguous in
// memory: first every record and a stored bit per voxel (no branch on the run structure),
// then the runs from the bits, each run's records copied at once.
template <typename Voxel, typename Store>
RleVolume<Voxel> encode_z(const VolumeGrid& grid, int threads, Store&& store) {
    grid.validate();
    RleVolume<Voxel> rle;
    rle.frame = AxisFrame::of(grid, 2);
    const int nx = grid.nx, ny = grid.ny, nz = grid.nz;
    const std::size_t sy = grid.stride_y(), sz = grid.stride_z();
    rle.slices.resize(static_cast<std::size_t>(nz));
    std::vector<ZScratch<Voxel>> scratch(
        static_cast<std::size_t>(std::min(resolve_threads(threads), max_pool_workers())));
    parallel_for(nz, threads, [&](long k, int worker) {
        ZScratch<Voxel>& w = scratch[static_cast<std::size_t>(worker)];
        w.records.resize(static_cast<std::size_t>(nx));
        w.stored.resize(static_cast<std::size_t>(nx + 63) / 64);
        w.runs.clear();
        w.voxels.clear();
        RleSlice<Voxel>& s = rle.slices[static_cast<std::size_t>(k)];
        s.row_runs.assign(static_cast<std::size_t>(ny) + 1, 0);
        s.row_voxels.assign(static_cast<std::size_t>(ny) + 1, 0);
        s.row_hull.assign(2 * static_cast<std::size_t>(ny), 0);
        for (int j = 0; j < ny; ++j) {
            const std::size_t first = static_cast<std::size_t>(k) * sz + j * sy;
            const std::uint16_t* q = grid.data + first;
            Voxel* rec = w.records.data();
            std::uint64_t* bits = w.stored.data();
            fill_bits(bits, nx, [&](int i) { return store(q[i], first + i, rec[i]); });
            int end = 0;  // one past the last run emitted
            for_each_set_run(bits, nx, [&](int a, int b) {
                if (end == 0) {  // the row's first run
                    s.row_hull[2 * static_cast<std::size_t>(j)] = static_cast<std::uint16_t>(a);
                }
                w.runs.push_back(static_cast<std::uint16_t>(a - end));
                w.runs.push_back(static_cast<std::uint16_t>(b - a));
                w.voxels.insert(w.voxels.end(), rec + a, rec + b);
                end = b;
            });
            if (end > 0) s.row_hull[2 * static_cast<std::size_t>(j) + 1] = static_cast<std::uint16_t>(end);
            s.row_runs[static_cast<std::size_t>(j) + 1] = static_cast<std::uint32_t>(w.runs.size());
            s.row_voxels[static_cast<std::size_t>(j) + 1] = static_cast<std::uint32_t>(w.voxels.size());
        }
        s.runs.assign(w.runs.begin(), w.runs.end());
        s.voxels.assign(w.voxels.begin(), w.voxels.end());
        s.own_rows();
    });
    for (const auto& s : rle.slices) rle.stored += s.voxels.size();
    return rle;
}

// Axis 1 (slices y, voxel scanlines along x, rows z) from the z encoding: row z of slice y is
// row y of z slice z, runs, records and hull as they are, so a y slice only points at the z
// slices' rows (and copies their hulls and counts).
template <typename Voxel>
RleVolume<Voxel> borrow_y(const std::shared_ptr<const RleVolume<Voxel>>& base, int threads) {
    const RleVolume<Voxel>& zr = *base;
    RleVolume<Voxel> out;
    const int nx = zr.frame.n[0], ny = zr.frame.n[1], nz = zr.frame.n[2];
    out.frame = zr.frame;
    out.frame.axis = 1;
    out.frame.axes[1] = 2;
    out.frame.axes[2] = 1;
    out.frame.n[0] = nx, out.frame.n[1] = nz, out.frame.n[2] = ny;
    out.slices.resize(static_cast<std::size_t>(ny));
    parallel_for(ny, threads, [&](long jj, int) {
        const std::size_t j = static_cast<std::size_t>(jj);
        RleSlice<Voxel>& s = out.slices[j];
        s.row_runs.resize(static_cast<std::size_t>(nz) + 1);
        s.row_voxels.resize(static_cast<std::size_t>(nz) + 1);
        s.row_hull.resize(2 * static_cast<std::size_t>(nz));
        s.row_run_data.resize(static_cast<std::size_t>(nz));
        s.row_voxel_data.resize(static_cast<std::size_t>(nz));
        s.row_runs[0] = s.row_voxels[0] = 0;
        for (int k = 0; k < nz; ++k) {
            const RleSlice<Voxel>& src = zr.slices[static_cast<std::size_t>(k)];
            s.row_runs[k + 1u] = s.row_runs[k] + (src.row_runs[j + 1] - src.row_runs[j]);
            s.row_voxels[k + 1u] = s.row_voxels[k] + (src.row_voxels[j + 1] - src.row_voxels[j]);
            s.row_hull[2u * k] = src.row_hull[2 * j];
            s.row_hull[2u * k + 1] = src.row_hull[2 * j + 1];
            s.row_run_data[k] = src.row_run_data[j];
            s.row_voxel_data[k] = src.row_voxel_data[j];
        }
    });
    out.stored = zr.stored;
    out.base = base;
    return out;
}

// Axis 0 (slices x, voxel scanlines along y, rows z) from the z encoding: each z slice is
// transposed. Threads take blocks of x slices; for every z they walk the slice's rows y in
// order and, within the block, hand each stored voxel to its x slice, where it extends that
// slice's pending run (stored at y - 1 too) or starts a new one. Transparent voxels cost
// nothing: only runs are walked.
template <typename Voxel>
RleVolume<Voxel> transpose_x(const RleVolume<Voxel>& zr, int threads) {
    RleVolume<Voxel> out;
    const int nx = zr.frame.n[0], ny = zr.frame.n[1], nz = zr.frame.n[2];
    out.frame.axis = 0;
    out.frame.axes[0] = 1, out.frame.axes[1] = 2, out.frame.axes[2] = 0;
    out.frame.n[0] = ny, out.frame.n[1] = nz, out.frame.n[2] = nx;
    out.slices.resize(static_cast<std::size_t>(nx));
    constexpr int kBlock = 64;
    const long blocks = (nx + kBlock - 1) / kBlock;
    parallel_for(blocks, threads, [&](long item, int) {
        const int x0 = static_cast<int>(item) * kBlock, x1 = std::min(nx, x0 + kBlock);
        const int nb = x1 - x0;
        // Stored voxels per slice of the block, from the runs (a difference array over x), so
        // every slice's records are allocated once at their size.
        std::size_t count[kBlock + 1] = {};
        for (int k = 0; k < nz; ++k) {
            const RleSlice<Voxel>& src = zr.slices[static_cast<std::size_t>(k)];
            for (int j = 0; j < ny; ++j) {
                if (src.row_hull[2u * j + 1] <= x0 || src.row_hull[2u * j] >= x1) continue;
                const std::uint16_t* runs = src.row_run_data[j];
                int x = 0;
                for (int p = 0; p < src.row_pairs(j); p += 2) {
                    x += runs[p];
                    const int a = std::max(x, x0), b = std::min(x + runs[p + 1], x1);
                    x += runs[p + 1];
                    if (a < b) ++count[a - x0], --count[b - x0];
                }
            }
        }
        std::size_t stored = 0;
        for (int b = 0; b < nb; ++b) {
            stored += count[b];
            RleSlice<Voxel>& s = out.slices[static_cast<std::size_t>(x0 + b)];
            s.voxels.reserve(stored);
            s.row_runs.assign(static_cast<std::size_t>(nz) + 1, 0);
            s.row_voxels.assign(static_cast<std::size_t>(nz) + 1, 0);
        }
        int start[kBlock], length[kBlock], end[kBlock];
        for (int k = 0; k < nz; ++k) {
            const RleSlice<Voxel>& src = zr.slices[static_cast<std::size_t>(k)];
            for (int b = 0; b < nb; ++b) start[b] = length[b] = end[b] = 0;
            for (int j = 0; j < ny; ++j) {
                if (src.row_hull[2u * j + 1] <= x0 || src.row_hull[2u * j] >= x1) continue;
                const std::uint16_t* runs = src.row_run_data[j];
                const Voxel* rec = src.row_voxel_data[j];
                int x = 0;
                for (int p = 0; p < src.row_pairs(j); p += 2) {
                    x += runs[p];
                    const int n = runs[p + 1];
                    const int a = std::max(x, x0), e = std::min(x + n, x1);
                    for (int i = a; i < e; ++i) {
                        const int b = i - x0;
                        RleSlice<Voxel>& s = out.slices[static_cast<std::size_t>(i)];
                        if (length[b] > 0 && start[b] + length[b] == j) {
                            ++length[b];
                        } else {
                            if (length[b] > 0) {
                                s.runs.push_back(static_cast<std::uint16_t>(start[b] - end[b]));
                                s.runs.push_back(static_cast<std::uint16_t>(length[b]));
                                end[b] = start[b] + length[b];
                            }
                            start[b] = j;
                            length[b] = 1;
                        }
                        s.voxels.push_back(rec[i - x]);
                    }
                    rec += n;
                    x += n;
                }
            }
            for (int b = 0; b < nb; ++b) {
                RleSlice<Voxel>& s = out.slices[static_cast<std::size_t>(x0 + b)];
                if (length[b] > 0) {
                    s.runs.push_back(static_cast<std::uint16_t>(start[b] - end[b]));
                    s.runs.push_back(static_cast<std::uint16_t>(length[b]));
                }
                s.row_runs[k + 1u] = static_cast<std::uint32_t>(s.runs.size());
                s.row_voxels[k + 1u] = static_cast<std::uint32_t>(s.voxels.size());
            }
        }
        for (int b = 0; b < nb; ++b) {
            RleSlice<Voxel>& s = out.slices[static_cast<std::size_t>(x0 + b)];
            s.runs.shrink_to_fit();
            fill_row_hulls(s, nz);
            s.own_rows();
        }
    });
    out.stored = zr.stored;
    return out;
}

// Visit every stored voxel of an encoding: fn(volume index, record).
template <typename Voxel, typename Fn>
void for_each_stored(const RleVolume<Voxel>& rle, const VolumeGrid& grid, Fn&& fn) {
    const AxisFrame& f = rle.frame;
    const std::size_t strides[3] = {1, grid.stride_y(), grid.stride_z()};
    const std::size_t su = strides[f.axes[0]], sv = strides[f.axes[1]], sw = strides[f.axes[2]];
    for (int w = 0; w < f.n[2]; ++w) {
        const RleSlice<Voxel>& s = rle.slices[static_cast<std::size_t>(w)];
        for (int v = 0; v < f.n[1]; ++v) {
            const std::size_t vi = static_cast<std::size_t>(v);
            const std::uint16_t* runs = s.row_run_data[vi];
            const Voxel* vox = s.row_voxel_data[vi];
            int u = 0;
            for (int p = 0; p < s.row_pairs(vi); p += 2) {
                u += runs[p];
                for (int c = 0; c < runs[p + 1]; ++c, ++u) {
                    fn(static_cast<std::size_t>(w) * sw + static_cast<std::size_t>(v) * sv +
                           static_cast<std::size_t>(u) * su,
                       *vox++);
                }
            }
            if (u > f.n[0]) throw RenderError("run-length encoding overruns its scanline");
        }
    }
}

}  // namespace

ClassifiedRle encode_classified(const VolumeGrid& grid, const Classifier& classifier,
                                int threads) {
    return encode_z<ClassifiedVoxel>(
        grid, threads, [&](std::uint16_t q, std::size_t index, ClassifiedVoxel& out) {
            out = classifier.classify(q, index);
            return out.alpha != 0;
        });
}

CompactRle encode_compact(const VolumeGrid& grid, const Classifier& classifier, int threads) {
    if (classifier.gradient_opacity()) {
        throw RenderError("compact records need a transfer function without gradient opacity");
    }
    return encode_z<CompactVoxel>(
        grid, threads, [&](std::uint16_t q, std::size_t index, CompactVoxel& out) {
            return classifier.compact(q, index, out);
        });
}

ValueRle encode_values(const VolumeGrid& grid, const std::vector<std::uint8_t>& keep,
                       int threads) {
    if (keep.size() != grid.voxel_count()) throw RenderError("value mask has the wrong size");
    return encode_z<std::uint16_t>(grid, threads,
                                   [&](std::uint16_t q, std::size_t index, std::uint16_t& out) {
                                       out = q;
                                       return keep[index] != 0;
                                   });
}

template <typename Voxel>
RleVolume<Voxel> derive_encoding(const std::shared_ptr<const RleVolume<Voxel>>& z, int axis,
                                 int threads) {
    if (!z || z->frame.axis != 2) throw RenderError("derive_encoding needs the z encoding");
    if (axis == 1) return borrow_y(z, threads);
    if (axis == 0) return transpose_x(*z, threads);
    throw ParameterError("derive_encoding: axis must be 0 or 1, got " + std::to_string(axis));
}
template ClassifiedRle derive_encoding(const std::shared_ptr<const ClassifiedRle>&, int, int);
template ValueRle derive_encoding(const std::shared_ptr<const ValueRle>&, int, int);
template CompactRle derive_encoding(const std::shared_ptr<const CompactRle>&, int, int);

std::vector<std::uint8_t> hot_mask(const VolumeGrid& grid, const VisibleRange& range, bool max,
                                   int threads) {
    grid.validate();
    const int nx = grid.nx, ny = grid.ny, nz = grid.nz;
    const std::size_t sy = grid.stride_y(), sz = grid.stride_z();
    std::vector<std::uint8_t> a(grid.voxel_count()), b(grid.voxel_count());
    // Hot voxels, dilated along x then y within each slice (a -> b -> a).
    parallel_for(nz, threads, [&](long k, int) {
        const std::size_t o = static_cast<std::size_t>(k) * sz;
        for (std::size_t n = 0; n < sz; ++n) {
            const double q = grid.data[o + n];
            a[o + n] = range.any && (max ? q >= range.lo : q <= range.hi);
        }
        for (int j = 0; j < ny; ++j) {
            const std::uint8_t* src = a.data() + o + j * sy;
            std::uint8_t* dst = b.data() + o + j * sy;
            for (int i = 0; i < nx; ++i) {
                dst[i] = src[i] | (i > 0 ? src[i - 1] : 0) | (i + 1 < nx ? src[i + 1] : 0);
            }
        }
        for (int j = 0; j < ny; ++j) {
            std::uint8_t* dst = a.data() + o + j * sy;
            const std::uint8_t* mid = b.data() + o + j * sy;
            const std::uint8_t* lo = j > 0 ? mid - sy : mid;
            const std::uint8_t* hi = j + 1 < ny ? mid + sy : mid;
            for (int i = 0; i < nx; ++i) dst[i] = mid[i] | lo[i] | hi[i];
        }
    });
    // Then along z (a -> b).
    parallel_for(nz, threads, [&](long k, int) {
        const std::size_t o = static_cast<std::size_t>(k) * sz;
        const std::uint8_t* mid = a.data() + o;
        const std::uint8_t* lo = k > 0 ? mid - sz : mid;
        const std::uint8_t* hi = k + 1 < nz ? mid + sz : mid;
        std::uint8_t* dst = b.data() + o;
        for (std::size_t n = 0; n < sz; ++n) dst[n] = mid[n] | lo[n] | hi[n];
    });
    return b;
}

namespace {

// Whether a cell whose corners span [lo, hi] can be visible (the rules of rle.hpp), answered
// with per-value tables: composite is TransferTable::any_visible(lo, hi) -- a visible entry
// among floor(lo s) .. ceil(hi s) -- as "the first visible entry at or after floor(lo s) is
// at most ceil(hi s)", two loads and a compare instead of floor, ceil and two prefix loads.
struct CellQuery {
    CellKind kind = CellKind::composite;
    VisibleRange range;
    std::vector<std::int32_t> first_visible;  // q -> first visible entry >= floor(q s), or entries
    std::vector<std::int32_t> last_entry;     // q -> ceil(q s), clamped

    CellQuery(const TransferTable& table, CellKind k, std::uint16_t q_top)
        : kind(k), range(visible_range(table)) {
        if (kind != CellKind::composite) return;
        const int n = table.entries();
        std::vector<std::int32_t> next(static_cast<std::size_t>(n) + 1, n);
        for (int e = n - 1; e >= 0; --e) next[e] = table.rgba()[4 * e + 3] > 0.0f ? e : next[e + 1u];
        const double s = (n - 1) / table.q_max();
        first_visible.resize(static_cast<std::size_t>(q_top) + 1);
        last_entry.resize(first_visible.size());
        for (std::size_t q = 0; q < first_visible.size(); ++q) {
            const int e0 = std::max(0, std::min(static_cast<int>(std::floor(q * s)), n - 1));
            const int e1 = std::max(0, std::min(static_cast<int>(std::ceil(q * s)), n - 1));
            first_visible[q] = next[static_cast<std::size_t>(e0)];
            last_entry[q] = e1;
        }
    }
    template <CellKind K>
    bool visible(std::uint16_t lo, std::uint16_t hi) const {
        if (K == CellKind::composite) return first_visible[lo] <= last_entry[hi];
        if (K == CellKind::mip) return range.any && hi >= range.lo;
        return range.any && lo <= range.hi;
    }
};

// Per-worker rows of the z cell encoder, grown once.
struct CellScratch {
    std::vector<std::uint16_t> lo, hi;  // per voxel column of a cell row: min / max of 4 voxels
    std::vector<std::uint64_t> bits;    // visible cells of the row
    std::vector<std::uint16_t> runs;    // the slab's runs so far
};

template <CellKind K>
void encode_cell_slab(const VolumeGrid& grid, const CellQuery& query, int k, CellScratch& w,
                      CellSlab& s) {
    const int nx = grid.nx, ny = grid.ny, nz = grid.nz;
    const std::size_t sy = grid.stride_y(), sz = grid.stride_z();
    const int cx = std::max(nx - 1, 1), cy = std::max(ny - 1, 1);
    const int k1 = nz > 1 ? k + 1 : k;
    w.lo.resize(static_cast<std::size_t>(nx));
    w.hi.resize(static_cast<std::size_t>(nx));
    w.bits.assign(static_cast<std::size_t>(cx + 63) / 64, 0);
    w.runs.clear();
    s.row_runs.assign(static_cast<std::size_t>(cy) + 1, 0);
    std::uint16_t* lo = w.lo.data();
    std::uint16_t* hi = w.hi.data();
    for (int j = 0; j < cy; ++j) {
        // Min and max over the 2 x 2 voxel rows (j, j + 1) x (k, k + 1), then over the voxel
        // pair (i, i + 1) of each cell.
        const int j1 = ny > 1 ? j + 1 : j;
        const std::uint16_t* r[4] = {grid.data + k * sz + j * sy, grid.data + k * sz + j1 * sy,
                                     grid.data + k1 * sz + j * sy, grid.data + k1 * sz + j1 * sy};
        for (int i = 0; i < nx; ++i) {
            lo[i] = std::min(std::min(r[0][i], r[1][i]), std::min(r[2][i], r[3][i]));
            hi[i] = std::max(std::max(r[0][i], r[1][i]), std::max(r[2][i], r[3][i]));
        }
        std::uint64_t* bits = w.bits.data();
        fill_bits(bits, cx, [&](int i) {
            const int n = nx > 1 ? i + 1 : i;
            return query.visible<K>(std::min(lo[i], lo[n]), std::max(hi[i], hi[n]));
        });
        for_each_set_run(bits, cx, [&](int a, int e) {
            w.runs.push_back(static_cast<std::uint16_t>(a));
            w.runs.push_back(static_cast<std::uint16_t>(e));
        });
        s.row_runs[static_cast<std::size_t>(j) + 1] = static_cast<std::uint32_t>(w.runs.size());
    }
    s.runs.assign(w.runs.begin(), w.runs.end());
}

std::size_t visible_cells(const CellRuns& cells) {
    std::size_t n = 0;
    for (const auto& s : cells.slabs) {
        for (std::size_t p = 0; p < s.runs.size(); p += 2) n += s.runs[p + 1] - s.runs[p];
    }
    return n;
}

// Axis 1 from the z cell runs: row zc of slab yc is row yc of z slab zc.
CellRuns regroup_cells_y(const CellRuns& zc, const VolumeGrid& grid, int threads) {
    CellRuns out;
    out.frame = AxisFrame::of(grid, 1);
    for (int a = 0; a < 3; ++a) out.nc[a] = std::max(out.frame.n[a] - 1, 1);
    const int cy = zc.nc[1], cz = zc.nc[2];
    out.slabs.resize(static_cast<std::size_t>(cy));
    parallel_for(cy, threads, [&](long jj, int) {
        const std::size_t j = static_cast<std::size_t>(jj);
        CellSlab& s = out.slabs[j];
        s.row_runs.resize(static_cast<std::size_t>(cz) + 1);
        s.row_runs[0] = 0;
        for (int k = 0; k < cz; ++k) {
            const CellSlab& src = zc.slabs[static_cast<std::size_t>(k)];
            s.row_runs[k + 1u] = s.row_runs[k] + (src.row_runs[j + 1] - src.row_runs[j]);
        }
        s.runs.resize(s.row_runs[static_cast<std::size_t>(cz)]);
        for (int k = 0; k < cz; ++k) {
            const CellSlab& src = zc.slabs[static_cast<std::size_t>(k)];
            std::copy(src.runs.begin() + src.row_runs[j], src.runs.begin() + src.row_runs[j + 1],
                      s.runs.begin() + s.row_runs[static_cast<std::size_t>(k)]);
        }
    });
    out.visible = zc.visible;
    return out;
}

// Axis 0 from the z cell runs: each z slab transposed (blocks of 64 x-cell slabs per thread,
// as transpose_x does for voxels; runs along y-cells, rows zc).
CellRuns transpose_cells_x(const CellRuns& zc, const VolumeGrid& grid, int threads) {
    CellRuns out;
    out.frame = AxisFrame::of(grid, 0);
    for (int a = 0; a < 3; ++a) out.nc[a] = std::max(out.frame.n[a] - 1, 1);
    const int cx = zc.nc[0], cy = zc.nc[1], cz = zc.nc[2];
    out.slabs.resize(static_cast<std::size_t>(cx));
    constexpr int kBlock = 64;
    parallel_for((cx + kBlock - 1) / kBlock, threads, [&](long item, int) {
        const int x0 = static_cast<int>(item) * kBlock, x1 = std::min(cx, x0 + kBlock);
        const int nb = x1 - x0;
        int start[kBlock], end[kBlock];  // the pending run of each slab: [start, end), or empty
        for (int b = 0; b < nb; ++b) {
            out.slabs[static_cast<std::size_t>(x0 + b)].row_runs.assign(static_cast<std::size_t>(cz) + 1, 0);
        }
        for (int k = 0; k < cz; ++k) {
            const CellSlab& src = zc.slabs[static_cast<std::size_t>(k)];
            for (int b = 0; b < nb; ++b) start[b] = end[b] = 0;
            for (int j = 0; j < cy; ++j) {
                for (std::uint32_t p = src.row_runs[j]; p < src.row_runs[j + 1u]; p += 2) {
                    const int a = std::max<int>(src.runs[p], x0), e = std::min<int>(src.runs[p + 1u], x1);
                    for (int i = a; i < e; ++i) {
                        const int b = i - x0;
                        if (end[b] > start[b] && end[b] == j) {
                            ++end[b];
                            continue;
                        }
                        if (end[b] > start[b]) {
                            auto& runs = out.slabs[static_cast<std::size_t>(i)].runs;
                            runs.push_back(static_cast<std::uint16_t>(start[b]));
                            runs.push_back(static_cast<std::uint16_t>(end[b]));
                        }
                        start[b] = j;
                        end[b] = j + 1;
                    }
                }
            }
            for (int b = 0; b < nb; ++b) {
                CellSlab& s = out.slabs[static_cast<std::size_t>(x0 + b)];
                if (end[b] > start[b]) {
                    s.runs.push_back(static_cast<std::uint16_t>(start[b]));
                    s.runs.push_back(static_cast<std::uint16_t>(end[b]));
                }
                s.row_runs[k + 1u] = static_cast<std::uint32_t>(s.runs.size());
            }
        }
        for (int b = 0; b < nb; ++b) out.slabs[static_cast<std::size_t>(x0 + b)].runs.shrink_to_fit();
    });
    out.visible = zc.visible;
    return out;
}

}  // namespace

CellRuns encode_cells(const VolumeGrid& grid, const TransferTable& table, CellKind kind,
                      std::uint16_t q_top, int threads) {
    grid.validate();
    CellRuns cells;
    cells.frame = AxisFrame::of(grid, 2);
    for (int a = 0; a < 3; ++a) cells.nc[a] = std::max(cells.frame.n[a] - 1, 1);
    const CellQuery query(table, kind, q_top);
    cells.slabs.resize(static_cast<std::size_t>(cells.nc[2]));
    std::vector<CellScratch> scratch(
        static_cast<std::size_t>(std::min(resolve_threads(threads), max_pool_workers())));
    parallel_for(cells.nc[2], threads, [&](long k, int worker) {
        CellScratch& w = scratch[static_cast<std::size_t>(worker)];
        CellSlab& s = cells.slabs[static_cast<std::size_t>(k)];
        const int kk = static_cast<int>(k);
        if (kind == CellKind::composite) encode_cell_slab<CellKind::composite>(grid, query, kk, w, s);
        else if (kind == CellKind::mip) encode_cell_slab<CellKind::mip>(grid, query, kk, w, s);
        else encode_cell_slab<CellKind::minip>(grid, query, kk, w, s);
    });
    cells.visible = visible_cells(cells);
    return cells;
}

CellRuns derive_cells(const CellRuns& z, const VolumeGrid& grid, int axis, int threads) {
    if (z.frame.axis != 2) throw RenderError("derive_cells needs the z cell runs");
    if (axis == 1) return regroup_cells_y(z, grid, threads);
    if (axis == 0) return transpose_cells_x(z, grid, threads);
    throw ParameterError("derive_cells: axis must be 0 or 1, got " + std::to_string(axis));
}

std::vector<ClassifiedVoxel> classify_dense(const VolumeGrid& grid, const Classifier& classifier,
                                            int threads) {
    grid.validate();
    std::vector<ClassifiedVoxel> out(grid.voxel_count());
    const std::size_t sz = grid.stride_z();
    parallel_for(grid.nz, threads, [&](long k, int) {
        const std::size_t o = static_cast<std::size_t>(k) * sz;
        for (std::size_t n = o; n < o + sz; ++n) out[n] = classifier.classify(grid.data[n], n);
    });
    return out;
}

std::vector<ClassifiedVoxel> decode(const ClassifiedRle& rle, const VolumeGrid& grid) {
    std::vector<ClassifiedVoxel> out(grid.voxel_count());
    for_each_stored(rle, grid, [&](std::size_t index, const ClassifiedVoxel& v) { out[index] = v; });
    return out;
}

std::vector<ClassifiedVoxel> decode(const CompactRle& rle, const VolumeGrid& grid,
                                    const Classifier& classifier) {
    std::vector<ClassifiedVoxel> out(grid.voxel_count());
    for_each_stored(rle, grid, [&](std::size_t index, const CompactVoxel& v) {
        ClassifiedVoxel c = classifier.classify(v.q, index);
        c.normal = v.normal;  // the record's, so a wrong one shows
        out[index] = c;
    });
    return out;
}

std::vector<std::uint16_t> decode(const ValueRle& rle, const VolumeGrid& grid, std::uint16_t fill) {
    std::vector<std::uint16_t> out(grid.voxel_count(), fill);
    for_each_stored(rle, grid, [&](std::size_t index, std::uint16_t v) { out[index] = v; });
    return out;
}

}  // namespace shearcast
