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
import multiprocessing as mp
import os
import signal
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import NoReturn

# the file read and the xacro evaluated here (its bounds are this module's constants); the limits
# written into the text and the home closed are private siblings
from ._loading_home import (
    ROUNDING_LEVEL,
    SINGULAR_RTOL,
    assembled_model,
    start_configuration,
    with_singularity_caution,
)
from ._loading_limits import DEFAULT_PRISMATIC_HALF_RANGE, DEFAULT_REVOLUTE_HALF_RANGE, with_limits
from .exceptions import InvalidValueError, UrdfError
from .formats.mjcf import is_mjcf, mjcf_to_urdf
from .formats.onshape import declare_onshape_closures
from .formats.reduction import reduce_description
from .formats.sdf import sdf_to_urdf
from .formats.sidecar import declare_sidecar_closures, sidecar_beside
from .model import ClosedLoopModel, build_model, locate_urdf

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
    xml, limit_notes = with_limits(xml, dict(limits or {}), dict(start or {}), source)
    clm = build_model(xml, source=source, measured_frame=measured_frame)
    if limit_notes:
        clm = replace(clm, notes=(*clm.notes, *limit_notes))
    clm = assembled_model(clm, start_configuration(clm, dict(start or {})))
    return with_singularity_caution(clm)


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
