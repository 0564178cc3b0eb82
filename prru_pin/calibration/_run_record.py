"""The blocks of a CMC run that the HTML report reads (:func:`run_record`), merged into the
``calibrate --report`` JSON: robot, data, per-pose errors, correlations, ISO 9283 figures,
identifiability and the accuracy map.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidValueError
from ..identifiability import STEP_DESCRIPTIONS
from ..kinematics import solve_forward_kinematics_batch
from ..measures import MeasurementKind, Measurements
from ..model import ClosedLoopModel
from ._payloads import pose_payload, reflector_payload
from .accuracy import AccuracyPrediction
from .identify import CalibrationResult
from .iso9283 import REPEAT_TOLERANCE, pose_characteristics, repeated_poses
from .prior import IDENTIFIED_FRACTION
from .selection import ModelSelection
from .validate import PoseErrors, pose_errors, validate

#: Seed of the row subsample of :func:`run_record` beyond ``max_rows`` rows.
SUBSAMPLE_SEED = 0
#: How many of the largest parameter correlations :func:`run_record` lists.
TOP_CORRELATIONS = 10
#: The ISO 9283 figures in calibration terms (stated in the report).
ISO9283_MAPPING = (
    "commanded pose: the calibrated model's prediction (device frame) at the row's actuators; "
    "attained pose: the measurement; rows whose actuators agree to {tol:g} (m or rad, every "
    "actuator) are repetitions of one commanded pose (its commanded position is the mean of their "
    "predictions); orientation angles a, b, c: the rotation vector of the attained orientation "
    "relative to the commanded one, about the commanded frame's x, y, z (small angles: the "
    "standard's angle differences)"
)
ISO9283_DEFINITIONS = {
    "standard": "ISO 9283:1998, Manipulating industrial robots: performance criteria and "
    "related test methods",
    "AP_P": "7.2.1 pose accuracy: AP_P = sqrt((x̄ - x_c)^2 + (ȳ - y_c)^2 + (z̄ - z_c)^2), the "
    "distance from the commanded position to the barycentre of the n attained positions",
    "AP_abc": "7.2.1 orientation accuracy: AP_a = ā - a_c, AP_b = b̄ - b_c, AP_c = c̄ - c_c",
    "RP_l": "7.2.2 pose repeatability: RP_l = l̄ + 3 S_l, l_j the distance of attained position j "
    "from the barycentre, S_l their sample standard deviation (n - 1)",
    "RP_abc": "7.2.2 orientation repeatability: RP_a = ±3 S_a (and b, c), S_a the sample "
    "standard deviation of the attained angles",
    "cycles": "the standard measures each pose over 30 cycles; here n is what the data hold "
    "(RP needs n >= 2)",
}


def check_html_supported(model: str) -> None:
    """Refuse an HTML report of a model :func:`run_record` does not describe.

    The report reads a CMC fit's unknowns, covariance and identifiability; the conventional
    model's fit has none of them.

    Raises:
        InvalidValueError: ``model`` is not ``"cmc"``.
    """
    if model != "cmc":
        raise InvalidValueError("--html", f"with --model {model}", "a CMC fit (--model cmc)")


def _kept_rows(n: int, max_rows: int) -> np.ndarray:
    """(k,) sorted 0-based rows: all of them, or a seeded subsample of ``max_rows``."""
    if n <= max_rows:
        return np.arange(n)
    rng = np.random.default_rng(SUBSAMPLE_SEED)
    return np.sort(rng.choice(n, size=max_rows, replace=False))


def _rows_note(rows: np.ndarray, n: int) -> dict[str, object]:
    """Which rows a per-row block holds: 1-based row numbers and whether they are a subsample."""
    return {
        "rows": (rows + 1).tolist(),
        "rows_total": n,
        "subsampled": len(rows) < n,
        "subsample_seed": SUBSAMPLE_SEED if len(rows) < n else None,
    }


def _with_kind(meas: Measurements, kind: MeasurementKind) -> Measurements:
    return Measurements(meas.actuators, meas.values, kind, meas.source, meas.held)


def _robot(clm: ClosedLoopModel, result: CalibrationResult, kind: MeasurementKind) -> dict:
    em = result.unknowns.em
    return {
        "source": clm.source,
        "actuated_joints": [
            {
                "name": j,
                "kind": clm.joint_kind(j),
                "unit": "rad" if clm.joint_kind(j) == "revolute" else "m",
            }
            for j in clm.actuated_joints
        ],
        "passive_joints": list(clm.passive_joints),
        "closures": [
            {"name": c.name, "type": c.type, "frame_a": c.frame_a, "frame_b": c.frame_b}
            for c in clm.closures
        ],
        "measured_frame": clm.measured_frame,
        "measure": kind.name,
        "reflector": reflector_payload(kind),
        "held_joints": [{"joint": j, "value": v, "reason": why} for j, v, why in clm.held_joints],
        "notes": list(clm.notes),
        "n_parameters": em.n,
    }


def _column_unit(column: str) -> str:
    # the kinds' columns are positions [m] and unit-quaternion components (qx .. qw)
    return "1" if column.startswith("q") else "m"


def _errors_block(errors: PoseErrors, how: str, device_M_base: pin.SE3) -> dict:
    o = np.asarray(errors.orientation)
    points = np.asarray(errors.points)
    return {
        "model": how,
        "device_M_base": pose_payload(device_M_base),
        "position": np.asarray(errors.position).tolist(),
        "orientation": o.tolist() if o.size and np.isfinite(o).all() else None,
        "points": {n: points[:, k].tolist() for k, n in enumerate(errors.point_names)}
        if points.shape[1] > 1
        else None,
        "summary": errors.summary().to_dict(),
    }


def _correlation(result: CalibrationResult) -> dict:
    cov = np.asarray(result.covariance, dtype=float)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov / np.outer(std, std)
    names = list(result.unknown_names)
    iu, ju = np.triu_indices(len(names), k=1)
    r = corr[iu, ju]
    order = np.argsort(-np.nan_to_num(np.abs(r), nan=-1.0), kind="stable")[:TOP_CORRELATIONS]
    return {
        "names": names,
        "units": list(result.unknown_units),
        "matrix": corr.tolist(),
        "source": "the fit's covariance of the unknowns (CalibrationResult.covariance): "
        "r_ij = C_ij / sqrt(C_ii C_jj)",
        "largest": [
            {"a": names[iu[k]], "b": names[ju[k]], "r": float(r[k])}
            for k in order
            if np.isfinite(r[k])
        ],
    }


def _identifiability(result: CalibrationResult, selection: ModelSelection | None) -> dict:
    cp = result.unknowns
    n_place = len(cp.indices)

    def removed(r) -> dict:
        return {
            "name": r.name,
            "joint": r.joint,
            "step": r.step,
            "step_description": STEP_DESCRIPTIONS.get(r.step, ""),
            "reason": r.reason,
        }

    return {
        "n_parameters": cp.em.n,
        "analytic_minimal": cp.minimal.n,
        "removed_analytic": [removed(r) for r in cp.minimal.removed],
        "removed_for_device_frame": [removed(r) for r in cp.removed_base],
        "held_at_nominal": list(cp.held),
        "level": result.level,
        "level_from": "chosen by cross-validation (see the model-size table)"
        if selection is not None
        else "given (calibrate --level)",
        "n_unknowns": cp.n,
        "n_placement": n_place,
        "n_device": len(cp.device_components),
        "numeric_identified": n_place - len(result.weak),
        "effective_unknowns": result.effective_unknowns,
        "rule": f"a direction is identified when its posterior std is at most "
        f"{IDENTIFIED_FRACTION:.0%} of its prior std; weak ones are held near the prior",
        "weak": [
            {"direction": w.description, "std_relative_to_prior": float(w.relative_std)}
            for w in result.weak
        ],
        "map_fit": result.map_fit,
        "condition_number": result.condition_number,
    }


def _iso9283(
    actuators: np.ndarray,
    predicted: list[pin.SE3],
    values: np.ndarray,
    kind: MeasurementKind,
    rows: np.ndarray,
) -> dict:
    """AP and RP per commanded pose, with the mapping and the definitions."""
    base = {
        "mapping": ISO9283_MAPPING.format(tol=REPEAT_TOLERANCE),
        "definitions": ISO9283_DEFINITIONS,
        "tolerance": REPEAT_TOLERANCE,
    }
    points = [kind.measured_point(v) for v in values]
    targets = [kind.point(P) for P in predicted]
    if any(a is None for a in points) or any(c is None for c in targets):
        return {**base, "available": False, "why": f"{kind.name} readings hold no 3-D point"}
    attained, commanded = np.array(points, dtype=float), np.array(targets, dtype=float)
    frames = [f for f in (kind.measured_frame(v) for v in values) if f is not None]
    # angles of the attained orientation about the commanded frame's axes, when readings fix one
    angles = (
        np.array(
            [pin.log3(P.rotation.T @ f.rotation) for P, f in zip(predicted, frames, strict=True)]
        )
        if len(frames) == len(predicted)
        else None
    )
    has_o = angles is not None
    poses = []
    for group in repeated_poses(actuators):
        pc = pose_characteristics(
            attained[group],
            commanded[group].mean(axis=0),
            None if angles is None else angles[group],
        )
        poses.append({"rows": (rows[group] + 1).tolist(), **pc.to_dict()})
    ap = np.array([p["ap_p"] for p in poses])
    rp = np.array([p["rp_l"] for p in poses if p["n"] >= 2])
    return {
        **base,
        "available": True,
        "orientation": has_o,
        "n_poses": len(poses),
        "n_repeated": len(rp),
        "ap_p": {"mean": float(ap.mean()), "max": float(ap.max())},
        "rp_l": {"mean": float(rp.mean()), "max": float(rp.max())} if len(rp) else None,
        "poses": poses,
    }


def _accuracy_map(result: CalibrationResult, accuracy: AccuracyPrediction, max_rows: int) -> dict:
    rows = _kept_rows(accuracy.n, max_rows)
    fks = solve_forward_kinematics_batch(result.model, accuracy.actuators[rows])
    kind = result.unknowns.em.measure(result.params)
    points = [kind.point(result.device_M_base * fk.oMplatform) for fk in fks]
    return {
        **_rows_note(rows, accuracy.n),
        "measure": accuracy.measure,
        "units": {"position": "m", "point": "m", "orientation": "rad"},
        "summary": accuracy.summary().to_dict(),
        "actuators": accuracy.actuators[rows].tolist(),
        "position": accuracy.position[rows].tolist(),
        "point": accuracy.point[rows].tolist(),
        "orientation": accuracy.orientation[rows].tolist(),
        # where each prediction is: the measured point (the frame's origin) in the device frame
        "location": [
            (p if p is not None else (result.device_M_base * fk.oMplatform).translation).tolist()
            for p, fk in zip(points, fks, strict=True)
        ],
    }


def run_record(
    clm: ClosedLoopModel,
    result: CalibrationResult,
    meas: Measurements,
    *,
    accuracy: AccuracyPrediction | None = None,
    selection: ModelSelection | None = None,
    max_rows: int = 10_000,
) -> dict[str, object]:
    """The blocks of a CMC run the HTML report reads (:func:`prru_pin.html_report.report_html`),
    merged at the top level of the ``calibrate --report`` JSON beside :meth:`CalibrationReport.
    to_dict`.

    Blocks: ``robot`` (mechanism, closures with their types, measured frame, actuators);
    ``data`` (per row the actuators and the readings, their columns and units, the point each
    reading puts in the device frame for the coverage plot); ``per_pose`` (errors ``before``: the
    nominal model with its own device frame and measured frame's placement fitted, as
    ``validate --baseline`` does; ``after``: the calibrated model; position [m] and orientation
    [rad] per row, per marker for a marker set); ``correlation`` (of the unknowns, from the
    fit's covariance, the largest listed); ``iso9283`` (AP per commanded pose, RP where rows
    repeat one, with the mapping to calibration terms and the standard's definitions);
    ``identifiability`` (analytic and numeric counts, each removed direction with its step, the
    weak directions held by the prior); ``accuracy_map`` (when ``accuracy`` is given; else
    None).

    Beyond ``max_rows`` rows the per-row blocks (and the accuracy map) hold a subsample drawn
    with :data:`SUBSAMPLE_SEED`, and say so (``subsampled``, ``rows_total``); the errors before
    and after, the nominal registration and the ISO figures are then of the subsample.

    Args:
        clm: the nominal model the calibration started from.
        result: the CMC calibration (:func:`.calibrate`, or :func:`.select_model`'s result).
        meas: its training data.
        accuracy: the predicted accuracy over a workspace sample, or None.
        selection: the model-size choice ``result`` comes from, or None (the level was given).
        max_rows: the most rows a per-row block holds (>= 1).

    Raises:
        InvalidValueError: ``max_rows`` < 1.
        ConvergenceError: a forward-kinematics solve of a row failed (the fit solved them all).
    """
    if isinstance(max_rows, bool) or not isinstance(max_rows, int) or max_rows < 1:
        raise InvalidValueError("max_rows", max_rows, "an integer >= 1")
    em = result.unknowns.em
    kind = em.measure(result.params)  # unknown marker points: the identified ones
    rows = _kept_rows(meas.n, max_rows)
    sub = meas if len(rows) == meas.n else meas.subset(rows)
    note = _rows_note(rows, meas.n)
    after = pose_errors(result.model, _with_kind(sub, kind), result.device_M_base)
    before, before_dMb = validate(clm, _with_kind(sub, em.kind), register_measured_frame=True)
    predicted = [
        result.device_M_base * fk.oMplatform
        for fk in solve_forward_kinematics_batch(result.model, sub.actuators)
    ]
    measured = [kind.measured_point(v) for v in sub.values]
    located = [
        m if m is not None else (P.translation if (p := kind.point(P)) is None else p)
        for m, P in zip(measured, predicted, strict=True)
    ]
    return {
        "robot": _robot(clm, result, kind),
        "data": {
            **note,
            "source": meas.source,
            "measure": kind.name,
            "columns": list(kind.columns),
            "units": [_column_unit(c) for c in kind.columns],
            "actuated_joints": list(clm.actuated_joints),
            "actuator_units": [
                "rad" if clm.joint_kind(j) == "revolute" else "m" for j in clm.actuated_joints
            ],
            "held_joints": dict(meas.held),
            "actuators": sub.actuators.tolist(),
            "values": sub.values.tolist(),
            "locations": np.asarray(located, dtype=float).tolist(),
            "locations_are": "the measured point in the device frame [m]"
            if all(m is not None for m in measured)
            else "the calibrated model's predicted point in the device frame [m]",
        },
        "per_pose": {
            **note,
            "before": _errors_block(
                before,
                "nominal model, device frame and measured frame's placement fitted to these rows "
                "(calibrate --level registration)",
                before_dMb,
            ),
            "after": _errors_block(after, "calibrated model", result.device_M_base),
        },
        "correlation": _correlation(result),
        "iso9283": _iso9283(sub.actuators, predicted, sub.values, kind, rows),
        "identifiability": _identifiability(result, selection),
        "accuracy_map": None if accuracy is None else _accuracy_map(result, accuracy, max_rows),
    }


__all__ = [
    "ISO9283_DEFINITIONS",
    "ISO9283_MAPPING",
    "SUBSAMPLE_SEED",
    "TOP_CORRELATIONS",
    "check_html_supported",
    "run_record",
]
