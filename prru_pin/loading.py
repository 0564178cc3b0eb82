"""Loading a closed-loop robot from a URDF or xacro file, its home configuration assembled.

The model is described by :mod:`prru_pin.model` (parsing, declarations) and its home closed by
:mod:`prru_pin.kinematics`; this module joins the two, which is why it sits above both.
"""

from __future__ import annotations

from pathlib import Path

from .exceptions import UrdfError
from .kinematics import assemble_home
from .model import ClosedLoopModel, build_model, locate_urdf


def _read_source(urdf: str | Path | None, xacro_args: dict[str, str] | None) -> tuple[str, str]:
    """Return (source description, URDF xml text); expands xacro."""
    path = locate_urdf() if urdf is None else Path(urdf)
    if not path.is_file():
        raise UrdfError(str(path), "no such file")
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
) -> ClosedLoopModel:
    """Load a closed-loop robot from a URDF or xacro file.

    Args:
        urdf: path of a ``.urdf`` or ``.xacro`` file; None loads the shipped 3-PRRU
            (:func:`prru_pin.model.locate_urdf`).
        measured_frame: link of the measured frame; overrides ``<measured_frame>`` and the default
            ``platform``.
        xacro_args: xacro arguments (``{"params": "/path/to.yaml"}``) when ``urdf`` is a xacro.

    Returns:
        The closed-loop model, with its home configuration assembled.

    Raises:
        UrdfError: missing or malformed file, or declarations that do not fit the tree.
        ConvergenceError: the loops cannot be closed near the zero configuration.
    """
    source, xml = _read_source(urdf, xacro_args)
    return load_model_from_string(xml, source=source, measured_frame=measured_frame)


def load_model_from_string(
    xml: str, *, source: str = "<string>", measured_frame: str | None = None
) -> ClosedLoopModel:
    """Load a closed-loop robot from URDF text; see :func:`load_model`."""
    return assemble_home(build_model(xml, source=source, measured_frame=measured_frame))


__all__ = ["load_model", "load_model_from_string"]
