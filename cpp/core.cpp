// coopctrl._core: the compiled control core's Python bindings (private; coopctrl/_kernels.py
// names what Python uses). Arrays are numpy arrays of float64, any strides, written in place
// where a function has outputs; the generic laws take numbers or arrays and return the same.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <type_traits>

#include "kernels.hpp"
#include "robot.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using coopctrl::Index;
using coopctrl::Mat;
using coopctrl::Value;
using coopctrl::Vec;

namespace coopctrl_bind {

/// A numpy array of T in native byte order (0 to 2 dimensions, any strides; writable unless T
/// is const) seen through
/// numpy's C API: a few nanoseconds a crossing, where nanobind's DLPack import of an ndarray
/// costs a quarter of a microsecond (measured here), and a step passes about forty arrays.
template <typename T, int TypeNum>
class NumpyArray {
 public:
  bool load(PyObject* o) noexcept {
    if (!PyArray_Check(o)) return false;
    auto* a = reinterpret_cast<PyArrayObject*>(o);
    // the type number alone does not say the byte order: a '>f8' array is NPY_DOUBLE too
    if (PyArray_TYPE(a) != TypeNum || PyArray_NDIM(a) > 2 || !PyArray_ISNOTSWAPPED(a)) {
      return false;
    }
    if (!std::is_const_v<T> && !PyArray_ISWRITEABLE(a)) return false;
    ndim_ = PyArray_NDIM(a);
    data_ = static_cast<T*>(PyArray_DATA(a));
    for (int i = 0; i < ndim_; ++i) {
      const npy_intp stride = PyArray_STRIDE(a, i);
      if (stride % static_cast<npy_intp>(sizeof(T)) != 0) return false;
      shape_[i] = PyArray_DIM(a, i);
      stride_[i] = stride / static_cast<npy_intp>(sizeof(T));
    }
    return true;
  }
  T* data() const { return data_; }
  int ndim() const { return ndim_; }
  Index shape(int i) const { return shape_[i]; }
  Index stride(int i) const { return stride_[i]; }

 private:
  T* data_ = nullptr;
  int ndim_ = 0;
  Index shape_[2] = {0, 0};
  Index stride_[2] = {0, 0};
};

}  // namespace coopctrl_bind

namespace nanobind::detail {
template <typename T, int TypeNum>
struct type_caster<coopctrl_bind::NumpyArray<T, TypeNum>> {
  using Array = coopctrl_bind::NumpyArray<T, TypeNum>;
  NB_TYPE_CASTER(Array, const_name("numpy.ndarray"))
  bool from_python(handle src, uint8_t, cleanup_list*) noexcept { return value.load(src.ptr()); }
  static handle from_cpp(const Value&, rv_policy, cleanup_list*) noexcept { return nullptr; }
};
}  // namespace nanobind::detail

namespace {

namespace k = coopctrl;
using Array = coopctrl_bind::NumpyArray<double, NPY_DOUBLE>;
using ConstArray = coopctrl_bind::NumpyArray<const double, NPY_DOUBLE>;
using Ints = coopctrl_bind::NumpyArray<const std::int64_t, NPY_INT64>;

Vec vec_of(const Array& a) {
  if (a.ndim() != 1) {
    throw nb::value_error(("a vector expected, got " + std::to_string(a.ndim()) +
                           " dimensions").c_str());
  }
  return {a.data(), static_cast<Index>(a.shape(0)), static_cast<Index>(a.stride(0))};
}

/// A vector of n entries (at least n with `at_least`), else ValueError naming `what`.
Vec vec_of(const Array& a, Index n, const char* what = "a vector", bool at_least = false) {
  const Vec v = vec_of(a);
  if (at_least ? v.n < n : v.n != n) {
    throw nb::value_error((std::string(what) + ": " + std::to_string(n) +
                           " entries expected, got " + std::to_string(v.n)).c_str());
  }
  return v;
}

Mat mat_of(const Array& a) {
  if (a.ndim() != 2) {
    throw nb::value_error(("a matrix expected, got " + std::to_string(a.ndim()) +
                           " dimensions").c_str());
  }
  return {a.data(), static_cast<Index>(a.shape(0)), static_cast<Index>(a.shape(1)),
          static_cast<Index>(a.stride(0)), static_cast<Index>(a.stride(1))};
}

/// An r x c matrix, else ValueError.
Mat mat_of(const Array& a, Index r, Index c) {
  const Mat m = mat_of(a);
  if (m.r != r || m.c != c) {
    throw nb::value_error(("a " + std::to_string(r) + " x " + std::to_string(c) +
                           " matrix expected, got " + std::to_string(m.r) + " x " +
                           std::to_string(m.c)).c_str());
  }
  return m;
}

coopctrl::JointTable joints_of(const Ints& a) {
  if (a.ndim() != 2 || a.shape(1) != 3) {
    throw nb::value_error("a joint table has rows [index in q, index in v, kind]");
  }
  return {a.data(), static_cast<Index>(a.shape(0)), static_cast<Index>(a.stride(0)),
          static_cast<Index>(a.stride(1))};
}

Value value_of_array(const coopctrl_bind::NumpyArray<const double, NPY_DOUBLE>& a) {
  if (a.ndim() == 0) return Value::number(a.data()[0]);
  if (a.ndim() == 1) {
    Value out = Value::vector(static_cast<Index>(a.shape(0)));
    for (Index i = 0; i < out.rows; ++i) out[i] = a.data()[i * a.stride(0)];
    return out;
  }
  Value out = Value::matrix(static_cast<Index>(a.shape(0)), static_cast<Index>(a.shape(1)));
  for (Index i = 0; i < out.rows; ++i) {
    for (Index j = 0; j < out.cols; ++j) out(i, j) = a.data()[i * a.stride(0) + j * a.stride(1)];
  }
  return out;
}

/// A generic law's operand: a Python number, or anything numpy reads as numbers in 0 to 2
/// dimensions (a float64 array is read in place; an integer array or a list is converted).
Value value_of(nb::handle h) {
  if (PyFloat_Check(h.ptr()) || PyLong_Check(h.ptr())) {
    return Value::number(PyFloat_AsDouble(h.ptr()));
  }
  coopctrl_bind::NumpyArray<const double, NPY_DOUBLE> a;
  if (a.load(h.ptr())) return value_of_array(a);
  PyObject* converted = PyArray_FROMANY(h.ptr(), NPY_DOUBLE, 0, 2, NPY_ARRAY_CARRAY_RO);
  if (converted == nullptr || !a.load(converted)) {
    PyErr_Clear();
    Py_XDECREF(converted);
    throw nb::type_error("a number or an array of numbers (at most 2-D) expected");
  }
  Value out = value_of_array(a);
  Py_DECREF(converted);
  return out;
}

/// A generic law's result: a Python float for a number, else a new numpy array.
nb::object python_of(const Value& v) {
  if (v.ndim == 0) return nb::float_(v.at(0));
  const size_t n = static_cast<size_t>(v.size());
  double* buffer = new double[n];
  std::copy(v.data(), v.data() + n, buffer);
  nb::capsule owner(buffer, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  size_t shape[2] = {static_cast<size_t>(v.rows), static_cast<size_t>(v.cols)};
  return nb::cast(
      nb::ndarray<nb::numpy, double>(buffer, static_cast<size_t>(v.ndim), shape, owner));
}

template <size_t N>
nb::list fields_of(const coopctrl::Field (&fields)[N]) {
  nb::list out;
  for (const auto& f : fields) {
    nb::tuple shape = f.rows == 0 ? nb::make_tuple()
                      : f.cols == 0 ? nb::make_tuple(f.rows)
                                    : nb::make_tuple(f.rows, f.cols);
    out.append(nb::make_tuple(f.name, shape));
  }
  return out;
}

/// A float64 numpy array bound for the lifetime of the object that holds it (the reference is
/// kept): TypeError unless writable float64 of at most 2 dimensions.
struct Bound {
  nb::object owner;
  Array array;
  Bound() = default;
  Bound(nb::handle o, const char* what) : owner(nb::borrow(o)) {
    if (!array.load(o.ptr())) {
      throw nb::type_error((std::string(what) + ": a writable float64 numpy array").c_str());
    }
  }
  Vec vector(Index n, const char* what) const { return vec_of(array, n, what); }
  Vec vector() const { return vec_of(array); }
  Mat matrix(Index r, Index c, const char* what) const {
    const Mat m = mat_of(array);
    if (m.r != r || m.c != c) {
      throw nb::value_error((std::string(what) + ": " + std::to_string(r) + " x " +
                             std::to_string(c) + " expected").c_str());
    }
    return m;
  }
};

/// `o` copied into the contiguous `to`; false when `o` is not a float64 numpy vector of its
/// size.
bool copy_state(PyObject* o, const Vec& to) {
  ConstArray a;
  if (!a.load(o) || a.ndim() != 1 || a.shape(0) != to.n) return false;
  for (Index i = 0; i < to.n; ++i) to[i] = a.data()[i * a.stride(0)];
  return true;
}

/// A robot's task-space terms (8) in one crossing: a copy of the state (into q, v), Pinocchio's
/// pass (robot.cpp) and task_space_terms, written into arrays bound once
/// (MobileManipulator.terms).
class RobotTerms {
 public:
  RobotTerms(nb::handle model, nb::handle data, Index frame, nb::handle q, nb::handle v,
             nb::handle J, nb::handle dJv, nb::handle Lambda, nb::handle JbarT, nb::handle mu,
             nb::handle p, nb::handle twist, nb::handle work)
      : robot_(model.ptr(), data.ptr(), frame),
        owners_{nb::borrow(model), nb::borrow(data)},
        q_(q, "q"), v_(v, "v"), J_(J, "J"), dJv_(dJv, "dJv"), Lambda_(Lambda, "Lambda"),
        JbarT_(JbarT, "JbarT"),
        mu_(mu, "mu"), p_(p, "p"), twist_(twist, "twist"), work_(work, "work"),
        good_(robot_.nq() + robot_.nv()) {
    const Index nv = robot_.nv();
    if (q_.vector(robot_.nq(), "q").s != 1 || v_.vector(nv, "v").s != 1) {
      throw nb::value_error("q, v: contiguous arrays expected (Pinocchio reads them)");
    }
    J_.matrix(6, nv, "J");
    JbarT_.matrix(6, nv, "JbarT");
    Lambda_.matrix(6, 6, "Lambda");
    dJv_.vector(6, "dJv");
    mu_.vector(6, "mu");
    p_.vector(6, "p");
    twist_.vector(6, "twist");
    const Mat scratch = mat_of(work_.array);
    if (scratch.r < 2 * nv + 12 || scratch.c < std::max<Index>(nv, 6)) {
      throw nb::value_error("work: (2 nv + 12, max(nv, 6)) expected (task_space_work)");
    }
  }

  /// task_space_terms' status at (q, v): 0 regular, 1 damped, -1 M not positive definite, -2
  /// q or v not finite, -3 terms that overflow; ValueError for arrays of the wrong size. A
  /// refused state leaves every term (and q, v) as the last accepted state made them.
  int update(nb::handle q, nb::handle v) {
    if (!load(q.ptr(), v.ptr())) {
      throw nb::value_error("q, v: float64 numpy vectors of sizes (nq,), (nv,) expected");
    }
    try {
      return compute();
    } catch (...) {  // the model's check (nothing computed yet): q, v as they were
      restore_state();
      throw;
    }
  }

  /// update() on the state already copied by load() or set_state(); the core's steps call it.
  bool load(PyObject* q, PyObject* v) {
    if (copy_state(q, this->q()) && copy_state(v, this->v())) return true;
    restore_state();
    return false;
  }
  void set_state(const double* q, const double* v) {
    std::copy(q, q + robot_.nq(), this->q().p);
    std::copy(v, v + robot_.nv(), this->v().p);
  }
  /// The terms at the state in q, v; a refused one (status < 0) computes them again at the
  /// last accepted state, so that nothing a refusal wrote remains (bit-equal: the same pass).
  int compute() {
    const int status = compute_at_state();
    if (status >= 0) {
      const Vec q = this->q(), v = this->v();
      std::copy(q.p, q.p + q.n, good_.begin());
      std::copy(v.p, v.p + v.n, good_.begin() + q.n);
      has_good_ = true;
    } else if (has_good_) {
      restore_state();
      compute_at_state();
    }
    return status;
  }

  Index nv() const { return robot_.nv(); }
  Vec q() const { return q_.vector(); }
  Vec v() const { return v_.vector(); }
  Mat M() const { return robot_.M(); }
  Vec h() const { return robot_.nle(); }
  Vec g() const { return robot_.g(); }
  Mat rotation() const { return robot_.rotation(); }
  Vec translation() const { return robot_.translation(); }
  Mat J() const { return mat_of(J_.array); }
  Mat JbarT() const { return mat_of(JbarT_.array); }
  Mat Lambda() const { return mat_of(Lambda_.array); }
  Vec mu() const { return mu_.vector(); }
  Vec p() const { return p_.vector(); }
  Vec twist() const { return twist_.vector(); }

  double rcond_min = 1e-7;  // MobileManipulator.singular_rcond
  double damping = 1e-4;    // MobileManipulator.damping

 private:
  int compute_at_state() {
    const Vec q = this->q(), v = this->v();
    if (!(coopctrl::all_finite(q) && coopctrl::all_finite(v))) return -2;
    robot_.compute_terms(q.p, v.p, J(), dJv_.vector());
    const int status =
        coopctrl::task_space_terms(q, v, M(), J(), h(), g(), dJv_.vector(), rcond_min, damping,
                                   mat_of(work_.array), Lambda(), JbarT(), mu_.vector(),
                                   p_.vector(), twist());
    // a finite but huge state (v = 1e155) overflows the bias terms: not a state to act on
    if (status >= 0 && !(coopctrl::all_finite(h()) && coopctrl::all_finite(dJv_.vector()) &&
                         coopctrl::all_finite(mu_.vector()) && coopctrl::all_finite(p_.vector()) &&
                         coopctrl::all_finite(twist()))) {
      return -3;
    }
    return status;
  }
  void restore_state() {
    if (has_good_) set_state(good_.data(), good_.data() + robot_.nq());
  }

  coopctrl::PinocchioRobot robot_;
  nb::object owners_[2];
  Bound q_, v_, J_, dJv_, Lambda_, JbarT_, mu_, p_, twist_, work_;
  std::vector<double> good_;  // the last accepted state [q; v], its terms the ones held
  bool has_good_ = false;
};

/// A controller's regular step in one crossing: the clock, the robot's terms, the velocity
/// check, cooperative_prepare, the null-space torque, sensed_torque, and the commit of the
/// clock, the reading, the filter and the estimate. It takes only what the controller's
/// Python path would accept without a word: anything else (a refused time, a damped or
/// refused state, a barrier, a reading that is not READING_OK, a torque that is not finite)
/// returns NOT_TAKEN before anything is committed, and the controller's Python path takes the
/// step from the start (coopctrl/controllers.py, CooperativeController.step).
class ControlStep {
 public:
  static constexpr int TAKEN = 0, NOT_TAKEN = 1;

  ControlStep(nb::handle robot, nb::handle s, nb::handle constants, nb::handle path,
              nb::handle estimate, nb::handle clock, nb::handle v_plausible,
              nb::handle tau_in, nb::handle previous, nb::handle good, nb::handle limit,
              nb::handle filter_state, double alpha, nb::handle joints,
              nb::handle base_in_object, nb::handle q_ref, nb::handle v_ref, nb::handle error,
              double kp, double kd)
      : robot_owner_(nb::borrow(robot)), robot_(nb::cast<RobotTerms&>(robot)),
        s_(s, "s"), k_(constants, "constants"), path_(path, "path"), e_(estimate, "estimate"),
        clock_(clock, "clock"), v_plausible_(v_plausible, "v_plausible"),
        tau_in_(tau_in, "tau_in"), previous_(previous, "previous"), good_(good, "good"),
        limit_(limit, "limit"), filter_(filter_state, "filter_state"), alpha_(alpha),
        kp_(kp), kd_(kd),
        zero_(static_cast<size_t>(robot_.nv()), 0.0) {
    const Index nv = robot_.nv();
    s_.vector(k::size_of(k::STEP_FIELDS), "the step buffer");
    k_.vector(k::size_of(k::CONSTANTS_FIELDS), "the constants buffer");
    if (path_.vector().n % k::PATH_ROW != 0) throw nb::value_error("path: rows of PATH_ROW");
    const Index ne = e_.vector().n;
    if (ne != 0) e_.vector(k::size_of(k::ESTIMATE_FIELDS), "the estimate buffer");
    clock_.vector(k::size_of(k::CLOCK_FIELDS), "the clock");
    v_plausible_.vector(nv, "v_plausible");
    tau_in_.vector(nv, "tau_in");
    previous_.vector(6, "previous");
    good_.vector(6, "good");
    limit_.vector(nv, "limit");
    filter_.vector(6, "filter_state");
    if (!joints.is_none()) {  // an ObjectFollowingPosture's arrays, else DampedNullSpace
      if (!joints_.load(joints.ptr())) throw nb::type_error("joints: an int64 joint table");
      joints_owner_ = nb::borrow(joints);
      if (joints_of(joints_).rows != nv) throw nb::value_error("joints: one row per dof");
      base_in_object_ = Bound(base_in_object, "base_in_object");
      q_ref_ = Bound(q_ref, "q_ref");
      v_ref_ = Bound(v_ref, "v_ref");
      error_ = Bound(error, "error");
      if (base_in_object_.vector().n != 0) base_in_object_.vector(3, "base_in_object");
      q_ref_.vector(robot_.q().n, "q_ref");
      v_ref_.vector(nv, "v_ref");
      error_.vector(nv, "error");
    }
  }

  int step(nb::handle time, nb::handle q, nb::handle v, nb::handle wrench, Array tau_out) {
    if (!PyFloat_Check(time.ptr())) return NOT_TAKEN;  // Python's path says what t must be
    ConstArray F;
    if (!(F.load(wrench.ptr()) && F.ndim() == 1 && F.shape(0) == 6)) return NOT_TAKEN;
    if (!robot_.load(q.ptr(), v.ptr())) return NOT_TAKEN;
    const Vec Fv{const_cast<double*>(F.data()), 6, F.stride(0)};
    return take(PyFloat_AS_DOUBLE(time.ptr()), Fv, vec_of(tau_out, robot_.nv(), "tau"));
  }

  /// The answer of a robot process (coopctrl.scenarios.processes) to the plant server's state
  /// message [step, t, q, v, F] (float64 bytes) of a step after `after_step`, when this step
  /// takes it: (the answer [step, tau, pose error, e/rho, rho (both NaN for the leader), safe
  /// mode 0] as float64 bytes, step: the layout of processes.protocol.TORQUE, which the tests
  /// check these bytes against). None for a message of another size or step, or a step not taken:
  /// the process then takes the message through Python, which says what is wrong.
  nb::object answer(nb::handle message, double after_step) {
    const Index nq = robot_.q().n, nv = robot_.nv();
    const Index n = 2 + nq + nv + 6;
    PyObject* raw = message.ptr();
    if (!PyBytes_Check(raw) || PyBytes_GET_SIZE(raw) != 8 * n) return nb::none();
    message_.resize(static_cast<size_t>(n));
    std::memcpy(message_.data(), PyBytes_AS_STRING(raw), static_cast<size_t>(8 * n));
    const double step = message_[0];
    if (!(std::isfinite(step) && step > after_step && step == std::floor(step))) {
      return nb::none();
    }
    robot_.set_state(&message_[2], &message_[2 + nq]);
    answer_.resize(static_cast<size_t>(20 + nv));
    const Vec F = k::vec(&message_[2 + nq + nv], 6), tau = k::vec(&answer_[1], nv);
    if (take(message_[1], F, tau) != TAKEN) return nb::none();
    answer_[0] = step;
    const Vec error = k::v6(s_.vector(), k::S(k::S_ERROR)), e = e_.vector();
    for (int i = 0; i < 6; ++i) {
      answer_[1 + nv + i] = error[i];
      answer_[7 + nv + i] = e.n > 0 ? e[k::E(k::E_XI) + i] : std::nan("");
      answer_[13 + nv + i] = e.n > 0 ? e[k::E(k::E_RHO) + i] : std::nan("");
    }
    answer_[19 + nv] = 0.0;  // not in the safe mode: this step does not run in it
    return nb::make_tuple(nb::bytes(answer_.data(), 8 * answer_.size()), step);
  }

 private:
  /// The regular step at time t (the controller's clock plus its offset) on the state
  /// robot_ holds (loaded, not computed) and the reading F, into tau; TAKEN and committed, or
  /// NOT_TAKEN with nothing committed.
  int take(double t, const Vec& F, const Vec& tau) {
    const Vec c = clock_.vector();
    const double t_own = t - c[k::C_OFFSET];
    const double dt = t_own - c[k::C_T_LAST];
    if (!(std::isfinite(t_own) && dt > 0.0 && dt <= c[k::C_LONGEST])) return NOT_TAKEN;
    const Index nv = robot_.nv();
    if (robot_.compute() != 0) return NOT_TAKEN;
    const Vec vel = robot_.v();
    if (k::first_beyond(vel, v_plausible_.vector()) >= 0) return NOT_TAKEN;
    const Vec s = s_.vector(), kv = k_.vector(), e = e_.vector();
    const bool follower = e.n > 0;
    const double peak = k::cooperative_prepare(
        s, kv, path_.vector(), e, follower ? t_own - c[k::C_T0] : t_own, follower ? dt : 0.0,
        robot_.rotation(), robot_.translation(), robot_.twist(), robot_.Lambda(), robot_.mu(),
        robot_.p());
    if (follower && peak >= e[k::E(k::E_XI_MAX)]) return NOT_TAKEN;
    const Vec tau_in = tau_in_.vector();
    if (joints_.data() == nullptr) {  // DampedNullSpace: h - d M v
      const Vec zero = k::vec(zero_.data(), nv);
      k::null_space_torque(robot_.h(), robot_.M(), vel, zero, zero, kp_, kd_, tau_in);
    } else {  // ObjectFollowingPosture
      k::object_following_posture(
          k::v3(s, k::S(k::S_P_O)), k::m3(s, k::S(k::S_R_O)), k::v6(s, k::S(k::S_XD_O)),
          robot_.q(), vel, robot_.h(), robot_.M(), base_in_object_.vector(), joints_of(joints_),
          kp_, kd_, q_ref_.vector(), v_ref_.vector(), error_.vector(), tau_in);
    }
    const Vec filtered = k::v6(s, k::S(k::S_READING));
    const bool lowpass = alpha_ > 0.0;
    const int code = k::sensed_torque(F, s, kv, previous_.vector(), good_.vector(), true,
                                      robot_.J(), robot_.g(), limit_.vector(), robot_.JbarT(),
                                      tau_in, lowpass ? filter_.vector() : F, alpha_,
                                      filtered, tau);
    if (code != k::READING_OK) return NOT_TAKEN;
    // the commit: what CooperativeController.commit does after a regular step
    k::copy_reading(F, good_.vector(), previous_.vector());
    if (lowpass) {
      const Vec state = filter_.vector();
      for (int i = 0; i < 6; ++i) state[i] = filtered[i];
    }
    if (follower) {
      const Index n = k::E(k::E_NEW_P);  // the committed estimate, then the proposal
      for (Index i = 0; i < n; ++i) e[i] = e[n + i];
      c[k::C_PEAK] = peak;
    }
    c[k::C_T_LAST] = t_own;
    return TAKEN;
  }

  nb::object robot_owner_;
  RobotTerms& robot_;
  Bound s_, k_, path_, e_, clock_, v_plausible_, tau_in_, previous_, good_, limit_, filter_;
  double alpha_;
  Bound base_in_object_, q_ref_, v_ref_, error_;
  Ints joints_;
  nb::object joints_owner_;
  double kp_, kd_;
  std::vector<double> zero_, message_, answer_;
};

/// The closed-chain plant's step on its own state arrays q (nq,), v (nv,) and accelerations
/// a (nv,), written in place (robot.hpp, ClosedChain).
class ClosedChainDynamics {
 public:
  ClosedChainDynamics(nb::handle model, nb::handle data, nb::handle constraint_models,
                      nb::handle constraint_datas, nb::handle settings, nb::handle q,
                      nb::handle v, nb::handle a)
      : chain_(model.ptr(), data.ptr(), constraint_models.ptr(), constraint_datas.ptr(),
               settings.ptr()),
        owners_{nb::borrow(model), nb::borrow(data), nb::borrow(constraint_models),
                nb::borrow(constraint_datas), nb::borrow(settings)},
        q_(q, "q"), v_(v, "v"), a_(a, "a") {
    q_.vector(chain_.nq(), "q");
    v_.vector(chain_.nv(), "v");
    a_.vector(chain_.nv(), "a");
    tau_.resize(static_cast<size_t>(chain_.nv()));
  }

  /// The accelerations (into a) and each grasp's wrench (into wrenches, (n, 6)) for the
  /// torques tau at the current state: the robots' (their dofs come first in the model) or
  /// the whole model's; the rest, the object's, are zero. Whether the accelerations are finite.
  bool evaluate(nb::handle tau, Array wrenches) {
    ConstArray given;
    if (!given.load(tau.ptr()) || given.ndim() != 1 || given.shape(0) > chain_.nv()) {
      throw nb::value_error("tau: a float64 vector of at most nv entries");
    }
    for (Index i = 0; i < chain_.nv(); ++i) {
      tau_[i] = i < given.shape(0) ? given.data()[i * given.stride(0)] : 0.0;
    }
    const Mat F = mat_of(wrenches, chain_.n_constraints(), 6);
    const Vec q = contiguous(q_), v = contiguous(v_), a = contiguous(a_);
    return chain_.evaluate(q.p, v.p, tau_.data(), a, F);
  }

  /// evaluate, then (when the accelerations are finite) the semi-implicit Euler step
  /// v += dt a, q = q (+) dt v; whether it stepped.
  bool step(nb::handle tau, double dt, Array wrenches) {
    if (!evaluate(tau, wrenches)) return false;
    chain_.integrate(q_.vector(), v_.vector(), a_.vector(), dt);
    return true;
  }

 private:
  static Vec contiguous(const Bound& b) {
    const Vec x = b.vector();
    if (x.s != 1) throw nb::value_error("the plant's state arrays must be contiguous");
    return x;
  }

  coopctrl::ClosedChain chain_;
  nb::object owners_[5];
  Bound q_, v_, a_;
  std::vector<double> tau_;
};

}  // namespace

NB_MODULE(_core, m) {
  namespace k = coopctrl;
  m.doc() = "The compiled control core of coopctrl (private: use coopctrl._kernels).";
  if (_import_array() < 0) throw nb::python_error();  // numpy's C API
  // A process that exits while a Zenoh callback or a daemon thread still holds a robot (a
  // command's error exit) would otherwise print nanobind's "leaked instance" list after its
  // one-line error: the interpreter's teardown does not collect them, the OS does.
  nb::set_leak_warnings(false);

  // the generic laws (13)-(17), (22)-(23): numbers or arrays
  m.def("commanded_acceleration", [](nb::handle error, nb::handle xd_o, nb::handle xd_d,
                                     nb::handle xdd_d, nb::handle D, nb::handle K) {
    return python_of(k::commanded_acceleration(value_of(error), value_of(xd_o), value_of(xd_d),
                                               value_of(xdd_d), value_of(D), value_of(K)));
  });
  m.def("object_acceleration", [](nb::handle xdd_cmd, nb::handle wrench_obj,
                                  nb::handle wrench_int_obj, nb::handle inv_M_o,
                                  nb::handle bias_o, double c) {
    return python_of(k::object_acceleration(value_of(xdd_cmd), value_of(wrench_obj),
                                            value_of(wrench_int_obj), value_of(inv_M_o),
                                            value_of(bias_o), c));
  });
  m.def("task_wrench", [](nb::handle V, nb::handle wrench, nb::handle Lambda, nb::handle J_oi,
                          nb::handle drift_ee, nb::handle bias_ee) {
    return python_of(k::task_wrench(value_of(V), value_of(wrench), value_of(Lambda),
                                    value_of(J_oi), value_of(drift_ee), value_of(bias_ee)));
  });
  m.def("task_wrench_offset",
        [](nb::handle error, nb::handle xd_o, nb::handle xd_d, nb::handle xdd_d, nb::handle D,
           nb::handle K, double c, nb::handle wrench_int_obj, nb::handle inv_M_o,
           nb::handle bias_o, nb::handle Lambda, nb::handle J_oi, nb::handle drift_ee,
           nb::handle bias_ee) {
          return python_of(k::task_wrench_offset(
              value_of(error), value_of(xd_o), value_of(xd_d), value_of(xdd_d), value_of(D),
              value_of(K), c, value_of(wrench_int_obj), value_of(inv_M_o), value_of(bias_o),
              value_of(Lambda), value_of(J_oi), value_of(drift_ee), value_of(bias_ee)));
        });
  m.def("wrench_feedthrough", [](nb::handle Lambda, nb::handle J_oi, nb::handle inv_M_o) {
    return python_of(k::wrench_feedthrough(value_of(Lambda), value_of(J_oi), value_of(inv_M_o)));
  });
  m.def("exponential_performance", [](nb::handle span, nb::handle rho_inf, double s,
                                      nb::handle t) {
    auto [rho, rate] = k::exponential_performance(value_of(span), value_of(rho_inf), s,
                                                  value_of(t));
    return nb::make_tuple(python_of(rho), python_of(rate));
  });
  m.def("prescribed_performance_rates", [](nb::handle error, nb::handle xd_o, nb::handle rho,
                                           nb::handle rho_rate, nb::handle gain,
                                           double inv_one_minus_w, double xi_max) {
    const k::Rates r = k::prescribed_performance_rates(value_of(error), value_of(xd_o),
                                                       value_of(rho), value_of(rho_rate),
                                                       value_of(gain), inv_one_minus_w, xi_max);
    return nb::make_tuple(python_of(r.xd), python_of(r.xdd), r.peak);
  });

  // SO(3), poses, the object and the grasp
  m.def("log3_of_product_bt", [](Array A, Array B, Array out, Index offset) {
    k::log3_of_product_bt(mat_of(A), mat_of(B), vec_of(out), offset);
  });
  m.def("exp3_times", [](Array w, Array R, Array out) {
    const Vec wv = vec_of(w);
    const double w3[3] = {wv[0], wv[1], wv[2]};
    k::exp3_times(w3, mat_of(R), mat_of(out));
  });
  m.def("geodesic_point", [](Array p_a, Array R_a, Array d, double s, double ds, double dds,
                             Array p, Array R, Array xd, Array xdd) {
    k::geodesic_point(vec_of(p_a), mat_of(R_a), vec_of(d), s, ds, dds, vec_of(p), mat_of(R),
                      vec_of(xd), vec_of(xdd));
  });
  m.def("pose_error", [](Array p_o, Array R_o, Array p_d, Array R_d, Array out) {
    k::pose_error(vec_of(p_o, 3), mat_of(R_o, 3, 3), vec_of(p_d, 3), mat_of(R_d, 3, 3),
                  vec_of(out, 6));
  });
  m.def("grasp_jacobian", [](Array l, Array out) { k::grasp_jacobian(vec_of(l), mat_of(out)); });
  m.def("grasp_drift", [](Array l, Array w, Array out) {
    k::grasp_drift(vec_of(l), vec_of(w), vec_of(out));
  });
  m.def("object_inverse_inertia", [](Array R, double inv_mass, Array inertia_body_inv,
                                     Array out) {
    k::object_inverse_inertia(mat_of(R), inv_mass, mat_of(inertia_body_inv), mat_of(out));
  });
  m.def("object_bias", [](Array R, Array w, Array inertia_body, Array weight, Array out) {
    k::object_bias(mat_of(R), vec_of(w), mat_of(inertia_body), vec_of(weight), vec_of(out));
  });
  m.def("object_state", [](Array R_i, Array p_i, Array twist_i, Array R_oi_T, Array l_body,
                           Array R_o, Array p_o, Array xd_o, Array l) {
    k::object_state(mat_of(R_i), vec_of(p_i), vec_of(twist_i), mat_of(R_oi_T), vec_of(l_body),
                    mat_of(R_o), vec_of(p_o), vec_of(xd_o), vec_of(l));
  });
  m.def("se3_euler_step", [](Array p, Array R, Array twist, double dt, Array p_out,
                             Array R_out) {
    k::se3_euler_step(vec_of(p), mat_of(R), vec_of(twist), dt, vec_of(p_out), mat_of(R_out));
  });
  m.def("min_jerk_point", [](Array path, double t, Array p, Array R, Array xd, Array xdd) {
    k::min_jerk_point(vec_of(path), t, vec_of(p), mat_of(R), vec_of(xd), vec_of(xdd));
  });

  // task-space terms (8), the torque map (9), postures
  m.def("task_space_terms", [](Array q, Array v, Array M, Array J, Array nle, Array g,
                               Array dJv, double rcond_min, double damping, Array work,
                               Array Lambda, Array JbarT, Array mu, Array p, Array twist) {
    const Mat inertia = mat_of(M);
    const Index nv = inertia.r;
    if (inertia.c != nv) throw nb::value_error("M: a square matrix expected");
    const Mat scratch = mat_of(work);
    if (scratch.r < 2 * nv + 12 || scratch.c < std::max<Index>(nv, 6)) {
      throw nb::value_error("work: (2 nv + 12, max(nv, 6)) expected (task_space_work)");
    }
    return k::task_space_terms(vec_of(q), vec_of(v, nv, "v"), inertia, mat_of(J, 6, nv),
                               vec_of(nle, nv, "nle"), vec_of(g, nv, "g"), vec_of(dJv, 6),
                               rcond_min, damping, scratch, mat_of(Lambda, 6, 6),
                               mat_of(JbarT, 6, nv), vec_of(mu, 6), vec_of(p, 6),
                               vec_of(twist, 6));
  });
  nb::class_<RobotTerms>(m, "RobotTerms")
      .def(nb::init<nb::handle, nb::handle, Index, nb::handle, nb::handle, nb::handle,
                    nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                    nb::handle>(),
           "model"_a, "data"_a, "frame"_a, "q"_a, "v"_a, "J"_a, "dJv"_a, "Lambda"_a,
           "JbarT"_a, "mu"_a, "p"_a, "twist"_a, "work"_a)
      .def("update", &RobotTerms::update, "q"_a, "v"_a)
      .def_rw("rcond_min", &RobotTerms::rcond_min)
      .def_rw("damping", &RobotTerms::damping);
  nb::class_<ClosedChainDynamics>(m, "ClosedChainDynamics")
      .def(nb::init<nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                    nb::handle, nb::handle>(),
           "model"_a, "data"_a, "constraint_models"_a, "constraint_datas"_a, "settings"_a,
           "q"_a, "v"_a, "a"_a)
      .def("evaluate", &ClosedChainDynamics::evaluate, "tau"_a, "wrenches"_a)
      .def("step", &ClosedChainDynamics::step, "tau"_a, "dt"_a, "wrenches"_a);
  nb::class_<ControlStep>(m, "ControlStep")
      .def(nb::init<nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                    nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                    double, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, double,
                    double>(),
           "robot"_a, "s"_a, "constants"_a, "path"_a, "estimate"_a, "clock"_a,
           "v_plausible"_a, "tau_in"_a, "previous"_a, "good"_a, "limit"_a, "filter_state"_a,
           "alpha"_a, "joints"_a.none(), "base_in_object"_a.none(), "q_ref"_a.none(),
           "v_ref"_a.none(), "error"_a.none(), "kp"_a, "kd"_a)
      // None is declined like any other input the compiled step does not take: the Python
      // path then says what is wrong (nanobind refuses None for a handle unless told)
      .def("step", &ControlStep::step, "t"_a.none(), "q"_a.none(), "v"_a.none(),
           "wrench"_a.none(), "tau"_a)
      .def("answer", &ControlStep::answer, "message"_a, "after_step"_a);
  m.def("null_space_torque", [](Array h, Array M, Array v, Array q_error, Array v_ref,
                                double kp, double kd, Array out) {
    k::null_space_torque(vec_of(h), mat_of(M), vec_of(v), vec_of(q_error), vec_of(v_ref), kp,
                         kd, vec_of(out));
  });
  m.def("planar_base_reference", [](Array p_o, Array R_o, Array xd_o, Array q,
                                    Array base_in_object, Array q_ref, Array v_ref) {
    k::planar_base_reference(vec_of(p_o, 3), mat_of(R_o, 3, 3), vec_of(xd_o, 6), vec_of(q),
                             vec_of(base_in_object, 3), vec_of(q_ref), vec_of(v_ref));
  });
  m.def("joint_torque", [](Array J, Array JbarT, Array U, Array tau_in, Array out) {
    k::joint_torque(mat_of(J), mat_of(JbarT), vec_of(U), vec_of(tau_in), vec_of(out));
  });
  m.def("reading_torque", [](Array J, Array JbarT, Array U0, Array alpha, Array F,
                             Array tau_in, Array out) {
    k::reading_torque(mat_of(J), mat_of(JbarT), vec_of(U0), mat_of(alpha), vec_of(F),
                      vec_of(tau_in), vec_of(out));
  });
  m.def("configuration_difference", [](Ints joints, Array q0, Array q1, Array out) {
    k::configuration_difference(joints_of(joints), vec_of(q0), vec_of(q1), vec_of(out));
  });
  m.def("object_following_posture",
        [](Array p_o, Array R_o, Array xd_o, Array q, Array v, Array h, Array M,
           Array base_in_object, Ints joints, double kp, double kd, Array q_ref, Array v_ref,
           Array error, Array out) {
          k::object_following_posture(vec_of(p_o), mat_of(R_o), vec_of(xd_o), vec_of(q),
                                      vec_of(v), vec_of(h), mat_of(M), vec_of(base_in_object),
                                      joints_of(joints), kp, kd, vec_of(q_ref), vec_of(v_ref),
                                      vec_of(error), vec_of(out));
        });

  // a controller's step in few crossings, its guards
  m.def("cooperative_prepare", [](Array s, Array constants, Array path, Array e, double t,
                                  double dt, Array R_i, Array p_i, Array twist_i, Array Lambda,
                                  Array mu, Array p) {
    const Vec estimate = vec_of(e);
    if (estimate.n != 0) vec_of(e, k::size_of(k::ESTIMATE_FIELDS), "the estimate buffer", true);
    if (vec_of(path).n % k::PATH_ROW != 0) throw nb::value_error("path: rows of PATH_ROW entries");
    return k::cooperative_prepare(
        vec_of(s, k::size_of(k::STEP_FIELDS), "the step buffer", true),
        vec_of(constants, k::size_of(k::CONSTANTS_FIELDS), "the constants buffer", true),
        vec_of(path), estimate, t, dt, mat_of(R_i, 3, 3), vec_of(p_i, 3), vec_of(twist_i, 6),
        mat_of(Lambda, 6, 6), vec_of(mu, 6), vec_of(p, 6));
  });
  m.def("sensed_torque", [](Array F, Array s, Array constants, Array previous, Array good,
                            bool has_good, Array J, Array g, Array limit, Array JbarT,
                            Array tau_in, Array filter_state, double filter_alpha,
                            Array filtered, Array tau) {
    const Mat jacobian = mat_of(J);
    const Index nv = jacobian.c;
    if (jacobian.r != 6) throw nb::value_error("J: a 6 x nv matrix expected");
    return k::sensed_torque(
        vec_of(F, 6), vec_of(s, k::size_of(k::STEP_FIELDS), "the step buffer", true),
        vec_of(constants, k::size_of(k::CONSTANTS_FIELDS), "the constants buffer", true),
        vec_of(previous, 6), vec_of(good, 6), has_good, jacobian, vec_of(g, nv, "g"),
        vec_of(limit, nv, "limit"), mat_of(JbarT, 6, nv), vec_of(tau_in, nv, "tau_in"),
        vec_of(filter_state, 6), filter_alpha, vec_of(filtered, 6), vec_of(tau, nv, "tau"));
  });
  m.def("check_reading", [](Array F, Array previous, Array good, bool has_good, Array jump,
                            Array J, Array g, Array limit, Array l, Array weight, double factor,
                            Array bound, double tolerance, Array xd_o, double moving_speed) {
    return k::check_reading(vec_of(F), vec_of(previous), vec_of(good), has_good, vec_of(jump),
                            mat_of(J), vec_of(g), vec_of(limit), vec_of(l), vec_of(weight),
                            factor, vec_of(bound), tolerance, vec_of(xd_o), moving_speed);
  });
  m.def("first_beyond", [](Array v, Array limit) {
    return k::first_beyond(vec_of(v), vec_of(limit));
  });
  m.def("copy_reading", [](Array F, Array good, Array previous) {
    k::copy_reading(vec_of(F), vec_of(good), vec_of(previous));
  });
  m.def("hold_torque", [](Array J, Array M, Array g, Array v, Array l, Array f_o, double brake,
                          Array out) {
    k::hold_torque(mat_of(J), mat_of(M), vec_of(g), vec_of(v), vec_of(l), vec_of(f_o), brake,
                   vec_of(out));
  });

  // the plants
  m.def("grasp_wrench", [](Array R_joint, Array R_in_joint, Array lam, Array out) {
    k::grasp_wrench(mat_of(R_joint), mat_of(R_in_joint), vec_of(lam), vec_of(out));
  });
  m.def("effort_limits", [](Array tau, Array limit, bool clip) {
    return k::effort_limits(vec_of(tau), vec_of(limit), clip);
  });
  m.def("weld_wrenches", [](Array efc_J, Array efc_force, Index obj_dof, Array R,
                            Array offsets_body, Array out) {
    k::weld_wrenches(mat_of(efc_J), vec_of(efc_force), obj_dof, mat_of(R), mat_of(offsets_body),
                     mat_of(out));
  });

  // the buffers' layouts and the codes
  m.attr("CONSTANTS_FIELDS") = fields_of(k::CONSTANTS_FIELDS);
  m.attr("STEP_FIELDS") = fields_of(k::STEP_FIELDS);
  m.attr("ESTIMATE_FIELDS") = fields_of(k::ESTIMATE_FIELDS);
  m.attr("CLOCK_FIELDS") = fields_of(k::CLOCK_FIELDS);
  m.attr("PATH_ROW") = k::PATH_ROW;
  m.attr("READING_OK") = k::READING_OK;
  m.attr("READING_UNCHANGED") = k::READING_UNCHANGED;
  m.attr("READING_NONFINITE") = k::READING_NONFINITE;
  m.attr("READING_IMPLAUSIBLE") = k::READING_IMPLAUSIBLE;
  m.attr("TORQUE_NONFINITE") = k::TORQUE_NONFINITE;
  m.attr("JOINT_VECTOR") = k::JOINT_VECTOR;
  m.attr("JOINT_CIRCLE") = k::JOINT_CIRCLE;
  m.attr("PINOCCHIO_VERSION") = coopctrl::pinocchio_version();
}
