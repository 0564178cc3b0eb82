"""The input and output adapters: robot descriptions and measurement files in, models and files out.

Readers (text in, URDF text with prru_pin's declarations out; no model, no kinematics):

- :mod:`~prru_pin.formats.sdf` (SDF), :mod:`~prru_pin.formats.mjcf` (MJCF),
  :mod:`~prru_pin.formats.onshape` (onshape-to-robot's ``closing_`` frames),
  :mod:`~prru_pin.formats.sidecar` (Gepetto's loop sidecar YAML),
  :mod:`~prru_pin.formats.reduction` (a published URDF reduced to what moves the measured frame);
- :mod:`~prru_pin.formats.measurements`: the measurement CSV, read and written.

Writers: :mod:`~prru_pin.formats.urdf` (a nominal or calibrated model's URDF),
:mod:`~prru_pin.formats.export` (URDF, xacro overlay, UR kinematics YAML, MJCF, each reloaded and
checked), :mod:`~prru_pin.formats.mjcf_export` (MJCF text). Recorders:
:mod:`~prru_pin.formats.bags` (ROS 2 bags), :mod:`~prru_pin.formats.mocap` (C3D motion capture),
:mod:`~prru_pin.formats.stillness` (still windows of recorded streams).

Importing this package imports none of its modules: each name below loads its module on first use
(PEP 562), so that a reader does not load the writers (kinematics) nor the recorders' optional
dependencies (rosbags, ezc3d).
"""

from __future__ import annotations

from .._lazy import lazy_attributes

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (type checkers: True)

if TYPE_CHECKING:  # the names as type checkers see them; at run time they load on first use
    from ._files import write_json
    from .bags import RecordingImport, import_bag, write_recording_csv
    from .export import EXPORT_KINDS, ExportCheck, apply_record, export_model, model_record
    from .measurements import measurements_csv, read_measurements, write_measurements
    from .mjcf import is_mjcf, mjcf_to_urdf
    from .mjcf_export import mjcf_string
    from .mocap import import_c3d, read_joint_csv
    from .onshape import declare_onshape_closures
    from .reduction import reduce_description
    from .sdf import sdf_to_urdf
    from .sidecar import declare_sidecar_closures, read_sidecar
    from .urdf import urdf_string, write_urdf

#: The module of every public name (keep in step with the imports above and ``__all__``).
_EXPORTS: dict[str, tuple[str, ...]] = {
    "_files": ("write_json",),
    "bags": ("RecordingImport", "import_bag", "write_recording_csv"),
    "export": ("EXPORT_KINDS", "ExportCheck", "apply_record", "export_model", "model_record"),
    "measurements": ("measurements_csv", "read_measurements", "write_measurements"),
    "mjcf": ("is_mjcf", "mjcf_to_urdf"),
    "mjcf_export": ("mjcf_string",),
    "mocap": ("import_c3d", "read_joint_csv"),
    "onshape": ("declare_onshape_closures",),
    "reduction": ("reduce_description",),
    "sdf": ("sdf_to_urdf",),
    "sidecar": ("declare_sidecar_closures", "read_sidecar"),
    "urdf": ("urdf_string", "write_urdf"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = [
    "EXPORT_KINDS",
    "ExportCheck",
    "RecordingImport",
    "apply_record",
    "declare_onshape_closures",
    "declare_sidecar_closures",
    "export_model",
    "import_bag",
    "import_c3d",
    "is_mjcf",
    "measurements_csv",
    "mjcf_string",
    "mjcf_to_urdf",
    "model_record",
    "read_joint_csv",
    "read_measurements",
    "read_sidecar",
    "reduce_description",
    "sdf_to_urdf",
    "urdf_string",
    "write_json",
    "write_measurements",
    "write_recording_csv",
    "write_urdf",
]

if not TYPE_CHECKING:  # hidden from type checkers: they would accept any attribute of the package
    __getattr__, __dir__ = lazy_attributes(__name__, _MODULE_OF, __all__, globals())
