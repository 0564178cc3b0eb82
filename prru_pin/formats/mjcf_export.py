"""MJCF (MuJoCo) export of a nominal or calibrated closed-loop model, with a reload check.

:func:`mjcf_string` writes the model's Pinocchio tree as MuJoCo's XML (MuJoCo's XML reference,
``doc/XMLreference.rst``: ``body``, ``joint``, ``site``, ``equality``, ``actuator``):

- one ``<body>`` per movable joint, nested as the tree is, at the joint's frame (``pos`` and
  ``quat``, scalar first, of ``parentJoint_M_joint``), named by the joint's child link; the fixed
  structure (links on fixed joints, the joints the model holds) is merged into the body it moves
  with, as Pinocchio merges it;
- in each body its ``<joint>``: ``hinge`` (revolute) or ``slide`` (prismatic), the model's name,
  axis and limits (``range``, radians: ``<compiler angle="radian">``), at the body's origin;
- an ``<inertial>`` from the model (Pinocchio's merge of the links' inertias) where the body has
  mass, else :data:`DEFAULT_MASS` and :data:`DEFAULT_INERTIA` (MuJoCo refuses a moving body
  without mass; the kinematics does not use them), said in the file's first comment. The
  model's own inertias are written as they are: MuJoCo refuses one that is not positive definite
  (a URDF point mass), which the kinematics and the reload check never see;
- the measured frame as a ``<site>`` (:func:`mjcf_measured_site` gives its name), and one site per
  closure frame, at the frame's placement in its body;
- the actuated joints' actuators, in the model's actuator order: ``<position>`` servos (``kp``,
  ``ctrlrange`` the joint limits) by default, or ``<motor>`` (force or torque) actuators;
- each loop closure as ``<equality>`` between sites: a ``3d`` (ball) closure a ``connect`` of its
  two sites (their origins coincide), a ``6d`` (rigid) closure a ``weld`` (their frames
  coincide), a ``revolute`` (hinge) closure two ``connect``: the two sites, and two sites
  :data:`HINGE_LEVER` along each frame's z axis (``<site>_z``): both pairs meet exactly when the
  origins and the z axes coincide, the hinge's equations. Sites, not ``body1``/``body2`` with an
  ``anchor``: MuJoCo computes a body-based ``connect``'s point in body2 at ``qpos0`` (every
  joint at 0), where a calibrated model's loops are not closed; the sites hold at every
  assembled configuration.

Numbers are written with ``repr`` (the shortest text that reads back to the same double).
What MJCF cannot express is refused (:class:`~prru_pin.exceptions.InvalidValueError`, naming the
element): a closure type other than ``3d``, ``revolute`` and ``6d``. Geometry, collisions and
solver settings are not written (the model has none).

:func:`mjcf_fk_difference` reloads the text through the package's own MJCF loader
(:func:`prru_pin.loading.load_model`, which reads a ``<mujoco>`` file with
:func:`prru_pin.formats.mjcf.mjcf_to_urdf`: the ``--urdf``/``--mjcf`` path of the CLI) and compares
the measured frame's forward kinematics of both models at given actuator rows.
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..closures import Closure3D, Closure6D, ClosureRevolute, LoopClosure
from ..exceptions import InvalidValueError, PrruError, UrdfError
from ..kinematics import solve_forward_kinematics_batch
from ..loading import load_model
from ..model import ClosedLoopModel

#: Distance [m] along the shared z axis of a hinge closure's second ``connect`` (its ``_z``
#: sites): any length gives the same assembled set; 0.1 m, a link's length on a bench-size robot,
#: weighs the axis alignment like the position in MuJoCo's constraint solver (onshape-to-robot's
#: ``_z`` frames are 0.1 m off too).
HINGE_LEVER = 0.1
#: Mass [kg] written for a body the model gives none (MuJoCo refuses a massless moving body):
#: 1 g, small beside any real link, so that a user adding the real inertias changes little.
DEFAULT_MASS = 1e-3
#: Principal moments [kg m^2] written with :data:`DEFAULT_MASS`: 1 g spread over 3 cm (1e-3 *
#: 0.03^2), at the body's origin.
DEFAULT_INERTIA = 1e-6
#: Position gain of the ``<position>`` servos [N/m or N m/rad]: stiff for a 1 g default body, a
#: figure to change for a simulation with the robot's real inertias.
DEFAULT_KP = 100.0
#: The MJCF equalities of each closure type (a hinge is two connects).
_EQUALITY = {Closure3D.type: "connect", Closure6D.type: "weld", ClosureRevolute.type: "connect"}
#: MuJoCo's world body: no other body may take its name.
_WORLD = "world"


def _servo(kp: float, lower: float, upper: float) -> dict[str, str]:
    return {"kp": _numbers(kp), "ctrlrange": _numbers(lower, upper)}


def _motor(kp: float, lower: float, upper: float) -> dict[str, str]:
    return {}  # a force or torque: neither a gain nor a position range


#: Each actuator element :func:`mjcf_string` writes on the actuated joints: its attributes (from
#: the gain [N/m or N m/rad] and the joint's limits [m or rad]) and how the file's comment says it.
_ACTUATORS = {
    "position": (_servo, "<position> servos, kp {kp!r}, ctrlrange the joint limits"),
    "motor": (_motor, "<motor> (force or torque) actuators"),
}
#: The actuator elements :func:`mjcf_string` can write.
ACTUATOR_KINDS = tuple(_ACTUATORS)


def _numbers(*values: float) -> str:
    return " ".join(repr(float(v) + 0.0) for v in values)  # shortest exact; + 0.0: no "-0"


def _pose(el: ET.Element, parent_M_child: pin.SE3) -> None:
    """``pos`` and ``quat`` (w x y z, w >= 0) of a body or site."""
    quat = pin.Quaternion(parent_M_child.rotation).normalized()
    wxyz = np.r_[quat.w, quat.x, quat.y, quat.z]
    el.set("pos", _numbers(*parent_M_child.translation))
    el.set("quat", _numbers(*(wxyz if wxyz[0] >= 0 else -wxyz)))


class _Names:
    """Unique names: MuJoCo keeps one namespace per element type, but prru_pin's MJCF reader
    turns bodies, sites (each with its fixed joint ``<site>_fixed``) and joints into URDF links
    and joints of one namespace (Pinocchio's frames)."""

    def __init__(self, taken: Iterable[str]):
        self.taken = {_WORLD, *taken}

    def claim(self, wanted: str, suffix: str, *also: str) -> str:
        """``wanted``, else ``wanted + suffix`` (numbered when needed), free together with
        each of its ``also`` suffixed names; claims them."""
        candidates = [wanted, f"{wanted}{suffix}"]
        k = 2
        while True:
            for name in candidates:
                if all(n not in self.taken for n in (name, *(name + a for a in also))):
                    self.taken.update((name, *(name + a for a in also)))
                    return name
            candidates = [f"{wanted}{suffix}{k}"]
            k += 1


@dataclass(frozen=True)
class _Layout:
    """The names :func:`mjcf_string` gives, computed from the model alone.

    Attributes:
        bodies: body name of each Pinocchio joint (index 1..njoints-1).
        sites: ``(frame id, offset along z [m]) -> site name``.
        measured_site: the measured frame's site.
        equalities: ``(tag, site1, site2, name)`` per MJCF equality, in closure order.
    """

    bodies: dict[int, str]
    sites: dict[tuple[int, float], str]
    measured_site: str
    equalities: tuple[tuple[str, str, str, str], ...]


def _layout(clm: ClosedLoopModel) -> _Layout:
    model = clm.model
    names = _Names(model.names[j] for j in range(1, model.njoints))
    bodies: dict[int, str] = {}
    for j in range(1, model.njoints):
        joint_frame = model.getFrameId(model.names[j], pin.FrameType.JOINT)
        child = next(
            (
                f.name
                for f in model.frames
                if f.type == pin.FrameType.BODY and f.parentFrame == joint_frame
            ),
            model.names[j],
        )
        bodies[j] = names.claim(child, "_body")
    sites: dict[tuple[int, float], str] = {}

    def site(frame: int, offset: float = 0.0) -> str:
        key = (frame, offset)
        if key not in sites:
            wanted = model.frames[frame].name + ("_z" if offset else "")
            sites[key] = names.claim(wanted, "_site", "_fixed")
        return sites[key]

    measured = site(clm.measured_frame_id)
    equalities = []
    eq_names = _Names(())
    for c in clm.closures:
        tag = _equality_tag(c)
        pair = (site(c.frame_a_id), site(c.frame_b_id))
        equalities.append((tag, *pair, eq_names.claim(c.name, "_eq")))
        if c.type == ClosureRevolute.type:
            pair = (site(c.frame_a_id, HINGE_LEVER), site(c.frame_b_id, HINGE_LEVER))
            equalities.append((tag, *pair, eq_names.claim(f"{c.name}_z", "_eq")))
    return _Layout(bodies, sites, measured, tuple(equalities))


def _equality_tag(closure: LoopClosure) -> str:
    if closure.type not in _EQUALITY:
        raise InvalidValueError(
            f"type of loop closure {closure.name!r} ({closure.frame_a} - {closure.frame_b})",
            closure.type,
            "a closure MJCF can express: 3d (connect), revolute (two connects) or 6d (weld)",
        )
    return _EQUALITY[closure.type]


def mjcf_measured_site(clm: ClosedLoopModel) -> str:
    """The name of the measured frame's ``<site>`` in :func:`mjcf_string`'s text of ``clm``
    (the frame's name unless a body or joint has it, then ``<frame>_site``)."""
    return _layout(clm).measured_site


def mjcf_string(clm: ClosedLoopModel, *, actuator: str = "position", kp: float = DEFAULT_KP) -> str:
    """An MJCF model of a (nominal or calibrated) closed-loop robot (see the module).

    Args:
        clm: the model.
        actuator: the actuator element on each actuated joint: ``"position"`` (a servo with gain
            ``kp``, ``ctrlrange`` the joint's limits) or ``"motor"`` (a force or torque).
        kp: the ``<position>`` servos' gain [N/m or N m/rad], finite and > 0.

    Returns:
        The MJCF text (root ``<mujoco model=..>``), a first comment saying what was written.

    Raises:
        InvalidValueError: a closure MJCF cannot express (its name and type), an unknown
            ``actuator`` or a ``kp`` that is not finite and > 0.
    """
    if actuator not in ACTUATOR_KINDS:
        raise InvalidValueError("actuator", actuator, f"one of {', '.join(ACTUATOR_KINDS)}")
    if not (np.isfinite(kp) and kp > 0):
        raise InvalidValueError("kp", kp, "a finite gain > 0 [N/m or N m/rad]")
    from .._version import __version__

    layout = _layout(clm)
    model = clm.model
    root = ET.Element("mujoco", model=_model_name(clm))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    worldbody = ET.SubElement(root, "worldbody")
    parents: dict[int, ET.Element] = {0: worldbody}
    defaulted = []
    for j in range(1, model.njoints):  # Pinocchio orders parents first
        name = model.names[j]
        body = ET.SubElement(parents[model.parents[j]], "body", name=layout.bodies[j])
        _pose(body, model.jointPlacements[j])
        parents[j] = body
        if not _inertial(body, model.inertias[j]):
            defaulted.append(layout.bodies[j])
        idx = model.idx_qs[j]
        el = ET.SubElement(
            body,
            "joint",
            name=name,
            type="hinge" if clm.joint_kind(name) == "revolute" else "slide",
            axis=_numbers(*clm.joint_axis(name)),
        )
        lower, upper = model.lowerPositionLimit[idx], model.upperPositionLimit[idx]
        if np.isfinite(lower) and np.isfinite(upper):
            el.set("range", _numbers(lower, upper))
    for (frame, offset), site_name in layout.sites.items():
        f = model.frames[frame]
        site = ET.SubElement(parents[f.parentJoint], "site", name=site_name)
        _pose(site, f.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, offset])))
    if layout.equalities:
        block = ET.SubElement(root, "equality")
        for tag, site1, site2, eq_name in layout.equalities:
            ET.SubElement(block, tag, name=eq_name, site1=site1, site2=site2)
    actuators = ET.SubElement(root, "actuator")
    for joint, (lower, upper) in zip(clm.actuated_joints, clm.actuator_limits, strict=True):
        attrs = {"name": f"{joint}_actuator", "joint": joint}
        ET.SubElement(actuators, actuator, attrs | _ACTUATORS[actuator][0](kp, lower, upper))
    comment = _comment(clm, layout, actuator, kp, defaulted, __version__)
    root.insert(0, ET.Comment(" " + comment.replace("--", "- -") + " "))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def _model_name(clm: ClosedLoopModel) -> str:
    try:
        name = ET.fromstring(clm.urdf_xml).get("name")
    except ET.ParseError:
        name = None
    return name or "prru_pin"


def _inertial(body: ET.Element, inertia: pin.Inertia) -> bool:
    """The body's ``<inertial>`` (about the centre of mass, body axes); False when the model gives
    no mass and the default is written."""
    if inertia.mass > 0:
        (ixx, ixy, ixz), (_, iyy, iyz), (_, _, izz) = inertia.inertia
        ET.SubElement(
            body,
            "inertial",
            pos=_numbers(*inertia.lever),
            mass=_numbers(inertia.mass),
            fullinertia=_numbers(ixx, iyy, izz, ixy, ixz, iyz),
        )
        return True
    ET.SubElement(
        body,
        "inertial",
        pos="0 0 0",
        mass=_numbers(DEFAULT_MASS),
        diaginertia=_numbers(DEFAULT_INERTIA, DEFAULT_INERTIA, DEFAULT_INERTIA),
    )
    return False


def _comment(
    clm: ClosedLoopModel,
    layout: _Layout,
    actuator: str,
    kp: float,
    defaulted: list[str],
    version: str,
) -> str:
    lines = [
        f"Written by prru_pin {version} (prru_pin.mjcf_export) from {clm.source}: "
        "the kinematic tree of its Pinocchio model (one body per movable joint, at the joint's "
        "frame; fixed links merged into the body they move with).",
        f"Measured frame {clm.measured_frame!r}: site {layout.measured_site!r}.",
    ]
    what = _ACTUATORS[actuator][1].format(kp=kp)
    lines.append(f"Actuators: {what}, on {', '.join(clm.actuated_joints)}.")
    for c in clm.closures:
        how = {
            Closure3D.type: "connect of its sites (ball)",
            Closure6D.type: "weld of its sites (rigid)",
            ClosureRevolute.type: (
                f"two connects: its sites and their _z sites {HINGE_LEVER!r} m along z (hinge)"
            ),
        }[c.type]
        lines.append(f"Closure {c.name!r} ({c.type}, {c.frame_a} - {c.frame_b}): {how}.")
    if defaulted:
        lines.append(
            f"No inertia in the model for bodies {', '.join(defaulted)}: written with a default "
            f"{DEFAULT_MASS!r} kg, {DEFAULT_INERTIA!r} kg m^2 about each axis (MuJoCo needs "
            "mass on moving bodies; give the real ones for a simulation)."
        )
    if clm.held_joints:
        held = ", ".join(f"{name} = {value!r}" for name, value, _ in clm.held_joints)
        lines.append(f"Joints held fixed by the model (merged at these values): {held}.")
    return "\n  ".join(lines)


def mjcf_fk_difference(
    clm: ClosedLoopModel, text: str, actuators: ArrayLike
) -> tuple[float, float]:
    """The largest difference of the measured frame between ``clm`` and its MJCF text reloaded.

    The text is written to a temporary file and loaded by :func:`prru_pin.loading.load_model`
    (its MJCF branch, :func:`prru_pin.formats.mjcf.mjcf_to_urdf`), with the measured frame its site
    (:func:`mjcf_measured_site`), every joint kept, the loops closed from ``clm``'s home; forward
    kinematics is then solved on both models at each actuator row.

    Args:
        clm: the model the text was written from (:func:`mjcf_string`).
        text: the MJCF text.
        actuators: (N, n_act) [m or rad] actuator rows, in ``clm.actuated_joints`` order.

    Returns:
        The largest position difference [m] and the largest rotation angle between the two
        orientations [rad] of the measured frame, over the rows.

    Raises:
        UrdfError: the text does not load as an MJCF of the same robot (any error of the
            loader, a joint of ``clm`` missing, loops that do not close, another actuator list),
            with the reason.
        InvalidValueError: ``actuators`` is not (N, n_act) finite values.
        ActuatorLimitError, ConvergenceError, AssemblyModeError: a row that forward kinematics
            cannot solve on either model.
    """
    rows = np.asarray(actuators, dtype=float)
    n_act = len(clm.actuated_joints)
    if rows.ndim != 2 or rows.shape[1] != n_act or not np.isfinite(rows).all():
        raise InvalidValueError(
            "actuators", rows.tolist(), f"an (N, {n_act}) array of finite values [m or rad]"
        )
    model = clm.model
    start = {model.names[j]: float(clm.q_home[model.idx_qs[j]]) for j in range(1, model.njoints)}
    with tempfile.TemporaryDirectory(prefix="prru-pin-mjcf-export-") as folder:
        path = Path(folder) / f"{_model_name(clm)}.xml"
        path.write_text(text, encoding="utf-8")
        try:
            reloaded = load_model(
                path, measured_frame=mjcf_measured_site(clm), prune=False, start=start
            )
        except PrruError as exc:  # the temporary path says nothing: the reason does
            reason = exc.reason if isinstance(exc, UrdfError) else str(exc)
            raise UrdfError("<MJCF export>", f"does not reload as the model: {reason}") from None
    if reloaded.actuated_joints != clm.actuated_joints:
        raise UrdfError(
            "<MJCF export>",
            f"actuated joints {list(reloaded.actuated_joints)} reloaded, expected "
            f"{list(clm.actuated_joints)}",
        )
    ours = solve_forward_kinematics_batch(clm, rows)
    theirs = solve_forward_kinematics_batch(reloaded, rows)
    position = orientation = 0.0
    for a, b in zip(ours, theirs, strict=True):
        oMa, oMb = a.oMplatform, b.oMplatform
        position = max(position, float(np.linalg.norm(oMa.translation - oMb.translation)))
        turn = pin.log3(oMa.rotation.T @ oMb.rotation)
        orientation = max(orientation, float(np.linalg.norm(turn)))
    return position, orientation


__all__ = [
    "ACTUATOR_KINDS",
    "DEFAULT_INERTIA",
    "DEFAULT_KP",
    "DEFAULT_MASS",
    "HINGE_LEVER",
    "mjcf_fk_difference",
    "mjcf_measured_site",
    "mjcf_string",
]
