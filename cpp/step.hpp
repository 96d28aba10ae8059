// One cooperative step in 6-D (docs/design.md Sec. 3) and a controller's step in few
// crossings: the buffers' layouts, the built-in references (a minimum-jerk path, a follower's
// prescribed-performance estimate), the prepare and torque stages.
// (private to coopctrl; bound in core.cpp)
#pragma once

#include "guards.hpp"
#include "laws.hpp"
#include "object.hpp"
#include "so3.hpp"
#include "task_space.hpp"

namespace coopctrl {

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

}  // namespace coopctrl
