// SPDX-License-Identifier: BSD-3-Clause
// Bindings of the types every renderer shares (docs/architecture.md, "Python <-> native
// interface"): TransferTable, Lighting, ViewSpec, RenderParams and compose_rgba8. Names are
// the C++ names. Arrays are exact-dtype and C-contiguous; enums travel as strings.
#include <pybind11/stl.h>

#include <array>
#include <cmath>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "common.hpp"
#include "shearcast/classify.hpp"
#include "shearcast/compose.hpp"
#include "shearcast/parallel.hpp"
#include "shearcast/render_params.hpp"
#include "shearcast/shading.hpp"
#include "shearcast/view.hpp"

namespace py = pybind11;
using namespace shearcast;
using namespace shearcast::bindings;

namespace {

py::tuple vec_tuple(const Vec3& v) { return py::make_tuple(v.x, v.y, v.z); }

Vec3 tuple_vec(const std::array<double, 3>& t) { return {t[0], t[1], t[2]}; }

std::array<double, 3> vec_array(const Vec3& v) { return {v.x, v.y, v.z}; }

const char* projection_name(Projection p) {
    return p == Projection::parallel ? "parallel" : "perspective";
}

Projection parse_projection(const std::string& s) {
    if (s == "parallel") return Projection::parallel;
    if (s == "perspective") return Projection::perspective;
    throw ParameterError("projection must be one of parallel, perspective; got '" + s + "'");
}

// A 4x4 float64 array as a row-major affine; the last row must be (0, 0, 0, 1).
Affine3 affine_from_array(const py::array& a, const char* name) {
    const CArray<double> m = require_array<double>(a, name, {4, 4});
    const double* d = m.data();
    for (int n = 0; n < 16; ++n) {
        if (!std::isfinite(d[n])) throw ParameterError(std::string(name) + " must be finite");
    }
    if (d[12] != 0.0 || d[13] != 0.0 || d[14] != 0.0 || d[15] != 1.0) {
        throw ParameterError(std::string(name) + " must be affine (last row 0, 0, 0, 1)");
    }
    return Affine3::from_rows(d);
}

py::array_t<double> affine_to_array(const Affine3& a) {
    py::array_t<double> out({4, 4});
    double* d = out.mutable_data();
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) d[r * 4 + c] = a.linear.m[r][c];
        d[r * 4 + 3] = a.offset[r];
    }
    d[12] = d[13] = d[14] = 0.0;
    d[15] = 1.0;
    return out;
}

// A float64 (n, 4) array of rows (a, b, c, d) as clip planes.
std::vector<ClipPlane> clip_planes_from_array(const py::array& a) {
    const CArray<double> planes = require_array<double>(a, "clip_planes", {-1, 4});
    std::vector<ClipPlane> v(static_cast<std::size_t>(planes.shape(0)));
    const double* d = planes.data();
    for (ClipPlane& c : v) {
        c = {d[0], d[1], d[2], d[3]};
        d += 4;
    }
    return v;
}

std::string lighting_repr(const Lighting& l) {
    std::ostringstream s;
    s << "Lighting(enabled=" << (l.enabled ? "True" : "False") << ", ambient=" << l.ambient
      << ", diffuse=" << l.diffuse << ", specular=" << l.specular
      << ", shininess=" << l.shininess << ", to_light=(" << l.to_light.x << ", "
      << l.to_light.y << ", " << l.to_light.z << "), to_viewer=(" << l.to_viewer.x << ", "
      << l.to_viewer.y << ", " << l.to_viewer.z << "))";
    return s.str();
}

}  // namespace

void bind_core(py::module_& m) {
    // Transfer tables (classify.hpp): rgba (N, 4) over q in [0, q_max], alpha per reference
    // length. Copies its inputs.
    py::class_<TransferTable>(m, "TransferTable",
                              "A transfer function sampled over the quantized value range.")
        .def(py::init([](const py::array& rgba, double q_max, double reference_length) {
                 const CArray<float> t = require_array<float>(rgba, "rgba", {-1, 4});
                 if (t.shape(0) > (1 << 16)) {
                     throw ParameterError("rgba must have 2..65536 rows, got " +
                                          std::to_string(t.shape(0)));
                 }
                 return TransferTable(t.data(), static_cast<int>(t.shape(0)), q_max,
                                      reference_length);
             }),
             py::arg("rgba").noconvert(), py::arg("q_max"), py::arg("reference_length"))
        .def(
            "set_gradient_opacity",
            [](TransferTable& self, const py::array& factors, double max_magnitude) {
                const CArray<float> f = require_array<float>(factors, "factors", {-1});
                if (f.shape(0) > (1 << 16)) {
                    throw ParameterError("factors must have 2..65536 entries");
                }
                self.set_gradient_opacity(f.data(), static_cast<int>(f.shape(0)), max_magnitude);
            },
            py::arg("factors").noconvert(), py::arg("max_magnitude"),
            "Multiply alpha by factors sampled over |gradient| in [0, max_magnitude] "
            "(value units per mm).")
        .def("corrected", &TransferTable::corrected, py::arg("step_mm"),
             "A copy with alpha corrected for sample distance step_mm.")
        .def("any_visible", &TransferTable::any_visible, py::arg("lo"), py::arg("hi"))
        .def_property_readonly("entries", &TransferTable::entries)
        .def_property_readonly("q_max", &TransferTable::q_max)
        .def_property_readonly("reference_length", &TransferTable::reference_length)
        .def_property_readonly("has_gradient_opacity", &TransferTable::has_gradient_opacity)
        .def_property_readonly("rgba",
                               [](const TransferTable& t) {
                                   py::array_t<float> out({t.entries(), 4});
                                   std::copy(t.rgba(), t.rgba() + 4 * t.entries(),
                                             out.mutable_data());
                                   return out;
                               })
        .def("__repr__", [](const TransferTable& t) {
            std::ostringstream s;
            s << "TransferTable(entries=" << t.entries() << ", q_max=" << t.q_max()
              << ", reference_length=" << t.reference_length()
              << (t.has_gradient_opacity() ? ", gradient_opacity" : "") << ")";
            return s.str();
        });

    // Phong lighting (shading.hpp); directions in patient space.
    // Every class below also takes all its fields at once, keyword-only, so a frame builds
    // each object in one call instead of one attribute set per field; the defaults are those
    // of the default-constructed C++ struct.
    const Lighting default_lighting;
    py::class_<Lighting>(m, "Lighting", "Phong lighting coefficients and directions.")
        .def(py::init([](bool enabled, float ambient, float diffuse, float specular,
                         float shininess, const std::array<double, 3>& to_light,
                         const std::array<double, 3>& to_viewer) {
                 Lighting l;
                 l.enabled = enabled;
                 l.ambient = ambient;
                 l.diffuse = diffuse;
                 l.specular = specular;
                 l.shininess = shininess;
                 l.to_light = tuple_vec(to_light);
                 l.to_viewer = tuple_vec(to_viewer);
                 return l;
             }),
             py::kw_only(), py::arg("enabled") = default_lighting.enabled,
             py::arg("ambient") = default_lighting.ambient,
             py::arg("diffuse") = default_lighting.diffuse,
             py::arg("specular") = default_lighting.specular,
             py::arg("shininess") = default_lighting.shininess,
             py::arg("to_light") = vec_array(default_lighting.to_light),
             py::arg("to_viewer") = vec_array(default_lighting.to_viewer))
        .def_readwrite("enabled", &Lighting::enabled)
        .def_readwrite("ambient", &Lighting::ambient)
        .def_readwrite("diffuse", &Lighting::diffuse)
        .def_readwrite("specular", &Lighting::specular)
        .def_readwrite("shininess", &Lighting::shininess)
        .def_property(
            "to_light", [](const Lighting& l) { return vec_tuple(l.to_light); },
            [](Lighting& l, const std::array<double, 3>& v) { l.to_light = tuple_vec(v); })
        .def_property(
            "to_viewer", [](const Lighting& l) { return vec_tuple(l.to_viewer); },
            [](Lighting& l, const std::array<double, 3>& v) { l.to_viewer = tuple_vec(v); })
        .def("validate", &Lighting::validate)
        .def("__repr__", &lighting_repr);

    // The camera as the core sees it (view.hpp).
    const ViewSpec default_view;
    py::class_<ViewSpec>(m, "ViewSpec", "Projection, image size and the index -> eye matrix.")
        .def(py::init([](const std::string& projection, const std::optional<py::array>& index_to_eye,
                         double pixel_size, double focal, int width, int height) {
                 ViewSpec v;
                 v.projection = parse_projection(projection);
                 if (index_to_eye) v.index_to_eye = affine_from_array(*index_to_eye, "index_to_eye");
                 v.pixel_size = pixel_size;
                 v.focal = focal;
                 v.width = width;
                 v.height = height;
                 return v;
             }),
             py::kw_only(), py::arg("projection") = projection_name(default_view.projection),
             py::arg("index_to_eye") = py::none(), py::arg("pixel_size") = default_view.pixel_size,
             py::arg("focal") = default_view.focal, py::arg("width") = default_view.width,
             py::arg("height") = default_view.height,
             "All fields keyword-only; index_to_eye None is the identity.")
        .def_static(
            "from_rows",
            [](const std::string& projection, const std::array<double, 12>& rows, double pixel_size,
               double focal, int width, int height) {
                // The per-frame path of Camera: the matrix's first three rows as 12 floats
                // (no array to check; finiteness is checked here, the rest by validate()).
                ViewSpec v;
                v.projection = parse_projection(projection);
                for (double d : rows) {
                    if (!std::isfinite(d)) throw ParameterError("index_to_eye must be finite");
                }
                double m[16];
                std::copy(rows.begin(), rows.end(), m);
                m[12] = m[13] = m[14] = 0.0;
                m[15] = 1.0;
                v.index_to_eye = Affine3::from_rows(m);
                v.pixel_size = pixel_size;
                v.focal = focal;
                v.width = width;
                v.height = height;
                return v;
            },
            py::arg("projection"), py::arg("rows"), py::arg("pixel_size"), py::arg("focal"),
            py::arg("width"), py::arg("height"),
            "The same ViewSpec from index_to_eye's first three rows, 12 floats in row order "
            "(positional: the per-frame path).")
        .def_property(
            "projection", [](const ViewSpec& v) { return projection_name(v.projection); },
            [](ViewSpec& v, const std::string& s) { v.projection = parse_projection(s); })
        .def_readwrite("pixel_size", &ViewSpec::pixel_size)
        .def_readwrite("focal", &ViewSpec::focal)
        .def_readwrite("width", &ViewSpec::width)
        .def_readwrite("height", &ViewSpec::height)
        .def_property(
            "index_to_eye", [](const ViewSpec& v) { return affine_to_array(v.index_to_eye); },
            [](ViewSpec& v, const py::array& a) {
                v.index_to_eye = affine_from_array(a, "index_to_eye");
            },
            "float64 (4, 4): voxel index (i, j, k, 1) -> eye space, mm.")
        .def("validate", &ViewSpec::validate)
        .def("__repr__", [](const ViewSpec& v) {
            std::ostringstream s;
            s << "ViewSpec(projection='" << projection_name(v.projection)
              << "', width=" << v.width << ", height=" << v.height
              << ", pixel_size=" << v.pixel_size << ", focal=" << v.focal << ")";
            return s.str();
        });

    // Per-frame options (render_params.hpp).
    const RenderParams default_params;
    py::class_<RenderParams>(m, "RenderParams", "Per-frame rendering options.")
        .def(py::init([](const std::string& mode, double step, double max_ray_opacity,
                         const Lighting& lighting, const std::array<float, 4>& background,
                         float iso_value, const std::array<double, 6>& crop,
                         const std::optional<py::array>& clip_planes, bool empty_space_skipping,
                         int threads) {
                 RenderParams p;
                 p.mode = parse_mode(mode);
                 p.step = step;
                 p.max_ray_opacity = max_ray_opacity;
                 p.lighting = lighting;
                 p.background = background;
                 p.iso_value = iso_value;
                 p.crop = crop;
                 if (clip_planes) p.clip_planes = clip_planes_from_array(*clip_planes);
                 p.empty_space_skipping = empty_space_skipping;
                 p.threads = threads;
                 return p;
             }),
             py::kw_only(), py::arg("mode") = mode_name(default_params.mode),
             py::arg("step") = default_params.step,
             py::arg("max_ray_opacity") = default_params.max_ray_opacity,
             py::arg("lighting") = default_params.lighting,
             py::arg("background") = default_params.background,
             py::arg("iso_value") = default_params.iso_value, py::arg("crop") = default_params.crop,
             py::arg("clip_planes") = py::none(),
             py::arg("empty_space_skipping") = default_params.empty_space_skipping,
             py::arg("threads") = default_params.threads,
             "All fields keyword-only; clip_planes None is no plane.")
        .def_property(
            "mode", [](const RenderParams& p) { return mode_name(p.mode); },
            [](RenderParams& p, const std::string& s) { p.mode = parse_mode(s); })
        .def_readwrite("step", &RenderParams::step)
        .def_readwrite("max_ray_opacity", &RenderParams::max_ray_opacity)
        .def_readwrite("lighting", &RenderParams::lighting)
        .def_property(
            "background",
            [](const RenderParams& p) {
                return py::make_tuple(p.background[0], p.background[1], p.background[2],
                                      p.background[3]);
            },
            [](RenderParams& p, const std::array<float, 4>& b) { p.background = b; })
        .def_readwrite("iso_value", &RenderParams::iso_value)
        .def_property(
            "crop",
            [](const RenderParams& p) {
                const auto& c = p.crop;
                return py::make_tuple(c[0], c[1], c[2], c[3], c[4], c[5]);
            },
            [](RenderParams& p, const std::array<double, 6>& c) { p.crop = c; },
            "(i0, i1, j0, j1, k0, k1) in voxel index space, inclusive voxel centres.")
        .def_property(
            "clip_planes",
            [](const RenderParams& p) {
                const auto n = static_cast<py::ssize_t>(p.clip_planes.size());
                py::array_t<double> out({n, py::ssize_t{4}});
                double* d = out.mutable_data();
                for (const ClipPlane& c : p.clip_planes) {
                    *d++ = c.a;
                    *d++ = c.b;
                    *d++ = c.c;
                    *d++ = c.d;
                }
                return out;
            },
            [](RenderParams& p, const py::array& a) { p.clip_planes = clip_planes_from_array(a); },
            "float64 (n, 4) rows (a, b, c, d) in index space; a*i + b*j + c*k + d < 0 is "
            "removed.")
        .def_readwrite("empty_space_skipping", &RenderParams::empty_space_skipping)
        .def_readwrite("threads", &RenderParams::threads)
        .def(
            "with_directions",
            [](const RenderParams& p, const std::array<double, 3>& to_light,
               const std::array<double, 3>& to_viewer) {
                RenderParams q = p;
                q.lighting.to_light = tuple_vec(to_light);
                q.lighting.to_viewer = tuple_vec(to_viewer);
                return q;
            },
            py::arg("to_light"), py::arg("to_viewer"),
            "A copy with the lighting's directions replaced (a frame from another camera "
            "under a headlight; the renderers validate it as any other).")
        .def("validate", &RenderParams::validate)
        .def("__repr__", [](const RenderParams& p) {
            std::ostringstream s;
            s << "RenderParams(mode='" << mode_name(p.mode) << "', step=" << p.step
              << ", max_ray_opacity=" << p.max_ray_opacity << ", iso_value=" << p.iso_value
              << ", clip_planes=" << p.clip_planes.size()
              << ", empty_space_skipping=" << (p.empty_space_skipping ? "True" : "False")
              << ", threads=" << p.threads << ")";
            return s.str();
        });

    m.def("prewake_pool", &prewake_pool,
          "Wake the worker pool's sleeping threads ahead of a frame (they spin for work for a "
          "while): Renderer.render calls it first, so the wake-up overlaps its Python work.");

    m.def(
        "compose_rgba8",
        [](const py::array& premultiplied, const std::array<float, 4>& background) {
            const CArray<float> img =
                require_array<float>(premultiplied, "premultiplied", {-1, -1, 4});
            const auto h = img.shape(0), w = img.shape(1);
            py::array_t<std::uint8_t> out({h, w, py::ssize_t{4}});
            const float* src = img.data();
            std::uint8_t* dst = out.mutable_data();
            {
                py::gil_scoped_release release;
                compose_rgba8(src, static_cast<int>(w), static_cast<int>(h), background, dst);
            }
            return out;
        },
        py::arg("premultiplied").noconvert(), py::arg("background"),
        "Composite a premultiplied float32 (h, w, 4) image over a straight RGBA background "
        "and return straight uint8 RGBA (h, w, 4), rounded to nearest.");
}
