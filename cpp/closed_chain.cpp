// The closed-chain plant's Pinocchio unit: constraintDynamics and integrate, instantiated in
// the pin wheel's libpinocchio_default, on the Python plant's own model, data and constraints.
#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>

#include <stdexcept>
#include <vector>

#include "pinocchio_objects.hpp"
#include "plants.hpp"
#include "robot.hpp"

namespace coopctrl {

struct ClosedChain::Impl {
  using Constraints = std::vector<pinocchio::RigidConstraintModel>;
  using ConstraintDatas = std::vector<pinocchio::RigidConstraintData>;
  const pinocchio::Model* model;
  pinocchio::Data* data;
  const Constraints* constraints;
  ConstraintDatas* constraint_datas;
  pinocchio::ProximalSettings* settings;
  Eigen::VectorXd q, v, tau, q_next;
};

ClosedChain::ClosedChain(PyObject* model, PyObject* data, PyObject* constraint_models,
                         PyObject* constraint_datas, PyObject* settings)
    : impl_(new Impl) {
  auto& d = *impl_;
  d.model = &pinocchio_object<pinocchio::Model>(model, "model");
  d.data = &pinocchio_object<pinocchio::Data>(data, "data");
  d.constraints = &pinocchio_object<Impl::Constraints>(constraint_models, "constraint_models");
  d.constraint_datas =
      &pinocchio_object<Impl::ConstraintDatas>(constraint_datas, "constraint_datas");
  d.settings = &pinocchio_object<pinocchio::ProximalSettings>(settings, "settings");
  if (d.data->M.rows() != d.model->nv) throw std::invalid_argument("data: not of this model");
  if (d.constraints->size() != d.constraint_datas->size()) {
    throw std::invalid_argument("constraint_datas: one per constraint model");
  }
  for (const auto& cm : *d.constraints) {
    if (cm.type != pinocchio::CONTACT_6D) {
      throw std::invalid_argument("constraint_models: 6-D constraints only");
    }
  }
  d.q.resize(d.model->nq);
  d.q_next.resize(d.model->nq);
  d.v.resize(d.model->nv);
  d.tau.resize(d.model->nv);
}

ClosedChain::~ClosedChain() = default;

Index ClosedChain::nq() const { return impl_->model->nq; }
Index ClosedChain::nv() const { return impl_->model->nv; }
Index ClosedChain::n_constraints() const {
  return static_cast<Index>(impl_->constraints->size());
}

bool ClosedChain::evaluate(const double* q, const double* v, const double* tau, const Vec& a,
                           const Mat& wrenches) {
  auto& d = *impl_;
  const auto& model = *d.model;
  auto& data = *d.data;
  d.q = Eigen::Map<const Eigen::VectorXd>(q, model.nq);
  d.v = Eigen::Map<const Eigen::VectorXd>(v, model.nv);
  d.tau = Eigen::Map<const Eigen::VectorXd>(tau, model.nv);
  const auto& ddq = pinocchio::constraintDynamics(model, data, d.q, d.v, d.tau, *d.constraints,
                                                  *d.constraint_datas, *d.settings);
  bool finite = true;
  for (Index k = 0; k < model.nv; ++k) {
    a[k] = ddq[k];
    finite = finite && std::isfinite(a[k]);
  }
  for (std::size_t i = 0; i < d.constraints->size(); ++i) {
    const auto& cm = (*d.constraints)[i];
    // the constraint's force on joint 1 (the hand), in its frame's axes, to world axes
    const auto& oRj = data.oMi[cm.joint1_id].rotation();
    const auto& jRf = cm.joint1_placement.rotation();
    const Mat R_joint{const_cast<double*>(oRj.data()), 3, 3, 1, 3};
    const Mat R_in_joint{const_cast<double*>(jRf.data()), 3, 3, 1, 3};
    const Index row = static_cast<Index>(i);
    grasp_wrench(R_joint, R_in_joint, vec(data.lambda_c.data() + 6 * row, 6),
                 Vec{&wrenches(row, 0), 6, wrenches.s1});
  }
  return finite;
}

void ClosedChain::integrate(const Vec& q, const Vec& v, const Vec& a, double dt) {
  auto& d = *impl_;
  const auto& model = *d.model;
  for (Index k = 0; k < model.nq; ++k) d.q[k] = q[k];
  for (Index k = 0; k < model.nv; ++k) {
    v[k] += dt * a[k];
    d.v[k] = dt * v[k];
  }
  pinocchio::integrate(model, d.q, d.v, d.q_next);
  for (Index k = 0; k < model.nq; ++k) q[k] = d.q_next[k];
}

}  // namespace coopctrl
