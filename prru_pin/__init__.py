"""prru_pin: URDF-driven modelling and kinematic calibration of parallel manipulators on Pinocchio.

The flagship is a 3-PRRU parallel manipulator (Kong et al., RCIM 2021); every function works on any
URDF that follows the package's declarations (transmissions, ``<loop_closure>``, measured frame).

Importing the package imports none of its modules: each public name loads its module (and numpy,
Pinocchio, the compiled solver) on first use (PEP 562), so that the console entry point
(:mod:`prru_pin._entry`) installs its signal handlers before any heavy import. ``from prru_pin
import X``, ``prru_pin.X`` and ``prru_pin.kinematics`` work as with eager imports.
"""

from __future__ import annotations

from ._aliases import install as _install_aliases
from ._lazy import lazy_attributes
from ._version import __version__ as __version__  # the one version source

_install_aliases()  # the old import paths of the moved modules (io, sdf, export, ...) kept

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (type checkers: True)

if TYPE_CHECKING:  # the names as type checkers see them; at run time they load on first use
    from .calibration import (
        CalibrationProblem,
        CalibrationReport,
        CalibrationResult,
        calibrate,
        calibrate_conventional,
        select_poses,
    )

    # from their own modules: through the calibration package mypy takes these two names for
    # its submodules of the same name (no-redef)
    from .calibration.simulate import simulate
    from .calibration.validate import validate
    from .closures import Closure3D, Closure6D, ClosureRevolute, LoopClosure, register_closure
    from .error_model import (
        ADMISSIBLE_MODES,
        DEFAULT_ADMISSIBLE,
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
        ExportCheckError,
        IdentifiabilityError,
        InvalidValueError,
        MeasurementError,
        OutputExistsError,
        OutputPathError,
        PrruError,
        PrruWarning,
        RecordingError,
        RegistrationError,
        UnknownNameError,
        UnreachablePoseError,
        UrdfError,
    )
    from .formats.bags import RecordingImport, import_bag, write_recording_csv
    from .formats.export import EXPORT_KINDS, ExportCheck, apply_record, export_model, model_record
    from .formats.measurements import read_measurements, write_measurements
    from .formats.mjcf_export import mjcf_string
    from .formats.mocap import import_c3d
    from .formats.onshape import declare_onshape_closures
    from .formats.sdf import sdf_to_urdf
    from .formats.urdf import write_urdf
    from .gauge import HeightMeasurement
    from .html_report import report_html
    from .identifiability import (
        IdentifiabilityReport,
        MinimalParameters,
        RankStudy,
        analytic_null_directions,
        check_identifiable,
        minimal_parameters,
        rank_study,
    )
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
    from .reflectors import ReflectorsMeasurement, poses_from_reflectors
    from .repair import GeometryRepair, repair_geometry
    from .results import FitSummary

#: The module of every public name (keep in step with the imports above and ``__all__``).
_EXPORTS: dict[str, tuple[str, ...]] = {
    "formats.bags": (
        "RecordingImport",
        "import_bag",
        "write_recording_csv",
    ),
    "formats.export": (
        "EXPORT_KINDS",
        "ExportCheck",
        "apply_record",
        "export_model",
        "model_record",
    ),
    "html_report": ("report_html",),
    "formats.mjcf_export": ("mjcf_string",),
    "formats.mocap": ("import_c3d",),
    "calibration": (
        "CalibrationProblem",
        "CalibrationReport",
        "CalibrationResult",
        "calibrate",
        "calibrate_conventional",
        "select_poses",
    ),
    "calibration.simulate": ("simulate",),
    "calibration.validate": ("validate",),
    "closures": ("Closure3D", "Closure6D", "ClosureRevolute", "LoopClosure", "register_closure"),
    "error_model": (
        "ADMISSIBLE_MODES",
        "DEFAULT_ADMISSIBLE",
        "ErrorModel",
        "admissible_components",
        "build_error_model",
        "identification_jacobian",
        "missed_directions",
        "simulate_measurement",
        "stacked_jacobian",
    ),
    "exceptions": (
        "ActuatorLimitError",
        "AssemblyModeError",
        "CompiledSolverWarning",
        "ConvergenceError",
        "ExportCheckError",
        "IdentifiabilityError",
        "InvalidValueError",
        "MeasurementError",
        "OutputExistsError",
        "OutputPathError",
        "PrruError",
        "PrruWarning",
        "RecordingError",
        "RegistrationError",
        "UnknownNameError",
        "UnreachablePoseError",
        "UrdfError",
    ),
    "gauge": ("HeightMeasurement",),
    "identifiability": (
        "IdentifiabilityReport",
        "MinimalParameters",
        "RankStudy",
        "analytic_null_directions",
        "check_identifiable",
        "minimal_parameters",
        "rank_study",
    ),
    "formats.measurements": ("read_measurements", "write_measurements"),
    "formats.urdf": ("write_urdf",),
    "kinematics": (
        "Conditioning",
        "ForwardKinematics",
        "InverseKinematics",
        "WorkspaceSamples",
        "closure_jacobian",
        "closure_residual",
        "conditioning",
        "platform_jacobian",
        "pose_components",
        "sample_workspace",
        "solve_closure",
        "solve_forward_kinematics",
        "solve_forward_kinematics_batch",
        "solve_inverse_kinematics",
    ),
    "library": ("load_mechanism", "mechanism_names", "mechanism_path"),
    "loading": ("load_model", "load_model_from_string"),
    "measures": (
        "MeasurementKind",
        "Measurements",
        "PointMeasurement",
        "PoseMeasurement",
        "measurement_kind",
        "register_measurement",
    ),
    "model": ("ClosedLoopModel", "locate_example_robot", "locate_urdf"),
    "formats.onshape": ("declare_onshape_closures",),
    "reflectors": ("ReflectorsMeasurement", "poses_from_reflectors"),
    "repair": ("GeometryRepair", "repair_geometry"),
    "results": ("FitSummary",),
    "formats.sdf": ("sdf_to_urdf",),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = [
    "ADMISSIBLE_MODES",
    "DEFAULT_ADMISSIBLE",
    "EXPORT_KINDS",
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
    "ExportCheck",
    "ExportCheckError",
    "FitSummary",
    "ForwardKinematics",
    "GeometryRepair",
    "HeightMeasurement",
    "IdentifiabilityError",
    "IdentifiabilityReport",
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
    "RecordingError",
    "RecordingImport",
    "ReflectorsMeasurement",
    "RegistrationError",
    "UnknownNameError",
    "UnreachablePoseError",
    "UrdfError",
    "WorkspaceSamples",
    "admissible_components",
    "analytic_null_directions",
    "apply_record",
    "build_error_model",
    "calibrate",
    "calibrate_conventional",
    "check_identifiable",
    "closure_jacobian",
    "closure_residual",
    "conditioning",
    "declare_onshape_closures",
    "export_model",
    "identification_jacobian",
    "import_bag",
    "import_c3d",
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
    "mjcf_string",
    "model_record",
    "platform_jacobian",
    "pose_components",
    "poses_from_reflectors",
    "rank_study",
    "read_measurements",
    "register_closure",
    "register_measurement",
    "repair_geometry",
    "report_html",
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
    "write_recording_csv",
    "write_urdf",
]

if not TYPE_CHECKING:  # hidden from type checkers: they would accept any attribute of the package
    __getattr__, __dir__ = lazy_attributes(__name__, _MODULE_OF, __all__, globals())
