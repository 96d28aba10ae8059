// The C++ object behind a Python object of Pinocchio's bindings (a pin.Model, pin.Data, a
// constraint vector, ...), reached through boost.python's registry, which the bindings fill.
// Included by the core's Pinocchio units only (robot.cpp, closed_chain.cpp).
#pragma once

#include <boost/python.hpp>

#include <stdexcept>
#include <string>

namespace coopctrl {

/// A reference to the T held by `o` (borrowed: the caller keeps `o` alive), or
/// std::invalid_argument "<what>: a Pinocchio <what> expected".
template <typename T>
T& pinocchio_object(PyObject* o, const char* what) {
  namespace bp = boost::python;
  bp::object object{bp::handle<>(bp::borrowed(o))};
  bp::extract<T&> extracted(object);
  if (!extracted.check()) {
    throw std::invalid_argument(std::string(what) + ": a Pinocchio " + what + " expected");
  }
  return extracted();
}

}  // namespace coopctrl
