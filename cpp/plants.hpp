// The plants' small maps: the closed chain's grasp wrenches and effort limits (coopctrl.sim),
// the MuJoCo welds' wrenches (coopctrl.sim.mujoco_plant).
// (private to coopctrl; bound in core.cpp)
#pragma once

#include <algorithm>
#include <cmath>
#include <utility>

#include "views.hpp"

namespace coopctrl {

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
