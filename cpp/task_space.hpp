// The task-space terms (8) from M and J by Cholesky factorisations, the null-space posture
// torque and the joint-torque map (9). Loops at these sizes (6 x nv): Eigen's LLT and products
// took 1.54 x these at nv = 8 (benchmarks/bench_core_algebra.py).
// (private to coopctrl; bound in core.cpp)
#pragma once

#include <algorithm>
#include <cmath>

#include "views.hpp"

namespace coopctrl {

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

}  // namespace coopctrl
