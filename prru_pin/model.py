"""Load a closed-loop robot from a URDF (or xacro) that follows prru_pin's declarations.

Declarations read from the file (never from Python):

- actuated joints: the joints named in standard ``<transmission>`` elements;
- passive joints: every other movable joint;
- loop closures: ``<loop_closure name=".." type="6d" frame_a="LINK" frame_b="LINK"/>`` extension
  elements (ignored by standard parsers); frame_a and frame_b coincide when assembled;
- the measured frame: the link named by ``<measured_frame link=".."/>``, else the link ``platform``.

The Pinocchio model holds the kinematic tree (one joint per movable URDF joint; fixed joints are
merged into frames). Its configuration ``q`` has one coordinate per joint, in Pinocchio's order.
"""

from __future__ import annotations

import importlib.resources
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import ActuatorLimitError, InvalidValueError, UnknownNameError, UrdfError

#: Closure types that the kinematics and the error model support.
CLOSURE_TYPES = ("6d",)
#: Pinocchio joint models with one coordinate that prru_pin handles, by their shortname prefix.
_SUPPORTED_JOINTS = {"JointModelR": "revolute", "JointModelP": "prismatic"}


def locate_urdf(name: str = "prru.urdf") -> Path:
    """Path of a robot description shipped with the package.

    Args:
        name: file name inside the package's ``urdf`` data folder (``prru.urdf``,
            ``prru.urdf.xacro``, ``prru_params.yaml``).

    Returns:
        The absolute path of the file, wherever the package is installed.

    Raises:
        UnknownNameError: no such file is shipped.
    """
    folder = importlib.resources.files("prru_pin.urdf")
    shipped = sorted(p.name for p in folder.iterdir() if not p.name.startswith("_"))
    if name not in shipped:
        raise UnknownNameError("shipped robot description", name, shipped)
    return Path(str(folder / name))


def locate_example_robot(relative: str) -> Path:
    """Path of a robot description installed by ``example-robot-data`` (it has no Python module).

    Args:
        relative: path under its ``robots`` folder, e.g.
            ``"ur_description/urdf/ur5_joint_limited_robot.urdf"``.

    Raises:
        UrdfError: example-robot-data is not installed or has no such file.
    """
    import sysconfig

    for key in ("purelib", "platlib"):
        robots = Path(sysconfig.get_paths()[key]) / "cmeel.prefix/share/example-robot-data/robots"
        if (robots / relative).is_file():
            return robots / relative
    raise UrdfError(
        relative, "not found under site-packages/cmeel.prefix/share/example-robot-data/robots"
    )


@dataclass(frozen=True)
class LoopClosure:
    """A loop closure: two frames of the tree that coincide in every assembled configuration.

    Attributes:
        name: the closure's name in the URDF.
        type: ``"6d"`` (full pose).
        frame_a, frame_b: link (frame) names; the error model gives frame_b its own 6-vector.
        frame_a_id, frame_b_id: their Pinocchio frame indices.
    """

    name: str
    type: str
    frame_a: str
    frame_b: str
    frame_a_id: int
    frame_b_id: int


@dataclass
class ClosedLoopModel:
    """A Pinocchio kinematic tree plus its closed-loop description.

    Attributes:
        model: the Pinocchio model (never mutated by prru_pin).
        source: where it was read from (path, or ``"<string>"``).
        urdf_xml: the URDF text it was built from (xacro already expanded).
        actuated_joints: names of the actuated joints, in the order of actuator vectors.
        passive_joints: names of the passive joints, in Pinocchio's order.
        closures: the loop closures.
        measured_frame: the name of the measured frame (a link).
        q_home: (nq,) [m or rad] the assembled home configuration.
    """

    model: pin.Model
    source: str
    urdf_xml: str
    actuated_joints: tuple[str, ...]
    passive_joints: tuple[str, ...]
    closures: tuple[LoopClosure, ...]
    measured_frame: str
    q_home: np.ndarray = field(repr=False)
    #: Pinocchio work data reused by every computation (not thread-safe: one model per thread).
    data: pin.Data = field(init=False, repr=False, compare=False)
    #: The kinematics solvers' scratch (frame references into ``data``, last linearisation); built
    #: by :mod:`prru_pin.kinematics` on first use, never copied by ``dataclasses.replace``.
    _kinematics_cache: object = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.data = self.model.createData()
        # cached because the solvers' inner loops read them (a property lookup costs ~10 us)
        jid = self.model.getJointId
        self._actuated_idx = np.array(
            [self.model.joints[jid(n)].idx_q for n in self.actuated_joints], dtype=int
        )
        self._passive_idx = np.array(
            [self.model.joints[jid(n)].idx_q for n in self.passive_joints], dtype=int
        )
        self._measured_frame_id = self.model.getFrameId(self.measured_frame, pin.FrameType.BODY)
        idx = self._actuated_idx
        self._actuator_limits = np.column_stack(
            [self.model.lowerPositionLimit[idx], self.model.upperPositionLimit[idx]]
        )
        self._closure_frames = tuple((c.frame_a_id, c.frame_b_id) for c in self.closures)
        # the limits as Python floats: a few comparisons of floats are cheaper than numpy calls
        self._actuator_bounds = tuple(self._actuator_limits.T.tolist())  # (lower, upper) lists

    @property
    def nq(self) -> int:
        """Number of configuration coordinates."""
        return self.model.nq

    @property
    def actuated_idx(self) -> np.ndarray:
        """(n_act,) indices of the actuated joints in ``q``."""
        return self._actuated_idx

    @property
    def passive_idx(self) -> np.ndarray:
        """(n_pas,) indices of the passive joints in ``q``."""
        return self._passive_idx

    @property
    def measured_frame_id(self) -> int:
        """Pinocchio frame index of the measured frame."""
        return self._measured_frame_id

    @property
    def actuator_limits(self) -> np.ndarray:
        """(n_act, 2) [m or rad] lower and upper limit of each actuated joint."""
        return self._actuator_limits.copy()

    @property
    def n_constraints(self) -> int:
        """Number of scalar closure equations."""
        return 6 * len(self.closures)

    def joint_kind(self, joint: str) -> str:
        """``"revolute"`` or ``"prismatic"``."""
        jid = self._joint_id(joint)
        return _joint_kind(self.model.joints[jid])

    def joint_axis(self, joint: str) -> np.ndarray:
        """(3,) unit axis of a joint in its own (local) frame."""
        jid = self._joint_id(joint)
        return _joint_axis(self.model.joints[jid])

    def check_actuators(self, actuators: np.ndarray) -> np.ndarray:
        """Validate actuator positions against shape and limits.

        Args:
            actuators: (n_act,) [m or rad].

        Returns:
            The actuators as a float array.

        Raises:
            InvalidValueError: wrong shape or not finite.
            ActuatorLimitError: a value outside its limits.
        """
        a = np.asarray(actuators, dtype=float).reshape(-1)
        if a.shape != self._actuated_idx.shape or not np.isfinite(a).all():
            raise InvalidValueError(
                "actuators",
                a.tolist(),
                f"{len(self.actuated_joints)} finite values for {', '.join(self.actuated_joints)}",
            )
        lim = self._actuator_limits
        if (a < lim[:, 0]).any() or (a > lim[:, 1]).any():
            k = int(np.argmax((a < lim[:, 0]) | (a > lim[:, 1])))
            raise ActuatorLimitError(self.actuated_joints[k], a[k], *lim[k])
        return a

    def _joint_id(self, joint: str) -> int:
        if not self.model.existJointName(joint):
            raise UnknownNameError("joint", joint, list(self.model.names)[1:])
        return self.model.getJointId(joint)


def _joint_kind(jmodel) -> str:
    short = jmodel.shortname()
    for prefix, kind in _SUPPORTED_JOINTS.items():
        if short.startswith(prefix) and jmodel.nq == 1 and jmodel.nv == 1:
            return kind
    raise InvalidValueError("joint type", short, "revolute or prismatic joints (one coordinate)")


def _joint_axis(jmodel) -> np.ndarray:
    """Unit axis of a 1-dof joint in its local frame, read from its motion subspace."""
    motion = np.asarray(jmodel.createData().S).reshape(6, -1)[:, 0]  # linear then angular
    kind = _joint_kind(jmodel)
    axis = motion[:3] if kind == "prismatic" else motion[3:]
    return axis / np.linalg.norm(axis)


def _read_source(urdf: str | Path | None, xacro_args: dict[str, str] | None) -> tuple[str, str]:
    """Return (source description, URDF xml text); expands xacro."""
    path = locate_urdf() if urdf is None else Path(urdf)
    if not path.is_file():
        raise UrdfError(str(path), "no such file")
    if path.name.endswith(".xacro"):
        import xacro

        try:
            doc = xacro.process_file(str(path), mappings=dict(xacro_args or {}))
        except Exception as exc:  # xacro raises many types (XacroException, YAML, XML, OSError)
            raise UrdfError(str(path), "xacro failed: " + " ".join(str(exc).split())) from exc
        return str(path), doc.toprettyxml(indent="  ")
    return str(path), path.read_text()


def load_model(
    urdf: str | Path | None = None,
    *,
    measured_frame: str | None = None,
    xacro_args: dict[str, str] | None = None,
) -> ClosedLoopModel:
    """Load a closed-loop robot from a URDF or xacro file.

    Args:
        urdf: path of a ``.urdf`` or ``.xacro`` file; None loads the shipped 3-PRRU
            (:func:`locate_urdf`).
        measured_frame: link of the measured frame; overrides ``<measured_frame>`` and the default
            ``platform``.
        xacro_args: xacro arguments (``{"params": "/path/to.yaml"}``) when ``urdf`` is a xacro.

    Returns:
        The closed-loop model, with its home configuration assembled.

    Raises:
        UrdfError: missing or malformed file, or declarations that do not fit the tree.
    """
    source, xml = _read_source(urdf, xacro_args)
    return load_model_from_string(xml, source=source, measured_frame=measured_frame)


def load_model_from_string(
    xml: str, *, source: str = "<string>", measured_frame: str | None = None
) -> ClosedLoopModel:
    """Load a closed-loop robot from URDF text; see :func:`load_model`."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise UrdfError(source, f"malformed XML: {exc}") from exc
    if root.tag != "robot":
        raise UrdfError(source, f"root element is <{root.tag}>, expected <robot>")
    _check_tree(root, source)
    try:
        model = pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(source, f"Pinocchio could not build the model: {exc}") from exc

    movable = [n for n in list(model.names)[1:]]
    # URDF types of the robot's joints (direct children only: <transmission> also holds <joint>)
    urdf_types = {j.get("name"): j.get("type") for j in root.findall("joint")}
    for name in movable:
        jmodel = model.joints[model.getJointId(name)]
        try:
            _joint_kind(jmodel)
        except InvalidValueError as exc:
            raise UrdfError(
                source, f"joint {name!r} has URDF type {urdf_types.get(name)!r}: {exc}"
            ) from exc

    actuated = []
    for trans in root.iter("transmission"):
        for joint in trans.iter("joint"):
            name = joint.get("name")
            if name not in movable:
                raise UrdfError(
                    source,
                    f"transmission {trans.get('name')!r} names joint {name!r}, which is not a "
                    f"movable joint; movable joints: {', '.join(movable)}",
                )
            if name not in actuated:
                actuated.append(name)
    if not actuated:
        raise UrdfError(source, "no <transmission> declares an actuated joint")
    passive = [n for n in movable if n not in actuated]

    links = {f.name for f in model.frames if f.type == pin.FrameType.BODY}
    closures = []
    for el in root.iter("loop_closure"):
        name, ctype = el.get("name"), el.get("type", "6d")
        if ctype not in CLOSURE_TYPES:
            raise UrdfError(
                source,
                f"loop_closure {name!r} has type {ctype!r}; valid: {', '.join(CLOSURE_TYPES)}",
            )
        ids = []
        for key in ("frame_a", "frame_b"):
            frame = el.get(key)
            if frame not in links:
                raise UrdfError(
                    source,
                    f"loop_closure {name!r}: {key}={frame!r} is not a link of the model; "
                    f"links: {', '.join(sorted(links))}",
                )
            ids.append(model.getFrameId(frame, pin.FrameType.BODY))
        closures.append(LoopClosure(name, ctype, el.get("frame_a"), el.get("frame_b"), *ids))
    n_eq = 6 * len(closures)
    if n_eq != len(passive):
        raise UrdfError(
            source,
            f"{len(closures)} closures give {n_eq} equations for {len(passive)} passive joints; "
            "prru_pin needs a square closure system (non-redundant, fully actuated mechanism)",
        )

    declared = root.find("measured_frame")
    frame = measured_frame or (declared.get("link") if declared is not None else "platform")
    if frame not in links:
        raise UrdfError(
            source, f"measured frame {frame!r} is not a link; links: {', '.join(sorted(links))}"
        )

    clm = ClosedLoopModel(
        model=model,
        source=source,
        urdf_xml=xml,
        actuated_joints=tuple(actuated),
        passive_joints=tuple(passive),
        closures=tuple(closures),
        measured_frame=frame,
        q_home=pin.neutral(model),
    )
    from .kinematics import closure_residual, solve_closure  # kinematics imports this module

    if closures and np.max(np.abs(closure_residual(clm, clm.q_home))) > 1e-12:
        clm.q_home = solve_closure(clm, clm.q_home).q
    return clm


def _check_tree(root: ET.Element, source: str) -> None:
    """Joint parent and child links must exist (Pinocchio reports these only on stderr)."""
    links = {el.get("name") for el in root.findall("link")}
    for joint in root.findall("joint"):
        for key in ("parent", "child"):
            el = joint.find(key)
            link = None if el is None else el.get("link")
            if link not in links:
                raise UrdfError(
                    source,
                    f"joint {joint.get('name')!r}: {key} link {link!r} does not exist; links: "
                    f"{', '.join(sorted(n for n in links if n))}",
                )


def check_configuration(clm: ClosedLoopModel, q: np.ndarray) -> np.ndarray:
    """Validate a configuration's shape and finiteness; returns it as a float array (nq,)."""
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (clm.nq,) or not np.all(np.isfinite(q)):
        raise InvalidValueError("q", q.tolist(), f"{clm.nq} finite values")
    return q


__all__ = [
    "CLOSURE_TYPES",
    "ClosedLoopModel",
    "LoopClosure",
    "check_configuration",
    "load_model",
    "load_model_from_string",
    "locate_example_robot",
    "locate_urdf",
]
