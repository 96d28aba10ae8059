// The core's views of the caller's numpy arrays: strided vectors and matrices (row-major
// indexing, any strides) and the slices of the flat buffers' layouts.
// (private to coopctrl; bound in core.cpp)
#pragma once

#include <cstdint>

namespace coopctrl {

using Index = std::int64_t;

// -- views ----------------------------------------------------------------------------------------

/// A strided vector view.
struct Vec {
  double* p = nullptr;
  Index n = 0;
  Index s = 1;
  double& operator[](Index i) const { return p[i * s]; }
  Vec segment(Index offset, Index size) const { return {p + offset * s, size, s}; }
};

/// A strided matrix view (row i, column j at p[i s0 + j s1]).
struct Mat {
  double* p = nullptr;
  Index r = 0, c = 0;
  Index s0 = 0, s1 = 1;
  double& operator()(Index i, Index j) const { return p[i * s0 + j * s1]; }
  Mat block(Index i0, Index j0, Index rows, Index cols) const {
    return {p + i0 * s0 + j0 * s1, rows, cols, s0, s1};
  }
};

/// Views of a contiguous local buffer.
inline Vec vec(double* p, Index n) { return {p, n, 1}; }
inline Mat mat(double* p, Index r, Index c) { return {p, r, c, c, 1}; }

/// A flat buffer's slices (the layouts of core.cpp): 3- and 6-vectors, 3x3 and 6x6 matrices.
inline Vec v3(const Vec& x, Index o) { return x.segment(o, 3); }
inline Vec v6(const Vec& x, Index o) { return x.segment(o, 6); }
inline Mat m3(const Vec& x, Index o) { return {x.p + o * x.s, 3, 3, 3 * x.s, x.s}; }
inline Mat m6(const Vec& x, Index o) { return {x.p + o * x.s, 6, 6, 6 * x.s, x.s}; }

}  // namespace coopctrl
