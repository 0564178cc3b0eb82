"""Calibration with the CMC error model, one idea per module:

- :mod:`.registration`: the device frame's first guess (rigid registration);
- :mod:`.simulate`: simulated experiments (a true robot, a device, noisy readings);
- :mod:`.identify`: the unknowns, :class:`CalibrationProblem` (residual and analytic Jacobian),
  :func:`calibrate` with a ``solver=`` choice, and :func:`calibrate_conventional`;
- :mod:`.validate`: prediction errors against readings;
- :mod:`.compensate`: commanding targets through a model's inverse kinematics;
- :mod:`.poses`: D-optimal pose selection;
- :mod:`.report`: typed reports with one JSON schema.
"""

from .compensate import CompensationResult, compensate
from .identify import (
    SOLVERS,
    CalibrationParameters,
    CalibrationProblem,
    CalibrationResult,
    Evaluation,
    calibrate,
    calibrate_conventional,
    calibration_parameters,
    min_poses,
)
from .poses import select_poses
from .registration import initial_registration, refine_registration, register_points
from .report import (
    CalibrationReport,
    ParameterEstimate,
    TruthReport,
    cmc_report,
    conventional_report,
    pose_payload,
)
from .simulate import (
    ERROR_ORIENTATION,
    ERROR_POSITION,
    Simulation,
    random_device_placement,
    random_errors,
    simulate,
)
from .validate import ErrorSummary, PoseErrors, pose_errors, validate

__all__ = [
    "ERROR_ORIENTATION",
    "ERROR_POSITION",
    "SOLVERS",
    "CalibrationParameters",
    "CalibrationProblem",
    "CalibrationReport",
    "CalibrationResult",
    "CompensationResult",
    "ErrorSummary",
    "Evaluation",
    "ParameterEstimate",
    "PoseErrors",
    "Simulation",
    "TruthReport",
    "calibrate",
    "calibrate_conventional",
    "calibration_parameters",
    "cmc_report",
    "compensate",
    "conventional_report",
    "initial_registration",
    "min_poses",
    "pose_errors",
    "pose_payload",
    "random_device_placement",
    "random_errors",
    "refine_registration",
    "register_points",
    "select_poses",
    "simulate",
    "validate",
]
