// A Pinocchio robot seen by the control core: the C++ model and data behind a Python
// pin.Model and pin.Data, and the one Pinocchio pass of a control step. Pinocchio's headers
// stay in robot.cpp, so the rest of the core compiles without them.
#pragma once

#include <Python.h>

#include <memory>

#include "kernels.hpp"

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

}  // namespace coopctrl
