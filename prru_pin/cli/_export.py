"""What a calibration run becomes: ``export`` (the calibrated model as urdf, xacro-yaml,
ur-kinematics or mjcf, reloaded and compared) and ``report`` (its HTML page); and the record in a
report of how its robot was loaded (``robot_load``), which ``export`` replays.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from ..exceptions import InvalidValueError, PrruWarning
from ..loading import load_model
from ..model import ClosedLoopModel, locate_urdf
from ..outputs import check_input_files, check_outputs, write_outputs
from ._inputs import load_robot
from ._options import hold_value, shared_options
from ._render import emit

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


def _file_record(path: str) -> dict[str, str]:
    """A file's absolute path and sha256 (a report's export replays the load only on the same
    files)."""
    from ..provenance import file_digest

    digest = file_digest(path)
    return {"path": str(digest["path"]), "sha256": str(digest["sha256"])}


def load_record(args, clm: ClosedLoopModel, file: str) -> dict[str, object]:
    """``robot_load`` (how ``prru-pin export`` loads the robot again) and ``provenance`` of a
    calibration of ``file``."""
    from ..provenance import provenance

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


def export_all(args, clm: ClosedLoopModel, calibrated: ClosedLoopModel) -> list:
    """``--export KIND=PATH``: each written, reloaded and compared with the calibrated model;
    on a failure the ones written before it are removed."""
    from ..formats.export import export_model

    checks: list = []
    try:
        for kind, path in args.export:
            model, nominal, xacro = _export_models(args, clm, calibrated, kind)
            checks.append(
                export_model(model, kind, path, nominal=nominal, force=args.force, xacro_args=xacro)
            )
    except BaseException:
        remove_exports(checks)
        raise
    return checks


def _export_models(args, nominal: ClosedLoopModel, calibrated: ClosedLoopModel, kind: str):
    """The calibrated and nominal models an export writes and the xacro arguments they were
    loaded with. The xacro overlay of the shipped 3-PRRU loaded from its generated URDF (the
    default robot) is the overlay of its xacro: the calibration is carried over by placement."""
    from ..formats.export import apply_record, model_record

    xacro = {"params": str(Path(args.params).resolve())} if args.params else None
    shipped = Path(locate_urdf("prru.urdf")).resolve()
    if kind == "xacro-yaml" and Path(nominal.source).resolve() == shipped:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PrruWarning)  # the load already warned once
            source = load_model(locate_urdf("prru.urdf.xacro"))
        return apply_record(source, model_record(calibrated)), source, xacro
    return calibrated, nominal, xacro


def remove_exports(checks) -> None:
    for check in checks:
        Path(check.path).unlink(missing_ok=True)


def export_line(check) -> str:
    """One line of an export: what was written and how close its reload came."""
    return (
        f"  exported {check.kind} to {check.path}: reloaded, forward kinematics within "
        f"{check.max_position:.1e} m and {check.max_orientation:.1e} rad of the calibrated "
        f"model over {check.poses} poses (bound {check.tolerance:g})"
    )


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
        prog="prru-pin (report's robot)", parents=[shared_options()["common"]], add_help=False
    )
    parser.add_argument("--hold", type=hold_value, action="append", default=[])
    try:
        ns = parser.parse_args(list(load["argv"]))
    except SystemExit:
        raise InvalidValueError("report", path, "robot_load.argv that loads a robot") from None
    return load_robot(ns), ns


def cmd_export(args: argparse.Namespace) -> int:
    """``prru-pin export`` with its parsed options (``prru-pin export --help``).

    Returns:
        The exit code.
    """
    from ..formats.export import apply_record, export_model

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
    emit(args, check.to_dict(), "\n".join([export_line(check).strip(), *check.notes]))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """``prru-pin report`` with its parsed options (``prru-pin report --help``).

    Returns:
        The exit code.
    """
    from ..html_report import check_html_dependencies, report_html

    check_html_dependencies()
    doc = _read_report(args.report, ("model", "parameters"), "calibrate --report")
    check_outputs([args.html], force=args.force, inputs=[args.report])
    write_outputs({args.html: report_html(doc)}, force=args.force, inputs=[args.report])
    emit(args, {"html": str(args.html)}, f"wrote {args.html}")
    return 0
