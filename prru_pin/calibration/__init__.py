"""Calibration with the CMC error model, one idea per module:

- :mod:`.registration`: the device frame's first guess (rigid registration);
- :mod:`.simulate`: simulated experiments (a true robot, a device, noisy readings);
- :mod:`.identify`: the unknowns, :class:`CalibrationProblem` (residual and analytic Jacobian),
  :func:`calibrate` with a ``solver=`` choice, and :func:`calibrate_conventional`;
- :mod:`.selection`: the model size (nested unknown sets) chosen by cross-validation;
- :mod:`.validate`: prediction errors against readings;
- :mod:`.compensate`: commanding targets through a model's inverse kinematics;
- :mod:`.poses`: D-optimal pose selection;
- :mod:`.report`: typed reports with one JSON schema.
"""

from .accuracy import AccuracyPrediction, AccuracySummary, pose_jacobian, predict_accuracy
from .compensate import CompensationResult, compensate
from .diagnostics import NoiseCheck, Outlier
from .identify import (
    DEFAULT_PRIOR,
    LEVELS,
    LOSSES,
    NOISE_ROUNDS,
    SOLVERS,
    CalibrationParameters,
    CalibrationProblem,
    CalibrationResult,
    Evaluation,
    calibrate,
    calibrate_conventional,
    calibration_parameters,
    level_parameters,
    min_poses,
)
from .poses import select_poses
from .prior import IDENTIFIED_FRACTION, Prior, WeakDirection
from .registration import (
    guess_marker_points,
    initial_registration,
    refine_registration,
    register_points,
)
from .report import (
    CalibrationReport,
    ParameterEstimate,
    TruthReport,
    cmc_report,
    conventional_report,
    pose_payload,
)
from .selection import LevelScore, ModelSelection, fold_indices, select_model
from .simulate import (
    ERROR_ORIENTATION,
    ERROR_POSITION,
    Simulation,
    random_device_placement,
    random_errors,
    simulate,
)
from .validate import (
    PERCENTILE,
    ErrorStatistics,
    ErrorSummary,
    PoseErrors,
    pose_errors,
    validate,
)

__all__ = [
    "DEFAULT_PRIOR",
    "ERROR_ORIENTATION",
    "ERROR_POSITION",
    "IDENTIFIED_FRACTION",
    "LEVELS",
    "LOSSES",
    "NOISE_ROUNDS",
    "PERCENTILE",
    "SOLVERS",
    "AccuracyPrediction",
    "AccuracySummary",
    "CalibrationParameters",
    "CalibrationProblem",
    "CalibrationReport",
    "CalibrationResult",
    "CompensationResult",
    "ErrorStatistics",
    "ErrorSummary",
    "Evaluation",
    "LevelScore",
    "ModelSelection",
    "NoiseCheck",
    "Outlier",
    "ParameterEstimate",
    "PoseErrors",
    "Prior",
    "Simulation",
    "TruthReport",
    "WeakDirection",
    "calibrate",
    "calibrate_conventional",
    "calibration_parameters",
    "cmc_report",
    "compensate",
    "conventional_report",
    "fold_indices",
    "guess_marker_points",
    "initial_registration",
    "level_parameters",
    "min_poses",
    "pose_errors",
    "pose_jacobian",
    "pose_payload",
    "predict_accuracy",
    "random_device_placement",
    "random_errors",
    "refine_registration",
    "register_points",
    "select_model",
    "select_poses",
    "simulate",
    "validate",
]
