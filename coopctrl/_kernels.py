"""The small dense algebra of a control step, compiled C++ (private).

Every equation of the control step that is not a Pinocchio algorithm is written once, in the
headers ``cpp/kernels.hpp`` gathers (one per concept), and bound here from
:mod:`coopctrl._core`: the impedance law (13)-(17), the estimator (22)-(23), the task-space
terms (8) from ``M`` and ``J``, the object's dynamics (11) and grasp kinematics (5)-(7), SO(3)
logarithm and exponential, the joint-torque map (9), the reading checks and the plants' small
maps. Pinocchio's algorithms run in C++ too, on the model
and data of the Python objects. Three classes bind a caller's arrays once and take a whole
step in one crossing: :class:`RobotTerms` (a robot's terms (8), ``MobileManipulator.update``),
:class:`ControlStep` (a controller's regular step, ``CooperativeController.step``, and a robot
process's answer to a state message) and :class:`ClosedChainDynamics` (the closed-chain plant's
step). The public classes (:class:`~coopctrl.control.ImpedanceLaw`,
:class:`~coopctrl.estimation.PrescribedPerformanceEstimator`,
:class:`~coopctrl.robot.MobileManipulator`, :class:`~coopctrl.object.RigidObject`, the
controllers, the plants) validate their parameters and call these.

The laws are generic: an operand is a number or a numpy array (numbers broadcast), and the
result is a float when every operand is a number (the 1-D study), else an array (6-D). The other
functions write into the float64 arrays they are given (any strides).

A controller keeps its constants in one float64 buffer, its step's arrays in another and its
clock in a third; the layouts below (defined in C++, where the step reads them) name the
slices, and Python takes views of the same slices (:func:`buffer_views`), so a compiled call
takes a handful of buffers instead of thirty arrays.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin  # before the core: it registers the Model and Data the core reads

from ._core import (  # noqa: F401 - re-exported for the package
    CLOCK_FIELDS,
    CONSTANTS_FIELDS,
    ESTIMATE_FIELDS,
    JOINT_CIRCLE,
    JOINT_VECTOR,
    PATH_ROW,
    PINOCCHIO_VERSION,
    READING_IMPLAUSIBLE,
    READING_NONFINITE,
    READING_OK,
    READING_UNCHANGED,
    STEP_FIELDS,
    TORQUE_NONFINITE,
    ClosedChainDynamics,
    ControlStep,
    RobotTerms,
    check_reading,
    commanded_acceleration,
    configuration_difference,
    cooperative_prepare,
    copy_reading,
    effort_limits,
    exp3_times,
    exponential_performance,
    first_beyond,
    geodesic_point,
    grasp_drift,
    grasp_jacobian,
    grasp_wrench,
    hold_torque,
    joint_torque,
    log3_of_product_bt,
    min_jerk_point,
    null_space_torque,
    object_acceleration,
    object_bias,
    object_following_posture,
    object_inverse_inertia,
    object_state,
    planar_base_reference,
    pose_error,
    prescribed_performance_rates,
    reading_torque,
    se3_euler_step,
    sensed_torque,
    task_space_terms,
    task_wrench,
    task_wrench_offset,
    weld_wrenches,
    wrench_feedthrough,
)

if pin.__version__ != PINOCCHIO_VERSION:  # the core shares Pinocchio's Model and Data types
    raise ImportError(
        f"coopctrl's compiled core was built against Pinocchio {PINOCCHIO_VERSION}, but this"
        f" environment has {pin.__version__}: reinstall coopctrl (pip install -e .)"
    )


def _layout(fields):
    """``{name: (offset, shape)}`` of consecutive fields, and the total size."""
    out, at = {}, 0
    for name, shape in fields:
        out[name] = (at, tuple(shape))
        at += int(np.prod(shape))
    return out, at


CONSTANTS_LAYOUT, CONSTANTS_SIZE = _layout(CONSTANTS_FIELDS)
STEP_LAYOUT, STEP_SIZE = _layout(STEP_FIELDS)
ESTIMATE_LAYOUT, ESTIMATE_SIZE = _layout(ESTIMATE_FIELDS)
CLOCK_LAYOUT, CLOCK_SIZE = _layout(CLOCK_FIELDS)
#: [p_df, R_df, xd_df] come first, the proposal next, as long
ESTIMATE_COMMITTED = ESTIMATE_LAYOUT["new_p_df"][0]


def buffer_views(buffer: np.ndarray, layout: dict) -> dict:
    """Named views of ``buffer`` (shaped as the layout says; scalars are 1-element views)."""
    return {
        name: buffer[o : o + max(1, int(np.prod(shape)))].reshape(shape or (1,))
        for name, (o, shape) in layout.items()
    }


def task_space_work(nv: int) -> np.ndarray:
    """Scratch for :func:`task_space_terms` at ``nv`` degrees of freedom."""
    return np.zeros((2 * nv + 12, max(nv, 6)))
