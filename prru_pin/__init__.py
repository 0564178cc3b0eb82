"""prru_pin: URDF-driven modelling and kinematic calibration of parallel manipulators on Pinocchio.

The flagship is a 3-PRRU parallel manipulator (Kong et al., RCIM 2021); every function works on any
URDF that follows the package's declarations (transmissions, ``<loop_closure>``, measured frame).
"""

from .calibration import (
    CalibrationProblem,
    CalibrationReport,
    CalibrationResult,
    calibrate,
    calibrate_conventional,
    select_poses,
    simulate,
    validate,
)
from .closures import Closure3D, Closure6D, ClosureRevolute, LoopClosure, register_closure
from .error_model import (
    ADMISSIBLE_MODES,
    ErrorModel,
    admissible_components,
    build_error_model,
    identification_jacobian,
    missed_directions,
    simulate_measurement,
    stacked_jacobian,
)
from .exceptions import (
    ActuatorLimitError,
    AssemblyModeError,
    CompiledSolverWarning,
    ConvergenceError,
    IdentifiabilityError,
    InvalidValueError,
    MeasurementError,
    OutputExistsError,
    OutputPathError,
    PrruError,
    PrruWarning,
    UnknownNameError,
    UnreachablePoseError,
    UrdfError,
)
from .gauge import HeightMeasurement
from .identifiability import (
    MinimalParameters,
    RankStudy,
    analytic_null_directions,
    check_identifiable,
    minimal_parameters,
    rank_study,
)
from .io import read_measurements, write_measurements, write_urdf
from .kinematics import (
    Conditioning,
    ForwardKinematics,
    InverseKinematics,
    WorkspaceSamples,
    closure_jacobian,
    closure_residual,
    conditioning,
    platform_jacobian,
    pose_components,
    sample_workspace,
    solve_closure,
    solve_forward_kinematics,
    solve_forward_kinematics_batch,
    solve_inverse_kinematics,
)
from .library import load_mechanism, mechanism_names, mechanism_path
from .loading import load_model, load_model_from_string
from .measures import (
    MeasurementKind,
    Measurements,
    PointMeasurement,
    PoseMeasurement,
    measurement_kind,
    register_measurement,
)
from .model import ClosedLoopModel, locate_example_robot, locate_urdf
from .onshape import declare_onshape_closures
from .reflectors import ReflectorsMeasurement, poses_from_reflectors
from .repair import GeometryRepair, repair_geometry
from .results import FitSummary
from .sdf import sdf_to_urdf

__version__ = "0.1.0"

__all__ = [
    "ADMISSIBLE_MODES",
    "ActuatorLimitError",
    "AssemblyModeError",
    "CalibrationProblem",
    "CalibrationReport",
    "CalibrationResult",
    "ClosedLoopModel",
    "Closure3D",
    "Closure6D",
    "ClosureRevolute",
    "CompiledSolverWarning",
    "Conditioning",
    "ConvergenceError",
    "ErrorModel",
    "FitSummary",
    "ForwardKinematics",
    "GeometryRepair",
    "HeightMeasurement",
    "IdentifiabilityError",
    "InvalidValueError",
    "InverseKinematics",
    "LoopClosure",
    "MeasurementError",
    "MeasurementKind",
    "Measurements",
    "MinimalParameters",
    "OutputExistsError",
    "OutputPathError",
    "PointMeasurement",
    "PoseMeasurement",
    "PrruError",
    "PrruWarning",
    "RankStudy",
    "ReflectorsMeasurement",
    "UnknownNameError",
    "UnreachablePoseError",
    "UrdfError",
    "WorkspaceSamples",
    "admissible_components",
    "analytic_null_directions",
    "build_error_model",
    "calibrate",
    "calibrate_conventional",
    "check_identifiable",
    "closure_jacobian",
    "closure_residual",
    "conditioning",
    "declare_onshape_closures",
    "identification_jacobian",
    "load_mechanism",
    "load_model",
    "load_model_from_string",
    "locate_example_robot",
    "locate_urdf",
    "measurement_kind",
    "mechanism_names",
    "mechanism_path",
    "minimal_parameters",
    "missed_directions",
    "platform_jacobian",
    "pose_components",
    "poses_from_reflectors",
    "rank_study",
    "read_measurements",
    "register_closure",
    "register_measurement",
    "repair_geometry",
    "sample_workspace",
    "sdf_to_urdf",
    "select_poses",
    "simulate",
    "simulate_measurement",
    "solve_closure",
    "solve_forward_kinematics",
    "solve_forward_kinematics_batch",
    "solve_inverse_kinematics",
    "stacked_jacobian",
    "validate",
    "write_measurements",
    "write_urdf",
]
