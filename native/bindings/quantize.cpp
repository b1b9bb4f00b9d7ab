// SPDX-License-Identifier: BSD-3-Clause
// Binding of the volume quantization (quantize.hpp), what shearcast.PreparedVolume calls.
#include "shearcast/quantize.hpp"

#include <string>

#include "common.hpp"
#include "shearcast/buffer.hpp"

namespace py = pybind11;
using namespace shearcast;
using namespace shearcast::bindings;

namespace {

// fn(T{}) for the scalar types quantize() takes; a non-native byte order or any other
// dtype is a VolumeError.
template <typename Fn>
decltype(auto) dispatch_quantize_dtype(const py::array& a, Fn&& fn) {
    const py::dtype dt = a.dtype();
    return dispatch_dtype_of<std::uint8_t, std::int8_t, std::uint16_t, std::int16_t,
                             std::uint32_t, std::int32_t, std::uint64_t, std::int64_t, float,
                             double>(
        dt,
        "volume must have a native-byte-order integer or float32/float64 dtype, got " +
            std::string(py::str(dt)) + " (convert it explicitly with astype)",
        fn);
}

}  // namespace

void bind_quantize(py::module_& m) {
    m.def(
        "quantize",
        [](const py::array& volume, int threads) {
            require_c_contiguous(volume, "volume");
            if (volume.ndim() != 3) {
                throw VolumeError("volume must be 3-dimensional (z, y, x), got " +
                                  std::to_string(volume.ndim()) + " dimensions");
            }
            const auto count = static_cast<std::size_t>(volume.size());
            // Our own allocation, not numpy's: numpy asks for transparent huge pages for
            // arrays of 4 MB and more, and on this project's VM faulting those in cost
            // 70-770 ms for a 176 MB volume against ~50 ms here (an A/B of the two
            // allocations, three runs each; buffer.hpp). Not zero-filled: quantize's parallel
            // pass writes every element.
            VoxelBuffer<std::uint16_t> buffer;
            buffer.allocate(count);
            std::uint16_t* out = buffer.data();
            const Quantization r = dispatch_quantize_dtype(volume, [&](auto tag) {
                using T = decltype(tag);
                const T* data = static_cast<const T*>(volume.data());
                py::gil_scoped_release release;
                return quantize(data, count, out, threads);
            });
            py::capsule owner(out, [](void* p) { delete[] static_cast<std::uint16_t*>(p); });
            buffer.release();  // the capsule owns it now
            py::array_t<std::uint16_t> q({volume.shape(0), volume.shape(1), volume.shape(2)}, out,
                                         owner);
            return py::make_tuple(q, r.value_offset, r.value_scale, r.q_max, r.exact);
        },
        py::arg("volume").noconvert(), py::arg("threads") = 0,
        "Quantize a C-contiguous (nz, ny, nx) volume to uint16 codes, value = value_offset + "
        "value_scale * q. Returns (q, value_offset, value_scale, q_max, exact); raises "
        "VolumeError for NaN or infinite values.");
}
