"""Typed reports of calibrations and simulations, with one JSON schema for both models.

A :class:`CalibrationReport` has the same fields whatever model was identified (the complete CMC
model or the conventional one): the unknowns with values and standard deviations, the device
frame, the fit summary and the training errors; what only one model has goes to ``details``.
The blocks of a CMC run that the HTML report reads (:func:`run_record`) are built in
:mod:`._run_record` and exported here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .._json import to_json
from ..measures import Measurements
from ..results import FitSummary
from ._payloads import pose_payload, reflector_payload
from ._run_record import (
    ISO9283_DEFINITIONS,
    ISO9283_MAPPING,
    SUBSAMPLE_SEED,
    TOP_CORRELATIONS,
    check_html_supported,
    run_record,
)
from .accuracy import AccuracyPrediction
from .conventional import ConventionalResult
from .diagnostics import MARKER_ALPHA
from .identify import CalibrationResult
from .prior import IDENTIFIED_FRACTION
from .selection import ModelSelection
from .simulate import Simulation
from .validate import ErrorSummary, pose_errors


@dataclass(frozen=True)
class ParameterEstimate:
    """One identified unknown: value and standard deviation in its unit (``m`` or ``rad``)."""

    name: str
    value: float
    std: float
    unit: str


@dataclass(frozen=True)
class CalibrationReport:
    """What a calibration found, for people (the CLI) and programs (JSON).

    Attributes:
        model: ``"cmc"`` or ``"conventional"``.
        measure: the measurement kind's name.
        poses: number of training rows.
        parameters: the identified unknowns.
        device_M_base, device_M_base_initial: the identified registration and its first guess.
        fit: the solver's summary.
        training_errors: errors on the training rows, device frame.
        condition_number, observability_index: of the weighted Jacobian at the solution (CMC).
        details: model-specific data (plain JSON values).
        reflector: [m] the reflector point of a point measurement, the points of a nest, else
            None.
    """

    model: str
    measure: str
    poses: int
    parameters: tuple[ParameterEstimate, ...]
    device_M_base: pin.SE3
    device_M_base_initial: pin.SE3
    fit: FitSummary
    training_errors: ErrorSummary
    condition_number: float | None = None
    observability_index: float | None = None
    details: dict[str, object] = field(default_factory=dict)
    reflector: list | None = None

    def to_dict(self) -> dict[str, object]:
        """Plain data: the JSON schema of every calibration report."""
        return {
            "model": self.model,
            "measure": self.measure,
            "poses": self.poses,
            "n_unknowns": len(self.parameters),
            "parameters": [p.__dict__ for p in self.parameters],
            "device_frame": {
                "base_in_device": pose_payload(self.device_M_base),
                "initial_registration": pose_payload(self.device_M_base_initial),
            },
            "fit": self.fit.to_dict(),
            "condition_number": self.condition_number,
            "observability_index": self.observability_index,
            "training_errors": self.training_errors.to_dict(),
            "reflector": self.reflector,
            "details": self.details,
        }

    def to_json(self) -> str:
        """The report as JSON text (NaN and inf as null)."""
        return to_json(self.to_dict())


def _estimates(names, values, stds, units) -> tuple[ParameterEstimate, ...]:
    return tuple(
        ParameterEstimate(n, float(v), float(s), u)
        for n, v, s, u in zip(names, values, stds, units, strict=True)
    )


def _fit_details(result: CalibrationResult) -> dict[str, object]:
    """How the CMC fit treated the data: prior, weak directions, outliers, noise, warnings."""
    prior = result.prior
    check = result.noise_check
    markers = result.marker_noise
    return {
        "level": result.level,
        "error_model_admissible": result.unknowns.em.admissible,
        "error_model_coupled": result.unknowns.em.n_coupled,
        "noise_given": result.noise_given,
        # a marker set: "m" the pooled std, "markers" each marker's own estimate [m]
        "noise_estimate": {**result.noise_estimate, "markers": markers.estimate}
        if markers is not None
        else result.noise_estimate,
        "noise_used": {**result.noise, "markers": result.noise_markers}
        if result.noise_markers
        else result.noise,
        "marker_noise_test": None
        if markers is None
        else {
            "test": "Bartlett (equal variances of the markers' residuals)",
            "statistic": markers.statistic,
            "p_value": markers.p_value,
            "alpha": MARKER_ALPHA,
            "differ": markers.differ,
            "per_marker_used": bool(result.noise_markers),
        },
        "noise_rounds": result.noise_rounds,
        "effective_unknowns": result.effective_unknowns,
        "loss_scale": result.loss_scale,
        "loss": result.loss,
        "solver": result.solver,
        "prior": None if prior is None else dataclasses.asdict(prior),
        "map_fit": result.map_fit,
        "identification_rule": f"a direction is identified when its posterior std is at most "
        f"{IDENTIFIED_FRACTION:.0%} of its prior std; weak ones are held near the prior",
        "weak_directions": [
            {"direction": w.description, "std_relative_to_prior": w.relative_std}
            for w in result.weak
        ],
        "outliers": [{"row": o.row, "normalised_residual": o.normalised} for o in result.outliers],
        "noise_check": {
            "reduced_chi_square": check.reduced_chi_square,
            "dof": check.dof,
            "estimated_noise": check.estimated,
            "plausible": check.plausible,
        },
        "warnings": list(result.warnings),
    }


def cmc_report(
    result: CalibrationResult,
    meas: Measurements,
    accuracy: AccuracyPrediction | None = None,
    selection: ModelSelection | None = None,
) -> CalibrationReport:
    """The report of a CMC calibration on its training data.

    Args:
        result: the calibration.
        meas: its training data.
        accuracy: the predicted accuracy over a workspace sample (:func:`.predict_accuracy`),
            reported in ``details.predicted_accuracy`` when given.
        selection: the model-size choice ``result`` comes from (:func:`.select_model`),
            reported in ``details.model_selection`` (None: the level was given).
    """
    cp = result.unknowns
    kind = cp.em.measure(result.params)  # unknown marker points: the identified ones
    train = Measurements(meas.actuators, meas.values, kind, meas.source)
    return CalibrationReport(
        model="cmc",
        measure=kind.name,
        poses=meas.n,
        parameters=_estimates(result.unknown_names, result.x, result.std, result.unknown_units),
        device_M_base=result.device_M_base,
        device_M_base_initial=result.device_M_base_initial,
        fit=result.fit,
        training_errors=pose_errors(result.model, train, result.device_M_base).summary(),
        condition_number=result.condition_number,
        observability_index=result.observability_index,
        details={
            "n_minimal_with_base": cp.minimal.n,
            "held_at_nominal": list(cp.held),
            "removed_for_device_frame": [
                {"name": r.name, "reason": r.reason} for r in cp.removed_base
            ],
            "rms_position": result.rms_position,
            "rms_orientation": result.rms_orientation,
            "held_joints": dict(meas.held),
            **_fit_details(result),
            "predicted_accuracy": None if accuracy is None else accuracy.summary().to_dict(),
            "model_selection": None if selection is None else selection.to_dict(),
        },
        reflector=reflector_payload(kind),
    )


def conventional_report(result: ConventionalResult, meas: Measurements) -> CalibrationReport:
    """The report of a conventional calibration on its training data."""
    return CalibrationReport(
        model="conventional",
        measure=meas.kind.name,
        poses=meas.n,
        parameters=_estimates(result.unknown_names, result.x, result.std, result.unknown_units),
        device_M_base=result.device_M_base,
        device_M_base_initial=result.device_M_base_initial,
        fit=result.fit,
        training_errors=pose_errors(result.model, meas, result.device_M_base).summary(),
        details={
            "fixed_at_nominal": list(result.fixed),
            "conventional_parameters": dict(
                zip(result.names, np.asarray(result.theta).tolist(), strict=True)
            ),
            "rms_actuator_residual": result.rms_residual,
            "rms_constraint_residual": result.rms_constraint,
        },
    )


@dataclass(frozen=True)
class TruthReport:
    """The true robot of a simulation: full parameters by name, device frame, reflector."""

    measure: str
    parameters: dict[str, float]
    units: dict[str, str]
    device_M_base: pin.SE3
    reflector: list | None

    @classmethod
    def of(cls, sim: Simulation) -> TruthReport:
        """The truth of a simulation."""
        em = sim.em
        return cls(
            measure=em.kind.name,
            parameters={n: float(v) for n, v in zip(em.names, sim.params_true, strict=True)},
            units=dict(zip(em.names, em.units, strict=True)),
            device_M_base=sim.device_M_base,
            # unknown marker points: the true ones (when the truth's parameters are known)
            reflector=reflector_payload(
                em.measure(sim.params_true) if np.isfinite(sim.params_true).all() else em.kind
            ),
        )

    def to_dict(self) -> dict[str, object]:
        """Plain data (for JSON)."""
        return {
            "measure": self.measure,
            "parameters": self.parameters,
            "units": self.units,
            "parameter_convention": "M_j -> M_j exp(d_j), d_j = (vx, vy, vz [m], wx, wy, wz "
            "[rad]) in the placement's local frame; point blocks translate the measured frame [m]",
            "device_frame": {"base_in_device": pose_payload(self.device_M_base)},
            "reflector": self.reflector,
        }

    def to_json(self) -> str:
        """The truth as JSON text."""
        return to_json(self.to_dict())


__all__ = [
    "ISO9283_DEFINITIONS",
    "ISO9283_MAPPING",
    "SUBSAMPLE_SEED",
    "TOP_CORRELATIONS",
    "CalibrationReport",
    "ParameterEstimate",
    "TruthReport",
    "check_html_supported",
    "cmc_report",
    "conventional_report",
    "pose_payload",
    "run_record",
]
