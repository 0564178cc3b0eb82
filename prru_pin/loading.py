"""Loading a closed-loop robot from a URDF or xacro file, its home configuration assembled.

The model is described by :mod:`prru_pin.model` (parsing, declarations) and its home closed by
:mod:`prru_pin.kinematics`; this module joins the two, which is why it sits above both. Loops in
other conventions become ``<loop_closure>`` declarations on the way: onshape-to-robot's
``closing_`` frames (:mod:`prru_pin.onshape`) and the loop joints of an SDF (:mod:`prru_pin.sdf`,
which also writes the SDF as URDF). A published description is then reduced to what moves the
measured frame (:mod:`prru_pin.reduction`) before Pinocchio builds the tree.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from .exceptions import InvalidValueError, UrdfError
from .kinematics import assemble_home
from .model import ClosedLoopModel, build_model, locate_urdf
from .onshape import declare_onshape_closures
from .reduction import reduce_description
from .sdf import sdf_to_urdf


def _is_sdf(urdf: str | Path | None) -> bool:
    return urdf is not None and Path(urdf).suffix == ".sdf"


def _read_source(
    urdf: str | Path | None, xacro_args: dict[str, str] | None, sdf_args: dict | None
) -> tuple[str, str]:
    """Return (source description, URDF xml text); expands xacro, writes an SDF as URDF
    (:func:`prru_pin.sdf.sdf_to_urdf` with ``sdf_args``)."""
    path = locate_urdf() if urdf is None else Path(urdf)
    if not path.is_file():
        raise UrdfError(str(path), "no such file")
    if _is_sdf(path):
        return str(path), sdf_to_urdf(path, **(sdf_args or {}))
    if path.name.endswith(".xacro"):
        import xacro  # imported on demand: a plain URDF needs none of xacro's start-up

        try:
            doc = xacro.process_file(str(path), mappings=dict(xacro_args or {}))
        except Exception as exc:  # xacro raises many types (XacroException, YAML, XML, OSError)
            raise UrdfError(str(path), "xacro failed: " + " ".join(str(exc).split())) from exc
        return str(path), doc.toprettyxml(indent="  ")
    try:
        return str(path), path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise UrdfError(str(path), f"not UTF-8 text (byte {exc.start}: {exc.reason})") from None


def load_model(
    urdf: str | Path | None = None,
    *,
    measured_frame: str | None = None,
    xacro_args: dict[str, str] | None = None,
    closures: Mapping[str, str] | None = None,
    mjcf: str | Path | None = None,
    actuated: Sequence[str] = (),
    locked: Sequence[str] = (),
    root_link: str | None = None,
    ik_task: Sequence[str] = (),
    hold: Mapping[str, float] | None = None,
    prune: bool = True,
) -> ClosedLoopModel:
    """Load a closed-loop robot from a URDF, xacro or SDF file.

    The description is loaded as published: ``continuous`` joints become revolute with limits
    -2 pi .. 2 pi rad, ``floating`` and ``planar`` joints (a mobile base) are held at their file
    pose, and every joint that cannot move the measured frame (off the path from the root link
    and off every loop acting on it: grippers, a head, the other arm, wheels) is held, with its
    transmission ignored and the closures of its loops dropped. A held joint is fixed at its
    ``hold`` value, else 0 within its limits, else the midpoint of its limits; the model lists
    them (:attr:`ClosedLoopModel.held_joints`, :attr:`ClosedLoopModel.notes`) and its export is
    the published file with calibrated origins (:func:`prru_pin.io.urdf_string`). See
    :mod:`prru_pin.reduction`.

    Args:
        urdf: path of a ``.urdf``, ``.xacro`` or ``.sdf`` file; None loads the shipped 3-PRRU
            (:func:`prru_pin.model.locate_urdf`).
        measured_frame: link of the measured frame; overrides ``<measured_frame>`` and the default
            ``platform``.
        xacro_args: xacro arguments (``{"params": "/path/to.yaml"}``) when ``urdf`` is a xacro.
        closures: closure type by name for loops the file does not type (onshape-to-robot's
            ``closing_<name>`` pairs: ``{"knee": "3d"}``).
            For an SDF: ``{joint: type}`` for joints cut to close loops
            (:func:`prru_pin.sdf.sdf_to_urdf`'s ``closure_types``).
        mjcf: the MJCF exported beside an onshape-to-robot URDF (its ``<equality>`` elements
            type the loops).
        locked: joint names or ``fnmatch`` patterns of joints held (every format; an SDF's are
            fixed at its file pose by :func:`prru_pin.sdf.sdf_to_urdf`, whatever ``hold`` says).
        actuated, root_link, ik_task: SDF only (an SDF has no transmissions): the actuated
            joints in actuator order, the tree's root, the ``<ik_task>`` components; see
            :func:`prru_pin.sdf.sdf_to_urdf`.
        hold: ``{joint: value [m or rad]}`` at which held joints are fixed (other names are the
            measurement reader's: the values of joints the model keeps; it refuses unknown ones).
        prune: hold every joint that cannot move the measured frame (False: keep every
            revolute, prismatic and continuous joint).

    Returns:
        The closed-loop model, with its home configuration assembled.

    Raises:
        UrdfError: missing or malformed file, declarations that do not fit the tree, or a
            ``mimic`` joint that moves the measured frame.
        UnknownNameError: a ``locked`` pattern that matches no movable joint.
        InvalidValueError: a ``hold`` value outside its joint's limits.
        ConvergenceError: the loops cannot be closed near the zero configuration.
    """
    sdf = _is_sdf(urdf)
    if sdf and (mjcf is not None or xacro_args):
        raise InvalidValueError("mjcf / xacro_args", "given for an SDF", "URDF or xacro only")
    sdf_only = {"actuated": actuated, "root_link": root_link, "ik_task": ik_task}
    given = sorted(k for k, v in sdf_only.items() if v)
    if given and not sdf:
        raise InvalidValueError(", ".join(given), "given for a URDF", "an .sdf file (SDF only)")
    sdf_args = {
        "root_link": root_link,
        "actuated": actuated,
        "measured_frame": measured_frame,
        "locked": locked,
        "closure_types": closures,  # an SDF's loop joints: the closures are typed there
        "ik_task": ik_task,
    }
    source, xml = _read_source(urdf, xacro_args, sdf_args if sdf else None)
    return load_model_from_string(
        xml,
        source=source,
        measured_frame=measured_frame,
        closures=None if sdf else closures,
        mjcf=mjcf,
        locked=() if sdf else locked,
        hold=hold,
        prune=prune,
    )


def load_model_from_string(
    xml: str,
    *,
    source: str = "<string>",
    measured_frame: str | None = None,
    closures: Mapping[str, str] | None = None,
    mjcf: str | Path | None = None,
    locked: Sequence[str] = (),
    hold: Mapping[str, float] | None = None,
    prune: bool = True,
) -> ClosedLoopModel:
    """Load a closed-loop robot from URDF text; see :func:`load_model`."""
    if closures or mjcf is not None or "closing_" in xml:  # else nothing to declare: skip a parse
        xml = declare_onshape_closures(xml, types=closures, mjcf=mjcf, source=source)
    xml = reduce_description(
        xml, source=source, measured_frame=measured_frame, locked=locked, hold=hold, prune=prune
    )
    return assemble_home(build_model(xml, source=source, measured_frame=measured_frame))


__all__ = ["load_model", "load_model_from_string"]
