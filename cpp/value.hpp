// A law's operand: a number or an array (the 1-D study runs the laws on floats, 6-D on
// arrays; one implementation serves both), and the few products the laws need.
// (private to coopctrl; bound in core.cpp)
#pragma once

#include <initializer_list>
#include <stdexcept>
#include <string>
#include <vector>

#include "views.hpp"

namespace coopctrl {

// -- generic values: a number or an array --------------------------------------------------------

/// A law's operand or result: a number (ndim 0, broadcast against any vector), a vector or a
/// matrix (row-major), owned; small ones live inline.
class Value {
 public:
  int ndim = 0;
  Index rows = 1, cols = 1;

  Value() = default;
  static Value number(double x) {
    Value out;
    out.inline_[0] = x;
    return out;
  }
  static Value vector(Index n) { return Value(1, n, 1); }
  static Value matrix(Index r, Index c) { return Value(2, r, c); }
  static Value of(const Vec& x) {
    Value out = vector(x.n);
    for (Index i = 0; i < x.n; ++i) out[i] = x[i];
    return out;
  }
  static Value of(const Mat& x) {
    Value out = matrix(x.r, x.c);
    for (Index i = 0; i < x.r; ++i) {
      for (Index j = 0; j < x.c; ++j) out(i, j) = x(i, j);
    }
    return out;
  }

  Index size() const { return rows * cols; }
  double* data() { return size() <= kInline ? inline_ : heap_.data(); }
  const double* data() const { return size() <= kInline ? inline_ : heap_.data(); }
  double& operator[](Index i) { return data()[i]; }
  double& operator()(Index i, Index j) { return data()[i * cols + j]; }
  double operator()(Index i, Index j) const { return data()[i * cols + j]; }
  /// Entry i, a number broadcast.
  double at(Index i) const { return ndim == 0 ? inline_[0] : data()[i]; }

 private:
  static constexpr Index kInline = 36;
  Value(int dims, Index r, Index c) : ndim(dims), rows(r), cols(c) {
    if (size() > kInline) heap_.assign(static_cast<size_t>(size()), 0.0);
  }
  double inline_[kInline] = {0.0};
  std::vector<double> heap_;
};

/// An elementwise result for these operands: a number when every one is, else a vector of their
/// common length (std::invalid_argument for a matrix or vectors of different lengths).
inline Value elementwise(std::initializer_list<const Value*> xs) {
  Index n = -1;
  for (const Value* x : xs) {
    if (x->ndim == 0) continue;
    if (x->ndim != 1) throw std::invalid_argument("expected numbers or vectors");
    if (n >= 0 && x->rows != n) {
      throw std::invalid_argument("vectors of different lengths: " + std::to_string(n) +
                                  " and " + std::to_string(x->rows));
    }
    n = x->rows;
  }
  return n < 0 ? Value::number(0.0) : Value::vector(n);
}

/// `A @ x`, or `A * x` for a number A.
inline Value apply(const Value& A, const Value& x) {
  if (A.ndim == 0) {
    Value out = elementwise({&x});
    for (Index i = 0; i < out.size(); ++i) out[i] = A.at(0) * x.at(i);
    return out;
  }
  if (A.ndim != 2 || x.ndim != 1 || A.cols != x.rows) {
    throw std::invalid_argument("a matrix times a vector of its column count expected");
  }
  Value out = Value::vector(A.rows);
  const double *a = A.data(), *xs = x.data();  // row-major, fetched once
  for (Index i = 0; i < A.rows; ++i) {
    double s = 0.0;
    for (Index j = 0; j < A.cols; ++j) s += a[i * A.cols + j] * xs[j];
    out[i] = s;
  }
  return out;
}

/// `A @ B` (skipping zero entries of A), or `A * B` for numbers.
inline Value matmul(const Value& A, const Value& B) {
  if (A.ndim == 0 && B.ndim == 0) return Value::number(A.at(0) * B.at(0));
  if (A.ndim != 2 || B.ndim != 2 || A.cols != B.rows) {
    throw std::invalid_argument("two numbers or two conforming matrices expected");
  }
  Value out = Value::matrix(A.rows, B.cols);
  const double *a = A.data(), *b = B.data();  // row-major, fetched once
  double* o = out.data();
  for (Index i = 0; i < A.rows; ++i) {
    for (Index r = 0; r < A.cols; ++r) {
      const double air = a[i * A.cols + r];
      if (air != 0.0) {
        for (Index j = 0; j < B.cols; ++j) o[i * B.cols + j] += air * b[r * B.cols + j];
      }
    }
  }
  return out;
}

/// `A @ B^T`, or `A * B` for numbers.
inline Value matmul_bt(const Value& A, const Value& B) {
  if (A.ndim == 0 && B.ndim == 0) return Value::number(A.at(0) * B.at(0));
  if (A.ndim != 2 || B.ndim != 2 || A.cols != B.cols) {
    throw std::invalid_argument("two numbers or two matrices with as many columns expected");
  }
  Value out = Value::matrix(A.rows, B.rows);
  const double *a = A.data(), *b = B.data();  // row-major, fetched once
  double* o = out.data();
  for (Index i = 0; i < A.rows; ++i) {
    for (Index j = 0; j < B.rows; ++j) {
      double s = 0.0;
      for (Index r = 0; r < A.cols; ++r) s += a[i * A.cols + r] * b[j * B.cols + r];
      o[i * B.rows + j] = s;
    }
  }
  return out;
}

}  // namespace coopctrl
