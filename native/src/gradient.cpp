// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/gradient.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "shearcast/error.hpp"
#include "shearcast/parallel.hpp"

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace shearcast {

GradientField compute_gradients(const VolumeGrid& grid, const Mat3& index_to_world,
                                double value_scale, int threads) {
    grid.validate();
    if (!std::isfinite(value_scale) || !(value_scale > 0.0)) {
        throw ParameterError("value_scale must be finite and positive");
    }
    if (std::fabs(index_to_world.determinant()) < 1e-12) {
        throw VolumeError("the volume's affine is singular");
    }
    // grad_world = value_scale * L^-T d, d = index-space central differences.
    const Mat3 m = index_to_world.inverse().transposed();

    // Bound each world component: |d_c| <= q_range (one-sided differences at borders),
    // so |g_r| <= value_scale * q_range * sum_c |m[r][c]|. One scale for all components.
    std::uint16_t qmax = 0;
    const std::size_t count = grid.voxel_count();
    for (std::size_t n = 0; n < count; ++n) qmax = std::max(qmax, grid.data[n]);
    double bound = 0.0;
    for (int r = 0; r < 3; ++r) {
        bound = std::max(bound, std::fabs(m.m[r][0]) + std::fabs(m.m[r][1]) + std::fabs(m.m[r][2]));
    }
    bound *= value_scale * std::max<double>(qmax, 1.0);

    GradientField field;
    field.nx = grid.nx;
    field.ny = grid.ny;
    field.nz = grid.nz;
    field.scale = static_cast<float>(bound / 32767.0);
    // Ask for transparent huge pages before the zero fill touches the pages: renderers read
    // this field at random, and 4 KiB pages make most of those reads TLB misses.
    field.g.reserve(3 * count);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    {
        const std::uintptr_t huge = std::uintptr_t{1} << 21;
        const auto begin = (reinterpret_cast<std::uintptr_t>(field.g.data()) + huge - 1) & ~(huge - 1);
        const auto end = reinterpret_cast<std::uintptr_t>(field.g.data() + 3 * count) & ~(huge - 1);
        if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
    }
#endif
    field.g.resize(3 * count);

    float mf[3][3];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) mf[r][c] = static_cast<float>(m.m[r][c] * value_scale);
    const float inv_scale = 1.0f / field.scale;
    const int nx = grid.nx, ny = grid.ny, nz = grid.nz;
    const std::size_t sy = grid.stride_y(), sz = grid.stride_z();

    // One item per slice; each thread keeps the largest magnitude of its slices.
    std::vector<float> slice_max(static_cast<std::size_t>(nz), 0.0f);
    parallel_for(nz, threads, [&](long kk, int) {
        const int k = static_cast<int>(kk);
        const int k0 = k > 0 ? k - 1 : k, k1 = k < nz - 1 ? k + 1 : k;
        const float fk = (k1 - k0) == 2 ? 0.5f : 1.0f;
        float local_max = 0.0f;
        for (int j = 0; j < ny; ++j) {
            const int j0 = j > 0 ? j - 1 : j, j1 = j < ny - 1 ? j + 1 : j;
            const float fj = (j1 - j0) == 2 ? 0.5f : 1.0f;
            const std::uint16_t* row = grid.data + k * sz + j * sy;
            const std::uint16_t* row_j0 = grid.data + k * sz + j0 * sy;
            const std::uint16_t* row_j1 = grid.data + k * sz + j1 * sy;
            const std::uint16_t* row_k0 = grid.data + k0 * sz + j * sy;
            const std::uint16_t* row_k1 = grid.data + k1 * sz + j * sy;
            std::int16_t* out = field.g.data() + 3 * (k * sz + j * sy);
            for (int i = 0; i < nx; ++i) {
                const int i0 = i > 0 ? i - 1 : i, i1 = i < nx - 1 ? i + 1 : i;
                const float fi = (i1 - i0) == 2 ? 0.5f : 1.0f;
                float d[3];
                d[0] = fi * (static_cast<float>(row[i1]) - static_cast<float>(row[i0]));
                d[1] = fj * (static_cast<float>(row_j1[i]) - static_cast<float>(row_j0[i]));
                d[2] = fk * (static_cast<float>(row_k1[i]) - static_cast<float>(row_k0[i]));
                float len2 = 0.0f;
                for (int r = 0; r < 3; ++r) {
                    const float g = mf[r][0] * d[0] + mf[r][1] * d[1] + mf[r][2] * d[2];
                    len2 += g * g;
                    // Round half away from zero, as lround, without the libm call per component.
                    const float s = g * inv_scale;
                    out[3 * i + r] = static_cast<std::int16_t>(s + (s >= 0.0f ? 0.5f : -0.5f));
                }
                local_max = std::max(local_max, len2);
            }
        }
        slice_max[static_cast<std::size_t>(k)] = std::sqrt(local_max);
    });
    field.max_magnitude = *std::max_element(slice_max.begin(), slice_max.end());
    return field;
}

}  // namespace shearcast
