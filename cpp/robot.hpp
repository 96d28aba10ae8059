// What the control core asks of Pinocchio: a robot's pass of a control step (robot.cpp) and the
// closed-chain plant's step (closed_chain.cpp), on the C++ objects behind Python's pin.Model,
// pin.Data and constraints. Pinocchio's headers stay in those two units, so the rest of the
// core compiles without them.
#pragma once

#include <Python.h>

#include <memory>

#include "views.hpp"

namespace coopctrl {

/// The Pinocchio release the core was built against (its ABI: Model and Data are shared).
const char* pinocchio_version();

class PinocchioRobot {
 public:
  /// Binds the model and data of Python's `pin.Model` and `pin.Data` objects (borrowed: the
  /// caller keeps them alive) at frame `frame`; std::invalid_argument when they are not
  /// Pinocchio's, or the frame is not in the model.
  PinocchioRobot(PyObject* model, PyObject* data, Index frame);
  ~PinocchioRobot();
  PinocchioRobot(const PinocchioRobot&) = delete;
  PinocchioRobot& operator=(const PinocchioRobot&) = delete;

  /// The model's sizes when the robot was built.
  Index nq() const;
  Index nv() const;

  /// computeAllTerms at (q, v) with M mirrored to its lower triangle (C++ fills the upper
  /// only; Python's binding mirrors it), the frame's placement in data.oMf, its world-aligned
  /// Jacobian into J (6, nv) and its classical drift dJ v into dJv (6,).
  void compute_terms(const double* q, const double* v, const Mat& J, const Vec& dJv);

  /// Views of the data: M (nv, nv), nle and g (nv,), written by compute_terms.
  Mat M() const;
  Vec nle() const;
  Vec g() const;
  /// The frame's placement in data.oMf: rotation (3, 3) and translation (3,).
  Mat rotation() const;
  Vec translation() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The closed-chain plant's dynamics: robots and a free object in one Pinocchio model, joined
/// by 6-D rigid constraints (Python's RigidConstraintModel vector, its data and proximal
/// settings, borrowed like PinocchioRobot's).
class ClosedChain {
 public:
  ClosedChain(PyObject* model, PyObject* data, PyObject* constraint_models,
              PyObject* constraint_datas, PyObject* settings);
  ~ClosedChain();
  ClosedChain(const ClosedChain&) = delete;
  ClosedChain& operator=(const ClosedChain&) = delete;

  Index nq() const;
  Index nv() const;
  Index n_constraints() const;

  /// constraintDynamics at (q, v, tau): the accelerations into a (nv,), and into wrenches
  /// (n, 6) each grasp's F_i, the wrench the object exerts on the hand, [force; torque about
  /// the grasp origin] in world axes (grasp_wrench of the constraint's force). Whether a is
  /// finite.
  bool evaluate(const double* q, const double* v, const double* tau, const Vec& a,
                const Mat& wrenches);

  /// The semi-implicit Euler step after evaluate: v += dt a, q = q (+) dt v, in place.
  void integrate(const Vec& q, const Vec& v, const Vec& a, double dt);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace coopctrl
