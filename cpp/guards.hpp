// A controller's guards (coopctrl.safety): the reading's checks, the velocity check and the
// safe mode's hold torque.
// (private to coopctrl; bound in core.cpp)
#pragma once

#include <algorithm>
#include <cmath>

#include "views.hpp"

namespace coopctrl {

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

}  // namespace coopctrl
