"""The measurement-file commands: ``simulate`` writes one, ``validate`` judges a model against
one, ``import-bag`` and ``import-c3d`` make one from a recording.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .. import calibration as cal
from .._json import to_json
from ..exceptions import InvalidValueError
from ..formats.measurements import measurements_csv
from ..measures import (
    measurement_kind,
)
from ..model import nominal_measured_link
from ..outputs import check_input_files, check_outputs, write_outputs
from ._inputs import (
    MAX_COORDINATE,
    check_reflector,
    load_robot,
    model_inputs,
    read_file,
    reflector_arg,
)
from ._render import emit, error_table


def cmd_simulate(args: argparse.Namespace) -> int:
    """``prru-pin simulate`` with its parsed options (``prru-pin simulate --help``).

    Returns:
        The exit code.
    """
    clm = load_robot(args)
    measure = "position" if args.position_only else args.measure
    out = Path(args.out)
    truth_path = Path(args.truth) if args.truth else None
    outputs = [args.out] + ([args.truth] if args.truth else [])
    inputs = model_inputs(args, clm)
    check_outputs(outputs, force=args.force, inputs=inputs)  # refuse at once, before the work
    check_reflector(args, measurement_kind(measure))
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
        + "\nuncalibrated (nominal model, true device frame): mean position error "
        + f"{s['mean_position'] * 1e3:.3f} mm"
        + (
            f", mean orientation error {s['mean_orientation'] * 1e3:.3f} mrad"
            if np.isfinite(s["mean_orientation"])
            else ""
        )
    )
    emit(args, payload, text)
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


def cmd_validate(args: argparse.Namespace) -> int:
    """``prru-pin validate`` with its parsed options (``prru-pin validate --help``).

    Returns:
        The exit code.
    """
    clm = load_robot(args)
    meas = read_file(args.file, clm, args)
    check_reflector(args, meas.kind)
    dMb = None
    reflector: ArrayLike | None = reflector_arg(args)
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
        base = load_robot(argparse.Namespace(**{**vars(args), **base_args}))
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
    lines.append(error_table(summaries))
    emit(args, payload, "\n".join(lines))
    return 0


def _import_text(imported, out) -> str:
    meas = imported.measurements
    return f"wrote {out}: {meas.n} poses ({meas.kind.name})\n{imported.summary}"


def cmd_import_bag(args: argparse.Namespace) -> int:
    """``prru-pin import-bag`` with its parsed options (``prru-pin import-bag --help``).

    Returns:
        The exit code.
    """
    from ..formats.bags import import_bag, write_recording_csv

    check_outputs([args.out], force=args.force, inputs=[args.bag])
    imported = import_bag(
        args.bag,
        load_robot(args),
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
    emit(args, {"out": str(args.out), **imported.to_dict()}, _import_text(imported, args.out))
    return 0


def cmd_import_c3d(args: argparse.Namespace) -> int:
    """``prru-pin import-c3d`` with its parsed options (``prru-pin import-c3d --help``).

    Returns:
        The exit code.
    """
    from ..formats.bags import write_recording_csv
    from ..formats.mocap import import_c3d

    check_outputs([args.out], force=args.force, inputs=[args.c3d, args.joints])
    imported = import_c3d(
        args.c3d,
        args.joints,
        load_robot(args),
        markers=args.markers,
        joint_threshold=args.still_joints,
        marker_threshold=args.still_markers,
        min_duration=args.min_duration,
        max_offset=args.max_offset,
        time_column=args.time_column,
    )
    write_recording_csv(imported, args.out, force=args.force)
    emit(args, {"out": str(args.out), **imported.to_dict()}, _import_text(imported, args.out))
    return 0
