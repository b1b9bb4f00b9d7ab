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

GradientSetup gradient_setup(const VolumeGrid& grid, const Mat3& index_to_world,
                             double value_scale, int threads) {
    grid.validate();
    if (!std::isfinite(value_scale) || !(value_scale > 0.0)) {
        throw ParameterError("value_scale must be finite and positive");
    }
    if (std::fabs(index_to_world.determinant()) < 1e-12) {
        throw VolumeError("the volume's affine is singular");
    }
    GradientSetup setup;
    // grad_world = value_scale * L^-T d, d = index-space central differences.
    const Mat3 m = index_to_world.inverse().transposed();
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) setup.m[r][c] = static_cast<float>(m.m[r][c] * value_scale);

    // Bound each world component: |d_c| <= q_range (one-sided differences at borders),
    // so |g_r| <= value_scale * q_range * sum_c |m[r][c]|. One scale for all components.
    std::vector<std::uint16_t> slice_max(static_cast<std::size_t>(grid.nz), 0);
    parallel_for(grid.nz, threads, [&](long k, int) {
        const std::uint16_t* p = grid.data + static_cast<std::size_t>(k) * grid.stride_z();
        slice_max[static_cast<std::size_t>(k)] = *std::max_element(p, p + grid.stride_z());
    });
    const std::uint16_t qmax = *std::max_element(slice_max.begin(), slice_max.end());
    double bound = 0.0;
    for (int r = 0; r < 3; ++r) {
        bound = std::max(bound, std::fabs(m.m[r][0]) + std::fabs(m.m[r][1]) + std::fabs(m.m[r][2]));
    }
    setup.bound = bound * value_scale * std::max<double>(qmax, 1.0);
    return setup;
}

GradientField compute_gradients(const VolumeGrid& grid, const Mat3& index_to_world,
                                double value_scale, int threads, bool with_values) {
    const GradientSetup setup = gradient_setup(grid, index_to_world, value_scale, threads);
    const double bound = setup.bound;
    const std::size_t count = grid.voxel_count();

    GradientField field;
    field.nx = grid.nx;
    field.ny = grid.ny;
    field.nz = grid.nz;
    field.components = with_values ? 4 : 3;
    const int stride = field.components, first_gradient = stride - 3;
    field.scale = static_cast<float>(bound / 32767.0);
    // Ask for transparent huge pages before the zero fill touches the pages: renderers read
    // this field at random, and 4 KiB pages make most of those reads TLB misses.
    const std::size_t size = static_cast<std::size_t>(stride) * count;
    field.g.reserve(size);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    {
        const std::uintptr_t huge = std::uintptr_t{1} << 21;
        const auto begin = (reinterpret_cast<std::uintptr_t>(field.g.data()) + huge - 1) & ~(huge - 1);
        const auto end = reinterpret_cast<std::uintptr_t>(field.g.data() + size) & ~(huge - 1);
        if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
    }
#endif
    field.g.resize(size);

    const float inv_scale = 1.0f / field.scale;
    std::int16_t* out = field.g.data();

    // Each slice is one worker's: it keeps the largest squared magnitude of its slice.
    std::vector<float> slice_max(static_cast<std::size_t>(grid.nz), 0.0f);
    const int nx = grid.nx;
    for_each_gradient(grid, setup.m, threads, [&](int k, std::size_t first, const float* g) {
        std::int16_t* o = out + stride * first;
        const std::uint16_t* q = grid.data + first;
        float mx = slice_max[static_cast<std::size_t>(k)];
        for (int i = 0; i < nx; ++i, o += stride) {
            const float* gi = g + 3 * i;
            if (with_values) o[0] = static_cast<std::int16_t>(q[i]);  // the uint16 bits
            // Round half away from zero, as lround, without the libm call per component.
            for (int r = 0; r < 3; ++r) {
                const float s = gi[r] * inv_scale;
                o[first_gradient + r] = static_cast<std::int16_t>(s + (s >= 0.0f ? 0.5f : -0.5f));
            }
            mx = std::max(mx, gi[0] * gi[0] + gi[1] * gi[1] + gi[2] * gi[2]);
        }
        slice_max[static_cast<std::size_t>(k)] = mx;
    });
    for (float& v : slice_max) v = std::sqrt(v);
    field.max_magnitude = *std::max_element(slice_max.begin(), slice_max.end());
    return field;
}

}  // namespace shearcast
