"""Command-line interface ``prru-pin``.

Every subcommand takes ``--urdf PATH`` (URDF, xacro or SDF; default: the shipped 3-PRRU) or
``--robot NAME`` (the mechanism library), and most take ``--json`` for
machine-readable output. Errors of the package, bad arguments included, end the program with exit
code 2 and one line on stderr (``prru-pin: error: ...``), never a traceback; Ctrl-C ends it with
exit code 130 and ``prru-pin: interrupted``.

Inputs that can never hurt: every numeric argument is checked when it is parsed (finite, in its
range); every file a command reads must be a regular file; the outputs of a command are written
all or nothing through :func:`prru_pin.outputs.write_outputs`, which never replaces an input, a
folder or a device, and never writes one path twice.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import re
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from . import calibration as cal
from . import studies
from ._json import to_json
from .calibration.conventional import build_conventional_model
from .conventions import POSE_COMPONENTS
from .error_model import ADMISSIBLE_MODES, build_error_model
from .exceptions import InvalidValueError, OutputExistsError, PrruError, PrruWarning
from .identifiability import (
    Cause,
    IdentifiabilityTable,
    explain_disagreement,
    identifiability_table,
    minimal_parameters,
    rank_study,
)
from .io import ORIENTATIONS, PLAUSIBLE_RANGE, measurements_csv, read_measurements, urdf_string
from .kinematics import (
    closure_residual,
    conditioning,
    default_task,
    measured_pose,
    sample_workspace,
    solve_forward_kinematics,
    solve_inverse_kinematics,
)
from .loading import load_model
from .measures import (
    NOISE_ORIENTATION,
    NOISE_POSITION,
    MeasurementKind,
    Measurements,
    measurement_kind,
    measurement_kinds,
)
from .model import ClosedLoopModel, locate_urdf, nominal_measured_link
from .outputs import check_input_files, check_output_folder, check_outputs, write_outputs
from .reflectors import ReflectorsMeasurement

#: Largest noise and error standard deviations accepted [m, rad]: a larger one is no measurement
#: noise nor manufacturing error (and an angle above pi wraps around).
MAX_STD_LENGTH = 1.0
MAX_STD_ANGLE = math.pi
#: Largest coordinate accepted [m] in a reflector point and a device frame (``--device``): the
#: plausible range of a measured length in ``read_measurements``; larger values are unit or
#: typing errors, and values near 1e308 overflow the solvers (their squares are inf).
MAX_COORDINATE = PLAUSIBLE_RANGE
#: Largest ``--poses`` and ``--trials``: guards against a typo that would run for days.
MAX_POSES = 100_000
MAX_TRIALS = 10_000


def _emit(args, payload: dict, text: str) -> None:
    print(to_json(payload) if args.json else text)


def _load(args) -> ClosedLoopModel:
    check_input_files(
        {"--urdf": args.urdf, "--params": args.params, "--mjcf": args.mjcf, "--loops": args.loops}
    )
    if args.robot is not None:
        inputs = (
            ("--urdf", args.urdf),
            ("--params", args.params),
            ("--mjcf", args.mjcf),
            ("--loops", args.loops),
        )
        given = [f for f, v in inputs if v]
        if given:
            raise InvalidValueError(" and ".join(given), "given with --robot", "one or the other")
        shaping = [
            f for f, v in (("--limit", _cli_limits(args)), ("--start", _cli_start(args))) if v
        ]
        if shaping:
            raise InvalidValueError(" and ".join(shaping), "given with --robot", "a --urdf")
        from .library import load_mechanism  # only --robot needs the library

        return _repaired(args, load_mechanism(args.robot))
    xacro_args = None
    urdf, mjcf = args.urdf, args.mjcf
    if urdf is None and mjcf is not None and args.params is None:  # a MuJoCo model on its own
        urdf, mjcf = mjcf, None
    if args.params is not None:
        urdf = args.urdf or locate_urdf("prru.urdf.xacro")
        if not str(urdf).endswith(".xacro"):
            raise InvalidValueError("--params", args.params, "used with a .xacro --urdf (or none)")
        xacro_args = {"params": str(Path(args.params).resolve())}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PrruWarning)
        clm = load_model(
            urdf,
            xacro_args=xacro_args,
            measured_frame=args.measured_frame,
            closures=_closure_types(args.closure),
            mjcf=mjcf,
            actuated=[j for j in (args.actuated or "").split(",") if j],
            locked=args.lock,
            root_link=args.root,
            # the values of joints the model holds; the reader takes those of the joints it keeps
            hold=dict(getattr(args, "hold", [])),
            limits=_cli_limits(args),
            start=_cli_start(args),
            loops=args.loops,
        )
    warned = set()
    for w in caught:
        if issubclass(w.category, PrruWarning):
            warned.add(str(w.message))
            print(f"prru-pin: warning: {w.message}", file=sys.stderr)
        else:  # not the loader's: shown as Python would have
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    for note in clm.notes:
        if f"{clm.source}: {note}" not in warned:  # a warning already said it
            print(f"prru-pin: note: {note}", file=sys.stderr)
    return _repaired(args, clm)


def _repaired(args, clm: ClosedLoopModel) -> ClosedLoopModel:
    """The model, its geometry repaired when ``--repair-geometry`` is given (the table as notes)."""
    if not getattr(args, "repair_geometry", False):
        return clm
    from .repair import repair_geometry  # only --repair-geometry needs it

    fix = repair_geometry(clm)
    for line in fix.notes():
        print(f"prru-pin: note: {line}", file=sys.stderr)
    return fix.model


def _cli_limits(args) -> dict[str, tuple[float, float]]:
    """``--limit JOINT=LO,HI`` (repeatable) as a mapping; each joint once."""
    pairs = getattr(args, "limit", [])
    limits = dict(pairs)
    if len(limits) != len(pairs):
        names = [n for n, _ in pairs]
        twice = sorted({n for n in names if names.count(n) > 1})
        raise InvalidValueError("--limit", twice, "each joint limited once")
    return limits


def _cli_start(args) -> dict[str, float]:
    """``--start JOINT=VALUE,...`` (repeatable) as a mapping; each joint once."""
    pairs = [pair for group in getattr(args, "start", []) for pair in group]
    start = dict(pairs)
    if len(start) != len(pairs):
        names = [n for n, _ in pairs]
        twice = sorted({n for n in names if names.count(n) > 1})
        raise InvalidValueError("--start", twice, "each joint started once")
    return start


def _closure_types(values: list[str]) -> dict[str, str] | None:
    """``--closure NAME=TYPE`` (repeatable) as a mapping; None when not given."""
    types: dict[str, str] = {}
    for value in values:
        name, sep, kind = value.partition("=")
        if not (sep and name and kind):
            raise InvalidValueError("--closure", value, "NAME=TYPE, e.g. knee=3d")
        if name in types:
            raise InvalidValueError("--closure", value, f"one type per closure ({name!r} twice)")
        types[name] = kind
    return types or None


def _model_inputs(args, clm: ClosedLoopModel) -> list[str | None]:
    """The files a model was read from (no output may replace them)."""
    source = clm.source if Path(clm.source).is_file() else None
    return [args.urdf, args.params, source]


def _read(path: str, clm: ClosedLoopModel, args=None) -> Measurements:
    """``read_measurements`` of a regular file (a FIFO would block the reader for ever), with the
    command's ``--units``, ``--angles``, ``--orientation`` and ``--hold``; the reader's notes and
    warnings go to stderr, one line each (``prru-pin: note: ...``, ``prru-pin: warning: ...``).

    ``read_measurements`` refuses coordinates beyond a plausible range (values such as 1e308
    overflow the registration's least squares); any numerical failure left ends in one line too
    (``main`` catches ``ValueError``).
    """
    check_input_files({"measurement file": path})
    options: dict[str, Any] = {}
    if args is not None:
        hold = dict(args.hold)
        if len(hold) != len(args.hold):
            names = [n for n, _ in args.hold]
            twice = sorted({n for n in names if names.count(n) > 1})
            raise InvalidValueError("--hold", twice, "each joint held once")
        options = {"units": args.units, "hold": hold or None, "angles": args.angles}
        options["orientation"] = args.orientation
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PrruWarning)
        meas = read_measurements(path, clm, **options)
    warned = set()
    for w in caught:
        if issubclass(w.category, PrruWarning):
            warned.add(str(w.message))
        else:  # not the reader's: shown as Python would have
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    for note in meas.notes:
        line = f"{meas.source}: {note}"
        print(f"prru-pin: {'warning' if line in warned else 'note'}: {line}", file=sys.stderr)
    return meas


def _table(rows: Sequence[Sequence[object]], header: Sequence[str]) -> str:
    cells = [[str(c) for c in header]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


# ------------------------------------------------------------------------------------- info
def cmd_info(args) -> int:
    clm = _load(args)
    lim = clm.actuator_limits
    home = clm.q_home
    cond = conditioning(clm, home)
    payload = {
        "urdf": clm.source,
        "nq": clm.nq,
        "actuated_joints": list(clm.actuated_joints),
        "passive_joints": list(clm.passive_joints),
        "closures": [
            {"name": c.name, "type": c.type, "frame_a": c.frame_a, "frame_b": c.frame_b}
            for c in clm.closures
        ],
        "measured_frame": clm.measured_frame,
        "home": {
            "actuators": home[clm.actuated_idx].tolist(),
            "q": home.tolist(),
            # the home is assembled (load checks it): its pose needs no solve, and a file's home
            # may lie outside the actuator limits (Cassie's foot), which a solve would refuse
            "platform": cal.pose_payload(measured_pose(clm, home)),
            "closure_condition_number": cond.closure_condition,
        },
        "actuator_limits": {n: lim[k].tolist() for k, n in enumerate(clm.actuated_joints)},
    }
    joints = list(clm.model.names)[1:]
    rows = [
        (
            n,
            clm.joint_kind(n),
            "actuated" if n in clm.actuated_joints else "passive",
            f"{home[k]:+.6f}",
        )
        for k, n in enumerate(joints)
    ]
    text = "\n".join(
        [
            f"urdf: {clm.source}",
            f"nq: {clm.nq}   measured frame: {clm.measured_frame}",
            _table(rows, ("joint", "kind", "role", "home")),
            "closures: "
            + (
                ", ".join(f"{c.name} ({c.type}: {c.frame_a} = {c.frame_b})" for c in clm.closures)
                or "none (a serial chain)"
            ),
            "actuator limits (actuator order): "
            + ", ".join(
                f"{n} [{lo:+.3f}, {hi:+.3f}] {_unit(clm, n)}"
                for n, (lo, hi) in zip(clm.actuated_joints, lim, strict=True)
            ),
            *(
                [f"closure condition number at home: {cond.closure_condition:.2f}"]
                if clm.closures
                else []
            ),
        ]
    )
    _emit(args, payload, text)
    return 0


# ------------------------------------------------------------------------------------- fk / ik
def _unit(clm: ClosedLoopModel, joint: str) -> str:
    """The unit of a joint's coordinate: m (prismatic) or rad (revolute)."""
    return "m" if clm.joint_kind(joint) == "prismatic" else "rad"


def cmd_fk(args) -> int:
    clm = _load(args)
    fk = solve_forward_kinematics(clm, np.array(args.actuators))
    res = float(np.max(np.abs(closure_residual(clm, fk.q)), initial=0.0))  # 0: no closure
    cond = conditioning(clm, fk.q)
    payload = {
        "actuators": list(args.actuators),
        "platform": cal.pose_payload(fk.oMplatform),
        "q": fk.q.tolist(),
        "joint_names": list(clm.model.names)[1:],
        "closure_residual": res,
        "iterations": fk.iterations,
        "closure_condition_number": cond.closure_condition,
    }
    p = fk.oMplatform.translation
    rv = pin.log3(fk.oMplatform.rotation)
    text = "\n".join(
        [
            "platform pose in base:",
            f"  position [m]          {p[0]:+.9f} {p[1]:+.9f} {p[2]:+.9f}",
            f"  rotation vector [rad] {rv[0]:+.9f} {rv[1]:+.9f} {rv[2]:+.9f}",
            f"closure residual {res:.2e} after {fk.iterations} Newton iterations; "
            f"closure condition number {cond.closure_condition:.1f}",
            _table(
                [(n, f"{v:+.9f}") for n, v in zip(list(clm.model.names)[1:], fk.q, strict=True)],
                ("joint", "q [m or rad]"),
            ),
        ]
    )
    _emit(args, payload, text)
    return 0


def cmd_ik(args) -> int:
    clm = _load(args)
    task = default_task(clm) if args.task is None else args.task
    target = np.array(args.target)
    if len(task) != len(clm.actuated_joints) or len(target) != len(task):
        raise InvalidValueError(
            "--task / target",
            f"task {','.join(task)}, {len(target)} values",
            f"{len(clm.actuated_joints)} task components (one per actuator: "
            f"{', '.join(clm.actuated_joints)}; fewer leave the pose under-determined) and as "
            "many target values",
        )
    ik = solve_inverse_kinematics(clm, target, task=task)
    payload = {
        "task": list(task),
        "target": target.tolist(),
        "actuators": ik.actuators.tolist(),
        "platform": cal.pose_payload(ik.oMplatform),
        "q": ik.q.tolist(),
        "residual": ik.residual,
        "iterations": ik.iterations,
    }
    p, rv = ik.oMplatform.translation, pin.log3(ik.oMplatform.rotation)
    text = "\n".join(
        [
            "target "
            + ", ".join(
                f"{c} = {v:+.6f} {'m' if c in ('x', 'y', 'z') else 'rad'}"
                for c, v in zip(task, target, strict=True)
            ),
            _table(
                [
                    (n, f"{v:+.9f}", _unit(clm, n))
                    for n, v in zip(clm.actuated_joints, ik.actuators, strict=True)
                ],
                ("actuator", "position", "unit"),
            ),
            "free (parasitic) motion: "
            + (
                ", ".join(
                    f"{c} = {v:+.3e}"
                    for c, v in zip(POSE_COMPONENTS, np.r_[p, rv], strict=True)
                    if c not in task
                )
                or "none (the task prescribes the whole pose)"
            ),
            f"residual {ik.residual:.2e} after {ik.iterations} iterations",
        ]
    )
    _emit(args, payload, text)
    return 0


# ------------------------------------------------------------------------------------- identifiability
#: Exit status of ``identifiability`` when the analytic count and the numerical rank differ.
EXIT_DISAGREE = 3


def _disagreement(clm, em, study, minimal, poses: int, seed: int) -> dict | None:
    """Why the study disagrees with the derivation: a pose set 3 times larger over the whole
    actuator range decides between the poses and the architecture (None when they agree)."""
    if study.agree:
        return None
    richer = sample_workspace(clm, 3 * poses, seed=seed + 1)
    why = explain_disagreement(em, study, richer.q, minimal)
    if why is None:
        return None
    return {
        "cause": why.cause.value,
        "message": why.message(),
        "richer_rank": why.richer_rank,
        "richer_poses": why.richer_poses,
        "lost_directions": list(why.lost_directions),
    }


def identifiability_payload(
    clm: ClosedLoopModel,
    measure: str | MeasurementKind,
    poses: int,
    seed: int,
    reflector,
    admissible: str = "components",
) -> dict:
    """The identifiability study as plain data (shared by the CLI and the demo); ``admissible``:
    the error model of a redundant closure system (:func:`build_error_model`)."""
    em = build_error_model(clm, measure, reflector=reflector, admissible=admissible)
    measure = em.kind.name
    minimal = minimal_parameters(em)
    ws = sample_workspace(clm, poses, seed=seed)
    st = rank_study(em, ws.q, minimal)
    table = identifiability_table(em, minimal)
    return {
        "urdf": clm.source,
        "measure": measure,
        "poses": poses,
        "parameters_full": st.n_full,
        "error_model_admissible": em.admissible,
        "error_model_coupled": em.n_coupled,
        "identifiable_formula": st.formula,
        "identifiable_analytic": st.n_analytic,
        "identifiable_numeric": st.numeric_rank,
        "singular_value_gap_decades": st.gap_decades,
        "null_space_angle_rad": st.null_space_angle,
        "minimal_rank": st.minimal_rank,
        "lost_directions": list(st.lost_directions),
        "minimal_condition_number": st.minimal_condition,
        "minimal_condition_scaling": "columns of the stacked minimal Jacobian scaled to unit norm",
        "measured_block_size": em.measured_block.size,
        "revolute": st.revolute,
        "prismatic": st.prismatic,
        "singular_values": st.singular_values.tolist(),
        "blocks": table.to_dict(),
        "removed_by_step": {str(k): v for k, v in table.counts().items()},
        "minimal_parameters": list(minimal.names),
        "agree": st.agree,
        "disagreement": _disagreement(clm, em, st, minimal, poses, seed),
    }


def cmd_identifiability(args) -> int:
    clm = _load(args)
    measure: str | MeasurementKind = args.measure
    reflector = _reflector_arg(args)
    if args.unknown_points:
        if args.measure != "reflectors" or reflector is None:
            raise InvalidValueError(
                "--unknown-points",
                f"--measure {args.measure}" + ("" if reflector is not None else ", no --reflector"),
                "--measure reflectors with a guess of each point (--reflector X Y Z, once per "
                "marker)",
            )
        measure, reflector = ReflectorsMeasurement(reflector, points_known=False), None
    payload = identifiability_payload(
        clm, measure, args.poses, args.seed, reflector, args.admissible
    )
    # the same table the payload holds, as text: kept components, then each step's removals
    rows = [
        (
            b["block"],
            b["kind"],
            ", ".join(b["kept"]) or "-",
            *(
                ", ".join(
                    r["component"] if step == 1 else f"{r['component']} ({r['by']})"
                    for r in b["removed"]
                    if r["step"] == step
                )
                or "-"
                for step in (1, 2, 3, 4)
            ),
        )
        for b in payload["blocks"]
    ]
    header = IdentifiabilityTable.HEADER
    sv = payload["singular_values"]
    k = payload["identifiable_numeric"]
    text = "\n".join(
        [
            _table(rows, header),
            "",
            f"measure: {payload['measure']}, {payload['poses']} workspace poses",
            f"parameters (complete model): {payload['parameters_full']}",
            f"identifiable: formula 4r+2p+{payload['measured_block_size']} = {payload['identifiable_formula']} "
            f"(r = {payload['revolute']}, p = {payload['prismatic']}), analytic {payload['identifiable_analytic']}, "
            f"numeric rank {k}",
            f"singular values around the rank: s{k} = {sv[k - 1]:.3e}, s{k + 1} = "
            f"{sv[k] if k < len(sv) else 0.0:.3e} (gap {payload['singular_value_gap_decades']:.2f} decades)",
            f"largest principal angle analytic vs numerical null space: {payload['null_space_angle_rad']:.2e} rad",
            f"minimal model: rank {payload['minimal_rank']} of {len(payload['minimal_parameters'])}, "
            f"condition number {payload['minimal_condition_number']:.3e} (unit-norm columns)",
        ]
    )
    why = payload["disagreement"]
    if why is None:
        text += "\nthe derivation and the numerical rank agree"
    else:
        label = {
            Cause.POSES.value: "unseen by these poses",
            Cause.ARCHITECTURE.value: "lost by the mechanism",
            Cause.UNDER_COUNT.value: "identified, though called unidentifiable",
        }[why["cause"]]
        text += "\n" + "\n".join(f"  {label}: {d}" for d in why["lost_directions"])
        print(f"prru-pin: warning: {why['message']}", file=sys.stderr)
    _emit(args, payload, text)
    return 0 if why is None else EXIT_DISAGREE


# ------------------------------------------------------------------------------------- zoo
def cmd_zoo(args) -> int:
    from .zoo import build_zoo, zoo_text  # lazy: the zoo imports the whole mechanism library

    z = build_zoo(
        tuple(args.robots) if args.robots else None,
        poses=args.poses,
        test_poses=args.test_poses,
        trials=args.trials,
        seed=args.seed,
        thirdparty=args.thirdparty,
        admissible=args.admissible,
    )
    for line in z.warnings:
        print(f"prru-pin: warning: {line}", file=sys.stderr)
    _emit(args, z.to_dict(), zoo_text(z, warnings=False))
    return EXIT_DISAGREE if z.warnings else 0


# ------------------------------------------------------------------------------------- simulate
def cmd_simulate(args) -> int:
    clm = _load(args)
    measure = "position" if args.position_only else args.measure
    out = Path(args.out)
    truth_path = Path(args.truth) if args.truth else None
    outputs = [args.out] + ([args.truth] if args.truth else [])
    inputs = _model_inputs(args, clm)
    check_outputs(outputs, force=args.force, inputs=inputs)  # refuse at once, before the work
    _check_reflector(args, measurement_kind(measure))
    sim = cal.simulate(
        clm,
        args.poses,
        seed=args.seed,
        measure=measure,
        error_position=args.error_position,
        error_orientation=args.error_orientation,
        noise_position=args.noise_position,
        noise_orientation=args.noise_orientation,
        reflector=args.reflector,
        admissible=args.admissible,
    )
    texts = {args.out: measurements_csv(sim.measurements)}
    if args.truth:
        texts[args.truth] = to_json(cal.TruthReport.of(sim).to_dict()) + "\n"
    write_outputs(texts, force=args.force, inputs=inputs)
    measure = sim.em.kind.name
    s = cal.pose_errors(clm, sim.truth_measurements, sim.device_M_base).summary().to_dict()
    payload = {
        "out": str(out),
        "truth": str(truth_path) if truth_path else None,
        "poses": args.poses,
        "measure": measure,
        "uncalibrated_errors_true_device_frame": s,
    }
    text = (
        f"wrote {args.poses} {measure} measurements to {out}"
        + (f" and the truth to {truth_path}" if truth_path else "")
        + f"\nuncalibrated (nominal model, true device frame): mean position error {s['mean_position'] * 1e3:.3f} mm"
        + (
            f", mean orientation error {s['mean_orientation'] * 1e3:.3f} mrad"
            if np.isfinite(s["mean_orientation"])
            else ""
        )
    )
    _emit(args, payload, text)
    return 0


# ------------------------------------------------------------------------------------- calibrate / validate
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
        reflector=_reflector_arg(args),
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


def _calibration_text(args, meas, report, accuracy) -> list[str]:
    tr, fit = report.training_errors, report.fit
    dev = report.to_dict()["device_frame"]["base_in_device"]
    lines = [
        f"{args.model} calibration from {meas.n} poses ({report.measure}, {args.file})",
        f"  unknowns: {len(report.parameters)}, iterations: {fit.iterations}, "
        f"cost {fit.cost_initial:.4g} -> {fit.cost_final:.4g}, {fit.seconds:.2f} s",
        f"  training errors: mean position {_magnitude(tr.mean_position, 'm')}, max "
        f"{_magnitude(tr.max_position, 'm')}"
        + (
            f"; mean orientation {_magnitude(tr.mean_orientation, 'rad')}"
            if np.isfinite(tr.mean_orientation)
            else ""
        ),
        f"  device frame: base at {np.round(dev['position'], 6).tolist()} m, rpy "
        f"{np.round(dev['rpy'], 6).tolist()} rad in the device frame",
    ]
    details = report.details
    if "noise_estimate" in details:
        lines.append("  noise: " + _noise_text(details))
    if details.get("model_selection"):
        lines.extend(_selection_text(details["model_selection"], meas.n))
    if "weak_directions" in details:
        n_place = len(report.parameters) - sum(
            p.name.startswith("device.") for p in report.parameters
        )
        weak = len(details["weak_directions"])
        check = details["noise_check"]
        held = f" ({weak} weak, held near the prior: see the report)" if weak else ""
        lines.append(
            f"  identified: {n_place - weak} of {n_place} placement directions{held}; reduced "
            f"chi-square {check['reduced_chi_square']:.3g}"
        )
    if accuracy is not None:
        a = accuracy.summary()
        lines.append(
            f"  predicted accuracy over {len(accuracy.position)} {args.accuracy_region} poses: position std "
            f"mean {_magnitude(a.mean_point, 'm')}, max {_magnitude(a.max_point, 'm')}; "
            f"orientation std mean {_magnitude(a.mean_orientation, 'rad')}"
        )
    return lines


def _magnitude(value: float, si: str) -> str:
    """A length [m] or an angle [rad] in um or urad, or in mm or mrad from 1 of them on (a real
    robot's errors)."""
    small, small_scale, large, large_scale = _ERROR_UNITS[si]
    if abs(value) >= 1 / large_scale:
        return f"{value * large_scale:.3f} {large}"
    return f"{value * small_scale:.2f} {small}"


def _noise_text(details: dict) -> str:
    """The noise line: per unit the estimate, and the given value when one was given; for a
    marker set, whether its markers differ and, when each was weighted with its own, their
    stds."""
    parts = []
    for unit, estimate in details["noise_estimate"].items():
        if unit == "markers":
            continue
        given = details["noise_given"].get(unit)
        parts.append(
            f"{_magnitude(estimate, unit)} estimated"
            + ("" if given is None else f" ({_magnitude(given, unit)} given, used)")
        )
    test = details.get("marker_noise_test")
    if test is not None:
        used = details["noise_used"].get("markers")
        parts[0] += " (pooled)" if used else ""
        verdict = f"{'differ' if test['differ'] else 'alike'} (Bartlett p {test['p_value']:.2g})"
        parts.append(
            f"markers {verdict}: "
            + (
                ", ".join(f"{name} {_magnitude(std, 'm')}" for name, std in used.items()) + " used"
                if used
                else "pooled std used"
            )
        )
    rounds = details["noise_rounds"]
    return f"{', '.join(parts)} ({rounds} fit{'s' if rounds > 1 else ''})"


def _selection_text(selection: dict, poses: int) -> list[str]:
    """The model-size table: per level unknowns, training and cross-validated RMS, the choice."""
    values = [
        v
        for r in selection["table"]
        for v in (r["training_rms_position"], r["cv_rms_position"])
        if v is not None and np.isfinite(v)
    ]
    small, small_scale, large, large_scale = _ERROR_UNITS["m"]
    big = max(values, default=0.0) >= 1 / large_scale  # one unit for the column set
    unit, factor, digits = (large, large_scale, 3) if big else (small, small_scale, 2)
    header = (
        "level",
        "unknowns",
        f"train RMS [{unit}]",
        f"CV RMS [{unit}]",
        "CV score",
        "kept",
    )

    def cell(value: float | None) -> str:
        return "-" if value is None or not np.isfinite(value) else f"{value * factor:.{digits}f}"

    rows = [
        (
            r["label"],
            r["unknowns"],
            cell(r["training_rms_position"]),
            cell(r["cv_rms_position"]),
            "-"
            if r["score"] is None or not np.isfinite(r["score"])
            else f"{r['score']:.3g} +- {r['standard_error']:.2g}",
            "yes" if r["chosen"] else "",
        )
        for r in selection["table"]
    ]
    kept = next(r for r in selection["table"] if r["chosen"])
    return [
        f"  model size ({selection['folds']}-fold cross-validation by pose, seed "
        f"{selection['seed']}{_subsample_text(selection, poses)}; position residuals' RMS per "
        "axis): "
        f"kept {selection['label']}: {kept['why']}",
        *("    " + line for line in _table(rows, header).splitlines()),
    ]


def _subsample_text(selection: dict, poses: int) -> str:
    """Where the model size was chosen on fewer poses than the fit (``--selection-poses``)."""
    chosen_on = selection.get("selection_poses")
    if not chosen_on or chosen_on >= poses:
        return ""
    return f", on a seeded subsample of {chosen_on} of {poses} poses, then fitted on all"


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


#: Exit status of ``calibrate`` when the fit cannot be right (:func:`_implausible_fit`): nothing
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


def _implausible_fit(details: dict) -> str | None:
    """Why the fit of a report's ``details`` cannot be right (None: nothing found): a reduced
    chi-square beyond :data:`MAX_REDUCED_CHI_SQUARE` at a given noise, or a noise estimate
    beyond :data:`MAX_NOISE_ESTIMATE`."""
    chi2 = details.get("noise_check", {}).get("reduced_chi_square")
    given = {u: v for u, v in details.get("noise_given", {}).items() if v is not None}
    if given and chi2 is not None and chi2 > MAX_REDUCED_CHI_SQUARE:
        noise = ", ".join(_magnitude(v, u) for u, v in given.items())
        return (
            f"reduced chi-square {chi2:.3g} at the given noise ({noise}), beyond "
            f"{MAX_REDUCED_CHI_SQUARE:g} (residuals 100 times the noise): a wrong file, units or "
            "noise"
        )
    for unit, estimate in details.get("noise_estimate", {}).items():
        bound = MAX_NOISE_ESTIMATE.get(unit)
        if unit not in given and bound is not None and estimate > bound:
            return (
                f"the residuals' noise std is {_magnitude(estimate, unit)}, beyond "
                f"{_magnitude(bound, unit)} (no measurement is that poor): a wrong file, model "
                "or units (--units, --angles)"
            )
    return None


def _units_check(clm: ClosedLoopModel, meas: Measurements) -> str | None:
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


def _available_memory() -> float | None:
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
    available = _available_memory()
    if available is not None and needed > available:
        raise InvalidValueError(
            "measurement file",
            f"{meas.source} ({meas.n} rows)",
            f"a file whose fit fits in the memory this machine gives now: it needs about "
            f"{needed / 1e9:.2g} GB ({FIT_MEMORY_BASE / 1e6:.0f} MB and "
            f"{FIT_MEMORY_PER_VALUE:.0f} bytes per measured value), {available / 1e9:.2g} GB is "
            "available; fewer rows, or a machine with more memory",
        )


def _refused(reason: str, outputs: Sequence[str]) -> int:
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
        from .calibration.report import check_html_supported
        from .html_report import check_html_dependencies

        check_html_supported(args.model)
        check_html_dependencies()
    if args.model == "conventional":
        _check_conventional(args, clm)
        if args.export:
            raise InvalidValueError("--export", args.export[0][0], "a CMC fit (--model cmc)")
    return outputs + exports


def _calibrate_inputs(args, clm: ClosedLoopModel) -> list[str | None]:
    return [args.file, *_model_inputs(args, clm), args.mjcf, args.loops]


def _run_payload(args, clm, meas, fitted) -> dict:
    """The calibrate report JSON: the fit's report, what the HTML report reads, the calibrated
    model's placements and how to load its robot again (``prru-pin export``), provenance."""
    from .calibration.report import run_record
    from .export import model_record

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
    payload.update(_load_record(args, clm, args.file))
    return payload


def _load_record(args, clm: ClosedLoopModel, file: str) -> dict[str, object]:
    """``robot_load`` (how ``prru-pin export`` loads the robot again) and ``provenance`` of a
    calibration of ``file``."""
    from .provenance import provenance

    candidates = {**_robot_files(args), "model source": clm.source}
    robot_files = {k: p for k, p in candidates.items() if Path(p).is_file()}
    done = provenance(sys.argv, {"measurement file": file, **robot_files})
    digests: dict = done["inputs"]  # type: ignore[assignment]  # each file hashed once
    return {
        "robot_load": {
            "argv": _load_argv(args),
            "files": {
                k: {"path": d["path"], "sha256": d["sha256"]}
                for k, d in digests.items()
                if k in robot_files
            },
        },
        "provenance": done,
    }


def _file_record(path: str) -> dict[str, str]:
    """A file's absolute path and sha256 (a report's export replays the load only on the same
    files)."""
    from .provenance import file_digest

    digest = file_digest(path)
    return {"path": str(digest["path"]), "sha256": str(digest["sha256"])}


def cmd_calibrate(args) -> int:
    clm = _load(args)
    outputs = _check_calibrate_outputs(args, clm)  # refuse at once, before the work
    inputs = _calibrate_inputs(args, clm)
    meas = _read(args.file, clm, args)
    _check_reflector(args, meas.kind)
    _check_memory(meas)
    implausible = _units_check(clm, meas)
    if implausible:
        implausible += f" (--units {args.units}, --angles {args.angles})"
    if implausible and not args.force_write:  # found before the fit: the fit is not run
        return _refused(implausible, outputs)
    fitted = _fit(args, clm, meas)
    result, report, accuracy, _ = fitted
    implausible = implausible or _implausible_fit(report.details)
    if implausible and not args.force_write:
        return _refused(implausible, outputs)
    payload = _run_payload(args, clm, meas, fitted)
    checks = _export_all(args, clm, result.model)  # each reloaded and compared before the rest
    if checks:
        payload["exports"] = [c.to_dict() for c in checks]
    texts: dict[str | os.PathLike[str], str | bytes] = {args.out: urdf_string(result.model)}
    if args.report:
        texts[args.report] = to_json(payload) + "\n"
    if args.accuracy_plot:
        texts[args.accuracy_plot] = _accuracy_png(accuracy)
    if args.html:
        from .html_report import report_html

        texts[args.html] = report_html(payload)
    try:
        write_outputs(texts, force=args.force, inputs=inputs)
    except BaseException:
        _remove_exports(checks)  # all or nothing: the exports go with the other outputs
        raise
    for line in report.details.get("warnings", []):
        print(f"prru-pin: warning: {line}", file=sys.stderr)
    if implausible:
        print(f"prru-pin: warning: the fit cannot be right: {implausible}", file=sys.stderr)
    written = ", ".join(str(p) for p in outputs)
    lines = [*_calibration_text(args, meas, report, accuracy), *map(_export_line, checks)]
    _emit(args, payload, "\n".join([*lines, f"  wrote {written}"]))
    return 0


#: Options of the shared parser that say how the robot is loaded, replayed by ``prru-pin
#: export`` from a report (paths made absolute).
_LOAD_PATHS = ("urdf", "params", "mjcf", "loops")
_LOAD_VALUES = ("robot", "measured_frame", "actuated", "root")


def _load_argv(args) -> list[str]:
    """The command-line options that load ``args``'s robot again, paths absolute."""
    argv: list[str] = []
    for name in _LOAD_PATHS:
        if getattr(args, name, None):
            argv += [f"--{name}", str(Path(getattr(args, name)).resolve())]
    for name in _LOAD_VALUES:
        if getattr(args, name, None):
            argv += [f"--{name.replace('_', '-')}", str(getattr(args, name))]
    for value in args.closure:
        argv += ["--closure", value]
    for pattern in args.lock:
        argv += ["--lock", pattern]
    for joint, (lo, hi) in args.limit:
        argv += ["--limit", f"{joint}={lo!r},{hi!r}"]
    for group in args.start:
        argv += ["--start", ",".join(f"{j}={v!r}" for j, v in group)]
    for joint, value in getattr(args, "hold", []):
        argv += ["--hold", f"{joint}={value!r}"]
    if getattr(args, "repair_geometry", False):
        argv.append("--repair-geometry")
    return argv


def _robot_files(args) -> dict[str, str]:
    """The robot's input files by option (absolute paths)."""
    files = {f"--{n}": getattr(args, n, None) for n in _LOAD_PATHS}
    return {flag: str(Path(p).resolve()) for flag, p in files.items() if p}


def _export_all(args, clm: ClosedLoopModel, calibrated: ClosedLoopModel) -> list:
    """``--export KIND=PATH``: each written, reloaded and compared with the calibrated model;
    on a failure the ones written before it are removed."""
    from .export import export_model

    checks: list = []
    try:
        for kind, path in args.export:
            model, nominal, xacro = _export_models(args, clm, calibrated, kind)
            checks.append(
                export_model(model, kind, path, nominal=nominal, force=args.force, xacro_args=xacro)
            )
    except BaseException:
        _remove_exports(checks)
        raise
    return checks


def _export_models(args, nominal: ClosedLoopModel, calibrated: ClosedLoopModel, kind: str):
    """The calibrated and nominal models an export writes and the xacro arguments they were
    loaded with. The xacro overlay of the shipped 3-PRRU loaded from its generated URDF (the
    default robot) is the overlay of its xacro: the calibration is carried over by placement."""
    from .export import apply_record, model_record

    xacro = {"params": str(Path(args.params).resolve())} if args.params else None
    shipped = Path(locate_urdf("prru.urdf")).resolve()
    if kind == "xacro-yaml" and Path(nominal.source).resolve() == shipped:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PrruWarning)  # the load already warned once
            source = load_model(locate_urdf("prru.urdf.xacro"))
        return apply_record(source, model_record(calibrated)), source, xacro
    return calibrated, nominal, xacro


def _remove_exports(checks) -> None:
    for check in checks:
        Path(check.path).unlink(missing_ok=True)


def _export_line(check) -> str:
    """One line of an export: what was written and how close its reload came."""
    return (
        f"  exported {check.kind} to {check.path}: reloaded, forward kinematics within "
        f"{check.max_position:.1e} m and {check.max_orientation:.1e} rad of the calibrated "
        f"model over {check.poses} poses (bound {check.tolerance:g})"
    )


def _export_kinds() -> tuple[str, ...]:
    from .export import EXPORT_KINDS

    return EXPORT_KINDS


def _export_value(text: str) -> tuple[str, str]:
    """An argparse type: ``KIND=PATH`` with a kind of :data:`prru_pin.export.EXPORT_KINDS`."""
    from .export import EXPORT_KINDS

    kind, sep, path = text.partition("=")
    if not (sep and path) or kind not in EXPORT_KINDS:
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; expected KIND=PATH with KIND one of {', '.join(EXPORT_KINDS)}"
        )
    return kind, path


def _read_report(path: str, keys: Sequence[str], writer: str) -> dict:
    """A calibration report JSON holding ``keys`` (an older or another report is refused,
    naming what is missing and the command that writes it)."""
    check_input_files({"report": path})
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        reason = f"a JSON file ({type(exc).__name__}: {exc})"
        raise InvalidValueError("report", path, reason) from None
    missing = [k for k in keys if not isinstance(doc, dict) or k not in doc]
    if missing:
        raise InvalidValueError(
            "report",
            path,
            f"a report written by {writer} (it has no {', '.join(missing)}: an older report, or "
            "another JSON)",
        )
    return doc


def _replay_load(doc: dict, path: str) -> tuple[ClosedLoopModel, argparse.Namespace]:
    """The nominal model of a report, loaded again with the options it was calibrated with,
    from the same files (their sha256 checked)."""
    load = doc["robot_load"]
    for what, record in load.get("files", {}).items():
        try:
            now = _file_record(record["path"])["sha256"]
        except InvalidValueError as exc:
            raise InvalidValueError(
                "report", path, f"its robot file {record['path']} ({what}): {exc.valid}"
            ) from None
        if now != record["sha256"]:
            raise InvalidValueError(
                "report",
                path,
                f"the robot file {record['path']} ({what}) as it was calibrated (sha256 "
                f"{record['sha256'][:12]}..., now {now[:12]}...): it changed since",
            )
    parser = argparse.ArgumentParser(
        prog="prru-pin (report's robot)", parents=[_shared_options()["common"]], add_help=False
    )
    parser.add_argument("--hold", type=_hold_value, action="append", default=[])
    try:
        ns = parser.parse_args(list(load["argv"]))
    except SystemExit:
        raise InvalidValueError("report", path, "robot_load.argv that loads a robot") from None
    return _load(ns), ns


def cmd_export(args) -> int:
    from .export import apply_record, export_model

    doc = _read_report(args.report, ("calibrated_model", "robot_load"), "calibrate --report")
    check_outputs([args.out], force=args.force, inputs=[args.report])
    nominal, ns = _replay_load(doc, args.report)
    calibrated = apply_record(nominal, doc["calibrated_model"])
    model, base, xacro = _export_models(ns, nominal, calibrated, args.kind)
    check = export_model(
        model,
        args.kind,
        args.out,
        nominal=base,
        force=args.force,
        poses=args.poses,
        seed=args.seed,
        xacro_args=xacro,
    )
    _emit(args, check.to_dict(), "\n".join([_export_line(check).strip(), *check.notes]))
    return 0


def cmd_report(args) -> int:
    from .html_report import check_html_dependencies, report_html

    check_html_dependencies()
    doc = _read_report(args.report, ("model", "parameters"), "calibrate --report")
    check_outputs([args.html], force=args.force, inputs=[args.report])
    write_outputs({args.html: report_html(doc)}, force=args.force, inputs=[args.report])
    _emit(args, {"html": str(args.html)}, f"wrote {args.html}")
    return 0


def _import_text(imported, out) -> str:
    meas = imported.measurements
    return f"wrote {out}: {meas.n} poses ({meas.kind.name})\n{imported.summary}"


def cmd_import_bag(args) -> int:
    from .bags import import_bag, write_recording_csv

    check_outputs([args.out], force=args.force, inputs=[args.bag])
    imported = import_bag(
        args.bag,
        _load(args),
        joints_topic=args.joints,
        measure_topic=args.measure,
        frame=args.frame,
        joint_threshold=args.still_joints,
        position_threshold=args.still_position,
        orientation_threshold=args.still_orientation,
        min_duration=args.min_duration,
        max_offset=args.max_offset,
    )
    write_recording_csv(imported, args.out, force=args.force)
    _emit(args, {"out": str(args.out), **imported.to_dict()}, _import_text(imported, args.out))
    return 0


def cmd_import_c3d(args) -> int:
    from .bags import write_recording_csv
    from .mocap import import_c3d

    check_outputs([args.out], force=args.force, inputs=[args.c3d, args.joints])
    imported = import_c3d(
        args.c3d,
        args.joints,
        _load(args),
        markers=args.markers,
        joint_threshold=args.still_joints,
        marker_threshold=args.still_markers,
        min_duration=args.min_duration,
        max_offset=args.max_offset,
        time_column=args.time_column,
    )
    write_recording_csv(imported, args.out, force=args.force)
    _emit(args, {"out": str(args.out), **imported.to_dict()}, _import_text(imported, args.out))
    return 0


def _read_device_frame(path: str) -> tuple[pin.SE3, list | None]:
    """Device frame (and reflector, when recorded) of a calibration report or truth JSON."""
    expected = (
        "a calibration report or truth JSON (calibrate --report, simulate --truth) with "
        "device_frame.base_in_device.position and .quaternion_xyzw"
    )
    check_input_files({"--device": path})
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        dev = doc["device_frame"]["base_in_device"]
        xyzq = np.array(np.r_[dev["position"], dev["quaternion_xyzw"]], dtype=float)
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        reason = f"{expected} ({type(exc).__name__}: {exc})"
        raise InvalidValueError("--device", path, reason) from None
    unit = abs(np.linalg.norm(xyzq[3:]) - 1) <= 1e-6 if xyzq.shape == (7,) else False
    if not (unit and np.isfinite(xyzq).all() and np.abs(xyzq[:3]).max() <= MAX_COORDINATE):
        raise InvalidValueError(
            "--device",
            path,
            f"{expected}: finite values, a position within {MAX_COORDINATE:g} m, a unit quaternion",
        )
    reflector = doc.get("reflector") if isinstance(doc, dict) else None
    if reflector is not None:
        try:
            point = np.array(reflector, dtype=float)
        except (ValueError, TypeError):
            point = np.full(1, np.nan)
        if (
            point.shape[-1:] != (3,)
            or point.ndim > 2
            or not np.isfinite(point).all()
            or np.abs(point).max() > MAX_COORDINATE
        ):
            raise InvalidValueError(
                "--device",
                path,
                f"a reflector of 3 finite numbers within {MAX_COORDINATE:g} m, or a list of "
                f"such points (or null); got {reflector!r}",
            )
        reflector = point.tolist()
    return pin.XYZQUATToSE3(xyzq), reflector


def cmd_validate(args) -> int:
    clm = _load(args)
    meas = _read(args.file, clm, args)
    _check_reflector(args, meas.kind)
    dMb = None
    reflector: ArrayLike | None = _reflector_arg(args)
    how = "fitted to the file (rigid registration of the model's predictions, 6 parameters)"
    if args.device:
        dMb, stored_reflector = _read_device_frame(args.device)
        if reflector is None:
            reflector = stored_reflector  # the point the report was calibrated with
        how = f"from {args.device}"
    errors, dMb = cal.validate(clm, meas, device_M_base=dMb, reflector=reflector)
    s = errors.summary()
    payload = {
        "urdf": clm.source,
        "file": args.file,
        "poses": meas.n,
        "measure": meas.kind.name,
        "device_frame_source": how,
        "device_M_base": cal.pose_payload(dMb),
        **s.to_dict(),
    }
    lines = [
        f"{clm.source} against {args.file} ({meas.n} {meas.kind.name} measurements; "
        f"device frame {how})"
    ]
    summaries = [("model", s)]
    if args.baseline is not None:
        # the link the model's measured frame belongs to (a calibrated URDF's added link is
        # named after it): the nominal file measures it, whether or not it declares it
        base_args = {
            "urdf": args.baseline,
            "params": None,
            "robot": None,
            "measured_frame": nominal_measured_link(clm),
        }
        base = _load(argparse.Namespace(**{**vars(args), **base_args}))
        if base.actuated_joints != clm.actuated_joints:
            raise InvalidValueError(
                "--baseline",
                args.baseline,
                f"a model with the actuated joints of the validated one "
                f"({', '.join(clm.actuated_joints)}); it has {', '.join(base.actuated_joints)}",
            )
        # the fair reference, the nominal robot registered: its own device frame and measured
        # frame's placement (a camera or marker frame on the tool, the marker points) fitted
        base_errors, base_dMb = cal.validate(
            base, meas, reflector=reflector, register_measured_frame=True
        )
        b = base_errors.summary()
        base_how = (
            "device frame and measured frame's placement fitted to the file (calibrate --level "
            "registration)"
        )
        payload["baseline"] = {
            "urdf": base.source,
            "measured_frame": base.measured_frame,
            "device_frame_source": base_how,
            "device_M_base": cal.pose_payload(base_dMb),
            **b.to_dict(),
        }
        lines.append(f"baseline {base.source} ({base.measured_frame}): {base_how}")
        if args.device:  # the baseline fitted to these rows, the model not: say so
            lines.append(
                "  (the baseline's registration is fitted to this file, the model's device frame "
                "comes from --device: leave --device out to fit it to this file too)"
            )
        summaries.append(("baseline", b))
    lines.append(_error_table(summaries))
    _emit(args, payload, "\n".join(lines))
    return 0


#: Units of the validation table: (small unit, its scale, large unit, its scale) per quantity
#: kind; the large one where a model's median error reaches 1 of it (a real robot's mm errors).
_ERROR_UNITS = {"m": ("um", 1e6, "mm", 1e3), "rad": ("urad", 1e6, "mrad", 1e3)}


def _error_quantities(summary: cal.ErrorSummary) -> dict[tuple[str, str], cal.ErrorStatistics]:
    """The rows of :func:`_error_table` of one model: (name, SI unit) -> statistics."""
    rows: dict[tuple[str, str], cal.ErrorStatistics | None] = {}
    if len(summary.points) > 1:
        rows.update(((name, "m"), stats) for name, stats in summary.points)
        rows["all markers", "m"] = summary.position
    else:
        rows["position", "m"] = summary.position
    if summary.orientation is not None and summary.orientation.count:
        rows["orientation", "rad"] = summary.orientation
    nan = cal.ErrorStatistics.of([])
    return {key: nan if stats is None else stats for key, stats in rows.items()}


def _error_table(summaries: Sequence[tuple[str, cal.ErrorSummary]]) -> str:
    """RMS, mean, median, 95th percentile and max of each model's errors, side by side: per
    point (each marker of a set), all points together, orientation; in um and urad, or mm and
    mrad where a model's median error is 1 mm or 1 mrad or more."""
    nan = cal.ErrorStatistics.of([])
    tables = [(model, _error_quantities(summary)) for model, summary in summaries]
    rows = []
    for name, si in tables[0][1]:
        stats = [quantities.get((name, si), nan) for _, quantities in tables]
        small, small_scale, large, large_scale = _ERROR_UNITS[si]
        medians = [s.median for s in stats if math.isfinite(s.median)]
        big = max(medians, default=0.0) >= 1 / large_scale
        unit, scale, digits = (large, large_scale, 3) if big else (small, small_scale, 2)
        for k, ((model, _), s) in enumerate(zip(tables, stats, strict=True)):
            values = (s.rms, s.mean, s.median, s.p95, s.max)
            label = f"{name} [{unit}]" if k == 0 else ""
            rows.append([label, model] + [f"{v * scale:.{digits}f}" for v in values])
    header = ["", "", "RMS", "mean", "median", f"{cal.PERCENTILE:g}%", "max"]
    return "\n".join("  " + line for line in _table(rows, header).splitlines())


def cmd_demo(args) -> int:
    from .demo import run_demo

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
    _emit(args, payload, text)
    return 0


# ------------------------------------------------------------------------------------- studies
#: Largest ``--workers``: more local processes than this is a typo.
MAX_WORKERS = 1024
_STUDY_FILES = ("trials.csv", "summary.json", "accuracy_vs_noise.png", "accuracy_vs_poses.png")


def _backend(args) -> dict:
    """``backend``, ``workers``, ``scheduler`` of :func:`prru_pin.studies.parallel_map` from
    ``--workers`` and ``--scheduler``."""
    if args.scheduler is None:
        return {"backend": "local", "workers": args.workers or 1, "scheduler": None}
    if args.workers is not None:
        raise InvalidValueError(
            "--workers",
            args.workers,
            "left out with --scheduler (the cluster's workers run the jobs)",
        )
    if importlib.util.find_spec("distributed") is None:  # before the work, not at its first job
        raise InvalidValueError(
            "--scheduler",
            args.scheduler,
            f"the optional Dask scheduler client installed: {studies.CLUSTER_EXTRA}",
        )
    return {"backend": "dask", "workers": 1, "scheduler": args.scheduler}


def _backend_text(backend: dict) -> str:
    if backend["scheduler"] is not None:
        return f"Dask scheduler {backend['scheduler']}"
    k = backend["workers"]
    return "this process" if k == 1 else f"{k} local processes"


def _check_folder_outputs(args, names: Sequence[str], inputs) -> tuple[Path, list[Path]]:
    """``--out`` a folder (or missing) and its outputs writable (refused before the work)."""
    folder = check_output_folder(args.out, names)
    paths = [Path(args.out) / n for n in names]
    if folder.is_dir():
        check_outputs(paths, force=args.force, inputs=inputs)
    return folder, paths


def _spread_cell(s: dict | None) -> str:
    if s is None:
        return "-"
    return f"{s['median'] * 1e6:.2f} [{s['p10'] * 1e6:.2f}, {s['p90'] * 1e6:.2f}]"


def _study_text(payload: dict) -> str:
    models = ("nominal", "conventional", "cmc")
    lines = [
        f"Monte Carlo: {payload['trials']} trials ({payload['design']['trials_per_level']} random "
        f"robots per level, seed {payload['seed']}), {payload['design']['kind']} measurements, "
        f"{payload['design']['test_poses']} held-out poses; run on {payload['run_on']}",
        "held-out mean position error against the noise-free truth [um]: median [10 %, 90 %]",
    ]
    for axis, first in (("noise", "noise [um]"), ("poses", "poses")):
        rows = [
            (
                f"{e['noise_position'] * 1e6:g}" if axis == "noise" else e["poses"],
                e["poses"] if axis == "noise" else f"{e['noise_position'] * 1e6:g}",
                *(_spread_cell(e["mean_position"][m]) for m in models),
                "-"
                if e["cmc_better_than_conventional"] is None
                else f"{e['cmc_better_than_conventional']}/{e['trials']}",
            )
            for e in payload[axis]
        ]
        other = "poses" if axis == "noise" else "noise [um]"
        lines += ["", _table(rows, (first, other, *models[:2], "CMC", "CMC better"))]
    if payload.get("conventional_not_applicable"):
        lines += ["", f"conventional model not run: {payload['conventional_not_applicable']}"]
    lines += [
        "",
        f"CMC fits converged: {payload['converged']} of {payload['trials']}; failed fits: "
        f"{payload['failed_fits']} (see the error column)",
        f"wrote {', '.join(payload['outputs'])} ({payload['seconds']:.1f} s)",
    ]
    return "\n".join(lines)


def cmd_montecarlo(args) -> int:
    t0 = time.perf_counter()
    clm = _load(args)
    inputs = _model_inputs(args, clm)
    folder, paths = _check_folder_outputs(args, _STUDY_FILES, inputs)
    backend = _backend(args)
    studies.check_plotting()  # before the work, not after it
    specs = studies.study_design(
        args.trials,
        args.seed,
        noise_levels=args.noise_levels,
        pose_counts=args.pose_counts,
        poses=args.poses,
        kind=args.measure,
        test_poses=args.test_poses,
    )
    source = studies.ModelSource.of(clm)
    rows = studies.run_trials(specs, source=source, progress=not args.json, **backend)
    payload = {
        "seed": args.seed,
        "design": {
            "trials_per_level": args.trials,
            "noise_levels": list(args.noise_levels),
            "orientation_per_position": studies.ORIENTATION_PER_POSITION,
            "pose_counts": list(args.pose_counts),
            "poses": args.poses,
            "kind": args.measure,
            "test_poses": args.test_poses,
        },
        "run_on": _backend_text(backend),
        **studies.summarize_study(rows),
        # None: the conventional model was fitted; else why it does not apply (columns NaN)
        "conventional_not_applicable": studies.why_not_conventional(clm),
        "trials_csv_columns": list(studies.TRIAL_COLUMNS),
        "outputs": [str(p) for p in paths],
    }
    pngs = [studies.plot_study(payload, axis) for axis in studies.AXES]
    payload["seconds"] = time.perf_counter() - t0
    texts: dict[str | os.PathLike[str], str | bytes] = {
        paths[0]: studies.trials_csv(rows),
        paths[1]: to_json(payload) + "\n",
        paths[2]: pngs[0],
        paths[3]: pngs[1],
    }
    folder.mkdir(parents=True, exist_ok=True)
    write_outputs(texts, force=args.force, inputs=inputs)
    _emit(args, payload, _study_text(payload))
    return 0


def _fleet_names(files: Sequence[str]) -> list[str]:
    names = [Path(f).stem for f in files]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise InvalidValueError(
            "CSV", twice, "files with distinct names (the outputs are DIR/<name>.json and .urdf)"
        )
    return names


def cmd_calibrate_many(args) -> int:
    t0 = time.perf_counter()
    clm = _load(args)
    names = _fleet_names(args.files)
    outputs = [f"{n}{ext}" for n in names for ext in (".json", ".urdf")] + ["fleet.csv"]
    inputs = [*args.files, *_model_inputs(args, clm)]
    folder, paths = _check_folder_outputs(args, outputs, inputs)
    backend = _backend(args)
    robots = [(n, _read(f, clm)) for n, f in zip(names, args.files, strict=True)]  # all, first
    implausible = [f"{n}: {why}" for n, m in robots if (why := _units_check(clm, m))]
    if implausible and not args.force_write:  # found before the fits: they are not run
        return _refused("; ".join(implausible), [str(folder)])
    results = studies.calibrate_fleet(
        robots, source=studies.ModelSource.of(clm), progress=not args.json, **backend
    )
    implausible += [
        f"{r['row']['robot']}: {why}"
        for r in results
        if (why := _implausible_fit(r["report"]["details"]))
    ]
    if implausible and not args.force_write:
        return _refused("; ".join(implausible), [str(folder)])
    texts: dict[str | os.PathLike[str], str | bytes] = {}
    for k, r in enumerate(results):
        report, urdf = paths[2 * k], paths[2 * k + 1]
        known = _load_record(args, clm, args.files[k])
        texts[report] = to_json({**r["report"], "urdf_out": str(urdf), **known}) + "\n"
        texts[urdf] = r["urdf"]
    rows = [r["row"] for r in results]
    texts[paths[-1]] = studies.fleet_csv(rows)
    folder.mkdir(parents=True, exist_ok=True)
    write_outputs(texts, force=args.force, inputs=inputs)
    for r in results:
        for line in r["warnings"]:
            print(f"prru-pin: warning: {r['row']['robot']}: {line}", file=sys.stderr)
    for line in implausible:
        print(f"prru-pin: warning: the fit cannot be right: {line}", file=sys.stderr)
    table = [
        (
            row["robot"],
            row["rows"],
            row["kind"],
            row["unknowns"],
            f"{row['training_mean_position'] * 1e6:.2f}",
            "yes" if row["converged"] else "no",
            row["warnings"],
        )
        for row in rows
    ]
    header = (
        "robot",
        "rows",
        "kind",
        "unknowns",
        "training mean pos [um]",
        "converged",
        "warnings",
    )
    seconds = time.perf_counter() - t0
    payload = {
        "robots": rows,
        "run_on": _backend_text(backend),
        "outputs": [str(p) for p in paths],
        "seconds": seconds,
    }
    text = "\n".join(
        [
            f"CMC calibration of {len(rows)} robots on {_backend_text(backend)}",
            _table(table, header),
            f"wrote {len(rows)} reports (<robot>.json), {len(rows)} calibrated URDFs "
            f"(<robot>.urdf) and {paths[-1]} ({seconds:.1f} s)",
        ]
    )
    _emit(args, payload, text)
    return 0


# ------------------------------------------------------------------------------------- parser
# argparse (3.10-3.12) reads "-1e-05" as an unknown option: only "-1" and "-1.5" look like negative
# numbers to it. The CLI's own JSON writes such values (repr), so accept exponents too; "-inf" and
# "-nan" are read as values too, so that they are refused with the option's own message.
_NEGATIVE_NUMBER = re.compile(
    r"^-(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|inf(?:inity)?|nan)$", re.IGNORECASE
)


class _Parser(argparse.ArgumentParser):
    """argparse with the CLI's one-line errors (argparse prints its usage on a line before)."""

    def error(self, message: str) -> NoReturn:
        """Print ``prru-pin: error: MESSAGE`` on stderr and exit with code 2."""
        self.exit(2, f"prru-pin: error: {_one_line(message)}\n")


def _one_line(message: object) -> str:
    return "; ".join(line.strip() for line in str(message).splitlines() if line.strip())


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None


def _real(
    low: float | None = None,
    high: float | None = None,
    *,
    above: bool = False,
    unit: str = "",
) -> Callable[[str], float]:
    """An argparse type: a finite float in [low, high] ((low, high] when ``above``) [unit]."""
    parts = []
    if low is not None:
        parts.append(f"{'>' if above else '>='} {low:g}")
    if high is not None:
        parts.append(f"<= {high:g}")
    valid = "a finite number" + (" " + " and ".join(parts) if parts else "")
    valid += f" [{unit}]" if unit else ""

    def parse(text: str) -> float:
        value = _float(text)
        ok = math.isfinite(value)
        ok = ok and (low is None or (value > low if above else value >= low))
        ok = ok and (high is None or value <= high)
        if not ok:
            raise argparse.ArgumentTypeError(f"{text!r} is invalid; expected {valid}")
        return value

    return parse


def _integer(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [low, high]."""
    valid = f"an integer >= {low}" + (f" and <= {high}" if high is not None else "")

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not an integer; expected {valid}"
            ) from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{text!r} is invalid; expected {valid}")
        return value

    return parse


def _task_names(text: str) -> tuple[str, ...]:
    """An argparse type: comma-separated distinct pose components (``z,rx,ry``)."""
    names = tuple(c.strip() for c in text.split(","))
    if not names or any(c not in POSE_COMPONENTS for c in names) or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; expected distinct names among {','.join(POSE_COMPONENTS)}"
        )
    return names


def _hold_value(text: str) -> tuple[str, float]:
    """An argparse type: ``JOINT=VALUE`` with a finite value [m or rad]."""
    name, sep, value = text.partition("=")
    number = _float(value) if sep else math.nan
    if not (sep and name.strip() and math.isfinite(number)):
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; expected JOINT=VALUE with a finite value [m or rad]"
        )
    return name.strip(), number


def _limit_value(text: str) -> tuple[str, tuple[float, float]]:
    """An argparse type: ``JOINT=LO,HI`` with finite LO < HI [m or rad]."""
    name, sep, values = text.partition("=")
    parts = values.split(",")
    numbers = [_float(v) if v.strip() else math.nan for v in parts] if len(parts) == 2 else []
    if not (
        sep and name.strip() and len(numbers) == 2 and all(map(math.isfinite, numbers))
    ) or not (numbers[0] < numbers[1]):
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; expected JOINT=LO,HI with finite LO < HI [m or rad]"
        )
    return name.strip(), (numbers[0], numbers[1])


def _start_values(text: str) -> list[tuple[str, float]]:
    """An argparse type: ``JOINT=VALUE,...`` with finite values [m or rad]."""
    return [_hold_value(item) for item in text.split(",")]


def _check_reflector(args, kind: MeasurementKind) -> None:
    """Refuse ``--reflector`` with a kind that measures no point (a pose): it would do nothing."""
    if args.reflector and type(kind).with_reflector is MeasurementKind.with_reflector:
        points = [
            k
            for k in measurement_kinds()
            if type(measurement_kind(k)).with_reflector is not MeasurementKind.with_reflector
        ]
        raise InvalidValueError(
            "--reflector",
            args.reflector,
            f"left out with {kind.name} measurements, which measure no point (--reflector is "
            f"the point of {', '.join(points)} measurements)",
        )


def _reflector_arg(args) -> np.ndarray | None:
    """``--reflector`` given k times: None, a (3,) point, or a (k, 3) nest [m]."""
    if not args.reflector:
        return None
    points = np.array(args.reflector, dtype=float)
    return points[0] if len(points) == 1 else points


_FINITE = _real()
_SEED = _integer(0)
_POSES = _integer(1, MAX_POSES)
_COORDINATE = _real(-MAX_COORDINATE, MAX_COORDINATE, unit="m")


def _accept_negative_exponents(parsers) -> None:
    for p in parsers:
        if hasattr(p, "_negative_number_matcher"):  # private, present in 3.10-3.13
            p._negative_number_matcher = _NEGATIVE_NUMBER


def _data_options() -> argparse.ArgumentParser:
    """The parent parser of the options that say how to read a measurement file."""
    data = argparse.ArgumentParser(add_help=False)
    data.add_argument(
        "--units",
        choices=("m", "mm"),
        default="m",
        help="unit of the file's lengths and prismatic actuators (default m)",
    )
    data.add_argument(
        "--angles",
        choices=("rad", "deg"),
        default="rad",
        help="unit of the file's revolute actuators and roll-pitch-yaw or rotation-vector "
        "columns (default rad)",
    )
    data.add_argument(
        "--orientation",
        choices=ORIENTATIONS,
        default=None,
        help="convention of a pose's orientation columns (default: from the header): xyzw "
        "(qx, qy, qz, qw by name), wxyz (the 4 quaternion columns in file order are w, x, y, z), "
        "rpy (phix, phiy, phiz; roll, pitch, yaw; or rx, ry, rz: pinocchio.rpy, R = Rz(yaw) "
        "Ry(pitch) Rx(roll), fixed axes), rotvec (rvx, rvy, rvz or rx, ry, rz: axis times "
        "angle); a number suffix as in x1, .., phiz1 is one pose",
    )
    data.add_argument(
        "--hold",
        type=_hold_value,
        action="append",
        default=[],
        metavar="JOINT=VALUE",
        help="value [m or rad] of a joint the file does not list, or of a held one; repeatable",
    )
    return data


def _add_file_shaping_options(common: argparse.ArgumentParser) -> None:
    """The options that fit a file as an exporter wrote it: limits, start, rounded geometry."""
    common.add_argument(
        "--limit",
        type=_limit_value,
        action="append",
        default=[],
        metavar="JOINT=LO,HI",
        help="limits [m or rad] of a joint, replacing the file's (a joint without lower/upper "
        "gets its start +- pi rad or +- 0.1 m, with a warning); repeatable",
    )
    common.add_argument(
        "--start",
        type=_start_values,
        action="append",
        default=[],
        metavar="JOINT=VALUE,..",
        help="configuration [m or rad] the loops are closed from (a file not assembled at q = 0; "
        "actuated values are held, other joints start at 0); repeatable",
    )
    common.add_argument(
        "--repair-geometry",
        action="store_true",
        help="close loops that the file's rounded numbers leave inconsistent by the smallest "
        "change of the geometry (prru_pin.repair.repair_geometry); the change goes to stderr",
    )


def _shared_options() -> dict[str, argparse.ArgumentParser]:
    """Parent parsers of options that several subcommands share."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--urdf", default=None, help="URDF or xacro of the robot (default: the shipped 3-PRRU)"
    )
    common.add_argument(
        "--params",
        default=None,
        metavar="YAML",
        help="geometry parameters for the xacro (default: the shipped prru_params.yaml)",
    )
    common.add_argument(
        "--measured-frame",
        default=None,
        metavar="LINK",
        help="the measured link (default: the file's <measured_frame>, else 'platform')",
    )
    common.add_argument(
        "--robot",
        default=None,
        metavar="NAME",
        help="a mechanism of the library instead of --urdf (prru-pin zoo lists them)",
    )
    common.add_argument(
        "--closure",
        action="append",
        default=[],
        metavar="NAME=TYPE",
        help="type of a loop the file does not type (onshape-to-robot closing_NAME pairs; an SDF "
        "joint to cut): 6d, 3d or revolute; repeatable",
    )
    common.add_argument(
        "--mjcf",
        default=None,
        metavar="PATH",
        help="a MuJoCo model (MJCF) to load, its <equality> connects and welds as loops; with an "
        "onshape-to-robot --urdf: the MJCF exported with it (its <equality> types the loops)",
    )
    common.add_argument(
        "--loops",
        default=None,
        metavar="YAML",
        help="loops and motors of a --urdf in a sidecar YAML (closed_loop frame pairs, type, "
        "name_mot: the Gepetto parallel-robot descriptions' robot.yaml); default: <stem>.yaml "
        "beside the URDF when it has closed_loop and the URDF no <loop_closure>",
    )
    common.add_argument(
        "--actuated",
        default=None,
        metavar="J1,J2,..",
        help="SDF: the actuated joints, in actuator order (an SDF has no transmissions)",
    )
    common.add_argument(
        "--lock",
        action="append",
        default=[],
        metavar="PATTERN",
        help="joints (fnmatch patterns) held fixed at --hold, else 0 or mid-limits; repeatable",
    )
    common.add_argument("--root", default=None, metavar="LINK", help="SDF: the tree's root link")
    _add_file_shaping_options(common)
    common.add_argument("--json", action="store_true", help="machine-readable output")
    refl = argparse.ArgumentParser(add_help=False)
    refl.add_argument(
        "--reflector",
        type=_COORDINATE,
        nargs=3,
        action="append",
        metavar=("X", "Y", "Z"),
        default=None,
        help="reflector point in the measured frame [m] (point measurements; once per reflector "
        "of a nest)",
    )
    data = _data_options()
    noise = argparse.ArgumentParser(add_help=False)
    noise.add_argument(
        "--noise-position",
        type=_real(0.0, MAX_STD_LENGTH, above=True, unit="m"),
        default=NOISE_POSITION,
        metavar="M",
        help="position noise std per axis [m] (default %(default)g)",
    )
    noise.add_argument(
        "--noise-orientation",
        type=_real(0.0, MAX_STD_ANGLE, above=True, unit="rad"),
        default=NOISE_ORIENTATION,
        metavar="RAD",
        help="orientation noise std per axis [rad] (default %(default)g)",
    )
    force = argparse.ArgumentParser(add_help=False)
    force.add_argument("--force", action="store_true", help="overwrite existing outputs")
    return {"common": common, "reflector": refl, "noise": noise, "force": force, "data": data}


def _add_admissible(p) -> None:
    """``--admissible``: the error model of a redundant closure system."""
    p.add_argument(
        "--admissible",
        choices=ADMISSIBLE_MODES,
        default="components",
        help="errors of an overconstrained closure system: the single components that keep it "
        "assemblable (default), the exactly admissible subspace (coupled parameters), or auto: "
        "the subspace where a cheap test finds directions the components miss; subspace and "
        "auto are not reproducible across solvers and BLAS builds on every mechanism yet",
    )


def _add_model_commands(sub, parents) -> None:
    """``info``, ``fk``, ``ik``, ``identifiability``."""
    common = parents["common"]
    p = sub.add_parser("info", parents=[common], help="joints, closures, home, limits")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser(
        "fk", parents=[common], help="forward kinematics: actuators -> platform pose"
    )
    p.add_argument("actuators", type=_FINITE, nargs="+", metavar="Q", help="actuator positions [m]")
    p.set_defaults(func=cmd_fk)

    p = sub.add_parser(
        "ik", parents=[common], help="inverse kinematics: task target (z, rx, ry) -> actuators"
    )
    p.add_argument(
        "target",
        type=_FINITE,
        nargs="+",
        metavar="VALUE",
        help="values of the task components [m, rad] (the 3-PRRU: z rx ry)",
    )
    p.add_argument(
        "--task",
        type=_task_names,
        default=None,
        metavar="C1,C2,..",
        help="prescribed pose components among x,y,z,rx,ry,rz, one per actuator (default: the "
        "model's <ik_task>)",
    )
    p.set_defaults(func=cmd_ik)

    p = sub.add_parser(
        "identifiability",
        parents=[common, parents["reflector"]],
        help="the identifiable parameters",
    )
    p.add_argument("--measure", choices=measurement_kinds(), default="pose")
    p.add_argument(
        "--unknown-points",
        action="store_true",
        help="--measure reflectors: the points are identified, 3 unknowns each, in place of the "
        "measured frame's twist (the --reflector points are where they are guessed)",
    )
    p.add_argument("--poses", type=_POSES, default=60, help="workspace poses of the rank study")
    p.add_argument("--seed", type=_SEED, default=0)
    _add_admissible(p)
    p.set_defaults(func=cmd_identifiability)

    p = sub.add_parser(
        "zoo",
        help="identifiability and calibration figures of every mechanism of the library (exit 3 "
        "when a row fails, its analytic count differs from its numerical rank, or its held-out "
        "error exceeds 1.5x the 3-PRRU's)",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument(
        "--robots",
        nargs="+",
        default=None,
        metavar="NAME",
        help="library mechanisms to include (default: all; the 3-PRRU, the reference, always)",
    )
    p.add_argument(
        "--poses",
        type=_POSES,
        default=100,
        help="poses of the rank study and training poses of each calibration (default %(default)s)",
    )
    p.add_argument(
        "--test-poses",
        type=_POSES,
        default=50,
        metavar="N",
        help="held-out poses per calibration (default %(default)s)",
    )
    p.add_argument(
        "--trials",
        type=_integer(1, MAX_TRIALS),
        default=5,
        metavar="N",
        help="random true robots calibrated per mechanism (default %(default)s)",
    )
    p.add_argument("--seed", type=_SEED, default=0, help="seed of the first trial (default 0)")
    p.add_argument(
        "--thirdparty",
        action="store_true",
        help="add the rows of the closed-loop descriptions published by others that ship with "
        "the package (prru_pin/urdf/thirdparty: source and licence in its README)",
    )
    _add_admissible(p)
    p.set_defaults(func=cmd_zoo)


def _add_level_options(p: argparse.ArgumentParser) -> None:
    """How the model size is chosen on a large file."""
    p.add_argument(
        "--selection-poses",
        type=_integer(10, 10**9),
        default=cal.SELECTION_POSES,
        metavar="N",
        help="most poses the model size is chosen on (default %(default)s): a larger file is "
        "chosen on a seeded subsample of N poses, and the kept candidate is fitted on all of "
        "them",
    )


def _add_fit_options(p: argparse.ArgumentParser) -> None:
    """The options of the CMC fit: noise, model size, solver, loss, prior, predicted accuracy."""
    p.add_argument(
        "--noise-position",
        type=_real(0.0, MAX_STD_LENGTH, above=True, unit="m"),
        default=None,
        metavar="M",
        help="position noise std per axis [m] (default: estimated from the residuals)",
    )
    p.add_argument(
        "--noise-orientation",
        type=_real(0.0, MAX_STD_ANGLE, above=True, unit="rad"),
        default=None,
        metavar="RAD",
        help="orientation noise std per axis [rad] (default: estimated from the residuals)",
    )
    _add_level_options(p)
    p.add_argument(
        "--level",
        choices=cal.LEVELS,
        default=None,
        help="unknowns: registration (device and measured frames), offsets (+ joint zero "
        "offsets), full (+ every placement, with the prior); default: chosen by "
        "cross-validation",
    )
    p.add_argument(
        "--solver",
        choices=tuple(cal.SOLVERS),
        default=None,
        help="least-squares solver (default lm; trf with a robust loss)",
    )
    p.add_argument(
        "--loss",
        choices=tuple(cal.LOSSES),
        default="linear",
        help="robust loss, its scale the MAD of the residuals (default linear)",
    )
    prior = cal.DEFAULT_PRIOR
    p.add_argument(
        "--prior-position",
        type=_real(0.0, MAX_STD_LENGTH, above=True, unit="m"),
        default=prior.position,
        metavar="M",
        help="prior std of every linear placement error but the measured frame's and the "
        "actuators' zero offsets [m] (default %(default)g)",
    )
    p.add_argument(
        "--prior-orientation",
        type=_real(0.0, MAX_STD_ANGLE, above=True, unit="rad"),
        default=prior.orientation,
        metavar="RAD",
        help="prior std of every angular placement error but the measured frame's and the "
        "actuators' zero offsets [rad] (default %(default)g)",
    )
    p.add_argument(
        "--prior-reflector",
        type=_real(0.0, MAX_COORDINATE, above=True, unit="m"),
        default=prior.reflector,
        metavar="M",
        help="prior std of the reflector's (measured frame's) translation and of the prismatic "
        "actuators' zero offsets [m] (default %(default)g)",
    )
    p.add_argument(
        "--prior-frame-orientation",
        type=_real(0.0, MAX_STD_ANGLE, above=True, unit="rad"),
        default=prior.frame_orientation,
        metavar="RAD",
        help="prior std of the measured frame's own rotation (a camera or marker frame on the "
        "tool) and of the revolute actuators' zero offsets [rad] (default %(default)g: never binds)",
    )
    p.add_argument(
        "--no-prior",
        action="store_true",
        help="maximum likelihood only: refuse data that do not identify every parameter",
    )
    p.add_argument(
        "--accuracy-poses",
        type=_integer(0, 10_000),
        default=50,
        metavar="N",
        help="poses of the predicted accuracy in the report (default %(default)s; 0: none)",
    )
    p.add_argument(
        "--accuracy-region",
        choices=("measured", "workspace"),
        default="measured",
        help="where the accuracy is predicted: at the measured poses (default; the region the data "
        "cover) or at poses drawn from the whole actuator range",
    )
    p.add_argument(
        "--marker-noise",
        choices=("auto", "pooled"),
        default="auto",
        help="a marker set's noise when estimated: each marker its own std where the residuals "
        "say they differ (auto, Bartlett's test), or one pooled std",
    )
    p.add_argument(
        "--accuracy-plot", default=None, metavar="PNG", help="plot of the predicted accuracy"
    )


def _add_force_write(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--force-write",
        action="store_true",
        help=f"write the outputs of a fit that cannot be right (otherwise: exit "
        f"{EXIT_IMPLAUSIBLE_FIT}, nothing written)",
    )


def _add_calibration_commands(sub, parents) -> None:
    """``simulate``, ``calibrate``, ``validate``, ``demo``."""
    common, refl, noise, force = (parents[k] for k in ("common", "reflector", "noise", "force"))
    p = sub.add_parser(
        "simulate", parents=[common, refl, noise, force], help="simulate a measurement file"
    )
    p.add_argument("--out", required=True, help="CSV to write")
    p.add_argument("--poses", type=_POSES, default=100)
    p.add_argument("--seed", type=_SEED, default=0)
    p.add_argument("--truth", default=None, help="JSON to write the true parameters to")
    p.add_argument(
        "--error-position",
        type=_real(0.0, MAX_STD_LENGTH, unit="m"),
        default=cal.ERROR_POSITION,
        metavar="M",
        help="std of every linear placement error [m] (default %(default)g)",
    )
    p.add_argument(
        "--error-orientation",
        type=_real(0.0, MAX_STD_ANGLE, unit="rad"),
        default=cal.ERROR_ORIENTATION,
        metavar="RAD",
        help="std of every angular placement error [rad] (default %(default)g)",
    )
    p.add_argument("--measure", choices=measurement_kinds(), default="pose")
    p.add_argument("--position-only", action="store_true", help="the same as --measure position")
    _add_admissible(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "calibrate",
        parents=[common, refl, force, parents["data"]],
        help="calibrate from a measurement file",
        description="Calibrate a robot from a measurement file (joint columns by URDF name, "
        "the readings in the device frame). With no option the fit needs nothing but the file "
        "and the robot: the measurement noise is estimated from the residuals (--noise-* fix "
        "it), and the model size is chosen by 10-fold cross-validation by pose among "
        "registration, + joint offsets, + every placement with the prior at 0.3, 1, 3 and 10 "
        "times its stds (--level forces one). "
        "Marker points not given (--reflector) are identified. Writes the calibrated URDF "
        "(--out) and, with --report, a JSON report of the fit.",
    )
    p.add_argument("file", help="measurement CSV")
    p.add_argument("--out", required=True, help="calibrated URDF to write")
    p.add_argument("--report", default=None, help="JSON report to write")
    _add_run_records(p)
    _add_force_write(p)
    p.add_argument(
        "--model",
        choices=("cmc", "conventional"),
        default="cmc",
        help="cmc (default): placement errors of every joint, any robot; conventional: the "
        "3-PRRU's limb model (rails, links, U centres), for comparison on that robot only",
    )
    _add_fit_options(p)
    _add_admissible(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser(
        "validate",
        parents=[common, refl, parents["data"]],
        help="errors of a model against a measurement file",
    )
    p.add_argument("file", help="measurement CSV")
    p.add_argument(
        "--device",
        default=None,
        help="calibration report JSON whose device frame to use (it belongs to the model "
        "that calibration produced: with another model, leave it out to fit the frame)",
    )
    p.add_argument(
        "--baseline",
        default=None,
        metavar="URDF",
        help="a reference model (the robot's nominal URDF) validated beside the model, loaded "
        "with the same options (measured frame, --lock, --hold, ...), with its own device frame "
        "fitted to the file (and its own marker points when they are fitted)",
    )
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser(
        "demo", parents=[common, force], help="the whole calibration, simulated, with plots"
    )
    p.add_argument("--out", default="demo_out", help="folder for plots, URDF, CSV and report")
    p.add_argument("--seed", type=_SEED, default=1)
    p.add_argument(
        "--trials",
        type=_integer(0, MAX_TRIALS),
        default=20,
        help="Monte Carlo trials (random true robots)",
    )
    p.set_defaults(func=cmd_demo)


def _add_run_records(p) -> None:
    """``calibrate --html``, ``--export``: the run's report page and the model's other forms."""
    p.add_argument(
        "--html",
        default=None,
        metavar="PATH",
        help="the run as one self-contained HTML report (figures embedded; the report extra)",
    )
    p.add_argument(
        "--export",
        type=_export_value,
        action="append",
        default=[],
        metavar="KIND=PATH",
        help="the calibrated model also as urdf, xacro-yaml (the xacro's overlay), "
        "ur-kinematics (UR's kinematics YAML) or mjcf, each reloaded and compared; repeatable",
    )


def _add_record_commands(sub, parents) -> None:
    """``export``, ``report``: what a run's report becomes."""
    force = parents["force"]
    p = sub.add_parser(
        "export",
        parents=[force],
        help="a calibrated model from its report, as urdf, xacro-yaml, ur-kinematics or mjcf",
        description="Write the calibrated model of a report (calibrate --report) in another "
        "form, reload what was written and compare its forward kinematics with the calibrated "
        "model over a seeded pose sample (the largest difference is printed; beyond 1e-12 m or "
        "rad nothing is written). The robot is loaded again from the report's files and options "
        "(their sha256 must not have changed).",
        epilog="example: prru-pin export report.json --as xacro-yaml --out calibrated.yaml",
    )
    p.add_argument("report", help="calibration report JSON (calibrate --report)")
    p.add_argument("--as", dest="kind", required=True, choices=_export_kinds())
    p.add_argument(
        "--out",
        required=True,
        help="file to write (only when the reloaded file reproduces the calibrated model's "
        "forward kinematics to 1e-12 m and rad)",
    )
    p.add_argument(
        "--poses",
        type=_integer(1, MAX_TRIALS),
        default=20,
        help="seeded assembled poses the reload is compared at (default %(default)s)",
    )
    p.add_argument("--seed", type=_SEED, default=0)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "report",
        parents=[force],
        help="the HTML report of an existing run (calibrate --report)",
        epilog="example: prru-pin report report.json --html report.html",
    )
    p.add_argument("report", help="calibration report JSON (calibrate --report)")
    p.add_argument("--html", required=True, metavar="PATH", help="HTML file to write")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_report)


def _still_options() -> argparse.ArgumentParser:
    """The stillness rule's options and ``--out`` of the importers."""
    from .bags import MAX_OFFSET
    from .stillness import MIN_DURATION, STILL_JOINTS

    still = argparse.ArgumentParser(add_help=False)
    still.add_argument(
        "--still-joints",
        type=_real(0.0, 1.0, above=True, unit="m or rad"),
        default=STILL_JOINTS,
        metavar="Q",
        help="largest peak-to-peak range of every joint in a still window [m or rad] "
        "(default %(default)g)",
    )
    still.add_argument(
        "--min-duration",
        type=_real(0.0, 3600.0, above=True, unit="s"),
        default=MIN_DURATION,
        metavar="S",
        help="shortest still window, joints and measurement together [s] (default %(default)g)",
    )
    still.add_argument(
        "--max-offset",
        type=_real(0.0, 10.0, above=True, unit="s"),
        default=MAX_OFFSET,
        metavar="S",
        help="largest clock offset accepted between the joints and the measurement [s] "
        "(default %(default)g)",
    )
    still.add_argument("--out", required=True, help="measurement CSV to write")
    return still


def _add_recorder_commands(sub, parents) -> None:
    """``import-bag``, ``import-c3d``."""
    from .stillness import STILL_MARKERS, STILL_ORIENTATION, STILL_POSITION

    common, force, still = parents["common"], parents["force"], _still_options()
    p = sub.add_parser(
        "import-bag",
        parents=[common, force, still],
        help="ROS 2 bag -> measurement CSV: one row per still pose",
        epilog="example: prru-pin import-bag run/ --joints /joint_states --measure "
        "/tracker/pose --out poses.csv",
    )
    p.add_argument(
        "bag", help="rosbag2 folder (sqlite3 or mcap), its .db3/.mcap file, or a ROS 1 .bag"
    )
    p.add_argument(
        "--joints",
        default="/joint_states",
        metavar="TOPIC",
        help="sensor_msgs/JointState topic (default %(default)s)",
    )
    p.add_argument(
        "--measure",
        required=True,
        metavar="TOPIC",
        help="PoseStamped, PoseWithCovarianceStamped, TransformStamped, TFMessage (/tf) or "
        "PointStamped topic",
    )
    p.add_argument(
        "--frame",
        default=None,
        metavar="CHILD",
        help="child frame of a /tf or TransformStamped topic (default: its only one)",
    )
    p.add_argument(
        "--still-position",
        type=_real(0.0, 1.0, above=True, unit="m"),
        default=STILL_POSITION,
        metavar="M",
        help="largest peak-to-peak range of each measured coordinate [m] (default %(default)g)",
    )
    p.add_argument(
        "--still-orientation",
        type=_real(0.0, 1.0, above=True, unit="rad"),
        default=STILL_ORIENTATION,
        metavar="RAD",
        help="largest orientation change in a still window [rad] (default %(default)g)",
    )
    p.set_defaults(func=cmd_import_bag)

    p = sub.add_parser(
        "import-c3d",
        parents=[common, force, still],
        help="C3D motion capture and a joint CSV -> marker-set measurement CSV",
        epilog="example: prru-pin import-c3d run.c3d --joints joints.csv --markers A,B,C "
        "--out poses.csv",
    )
    p.add_argument("c3d", help="C3D file (marker trajectories)")
    p.add_argument(
        "--joints",
        required=True,
        metavar="CSV",
        help="joint CSV on the C3D's clock: a time column [s] and the actuated joints by URDF "
        "name [m or rad]",
    )
    p.add_argument(
        "--markers",
        required=True,
        type=lambda text: [m for m in text.split(",") if m],
        metavar="A,B,C",
        help="labels of the platform's markers, in marker order",
    )
    p.add_argument(
        "--still-markers",
        type=_real(0.0, 1.0, above=True, unit="m"),
        default=STILL_MARKERS,
        metavar="M",
        help="largest peak-to-peak range of each marker coordinate [m] (default %(default)g)",
    )
    p.add_argument(
        "--time-column",
        default="time",
        metavar="NAME",
        help="the joint CSV's time column (default %(default)s)",
    )
    p.set_defaults(func=cmd_import_c3d)


def _add_study_commands(sub, parents) -> None:
    """``montecarlo``, ``calibrate-many``."""
    common, force = parents["common"], parents["force"]
    run = argparse.ArgumentParser(add_help=False)
    run.add_argument(
        "--workers",
        type=_integer(1, MAX_WORKERS),
        default=None,
        metavar="K",
        help="local processes (default 1: this process); not with --scheduler",
    )
    run.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a running Dask scheduler (tcp://HOST:PORT) whose workers run the jobs "
        f"({studies.CLUSTER_EXTRA}; connection timeout {studies.CONNECT_TIMEOUT})",
    )
    p = sub.add_parser(
        "montecarlo",
        parents=[common, force, run],
        help="Monte Carlo study: accuracy against the noise level and the number of poses",
    )
    p.add_argument(
        "--trials",
        type=_integer(1, MAX_TRIALS),
        required=True,
        metavar="N",
        help="random true robots per level",
    )
    p.add_argument("--seed", type=_SEED, required=True, help="seed of the study (robot seeds)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of the outputs")
    p.add_argument(
        "--noise-levels",
        type=_real(0.0, MAX_STD_LENGTH, above=True, unit="m"),
        nargs="+",
        default=list(studies.NOISE_LEVELS),
        metavar="M",
        help="position noise std per axis of the noise sweep [m] (orientation: "
        f"{studies.ORIENTATION_PER_POSITION:g} rad per m of it; default %(default)s)",
    )
    p.add_argument(
        "--pose-counts",
        type=_POSES,
        nargs="+",
        default=list(studies.POSE_COUNTS),
        metavar="N",
        help="training poses of the poses sweep (at the default noise; default %(default)s)",
    )
    p.add_argument(
        "--poses",
        type=_POSES,
        default=studies.BASE_POSES,
        help="training poses of the noise sweep (default %(default)s)",
    )
    p.add_argument(
        "--test-poses",
        type=_POSES,
        default=studies.TEST_POSES,
        metavar="N",
        help="held-out poses per trial (default %(default)s)",
    )
    p.add_argument("--measure", choices=measurement_kinds(), default="pose")
    p.set_defaults(func=cmd_montecarlo)

    p = sub.add_parser(
        "calibrate-many",
        parents=[common, force, run],
        help="CMC calibration of a fleet: one measurement file per robot",
    )
    p.add_argument("files", nargs="+", metavar="CSV", help="measurement files, one per robot")
    p.add_argument(
        "--out", required=True, metavar="DIR", help="folder of the reports, URDFs and fleet.csv"
    )
    _add_force_write(p)
    p.set_defaults(func=cmd_calibrate_many)


def _parser() -> argparse.ArgumentParser:
    from ._version import __version__

    parser = _Parser(prog="prru-pin", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"prru-pin {__version__}")
    parser.add_argument(
        "--debug",
        action="store_true",
        help="print the traceback of an internal error (a bug) above its line; also "
        "PRRU_PIN_DEBUG=1; before the command",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    parents = _shared_options()
    _add_model_commands(sub, parents)
    _add_calibration_commands(sub, parents)
    _add_record_commands(sub, parents)
    _add_recorder_commands(sub, parents)
    _add_study_commands(sub, parents)
    _accept_negative_exponents([parser, *sub.choices.values()])
    return parser


def _error(message: object) -> int:
    print(f"prru-pin: error: {_one_line(message)}", file=sys.stderr)
    return 2


def _run(args) -> int:
    """The subcommand, its errors turned into one line on stderr and exit code 2."""
    try:
        return args.func(args)
    except OutputExistsError as exc:  # its message names the Python keyword force=True
        return _error(f"{exc.path} exists; pass --force to overwrite it")
    except BrokenPipeError:  # the reader of stdout went away (prru-pin ... | head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no flush error at exit
        return 1
    except PrruError as exc:
        return _error(exc)
    except OSError as exc:  # unreadable / unwritable paths the package did not anticipate
        return _error(exc)
    except ValueError as exc:  # a failure the checks did not foresee (LinAlgError, ...)
        return _error(f"{type(exc).__name__}: {exc}")


def main(argv: Sequence[str] | None = None) -> int:
    """The CLI; returns the exit code (the table in :mod:`prru_pin._boundary`).

    0 on success (``--help`` included); 2 on a package error or a bad argument (one line
    ``prru-pin: error: ...`` on stderr); 1 when stdout is closed early; 130 on Ctrl-C
    (``prru-pin: interrupted``), 143 on SIGTERM (``prru-pin: terminated``) when the handlers of
    :mod:`prru_pin._entry` (the console script) are installed; 70 on an exception that no check
    anticipated (one line saying it is a bug; its traceback under a leading ``--debug`` or
    ``PRRU_PIN_DEBUG=1``), 71 out of memory. Argparse's exits are returned too, not raised.
    """
    from ._boundary import debug_option, run_guarded  # stdlib only: the boundary of every failure

    args, debug = debug_option(sys.argv[1:] if argv is None else argv)

    def command() -> int:
        try:
            parsed = _parser().parse_args(args)
        except SystemExit as exc:  # --help (0) or a bad argument (2, its line already printed)
            return exc.code if isinstance(exc.code, int) else 2
        return _run(parsed)

    return run_guarded(command, debug=debug)


if __name__ == "__main__":
    sys.exit(main())
