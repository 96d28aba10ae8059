// Configurations (Pinocchio's `difference` for the joints of mobile manipulators) and the
// object-following posture task in one call.
// (private to coopctrl; bound in core.cpp)
#pragma once

#include <cmath>
#include <cstdint>

#include "task_space.hpp"

namespace coopctrl {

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

}  // namespace coopctrl
