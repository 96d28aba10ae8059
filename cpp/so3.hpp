// SO(3): the logarithm of a product, the exponential, a geodesic's point and the pose error in
// world axes. Closed forms here: Pinocchio's log3 and exp3 cost 5.8 x and 1.1 x these
// (benchmarks/bench_core_algebra.py).
// (private to coopctrl; bound in core.cpp)
#pragma once

#include <algorithm>
#include <cmath>

#include "views.hpp"

namespace coopctrl {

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

}  // namespace coopctrl
