// SPDX-License-Identifier: BSD-3-Clause
// shearcast._native.RayCaster: the ray caster (raycast.hpp) behind the renderer interface of
// docs/architecture.md. The caster reads the numpy array in place; the Python object keeps
// the array alive (and must not be written to while the caster exists: its min-max blocks
// describe the data as it was at construction).
#include "shearcast/raycast.hpp"

#include "common.hpp"

namespace py = pybind11;
using namespace shearcast;
using namespace shearcast::bindings;

void bind_raycast(py::module_& m) {
    py::class_<RayCaster>(m, "RayCaster",
                          "CPU ray caster over a quantized uint16 volume (z, y, x).")
        .def(py::init([](const py::array& q, const py::array& index_to_world, double value_scale,
                         int threads) {
                 const CArray<std::uint16_t> vol =
                     require_array<std::uint16_t, VolumeError>(q, "q", {-1, -1, -1});
                 const CArray<double> a = require_array<double>(index_to_world, "index_to_world",
                                                                {4, 4});
                 const double* d = a.data();
                 if (d[12] != 0.0 || d[13] != 0.0 || d[14] != 0.0 || d[15] != 1.0) {
                     throw VolumeError("index_to_world must be affine (last row 0, 0, 0, 1)");
                 }
                 VolumeGrid grid;
                 grid.data = vol.data();
                 if (vol.shape(0) > (1 << 15) || vol.shape(1) > (1 << 15) ||
                     vol.shape(2) > (1 << 15)) {
                     throw VolumeError("volume dimensions must be <= 32768 per axis");
                 }
                 grid.nz = static_cast<int>(vol.shape(0));
                 grid.ny = static_cast<int>(vol.shape(1));
                 grid.nx = static_cast<int>(vol.shape(2));
                 const Affine3 affine = Affine3::from_rows(d);
                 py::gil_scoped_release release;
                 return std::make_unique<RayCaster>(grid, affine, value_scale, threads);
             }),
             py::arg("q").noconvert(), py::arg("index_to_world").noconvert(),
             py::arg("value_scale"), py::arg("threads") = 0, py::keep_alive<1, 2>(),
             "q: uint16 (nz, ny, nx), C-contiguous (kept alive, read in place); "
             "index_to_world: float64 (4, 4) mapping (i, j, k, 1) to patient mm; value_scale: "
             "value units per quantized step.")
        .def("set_transfer", &RayCaster::set_transfer, py::arg("table"),
             "Use a copy of `table` for the following frames.")
        .def(
            "render",
            [](RayCaster& self, const ViewSpec& view, const RenderParams& params) {
                view.validate();
                py::array_t<float> out({static_cast<py::ssize_t>(view.height),
                                        static_cast<py::ssize_t>(view.width), py::ssize_t{4}});
                float* dst = out.mutable_data();
                {
                    py::gil_scoped_release release;
                    self.render(view, params, dst);
                }
                return out;
            },
            py::arg("view"), py::arg("params"),
            "Render one frame: float32 (height, width, 4) premultiplied RGBA.")
        .def(
            "render_pixel",
            [](RayCaster& self, const ViewSpec& view, const RenderParams& params, int px, int py) {
                float rgba[4];
                {
                    py::gil_scoped_release release;
                    self.render_pixel(view, params, px, py, rgba);
                }
                return py::make_tuple(rgba[0], rgba[1], rgba[2], rgba[3]);
            },
            py::arg("view"), py::arg("params"), py::arg("x"), py::arg("y"),
            "Render one pixel exactly as render() would (premultiplied RGBA tuple).")
        .def(
            "prepare_gradients",
            [](RayCaster& self, int threads) {
                py::gil_scoped_release release;
                self.prepare_gradients(threads);
            },
            py::arg("threads") = 0, "Compute the gradient field now instead of at first use.")
        .def_property_readonly("memory_bytes", &RayCaster::memory_bytes)
        .def_property_readonly("gradient_bytes", &RayCaster::gradient_bytes)
        .def("__repr__", [](const RayCaster& self) {
            const VolumeGrid& g = self.grid();
            return "RayCaster(" + std::to_string(g.nz) + "x" + std::to_string(g.ny) + "x" +
                   std::to_string(g.nx) + ", memory_bytes=" + std::to_string(self.memory_bytes()) +
                   ")";
        });
}
