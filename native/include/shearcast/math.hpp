// SPDX-License-Identifier: BSD-3-Clause
// Small fixed-size vector and matrix types for geometry set-up (not for inner loops,
// which work on plain floats; matrices are row-major: m[r][c]), and the int floor / ceil
// those loops use.
#pragma once

#include <array>
#include <cmath>

namespace shearcast {

// floor(x) and ceil(x) as an int without a libm call (SSE4.1's rounding instructions are not
// in the baseline), for x (float or double) well inside the int range.
template <typename T>
inline int ifloor(T x) {
    const int i = static_cast<int>(x);
    return i - (x < static_cast<T>(i) ? 1 : 0);
}
template <typename T>
inline int iceil(T x) {
    const int i = static_cast<int>(x);
    return i + (static_cast<T>(i) < x ? 1 : 0);
}

struct Vec3 {
    double x = 0.0, y = 0.0, z = 0.0;

    constexpr double operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
    double& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
};

inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline Vec3 operator*(Vec3 a, double s) { return s * a; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double length(Vec3 a) { return std::sqrt(dot(a, a)); }
inline Vec3 normalize(Vec3 a) {
    const double l = length(a);
    return l > 0.0 ? (1.0 / l) * a : a;
}

struct Mat3 {
    std::array<std::array<double, 3>, 3> m{};

    static Mat3 identity() {
        Mat3 r;
        for (int i = 0; i < 3; ++i) r.m[i][i] = 1.0;
        return r;
    }
    Vec3 operator*(Vec3 v) const {
        return {m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
                m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
                m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z};
    }
    Mat3 transposed() const {
        Mat3 r;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) r.m[i][j] = m[j][i];
        return r;
    }
    double determinant() const {
        return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
               m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
               m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    }
    // Inverse; the caller checks determinant() first (returns zeros when singular).
    Mat3 inverse() const {
        const double det = determinant();
        Mat3 r;
        if (det == 0.0) return r;
        const double s = 1.0 / det;
        r.m[0][0] = s * (m[1][1] * m[2][2] - m[1][2] * m[2][1]);
        r.m[0][1] = s * (m[0][2] * m[2][1] - m[0][1] * m[2][2]);
        r.m[0][2] = s * (m[0][1] * m[1][2] - m[0][2] * m[1][1]);
        r.m[1][0] = s * (m[1][2] * m[2][0] - m[1][0] * m[2][2]);
        r.m[1][1] = s * (m[0][0] * m[2][2] - m[0][2] * m[2][0]);
        r.m[1][2] = s * (m[0][2] * m[1][0] - m[0][0] * m[1][2]);
        r.m[2][0] = s * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        r.m[2][1] = s * (m[0][1] * m[2][0] - m[0][0] * m[2][1]);
        r.m[2][2] = s * (m[0][0] * m[1][1] - m[0][1] * m[1][0]);
        return r;
    }
};

inline Mat3 operator*(const Mat3& a, const Mat3& b) {
    Mat3 r;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k) r.m[i][j] += a.m[i][k] * b.m[k][j];
    return r;
}

// Affine transform p' = linear * p + offset (the top three rows of a 4x4 matrix).
struct Affine3 {
    Mat3 linear = Mat3::identity();
    Vec3 offset{};

    Vec3 apply(Vec3 p) const { return linear * p + offset; }
    Vec3 apply_vector(Vec3 v) const { return linear * v; }
    Affine3 inverse() const {
        Affine3 r;
        r.linear = linear.inverse();
        r.offset = -1.0 * (r.linear * offset);
        return r;
    }
    // Build from a row-major 4x4 array whose last row is (0, 0, 0, 1).
    static Affine3 from_rows(const double* m16) {
        Affine3 a;
        for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c) a.linear.m[r][c] = m16[r * 4 + c];
            a.offset[r] = m16[r * 4 + 3];
        }
        return a;
    }
};

inline Affine3 operator*(const Affine3& a, const Affine3& b) {
    Affine3 r;
    r.linear = a.linear * b.linear;
    r.offset = a.linear * b.offset + a.offset;
    return r;
}

}  // namespace shearcast
