// The small dense algebra of a control step (private to coopctrl; bound in core.cpp), one
// header per concept:
//
//   views.hpp       strided views of the caller's numpy arrays and the buffers' slices
//   value.hpp       a law's operand, a number or an array (the 1-D study and 6-D share the laws)
//   laws.hpp        the impedance law (13)-(17) and the estimator (22)-(23), any dimension
//   so3.hpp         SO(3) logarithm and exponential, a geodesic's point, the pose error
//   object.hpp      the object's dynamics (11) and the grasp kinematics (5)-(7)
//   task_space.hpp  the task-space terms (8) from M and J, the posture torque, the map (9)
//   guards.hpp      the reading's checks, the velocity check, the safe mode's hold torque
//   step.hpp        a controller's step in few crossings: layouts, references, the two stages
//   posture.hpp     configuration differences and the object-following posture
//   plants.hpp      the plants' small maps (the closed chain's grasps, MuJoCo's welds)
//
// Every equation of the control step that is not a Pinocchio algorithm is written once. Arrays
// are strided views (row-major indexing, any strides): the matrices are at most 6 x nv, where a
// loop beats a BLAS call and, measured, Eigen's and Pinocchio's small kernels
// (benchmarks/bench_core_algebra.py).
#pragma once

#include "views.hpp"
#include "value.hpp"
#include "laws.hpp"
#include "so3.hpp"
#include "object.hpp"
#include "task_space.hpp"
#include "guards.hpp"
#include "step.hpp"
#include "posture.hpp"
#include "plants.hpp"
