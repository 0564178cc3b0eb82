"""Fleet calibration: many robots of one design, each its own CMC calibration, on a backend.

Each robot is calibrated as ``prru-pin calibrate`` does (:func:`calibrate_robot`); the robots run
on a backend of :func:`prru_pin.studies.parallel_map` (:func:`calibrate_fleet`), the model sent
as its text (:class:`prru_pin.studies.ModelSource`); ``fleet.csv`` has one row per robot.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .. import calibration as cal
from ..exceptions import InvalidValueError, PrruError
from ..formats.urdf import urdf_string
from ..kinematics import sample_workspace
from ..measures import Measurements
from ._backends import parallel_map
from ._summaries import csv_text
from ._trials import ModelSource, Row, default_source

#: Workspace poses of the predicted accuracy in a fleet report (``calibrate``'s default).
ACCURACY_POSES = 50
#: Columns of ``fleet.csv`` (training mean position error [m]).
FLEET_COLUMNS = (
    "robot",
    "file",
    "rows",
    "kind",
    "unknowns",
    "training_mean_position",
    "converged",
    "warnings",
)


def calibrate_robot(source: ModelSource, name: str, meas: Measurements) -> dict[str, Any]:
    """CMC calibration of one robot with the default options (as ``prru-pin calibrate``).

    Args:
        source: the nominal model.
        name: the robot's name (its file's stem).
        meas: its measurements.

    Returns:
        ``report`` (the ``calibrate --report`` schema, predicted accuracy over
        :data:`ACCURACY_POSES` poses, without ``urdf_out``, ``robot_load`` and
        ``provenance``, which the caller knows), ``urdf`` (the calibrated URDF
        text), ``warnings`` (lines) and ``row`` (:data:`FLEET_COLUMNS`, error in m).

    Raises:
        PrruError: the calibration failed (the robot named).
    """
    clm = source.load()
    try:
        result = cal.calibrate(clm, meas)
        accuracy = cal.predict_accuracy(
            result, sample_workspace(clm, ACCURACY_POSES, seed=0).actuators
        )
    except PrruError as exc:
        raise PrruError(f"{name} ({meas.source}): {exc}") from exc
    report = cal.cmc_report(result, meas, accuracy)
    warnings = [str(w) for w in report.details.get("warnings", [])]  # type: ignore[attr-defined]
    row = {
        "robot": name,
        "file": meas.source,
        "rows": meas.n,
        "kind": meas.kind.name,
        "unknowns": len(report.parameters),
        "training_mean_position": float(report.training_errors.mean_position),
        "converged": int(report.fit.converged),
        "warnings": len(warnings),
    }
    # the report's calibrated model, as calibrate writes it
    from ..formats.export import model_record

    report_dict = {
        **report.to_dict(),
        **cal.run_record(clm, result, meas, accuracy=accuracy),
        "calibrated_model": model_record(result.model),
    }
    return {
        "report": report_dict,
        "urdf": urdf_string(result.model),
        "warnings": warnings,
        "row": row,
    }


def calibrate_fleet(
    robots: Sequence[tuple[str, Measurements]],
    *,
    source: ModelSource | None = None,
    backend: str = "local",
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Calibrate many robots (:func:`calibrate_robot`) on a backend (:func:`parallel_map`).

    Args:
        robots: (name, measurements) per robot.
        source: the nominal model (None: the shipped 3-PRRU).
        backend, workers, scheduler, progress: see :func:`parallel_map`.

    Returns:
        One :func:`calibrate_robot` result per robot, in the order given.

    Raises:
        InvalidValueError: repeated names, or a backend problem.
        PrruError: a calibration failed (the first robot in order that failed).
    """
    names = [n for n, _ in robots]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise InvalidValueError("robot names", twice, "one file per robot name (file stem)")
    src = default_source(source)
    return parallel_map(
        calibrate_robot,
        [(src, n, m) for n, m in robots],
        backend=backend,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        desc="robots",
    )


def fleet_csv(rows: Sequence[Row]) -> str:
    """``fleet.csv``: the :data:`FLEET_COLUMNS` of each robot (floats with ``repr``)."""
    return csv_text(rows, FLEET_COLUMNS)


__all__ = ["ACCURACY_POSES", "FLEET_COLUMNS", "calibrate_fleet", "calibrate_robot", "fleet_csv"]
