// A robot's Pinocchio pass, one of the core's two units with Pinocchio (closed_chain.cpp is
// the other): its algorithms come instantiated in the pin wheel's libpinocchio_default
// (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION), on the C++ objects behind Python's model and data.
#include "robot.hpp"

#include <pinocchio/algorithm/compute-all-terms.hpp>
#include <pinocchio/algorithm/frames.hpp>

#include <stdexcept>

#include "pinocchio_objects.hpp"

namespace coopctrl {

const char* pinocchio_version() { return PINOCCHIO_VERSION; }

struct PinocchioRobot::Impl {
  const pinocchio::Model* model;
  pinocchio::Data* data;
  pinocchio::FrameIndex frame;
  pinocchio::Data::Matrix6x J;
  // the model's sizes when the robot was built: a model or data changed under the core since
  // is refused before Pinocchio writes out of bounds (a resized data.M crashed the process)
  Index nq, nv;
  std::size_t njoints, nframes;

  void check() const {
    const auto& m = *model;
    const auto& d = *data;
    if (m.nq != nq || m.nv != nv || m.joints.size() != njoints || m.frames.size() != nframes) {
      throw std::invalid_argument(
          "model: changed after the robot was built (joints, frames or sizes); build a new"
          " MobileManipulator from it");
    }
    if (d.M.rows() != nv || d.M.cols() != nv || d.nle.size() != nv || d.g.size() != nv ||
        d.J.cols() != nv || d.dJ.cols() != nv || d.oMf.size() != nframes ||
        d.oMi.size() != njoints || d.joints.size() != njoints) {
      throw std::invalid_argument(
          "data: resized after the robot was built; build a new MobileManipulator (or keep"
          " its data as Pinocchio made it)");
    }
  }
};

PinocchioRobot::PinocchioRobot(PyObject* model, PyObject* data, Index frame)
    : impl_(new Impl) {
  impl_->model = &pinocchio_object<pinocchio::Model>(model, "model");
  impl_->data = &pinocchio_object<pinocchio::Data>(data, "data");
  const auto& m = *impl_->model;
  if (frame < 0 || static_cast<std::size_t>(frame) >= m.frames.size()) {
    throw std::invalid_argument("frame: not a frame index of the model");
  }
  if (impl_->data->M.rows() != m.nv || impl_->data->oMf.size() != m.frames.size()) {
    throw std::invalid_argument("data: not the data of this model");
  }
  impl_->frame = static_cast<pinocchio::FrameIndex>(frame);
  impl_->J = pinocchio::Data::Matrix6x::Zero(6, m.nv);
  impl_->nq = m.nq;
  impl_->nv = m.nv;
  impl_->njoints = m.joints.size();
  impl_->nframes = m.frames.size();
}

PinocchioRobot::~PinocchioRobot() = default;

// the sizes the robot was built with (check() refuses a model whose sizes changed since)
Index PinocchioRobot::nq() const { return impl_->nq; }
Index PinocchioRobot::nv() const { return impl_->nv; }

void PinocchioRobot::compute_terms(const double* q, const double* v, const Mat& J,
                                   const Vec& dJv) {
  impl_->check();
  const auto& model = *impl_->model;
  auto& data = *impl_->data;
  using ConstRef = Eigen::Ref<const Eigen::VectorXd>;
  const Eigen::Map<const Eigen::VectorXd> q_map(q, model.nq), v_map(v, model.nv);
  pinocchio::computeAllTerms(model, data, ConstRef(q_map), ConstRef(v_map));
  data.M.triangularView<Eigen::StrictlyLower>() =
      data.M.transpose().triangularView<Eigen::StrictlyLower>();
  constexpr auto lwa = pinocchio::LOCAL_WORLD_ALIGNED;
  pinocchio::getFrameJacobian(model, data, impl_->frame, lwa, impl_->J);  // places oMf[frame]
  for (int i = 0; i < 6; ++i) {
    for (Index k = 0; k < model.nv; ++k) J(i, k) = impl_->J(i, k);
  }
  const auto drift = pinocchio::getFrameClassicalAcceleration(model, data, impl_->frame, lwa);
  for (int i = 0; i < 3; ++i) {
    dJv[i] = drift.linear()[i];
    dJv[i + 3] = drift.angular()[i];
  }
}

Mat PinocchioRobot::M() const {
  auto& M = impl_->data->M;
  return {M.data(), M.rows(), M.cols(), 1, M.outerStride()};
}
Vec PinocchioRobot::nle() const { return {impl_->data->nle.data(), impl_->data->nle.size(), 1}; }
Mat PinocchioRobot::rotation() const {
  auto& R = impl_->data->oMf[impl_->frame].rotation();
  return {R.data(), 3, 3, 1, 3};
}
Vec PinocchioRobot::translation() const {
  return {impl_->data->oMf[impl_->frame].translation().data(), 3, 1};
}
Vec PinocchioRobot::g() const { return {impl_->data->g.data(), impl_->data->g.size(), 1}; }

}  // namespace coopctrl
