// The object's dynamics (11) and the grasp kinematics (5)-(7).
// (private to coopctrl; bound in core.cpp)
#pragma once

#include "views.hpp"

namespace coopctrl {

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

}  // namespace coopctrl
