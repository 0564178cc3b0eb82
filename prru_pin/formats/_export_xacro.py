"""The calibration overlay YAML that an overlay-reading xacro composes onto its joint origins.

Part of :mod:`prru_pin.formats.export` (its module docstring describes the kind ``xacro-yaml``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pinocchio as pin

from .._version import __version__
from ..exceptions import ExportCheckError
from ..model import ClosedLoopModel, locate_urdf
from ._files import yaml_float
from .reduction import joint_origin, template_origin
from .urdf import urdf_string

#: A joint's overlay correction is written when it moves the origin by more than this [m or rad
#: per entry of the homogeneous matrix]: Pinocchio's URDF parser and the xacro's numbers differ by
#: rounding (~1e-16) on every joint, which the overlay would otherwise list as corrections.
OVERLAY_ZERO = 1e-15


#: The xacro argument of the calibration overlay (``urdf/calibration.xacro``).
OVERLAY_ARG = "calibration"
#: The macro a xacro writes each joint origin with to read the overlay.
OVERLAY_MACRO = "calibrated_origin"


def _overlay_refusal(clm: ClosedLoopModel) -> str:
    return (
        f"{clm.source} is not a xacro that reads a calibration overlay; the shipped "
        f"{locate_urdf('prru.urdf.xacro')} does; to give your own xacro one, add "
        f'<xacro:include filename="{locate_urdf("calibration.xacro")}"/> and write each joint\'s '
        f'<origin xyz=".." rpy=".."/> as <xacro:{OVERLAY_MACRO} joint="NAME" xyz=".." rpy=".."/>, '
        "then export a model loaded from that xacro (apply_record carries a calibration over "
        "to it), or export --as urdf"
    )


def _written_origins(clm: ClosedLoopModel) -> dict[str, pin.SE3]:
    """``parent_M_child`` of every joint of the model's URDF (:func:`urdf_string`: the published
    joints, their origins from the Pinocchio model, checked there)."""
    root = ET.fromstring(urdf_string(clm))
    return {str(j.get("name")): joint_origin(j, clm.source) for j in root.findall("joint")}


def _joint_corrections(
    clm: ClosedLoopModel, nominal: ClosedLoopModel | None, kind: str, path: str
) -> dict[str, pin.SE3]:
    """``nominal_M_calibrated`` of every URDF joint origin that the calibration moved."""
    template = ET.fromstring(clm.urdf_xml).findall("joint")
    origins = _written_origins(clm)
    added = sorted(set(origins) - {str(j.get("name")) for j in template})
    if added:
        raise ExportCheckError(
            kind,
            path,
            f"the calibration moved the measured frame off link {clm.measured_frame!r}, which is "
            f"a movable joint's child (the URDF adds joint {added[0]!r} for it); a joint-origin "
            "overlay cannot express that: export --as urdf",
        )
    if nominal is None:  # the template's origins: what the xacro writes without the overlay
        reference = {
            str(j.get("name")): joint_origin(j, clm.source, template_origin(j)) for j in template
        }
    else:
        reference = _written_origins(nominal)
    if sorted(reference) != sorted(origins):
        raise ExportCheckError(
            kind,
            path,
            f"the nominal model {getattr(nominal, 'source', clm.source)} has joints "
            f"{sorted(reference)}, the calibrated one {sorted(origins)}: give the nominal robot "
            "it was calibrated from",
        )
    corrections = {}
    for name, calibrated in origins.items():
        correction = reference[name].actInv(calibrated)
        if np.max(np.abs(correction.homogeneous - np.eye(4))) > OVERLAY_ZERO:
            corrections[name] = correction
    return corrections


def overlay_text(
    clm: ClosedLoopModel,
    *,
    nominal: ClosedLoopModel | None = None,
    xacro_args: Mapping[str, str] | None = None,
) -> str:
    """The calibration overlay YAML of a model loaded from an overlay-reading xacro.

    Args:
        clm: the calibrated model.
        nominal: the nominal model the corrections are relative to; None: the origins of the
            model's own template text (what the xacro writes without the overlay).
        xacro_args: the xacro arguments the model was loaded with (recorded in the comments).

    Returns:
        YAML text: ``joint_corrections: {joint: {xyz: [3] [m], rpy: [3] [rad]}}``, the
        ``nominal_M_calibrated`` of each joint origin moved by more than :data:`OVERLAY_ZERO`.

    Raises:
        ExportCheckError: the model was not loaded from such a xacro (the line says which
            xacros read the overlay and what to add to one's own), or its measured frame was
            moved off a movable joint's child link.
    """
    return overlay_yaml(clm, nominal, dict(xacro_args or {}), "xacro-yaml", "<text>")


def _overlay_source(clm: ClosedLoopModel, kind: str, path: str) -> Path:
    source = Path(clm.source)
    try:
        readable = source.name.endswith(".xacro") and OVERLAY_MACRO in source.read_text("utf-8")
    except (OSError, UnicodeDecodeError):
        readable = False
    if not readable:
        raise ExportCheckError(kind, path, _overlay_refusal(clm))
    return source


def overlay_yaml(
    clm: ClosedLoopModel,
    nominal: ClosedLoopModel | None,
    xacro_args: dict[str, str],
    kind: str,
    path: str,
) -> str:
    """The overlay YAML of :func:`overlay_text`; errors name ``kind`` and ``path``."""
    source = _overlay_source(clm, kind, path)
    corrections = _joint_corrections(clm, nominal, kind, path)
    args = " ".join(f"{k}:={v}" for k, v in sorted(xacro_args.items()) if k != OVERLAY_ARG)
    lines = [
        f"# Calibration overlay of {source}, written by prru_pin {__version__}.",
        f"# Expand it with: xacro {source} {args + ' ' if args else ''}{OVERLAY_ARG}:=THIS_FILE",
        "# joint_corrections: per joint, nominal_M_calibrated of its <origin> (xyz [m], rpy [rad],",
        "# URDF roll-pitch-yaw), composed onto the nominal origin by calibration.xacro's",
        f"# {OVERLAY_MACRO} macro: origin_calibrated = origin_nominal * correction. Joints not",
        f"# listed keep their nominal origin ({len(corrections)} corrected).",
        "prru_pin_overlay: 1",
        f"measured_frame: {clm.measured_frame}",
        "joint_corrections:" + ("" if corrections else " {}"),
    ]
    for name, correction in corrections.items():
        xyz = ", ".join(yaml_float(v) for v in correction.translation)
        rpy = ", ".join(yaml_float(v) for v in pin.rpy.matrixToRpy(correction.rotation))
        lines += [f"  {name}:", f"    xyz: [{xyz}]", f"    rpy: [{rpy}]"]
    return "\n".join(lines) + "\n"
