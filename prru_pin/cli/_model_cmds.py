"""The model commands: ``info``, ``fk``, ``ik``, ``identifiability``, ``zoo``.

``identifiability_payload`` builds the identifiability study's JSON document here, for now; the
typed report of :mod:`prru_pin.identifiability` is to replace it (its ``to_dict()`` equals it).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pinocchio as pin

from .. import calibration as cal
from ..conventions import POSE_COMPONENTS
from ..error_model import build_error_model
from ..exceptions import InvalidValueError
from ..identifiability import (
    Cause,
    IdentifiabilityTable,
    explain_disagreement,
    identifiability_table,
    minimal_parameters,
    rank_study,
)
from ..kinematics import (
    closure_residual,
    conditioning,
    default_task,
    measured_pose,
    sample_workspace,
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


def _disagreement(clm, em, study, minimal, poses: int, seed: int) -> dict | None:
    """Why the study disagrees with the derivation: a pose set 3 times larger over the whole
    actuator range decides between the poses and the architecture (None when they agree)."""
    if study.agree:
        return None
    richer = sample_workspace(clm, 3 * poses, seed=seed + 1)
    why = explain_disagreement(em, study, richer.q, minimal)
    if why is None:
        return None
    return {
        "cause": why.cause.value,
        "message": why.message(),
        "richer_rank": why.richer_rank,
        "richer_poses": why.richer_poses,
        "lost_directions": list(why.lost_directions),
    }


def identifiability_payload(
    clm: ClosedLoopModel,
    measure: str | MeasurementKind,
    poses: int,
    seed: int,
    reflector,
    admissible: str = "components",
) -> dict:
    """The identifiability study as plain data (shared by the CLI and the demo); ``admissible``:
    the error model of a redundant closure system (:func:`build_error_model`)."""
    em = build_error_model(clm, measure, reflector=reflector, admissible=admissible)
    measure = em.kind.name
    minimal = minimal_parameters(em)
    ws = sample_workspace(clm, poses, seed=seed)
    st = rank_study(em, ws.q, minimal)
    table = identifiability_table(em, minimal)
    return {
        "urdf": clm.source,
        "measure": measure,
        "poses": poses,
        "parameters_full": st.n_full,
        "error_model_admissible": em.admissible,
        "error_model_coupled": em.n_coupled,
        "identifiable_formula": st.formula,
        "identifiable_analytic": st.n_analytic,
        "identifiable_numeric": st.numeric_rank,
        "singular_value_gap_decades": st.gap_decades,
        "null_space_angle_rad": st.null_space_angle,
        "minimal_rank": st.minimal_rank,
        "lost_directions": list(st.lost_directions),
        "minimal_condition_number": st.minimal_condition,
        "minimal_condition_scaling": "columns of the stacked minimal Jacobian scaled to unit norm",
        "measured_block_size": em.measured_block.size,
        "revolute": st.revolute,
        "prismatic": st.prismatic,
        "singular_values": st.singular_values.tolist(),
        "blocks": table.to_dict(),
        "removed_by_step": {str(k): v for k, v in table.counts().items()},
        "minimal_parameters": list(minimal.names),
        "agree": st.agree,
        "disagreement": _disagreement(clm, em, st, minimal, poses, seed),
    }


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
    payload = identifiability_payload(
        clm, measure, args.poses, args.seed, reflector, args.admissible
    )
    # the same table the payload holds, as text: kept components, then each step's removals
    rows = [
        (
            b["block"],
            b["kind"],
            ", ".join(b["kept"]) or "-",
            *(
                ", ".join(
                    r["component"] if step == 1 else f"{r['component']} ({r['by']})"
                    for r in b["removed"]
                    if r["step"] == step
                )
                or "-"
                for step in (1, 2, 3, 4)
            ),
        )
        for b in payload["blocks"]
    ]
    header = IdentifiabilityTable.HEADER
    sv = payload["singular_values"]
    k = payload["identifiable_numeric"]
    d = payload
    text = "\n".join(
        [
            table(rows, header),
            "",
            f"measure: {payload['measure']}, {payload['poses']} workspace poses",
            f"parameters (complete model): {payload['parameters_full']}",
            f"identifiable: formula 4r+2p+{d['measured_block_size']} = "
            f"{d['identifiable_formula']} (r = {d['revolute']}, p = {d['prismatic']}), analytic "
            f"{d['identifiable_analytic']}, numeric rank {k}",
            f"singular values around the rank: s{k} = {sv[k - 1]:.3e}, s{k + 1} = "
            f"{sv[k] if k < len(sv) else 0.0:.3e} (gap {d['singular_value_gap_decades']:.2f} "
            "decades)",
            "largest principal angle analytic vs numerical null space: "
            f"{d['null_space_angle_rad']:.2e} rad",
            f"minimal model: rank {d['minimal_rank']} of {len(d['minimal_parameters'])}, "
            f"condition number {d['minimal_condition_number']:.3e} (unit-norm columns)",
        ]
    )
    why = payload["disagreement"]
    if why is None:
        text += "\nthe derivation and the numerical rank agree"
    else:
        label = {
            Cause.POSES.value: "unseen by these poses",
            Cause.ARCHITECTURE.value: "lost by the mechanism",
            Cause.UNDER_COUNT.value: "identified, though called unidentifiable",
        }[why["cause"]]
        text += "\n" + "\n".join(f"  {label}: {d}" for d in why["lost_directions"])
        print(f"prru-pin: warning: {why['message']}", file=sys.stderr)
    emit(args, payload, text)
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
