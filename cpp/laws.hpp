// The impedance law (13)-(17) and the prescribed-performance estimator (22)-(23), in any
// dimension (their operands are Values).
// (private to coopctrl; bound in core.cpp)
#pragma once

#include <algorithm>
#include <cmath>
#include <utility>

#include "value.hpp"

namespace coopctrl {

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

}  // namespace coopctrl
