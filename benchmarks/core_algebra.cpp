// The core's small algebra (cpp/kernels.hpp) against Eigen's and Pinocchio's for the same
// results, at a control step's sizes: the task-space terms (8) at nv = 8 (a youBot) and the
// SO(3) logarithm and exponential. The core keeps its own loops where these are faster; this
// program is what says so (built and run by bench_core_algebra.py, which writes the JSON).
//
// Each kernel is timed in batches after warm-up; it prints one JSON object: per kernel the
// median nanoseconds per call of each implementation, and the largest relative difference of
// their results (the comparison is of like with like).
#include <pinocchio/spatial.hpp>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <random>
#include <vector>

#include "../cpp/kernels.hpp"

namespace {

using coopctrl::Index;
using coopctrl::Mat;
using coopctrl::Vec;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using View = Eigen::Map<RowMatrix, Eigen::Unaligned, Eigen::OuterStride<>>;
using Matrix6 = Eigen::Matrix<double, 6, 6>;

/// The task-space terms (8) as Eigen computes them: M's Cholesky factorisation in place in the
/// scratch, its triangular solves, A = Y^T Y and Lambda = A^-1 by a fixed-size Cholesky, with
/// coefficient-based products (the fastest of the variants tried: whole-matrix solves and
/// Eigen's blocked products were slower).
void task_space_eigen(const double* M, const double* J, const double* nle, const double* g,
                      const double* dJv, Index nv, double* work, double* Lambda, double* JbarT,
                      double* mu, double* p) {
  const Eigen::Map<const RowMatrix> M_(M, nv, nv), J_(J, 6, nv);
  View L_M(work, nv, nv, Eigen::OuterStride<>(nv));
  L_M = M_;
  Eigen::LLT<Eigen::Ref<RowMatrix, Eigen::Unaligned, Eigen::OuterStride<>>> llt(L_M);
  Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor>> X(work + nv * nv, nv, 6);
  X = J_.transpose();
  const auto L = llt.matrixL();
  for (int c = 0; c < 6; ++c) L.solveInPlace(X.col(c));
  Matrix6 A;
  A.triangularView<Eigen::Lower>() = X.transpose().lazyProduct(X);
  A.triangularView<Eigen::StrictlyUpper>() = A.transpose();
  const auto U = llt.matrixU();
  for (int c = 0; c < 6; ++c) U.solveInPlace(X.col(c));
  const Eigen::LLT<Matrix6> llt_A(A);
  Eigen::Map<Eigen::Matrix<double, 6, 6, Eigen::RowMajor>> Lambda_(Lambda);
  Lambda_ = llt_A.solve(Matrix6::Identity());
  Eigen::Map<Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>> JbarT_(JbarT, 6, nv);
  JbarT_ = Lambda_.lazyProduct(X.transpose());
  Eigen::Map<Eigen::Matrix<double, 6, 1>> p_(p), mu_(mu);
  p_ = JbarT_.lazyProduct(Eigen::Map<const Eigen::VectorXd>(g, nv));
  mu_ = JbarT_.lazyProduct(Eigen::Map<const Eigen::VectorXd>(nle, nv)) - p_ -
        Lambda_.lazyProduct(Eigen::Map<const Eigen::Matrix<double, 6, 1>>(dJv));
}

/// Median nanoseconds per call of fn over `batches` batches of `calls` calls.
template <typename F>
double median_ns(F&& fn, int batches, int calls) {
  for (int i = 0; i < calls; ++i) fn();  // warm-up
  std::vector<double> per_call(batches);
  for (int b = 0; b < batches; ++b) {
    const auto start = std::chrono::steady_clock::now();
    for (int i = 0; i < calls; ++i) {
      fn();
      asm volatile("" ::: "memory");  // no call is hoisted out of the loop or merged
    }
    const auto stop = std::chrono::steady_clock::now();
    per_call[b] = std::chrono::duration<double, std::nano>(stop - start).count() / calls;
  }
  std::nth_element(per_call.begin(), per_call.begin() + batches / 2, per_call.end());
  return per_call[batches / 2];
}

double relative_difference(const double* a, const double* b, int n) {
  double worst = 0.0, scale = 0.0;
  for (int i = 0; i < n; ++i) {
    worst = std::max(worst, std::abs(a[i] - b[i]));
    scale = std::max(scale, std::abs(a[i]));
  }
  return worst / scale;
}

}  // namespace

int main(int argc, char** argv) {
  const int batches = argc > 1 ? std::atoi(argv[1]) : 41;
  const int calls = argc > 2 ? std::atoi(argv[2]) : 20000;
  const Index nv = 8;
  std::mt19937 rng(7);
  std::normal_distribution<double> normal;
  const auto draw = [&](Index n) {
    std::vector<double> x(n);
    for (auto& e : x) e = normal(rng);
    return x;
  };
  // a positive definite M = X X^T + nv I, a full J, bias terms, a state
  const std::vector<double> X = draw(nv * nv);
  std::vector<double> M(nv * nv);
  for (Index i = 0; i < nv; ++i) {
    for (Index j = 0; j < nv; ++j) {
      double s = i == j ? static_cast<double>(nv) : 0.0;
      for (Index k = 0; k < nv; ++k) s += X[i * nv + k] * X[j * nv + k];
      M[i * nv + j] = s;
    }
  }
  std::vector<double> J = draw(6 * nv), nle = draw(nv), g = draw(nv), dJv = draw(6);
  std::vector<double> q = draw(nv), v = draw(nv), work((2 * nv + 12) * nv);
  std::vector<double> Lambda(36), JbarT(6 * nv), mu(6), p(6), twist(6);
  std::vector<double> Lambda_e(36), JbarT_e(6 * nv), mu_e(6), p_e(6), work_e(2 * nv * nv + 6 * nv);
  const auto hand = [&] {
    coopctrl::task_space_terms({q.data(), nv, 1}, {v.data(), nv, 1}, {M.data(), nv, nv, nv, 1},
                               {J.data(), 6, nv, nv, 1}, {nle.data(), nv, 1}, {g.data(), nv, 1},
                               {dJv.data(), 6, 1}, 1e-7, 1e-4, {work.data(), 2 * nv + 12, nv, nv, 1},
                               {Lambda.data(), 6, 6, 6, 1}, {JbarT.data(), 6, nv, nv, 1},
                               {mu.data(), 6, 1}, {p.data(), 6, 1}, {twist.data(), 6, 1});
  };
  const auto eigen = [&] {
    task_space_eigen(M.data(), J.data(), nle.data(), g.data(), dJv.data(), nv, work_e.data(),
                     Lambda_e.data(), JbarT_e.data(), mu_e.data(), p_e.data());
  };
  hand();
  eigen();
  const double terms_diff = std::max({relative_difference(Lambda.data(), Lambda_e.data(), 36),
                                      relative_difference(JbarT.data(), JbarT_e.data(), 6 * nv),
                                      relative_difference(mu.data(), mu_e.data(), 6)});
  const double terms_hand = median_ns(hand, batches, calls);
  const double terms_eigen = median_ns(eigen, batches, calls);

  // SO(3): log3(A B^T) of two nearby rotations, exp3(w) R of a small rotation vector
  using RowMatrix3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
  RowMatrix3 A = pinocchio::exp3(Eigen::Vector3d(0.3, -0.2, 0.5));
  const RowMatrix3 B = pinocchio::exp3(Eigen::Vector3d(0.31, -0.21, 0.49));
  const Mat A_view{A.data(), 3, 3, 3, 1}, B_view{const_cast<double*>(B.data()), 3, 3, 3, 1};
  double log_hand[6], exp_hand[9];
  Eigen::Vector3d log_pin, log_aa;
  Eigen::Matrix3d exp_pin, exp_aa;
  const double w[3] = {0.001, 0.002, -0.001};
  const Eigen::Map<const Eigen::Vector3d> w_(w);
  const Mat exp_view{exp_hand, 3, 3, 3, 1};
  const auto log3_hand = [&] { coopctrl::log3_of_product_bt(A_view, B_view, {log_hand, 6, 1}, 3); };
  const auto log3_pin = [&] { log_pin = pinocchio::log3(Eigen::Matrix3d(A * B.transpose())); };
  const auto log3_aa = [&] {
    const Eigen::AngleAxisd aa(Eigen::Matrix3d(A * B.transpose()));
    log_aa = aa.angle() * aa.axis();
  };
  const auto exp3_hand = [&] { coopctrl::exp3_times(w, A_view, exp_view); };
  const auto exp3_pin = [&] { exp_pin = pinocchio::exp3(w_) * A; };
  const auto exp3_aa = [&] {
    const double theta = w_.norm();
    exp_aa = Eigen::AngleAxisd(theta, w_ / theta).toRotationMatrix() * A;
  };
  log3_hand();
  log3_pin();
  log3_aa();
  exp3_hand();
  exp3_pin();
  exp3_aa();
  const Eigen::Matrix3d exp_hand_m = Eigen::Map<RowMatrix3>(exp_hand);
  const double log_diff = std::max(relative_difference(log_hand + 3, log_pin.data(), 3),
                                   relative_difference(log_hand + 3, log_aa.data(), 3));
  const double exp_diff = std::max((exp_hand_m - exp_pin).cwiseAbs().maxCoeff(),
                                   (exp_hand_m - exp_aa).cwiseAbs().maxCoeff());
  std::printf(
      "{\"task_space_terms_nv8\": {\"core_ns\": %.1f, \"eigen_ns\": %.1f, \"difference\": %.2e},"
      " \"log3\": {\"core_ns\": %.1f, \"pinocchio_ns\": %.1f, \"eigen_angle_axis_ns\": %.1f,"
      " \"difference\": %.2e},"
      " \"exp3\": {\"core_ns\": %.1f, \"pinocchio_ns\": %.1f, \"eigen_angle_axis_ns\": %.1f,"
      " \"difference\": %.2e}}\n",
      terms_hand, terms_eigen, terms_diff, median_ns(log3_hand, batches, calls),
      median_ns(log3_pin, batches, calls), median_ns(log3_aa, batches, calls), log_diff,
      median_ns(exp3_hand, batches, calls), median_ns(exp3_pin, batches, calls),
      median_ns(exp3_aa, batches, calls), exp_diff);
  return 0;
}
