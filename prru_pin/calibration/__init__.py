"""Calibration with the CMC error model, one idea per module:

- :mod:`.registration`: the device frame's first guess (rigid registration);
- :mod:`.simulate`: simulated experiments (a true robot, a device, noisy readings);
- :mod:`.identify`: the unknowns, :class:`CalibrationProblem` (residual and analytic Jacobian),
  :func:`calibrate` with a ``solver=`` choice, and :func:`calibrate_conventional`;
- :mod:`.selection`: the model size (nested unknown sets) chosen by cross-validation;
- :mod:`.validate`: prediction errors against readings;
- :mod:`.compensate`: commanding targets through a model's inverse kinematics;
- :mod:`.poses`: D-optimal pose selection;
- :mod:`.iso9283`: ISO 9283 pose accuracy and repeatability of measured against predicted poses;
- :mod:`.report`: typed reports with one JSON schema, and the blocks the HTML report reads;
- :mod:`.conventional`: the ideal-joint limb model of the 3-PRRU, its inverse kinematics and fit
  (the paper's baseline).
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
from .iso9283 import PoseCharacteristics, pose_characteristics, repeated_poses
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
    check_html_supported,
    cmc_report,
    conventional_report,
    pose_payload,
    run_record,
)
from .selection import SELECTION_POSES, LevelScore, ModelSelection, fold_indices, select_model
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
    "SELECTION_POSES",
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
    "PoseCharacteristics",
    "PoseErrors",
    "Prior",
    "Simulation",
    "TruthReport",
    "WeakDirection",
    "calibrate",
    "calibrate_conventional",
    "calibration_parameters",
    "check_html_supported",
    "cmc_report",
    "compensate",
    "conventional_report",
    "fold_indices",
    "guess_marker_points",
    "initial_registration",
    "level_parameters",
    "min_poses",
    "pose_characteristics",
    "pose_errors",
    "pose_jacobian",
    "pose_payload",
    "predict_accuracy",
    "random_device_placement",
    "random_errors",
    "refine_registration",
    "register_points",
    "repeated_poses",
    "run_record",
    "select_model",
    "select_poses",
    "simulate",
    "validate",
]
