"""Loading a closed-loop robot from a URDF or xacro file, its home configuration assembled.

The model is described by :mod:`prru_pin.model` (parsing, declarations) and its home closed by
:mod:`prru_pin.kinematics`; this module joins the two, which is why it sits above both. Loops in
other conventions become ``<loop_closure>`` declarations on the way: onshape-to-robot's
``closing_`` frames (:mod:`prru_pin.formats.onshape`) and the loop joints of an SDF
(:mod:`prru_pin.formats.sdf`, which also writes the SDF as URDF). A published description is then
reduced to what moves the measured frame (:mod:`prru_pin.formats.reduction`) before Pinocchio builds
the tree.

Files as exporters write them (:func:`load_model`):

- a movable joint whose ``<limit>`` lacks ``lower`` or ``upper`` (URDF reads 0), or that has
  no ``<limit>``, gets its start value (``start``, else 0) +-
  :data:`DEFAULT_REVOLUTE_HALF_RANGE` rad or +- :data:`DEFAULT_PRISMATIC_HALF_RANGE` m; a
  file that gives one bound gets the other one the same width away. A
  :class:`~prru_pin.exceptions.PrruWarning` and a note name the joints; ``limits`` gives the
  real ranges (and overrides the file's);
- ``start`` gives the configuration the loops are closed from (its actuated values are held),
  for a file not assembled at q = 0;
- an overconstrained closure system that does not close, whose least-squares residual (at
  its stationary point, Gauss-Newton on the passive joints from the start) is at most
  :data:`ROUNDING_LEVEL` (numbers rounded by an exporter), loads with a warning naming the
  residual and the worst closure: its ``q_home`` is that least-squares point and its
  ``cautions`` say so. The solvers close loops to
  :data:`prru_pin.kinematics.CLOSURE_TOL` and refuse such a model (forward kinematics,
  sampling, identification need configurations that are solutions: a model closed to 1e-6
  would give poses that are none and Jacobians whose rank decisions are rounding noise); its
  one use is the repair, the smallest parameter change that closes its loops:
  ``prru_pin.repair.repair_geometry(clm).model`` (CLI: ``--repair-geometry``);
- a passive closure Jacobian that is singular (sigma_min / sigma_max <
  :data:`SINGULAR_RTOL`) at home or at a few seeded poses warns, naming the passive joints
  of its null space (an underactuated mechanism, a joint that spins freely); the model's
  ``cautions`` keep it for later errors.
"""

from __future__ import annotations

import ctypes
import importlib
import math
import multiprocessing as mp
import os
import signal
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import NoReturn

import numpy as np

from .exceptions import (
    AssemblyModeError,
    ConvergenceError,
    InvalidValueError,
    PrruWarning,
    UnknownNameError,
    UrdfError,
)
from .formats.mjcf import is_mjcf, mjcf_to_urdf
from .formats.onshape import declare_onshape_closures
from .formats.reduction import closest_first, reduce_description
from .formats.sdf import sdf_to_urdf
from .formats.sidecar import declare_sidecar_closures, sidecar_beside
from .kinematics import (
    assemble_home,
    linearize_closure,
    solve_forward_kinematics,
)
from .model import (
    CAUTION_INCONSISTENT,
    CAUTION_SINGULAR,
    ClosedLoopModel,
    build_model,
    locate_urdf,
)

#: Range [rad] a revolute joint gets when its file gives no ``lower`` / ``upper``, about its start
#: value (``start``, else 0): one turn, the range of an unlimited hinge read as one coordinate.
DEFAULT_REVOLUTE_HALF_RANGE = math.pi
#: The same for a prismatic joint [m]: 0.1 m either way, the stroke of a bench-size actuator (the
#: file says nothing; ``limits`` gives the real one).
DEFAULT_PRISMATIC_HALF_RANGE = 0.1
#: Least-squares closure residual [m or rad] of an overconstrained system that rounded numbers
#: explain (6 significant digits of a 1 m robot leave ~1e-6; kinematics' assembly hint uses the
#: same bound); such a model loads with a warning, a larger one is refused.
ROUNDING_LEVEL = 1e-4
#: The passive closure Jacobian is singular when sigma_min / sigma_max is below this: a joint
#: that the closures do not determine leaves rounding (~1e-16, measured 5e-17 on a finger and a
#: free spin), a well-posed mechanism away from its singularities 1e-3 or more; 1e-10 is far from
#: both.
SINGULAR_RTOL = 1e-10
#: A passive joint is named in a singular direction when its weight in the null space is above
#: this (a free spin has weight 1, rounding leaves 1e-15).
_NULL_WEIGHT = 1e-6
#: Address space [bytes] a xacro's evaluation may add to the process it runs in (a forked child):
#: a robot description is at most a few MB of text, its DOM some times that; a 4 GB string
#: built by one expression fails at once instead of taking the machine's memory for 40 s.
XACRO_MEMORY = 2**30
#: Wall-clock bound [s] of a xacro's evaluation: the shipped one takes ~0.03 s (fork included),
#: a large published one seconds; an expression that does not end is stopped here.
XACRO_SECONDS = 30.0
#: Longest URDF text [characters] a xacro may expand to: 64 Mi, ten times the largest published
#: descriptions (meshes are files, not text); more is an expression that builds a huge value.
XACRO_MAX_CHARS = 64 * 2**20
#: Generic poses (besides home) the singularity check runs forward kinematics at, in a quarter of
#: the actuator range about home, seeded (a structural singularity shows at any pose).
_SINGULARITY_POSES = 2
#: Gauss-Newton iterations of the least-squares home of inconsistent loops (it converges in a few:
#: the residual is at rounding level, so Gauss-Newton is nearly Newton).
_LEAST_SQUARES_ITERATIONS = 30
#: Least-squares stationarity: |J_p^T r| below this fraction of |J_p| |r| (as kinematics' hint).
_STATIONARY_RTOL = 1e-6


def _is_sdf(urdf: str | Path | None) -> bool:
    return urdf is not None and Path(urdf).suffix == ".sdf"


def _read_source(
    urdf: str | Path | None, xacro_args: dict[str, str] | None, sdf_args: dict | None
) -> tuple[str, str]:
    """Return (source description, URDF xml text); expands xacro, writes an SDF as URDF
    (:func:`prru_pin.formats.sdf.sdf_to_urdf` with ``sdf_args``)."""
    path = locate_urdf() if urdf is None else Path(urdf)
    if not path.is_file():
        raise UrdfError(str(path), "no such file")
    if _is_sdf(path):
        return str(path), sdf_to_urdf(path, **(sdf_args or {}))
    if is_mjcf(path):  # a MuJoCo model, any suffix: written as URDF with its loops and actuators
        return str(path), mjcf_to_urdf(path)
    if path.name.endswith(".xacro"):
        return str(path), _expand_xacro(path, dict(xacro_args or {}))
    try:
        return str(path), path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise UrdfError(str(path), f"not UTF-8 text (byte {exc.start}: {exc.reason})") from None


def _expand_xacro(path: Path, mappings: dict[str, str]) -> str:
    """The URDF text of a xacro, evaluated in a forked child under :data:`XACRO_MEMORY`,
    :data:`XACRO_SECONDS` and :data:`XACRO_MAX_CHARS` (one line naming the bound exceeded)."""
    if not hasattr(os, "fork"):  # Windows: evaluated here, without the bounds
        kind, text = _xacro_outcome(path, mappings)
    else:
        importlib.import_module("xacro")  # once, here: each forked child inherits it
        # os.fork, not multiprocessing.Process: that refuses to start from a daemonic process
        # (a Dask or Pool worker); the child needs no import either way (a few ms)
        receiver, sender = mp.Pipe(duplex=False)
        parent = os.getpid()
        # Ctrl-C and SIGTERM held across the fork: neither runs the parent's handler in the child
        # before it sets its own, nor arrives in the parent before the try that kills the child
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        pid = os.fork()
        if pid == 0:
            _run_xacro_child(path, mappings, sender, parent, mask)
        sender.close()  # the child's end: recv then sees EOF if the child dies
        status = None
        try:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # one held arrives here, in the try
            if not receiver.poll(XACRO_SECONDS):
                raise UrdfError(
                    str(path),
                    f"xacro evaluation ran longer than {XACRO_SECONDS:g} s (a macro or "
                    "expression that does not end?); stopped",
                )
            try:
                kind, text = receiver.recv()
            except EOFError:
                status = os.waitpid(pid, 0)[1]
                raise UrdfError(
                    str(path),
                    "xacro evaluation ended without a result (exit code "
                    f"{os.waitstatus_to_exitcode(status)})",
                ) from None
        finally:
            receiver.close()
            if status is None:
                os.kill(pid, signal.SIGKILL)  # done or not, the child has nothing more to give
                os.waitpid(pid, 0)
    if kind != "ok":
        raise UrdfError(str(path), text)
    return text


def _run_xacro_child(
    path: Path, mappings: dict[str, str], sender, parent: int, mask: set
) -> NoReturn:
    """The forked child of :func:`_expand_xacro`: bound it, evaluate, send the outcome, and end
    without running the parent's exit handlers. ``mask``: the signal mask before the fork (the
    child starts with SIGINT and SIGTERM held)."""
    code = 1
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it kills the child
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler (its cleanup)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        _bound_child(parent)
        sender.send(_xacro_outcome(path, mappings))
        sender.close()
        code = 0
    finally:
        os._exit(code)


def _bound_child(parent: int) -> None:
    """Bound this forked child: address space its present size plus :data:`XACRO_MEMORY`, CPU
    time :data:`XACRO_SECONDS` (and on Linux, killed with its parent): a parent killed (SIGTERM,
    SIGKILL) leaves no evaluation running."""
    try:
        import resource
    except ImportError:  # not Unix: the parent's time bound only
        return
    try:
        # SIGKILL when the parent dies (Linux prctl PR_SET_PDEATHSIG = 1); a parent already gone
        # is seen by the getppid check
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):  # no prctl (macOS): the CPU bound below ends it
        pass
    if os.getppid() != parent:
        os._exit(1)
    # a fork starts with no CPU time used: SIGXCPU ends a busy orphan a second after the bound
    cpu = int(XACRO_SECONDS) + 1
    soft, hard = resource.getrlimit(resource.RLIMIT_CPU)
    if soft == resource.RLIM_INFINITY or cpu < soft:  # a lower limit already set is kept
        resource.setrlimit(resource.RLIMIT_CPU, (cpu, hard))
    try:
        with open("/proc/self/statm") as fh:  # the parent's mappings, inherited, are not counted
            start = int(fh.read().split()[0]) * resource.getpagesize()
    except (OSError, ValueError):  # no /proc (macOS, which does not enforce RLIMIT_AS anyway)
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    bound = start + XACRO_MEMORY  # a lower limit already set (ulimit -v) is kept
    if soft == resource.RLIM_INFINITY or bound < soft:
        resource.setrlimit(resource.RLIMIT_AS, (bound, hard))


def _xacro_outcome(path: Path, mappings: dict[str, str]) -> tuple[str, str]:
    """("ok", URDF text) or ("error", the reason) of evaluating a xacro."""
    import xacro  # imported on demand: a plain URDF needs none of xacro's start-up
    from xacro import substitution_args

    missing: list[str] = []  # packages $(find) did not find
    find = substitution_args._eval_find

    def _find_noting(pkg: str) -> str:
        try:
            return find(pkg)
        except Exception:  # ImportError (no ROS) or the ROS index's PackageNotFoundError
            missing.append(pkg)
            raise

    substitution_args._eval_find = _find_noting
    try:
        text = xacro.process_file(str(path), mappings=mappings).toprettyxml(indent="  ")
    except MemoryError:
        return "error", (
            f"xacro evaluation needed more than {XACRO_MEMORY / 2**30:g} GiB of memory (a "
            "property or expression that builds a huge value?); stopped"
        )
    except Exception as exc:  # xacro raises many types (XacroException, YAML, XML, OSError)
        return "error", _xacro_reason(exc, missing)
    finally:
        substitution_args._eval_find = find
    if len(text) > XACRO_MAX_CHARS:
        return "error", (
            f"xacro output is {len(text)} characters, more than {XACRO_MAX_CHARS} (a robot "
            "description is at most a few MB; an expression that builds a huge value?)"
        )
    return "ok", text


def _xacro_reason(exc: Exception, missing: list[str]) -> str:
    """The one-line reason of a failed xacro evaluation (``missing``: packages $(find) missed)."""
    if missing:
        pkg = missing[-1]
        return (
            f"$(find {pkg}): package {pkg!r} not found; $(find) needs a ROS package path (a "
            "sourced ROS 2 workspace with ament_index_python). Without ROS, expand the xacro "
            f"where it is installed (xacro FILE > robot.urdf) and pass that URDF, or write the "
            f"path instead of $(find {pkg}) ($(dirname) is this file's folder)"
        )
    chain: list[BaseException] = []
    cause: BaseException | None = exc
    while cause is not None and cause not in chain:  # xacro wraps the cause in .exc
        chain.append(cause)
        cause = getattr(cause, "exc", None) or cause.__cause__ or cause.__context__
    if any(isinstance(c, RecursionError) for c in chain):
        return (
            "xacro evaluation recursed too deeply (a macro that calls itself, or includes "
            "that include each other?)"
        )
    if any(isinstance(c, MemoryError) for c in chain):
        return (
            f"xacro evaluation needed more than {XACRO_MEMORY / 2**30:g} GiB of memory (a "
            "property or expression that builds a huge value?); stopped"
        )
    return "xacro failed: " + " ".join(str(exc).split())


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
    limits: Mapping[str, tuple[float, float]] | None = None,
    start: Mapping[str, float] | None = None,
    loops: str | Path | None = None,
) -> ClosedLoopModel:
    """Load a closed-loop robot from a URDF, xacro, SDF or MJCF file.

    The description is loaded as published (:mod:`prru_pin.formats.reduction`): ``continuous``
    joints become revolute (-2 pi .. 2 pi rad), ``floating`` and ``planar`` ones are held at their
    file pose, and every joint that cannot move the measured frame (a gripper, a head, the other
    arm) is held at its ``hold`` value, else 0 within its limits, else mid-limits, its transmission
    ignored; the model lists them (:attr:`ClosedLoopModel.held_joints`, ``.notes``). Files as
    exporters write them (missing limits, start, rounded loops, singular closures): see the module.

    Args:
        urdf: path of a ``.urdf``, ``.xacro`` or ``.sdf`` file; None loads the shipped 3-PRRU
            (:func:`prru_pin.model.locate_urdf`).
        measured_frame: link of the measured frame; overrides ``<measured_frame>`` and the default
            ``platform``.
        xacro_args: xacro arguments (``{"params": "/path/to.yaml"}``) when ``urdf`` is a xacro.
        closures: closure type by name for loops the file does not type (onshape-to-robot's
            ``closing_<name>`` pairs: ``{"knee": "3d"}``). For an SDF: ``{joint: type}`` for
            joints cut to close loops (:func:`prru_pin.formats.sdf.sdf_to_urdf`'s
            ``closure_types``).
        mjcf: the MJCF exported beside an onshape-to-robot URDF (its ``<equality>`` elements
            type the loops).
        locked: joint names or ``fnmatch`` patterns of joints held (every format; an SDF's at
            its file pose by :func:`prru_pin.formats.sdf.sdf_to_urdf`, whatever ``hold`` says).
        actuated, root_link, ik_task: SDF only (an SDF has no transmissions): the actuated
            joints in actuator order, the tree's root, the ``<ik_task>`` components; see
            :func:`prru_pin.formats.sdf.sdf_to_urdf`.
        hold: ``{joint: value [m or rad]}`` at which held joints are fixed (other names are the
            measurement reader's: the values of joints the model keeps; it refuses unknown ones).
        prune: hold every joint that cannot move the measured frame (False: keep every
            revolute, prismatic and continuous joint).
        limits: ``{joint: (lower, upper) [m or rad]}`` of movable joints, replacing the file's.
        start: ``{joint: value [m or rad]}`` of movable joints: where the loops are closed from
            (the other joints start at 0); the actuated values are held.
        loops: a sidecar YAML declaring the loops and motors of a URDF or xacro
            (:mod:`prru_pin.formats.sidecar`, the schema of the Gepetto parallel-robot
            descriptions); None: the one found beside the file by name
            (:func:`prru_pin.formats.sidecar.sidecar_beside`), if any, for a file that declares no
            ``<loop_closure>`` itself.

    Returns:
        The closed-loop model, with its home configuration assembled (or at the least-squares
        point of loops inconsistent at rounding level, see above).

    Raises:
        UrdfError: missing or malformed file, declarations that do not fit the tree, a
            ``mimic`` joint that moves the measured frame, or a xacro whose evaluation exceeds
            :data:`XACRO_MEMORY`, :data:`XACRO_SECONDS` or :data:`XACRO_MAX_CHARS`, recurses
            without end, or names a package ``$(find)`` does not find (each named).
        UnknownNameError: a ``locked`` pattern that matches no movable joint, or a ``limits``
            or ``start`` name that is no movable joint (closest names first).
        InvalidValueError: a ``hold`` or ``start`` value outside its joint's limits, or a
            ``limits`` range that is not finite with lower < upper.
        ConvergenceError: the loops cannot be closed near the start (zero) configuration.
    """
    sdf = _is_sdf(urdf)
    _check_format_options(sdf, mjcf, xacro_args, loops, actuated, root_link, ik_task)
    sdf_args = {
        "root_link": root_link,
        "actuated": actuated,
        "measured_frame": measured_frame,
        "locked": locked,
        "closure_types": closures,  # an SDF's loop joints: the closures are typed there
        "ik_task": ik_task,
    }
    source, xml = _read_source(urdf, xacro_args, sdf_args if sdf else None)
    # the Gepetto layout: robot.yaml next to robot.urdf
    auto = loops is None and urdf is not None and not sdf and "<loop_closure" not in xml
    beside = sidecar_beside(urdf) if auto and urdf is not None else None
    clm = load_model_from_string(
        xml,
        source=source,
        measured_frame=measured_frame,
        closures=None if sdf else closures,
        mjcf=mjcf,
        locked=() if sdf else locked,
        hold=hold,
        prune=prune,
        limits=limits,
        start=start,
        loops=loops if loops is not None else beside,
    )
    note = f"loops and motors read from {beside} (beside the file)"
    return clm if beside is None else replace(clm, notes=(note, *clm.notes))


def _check_format_options(sdf, mjcf, xacro_args, loops, actuated, root_link, ik_task) -> None:
    """Refuse the options of one format given for another (see :func:`load_model`)."""
    if sdf and (mjcf is not None or xacro_args or loops is not None):
        raise InvalidValueError(
            "mjcf / xacro_args / loops", "given for an SDF", "URDF or xacro only"
        )
    sdf_only = {"actuated": actuated, "root_link": root_link, "ik_task": ik_task}
    given = sorted(k for k, v in sdf_only.items() if v)
    if given and not sdf:
        raise InvalidValueError(", ".join(given), "given for a URDF", "an .sdf file (SDF only)")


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
    limits: Mapping[str, tuple[float, float]] | None = None,
    start: Mapping[str, float] | None = None,
    loops: str | Path | None = None,
) -> ClosedLoopModel:
    """Load a closed-loop robot from URDF text; see :func:`load_model`."""
    if loops is not None:  # first: the onshape and reduction steps read its declarations
        xml = declare_sidecar_closures(xml, loops, source=source)
    if closures or mjcf is not None or "closing_" in xml:  # else nothing to declare: skip a parse
        xml = declare_onshape_closures(xml, types=closures, mjcf=mjcf, source=source)
    xml = reduce_description(
        xml, source=source, measured_frame=measured_frame, locked=locked, hold=hold, prune=prune
    )
    xml, limit_notes = _with_limits(xml, dict(limits or {}), dict(start or {}), source)
    clm = build_model(xml, source=source, measured_frame=measured_frame)
    if limit_notes:
        clm = replace(clm, notes=(*clm.notes, *limit_notes))
    clm = _assembled(clm, _start_configuration(clm, dict(start or {})))
    return _with_singularity_caution(clm)


def _parse_keeping_comments(xml: str) -> ET.Element:
    """The root element, comments kept (an export writes the published file's comments)."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    parser.feed(xml)
    return parser.close()


def _with_limits(
    xml: str, limits: dict[str, tuple[float, float]], start: dict[str, float], source: str
) -> tuple[str, tuple[str, ...]]:
    """The text with the given limits written and missing bounds defaulted (see
    :func:`load_model`), and the notes saying so; ``xml`` itself when nothing changes."""
    try:
        root = _parse_keeping_comments(xml)
    except ET.ParseError:
        return xml, ()  # the model says what is wrong
    joints = {
        str(j.get("name")): j
        for j in root.findall("joint")
        if j.get("type") in ("revolute", "prismatic")
    }
    for name, value in limits.items():
        if name not in joints:
            raise UnknownNameError("joint (limits)", name, closest_first(name, sorted(joints)))
        try:
            lower, upper = (float(v) for v in value)
        except (TypeError, ValueError):  # not two numbers
            lower, upper = math.nan, math.nan
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            raise InvalidValueError(
                f"limits of {name}", value, "finite (lower, upper), lower < upper"
            )
    defaulted = []
    for name, joint in joints.items():
        limit = joint.find("limit")
        if name in limits:
            bounds = limits[name]
        elif limit is None or limit.get("lower") is None or limit.get("upper") is None:
            bounds = _default_bounds(joint, limit, start.get(name, 0.0), source)
            defaulted.append(f"{name} [{bounds[0]:.6g}, {bounds[1]:.6g}]")
        else:
            continue
        if limit is None:
            limit = ET.SubElement(joint, "limit")
        limit.set("lower", repr(float(bounds[0])))
        limit.set("upper", repr(float(bounds[1])))
        limit.attrib.setdefault("effort", "0")  # urdfdom requires both on a movable joint
        limit.attrib.setdefault("velocity", "0")
    if not (defaulted or limits):
        return xml, ()
    notes = []
    if limits:
        notes.append("limits given (limits=, --limit): " + ", ".join(sorted(limits)))
    # an actuator's range is the workspace (FK refuses all motion at [0, 0]): a warning; a
    # passive joint's range is never used by the solvers: a note
    driven = {str(j.get("name")) for t in root.iter("transmission") for j in t.iter("joint")}
    for passive in (False, True):
        some = [d for d in defaulted if (driven and d.split(" [")[0] not in driven) == passive]
        if not some:
            continue
        notes.append(
            f"{'passive ' if passive else ''}joints without lower/upper limits (URDF reads 0 0: "
            f"no motion) given their start +- {DEFAULT_REVOLUTE_HALF_RANGE:.4g} rad (revolute) "
            f"or +- {DEFAULT_PRISMATIC_HALF_RANGE:g} m (prismatic): {', '.join(some)}; "
            "give the real ones with --limit JOINT=LO,HI (limits=)"
        )
        if not passive:
            warnings.warn(f"{source}: {notes[-1]}", PrruWarning, stacklevel=3)
    return ET.tostring(root, encoding="unicode"), tuple(notes)


def _default_bounds(
    joint: ET.Element, limit: ET.Element | None, center: float, source: str
) -> tuple[float, float]:
    """(lower, upper) of a joint whose file gives at most one bound (see :func:`load_model`)."""
    half = (
        DEFAULT_PRISMATIC_HALF_RANGE
        if joint.get("type") == "prismatic"
        else DEFAULT_REVOLUTE_HALF_RANGE
    )
    given = {}
    for key in ("lower", "upper"):
        text = None if limit is None else limit.get(key)
        if text is not None:
            try:
                given[key] = float(text)
            except ValueError:
                raise UrdfError(
                    source, f"joint {joint.get('name')!r} <limit>: {key}={text!r} is not a number"
                ) from None
    if "lower" in given:
        return given["lower"], given["lower"] + 2.0 * half
    if "upper" in given:
        return given["upper"] - 2.0 * half, given["upper"]
    return center - half, center + half


def _start_configuration(clm: ClosedLoopModel, start: dict[str, float]) -> np.ndarray | None:
    """(nq,) [m or rad] the configuration ``start`` gives (0 elsewhere); None when empty."""
    if not start:
        return None
    movable = list(clm.model.names)[1:]
    q = np.array(clm.q_home, dtype=float)
    lower, upper = clm.model.lowerPositionLimit, clm.model.upperPositionLimit
    for name, value in start.items():
        if name not in movable:
            raise UnknownNameError("joint (start)", name, closest_first(name, movable))
        idx = int(clm.model.idx_qs[clm.model.getJointId(name)])
        v = float(value)
        if not (math.isfinite(v) and lower[idx] <= v <= upper[idx]):
            raise InvalidValueError(
                f"start {name}",
                value,
                f"a value within its limits [{lower[idx]:.6g}, {upper[idx]:.6g}]",
            )
        q[idx] = v
    return q


def _assembled(clm: ClosedLoopModel, q_start: np.ndarray | None) -> ClosedLoopModel:
    """The model with its home closed from ``q_start`` (None: the file's zero); loops
    inconsistent at rounding level give a warning and their least-squares home instead."""
    try:
        return assemble_home(clm, q_start)
    except ConvergenceError:
        if clm.n_constraints <= len(clm.passive_idx):
            raise  # a square system that does not close: no rounding explains it
        q, res = _least_squares_home(clm, clm.q_home if q_start is None else q_start)
        if res is None or not np.max(np.abs(res)) <= ROUNDING_LEVEL:
            raise
    worst, worst_res = max(
        (
            (c, float(np.max(np.abs(res[rows]))))
            for rows, c in zip(clm.constraint_rows, clm.closures, strict=True)
        ),
        key=lambda cr: cr[1],
    )
    caution = (
        f"{CAUTION_INCONSISTENT}: the overconstrained loops do not close exactly, least-squares "
        f"residual {np.max(np.abs(res)):.1e} (worst: {worst.name}, {worst.frame_a} and "
        f"{worst.frame_b}, {worst_res:.1e}), at rounding level (<= {ROUNDING_LEVEL:g} m or rad: "
        "numbers rounded by an exporter?); the solvers refuse such a model: repair its geometry "
        "(prru_pin.repair.repair_geometry(clm).model, or --repair-geometry)"
    )
    warnings.warn(f"{clm.source}: {caution}", PrruWarning, stacklevel=3)
    return replace(clm, q_home=q, cautions=(*clm.cautions, caution))


def _least_squares_home(
    clm: ClosedLoopModel, q0: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """Gauss-Newton on the passive joints from ``q0`` (actuators held): (q, residual) at the
    least-squares stationary point, residual None when the iteration stops elsewhere."""
    q = np.array(q0, dtype=float)
    pas = clm.passive_idx
    for _ in range(_LEAST_SQUARES_ITERATIONS):
        res, jac = linearize_closure(clm, q)
        jac_p = jac[:, pas]
        if np.linalg.norm(jac_p.T @ res) <= _STATIONARY_RTOL * np.linalg.norm(
            jac_p, 2
        ) * np.linalg.norm(res):
            return q, res
        step = np.linalg.lstsq(jac_p, res, rcond=None)[0]
        if not np.all(np.isfinite(step)):
            break
        q[pas] -= step
    return q, None


def _singularity_poses(clm: ClosedLoopModel) -> Iterator[tuple[str, np.ndarray]]:
    """Home, then (for a model whose loops close) a few seeded generic assembled poses."""
    yield "home", clm.q_home
    if any(c.startswith(CAUTION_INCONSISTENT) for c in clm.cautions):
        return  # no forward kinematics closes its loops
    rng = np.random.default_rng(0)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    half = 0.25 * (lim[:, 1] - lim[:, 0])
    for k in range(_SINGULARITY_POSES):
        a = np.clip(home + rng.uniform(-half, half), lim[:, 0], lim[:, 1])
        try:
            q = solve_forward_kinematics(clm, a).q
        except (ConvergenceError, AssemblyModeError):
            continue  # out of reach or another assembly mode: the other poses decide
        yield f"generic pose {k + 1} (actuators {np.round(a, 4).tolist()})", q


def _with_singularity_caution(clm: ClosedLoopModel) -> ClosedLoopModel:
    """The model, with a warning and a caution when its passive closure Jacobian is singular
    at home or at a generic pose (see :func:`load_model`)."""
    if not clm.closures or not len(clm.passive_idx):
        return clm
    pas = clm.passive_idx
    for where, q in _singularity_poses(clm):
        jac_p = linearize_closure(clm, q)[1][:, pas]
        _, sv, vt = np.linalg.svd(jac_p)
        ratio = float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0
        if ratio >= SINGULAR_RTOL:
            continue
        null = vt[sv < SINGULAR_RTOL * sv[0]]
        weight = np.linalg.norm(null, axis=0)
        order = np.argsort(-weight)
        names = [clm.passive_joints[i] for i in order if weight[i] > _NULL_WEIGHT]
        caution = (
            f"{CAUTION_SINGULAR}: at {where} the passive closure Jacobian is singular "
            f"(sigma_min/sigma_max {ratio:.1e} < {SINGULAR_RTOL:g}, {len(null)} direction(s)): "
            f"passive joints {', '.join(names)} move without moving the closures (an "
            "underactuated mechanism, or a passive joint that spins freely: check the "
            "<transmission>s and the joint axes)"
        )
        warnings.warn(f"{clm.source}: {caution}", PrruWarning, stacklevel=3)
        return replace(clm, cautions=(*clm.cautions, caution))
    return clm


__all__ = [
    "DEFAULT_PRISMATIC_HALF_RANGE",
    "DEFAULT_REVOLUTE_HALF_RANGE",
    "ROUNDING_LEVEL",
    "SINGULAR_RTOL",
    "XACRO_MAX_CHARS",
    "XACRO_MEMORY",
    "XACRO_SECONDS",
    "load_model",
    "load_model_from_string",
]
