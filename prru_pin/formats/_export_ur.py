"""UR's kinematics YAML of a 6-revolute serial arm, and the forward kinematics it defines.

Part of :mod:`prru_pin.formats.export` (its module docstring describes the kind
``ur-kinematics``).
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pinocchio as pin
import yaml

from .._version import __version__
from ..exceptions import InvalidValueError
from ..model import ClosedLoopModel
from ._files import yaml_float

#: The six segments of UR's kinematics YAML, joint 1 to 6.
UR_SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
#: ``ur_description``'s fixed ``base_link -> base_link_inertia`` (REP-103 base_link, the
#: controller's frames turned by pi about z): the parent frame of the ``shoulder`` entry.
UR_BASE_LINK_M_INERTIA = pin.SE3(pin.utils.rotate("z", math.pi), np.zeros(3))


def _z_onto(axis: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking z onto the unit ``axis``."""
    a = axis / np.linalg.norm(axis)
    v = np.cross([0.0, 0.0, 1.0], a)
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        return np.eye(3) if a[2] > 0 else pin.utils.rotate("x", math.pi)
    return pin.exp3(v / s * math.atan2(s, float(a[2])))


def ur_chain(clm: ClosedLoopModel) -> tuple[list[pin.SE3], pin.SE3]:
    """The six joint origins of a UR-like arm with every joint turning about its local z.

    Joint i's frame is turned by ``R_i`` (``R_i z = axis_i``; joint 1 also by pi about its axis,
    so that ``ur_description``'s ``base_link_inertia`` flip is undone, and joint 6 about its axis
    so that its frame is nearest the measured frame): ``origin_1 = Rz(pi)^-1 M_1 R_1``,
    ``origin_i = R_{i-1}^-1 M_i R_i``, with ``M_i`` the model's joint placements, so that
    ``Rz(pi) prod_i origin_i Rz(q_i) wrist_3_M_measured`` is the model's measured frame at ``q``.

    Args:
        clm: a 6-revolute serial arm (no closures), its measured frame on the sixth joint.

    Returns:
        ``(origins, wrist_3_M_measured)``: the six ``parent_M_joint`` (in ``base_link_inertia``
        for the shoulder), and the fixed placement of the measured frame in the wrist_3 frame.

    Raises:
        InvalidValueError: the model is not such an arm (the reason named).
    """
    model = clm.model
    why = None
    if clm.closures:
        why = f"it has {len(clm.closures)} loop closures (a UR arm is a serial chain)"
    elif model.njoints - 1 != len(UR_SEGMENTS):
        why = f"it has {model.njoints - 1} movable joints, a UR arm 6"
    else:
        for j in range(1, model.njoints):
            if clm.joint_kind(model.names[j]) != "revolute":
                why = f"joint {model.names[j]!r} is {clm.joint_kind(model.names[j])}, not revolute"
            elif model.parents[j] != j - 1:
                why = (
                    f"joint {model.names[j]!r} hangs from {model.names[model.parents[j]]!r}, not "
                    f"from the joint before it (not one serial chain)"
                )
            if why:
                break
        frame = model.frames[clm.measured_frame_id]
        if why is None and frame.parentJoint != len(UR_SEGMENTS):
            why = (
                f"its measured frame {clm.measured_frame!r} moves with joint "
                f"{model.names[frame.parentJoint]!r}, not with the sixth joint"
            )
    if why:
        raise InvalidValueError(
            "model for ur-kinematics", clm.source, f"a 6-revolute serial UR-like arm: {why}"
        )
    names = list(model.names)[1:]
    turns = [_z_onto(clm.joint_axis(n)) for n in names]
    turns[0] = turns[0] @ pin.utils.rotate("z", math.pi)
    j6_M_measured = model.frames[clm.measured_frame_id].placement
    b = turns[-1].T @ j6_M_measured.rotation
    turns[-1] = turns[-1] @ pin.utils.rotate("z", math.atan2(b[1, 0], b[0, 0]))
    origins = []
    parent = UR_BASE_LINK_M_INERTIA.rotation
    for j, turn in enumerate(turns, start=1):
        placement = model.jointPlacements[j]
        origins.append(
            pin.SE3(parent.T @ placement.rotation @ turn, parent.T @ placement.translation)
        )
        parent = turn
    wrist_3_M_measured = pin.SE3(
        parent.T @ j6_M_measured.rotation, parent.T @ j6_M_measured.translation
    )
    return origins, wrist_3_M_measured


def se3_text(placement: pin.SE3) -> str:
    """A placement as URDF ``xyz="..." rpy="..."`` attributes [m, rad]."""
    xyz = " ".join(yaml_float(v) for v in placement.translation)
    rpy = " ".join(yaml_float(v) for v in pin.rpy.matrixToRpy(placement.rotation))
    return f'xyz="{xyz}" rpy="{rpy}"'


def ur_kinematics_text(clm: ClosedLoopModel) -> tuple[str, pin.SE3]:
    """UR's kinematics YAML of a UR-like arm (see :func:`ur_chain`) and ``wrist_3_M_measured``.

    Raises:
        InvalidValueError: not a 6-revolute serial arm with its measured frame on joint 6.
    """
    origins, wrist_3_M_measured = ur_chain(clm)
    entries = []
    for segment, origin in zip(UR_SEGMENTS, origins, strict=True):
        rpy = pin.rpy.matrixToRpy(origin.rotation)
        values = [*origin.translation, *rpy]
        entries.append(
            (segment, dict(zip(("x", "y", "z", "roll", "pitch", "yaw"), values, strict=True)))
        )
    body = "".join(
        f"  {segment}:\n" + "".join(f"    {k}: {yaml_float(v)}\n" for k, v in values.items())
        for segment, values in entries
    )
    digest = hashlib.sha256(body.encode("utf-8")).digest()
    names = ", ".join(list(clm.model.names)[1:])
    header = [
        "# UR kinematics parameters (ur_description's kinematics_parameters_file), written by",
        f"# prru_pin {__version__} from the calibrated model of {clm.source}.",
        f"# Joints 1-6: {names}; each turns about its local z, the joint angles as in that model.",
        "# Each entry is a joint's origin in its parent link: x y z [m], roll pitch yaw [rad].",
        "# Chain: base_link -> base_link_inertia (fixed, yaw pi) -> shoulder ... wrist_3;",
        "# base_link is the calibrated model's root frame.",
        f"# The measured frame {clm.measured_frame!r} in wrist_3_link (fixed; ur_description's",
        f"# tool0 is wrist_3_link itself): {se3_text(wrist_3_M_measured)}",
        "# hash: prru_pin's digest of these values, not the controller's calibration checksum",
        "# (ur_robot_driver compares the two and warns when they differ).",
    ]
    text = (
        "\n".join(header)
        + "\nkinematics:\n"
        + body
        + f"  hash: calib_{int.from_bytes(digest[:8], 'big')}\n"
    )
    return text, wrist_3_M_measured


def ur_kinematics_fk(text: str, q: np.ndarray, wrist_3_M_measured: pin.SE3) -> pin.SE3:
    """The measured frame in base_link at joint angles ``q`` (6,) [rad], from a UR kinematics
    YAML's definition: ``Rz(pi) prod_i origin(x, y, z, roll, pitch, yaw)_i Rz(q_i)`` then
    ``wrist_3_M_measured``.

    Raises:
        InvalidValueError: the text is not such a YAML (the missing key named).
    """
    try:
        kin = yaml.safe_load(text)["kinematics"]
        values = [
            [float(kin[s][k]) for k in ("x", "y", "z", "roll", "pitch", "yaw")] for s in UR_SEGMENTS
        ]
    except (yaml.YAMLError, TypeError, KeyError, ValueError) as exc:
        raise InvalidValueError(
            "UR kinematics YAML",
            type(exc).__name__ + f": {exc}",
            f"kinematics: with {', '.join(UR_SEGMENTS)}, each x y z roll pitch yaw (numbers)",
        ) from exc
    pose = UR_BASE_LINK_M_INERTIA
    for v, angle in zip(values, np.asarray(q, dtype=float), strict=True):
        origin = pin.SE3(pin.rpy.rpyToMatrix(*v[3:]), np.array(v[:3]))
        pose = pose * origin * pin.SE3(pin.utils.rotate("z", float(angle)), np.zeros(3))
    return pose * wrist_3_M_measured
