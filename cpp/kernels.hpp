// The small dense algebra of a control step (private to coopctrl; bound in core.cpp).
//
// Every equation of the control step that is not a Pinocchio algorithm is written here once:
// the impedance law (13)-(17), the estimator (22)-(23), the task-space terms (8) from M and J,
// the object's dynamics (11) and grasp kinematics (5)-(7), SO(3) logarithm and exponential, the
// joint-torque map (9), the reading checks and the plants' small maps. Arrays are strided views
// of the caller's numpy arrays (row-major indexing, any strides): the matrices are at most
// 6 x nv, where a loop beats a BLAS call.
//
// The laws of the first section are generic: an operand is a number or an array, numbers
// broadcast (the 1-D study runs them on floats, 6-D on arrays; one implementation serves both).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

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

// -- the impedance law (13)-(17) and the estimator (22)-(23): any dimension ----------------------

/// (17): xdd_cmd = xdd_d - D (xd_o - xd_d) - K error.
inline Value commanded_acceleration(const Value& error, const Value& xd_o, const Value& xd_d,
                                    const Value& xdd_d, const Value& D, const Value& K) {
  Value out = elementwise({&error, &xd_o, &xd_d, &xdd_d, &D, &K});
  for (Index i = 0; i < out.size(); ++i) {
    out[i] = xdd_d.at(i) - D.at(i) * (xd_o.at(i) - xd_d.at(i)) - K.at(i) * error.at(i);
  }
  return out;
}

/// (14) with (15): V = (1 + c) xdd_cmd + M_o^-1 (f - f_int + c b_o).
inline Value object_acceleration(const Value& xdd_cmd, const Value& wrench_obj,
                                 const Value& wrench_int_obj, const Value& inv_M_o,
                                 const Value& bias_o, double c) {
  Value rhs = elementwise({&wrench_obj, &wrench_int_obj, &bias_o});
  for (Index i = 0; i < rhs.size(); ++i) {
    rhs[i] = wrench_obj.at(i) - wrench_int_obj.at(i) + c * bias_o.at(i);
  }
  const Value demand = apply(inv_M_o, rhs);
  Value out = elementwise({&xdd_cmd, &demand});
  for (Index i = 0; i < out.size(); ++i) out[i] = (1.0 + c) * xdd_cmd.at(i) + demand.at(i);
  return out;
}

/// (13): U = -F + Lambda (J_oi V + dJ_oi xd_o) + mu + p.
inline Value task_wrench(const Value& V, const Value& wrench, const Value& Lambda,
                         const Value& J_oi, const Value& drift_ee, const Value& bias_ee) {
  const Value JV = apply(J_oi, V);
  Value inner = elementwise({&JV, &drift_ee});
  for (Index i = 0; i < inner.size(); ++i) inner[i] = JV.at(i) + drift_ee.at(i);
  const Value LJV = apply(Lambda, inner);
  Value out = elementwise({&wrench, &LJV, &bias_ee});
  for (Index i = 0; i < out.size(); ++i) out[i] = -wrench.at(i) + LJV.at(i) + bias_ee.at(i);
  return out;
}

/// U0 = U(F = 0): (17), then (14)-(15) and (13) with a zero reading.
inline Value task_wrench_offset(const Value& error, const Value& xd_o, const Value& xd_d,
                                const Value& xdd_d, const Value& D, const Value& K, double c,
                                const Value& wrench_int_obj, const Value& inv_M_o,
                                const Value& bias_o, const Value& Lambda, const Value& J_oi,
                                const Value& drift_ee, const Value& bias_ee) {
  const Value xdd_cmd = commanded_acceleration(error, xd_o, xd_d, xdd_d, D, K);
  Value zero = elementwise({&wrench_int_obj});  // 0 f_int
  const Value V0 = object_acceleration(xdd_cmd, zero, wrench_int_obj, inv_M_o, bias_o, c);
  return task_wrench(V0, zero, Lambda, J_oi, drift_ee, bias_ee);
}

/// dU/dF = Lambda J_oi M_o^-1 J_oi^T - I.
inline Value wrench_feedthrough(const Value& Lambda, const Value& J_oi, const Value& inv_M_o) {
  Value out = matmul_bt(matmul(matmul(Lambda, J_oi), inv_M_o), J_oi);
  if (out.ndim == 0) {
    out[0] -= 1.0;
  } else {
    for (Index i = 0; i < std::min(out.rows, out.cols); ++i) out(i, i) -= 1.0;
  }
  return out;
}

/// The paper's performance function and its rate: rho = span exp(-s t) + rho_inf,
/// d rho/dt = -s span exp(-s t) (span = rho_0 - rho_inf; t a time or a vector of times).
inline std::pair<Value, Value> exponential_performance(const Value& span, const Value& rho_inf,
                                                       double s, const Value& t) {
  Value rho = elementwise({&span, &rho_inf, &t});
  Value rate = rho;
  for (Index i = 0; i < rho.size(); ++i) {
    const double decay = span.at(i) * std::exp(-s * t.at(i));
    rho[i] = decay + rho_inf.at(i);
    rate[i] = -s * decay;
  }
  return {rho, rate};
}

/// (22)-(23) per axis with the barrier saturation: xi = e/rho with e = error/(1 - w);
/// (22) xd = 2k artanh(xi); (23) xdd = 2k (ed - xi rhod)/(rho (1 - xi^2)) with
/// ed = (xd_o - xd)/(1 - w); on an axis with |xi| >= xi_max the law uses xi clipped and its
/// acceleration is zero. Returns (xd, xdd, max |xi| unclipped, xi unclipped).
struct Rates {
  Value xd, xdd;
  double peak;
  Value xi;  // e/rho unclipped
};

inline Rates prescribed_performance_rates(const Value& error, const Value& xd_o,
                                          const Value& rho, const Value& rho_rate,
                                          const Value& k, double inv_one_minus_w,
                                          double xi_max) {
  Rates out{elementwise({&error, &xd_o, &rho, &rho_rate, &k}), Value(), 0.0, Value()};
  out.xdd = out.xd;
  Value& xi_raw = out.xi = out.xd;
  for (Index i = 0; i < out.xd.size(); ++i) {
    const double raw = error.at(i) * inv_one_minus_w / rho.at(i);
    xi_raw[i] = raw;
    const double xi = std::min(std::max(raw, -xi_max), xi_max);
    const double two_k = 2.0 * k.at(i);
    out.xd[i] = two_k * std::atanh(xi);
    const double ed = (xd_o.at(i) - out.xd[i]) * inv_one_minus_w;
    out.xdd[i] = two_k * (ed - xi * rho_rate.at(i)) / (rho.at(i) * (1.0 - xi * xi));
    out.peak = std::max(out.peak, std::abs(raw));
  }
  if (out.peak >= xi_max) {
    for (Index i = 0; i < out.xd.size(); ++i) {
      if (std::abs(xi_raw[i]) >= xi_max) out.xdd[i] = 0.0;
    }
  }
  return out;
}

// -- SO(3) ----------------------------------------------------------------------------------------

/// out[offset:offset+3] = log3(A B^T) for rotations A, B: theta a with theta in [0, pi].
inline void log3_of_product_bt(const Mat& A, const Mat& B, const Vec& out, Index offset) {
  double R[3][3];
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      R[i][j] = A(i, 0) * B(j, 0) + A(i, 1) * B(j, 1) + A(i, 2) * B(j, 2);
    }
  }
  const double vx = R[2][1] - R[1][2];  // vee(R - R^T) = 2 sin(theta) a
  const double vy = R[0][2] - R[2][0];
  const double vz = R[1][0] - R[0][1];
  const double cos_t = std::min(1.0, std::max(-1.0, 0.5 * (R[0][0] + R[1][1] + R[2][2] - 1.0)));
  const double sin_t = 0.5 * std::sqrt(vx * vx + vy * vy + vz * vz);
  const double theta = std::atan2(sin_t, cos_t);
  if (cos_t > -0.9) {  // away from pi: theta/(2 sin theta) vee(R - R^T), series near zero
    const double t2 = theta * theta;
    const double scale =
        theta < 1e-3 ? 0.5 + t2 / 12.0 + 7.0 * t2 * t2 / 720.0 : theta / (2.0 * sin_t);
    out[offset] = scale * vx;
    out[offset + 1] = scale * vy;
    out[offset + 2] = scale * vz;
    return;
  }
  // near pi: (R + R^T)/2 = cos(theta) I + (1 - cos(theta)) a a^T; the largest diagonal entry
  // gives the best-conditioned axis component, vee(R - R^T) the sign
  const double one_c = 1.0 - cos_t;
  const double d0 = R[0][0] - cos_t, d1 = R[1][1] - cos_t, d2 = R[2][2] - cos_t;
  double a0, a1, a2;
  if (d0 >= d1 && d0 >= d2) {
    a0 = std::sqrt(std::max(d0, 0.0) / one_c);
    a0 = vx >= 0.0 ? a0 : -a0;
    a1 = (R[0][1] + R[1][0]) / (2.0 * one_c * a0);
    a2 = (R[0][2] + R[2][0]) / (2.0 * one_c * a0);
  } else if (d1 >= d2) {
    a1 = std::sqrt(std::max(d1, 0.0) / one_c);
    a1 = vy >= 0.0 ? a1 : -a1;
    a0 = (R[0][1] + R[1][0]) / (2.0 * one_c * a1);
    a2 = (R[1][2] + R[2][1]) / (2.0 * one_c * a1);
  } else {
    a2 = std::sqrt(std::max(d2, 0.0) / one_c);
    a2 = vz >= 0.0 ? a2 : -a2;
    a0 = (R[0][2] + R[2][0]) / (2.0 * one_c * a2);
    a1 = (R[1][2] + R[2][1]) / (2.0 * one_c * a2);
  }
  const double s = theta / std::sqrt(a0 * a0 + a1 * a1 + a2 * a2);
  out[offset] = s * a0;
  out[offset + 1] = s * a1;
  out[offset + 2] = s * a2;
}

/// out = exp3(w) R (Rodrigues) for a rotation vector w and a rotation R.
inline void exp3_times(const double w[3], const Mat& R, const Mat& out) {
  const double theta2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
  double a, b;
  if (theta2 < 1e-8) {  // series: sin(t)/t = 1 - t^2/6, (1 - cos t)/t^2 = 1/2 - t^2/24
    a = 1.0 - theta2 / 6.0;
    b = 0.5 - theta2 / 24.0;
  } else {
    const double theta = std::sqrt(theta2);
    a = std::sin(theta) / theta;
    b = (1.0 - std::cos(theta)) / theta2;
  }
  const double x = w[0], y = w[1], z = w[2];
  double E[3][3];
  E[0][0] = 1.0 - b * (y * y + z * z);
  E[1][1] = 1.0 - b * (x * x + z * z);
  E[2][2] = 1.0 - b * (x * x + y * y);
  E[0][1] = b * x * y - a * z;
  E[1][0] = b * x * y + a * z;
  E[0][2] = b * x * z + a * y;
  E[2][0] = b * x * z - a * y;
  E[1][2] = b * y * z - a * x;
  E[2][1] = b * y * z + a * x;
  double product[3][3];  // out may alias R
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      product[i][j] = E[i][0] * R(0, j) + E[i][1] * R(1, j) + E[i][2] * R(2, j);
    }
  }
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out(i, j) = product[i][j];
  }
}

/// A point of the geodesic p = p_a + s d_p, R = exp3(s d_w) R_a (d = [d_p; d_w], world axes) at
/// path parameter s with rates ds, dds: xd = ds d, xdd = dds d.
inline void geodesic_point(const Vec& p_a, const Mat& R_a, const Vec& d, double s, double ds,
                           double dds, const Vec& p, const Mat& R, const Vec& xd,
                           const Vec& xdd) {
  double w[3];
  for (int i = 0; i < 3; ++i) {
    p[i] = p_a[i] + s * d[i];
    w[i] = s * d[3 + i];
  }
  exp3_times(w, R_a, R);
  for (int i = 0; i < 6; ++i) {
    xd[i] = ds * d[i];
    xdd[i] = dds * d[i];
  }
}

/// out = [p_o - p_d; log3(R_o R_d^T)]: the pose error in world axes.
inline void pose_error(const Vec& p_o, const Mat& R_o, const Vec& p_d, const Mat& R_d,
                       const Vec& out) {
  for (int i = 0; i < 3; ++i) out[i] = p_o[i] - p_d[i];
  log3_of_product_bt(R_o, R_d, out, 3);
}

// -- the object (11) and the grasp (5)-(7) -------------------------------------------------------

/// out = J_oi = [[I, -[l]x], [0, I]] (6).
inline void grasp_jacobian(const Vec& l, const Mat& out) {
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) out(i, j) = i == j ? 1.0 : 0.0;
  }
  out(0, 4) = l[2];
  out(0, 5) = -l[1];
  out(1, 3) = -l[2];
  out(1, 5) = l[0];
  out(2, 3) = l[1];
  out(2, 4) = -l[0];
}

/// out = dJ_oi xd_o = [w x (w x l); 0] (7).
inline void grasp_drift(const Vec& l, const Vec& w, const Vec& out) {
  const double cx = w[1] * l[2] - w[2] * l[1];
  const double cy = w[2] * l[0] - w[0] * l[2];
  const double cz = w[0] * l[1] - w[1] * l[0];
  out[0] = w[1] * cz - w[2] * cy;
  out[1] = w[2] * cx - w[0] * cz;
  out[2] = w[0] * cy - w[1] * cx;
  out[3] = out[4] = out[5] = 0.0;
}

/// out[3:, 3:] = R I_body R^T.
inline void rotate_inertia(const Mat& R, const Mat& I_body, const Mat& out) {
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double s = 0.0;
      for (int a = 0; a < 3; ++a) {
        const double ra = R(i, a);
        for (int b = 0; b < 3; ++b) s += ra * I_body(a, b) * R(j, b);
      }
      out(3 + i, 3 + j) = s;
    }
  }
}

/// out = M_o^-1 = blkdiag(I/m, R I_b^-1 R^T) (11).
inline void object_inverse_inertia(const Mat& R, double inv_mass, const Mat& inertia_body_inv,
                                   const Mat& out) {
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) out(i, j) = 0.0;
  }
  out(0, 0) = out(1, 1) = out(2, 2) = inv_mass;
  rotate_inertia(R, inertia_body_inv, out);
}

/// out = b_o = C_o xd_o + G_o = [-m g; w x (R I_b R^T w)] (11).
inline void object_bias(const Mat& R, const Vec& w, const Mat& inertia_body, const Vec& weight,
                        const Vec& out) {
  double Iw[3];
  for (int i = 0; i < 3; ++i) {  // R I_b R^T w
    double s = 0.0;
    for (int a = 0; a < 3; ++a) {
      double t = 0.0;
      for (int b = 0; b < 3; ++b) {
        t += inertia_body(a, b) * (R(0, b) * w[0] + R(1, b) * w[1] + R(2, b) * w[2]);
      }
      s += R(i, a) * t;
    }
    Iw[i] = s;
  }
  out[0] = weight[0];
  out[1] = weight[1];
  out[2] = weight[2];
  out[3] = w[1] * Iw[2] - w[2] * Iw[1];
  out[4] = w[2] * Iw[0] - w[0] * Iw[2];
  out[5] = w[0] * Iw[1] - w[1] * Iw[0];
}

/// (5)-(6) from one grasp: R_o = R_i R_oi^T, l = R_o l_b, p_o = p_i - l, xd_o = [v_i - w x l; w].
inline void object_state(const Mat& R_i, const Vec& p_i, const Vec& twist_i, const Mat& R_oi_T,
                         const Vec& l_body, const Mat& R_o, const Vec& p_o, const Vec& xd_o,
                         const Vec& l) {
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double s = 0.0;
      for (int k = 0; k < 3; ++k) s += R_i(i, k) * R_oi_T(k, j);
      R_o(i, j) = s;
    }
  }
  for (int i = 0; i < 3; ++i) {
    l[i] = R_o(i, 0) * l_body[0] + R_o(i, 1) * l_body[1] + R_o(i, 2) * l_body[2];
    p_o[i] = p_i[i] - l[i];
  }
  const double wx = twist_i[3], wy = twist_i[4], wz = twist_i[5];
  xd_o[0] = twist_i[0] - (wy * l[2] - wz * l[1]);
  xd_o[1] = twist_i[1] - (wz * l[0] - wx * l[2]);
  xd_o[2] = twist_i[2] - (wx * l[1] - wy * l[0]);
  xd_o[3] = wx;
  xd_o[4] = wy;
  xd_o[5] = wz;
}

// -- task-space terms (8) and the torque map (9) --------------------------------------------------

/// Lower Cholesky factor of A into L; false if A is not positive definite.
inline bool cholesky(const Mat& A, const Mat& L) {
  const Index n = A.r;
  for (Index j = 0; j < n; ++j) {
    double s = A(j, j);
    for (Index k = 0; k < j; ++k) s -= L(j, k) * L(j, k);
    if (!(s > 0.0)) return false;  // also catches NaN
    const double d = std::sqrt(s);
    L(j, j) = d;
    for (Index i = j + 1; i < n; ++i) {
      double t = A(i, j);
      for (Index k = 0; k < j; ++k) t -= L(i, k) * L(j, k);
      L(i, j) = t / d;
    }
    for (Index i = 0; i < j; ++i) L(i, j) = 0.0;
  }
  return true;
}

/// B = L^-1 B in place, L lower triangular.
inline void forward_substitute(const Mat& L, const Mat& B) {
  for (Index c = 0; c < B.c; ++c) {
    for (Index i = 0; i < B.r; ++i) {
      double s = B(i, c);
      for (Index k = 0; k < i; ++k) s -= L(i, k) * B(k, c);
      B(i, c) = s / L(i, i);
    }
  }
}

/// B = L^-T B in place, L lower triangular.
inline void back_substitute_t(const Mat& L, const Mat& B) {
  const Index n = B.r;
  for (Index c = 0; c < B.c; ++c) {
    for (Index i = n - 1; i >= 0; --i) {
      double s = B(i, c);
      for (Index k = i + 1; k < n; ++k) s -= L(k, i) * B(k, c);
      B(i, c) = s / L(i, i);
    }
  }
}

/// out = A^-1 from the Cholesky factor L of A.
inline void spd_inverse(const Mat& L, const Mat& out) {
  for (Index i = 0; i < out.r; ++i) {
    for (Index j = 0; j < out.c; ++j) out(i, j) = i == j ? 1.0 : 0.0;
  }
  forward_substitute(L, out);
  back_substitute_t(L, out);
}

/// Induced 1-norm (largest absolute column sum).
inline double norm1(const Mat& A) {
  double best = 0.0;
  for (Index j = 0; j < A.c; ++j) {
    double s = 0.0;
    for (Index i = 0; i < A.r; ++i) s += std::abs(A(i, j));
    best = std::max(best, s);
  }
  return best;
}

inline bool all_finite(const Vec& x) {
  for (Index i = 0; i < x.n; ++i) {
    if (!std::isfinite(x[i])) return false;
  }
  return true;
}

/// (8) from M, J, h, g, dJv: Lambda, Jbar^T, mu, p and the twist J v in place.
///
/// M = L L^T (Cholesky), Y = L^-1 J^T, A = J M^-1 J^T = Y^T Y, Lambda = A^-1 by Cholesky;
/// Jbar^T = Lambda J M^-1 = Lambda (L^-T Y)^T. When A is not positive definite or its reciprocal
/// 1-norm condition number is below rcond_min, A + damping tr(A)/6 I is inverted instead.
/// `work` is scratch of shape (2 nv + 12, max(nv, 6)). Returns 0 for a regular state, 1 when
/// Lambda was damped, -1 when M is not positive definite, -2 when q or v holds NaN or inf.
inline int task_space_terms(const Vec& q, const Vec& v, const Mat& M, const Mat& J,
                            const Vec& nle, const Vec& g, const Vec& dJv, double rcond_min,
                            double damping, const Mat& work, const Mat& Lambda, const Mat& JbarT,
                            const Vec& mu, const Vec& p, const Vec& twist) {
  if (!(all_finite(q) && all_finite(v))) return -2;
  const Index nv = M.r;
  for (int i = 0; i < 6; ++i) {
    double s = 0.0;
    for (Index k = 0; k < nv; ++k) s += J(i, k) * v[k];
    twist[i] = s;
  }
  const Mat L_M = work.block(0, 0, nv, nv);
  if (!cholesky(M, L_M)) return -1;
  const Mat MinvJT = work.block(nv, 0, nv, 6);  // Y, then L^-T Y = M^-1 J^T
  for (Index i = 0; i < nv; ++i) {
    for (int c = 0; c < 6; ++c) MinvJT(i, c) = J(c, i);
  }
  forward_substitute(L_M, MinvJT);
  const Mat A = work.block(2 * nv, 0, 6, 6);
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j <= i; ++j) {
      double s = 0.0;
      for (Index k = 0; k < nv; ++k) s += MinvJT(k, i) * MinvJT(k, j);
      A(i, j) = A(j, i) = s;
    }
  }
  back_substitute_t(L_M, MinvJT);
  const Mat L_A = work.block(2 * nv + 6, 0, 6, 6);
  int status = 0;
  if (cholesky(A, L_A)) {
    spd_inverse(L_A, Lambda);
    if (1.0 / (norm1(A) * norm1(Lambda)) < rcond_min) status = 1;
  } else {
    status = 1;
  }
  if (status == 1) {
    const double trace = A(0, 0) + A(1, 1) + A(2, 2) + A(3, 3) + A(4, 4) + A(5, 5);
    const double shift = damping * trace / 6.0;
    for (int i = 0; i < 6; ++i) A(i, i) += shift;
    if (!cholesky(A, L_A)) return -1;
    spd_inverse(L_A, Lambda);
  }
  for (int i = 0; i < 6; ++i) {
    for (Index k = 0; k < nv; ++k) {
      double s = 0.0;
      for (int j = 0; j < 6; ++j) s += Lambda(i, j) * MinvJT(k, j);
      JbarT(i, k) = s;
    }
  }
  for (int i = 0; i < 6; ++i) {
    double sp = 0.0, sh = 0.0;
    for (Index k = 0; k < nv; ++k) {
      sp += JbarT(i, k) * g[k];
      sh += JbarT(i, k) * nle[k];
    }
    double sd = 0.0;
    for (int j = 0; j < 6; ++j) sd += Lambda(i, j) * dJv[j];
    p[i] = sp;
    mu[i] = sh - sp - sd;
  }
  return status;
}

/// out = h + M (kp q_error + kd (v_ref - v)): a posture torque per unit inertia.
inline void null_space_torque(const Vec& h, const Mat& M, const Vec& v, const Vec& q_error,
                              const Vec& v_ref, double kp, double kd, const Vec& out) {
  for (Index i = 0; i < h.n; ++i) {
    double s = h[i];
    for (Index j = 0; j < h.n; ++j) s += M(i, j) * (kp * q_error[j] + kd * (v_ref[j] - v[j]));
    out[i] = s;
  }
}

/// A base that follows the object in the plane: q_ref[:3] = the base pose base_in_object (x, y,
/// yaw in the object's planar frame) carried to the world, the yaw the equivalent nearest q[2];
/// v_ref[:3] = (v_o + w_z x (p_ref - p_o), w_z), the rest of v_ref 0.
inline void planar_base_reference(const Vec& p_o, const Mat& R_o, const Vec& xd_o, const Vec& q,
                                  const Vec& base_in_object, const Vec& q_ref, const Vec& v_ref) {
  const double heading = std::atan2(R_o(1, 0), R_o(0, 0));
  const double c = std::cos(heading), s = std::sin(heading);
  const double rx = base_in_object[0], ry = base_in_object[1], ryaw = base_in_object[2];
  const double ref_x = p_o[0] + c * rx - s * ry;
  const double ref_y = p_o[1] + s * rx + c * ry;
  double turn = heading + ryaw - q[2];
  turn -= 2.0 * M_PI * std::floor(turn / (2.0 * M_PI) + 0.5);  // into [-pi, pi)
  q_ref[0] = ref_x;
  q_ref[1] = ref_y;
  q_ref[2] = q[2] + turn;
  const double w_z = xd_o[5];
  for (Index i = 0; i < v_ref.n; ++i) v_ref[i] = 0.0;
  v_ref[0] = xd_o[0] - w_z * (ref_y - p_o[1]);
  v_ref[1] = xd_o[1] + w_z * (ref_x - p_o[0]);
  v_ref[2] = w_z;
}

/// (9) in Khatib's form: out = J^T (U - Jbar^T tau_in) + tau_in = J^T U + N^T tau_in.
inline void joint_torque(const Mat& J, const Mat& JbarT, const Vec& U, const Vec& tau_in,
                         const Vec& out) {
  const Index nv = J.c;
  double r[6];
  for (int i = 0; i < 6; ++i) {
    double s = U[i];
    for (Index k = 0; k < nv; ++k) s -= JbarT(i, k) * tau_in[k];
    r[i] = s;
  }
  for (Index k = 0; k < nv; ++k) {
    double s = tau_in[k];
    for (int i = 0; i < 6; ++i) s += J(i, k) * r[i];
    out[k] = s;
  }
}

/// U = U0 + alpha F (the law is affine in the reading), then (9) into out.
inline void reading_torque(const Mat& J, const Mat& JbarT, const Vec& U0, const Mat& alpha,
                           const Vec& F, const Vec& tau_in, const Vec& out) {
  double U[6];
  for (int i = 0; i < 6; ++i) {
    double s = U0[i];
    for (int j = 0; j < 6; ++j) s += alpha(i, j) * F[j];
    U[i] = s;
  }
  joint_torque(J, JbarT, vec(U, 6), tau_in, out);
}

// -- one cooperative step in 6-D (docs/design.md Sec. 3) ----------------------------------------

/// (13)-(17) in 6-D with a zero reading: the pose error, M_o^-1, the task wrench U0 and the
/// feedthrough alpha = dU/dF, into the output views. The internal-force setpoint J_oi^T F_int is
/// constant in object axes (f_int_body); it is rotated to world axes here.
inline void cooperative_wrench(const Vec& p_o, const Mat& R_o, const Vec& xd_o, const Vec& l,
                               const Vec& p_d, const Mat& R_d, const Vec& xd_d, const Vec& xdd_d,
                               const Vec& D, const Vec& K, double c, double inv_mass,
                               const Mat& inertia_body, const Mat& inertia_body_inv,
                               const Vec& weight, const Vec& f_int_body, bool has_f_int,
                               const Mat& Lambda, const Vec& mu, const Vec& p, const Vec& error,
                               const Mat& inv_M_o, const Vec& U0, const Mat& alpha) {
  pose_error(p_o, R_o, p_d, R_d, error);
  double J_oi_buf[36];
  const Mat J_oi = mat(J_oi_buf, 6, 6);
  grasp_jacobian(l, J_oi);
  object_inverse_inertia(R_o, inv_mass, inertia_body_inv, inv_M_o);
  const Vec w = xd_o.segment(3, 3);
  double bias_buf[6];
  object_bias(R_o, w, inertia_body, weight, vec(bias_buf, 6));
  double f_int[6] = {0, 0, 0, 0, 0, 0};
  if (has_f_int) {
    for (int i = 0; i < 3; ++i) {
      double f = 0.0, t = 0.0;
      for (int j = 0; j < 3; ++j) {
        f += R_o(i, j) * f_int_body[j];
        t += R_o(i, j) * f_int_body[3 + j];
      }
      f_int[i] = f;
      f_int[3 + i] = t;
    }
  }
  double drift[6];
  grasp_drift(l, w, vec(drift, 6));
  double bias_ee[6];
  for (int i = 0; i < 6; ++i) bias_ee[i] = mu[i] + p[i];
  const Value lambda = Value::of(Lambda), grasp = Value::of(J_oi), inverse = Value::of(inv_M_o);
  const Value u0 = task_wrench_offset(
      Value::of(error), Value::of(xd_o), Value::of(xd_d), Value::of(xdd_d), Value::of(D),
      Value::of(K), c, Value::of(vec(f_int, 6)), inverse, Value::of(vec(bias_buf, 6)), lambda,
      grasp, Value::of(vec(drift, 6)), Value::of(vec(bias_ee, 6)));
  for (int i = 0; i < 6; ++i) U0[i] = u0.at(i);
  const Value a = wrench_feedthrough(lambda, grasp, inverse);
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) alpha(i, j) = a(i, j);
  }
}

/// One explicit Euler step on SE(3) with a world-axes twist [v; w]: p_out = p + dt v,
/// R_out = exp3(dt w) R.
inline void se3_euler_step(const Vec& p, const Mat& R, const Vec& twist, double dt,
                           const Vec& p_out, const Mat& R_out) {
  for (int i = 0; i < 3; ++i) p_out[i] = p[i] + dt * twist[i];
  double w[3];
  for (int i = 0; i < 3; ++i) w[i] = dt * twist[3 + i];
  exp3_times(w, R, R_out);
}

// -- the closed-chain plant (coopctrl.sim) --------------------------------------------------------

/// out = [R f; R tau] with R = R_joint R_in_joint: a constraint wrench lam, in the grasp frame's
/// axes, carried to world axes.
inline void grasp_wrench(const Mat& R_joint, const Mat& R_in_joint, const Vec& lam,
                         const Vec& out) {
  for (int i = 0; i < 3; ++i) {
    double f = 0.0, m = 0.0;
    for (int j = 0; j < 3; ++j) {
      double r = R_joint(i, 0) * R_in_joint(0, j);
      r += R_joint(i, 1) * R_in_joint(1, j);
      r += R_joint(i, 2) * R_in_joint(2, j);
      f += r * lam[j];
      m += r * lam[3 + j];
    }
    out[i] = f;
    out[3 + i] = m;
  }
}

/// max_j |tau_j|/limit_j over the first limit.n entries, and how many exceed one; with clip
/// those are clipped to +-limit_j in place.
inline std::pair<double, Index> effort_limits(const Vec& tau, const Vec& limit, bool clip) {
  double peak = 0.0;
  Index over = 0;
  for (Index j = 0; j < limit.n; ++j) {
    const double ratio = std::abs(tau[j]) / limit[j];
    peak = std::max(peak, ratio);
    if (ratio > 1.0) {
      ++over;
      if (clip) tau[j] = tau[j] > 0.0 ? limit[j] : -limit[j];
    }
  }
  return {peak, over};
}

// -- a controller's guards (coopctrl.safety) ------------------------------------------------------

constexpr int READING_OK = 0;
// plausible, within the tolerance of the previous one, while the object moves
constexpr int READING_UNCHANGED = 1;
constexpr int READING_NONFINITE = 2;
constexpr int READING_IMPLAUSIBLE = 3;

/// Classify a wrist reading F (6,): one of the READING_* codes.
///
/// Implausible: some joint would need |(J^T F)_j| > factor (limit_j + |g_j| + |(J^T W)_j|) to
/// balance it, W = [weight; l x weight] the whole object's weight at the grasp, or some axis
/// exceeds `bound`, or some axis jumps by more than `jump` from both the last raw reading
/// `previous` and the last good one (a lone sample: a step of the true wrench is held one
/// sample, then passes as it no longer jumps from `previous`). Unchanged:
/// max |F - previous| <= tolerance while the object moves (|v_o| or |w_o| above moving_speed).
inline int check_reading(const Vec& F, const Vec& previous, const Vec& good, bool has_good,
                         const Vec& jump, const Mat& J, const Vec& g, const Vec& limit,
                         const Vec& l, const Vec& weight, double factor, const Vec& bound,
                         double tolerance, const Vec& xd_o, double moving_speed) {
  for (int i = 0; i < 6; ++i) {
    if (!std::isfinite(F[i])) return READING_NONFINITE;
    if (std::abs(F[i]) > bound[i]) return READING_IMPLAUSIBLE;
  }
  if (has_good) {
    for (int i = 0; i < 6; ++i) {
      if (std::abs(F[i] - previous[i]) > jump[i] && std::abs(F[i] - good[i]) > jump[i]) {
        return READING_IMPLAUSIBLE;
      }
    }
  }
  double W[6];
  W[0] = weight[0];
  W[1] = weight[1];
  W[2] = weight[2];
  W[3] = l[1] * weight[2] - l[2] * weight[1];
  W[4] = l[2] * weight[0] - l[0] * weight[2];
  W[5] = l[0] * weight[1] - l[1] * weight[0];
  for (Index k = 0; k < J.c; ++k) {
    double tF = 0.0, tW = 0.0;
    for (int i = 0; i < 6; ++i) {
      tF += J(i, k) * F[i];
      tW += J(i, k) * W[i];
    }
    if (std::abs(tF) > factor * (limit[k] + std::abs(g[k]) + std::abs(tW))) {
      return READING_IMPLAUSIBLE;
    }
  }
  double change = 0.0;
  for (int i = 0; i < 6; ++i) change = std::max(change, std::abs(F[i] - previous[i]));
  if (change > tolerance) return READING_OK;
  const double v2 = xd_o[0] * xd_o[0] + xd_o[1] * xd_o[1] + xd_o[2] * xd_o[2];
  const double w2 = xd_o[3] * xd_o[3] + xd_o[4] * xd_o[4] + xd_o[5] * xd_o[5];
  const double s2 = moving_speed * moving_speed;
  return (v2 > s2 || w2 > s2) ? READING_UNCHANGED : READING_OK;
}

/// The first index j with |v_j| > limit_j, or -1.
inline Index first_beyond(const Vec& v, const Vec& limit) {
  for (Index j = 0; j < v.n; ++j) {
    if (std::abs(v[j]) > limit[j]) return j;
  }
  return -1;
}

/// good = previous = F: a good reading accepted.
inline void copy_reading(const Vec& F, const Vec& good, const Vec& previous) {
  for (int i = 0; i < 6; ++i) good[i] = previous[i] = F[i];
}

/// The safe-mode torque: out = g - J^T F_hold - brake M v with F_hold = [f; t - l x f] for
/// f_o = [f; t], the wrench the hand's share of the still object needs at its centre of mass.
inline void hold_torque(const Mat& J, const Mat& M, const Vec& g, const Vec& v, const Vec& l,
                        const Vec& f_o, double brake, const Vec& out) {
  double F[6];
  F[0] = f_o[0];
  F[1] = f_o[1];
  F[2] = f_o[2];
  F[3] = f_o[3] - (l[1] * f_o[2] - l[2] * f_o[1]);
  F[4] = f_o[4] - (l[2] * f_o[0] - l[0] * f_o[2]);
  F[5] = f_o[5] - (l[0] * f_o[1] - l[1] * f_o[0]);
  const Index nv = J.c;
  for (Index k = 0; k < nv; ++k) {
    double s = g[k];
    for (int i = 0; i < 6; ++i) s -= J(i, k) * F[i];
    for (Index j = 0; j < nv; ++j) s -= brake * M(k, j) * v[j];
    out[k] = s;
  }
}

// -- a controller's step in few crossings (coopctrl.controllers) ------------------------------
// A controller keeps its constants in one float64 buffer and its step's arrays in another; the
// layouts name the slices (Python takes views of the same slices).

struct Field {
  const char* name;
  int rows;  // 0: a number
  int cols;  // 0: a vector of `rows`
  Index size() const { return rows == 0 ? 1 : (cols == 0 ? rows : rows * cols); }
};

constexpr Field CONSTANTS_FIELDS[] = {
    {"D", 6, 0},          {"K", 6, 0},           {"c", 0, 0},
    {"inv_mass", 0, 0},   {"inertia", 3, 3},     {"inertia_inv", 3, 3},
    {"weight", 3, 0},     {"f_int", 6, 0},       {"has_f_int", 0, 0},
    {"R_oi_T", 3, 3},     {"l_body", 3, 0},      {"wrench_bound", 6, 0},
    {"spike_factor", 0, 0}, {"stuck_tolerance", 0, 0}, {"moving_speed", 0, 0},
    {"jump", 6, 0},
};
constexpr Field STEP_FIELDS[] = {
    {"R_o", 3, 3},  {"p_o", 3, 0},   {"xd_o", 6, 0},    {"l", 3, 0},       {"p_d", 3, 0},
    {"R_d", 3, 3},  {"xd_d", 6, 0},  {"xdd_d", 6, 0},   {"error", 6, 0},   {"inv_M_o", 6, 6},
    {"U0", 6, 0},   {"alpha", 6, 6}, {"reading", 6, 0},
};
// a follower's estimate: the committed one, the step's proposal, and the parameters of a
// prescribed-performance estimator with an exponential performance function (per axis)
constexpr Field ESTIMATE_FIELDS[] = {
    {"p_df", 3, 0},      {"R_df", 3, 3},    {"xd_df", 6, 0},     {"new_p_df", 3, 0},
    {"new_R_df", 3, 3},  {"new_xd_df", 6, 0}, {"rho_span", 6, 0}, {"rho_inf", 6, 0},
    {"rho_decay", 0, 0}, {"k", 6, 0},       {"inv_one_minus_w", 0, 0}, {"xi_max", 0, 0},
    {"xi", 6, 0},  // the step's e/rho, unclipped (FollowerController.normalized_error)
    {"rho", 6, 0},  // the step's rho(t - t0) (FollowerController.performance_bound)
};
// a controller's clock (NaN where not yet known) and the last estimate's max |xi|
constexpr Field CLOCK_FIELDS[] = {
    {"t_last", 0, 0}, {"offset", 0, 0}, {"longest", 0, 0}, {"t0", 0, 0}, {"peak", 0, 0},
};

template <size_t N>
constexpr Index offset_of(const Field (&fields)[N], size_t index) {
  Index at = 0;
  for (size_t i = 0; i < index; ++i) at += fields[i].size();
  return at;
}

template <size_t N>
constexpr Index size_of(const Field (&fields)[N]) {
  return offset_of(fields, N);
}

// offsets, in the order of the fields above
enum ConstantsField : size_t {
  K_D, K_K, K_C, K_INV_MASS, K_INERTIA, K_INERTIA_INV, K_WEIGHT, K_F_INT, K_HAS_F_INT, K_R_OI_T,
  K_L_BODY, K_BOUND, K_SPIKE, K_TOLERANCE, K_SPEED, K_JUMP
};
enum StepField : size_t {
  S_R_O, S_P_O, S_XD_O, S_L, S_P_D, S_R_D, S_XD_D, S_XDD_D, S_ERROR, S_INV_M_O, S_U0, S_ALPHA,
  S_READING
};
enum EstimateField : size_t {
  E_P, E_R, E_XD, E_NEW_P, E_NEW_R, E_NEW_XD, E_SPAN, E_RHO_INF, E_DECAY, E_K, E_INV_1MW,
  E_XI_MAX, E_XI, E_RHO
};

constexpr Index K(ConstantsField f) { return offset_of(CONSTANTS_FIELDS, f); }
constexpr Index S(StepField f) { return offset_of(STEP_FIELDS, f); }
enum ClockField : size_t { C_T_LAST, C_OFFSET, C_LONGEST, C_T0, C_PEAK };
constexpr Index E(EstimateField f) { return offset_of(ESTIMATE_FIELDS, f); }

constexpr int PATH_ROW = 20;  // a minimum-jerk path row: [t_start, T, p_a (3), R_a (3 x 3), d (6)]

/// s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its derivatives in tau.
inline void min_jerk(double tau, double& s, double& ds, double& dds) {
  const double t2 = tau * tau;
  s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2);
  ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2);
  dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2);
}

/// The pose, twist and acceleration at t of a minimum-jerk path through waypoints: `path` (flat,
/// rows of PATH_ROW), one row per segment, then a row holding the last pose (its t_start the end
/// time). Before the first row's start it holds the first pose, from the last row's on the last.
inline void min_jerk_point(const Vec& path, double t, const Vec& p, const Mat& R, const Vec& xd,
                           const Vec& xdd) {
  const Index rows = path.n / PATH_ROW;
  Index i = 0;
  while (i + 1 < rows && path[(i + 1) * PATH_ROW] <= t) ++i;
  const Index o = i * PATH_ROW;
  if (t <= path[0] || i == rows - 1) {  // at rest at the first or the last pose
    for (int j = 0; j < 3; ++j) {
      p[j] = path[o + 2 + j];
      for (int m = 0; m < 3; ++m) R(j, m) = path[o + 5 + 3 * j + m];
    }
    for (int j = 0; j < 6; ++j) xd[j] = xdd[j] = 0.0;
    return;
  }
  const double T = path[o + 1];
  double s, ds, dds;
  min_jerk((t - path[o]) / T, s, ds, dds);
  geodesic_point(v3(path, o + 2), m3(path, o + 5), v6(path, o + 14), s, ds / T, dds / (T * T),
                 p, R, xd, xdd);
}

/// A follower's reference (21)-(23) with an exponential performance function: the committed
/// estimate of e advanced by explicit Euler on SE(3) over dt, its pose error against the object
/// state in s, rho(t) and the rates; the proposal into e, the reference into s. Returns max |xi|.
inline double prescribed_performance_reference(const Vec& s, const Vec& e, double t, double dt) {
  const Vec p_new = v3(e, E(E_NEW_P)), xd_new = v6(e, E(E_NEW_XD));
  const Mat R_new = m3(e, E(E_NEW_R));
  se3_euler_step(v3(e, E(E_P)), m3(e, E(E_R)), v6(e, E(E_XD)), dt, p_new, R_new);
  double error[6];
  pose_error(v3(s, S(S_P_O)), m3(s, S(S_R_O)), p_new, R_new, vec(error, 6));
  const auto [rho, rho_rate] = exponential_performance(
      Value::of(v6(e, E(E_SPAN))), Value::of(v6(e, E(E_RHO_INF))), e[E(E_DECAY)], Value::number(t));
  const Rates rates = prescribed_performance_rates(
      Value::of(vec(error, 6)), Value::of(v6(s, S(S_XD_O))), rho, rho_rate,
      Value::of(v6(e, E(E_K))), e[E(E_INV_1MW)], e[E(E_XI_MAX)]);
  const Value &xd = rates.xd, &xdd = rates.xdd;
  const double peak = rates.peak;
  const Vec p_d = v3(s, S(S_P_D)), xd_d = v6(s, S(S_XD_D)), xdd_d = v6(s, S(S_XDD_D));
  const Mat R_d = m3(s, S(S_R_D));
  for (int i = 0; i < 6; ++i) {
    xd_new[i] = xd.at(i);
    xd_d[i] = xd.at(i);
    xdd_d[i] = xdd.at(i);
    e[E(E_XI) + i] = rates.xi.at(i);
    e[E(E_RHO) + i] = rho.at(i);
  }
  for (int i = 0; i < 3; ++i) {
    p_d[i] = p_new[i];
    for (int j = 0; j < 3; ++j) R_d(i, j) = R_new(i, j);
  }
  return peak;
}

/// A controller's step up to the reading, in one call: the object state (5)-(6) from this robot's
/// grasp, the reference and cooperative_wrench, into the step buffer s from the constants k. The
/// reference: the minimum-jerk path at t when it has rows, else a follower's estimate e when it
/// has entries, else the one already in s. Returns the estimator's max |xi| (0 without one).
inline double cooperative_prepare(const Vec& s, const Vec& k, const Vec& path, const Vec& e,
                                  double t, double dt, const Mat& R_i, const Vec& p_i,
                                  const Vec& twist_i, const Mat& Lambda, const Vec& mu,
                                  const Vec& p) {
  const Mat R_o = m3(s, S(S_R_O));
  const Vec p_o = v3(s, S(S_P_O)), xd_o = v6(s, S(S_XD_O)), l = v3(s, S(S_L));
  object_state(R_i, p_i, twist_i, m3(k, K(K_R_OI_T)), v3(k, K(K_L_BODY)), R_o, p_o, xd_o, l);
  const Vec p_d = v3(s, S(S_P_D)), xd_d = v6(s, S(S_XD_D)), xdd_d = v6(s, S(S_XDD_D));
  const Mat R_d = m3(s, S(S_R_D));
  double peak = 0.0;
  if (path.n > 0) {
    min_jerk_point(path, t, p_d, R_d, xd_d, xdd_d);
  } else if (e.n > 0) {
    peak = prescribed_performance_reference(s, e, t, dt);
  }
  cooperative_wrench(p_o, R_o, xd_o, l, p_d, R_d, xd_d, xdd_d, v6(k, K(K_D)), v6(k, K(K_K)),
                     k[K(K_C)], k[K(K_INV_MASS)], m3(k, K(K_INERTIA)), m3(k, K(K_INERTIA_INV)),
                     v3(k, K(K_WEIGHT)), v6(k, K(K_F_INT)), k[K(K_HAS_F_INT)] != 0.0, Lambda, mu,
                     p, v6(s, S(S_ERROR)), m6(s, S(S_INV_M_O)), v6(s, S(S_U0)),
                     m6(s, S(S_ALPHA)));
  return peak;
}

constexpr int TORQUE_NONFINITE = 8;  // added to the reading's code when the torque is not finite

/// The torque stage of a controller's step in one call: classify the reading, low-pass it
/// (filtered = state + alpha (F - state); alpha = 0 passes it; a bad reading leaves the filter
/// where it was, unfiltered the last good one is used), then (9) into tau. Returns the reading's
/// READING_* code, plus TORQUE_NONFINITE when tau is not finite; for a bad reading without a good
/// one, the code alone (nothing is written).
inline int sensed_torque(const Vec& F, const Vec& s, const Vec& k, const Vec& previous,
                         const Vec& good, bool has_good, const Mat& J, const Vec& g,
                         const Vec& limit, const Mat& JbarT, const Vec& tau_in,
                         const Vec& filter_state, double filter_alpha, const Vec& filtered,
                         const Vec& tau) {
  const Vec l = v3(s, S(S_L)), xd_o = v6(s, S(S_XD_O));
  const int code = check_reading(F, previous, good, has_good, v6(k, K(K_JUMP)), J, g, limit, l,
                                 v3(k, K(K_WEIGHT)), k[K(K_SPIKE)], v6(k, K(K_BOUND)),
                                 k[K(K_TOLERANCE)], xd_o, k[K(K_SPEED)]);
  Vec source = F;
  bool hold = false;
  if (code >= READING_NONFINITE) {
    if (!has_good) return code;
    source = good;
    hold = filter_alpha > 0.0;
  }
  for (int i = 0; i < 6; ++i) {
    if (hold) {
      filtered[i] = filter_state[i];
    } else if (filter_alpha > 0.0) {
      filtered[i] = filter_state[i] + filter_alpha * (source[i] - filter_state[i]);
    } else {
      filtered[i] = source[i];
    }
  }
  reading_torque(J, JbarT, v6(s, S(S_U0)), m6(s, S(S_ALPHA)), filtered, tau_in, tau);
  if (!all_finite(tau)) return code + TORQUE_NONFINITE;
  return code;
}

// -- configurations (Pinocchio's `difference` for the joints of mobile manipulators) -----------

constexpr int JOINT_VECTOR = 0;  // one coordinate per dof (revolute, prismatic, helical): q1 - q0
constexpr int JOINT_CIRCLE = 1;  // an unbounded revolute joint as (cos, sin): the angle q0 to q1

/// A joint table row: [index in q, index in v, JOINT_*].
struct JointTable {
  const std::int64_t* p = nullptr;
  Index rows = 0;
  Index s0 = 3, s1 = 1;
  std::int64_t operator()(Index i, Index j) const { return p[i * s0 + j * s1]; }
};

/// out = q1 (-) q0 (nv,), Pinocchio's difference(model, q0, q1), for the joints of the table.
inline void configuration_difference(const JointTable& joints, const Vec& q0, const Vec& q1,
                                     const Vec& out) {
  for (Index j = 0; j < joints.rows; ++j) {
    const Index iq = joints(j, 0), iv = joints(j, 1);
    if (joints(j, 2) == JOINT_VECTOR) {
      out[iv] = q1[iq] - q0[iq];
    } else {
      const double c0 = q0[iq], s0 = q0[iq + 1], c1 = q1[iq], s1 = q1[iq + 1];
      out[iv] = std::atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1);
    }
  }
}

/// ObjectFollowingPosture in one call: planar_base_reference (unless base_in_object is empty:
/// no planar base, q_ref and v_ref stay), error = q_ref (-) q and null_space_torque.
inline void object_following_posture(const Vec& p_o, const Mat& R_o, const Vec& xd_o,
                                     const Vec& q, const Vec& v, const Vec& h, const Mat& M,
                                     const Vec& base_in_object, const JointTable& joints,
                                     double kp, double kd, const Vec& q_ref, const Vec& v_ref,
                                     const Vec& error, const Vec& out) {
  if (base_in_object.n == 3) {
    planar_base_reference(p_o, R_o, xd_o, q, base_in_object, q_ref, v_ref);
  }
  configuration_difference(joints, q, q_ref, error);
  null_space_torque(h, M, v, error, v_ref, kp, kd, out);
}

// -- the MuJoCo plant (coopctrl.sim.mujoco_plant) -------------------------------------------------

/// F_i (N, 6) from N welds' constraint rows (the first 6N rows of efc, in order): weld i's
/// generalized force on the object's free joint g = J_e^T f_e restricted to its six dofs
/// ([force (world); torque (body axes, about the CoM)]); the hand feels the opposite: f_i = -g_f,
/// t_i = -R g_t - l_i x f_i about the grasp point, l_i = R offset_i.
inline void weld_wrenches(const Mat& efc_J, const Vec& efc_force, Index obj_dof, const Mat& R,
                          const Mat& offsets_body, const Mat& out) {
  for (Index i = 0; i < out.r; ++i) {
    double g[6] = {0, 0, 0, 0, 0, 0};
    for (Index r = 6 * i; r < 6 * i + 6; ++r) {
      const double f = efc_force[r];
      for (int k = 0; k < 6; ++k) g[k] += efc_J(r, obj_dof + k) * f;
    }
    double l[3];
    for (int a = 0; a < 3; ++a) {
      l[a] = R(a, 0) * offsets_body(i, 0) + R(a, 1) * offsets_body(i, 1) +
             R(a, 2) * offsets_body(i, 2);
    }
    const double fx = -g[0], fy = -g[1], fz = -g[2];
    out(i, 0) = fx;
    out(i, 1) = fy;
    out(i, 2) = fz;
    for (int a = 0; a < 3; ++a) out(i, 3 + a) = -(R(a, 0) * g[3] + R(a, 1) * g[4] + R(a, 2) * g[5]);
    out(i, 3) -= l[1] * fz - l[2] * fy;
    out(i, 4) -= l[2] * fx - l[0] * fz;
    out(i, 5) -= l[0] * fy - l[1] * fx;
  }
}

}  // namespace coopctrl
