"""The model commands: ``info``, ``fk``, ``ik``, ``identifiability``, ``zoo``.

The commands only render: the identifiability study is the typed report of
:func:`prru_pin.identifiability.report` (its ``to_dict()`` is the ``--json`` document).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pinocchio as pin

from .. import calibration as cal
from ..conventions import POSE_COMPONENTS
from ..exceptions import InvalidValueError
from ..identifiability import Cause, IdentifiabilityTable
from ..identifiability import report as identifiability_report
from ..kinematics import (
    closure_residual,
    conditioning,
    default_task,
    measured_pose,
    solve_forward_kinematics,
    solve_inverse_kinematics,
)
from ..measures import (
    MeasurementKind,
)
from ..model import ClosedLoopModel
from ..reflectors import ReflectorsMeasurement
from ._inputs import load_robot, reflector_arg
from ._render import emit, table


def _unit(clm: ClosedLoopModel, joint: str) -> str:
    """The unit of a joint's coordinate: m (prismatic) or rad (revolute)."""
    return "m" if clm.joint_kind(joint) == "prismatic" else "rad"


def cmd_info(args: argparse.Namespace) -> int:
    """``prru-pin info`` with its parsed options (``prru-pin info --help``).

    Returns:
        The exit code.
    """
    clm = load_robot(args)
    lim = clm.actuator_limits
    home = clm.q_home
    cond = conditioning(clm, home)
    payload = {
        "urdf": clm.source,
        "nq": clm.nq,
        "actuated_joints": list(clm.actuated_joints),
        "passive_joints": list(clm.passive_joints),
        "closures": [
            {"name": c.name, "type": c.type, "frame_a": c.frame_a, "frame_b": c.frame_b}
            for c in clm.closures
        ],
        "measured_frame": clm.measured_frame,
        "home": {
            "actuators": home[clm.actuated_idx].tolist(),
            "q": home.tolist(),
            # the home is assembled (load checks it): its pose needs no solve, and a file's home
            # may lie outside the actuator limits (Cassie's foot), which a solve would refuse
            "platform": cal.pose_payload(measured_pose(clm, home)),
            "closure_condition_number": cond.closure_condition,
        },
        "actuator_limits": {n: lim[k].tolist() for k, n in enumerate(clm.actuated_joints)},
    }
    joints = list(clm.model.names)[1:]
    rows = [
        (
            n,
            clm.joint_kind(n),
            "actuated" if n in clm.actuated_joints else "passive",
            f"{home[k]:+.6f}",
        )
        for k, n in enumerate(joints)
    ]
    text = "\n".join(
        [
            f"urdf: {clm.source}",
            f"nq: {clm.nq}   measured frame: {clm.measured_frame}",
            table(rows, ("joint", "kind", "role", "home")),
            "closures: "
            + (
                ", ".join(f"{c.name} ({c.type}: {c.frame_a} = {c.frame_b})" for c in clm.closures)
                or "none (a serial chain)"
            ),
            "actuator limits (actuator order): "
            + ", ".join(
                f"{n} [{lo:+.3f}, {hi:+.3f}] {_unit(clm, n)}"
                for n, (lo, hi) in zip(clm.actuated_joints, lim, strict=True)
            ),
            *(
                [f"closure condition number at home: {cond.closure_condition:.2f}"]
                if clm.closures
                else []
            ),
        ]
    )
    emit(args, payload, text)
    return 0


def _moving_end(clm: ClosedLoopModel) -> str:
    """What the measured frame is on, in the robot's own words: a parallel robot's platform, a
    serial arm's tool."""
    return "platform" if clm.closures else "tool"


def cmd_fk(args: argparse.Namespace) -> int:
    """``prru-pin fk`` with its parsed options (``prru-pin fk --help``).

    Returns:
        The exit code.
    """
    clm = load_robot(args)
    fk = solve_forward_kinematics(clm, np.array(args.actuators))
    res = float(np.max(np.abs(closure_residual(clm, fk.q)), initial=0.0))  # 0: no closure
    cond = conditioning(clm, fk.q)
    payload = {
        "actuators": list(args.actuators),
        "platform": cal.pose_payload(fk.oMplatform),
        "q": fk.q.tolist(),
        "joint_names": list(clm.model.names)[1:],
        "closure_residual": res,
        "iterations": fk.iterations,
        "closure_condition_number": cond.closure_condition,
    }
    p = fk.oMplatform.translation
    rv = pin.log3(fk.oMplatform.rotation)
    text = "\n".join(
        [
            f"{_moving_end(clm)} pose in base:",
            f"  position [m]          {p[0]:+.9f} {p[1]:+.9f} {p[2]:+.9f}",
            f"  rotation vector [rad] {rv[0]:+.9f} {rv[1]:+.9f} {rv[2]:+.9f}",
            (
                f"closure residual {res:.2e} after {fk.iterations} Newton iterations; "
                f"closure condition number {cond.closure_condition:.1f}"
                if clm.closures
                else "no loop to close (a serial chain)"
            ),
            table(
                [(n, f"{v:+.9f}") for n, v in zip(list(clm.model.names)[1:], fk.q, strict=True)],
                ("joint", "q [m or rad]"),
            ),
        ]
    )
    emit(args, payload, text)
    return 0


def cmd_ik(args: argparse.Namespace) -> int:
    """``prru-pin ik`` with its parsed options (``prru-pin ik --help``).

    Returns:
        The exit code.
    """
    clm = load_robot(args)
    task = default_task(clm) if args.task is None else args.task
    target = np.array(args.target)
    if len(task) != len(clm.actuated_joints) or len(target) != len(task):
        raise InvalidValueError(
            "--task / target",
            f"task {','.join(task)}, {len(target)} values",
            f"{len(clm.actuated_joints)} task components (one per actuator: "
            f"{', '.join(clm.actuated_joints)}; fewer leave the pose under-determined) and as "
            "many target values",
        )
    ik = solve_inverse_kinematics(clm, target, task=task)
    payload = {
        "task": list(task),
        "target": target.tolist(),
        "actuators": ik.actuators.tolist(),
        "platform": cal.pose_payload(ik.oMplatform),
        "q": ik.q.tolist(),
        "residual": ik.residual,
        "iterations": ik.iterations,
    }
    p, rv = ik.oMplatform.translation, pin.log3(ik.oMplatform.rotation)
    text = "\n".join(
        [
            "target "
            + ", ".join(
                f"{c} = {v:+.6f} {'m' if c in ('x', 'y', 'z') else 'rad'}"
                for c, v in zip(task, target, strict=True)
            ),
            table(
                [
                    (n, f"{v:+.9f}", _unit(clm, n))
                    for n, v in zip(clm.actuated_joints, ik.actuators, strict=True)
                ],
                ("actuator", "position", "unit"),
            ),
            "free (parasitic) motion: "
            + (
                ", ".join(
                    f"{c} = {v:+.3e}"
                    for c, v in zip(POSE_COMPONENTS, np.r_[p, rv], strict=True)
                    if c not in task
                )
                or "none (the task prescribes the whole pose)"
            ),
            f"residual {ik.residual:.2e} after {ik.iterations} iterations",
        ]
    )
    emit(args, payload, text)
    return 0


#: Exit status of ``identifiability`` when the analytic count and the numerical rank differ.
EXIT_DISAGREE = 3


def cmd_identifiability(args: argparse.Namespace) -> int:
    """``prru-pin identifiability`` with its parsed options (``prru-pin identifiability --help``).

    Returns:
        The exit code.
    """
    clm = load_robot(args)
    measure: str | MeasurementKind = args.measure
    reflector = reflector_arg(args)
    if args.unknown_points:
        if args.measure != "reflectors" or reflector is None:
            raise InvalidValueError(
                "--unknown-points",
                f"--measure {args.measure}" + ("" if reflector is not None else ", no --reflector"),
                "--measure reflectors with a guess of each point (--reflector X Y Z, once per "
                "marker)",
            )
        measure, reflector = ReflectorsMeasurement(reflector, points_known=False), None
    rep = identifiability_report(
        clm,
        measure,
        poses=args.poses,
        seed=args.seed,
        reflector=reflector,
        admissible=args.admissible,
    )
    st = rep.study
    sv, k = st.singular_values, st.numeric_rank
    text = "\n".join(
        [
            table(rep.table.columns(), IdentifiabilityTable.HEADER),
            "",
            f"measure: {rep.measure}, {rep.poses} workspace poses",
            f"parameters (complete model): {st.n_full}",
            f"identifiable: formula 4r+2p+{rep.measured_block_size} = {st.formula} "
            f"(r = {st.revolute}, p = {st.prismatic}), analytic {st.n_analytic}, "
            f"numeric rank {k}",
            f"singular values around the rank: s{k} = {sv[k - 1]:.3e}, s{k + 1} = "
            f"{sv[k] if k < len(sv) else 0.0:.3e} (gap {st.gap_decades:.2f} decades)",
            "largest principal angle analytic vs numerical null space: "
            f"{st.null_space_angle:.2e} rad",
            f"minimal model: rank {st.minimal_rank} of {rep.minimal.n}, "
            f"condition number {st.minimal_condition:.3e} (unit-norm columns)",
        ]
    )
    why = rep.disagreement
    if why is None:
        text += "\nthe derivation and the numerical rank agree"
    else:
        label = {
            Cause.POSES: "unseen by these poses",
            Cause.ARCHITECTURE: "lost by the mechanism",
            Cause.UNDER_COUNT: "identified, though called unidentifiable",
        }[why.cause]
        text += "\n" + "\n".join(f"  {label}: {d}" for d in why.lost_directions)
        print(f"prru-pin: warning: {why.message()}", file=sys.stderr)
    emit(args, rep.to_dict(), text)
    return 0 if why is None else EXIT_DISAGREE


def cmd_zoo(args: argparse.Namespace) -> int:
    """``prru-pin zoo`` with its parsed options (``prru-pin zoo --help``).

    Returns:
        The exit code.
    """
    from ..zoo import build_zoo, zoo_text  # lazy: the zoo imports the whole mechanism library

    z = build_zoo(
        tuple(args.robots) if args.robots else None,
        poses=args.poses,
        test_poses=args.test_poses,
        trials=args.trials,
        seed=args.seed,
        thirdparty=args.thirdparty,
        admissible=args.admissible,
    )
    for line in z.warnings:
        print(f"prru-pin: warning: {line}", file=sys.stderr)
    emit(args, z.to_dict(), zoo_text(z, warnings=False))
    return EXIT_DISAGREE if z.warnings else 0
