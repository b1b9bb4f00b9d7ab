// SPDX-License-Identifier: BSD-3-Clause
// Quantization of a scalar volume to the core's uint16 codes (docs/architecture.md, "Native
// render core", step 1):
//
//     value = value_offset + value_scale * q,   value_offset = vmin
//
// with vmin, vmax the volume's extreme values converted to double, and
//   * a constant volume (vmax == vmin):       q = 0, value_scale = 1 (exact);
//   * integer-valued data (an integer type, or a float volume whose every value is an
//     integer) with vmax - vmin <= 65535:     q = v - vmin, value_scale = 1 (exact);
//   * anything else: 65536 uniform levels,   value_scale = (vmax - vmin) / 65535,
//                                            q = clip(rint((v - vmin) / value_scale), 0, 65535)
//     (rint rounds half to even), all in double, in this order.
// q_max = max(1, (vmax - vmin) / value_scale) is the top of the transfer tables' range.
//
// These are exactly the semantics (and the floating-point operations, in the same order) of
// the original numpy implementation, which tests/test_render.py keeps as the reference: the
// codes are byte-identical for every dtype. Where numpy raised or produced garbage the core
// does better: integral float or uint64 volumes beyond +-2^63 (numpy's int64 cast overflowed)
// get their exact codes, and a value range too wide for a double (vmax - vmin = inf) is a
// VolumeError instead of NaN codes.
//
// Two passes over the volume, each a parallel_for over fixed chunks of voxels (independent of
// the thread count, so the result is too): (1) min, max, the count of non-finite values and,
// for floats, whether every value is an integer; (2) writing q.
#pragma once

#include <cstddef>
#include <cstdint>

namespace shearcast {

struct Quantization {
    double value_offset = 0.0;  // vmin
    double value_scale = 1.0;   // value units per code
    double q_max = 1.0;         // the largest code (at least 1)
    bool exact = true;          // every value is represented exactly
};

// Quantize `count` values of `data` into `q` (same count). T is any of uint8, int8, uint16,
// int16, uint32, int32, uint64, int64, float, double. Throws VolumeError for an empty volume,
// for NaN or infinite values ("volume has N non-finite voxels ...") and for a value range
// wider than a double.
template <typename T>
Quantization quantize(const T* data, std::size_t count, std::uint16_t* q, int threads);

}  // namespace shearcast
