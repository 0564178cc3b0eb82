"""The calibration commands: ``calibrate`` (its checks before the fit, the refusal of a fit that
cannot be right, its all-or-nothing outputs) and ``demo``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .. import calibration as cal
from .. import studies
from .._json import to_json
from ..calibration.conventional import build_conventional_model
from ..exceptions import InvalidValueError
from ..formats.urdf import urdf_string
from ..kinematics import (
    sample_workspace,
)
from ..measures import (
    Measurements,
)
from ..model import ClosedLoopModel
from ..outputs import check_output_folder, check_outputs, write_outputs
from ._export import export_all, export_line, load_record, remove_exports
from ._inputs import check_reflector, load_robot, model_inputs, read_file, reflector_arg
from ._render import calibration_text, emit, magnitude


def _fit(args, clm: ClosedLoopModel, meas: Measurements):
    """The calibration of ``--model`` and its report (with the predicted accuracy of a CMC
    fit); returns (result, report, accuracy or None, model selection or None)."""
    if args.model != "cmc":
        result = cal.calibrate_conventional(clm, meas)
        return result, cal.conventional_report(result, meas), None, None
    prior = (
        None
        if args.no_prior
        else cal.Prior(
            args.prior_position,
            args.prior_orientation,
            args.prior_reflector,
            args.prior_frame_orientation,
        )
    )
    options = dict(
        reflector=reflector_arg(args),
        noise_position=args.noise_position,
        noise_orientation=args.noise_orientation,
        solver=args.solver,
        loss=args.loss,
        prior=prior,
        marker_noise=args.marker_noise,
        admissible=args.admissible,
    )
    selection = None
    if args.level is None:  # the model size from the data
        selection = cal.select_model(clm, meas, max_poses=args.selection_poses, **options)
        cmc = selection.result
    else:
        cmc = cal.calibrate(clm, meas, level=args.level, **options)
    accuracy = None
    if args.accuracy_poses:
        accuracy = cal.predict_accuracy(cmc, _accuracy_actuators(args, clm, meas))
    return cmc, cal.cmc_report(cmc, meas, accuracy, selection), accuracy, selection


def _accuracy_actuators(args, clm: ClosedLoopModel, meas: Measurements) -> np.ndarray:
    """(N, n_act) [m or rad] where the accuracy is predicted: ``--accuracy-poses`` of the measured
    rows, evenly spread (all of them when fewer: the region the data cover, where a prediction
    can be checked), or poses drawn from the whole actuator range (``--accuracy-region
    workspace``: beyond the measured region on a real arm, and larger)."""
    if args.accuracy_region == "workspace":
        return sample_workspace(clm, args.accuracy_poses, seed=0).actuators
    rows = np.unique(np.linspace(0, meas.n - 1, min(args.accuracy_poses, meas.n)).round())
    return meas.actuators[rows.astype(int)]


def _accuracy_png(accuracy) -> bytes:
    """The predicted-accuracy plot as PNG bytes (written with the run's other outputs)."""
    with tempfile.TemporaryDirectory(prefix="prru-pin-") as folder:
        path = Path(folder) / "accuracy.png"
        accuracy.plot(path)
        return path.read_bytes()


def _check_conventional(args, clm: ClosedLoopModel) -> None:
    """Refuse ``--model conventional`` before the file is read: on a robot without the 3-PRRU's
    limbs (the model says why), or with options of the CMC fit it does not use."""
    unused = [
        flag
        for flag, value in (
            ("--level", args.level),
            ("--noise-position", args.noise_position),
            ("--noise-orientation", args.noise_orientation),
            ("--solver", args.solver),
            ("--loss", None if args.loss == "linear" else args.loss),
            ("--no-prior", args.no_prior or None),
        )
        if value is not None
    ]
    if unused:
        raise InvalidValueError(
            ", ".join(unused), "given with --model conventional", "options of --model cmc only"
        )
    try:
        build_conventional_model(clm)
    except InvalidValueError as exc:
        if exc.name != "limb topology":
            raise
        raise InvalidValueError(
            "--model",
            "conventional",
            f"a robot with the 3-PRRU's limbs; {clm.source} has none (actuated joint "
            f"{exc.value!r} starts no P-R-R-R-R limb from the base): {exc.valid}",
        ) from None


#: Exit status of ``calibrate`` when the fit cannot be right (:func:`implausible_fit`): nothing
#: is written unless ``--force-write``.
EXIT_IMPLAUSIBLE_FIT = 4


#: Largest reduced chi-square at a given noise: 1e4 is residuals 100 times the noise given, two
#: orders of magnitude (a noise 10 times too small gives 100 and only a warning; a file in the
#: wrong units gives 1e6 and more).
MAX_REDUCED_CHI_SQUARE = 1e4


#: Largest noise std estimated from the residuals that a measurement can have [m, rad]: 10 mm
#: and 50 mrad (2.9 deg) are several times the worst instrument a calibration uses (motion
#: capture: about 1 mm and 10 mrad); beyond them the residuals are a model or unit error.
MAX_NOISE_ESTIMATE = {"m": 0.01, "rad": 0.05}


#: Smallest travel of the most moving actuator, as a fraction of its range, of a fit that is
#: written: below it the actuators were read in the wrong units (metres read as millimetres).
MIN_TRAVEL = 0.01


def implausible_fit(details: dict) -> str | None:
    """Why the fit of a report's ``details`` cannot be right (None: nothing found): a reduced
    chi-square beyond :data:`MAX_REDUCED_CHI_SQUARE` at a given noise, or a noise estimate
    beyond :data:`MAX_NOISE_ESTIMATE`."""
    chi2 = details.get("noise_check", {}).get("reduced_chi_square")
    given = {u: v for u, v in details.get("noise_given", {}).items() if v is not None}
    if given and chi2 is not None and chi2 > MAX_REDUCED_CHI_SQUARE:
        noise = ", ".join(magnitude(v, u) for u, v in given.items())
        return (
            f"reduced chi-square {chi2:.3g} at the given noise ({noise}), beyond "
            f"{MAX_REDUCED_CHI_SQUARE:g} (residuals 100 times the noise): a wrong file, units or "
            "noise"
        )
    for unit, estimate in details.get("noise_estimate", {}).items():
        bound = MAX_NOISE_ESTIMATE.get(unit)
        if unit not in given and bound is not None and estimate > bound:
            return (
                f"the residuals' noise std is {magnitude(estimate, unit)}, beyond "
                f"{magnitude(bound, unit)} (no measurement is that poor): a wrong file, model "
                "or units (--units, --angles)"
            )
    return None


def units_check(clm: ClosedLoopModel, meas: Measurements) -> str | None:
    """Why the file's units look wrong before any fit (None: nothing found): its actuators
    moved less than :data:`MIN_TRAVEL` of their ranges (metres read as millimetres). One row
    has no travel: the fit's own row count check judges it."""
    if meas.n < 2:
        return None
    span = np.diff(clm.actuator_limits, axis=1)[:, 0]
    held = {name for name, _ in meas.held}
    free = [
        k
        for k, name in enumerate(clm.actuated_joints)
        if name not in held and np.isfinite(span[k]) and span[k] > 0
    ]
    travel = max((np.ptp(meas.actuators[:, k]) / span[k] for k in free), default=1.0)
    if travel < MIN_TRAVEL:
        return (
            f"the actuators moved at most {travel:.2%} of their ranges (below {MIN_TRAVEL:.0%}): "
            "the poses see too little of the robot, or the file is read in the wrong units"
        )
    return None


#: Memory a calibration needs beyond what its rows take [bytes]: the imported libraries, the
#: compiled solver and the fit's factors (460 MB measured at 10,000 pose rows, which the rows
#: take little of: ``scripts/memory_rows.py``).
FIT_MEMORY_BASE = 600e6


#: Memory a calibration needs per measured value [bytes] beyond the base: 1,000,000 pose rows
#: (6e6 values) peaked at 1,241 MB, about 125 bytes a value over the 494 MB of 100,000 rows;
#: twice that, since a marker set or a robust loss keeps more per row.
FIT_MEMORY_PER_VALUE = 250.0


def available_memory() -> float | None:
    """The memory this process can take now [bytes]: MemAvailable of /proc/meminfo, bounded by
    the address-space limit (``ulimit -v``); None where neither is known."""
    import resource

    bounds = []
    try:
        with open("/proc/meminfo", encoding="ascii") as stream:
            for line in stream:
                if line.startswith("MemAvailable:"):
                    bounds.append(float(line.split()[1]) * 1024)
    except OSError:
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        bounds.append(float(soft))
    return min(bounds, default=None)


def _check_memory(meas: Measurements) -> None:
    """Refuse, before the fit, a file whose fit needs more memory than the machine gives: the
    estimate is :data:`FIT_MEMORY_BASE` plus :data:`FIT_MEMORY_PER_VALUE` per measured value."""
    needed = FIT_MEMORY_BASE + FIT_MEMORY_PER_VALUE * meas.values.size
    available = available_memory()
    if available is not None and needed > available:
        raise InvalidValueError(
            "measurement file",
            f"{meas.source} ({meas.n} rows)",
            f"a file whose fit fits in the memory this machine gives now: it needs about "
            f"{needed / 1e9:.2g} GB ({FIT_MEMORY_BASE / 1e6:.0f} MB and "
            f"{FIT_MEMORY_PER_VALUE:.0f} bytes per measured value), {available / 1e9:.2g} GB is "
            "available; fewer rows, or a machine with more memory",
        )


def refused(reason: str, outputs: Sequence[str]) -> int:
    """The one line of a fit that cannot be right, and its exit status."""
    print(
        f"prru-pin: error: the fit cannot be right: {reason}; nothing written (--force-write "
        f"writes {', '.join(str(p) for p in outputs)} anyway)",
        file=sys.stderr,
    )
    return EXIT_IMPLAUSIBLE_FIT


def _check_calibrate_outputs(args, clm: ClosedLoopModel) -> list[str]:
    """Refuse, before the file is read, outputs that cannot be written and options whose
    dependencies are missing; returns every output path."""
    exports = [path for _, path in args.export]
    outputs = [args.out] + [p for p in (args.report, args.accuracy_plot, args.html) if p]
    check_outputs(outputs + exports, force=args.force, inputs=_calibrate_inputs(args, clm))
    if args.accuracy_plot and (args.model != "cmc" or not args.accuracy_poses):
        raise InvalidValueError(
            "--accuracy-plot", args.accuracy_plot, "a CMC fit with --accuracy-poses >= 1"
        )
    if args.accuracy_plot:
        try:
            studies.check_plotting()  # before the fit, not after it
        except InvalidValueError as exc:
            raise InvalidValueError("--accuracy-plot", args.accuracy_plot, exc.valid) from None
    if args.html:
        from ..calibration.report import check_html_supported
        from ..html_report import check_html_dependencies

        check_html_supported(args.model)
        check_html_dependencies()
    if args.model == "conventional":
        _check_conventional(args, clm)
        if args.export:
            raise InvalidValueError("--export", args.export[0][0], "a CMC fit (--model cmc)")
    return outputs + exports


def _calibrate_inputs(args, clm: ClosedLoopModel) -> list[str | None]:
    return [args.file, *model_inputs(args, clm), args.mjcf, args.loops]


def _run_payload(args, clm, meas, fitted) -> dict:
    """The calibrate report JSON: the fit's report, what the HTML report reads, the calibrated
    model's placements and how to load its robot again (``prru-pin export``), provenance."""
    from ..calibration.report import run_record
    from ..formats.export import model_record

    result, report, accuracy, selection = fitted
    payload = {**report.to_dict(), "urdf_out": str(args.out)}
    if clm.held_joints or clm.notes:  # what the model took out of the published file
        payload["details"] = {
            **payload["details"],
            "model_held_joints": [
                {"joint": n, "value": v, "reason": r} for n, v, r in clm.held_joints
            ],
            "model_notes": list(clm.notes),
        }
    if args.model == "cmc":
        payload["calibrated_model"] = model_record(result.model)
        if args.report or args.html or args.json:  # the HTML report's blocks: for a reader only
            payload.update(run_record(clm, result, meas, accuracy=accuracy, selection=selection))
    payload.update(load_record(args, clm, args.file))
    return payload


def cmd_calibrate(args: argparse.Namespace) -> int:
    """``prru-pin calibrate`` with its parsed options (``prru-pin calibrate --help``).

    Returns:
        The exit code.
    """
    clm = load_robot(args)
    outputs = _check_calibrate_outputs(args, clm)  # refuse at once, before the work
    inputs = _calibrate_inputs(args, clm)
    meas = read_file(args.file, clm, args)
    check_reflector(args, meas.kind)
    _check_memory(meas)
    implausible = units_check(clm, meas)
    if implausible:
        implausible += f" (--units {args.units}, --angles {args.angles})"
    if implausible and not args.force_write:  # found before the fit: the fit is not run
        return refused(implausible, outputs)
    fitted = _fit(args, clm, meas)
    result, report, accuracy, _ = fitted
    implausible = implausible or implausible_fit(report.details)
    if implausible and not args.force_write:
        return refused(implausible, outputs)
    payload = _run_payload(args, clm, meas, fitted)
    checks = export_all(args, clm, result.model)  # each reloaded and compared before the rest
    if checks:
        payload["exports"] = [c.to_dict() for c in checks]
    texts: dict[str | os.PathLike[str], str | bytes] = {args.out: urdf_string(result.model)}
    if args.report:
        texts[args.report] = to_json(payload) + "\n"
    if args.accuracy_plot:
        texts[args.accuracy_plot] = _accuracy_png(accuracy)
    if args.html:
        from ..html_report import report_html

        texts[args.html] = report_html(payload)
    try:
        write_outputs(texts, force=args.force, inputs=inputs)
    except BaseException:
        remove_exports(checks)  # all or nothing: the exports go with the other outputs
        raise
    for line in report.details.get("warnings", []):
        print(f"prru-pin: warning: {line}", file=sys.stderr)
    if implausible:
        print(f"prru-pin: warning: the fit cannot be right: {implausible}", file=sys.stderr)
    written = ", ".join(str(p) for p in outputs)
    lines = [*calibration_text(args, meas, report, accuracy), *map(export_line, checks)]
    emit(args, payload, "\n".join([*lines, f"  wrote {written}"]))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """``prru-pin demo`` with its parsed options (``prru-pin demo --help``).

    Returns:
        The exit code.
    """
    from ..demo import run_demo

    ignored = [
        flag
        for flag, value in (
            ("--params", args.params),
            ("--measured-frame", args.measured_frame),
            ("--robot", args.robot),
            ("--closure", args.closure),
            ("--mjcf", args.mjcf),
            ("--loops", args.loops),
            ("--actuated", args.actuated),
            ("--lock", args.lock),
            ("--root", args.root),
            ("--limit", args.limit),
            ("--start", args.start),
            ("--repair-geometry", args.repair_geometry),
        )
        if value
    ]
    if ignored:  # the demo is the 3-PRRU's (or a --urdf with the same declarations)
        raise InvalidValueError(", ".join(ignored), "given to demo", "only --urdf")
    check_output_folder(args.out)
    studies.check_plotting()  # the demo draws plots: before its work, not after it
    payload, text = run_demo(
        out=Path(args.out),
        urdf=args.urdf,
        seed=args.seed,
        trials=args.trials,
        force=args.force,
        progress=not args.json,
    )
    emit(args, payload, text)
    return 0
