// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/stats.hpp"

#include "common.hpp"

namespace py = pybind11;
using namespace shearcast;
using namespace shearcast::bindings;

void bind_stats(py::module_& m) {
    m.def(
        "value_range",
        [](const py::array& volume, int threads) {
            require_c_contiguous(volume, "volume");
            const std::size_t count = static_cast<std::size_t>(volume.size());
            return dispatch_dtype(volume, [&](auto tag) {
                using T = decltype(tag);
                const T* data = static_cast<const T*>(volume.data());
                ValueRange r;
                {
                    py::gil_scoped_release release;
                    r = value_range(data, count, threads);
                }
                return py::make_tuple(r.min, r.max, r.nan_count);
            });
        },
        py::arg("volume"), py::arg("threads") = 0,
        "Return (min, max, non_finite_count) over the finite values of a C-contiguous array.");

    m.def(
        "histogram",
        [](const py::array& volume, double lo, double hi, int bins, int threads) {
            require_c_contiguous(volume, "volume");
            const std::size_t count = static_cast<std::size_t>(volume.size());
            std::vector<std::uint64_t> h = dispatch_dtype(volume, [&](auto tag) {
                using T = decltype(tag);
                const T* data = static_cast<const T*>(volume.data());
                py::gil_scoped_release release;
                return histogram(data, count, lo, hi, bins, threads);
            });
            py::array_t<std::uint64_t> out(static_cast<py::ssize_t>(h.size()));
            std::copy(h.begin(), h.end(), out.mutable_data());
            return out;
        },
        py::arg("volume"), py::arg("lo"), py::arg("hi"), py::arg("bins"), py::arg("threads") = 0,
        "Histogram with `bins` equal bins over [lo, hi] (outliers clamped, non-finite ignored).");

    m.def(
        "minmax_blocks",
        [](const py::array& volume, int block, int threads) {
            require_c_contiguous(volume, "volume");
            if (volume.ndim() != 3) throw VolumeError("volume must be 3-dimensional (z, y, x)");
            const int nz = static_cast<int>(volume.shape(0)), ny = static_cast<int>(volume.shape(1)),
                      nx = static_cast<int>(volume.shape(2));
            if (block <= 0) throw ParameterError("block must be positive, got " + std::to_string(block));
            const py::ssize_t bz = (nz + block - 1) / block, by = (ny + block - 1) / block,
                              bx = (nx + block - 1) / block;
            py::array mn(volume.dtype(), {bz, by, bx});
            py::array mx(volume.dtype(), {bz, by, bx});
            dispatch_dtype(volume, [&](auto tag) {
                using T = decltype(tag);
                const T* data = static_cast<const T*>(volume.data());
                T* pmn = static_cast<T*>(mn.mutable_data());
                T* pmx = static_cast<T*>(mx.mutable_data());
                py::gil_scoped_release release;
                minmax_blocks(data, nz, ny, nx, block, pmn, pmx, threads);
            });
            return py::make_tuple(mn, mx);
        },
        py::arg("volume"), py::arg("block") = 8, py::arg("threads") = 0,
        "Per-block (min, max) arrays of shape ceil(shape / block), blocks dilated by one voxel.");
}
