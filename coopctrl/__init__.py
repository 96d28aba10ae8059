"""coopctrl: decentralized cooperative manipulation with implicit communication, on Pinocchio.

A leader knows where the object must go; followers estimate it from how the object moves under
their hands (Tsiamis, Verginis, Bechlioulis, Kyriakopoulos, IROS 2015). Equation numbers in the
docstrings, "(13)", are the paper's.
"""

from __future__ import annotations

from . import sim
from .control import ImpedanceLaw, posture_torque, wrench_to_torque
from .controllers import CooperativeController, FollowerController, LeaderController
from .errors import (
    ClockError,
    ClusterError,
    ConfigurationError,
    CoopCtrlError,
    DimensionError,
    EstimatorBoundsError,
    FrictionConeError,
    InfeasibleQPError,
    NonFiniteInputError,
    RecordingError,
    SensorFaultError,
    SimulationDivergedError,
    SingularGraspError,
    UnknownFrameError,
    UnknownNameError,
    UnknownRobotError,
)
from .estimation import (
    ExplicitReference,
    ExponentialPerformance,
    KosugeBaseline,
    PerformanceFunction,
    PrescribedPerformanceEstimator,
    TrajectoryEstimator,
    largest_stable_gain,
    largest_stable_stiffness,
)
from .friction import (
    ContactWrenchCone,
    FrictionPads,
    FrictionSetpoint,
    JointEfforts,
    disagreement_bound,
    friction_setpoint,
    object_wrenches,
    pad_axes,
    pad_normals,
)
from .grasp import InternalForceQP, grasp_matrix, internal_force_projector, internal_forces
from .null_space import DampedNullSpace, NullSpaceTask, ObjectFollowingPosture
from .object import RigidObject, grasp_drift, grasp_jacobian
from .robot import MobileManipulator, TaskSpaceTerms
from .robots import (
    ROBOT_NAMES,
    BaseSpec,
    FixedBase,
    example_robot_urdf,
    free_flying_hand,
    load_robot,
    robot_from_urdf,
)
from .safety import Faults, SafetyLimits
from .sensing import WrenchFilter, WrenchLowPass
from .sharing import impedance_weight, impedance_weights, load_shares
from .sim.recording import RecordedPath, RecordedRun, Recorder, load_run, write_recording
from .team import TeamConstants, grasp_frame_inertia
from .trajectory import (
    ConstantVelocity,
    MinimumJerkSE3,
    SE3Sinusoid,
    SE3Trajectory,
    Sinusoid,
    SumTrajectory,
    Trajectory,
)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "sim",
    # errors
    "CoopCtrlError",
    "ConfigurationError",
    "DimensionError",
    "NonFiniteInputError",
    "EstimatorBoundsError",
    "InfeasibleQPError",
    "FrictionConeError",
    "UnknownNameError",
    "UnknownRobotError",
    "UnknownFrameError",
    "SingularGraspError",
    "SimulationDivergedError",
    "ClockError",
    "SensorFaultError",
    "ClusterError",
    "RecordingError",
    # estimation
    "PerformanceFunction",
    "ExponentialPerformance",
    "TrajectoryEstimator",
    "PrescribedPerformanceEstimator",
    "KosugeBaseline",
    "ExplicitReference",
    "largest_stable_gain",
    "largest_stable_stiffness",
    # control and load sharing
    "ImpedanceLaw",
    "wrench_to_torque",
    "posture_torque",
    "load_shares",
    "impedance_weight",
    "impedance_weights",
    # robots
    "MobileManipulator",
    "TaskSpaceTerms",
    "ROBOT_NAMES",
    "load_robot",
    "robot_from_urdf",
    "example_robot_urdf",
    "FixedBase",
    "BaseSpec",
    "free_flying_hand",
    # object and grasp
    "RigidObject",
    "grasp_jacobian",
    "grasp_drift",
    "grasp_matrix",
    "internal_force_projector",
    "internal_forces",
    "InternalForceQP",
    # frictional grasps
    "FrictionPads",
    "ContactWrenchCone",
    "pad_normals",
    "pad_axes",
    "object_wrenches",
    "disagreement_bound",
    "JointEfforts",
    "FrictionSetpoint",
    "friction_setpoint",
    # team constants, controllers and null-space tasks
    "TeamConstants",
    "grasp_frame_inertia",
    "CooperativeController",
    "LeaderController",
    "FollowerController",
    "NullSpaceTask",
    "DampedNullSpace",
    "ObjectFollowingPosture",
    # safety and sensing
    "SafetyLimits",
    "Faults",
    "WrenchFilter",
    "WrenchLowPass",
    # trajectories
    "Trajectory",
    "Sinusoid",
    "ConstantVelocity",
    "SumTrajectory",
    "SE3Trajectory",
    "SE3Sinusoid",
    "MinimumJerkSE3",
    # recordings
    "Recorder",
    "write_recording",
    "load_run",
    "RecordedRun",
    "RecordedPath",
]
