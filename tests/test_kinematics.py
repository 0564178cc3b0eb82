"""Tests of :mod:`prru_pin.kinematics`: tree FK cross-checks, loop closure, FK/IK, Jacobians.

Pinocchio's tree kinematics is checked against two independent implementations on the same URDF
(yourdfpy, and a product of exponentials built from the URDF text with numpy); the closed-loop
solvers against their own contracts (closure residual at return, FK(IK) round trips, assembly
mode); every analytic Jacobian against central finite differences.
"""

from __future__ import annotations

import ast
import dataclasses
import itertools
import math
import os
import re
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
import yourdfpy

import prru_pin as pp
from prru_pin.kinematics import (
    IK_MAX_STEPS,
    IK_RESTARTS,
    WarmStarts,
    _batch,
    assemble_home,
    linearize_closure,
    workspace,
)
from prru_pin.model import build_model

#: Agreement of two double-precision compositions of ~8 rigid transforms [m, rad].
TIGHT = 1e-12
#: Closure residual required of every solve (the library's CLOSURE_TOL) [m, rad].
CLOSURE_TOL = 1e-12
#: FK/IK round trips: both solves stop at 1e-12 residual; 1e-9 leaves room for conditioning ~20.
ROUND_TRIP = 1e-9

BODY = pin.FrameType.BODY
#: Frames compared between the kinematic trees: the limb ends and the platform side of the cuts.
FRAMES = (
    "limb1_end",
    "limb2_end",
    "limb3_end",
    "platform",
    "platform_anchor2",
    "platform_anchor3",
)


def _frame_id(clm, name: str) -> int:
    return clm.model.getFrameId(name, BODY)


def _pose(clm, q, name: str) -> pin.SE3:
    """Pose of a frame at q, from Pinocchio data of the test's own (not the solver's)."""
    data = clm.model.createData()
    pin.framesForwardKinematics(clm.model, data, q)
    return pin.SE3(data.oMf[_frame_id(clm, name)])


def _idx_q(clm, joint: str) -> int:
    return clm.model.joints[clm.model.getJointId(joint)].idx_q


def _random_tree_configurations(clm, rng, n: int) -> np.ndarray:
    """Random q, not assembled: actuators in their box, passive joints in [-1.5, 1.5] rad."""
    qs = rng.uniform(-1.5, 1.5, size=(n, clm.nq))
    lim = clm.actuator_limits
    qs[:, clm.actuated_idx] = rng.uniform(lim[:, 0], lim[:, 1], size=(n, lim.shape[0]))
    return qs


def _pose_error(a: pin.SE3, b: pin.SE3) -> float:
    """Inf-norm of log6(a^-1 b) [m, rad]."""
    return float(np.abs(pin.log6(a.actInv(b)).vector).max())


def _passive_det(clm, q) -> float:
    """Determinant of the passive closure Jacobian, computed with numpy (not the LU helper)."""
    return float(np.linalg.det(pp.closure_jacobian(clm, q)[:, clm.passive_idx]))


@pytest.fixture(scope="module")
def workspace100(clm) -> pp.WorkspaceSamples:
    """100 assembled samples over the whole actuator box, for the FK(IK) round trip."""
    return pp.sample_workspace(clm, 100, seed=2024, half_range=0.1)


# --------------------------------------------------------------------------------------------
# Cross-check 1: yourdfpy forward kinematics of the same URDF file
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ydf() -> yourdfpy.URDF:
    return yourdfpy.URDF.load(
        str(pp.locate_urdf("prru.urdf")), build_scene_graph=True, load_meshes=False
    )


def test_yourdfpy_sees_the_same_movable_joints(clm, ydf):
    assert sorted(ydf.actuated_joint_names) == sorted(list(clm.model.names)[1:])


def test_tree_fk_matches_yourdfpy(clm, ydf):
    """Pinocchio's oMf equals yourdfpy's base->frame transform at 25 random configurations."""
    rng = np.random.default_rng(101)
    joints = list(clm.model.names)[1:]
    data = clm.model.createData()
    for q in _random_tree_configurations(clm, rng, 25):
        ydf.update_cfg({j: float(q[_idx_q(clm, j)]) for j in joints})
        pin.framesForwardKinematics(clm.model, data, q)
        for name in FRAMES:
            want = ydf.get_transform(name, "base")
            got = data.oMf[_frame_id(clm, name)].homogeneous
            err = np.abs(got - want).max()
            # same transforms composed in the same order by two libraries: rounding level
            assert err <= TIGHT, f"{name} at q={q.tolist()}: |dT| = {err:.3e}"


# --------------------------------------------------------------------------------------------
# Cross-check 2: product of exponentials from the URDF home geometry
# --------------------------------------------------------------------------------------------
def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    """URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _hat(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


class PoeTree:
    """Space-frame product of exponentials of a URDF tree, built from the URDF text only.

    For each link: ``M`` = its pose at q = 0 and the chain of movable joints from ``base``, each
    with its screw ``S = (v, w)`` in ``base`` at q = 0; then
    ``T(q) = exp([S1] q1) ... exp([Sn] qn) M``.
    """

    def __init__(self, xml: str):
        root = ET.fromstring(xml)
        self.parent_joint = {}  # child link -> (joint name, type, parent link, origin, axis)
        for j in root.findall("joint"):
            origin = j.find("origin")
            xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
            rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
            origin_T = np.eye(4)
            origin_T[:3, :3] = _rpy_matrix(*rpy)
            origin_T[:3, 3] = xyz
            axis_el = j.find("axis")
            axis = np.array(
                [float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()]
            )
            self.parent_joint[j.find("child").get("link")] = (
                j.get("name"),
                j.get("type"),
                j.find("parent").get("link"),
                origin_T,
                axis / np.linalg.norm(axis),
            )

    def home(self, link: str) -> np.ndarray:
        """Pose of a link in base at q = 0 (composition of the joint origins)."""
        if link == "base":
            return np.eye(4)
        _, _, parent, origin_T, _ = self.parent_joint[link]
        return self.home(parent) @ origin_T

    def chain(self, link: str) -> list[tuple[str, np.ndarray]]:
        """Movable joints from base to ``link`` with their 4x4 screw matrices [S] in base."""
        out = []
        while link != "base":
            name, jtype, parent, _, axis = self.parent_joint[link]
            if jtype != "fixed":
                T = self.home(link)  # the joint frame is its child link's frame at q = 0
                R, p = T[:3, :3], T[:3, 3]
                if jtype == "prismatic":
                    w, v = np.zeros(3), R @ axis
                else:  # revolute: a line through p along R axis
                    w = R @ axis
                    v = -np.cross(w, p)
                S = np.zeros((4, 4))
                S[:3, :3] = _hat(w)
                S[:3, 3] = v
                out.append((name, S))
            link = parent
        return out[::-1]

    def fk(self, link: str, q_of: dict[str, float]) -> np.ndarray:
        T = np.eye(4)
        for name, S in self.chain(link):
            T = T @ scipy.linalg.expm(S * q_of[name])
        return T @ self.home(link)


@pytest.fixture(scope="module")
def poe(clm) -> PoeTree:
    return PoeTree(clm.urdf_xml)


@pytest.mark.parametrize("name", FRAMES, ids=FRAMES)
def test_home_geometry_of_poe_matches_yourdfpy(poe, ydf, name):
    """The numpy composition of URDF origins is itself right (same as yourdfpy at q = 0)."""
    ydf.update_cfg({j: 0.0 for j in ydf.actuated_joint_names})
    # both compose the same origins: rounding level
    np.testing.assert_allclose(poe.home(name), ydf.get_transform(name, "base"), rtol=0, atol=TIGHT)


def test_poe_chains_are_the_limbs(poe):
    assert [n for n, _ in poe.chain("limb2_end")] == [
        f"limb2_{j}" for j in ("p", "r1", "r2", "r3", "r4")
    ]
    # the platform hangs from limb 1
    assert [n for n, _ in poe.chain("platform_anchor3")] == [n for n, _ in poe.chain("limb1_end")]


def test_tree_fk_matches_product_of_exponentials(clm, poe):
    """Pinocchio's oMf equals the space-frame PoE at 25 random (unassembled) configurations."""
    rng = np.random.default_rng(202)
    joints = list(clm.model.names)[1:]
    data = clm.model.createData()
    for q in _random_tree_configurations(clm, rng, 25):
        q_of = {j: float(q[_idx_q(clm, j)]) for j in joints}
        pin.framesForwardKinematics(clm.model, data, q)
        for name in FRAMES:
            want = poe.fk(name, q_of)
            got = data.oMf[_frame_id(clm, name)].homogeneous
            err = np.abs(got - want).max()
            # expm (Pade, 1e-16 relative) of <= 5 screws with |q| <= 1.5: rounding level
            assert err <= TIGHT, f"{name} at q={q.tolist()}: |dT| = {err:.3e}"


# --------------------------------------------------------------------------------------------
# Forward kinematics (loop closure)
# --------------------------------------------------------------------------------------------
FK_TARGETS = [
    np.array([0.1, -0.1, 0.1]),
    np.array([-0.1, -0.1, -0.1]),
    np.array([0.05, 0.02, -0.08]),
    np.array([0.0, 0.0, 0.1]),
]


@pytest.mark.parametrize(
    "actuators", FK_TARGETS, ids=["corner+-+", "corner---", "inside", "one-axis"]
)
def test_fk_from_home_continuation(clm, actuators):
    """FK by continuation from home: actuators held exactly, loops closed, on home's branch."""
    fk = pp.solve_forward_kinematics(clm, actuators)
    np.testing.assert_array_equal(fk.q[clm.actuated_idx], actuators)
    # the library's bound, checked by an independent evaluation of the residual
    assert fk.closure_residual <= CLOSURE_TOL
    assert np.abs(pp.closure_residual(clm, fk.q)).max() <= CLOSURE_TOL
    # the returned pose is the measured frame at the returned q
    assert _pose_error(fk.oMplatform, _pose(clm, fk.q, "platform")) <= TIGHT
    assert np.sign(_passive_det(clm, fk.q)) == np.sign(_passive_det(clm, clm.q_home))


def test_fk_warm_start_agrees_with_continuation(clm, workspace):
    """Warm-started FK from a neighbouring sample gives the continuation's configuration."""
    lim = clm.actuator_limits
    for k in (0, 7, 21, 42):
        q0 = workspace.q[k]
        target = np.clip(workspace.actuators[k] + [0.004, -0.003, 0.002], lim[:, 0], lim[:, 1])
        warm = pp.solve_forward_kinematics(clm, target, q_guess=q0)
        cold = pp.solve_forward_kinematics(clm, target)
        assert np.abs(pp.closure_residual(clm, warm.q)).max() <= CLOSURE_TOL
        # same solution on the same branch: both within 1e-12 residual, conditioning ~20
        np.testing.assert_allclose(warm.q, cold.q, rtol=0, atol=ROUND_TRIP)
        # both are one Newton solve (from home too, since the direct attempt comes first; the
        # 1 cm continuation took ~30 steps): measured 4-6 iterations
        assert warm.iterations <= 10 and cold.iterations <= 10


def test_fk_warm_start_at_solution_needs_no_iteration(clm, workspace):
    q = workspace.q[3]
    fk = pp.solve_forward_kinematics(clm, workspace.actuators[3], q_guess=q)
    assert fk.iterations == 0
    np.testing.assert_array_equal(fk.q, q)


def test_workspace_samples_are_fk_solutions(clm, workspace):
    """Each sample is what FK from home returns for its actuators."""
    for k in range(0, 60, 6):
        fk = pp.solve_forward_kinematics(clm, workspace.actuators[k])
        # both solved to <= 1e-12 (the sample then polished to 1e-14)
        np.testing.assert_allclose(fk.q, workspace.q[k], rtol=0, atol=ROUND_TRIP)


# --------------------------------------------------------------------------------------------
# Inverse kinematics: FK(IK(target)) round trip
# --------------------------------------------------------------------------------------------
def test_ik_fk_round_trip_over_workspace(clm, workspace100):
    """IK from home of (z, rx, ry) of 100 samples returns their actuators and full pose."""
    errs = {"actuators": 0.0, "ik pose": 0.0, "fk pose": 0.0, "closure": 0.0}
    for a, q in zip(workspace100.actuators, workspace100.q, strict=True):
        oM = _pose(clm, q, "platform")
        target = pp.pose_components(oM)[[2, 3, 4]]
        ik = pp.solve_inverse_kinematics(clm, target)
        fk = pp.solve_forward_kinematics(clm, ik.actuators)
        errs["actuators"] = max(errs["actuators"], np.abs(ik.actuators - a).max())
        # full pose, including the parasitic x, y, rz that the task does not prescribe
        errs["ik pose"] = max(errs["ik pose"], _pose_error(ik.oMplatform, oM))
        errs["fk pose"] = max(errs["fk pose"], _pose_error(fk.oMplatform, oM))
        errs["closure"] = max(errs["closure"], np.abs(pp.closure_residual(clm, ik.q)).max())
        assert ik.residual <= CLOSURE_TOL
        np.testing.assert_array_equal(ik.target, target)
        assert ik.task == ("z", "rx", "ry")
    assert max(errs["actuators"], errs["ik pose"], errs["fk pose"]) <= ROUND_TRIP, errs
    assert errs["closure"] <= CLOSURE_TOL, errs


@pytest.mark.parametrize(
    "task", [("z", "rx", "ry"), ("ry", "z", "rx")], ids=["z-rx-ry", "reordered"]
)
def test_ik_task_order(clm, workspace, task):
    """The target follows the order of ``task``: a reordered task reaches the same pose."""
    idx = [pp.kinematics.POSE_COMPONENTS.index(c) for c in task]
    for k in (5, 33):
        oM = _pose(clm, workspace.q[k], "platform")
        ik = pp.solve_inverse_kinematics(clm, pp.pose_components(oM)[idx], task=task)
        np.testing.assert_allclose(ik.actuators, workspace.actuators[k], rtol=0, atol=ROUND_TRIP)
        assert _pose_error(ik.oMplatform, oM) <= ROUND_TRIP


# --------------------------------------------------------------------------------------------
# Analytic Jacobians versus central finite differences
# --------------------------------------------------------------------------------------------
#: Central differences: truncation ~h^2 |f'''| ~ 1e-12, rounding ~eps/h ~ 1e-10 (closure) or
#: (FK residual <= 1e-12)/h ~ 1e-7 (platform); 1e-6 relative to the largest entry is 10x margin.
FD_RTOL = 1e-6
SAMPLES = (0, 13, 29, 47)


@pytest.mark.parametrize("k", SAMPLES, ids=[f"sample{k}" for k in SAMPLES])
def test_closure_jacobian_finite_differences(clm, workspace, k):
    """d residual / dq at an unassembled q near a workspace sample (all 15 columns)."""
    rng = np.random.default_rng(300 + k)
    q = workspace.q[k] + rng.normal(0.0, 0.05, clm.nq)
    assert np.abs(pp.closure_residual(clm, q)).max() > 1e-3  # really not assembled
    J = pp.closure_jacobian(clm, q)
    h = 1e-6
    J_fd = np.empty_like(J)
    for j in range(clm.nq):
        dq = np.zeros(clm.nq)
        dq[j] = h
        J_fd[:, j] = (pp.closure_residual(clm, q + dq) - pp.closure_residual(clm, q - dq)) / (2 * h)
    err = np.abs(J - J_fd).max()
    assert err <= FD_RTOL * np.abs(J).max(), f"|J - J_fd| = {err:.3e}, |J| = {np.abs(J).max():.3g}"


def _fk_pair(clm, q, j: int, h: float) -> tuple[pin.SE3, pin.SE3]:
    """Platform poses at actuators +-h along actuator j, FK warm-started from q."""
    a = q[clm.actuated_idx]
    out = []
    for s in (+1.0, -1.0):
        da = np.zeros_like(a)
        da[j] = s * h
        fk = pp.solve_forward_kinematics(clm, a + da, q_guess=q)
        out.append(fk.oMplatform)
    return out[0], out[1]


@pytest.mark.parametrize("k", SAMPLES, ids=[f"sample{k}" for k in SAMPLES])
@pytest.mark.parametrize("reference", ["local", "world"], ids=["local", "world"])
def test_platform_jacobian_finite_differences(clm, workspace, reference, k):
    """Platform twist per actuator rate, against re-solved FK at actuators +-h."""
    q = workspace.q[k]
    lim = clm.actuator_limits
    h = 1e-5
    a = q[clm.actuated_idx]
    # the +-h stencil must stay inside the limits, or FK would refuse it
    assert np.all(a + h <= lim[:, 1]) and np.all(a - h >= lim[:, 0])
    J = pp.platform_jacobian(clm, q, reference=reference)
    assert J.shape == (6, 3)
    J_fd = np.empty_like(J)
    for j in range(3):
        plus, minus = _fk_pair(clm, q, j, h)
        if reference == "local":
            # body twist of the platform, midpoint rule: log6(M-^-1 M+) is odd in h
            J_fd[:, j] = pin.log6(minus.actInv(plus)).vector / (2 * h)
        else:
            J_fd[:3, j] = (plus.translation - minus.translation) / (2 * h)
            J_fd[3:, j] = pin.log3(plus.rotation @ minus.rotation.T) / (2 * h)
    err = np.abs(J - J_fd).max()
    assert err <= FD_RTOL * np.abs(J).max(), f"|J - J_fd| = {err:.3e}, |J| = {np.abs(J).max():.3g}"


def test_platform_jacobian_frames_are_consistent(clm, workspace):
    """world = blockdiag(R, R) local: the two references describe the same motion."""
    q = workspace.q[11]
    R = _pose(clm, q, "platform").rotation
    local = pp.platform_jacobian(clm, q, reference="local")
    world = pp.platform_jacobian(clm, q, reference="world")
    # one rotation product: rounding level
    np.testing.assert_allclose(world[:3], R @ local[:3], rtol=0, atol=TIGHT)
    np.testing.assert_allclose(world[3:], R @ local[3:], rtol=0, atol=TIGHT)


# --------------------------------------------------------------------------------------------
# Conditioning over the +-50 mm actuator box
# --------------------------------------------------------------------------------------------
def test_closure_conditioning_over_50mm_box(clm):
    """Closure condition <= 100 at the 8 corners and 50 random points of the +-50 mm box."""
    rng = np.random.default_rng(404)
    home = clm.q_home[clm.actuated_idx]
    points = [home + np.array(c) for c in itertools.product((-0.05, 0.05), repeat=3)]
    points += list(home + rng.uniform(-0.05, 0.05, size=(50, 3)))
    worst, where = 0.0, None
    for a in points:
        fk = pp.solve_forward_kinematics(clm, a)  # converges everywhere in the box
        assert np.abs(pp.closure_residual(clm, fk.q)).max() <= CLOSURE_TOL
        cond = pp.conditioning(clm, fk.q).closure_condition
        if cond > worst:
            worst, where = cond, a
    # far from a parallel singularity: the FK Newton keeps ~14 of 16 digits (measured: ~18)
    assert worst <= 100.0, f"max closure condition {worst:.1f} at actuators {where}"


def test_conditioning_fields(clm):
    c = pp.conditioning(clm, clm.q_home)
    sv = np.linalg.svd(pp.closure_jacobian(clm, clm.q_home)[:, clm.passive_idx], compute_uv=False)
    assert c.closure_condition == pytest.approx(sv[0] / sv[-1], rel=1e-12)  # same SVD
    assert c.closure_min_singular_value == pytest.approx(sv[-1], rel=1e-12)
    assert 1.0 <= c.task_condition < 100.0


# --------------------------------------------------------------------------------------------
# Assembly modes
# --------------------------------------------------------------------------------------------
def _elbow_flip(clm, limb: int) -> tuple[float, float]:
    """(r1, r2) of limb's other elbow posture with the same U-centre position (home actuators).

    In the limb's x-z plane, R1 at the origin, links l1 at angle a1 and l2 at a2 (from the URDF
    origins); reflecting both links about the line R1 -> U centre keeps the U centre. A rotation
    q about +y turns a direction at angle t into t - q.
    """
    m = clm.model
    link1 = m.jointPlacements[m.getJointId(f"limb{limb}_r2")].translation
    link2 = m.jointPlacements[m.getJointId(f"limb{limb}_r3")].translation
    a1, a2 = math.atan2(link1[2], link1[0]), math.atan2(link2[2], link2[0])
    u = link1 + link2
    a_u = math.atan2(u[2], u[0])
    q1 = 2.0 * (a1 - a_u)
    q12 = 2.0 * (a2 - a_u)
    return q1, q12 - q1


def _flipped_guess(clm, limbs) -> np.ndarray:
    q = clm.q_home.copy()
    for i in limbs:
        q[_idx_q(clm, f"limb{i}_r1")], q[_idx_q(clm, f"limb{i}_r2")] = _elbow_flip(clm, i)
    return q


def test_elbow_flip_keeps_the_u_centre(clm):
    """The flip helper is right: the U centre of the flipped limb does not move."""
    q = _flipped_guess(clm, [2])
    before = _pose(clm, clm.q_home, "limb2_cross").translation
    after = _pose(clm, q, "limb2_cross").translation
    np.testing.assert_allclose(after, before, rtol=0, atol=TIGHT)  # closed-form angles
    assert np.abs(q - clm.q_home).max() > 1.0  # a real flip, not a small perturbation


def test_assembly_mode_error_when_newton_leaves_the_guess_branch(clm):
    """Warm start with limbs 2 and 3 elbow-flipped; Newton lands on home's (unflipped) branch.

    The guess has a passive closure Jacobian of the opposite determinant sign to the solution
    that Newton reaches (checked with numpy, independently of the solver's LU), so FK must refuse
    it instead of silently returning a configuration on another assembly mode.
    """
    guess = _flipped_guess(clm, [2, 3])
    actuators = guess[clm.actuated_idx]
    with pytest.raises(pp.AssemblyModeError, match=r"another assembly mode than the guess") as exc:
        pp.solve_forward_kinematics(clm, actuators, q_guess=guess)
    fk = pp.solve_forward_kinematics(clm, actuators, q_guess=guess, check_assembly_mode=False)
    assert np.abs(pp.closure_residual(clm, fk.q)).max() <= CLOSURE_TOL
    sign_guess, sign_solution = np.sign(_passive_det(clm, guess)), np.sign(_passive_det(clm, fk.q))
    assert sign_guess != sign_solution
    assert (exc.value.det_guess, exc.value.det_solution) == (sign_guess, sign_solution)
    # the solution is home itself: the elbows were unflipped by Newton
    np.testing.assert_allclose(fk.q, clm.q_home, rtol=0, atol=ROUND_TRIP)


def test_other_assembly_mode_is_kept_when_warm_started_on_it(clm):
    """All three elbows flipped with link 2 kept parallel: an exact second assembly mode.

    r1 = 2 a1, r2 = -2 a1 mirrors link 1 about the horizontal; every U centre drops by
    2 l1 sin(a1), so the platform translates straight down and the loops stay closed. FK
    warm-started on that branch must stay on it (no false AssemblyModeError).
    """
    m = clm.model
    link1 = m.jointPlacements[m.getJointId("limb1_r2")].translation
    a1, l1 = math.atan2(link1[2], link1[0]), float(np.linalg.norm(link1))
    q_low = clm.q_home.copy()
    for i in (1, 2, 3):
        q_low[_idx_q(clm, f"limb{i}_r1")], q_low[_idx_q(clm, f"limb{i}_r2")] = 2 * a1, -2 * a1
    assert np.abs(pp.closure_residual(clm, q_low)).max() <= TIGHT  # closed form
    drop = (
        _pose(clm, clm.q_home, "platform").translation - _pose(clm, q_low, "platform").translation
    )
    np.testing.assert_allclose(drop, [0.0, 0.0, 2 * l1 * math.sin(a1)], rtol=0, atol=TIGHT)
    assert np.sign(_passive_det(clm, q_low)) != np.sign(_passive_det(clm, clm.q_home))

    target = np.array([0.03, -0.02, 0.01])
    fk = pp.solve_forward_kinematics(clm, target, q_guess=q_low)
    assert np.sign(_passive_det(clm, fk.q)) == np.sign(_passive_det(clm, q_low))
    # still the low platform: actuators moved <= 30 mm, the branches are 2 l1 sin(a1) apart
    z_low = _pose(clm, q_low, "platform").translation[2]
    assert abs(fk.oMplatform.translation[2] - z_low) < 0.05
    home_branch = pp.solve_forward_kinematics(clm, target)
    assert abs(home_branch.oMplatform.translation[2] - fk.oMplatform.translation[2]) > 0.3


def _limb_subsets():
    return [c for k in range(4) for c in itertools.combinations((1, 2, 3), k)]


def test_assembly_mode_signs_match_numpy_determinants(clm):
    """The solver's assembly-mode signs (det of the passive closure Jacobian, from its LU
    factors) equal numpy's determinant signs at the guess and at the solution.

    Guesses: every subset of elbow-flipped limbs, passive joints perturbed by 0.08 rad, actuators
    drawn in +-30 mm (seeded). FK without the check gives the solution; FK with it must raise
    AssemblyModeError, carrying exactly those two signs, iff they differ, and else return the same
    configuration. All four sign combinations occur, so neither branch is vacuous.
    """
    rng = np.random.default_rng(606)
    seen = set()
    for limbs in _limb_subsets():
        for _ in range(3):
            guess = _flipped_guess(clm, limbs)
            guess[clm.passive_idx] += rng.normal(0.0, 0.08, len(clm.passive_idx))
            actuators = rng.uniform(-0.03, 0.03, len(clm.actuated_idx))
            guess[clm.actuated_idx] = actuators
            free = pp.solve_forward_kinematics(
                clm, actuators, q_guess=guess, check_assembly_mode=False
            )
            assert np.abs(pp.closure_residual(clm, free.q)).max() <= CLOSURE_TOL
            signs = (np.sign(_passive_det(clm, guess)), np.sign(_passive_det(clm, free.q)))
            assert 0.0 not in signs  # away from singularities: numpy's sign is reliable
            seen.add(signs)
            if signs[0] != signs[1]:
                with pytest.raises(pp.AssemblyModeError, match=r"another assembly mode") as exc:
                    pp.solve_forward_kinematics(clm, actuators, q_guess=guess)
                assert (exc.value.det_guess, exc.value.det_solution) == signs, limbs
            else:
                kept = pp.solve_forward_kinematics(clm, actuators, q_guess=guess)
                np.testing.assert_array_equal(kept.q, free.q)
    assert seen == {(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)}


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("side", [-1.0, 1.0], ids=["below", "above"])
@pytest.mark.parametrize("k", [0, 1, 2], ids=["limb1_p", "limb2_p", "limb3_p"])
def test_fk_actuator_outside_limits(clm, k, side):
    a = np.zeros(3)
    a[k] = side * 0.1001
    with pytest.raises(
        pp.ActuatorLimitError,
        match=rf"actuator limb{k + 1}_p = {side * 0.1001:.6g} is outside its limits \[-0.1, 0.1\]",
    ) as exc:
        pp.solve_forward_kinematics(clm, a)
    assert (exc.value.joint, exc.value.lower, exc.value.upper) == (f"limb{k + 1}_p", -0.1, 0.1)


@pytest.mark.parametrize(
    "actuators",
    [np.zeros(2), np.zeros(4), np.array([0.0, np.nan, 0.0]), np.array([0.0, np.inf, 0.0])],
    ids=["too-short", "too-long", "nan", "inf"],
)
def test_fk_bad_actuator_shape(clm, actuators):
    with pytest.raises(
        pp.InvalidValueError, match=r"actuators = .* expected 3 finite values for limb1_p"
    ):
        pp.solve_forward_kinematics(clm, actuators)


@pytest.mark.parametrize(
    "func",
    [pp.closure_residual, pp.closure_jacobian, pp.platform_jacobian, pp.solve_closure],
    ids=["closure_residual", "closure_jacobian", "platform_jacobian", "solve_closure"],
)
def test_bad_configuration_shape(clm, func):
    with pytest.raises(pp.InvalidValueError, match=r"q = .* expected 15 finite values"):
        func(clm, np.zeros(14))


def test_fk_bad_guess_shape(clm):
    with pytest.raises(pp.InvalidValueError, match=r"expected 15 finite values"):
        pp.solve_forward_kinematics(clm, np.zeros(3), q_guess=np.zeros(3))


def test_platform_jacobian_bad_reference(clm):
    with pytest.raises(pp.InvalidValueError, match=r"reference = 'body' .* 'local' or 'world'"):
        pp.platform_jacobian(clm, clm.q_home, reference="body")


def test_ik_unreachable_target(clm):
    """A tilt of 2 rad (115 deg) is beyond what the limbs can reach at any actuator position."""
    z_home = _pose(clm, clm.q_home, "platform").translation[2]
    with pytest.raises(pp.UnreachablePoseError, match=r"looks unreachable") as exc:
        pp.solve_inverse_kinematics(clm, [z_home, 2.0, 0.0])
    assert isinstance(exc.value, pp.ConvergenceError)
    assert np.isfinite(exc.value.residual) and exc.value.residual > CLOSURE_TOL
    assert exc.value.iterations > 0
    assert exc.value.tolerance == CLOSURE_TOL


def test_ik_target_needing_actuators_beyond_limits(clm):
    """z = 2 m is reachable by the unbounded tree only with limb sliders ~1.6 m out: refused."""
    with pytest.raises(pp.ActuatorLimitError, match=r"actuator limb1_p = .* \[-0.1, 0.1\]"):
        pp.solve_inverse_kinematics(clm, [2.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("target", "match"),
    [
        ([1e10, 0.0, 0.0], r"z is 1e\+10 m from the start pose, more than the 50 m \(10000 "),
        ([1e308, 0.0, 0.0], r"z is 1e\+308 m from the start pose"),
        ([-1e308, 0.0, 0.0], r"z is 1e\+308 m from the start pose"),
        ([50.5, 0.0, 0.0], r"z is 50.1\d* m from the start pose, more than the 50 m"),
        (
            [0.4, 1e308, 0.0],
            r"the rotation-vector components \(rx, ry\) have norm 1e\+308 rad > pi",
        ),
        ([0.4, 3.0, 2.0], r"the rotation-vector components \(rx, ry\) have norm 3.60555 rad"),
    ],
    ids=["1e10-m", "1e308-m", "minus-1e308-m", "just-beyond-the-cap", "1e308-rad", "norm-above-pi"],
)
def test_ik_target_out_of_reach_is_refused_before_iterating(clm, target, match):
    """``ik 1e10 0 0`` used to step 5 mm at a time for ever; 1e308 overflowed the step count."""
    t0 = time.perf_counter()
    with pytest.raises(pp.UnreachablePoseError, match=r"is out of reach: " + match) as exc:
        pp.solve_inverse_kinematics(clm, target)
    assert time.perf_counter() - t0 < 1.0  # refused before any Newton iteration
    assert exc.value.iterations == 0
    assert exc.value.residual >= 1.0  # how far the target is (inf-norm of the task distance)


def test_ik_cap_leaves_the_workspace_alone(clm):
    """The cap is 10_000 steps (50 m): every target of the workspace is far inside it."""
    assert IK_MAX_STEPS == 10_000
    ik = pp.solve_inverse_kinematics(clm, [0.40, 0.05, -0.03])
    assert ik.residual <= CLOSURE_TOL


@pytest.mark.parametrize(
    "task",
    [("z", "rx", "bogus"), ("z", "z", "rx"), ("z", "rx"), ("x", "y", "z", "rz")],
    ids=["unknown-name", "duplicate", "too-few", "too-many"],
)
def test_ik_bad_task(clm, task):
    with pytest.raises(
        pp.InvalidValueError, match=r"task = .* expected 3 distinct names among x, y, z, rx, ry, rz"
    ):
        pp.solve_inverse_kinematics(clm, np.zeros(len(task)), task=task)


@pytest.mark.parametrize(
    "target", [np.zeros(2), np.array([0.4, np.nan, 0.0])], ids=["wrong-shape", "nan"]
)
def test_ik_bad_target(clm, target):
    with pytest.raises(pp.InvalidValueError, match=r"target = .* expected 3 finite values"):
        pp.solve_inverse_kinematics(clm, target)


def test_solve_closure_convergence_error(clm):
    """One Newton step from a guess 0.5 rad away cannot close the loops to 1e-12; the error
    counts the steps of both solvers (the compiled one's, then Python's from the same guess)."""
    guess = clm.q_home.copy()
    guess[clm.passive_idx] += 0.5
    steps = 2 if workspace(clm).kernel is not None else 1
    with pytest.raises(
        pp.ConvergenceError, match=rf"loop closure did not converge: .* after {steps} iterations"
    ) as exc:
        pp.solve_closure(clm, guess, max_iter=1)
    assert exc.value.iterations == steps
    assert exc.value.residual > CLOSURE_TOL
    # the same guess converges with the default iteration budget
    assert pp.solve_closure(clm, guess).closure_residual <= CLOSURE_TOL


# --------------------------------------------------------------------------------------------
# sample_workspace
# --------------------------------------------------------------------------------------------
def test_sample_workspace_is_reproducible(clm):
    a = pp.sample_workspace(clm, 8, seed=11, half_range=0.05)
    b = pp.sample_workspace(clm, 8, seed=11, half_range=0.05)
    c = pp.sample_workspace(clm, 8, seed=12, half_range=0.05)
    np.testing.assert_array_equal(a.actuators, b.actuators)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.closure_condition, b.closure_condition)
    assert not np.allclose(a.actuators, c.actuators)


def test_sample_workspace_contract(clm, workspace):
    """Samples closed to 1e-14, inside the limits, actuators as in q, condition below the cap."""
    assert workspace.q.shape == (60, 15)
    assert workspace.actuators.shape == (60, 3)
    lim = clm.actuator_limits
    assert np.all(workspace.actuators >= lim[:, 0]) and np.all(workspace.actuators <= lim[:, 1])
    np.testing.assert_array_equal(workspace.q[:, clm.actuated_idx], workspace.actuators)
    worst = max(np.abs(pp.closure_residual(clm, q)).max() for q in workspace.q)
    assert worst <= 1e-14, f"worst closure residual {worst:.2e}"  # the documented polish level
    assert np.all(workspace.closure_condition <= 1e3)
    # spread over the box, not clustered at home
    assert np.ptp(workspace.actuators, axis=0).min() > 0.15


def test_sample_workspace_half_range_box(clm):
    ws = pp.sample_workspace(clm, 10, seed=3, half_range=np.array([0.01, 0.02, 0.03]))
    assert np.all(np.abs(ws.actuators) <= [0.01, 0.02, 0.03])


@pytest.mark.parametrize("n", [0, -3], ids=["zero", "negative"])
def test_sample_workspace_bad_n(clm, n):
    with pytest.raises(
        pp.InvalidValueError, match=rf"n = {n} is invalid; expected an integer >= 1"
    ):
        pp.sample_workspace(clm, n)


def test_serial_arm_forward_and_inverse_kinematics_without_closures():
    """No closures (UR5 from example-robot-data): FK is the tree FK, IK prescribes the full pose."""
    path = pp.locate_example_robot("ur_description/urdf/ur5_joint_limited_robot.urdf")
    ur5 = pp.load_model(path, measured_frame="tool0")
    q = np.array([0.3, -1.0, 1.2, -0.5, 0.8, 0.2])
    fk = pp.solve_forward_kinematics(ur5, q)
    data = ur5.model.createData()
    pin.framesForwardKinematics(ur5.model, data, q)
    # no loop to close: FK is one pass of the tree, exact to rounding
    assert np.allclose(
        fk.oMplatform.homogeneous, data.oMf[ur5.measured_frame_id].homogeneous, atol=1e-14
    )
    assert pp.conditioning(ur5, q).closure_condition == 1.0
    ik = pp.solve_inverse_kinematics(ur5, pp.pose_components(fk.oMplatform), q_guess=q + 0.05)
    # Newton on 6 pose equations from 0.05 rad away converges to rounding level
    assert np.allclose(ik.actuators, q, atol=1e-9)
    assert pp.platform_jacobian(ur5, q).shape == (6, 6)


# Serial-arm inverse kinematics from home: UR5's zeros are its elbow and wrist singularities
UR5_SWEEP_TARGETS = 200


@pytest.fixture(scope="module")
def ur5() -> pp.ClosedLoopModel:
    path = pp.locate_example_robot("ur_description/urdf/ur5_joint_limited_robot.urdf")
    return pp.load_model(path, measured_frame="tool0")


def _reached(clm: pp.ClosedLoopModel, ik) -> np.ndarray:
    """(6,) pose components [m, rad] of FK at the returned actuators (the result, checked)."""
    return pp.pose_components(pp.solve_forward_kinematics(clm, ik.actuators).oMplatform)


def test_serial_arm_ik_from_home_reaches_every_reachable_target(ur5):
    """200 random reachable targets (FK of uniform in-limit configurations) from home: all
    converge, within the limits, to the pose asked for (the README example failed here)."""
    rng = np.random.default_rng(15)
    lower, upper = ur5.actuator_limits.T
    for _ in range(UR5_SWEEP_TARGETS):
        target = pp.pose_components(
            pp.solve_forward_kinematics(ur5, rng.uniform(lower, upper)).oMplatform
        )
        ik = pp.solve_inverse_kinematics(ur5, target)
        assert ik.residual <= CLOSURE_TOL
        assert ((ik.actuators >= lower) & (ik.actuators <= upper)).all()
        # 1e-12 on the pose equations; FK again from the actuators rounds to ~1e-15
        np.testing.assert_allclose(_reached(ur5, ik), target, rtol=0, atol=ROUND_TRIP)


@pytest.mark.parametrize(
    "offset", [0.0, 1e-15, -1e-15, 1e-9], ids=["home", "+1e-15", "-1e-15", "+1e-9"]
)
def test_serial_arm_ik_near_a_singular_home_is_not_a_knife_edge(ur5, offset):
    """The README's UR5 target from home and from home moved by rounding: whether Newton leaves
    the singular home depended on the last bit (it stopped at step 1/203 on some machines)."""
    target = [0.3, 0.2, 0.4, 0.1, 0.2, 0.3]
    ik = pp.solve_inverse_kinematics(ur5, target, q_guess=ur5.q_home + offset)
    assert ik.residual <= CLOSURE_TOL
    np.testing.assert_allclose(_reached(ur5, ik), target, rtol=0, atol=ROUND_TRIP)


def test_serial_arm_ik_moves_revolute_actuators_by_whole_turns_into_their_limits(ur5):
    """Newton from a guess a turn away ends a turn away: the same pose, moved into the limits."""
    q = np.array([0.3, -1.0, 1.2, -0.5, 0.8, 3.1])
    target = pp.pose_components(pp.solve_forward_kinematics(ur5, q).oMplatform)
    ik = pp.solve_inverse_kinematics(
        ur5, target, q_guess=q + np.array([0, 0, 0, 0, 0, 2 * math.pi])
    )
    np.testing.assert_allclose(ik.actuators, q, rtol=0, atol=ROUND_TRIP)
    assert ik.residual <= CLOSURE_TOL


def test_serial_arm_ik_out_of_reach_fails_after_the_restarts(ur5):
    """2 m away (the UR5 reaches 0.85 m): the continuation and every restart fail, said so."""
    with pytest.raises(
        pp.UnreachablePoseError, match=rf"{IK_RESTARTS} restarts from seeded configurations"
    ):
        pp.solve_inverse_kinematics(ur5, [2.0, 0.0, 0.3, 0.0, 0.0, 0.0])


def test_serial_arm_ik_reachable_only_outside_the_limits(ur5):
    """Shoulder pan limited to +-0.3 rad, a target at -2 rad (or its shoulder flip near +1.1):
    the solutions found are all outside the limits, and the error names the actuator."""
    model = pin.Model(ur5.model)
    lower, upper = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    lower[0], upper[0] = -0.3, 0.3
    model.lowerPositionLimit, model.upperPositionLimit = lower, upper
    narrow = dataclasses.replace(ur5, model=model)
    q = np.array([-2.0, -1.0, 1.2, -0.5, 0.8, 0.2])
    target = pp.pose_components(pp.solve_forward_kinematics(ur5, q).oMplatform)
    with pytest.raises(pp.ActuatorLimitError, match=r"shoulder_pan_joint = .* \[-0.3, 0.3\]"):
        pp.solve_inverse_kinematics(narrow, target)


# --------------------------------------------------------------------------------------------
# The solver keeps the last factorisation on the model: it must never change a result
# --------------------------------------------------------------------------------------------
def test_cached_warm_start_agrees_with_a_fresh_model(clm):
    """A walk of warm starts (cache hits) gives the configurations of fresh, uncached solves."""
    fresh = pp.load_model()
    rng = np.random.default_rng(31)
    q = clm.q_home.copy()
    for _ in range(40):
        a = np.clip(q[clm.actuated_idx] + rng.normal(0, 1e-3, 3), -0.09, 0.09)
        warm = pp.solve_forward_kinematics(clm, a, q)
        cold = pp.solve_forward_kinematics(fresh, a, q.copy())
        # both close to 1e-12; the assembled configuration is unique near q
        assert np.max(np.abs(warm.q - cold.q)) <= 1e-10
        q = warm.q


def test_guess_modified_in_place_after_a_solve_is_not_mistaken_for_the_cached_one(clm):
    """The cache is keyed on the values of q: editing the returned array must not reuse it."""
    fk = pp.solve_forward_kinematics(clm, np.array([0.01, 0.02, -0.01]))
    guess = fk.q  # the array whose factors are cached
    guess[clm.passive_idx] += 0.05  # the same object, other values
    target = np.array([0.012, 0.018, -0.008])
    warm = pp.solve_forward_kinematics(clm, target, guess)
    reference = pp.solve_forward_kinematics(pp.load_model(), target)
    assert np.max(np.abs(pp.closure_residual(clm, warm.q))) <= 1e-12
    assert np.max(np.abs(warm.q - reference.q)) <= 1e-10  # same assembly mode, same solution


def test_copied_model_solves_like_the_original(clm):
    import copy

    twin = copy.deepcopy(clm)
    a = np.array([0.03, -0.02, 0.01])
    assert (
        np.max(
            np.abs(pp.solve_forward_kinematics(twin, a).q - pp.solve_forward_kinematics(clm, a).q)
        )
        <= 1e-12
    )


def test_sample_workspace_names_a_box_without_good_configurations(clm):
    # the closure condition number is >= 17 everywhere: a limit of 2 rejects every draw
    with pytest.raises(
        pp.InvalidValueError, match=r"workspace box .*only 0 of 3 found in 60 draws"
    ):
        pp.sample_workspace(clm, 3, seed=0, max_condition=2.0)


# --------------------------------------------------------------------------------------------
# assemble_home: closing the home of a model built without it
# --------------------------------------------------------------------------------------------
#: Shift of one joint origin [m] that opens the loops of the zero configuration.
SHIFT = 1e-4


@pytest.fixture(scope="module")
def urdf_text() -> str:
    return pp.locate_urdf("prru.urdf").read_text()


#: The origin of joint limb2_r2 up to its z value (group 1), then z (group 2).
_LIMB2_R2_Z = re.compile(
    r'(<joint name="limb2_r2" [^>]*>\s*<parent [^>]*>\s*<child [^>]*>\s*'
    r'<origin [^>]*xyz="\S+ \S+ )([^"]+)"'
)


def _shifted_urdf(text: str) -> str:
    """The shipped URDF with the limb2_r2 origin raised by SHIFT: q = 0 is no longer assembled."""
    out, n = _LIMB2_R2_Z.subn(lambda m: f'{m[1]}{float(m[2]) + SHIFT!r}"', text)
    assert n == 1, "limb2_r2 origin not found"
    return out


@pytest.fixture(scope="module")
def unassembled(urdf_text) -> pp.ClosedLoopModel:
    """A model parsed by build_model (home not assembled) whose zero configuration is open."""
    text = _shifted_urdf(urdf_text)
    assert text != urdf_text
    return build_model(text, source="<shifted>")


def test_build_model_of_a_shifted_origin_is_not_assembled(unassembled):
    np.testing.assert_array_equal(unassembled.q_home, np.zeros(15))
    # the loop of limb 2 is open by about the shift (a lever of O(1) on 0.1 mm)
    assert np.abs(pp.closure_residual(unassembled, unassembled.q_home)).max() > SHIFT / 10


def test_assemble_home_returns_an_assembled_model_itself(clm):
    assert assemble_home(clm) is clm


def test_assemble_home_of_build_model_with_an_assembled_zero_is_the_same_object(urdf_text):
    """The shipped URDF's q = 0 is closed to rounding: nothing to solve, the model is returned."""
    built = build_model(urdf_text)
    assert np.abs(pp.closure_residual(built, built.q_home)).max() <= CLOSURE_TOL
    assert assemble_home(built) is built


def test_assemble_home_closes_an_unassembled_home(unassembled):
    home = unassembled.q_home.copy()
    assembled = assemble_home(unassembled)
    assert assembled is not unassembled
    assert type(assembled) is type(unassembled)
    # the loops are closed on the model's own placements, actuators held at their home values
    assert np.abs(pp.closure_residual(assembled, assembled.q_home)).max() <= CLOSURE_TOL
    np.testing.assert_array_equal(
        assembled.q_home[assembled.actuated_idx], home[unassembled.actuated_idx]
    )
    # the passive joints moved by about the shift, not by rounding
    assert np.abs(assembled.q_home - home).max() > SHIFT / 10
    assert not assembled.q_home.flags.writeable
    # a new model with the same description; the original is untouched
    assert assembled.model is unassembled.model
    assert assembled.closures is unassembled.closures
    assert (assembled.source, assembled.urdf_xml) == (unassembled.source, unassembled.urdf_xml)
    np.testing.assert_array_equal(unassembled.q_home, home)
    # and it is itself assembled: a second call returns it
    assert assemble_home(assembled) is assembled


def test_load_model_from_string_is_build_model_then_assemble_home(urdf_text, unassembled):
    loaded = pp.load_model_from_string(_shifted_urdf(urdf_text), source="<shifted>")
    assert np.abs(pp.closure_residual(loaded, loaded.q_home)).max() <= CLOSURE_TOL
    # the same Newton solve on the same numbers: bit-identical homes
    np.testing.assert_array_equal(loaded.q_home, assemble_home(unassembled).q_home)


def test_assemble_home_with_a_guess_is_a_new_model(clm):
    """A guess is always solved from (even at an assembled home): a new model is returned."""
    again = assemble_home(clm, clm.q_home)
    assert again is not clm
    assert np.abs(pp.closure_residual(again, again.q_home)).max() <= CLOSURE_TOL
    np.testing.assert_allclose(again.q_home, clm.q_home, rtol=0, atol=ROUND_TRIP)


# --------------------------------------------------------------------------------------------
# The workspace of a model: one per model object, never shared with copies
# --------------------------------------------------------------------------------------------
def test_workspace_is_one_object_per_model(clm):
    ws = workspace(clm)
    assert workspace(clm) is ws
    assert workspace(clm).data is ws.data
    assert ws.model is clm.model


@pytest.mark.parametrize(
    "change",
    [{}, {"source": "<copy>"}, {"q_home": np.zeros(15)}],
    ids=["replace-nothing", "replace-source", "replace-q_home"],
)
def test_workspace_is_not_shared_by_replace_copies(clm, change):
    twin = dataclasses.replace(clm, **change)
    assert twin is not clm
    ws, ws_twin = workspace(clm), workspace(twin)
    assert ws_twin is not ws
    assert ws_twin.data is not ws.data
    assert workspace(twin) is ws_twin
    # solving on the copy writes only into the copy's data
    pp.closure_residual(clm, clm.q_home)
    fid = clm.measured_frame_id
    home_pose = pin.SE3(ws.data.oMf[fid])
    fk = pp.solve_forward_kinematics(twin, np.array([0.03, -0.02, 0.01]))
    assert _pose_error(pin.SE3(ws_twin.data.oMf[fid]), fk.oMplatform) <= TIGHT
    assert _pose_error(pin.SE3(ws.data.oMf[fid]), home_pose) == 0.0
    assert _pose_error(home_pose, fk.oMplatform) > 1e-3  # the copy really moved


def test_fk_continuation_is_bounded(clm, monkeypatch):
    """A continuation longer than FK_MAX_STEPS steps is refused at once, not iterated (here the
    direct Newton is made to fail, so the continuation is needed)."""
    from prru_pin.kinematics import FK_MAX_STEPS, _forward

    monkeypatch.setattr(
        _forward, "newton_closure", lambda ws, g, a, tol, it, start=None: (g, 1.0, it, 1.0, 1.0)
    )
    with pytest.raises(pp.ConvergenceError, match=rf"more than {FK_MAX_STEPS} continuation steps"):
        pp.solve_forward_kinematics(clm, clm.q_home[clm.actuated_idx] + 0.05, max_step=1e-7)
    with pytest.raises(pp.InvalidValueError, match=r"max_step = 0.0 is invalid"):
        pp.solve_forward_kinematics(clm, clm.q_home[clm.actuated_idx], max_step=0.0)


def test_fk_from_home_falls_back_to_the_continuation(clm, monkeypatch):
    """When the direct Newton from home fails, the continuation still solves (and agrees)."""
    from prru_pin.kinematics import _forward

    target = clm.q_home[clm.actuated_idx] + np.array([0.06, -0.05, 0.04])
    direct = pp.solve_forward_kinematics(clm, target)
    real = _forward.newton_closure
    calls = []

    def failing_first(ws, guess, actuators, tol, max_iter, start=None):
        calls.append(1)
        if len(calls) == 1:  # the direct attempt: pretend it did not converge
            return guess, 1.0, max_iter, 1.0, 1.0
        return real(ws, guess, actuators, tol, max_iter, start)

    monkeypatch.setattr(_forward, "newton_closure", failing_first)
    fallback = pp.solve_forward_kinematics(clm, target)
    assert len(calls) > 2  # the continuation's steps ran
    np.testing.assert_allclose(fallback.q, direct.q, rtol=0, atol=ROUND_TRIP)


# --------------------------------------------------------------------------------------------
# An overconstrained closure system: a planar four-bar closed by a 6-D closure (6 rows, rank 3)
# --------------------------------------------------------------------------------------------
#: Four-bar in the x-z plane, every axis along y: crank O->A (actuated, length 0.1), coupler
#: A->B, rocker D->B (length 0.15) with D = (0.2, 0, 0). The rocker carries a passive revolute at
#: B; the 6-D closure joins the coupler's end and that joint's link, which coincide at q = 0
#: (A = (0, 0, 0.1), B = (0.2, 0, 0.15)): 3 passive joints, 6 equations of rank 3. Grashof
#: crank-rocker (0.1 + 0.206 < 0.15 + 0.2): the crank turns through its whole range.
FOUR_BAR = """<?xml version="1.0"?>
<robot name="four_bar">
  <link name="base"/>
  <link name="crank"/>
  <link name="coupler"/>
  <link name="coupler_end"/>
  <link name="tool"/>
  <link name="rocker"/>
  <link name="rocker_tip"/>
  <joint name="crank_joint" type="revolute">
    <parent link="base"/>
    <child link="crank"/>
    <origin xyz="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" lower="-3.0" upper="3.0" velocity="1"/>
  </joint>
  <joint name="coupler_joint" type="revolute">
    <parent link="crank"/>
    <child link="coupler"/>
    <origin xyz="0 0 0.1"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" lower="-3.0" upper="3.0" velocity="1"/>
  </joint>
  <joint name="coupler_end_joint" type="fixed">
    <parent link="coupler"/>
    <child link="coupler_end"/>
    <origin xyz="0.2 0 0.05"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="coupler"/>
    <child link="tool"/>
    <origin xyz="0.1 0 0.08"/>
  </joint>
  <joint name="rocker_joint" type="revolute">
    <parent link="base"/>
    <child link="rocker"/>
    <origin xyz="0.2 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" lower="-3.0" upper="3.0" velocity="1"/>
  </joint>
  <joint name="rocker_tip_joint" type="revolute">
    <parent link="rocker"/>
    <child link="rocker_tip"/>
    <origin xyz="0 0 0.15"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" lower="-3.0" upper="3.0" velocity="1"/>
  </joint>
  <transmission name="crank_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="crank_joint">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="crank_motor">
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
  <loop_closure name="coupler_rocker" type="6d" frame_a="coupler_end" frame_b="rocker_tip"/>
  <measured_frame link="tool"/>
  <ik_task components="x"/>
</robot>
"""
CRANK, ROCKER, GROUND = 0.1, 0.15, 0.2
#: The coupler's end in its own frame, and the tool's (from the URDF origins).
COUPLER_END, TOOL = np.array([0.2, 0.05]), np.array([0.1, 0.08])
#: Rows of a 6-D residual (vx, vy, vz, wx, wy, wz) that a motion in the x-z plane about y moves.
IN_PLANE = [0, 2, 4]


@pytest.fixture(scope="module")
def four_bar() -> pp.ClosedLoopModel:
    return pp.load_model_from_string(FOUR_BAR, source="<four-bar>")


def _angle(v) -> float:
    """Angle of an x-z vector from z towards x: a rotation by t about +y adds t to it."""
    return math.atan2(v[0], v[1])


def _rot(t: float, v) -> np.ndarray:
    """An x-z vector rotated by t about +y."""
    c, s = math.cos(t), math.sin(t)
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])


def _four_bar_closed_form(crank: float, branch: int) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles (crank, coupler, rocker, rocker tip) and the tool's x-z position, by circle
    intersection. ``branch`` +1 is home's (B left of the directed line A -> D), -1 the other."""
    A = np.array([CRANK * math.sin(crank), CRANK * math.cos(crank)])
    D = np.array([GROUND, 0.0])
    coupler = float(np.linalg.norm(COUPLER_END - [0.0, 0.0]))  # |B - A| at home
    AD = D - A
    dist = float(np.linalg.norm(AD))
    along = (dist**2 + coupler**2 - ROCKER**2) / (2 * dist)
    height = math.sqrt(coupler**2 - along**2)
    normal = np.array([-AD[1], AD[0]]) / dist  # AD turned by +90 degrees in (x, z)
    B = A + along * AD / dist + branch * height * normal
    coupler_abs = _angle(B - A) - _angle(COUPLER_END)
    rocker = _angle(B - D)
    q = np.array([crank, coupler_abs - crank, rocker, coupler_abs - rocker])
    return q, A + _rot(coupler_abs, TOOL)


def _wrapped(angles: np.ndarray) -> np.ndarray:
    """Angle differences in [-pi, pi): a turning crank takes joints past +-pi, atan2 does not."""
    return (angles + math.pi) % (2 * math.pi) - math.pi


def _four_bar_q(clm, angles) -> np.ndarray:
    """q from (crank, coupler, rocker, rocker tip) angles."""
    q = np.zeros(clm.nq)
    for name, value in zip(
        ("crank_joint", "coupler_joint", "rocker_joint", "rocker_tip_joint"), angles, strict=True
    ):
        q[_idx_q(clm, name)] = value
    return q


def _in_plane_det_sign(clm, q) -> float:
    """Independent assembly mode: sign of det of the in-plane rows of the passive closure
    Jacobian (numpy), relative to home's."""

    def det(qq):
        return np.linalg.det(pp.closure_jacobian(clm, qq)[np.ix_(IN_PLANE, clm.passive_idx)])

    return float(np.sign(det(q)) * np.sign(det(clm.q_home)))


def test_four_bar_loads_with_a_redundant_closure_system(four_bar):
    assert four_bar.n_constraints == 6 and len(four_bar.passive_idx) == 3
    J = pp.closure_jacobian(four_bar, four_bar.q_home)
    sv = np.linalg.svd(J[:, four_bar.passive_idx], compute_uv=False)
    # rank 3: the out-of-plane rows are zero to rounding, the in-plane ones well conditioned
    assert sv[2] > 1e-2 * sv[0]
    np.testing.assert_array_equal(np.abs(J[[1, 3, 5]]).max(), 0.0)
    assert np.abs(pp.closure_residual(four_bar, four_bar.q_home)).max() <= CLOSURE_TOL


def test_four_bar_closed_form_is_home_at_zero(four_bar):
    """The closed form itself: at crank 0 it gives home (all joints 0), on branch +1."""
    angles, tool = _four_bar_closed_form(0.0, +1)
    np.testing.assert_allclose(angles, 0.0, rtol=0, atol=TIGHT)
    oMt = _pose(four_bar, four_bar.q_home, "tool")
    np.testing.assert_allclose(tool, oMt.translation[[0, 2]], rtol=0, atol=TIGHT)


CRANK_ANGLES = (0.3, -0.7, 1.5, 2.9, -2.9)


@pytest.mark.parametrize("crank", CRANK_ANGLES, ids=[f"crank{c}" for c in CRANK_ANGLES])
def test_four_bar_fk_from_home_matches_the_closed_form(four_bar, crank):
    fk = pp.solve_forward_kinematics(four_bar, np.array([crank]))
    angles, tool = _four_bar_closed_form(crank, +1)
    # both solve the same loop to ~1e-12; conditioning of the planar system ~10
    np.testing.assert_allclose(fk.q, _four_bar_q(four_bar, angles), rtol=0, atol=ROUND_TRIP)
    np.testing.assert_allclose(fk.oMplatform.translation[[0, 2]], tool, rtol=0, atol=ROUND_TRIP)
    assert fk.closure_residual <= CLOSURE_TOL
    assert np.abs(pp.closure_residual(four_bar, fk.q)).max() <= CLOSURE_TOL
    assert _in_plane_det_sign(four_bar, fk.q) == 1.0


def test_four_bar_warm_walk_stays_on_each_branch(four_bar):
    """A full turn of the crank in 0.05 rad warm starts, from home and from the other branch:
    each solution is its branch's closed form, so no step jumped across."""
    cranks = np.concatenate([np.arange(0.0, 2.95, 0.05), np.arange(2.95, -2.95, -0.05)])
    for branch in (+1, -1):
        q = _four_bar_q(four_bar, _four_bar_closed_form(0.0, branch)[0])
        assert np.abs(pp.closure_residual(four_bar, q)).max() <= TIGHT  # closed form
        worst = 0.0
        for c in cranks:
            fk = pp.solve_forward_kinematics(four_bar, np.array([c]), q)
            want = _four_bar_q(four_bar, _four_bar_closed_form(float(c), branch)[0])
            worst = max(worst, np.abs(_wrapped(fk.q - want)).max())
            q = fk.q
        assert worst <= ROUND_TRIP, f"branch {branch}: |q - closed form| = {worst:.2e}"


def test_four_bar_assembly_modes_match_the_in_plane_determinant(four_bar):
    """The solver's assembly mode of the redundant system (its reduced determinant) is the sign
    of the in-plane 3x3 determinant, relative to home.

    Guesses: both branches at three crank angles, passive joints perturbed by 0.8 rad (seeded).
    FK without the check gives the solution; FK with it raises AssemblyModeError carrying
    exactly the two independent signs iff they differ, else returns the same configuration.
    Both outcomes occur (measured: 2 of 72 guesses cross; 0 fail to converge with this seed).
    """
    rng = np.random.default_rng(909)
    seen = set()
    for crank in (-1.0, 0.4, 2.0):
        for branch in (+1, -1):
            solution = _four_bar_q(four_bar, _four_bar_closed_form(crank, branch)[0])
            for _ in range(12):
                guess = solution + rng.normal(0.0, 0.8, four_bar.nq)
                guess[four_bar.actuated_idx] = crank
                free = pp.solve_forward_kinematics(
                    four_bar, np.array([crank]), guess, check_assembly_mode=False
                )
                assert np.abs(pp.closure_residual(four_bar, free.q)).max() <= CLOSURE_TOL
                signs = (_in_plane_det_sign(four_bar, guess), _in_plane_det_sign(four_bar, free.q))
                assert 0.0 not in signs  # no guess on the singular set: numpy's sign is reliable
                seen.add(signs)
                if signs[0] != signs[1]:
                    with pytest.raises(pp.AssemblyModeError, match=r"another assembly mode") as exc:
                        pp.solve_forward_kinematics(four_bar, np.array([crank]), guess)
                    assert (exc.value.det_guess, exc.value.det_solution) == signs
                else:
                    kept = pp.solve_forward_kinematics(four_bar, np.array([crank]), guess)
                    np.testing.assert_array_equal(kept.q, free.q)
    assert {(1.0, 1.0), (-1.0, -1.0)} <= seen and any(a != b for a, b in seen), seen


def test_four_bar_closure_jacobian_finite_differences(four_bar):
    rng = np.random.default_rng(77)
    q = four_bar.q_home + rng.normal(0.0, 0.3, four_bar.nq)  # not assembled
    J = pp.closure_jacobian(four_bar, q)
    assert J.shape == (6, 4)
    h = 1e-6
    J_fd = np.empty_like(J)
    for j in range(four_bar.nq):
        dq = np.zeros(four_bar.nq)
        dq[j] = h
        J_fd[:, j] = (
            pp.closure_residual(four_bar, q + dq) - pp.closure_residual(four_bar, q - dq)
        ) / (2 * h)
    assert np.abs(J - J_fd).max() <= FD_RTOL * np.abs(J).max()
    res, J2 = linearize_closure(four_bar, q)
    np.testing.assert_array_equal(res, pp.closure_residual(four_bar, q))
    np.testing.assert_array_equal(J2, J)


def test_four_bar_platform_jacobian_finite_differences(four_bar):
    q = pp.solve_forward_kinematics(four_bar, np.array([0.8])).q
    J = pp.platform_jacobian(four_bar, q, reference="world")
    h = 1e-5
    plus, minus = _fk_pair(four_bar, q, 0, h)
    fd = (plus.translation - minus.translation) / (2 * h)
    np.testing.assert_allclose(J[:3, 0], fd, rtol=0, atol=FD_RTOL * np.abs(J).max())
    # the closed form's tool velocity, by its own central difference
    tool = [_four_bar_closed_form(0.8 + s * h, +1)[1] for s in (1.0, -1.0)]
    np.testing.assert_allclose(J[[0, 2], 0], (tool[0] - tool[1]) / (2 * h), rtol=0, atol=1e-7)
    c = pp.conditioning(four_bar, q, task=("x",))
    assert 1.0 <= c.closure_condition < 100.0 and math.isfinite(c.task_condition)


def test_four_bar_inverse_kinematics_round_trip(four_bar):
    """IK of the tool's x (the declared task) returns the crank angle FK started from."""
    for crank in (0.5, -0.4, 1.2):
        fk = pp.solve_inverse_kinematics(
            four_bar,
            [_four_bar_closed_form(crank, +1)[1][0]],
            q_guess=pp.solve_forward_kinematics(four_bar, np.array([crank + 0.05])).q,
        )
        assert fk.task == ("x",)
        np.testing.assert_allclose(fk.actuators, [crank], rtol=0, atol=ROUND_TRIP)
        assert np.abs(pp.closure_residual(four_bar, fk.q)).max() <= CLOSURE_TOL


# --------------------------------------------------------------------------------------------
# Batches: rows along a trajectory, rows far apart, and rows solved again on a changed model
# --------------------------------------------------------------------------------------------
def _perturbed(clm, rng, scale: float) -> pp.ClosedLoopModel:
    """The model with every joint placement moved by a random twist of about ``scale``."""
    em = pp.build_error_model(clm)
    return em.apply(rng.normal(0.0, scale, em.n))


def test_batch_rows_are_single_solves(clm, workspace):
    """A batch of a 1 mm trajectory and of rows far apart (workspace samples) gives what
    solve_forward_kinematics gives row by row from home (the batch warm-starts each row from
    the previous row's solution: the same solutions, to the tolerance)."""
    rows = workspace.actuators[:12]
    trajectory = rows[0] + np.outer(np.arange(12), [1e-3, -5e-4, 2e-4])
    for acts in (trajectory, rows):
        out = pp.solve_forward_kinematics_batch(clm, acts)
        for fk, a in zip(out, acts, strict=True):
            np.testing.assert_array_equal(fk.q[clm.actuated_idx], a)
            assert fk.closure_residual <= CLOSURE_TOL
            np.testing.assert_allclose(
                fk.q, pp.solve_forward_kinematics(clm, a).q, rtol=0, atol=ROUND_TRIP
            )


@pytest.fixture
def python_solver(clm, monkeypatch):
    """The Python closure solver only: off for the shared model and for every model made during
    the test (their workspaces are created with PRRU_PIN_COMPILED=0)."""
    import prru_pin.kinematics as kin

    monkeypatch.setenv(kin.COMPILED_ENV, "0")
    monkeypatch.setattr(kin.workspace(clm), "kernel", None)


@pytest.mark.parametrize("solver", ["compiled", "python"])
@pytest.mark.parametrize("scale", [1e-5, 1e-3], ids=["lm-step", "first-step"])
def test_warm_starts_solve_each_row_on_the_changed_model(
    clm, workspace, scale, solver, monkeypatch, request
):
    """With WarmStarts, rows solved again on a model a step away are that model's solutions:
    closed to the tolerance on it, equal to cold solves on it, on the same assembly mode. The
    Python solver does it with chord steps from the previous factors (no fallback to a full
    solve); the compiled one keeps no factors (it linearises at each previous solution)."""
    import prru_pin.kinematics as kin

    chords: list[bool] = []
    if solver == "python":
        request.getfixturevalue("python_solver")
        real = _batch._chord_from

        def counting(*args):
            fk = real(*args)
            chords.append(fk is not None)
            return fk

        monkeypatch.setattr(_batch, "_chord_from", counting)
    elif os.environ.get(kin.COMPILED_ENV) == "0":
        pytest.skip(reason="the compiled solver is switched off (the Python solver's run)")
    else:
        assert kin.workspace(clm).kernel is not None
    rng = np.random.default_rng(55)
    acts = workspace.actuators[:15]
    warm = WarmStarts()
    assert len(warm) == 0
    model = clm
    first = pp.solve_forward_kinematics_batch(model, acts, warm=warm)
    assert len(warm) == len(acts)
    for fk, a in zip(first, acts, strict=True):  # the first call: each row from home
        np.testing.assert_array_equal(fk.q, pp.solve_forward_kinematics(clm, a, clm.q_home).q)
    for _ in range(3):
        model = _perturbed(model, rng, scale)
        again = pp.solve_forward_kinematics_batch(model, acts, warm=warm)
        for fk, a in zip(again, acts, strict=True):
            assert np.abs(pp.closure_residual(model, fk.q)).max() <= CLOSURE_TOL
            cold = pp.solve_forward_kinematics(model, a)
            np.testing.assert_allclose(fk.q, cold.q, rtol=0, atol=ROUND_TRIP)
            assert _pose_error(fk.oMplatform, cold.oMplatform) <= ROUND_TRIP
    if solver == "python":
        assert len(chords) == 3 * len(acts) and all(chords)


def test_warm_starts_of_another_row_count_start_from_home(clm, workspace):
    warm = WarmStarts()
    pp.solve_forward_kinematics_batch(clm, workspace.actuators[:5], warm=warm)
    acts = workspace.actuators[5:8]
    out = pp.solve_forward_kinematics_batch(clm, acts, warm=warm)
    assert len(warm) == 3
    for fk, a in zip(out, acts, strict=True):
        np.testing.assert_array_equal(fk.q, pp.solve_forward_kinematics(clm, a, clm.q_home).q)


def test_warm_starts_fall_back_when_the_factors_do_not_fit(
    clm, workspace, monkeypatch, python_solver
):
    """Python solver: a row whose chord steps fail is solved again from its previous solution,
    as solve_forward_kinematics would (here the chord attempt is made to fail every time)."""

    acts = workspace.actuators[:4]
    warm = WarmStarts()
    pp.solve_forward_kinematics_batch(clm, acts, warm=warm)
    model = _perturbed(clm, np.random.default_rng(8), 1e-4)
    calls = []
    monkeypatch.setattr(_batch, "_chord_from", lambda *args: calls.append(1))
    out = pp.solve_forward_kinematics_batch(model, acts, warm=warm)
    assert len(calls) == len(acts)
    for fk, a in zip(out, acts, strict=True):
        np.testing.assert_allclose(
            fk.q, pp.solve_forward_kinematics(model, a).q, rtol=0, atol=ROUND_TRIP
        )


# --------------------------------------------------------------------------------------------
# The Newton matrices: inverse of a square system, least squares otherwise
# --------------------------------------------------------------------------------------------
def test_newton_matrix_of_a_square_matrix_is_its_inverse():
    from prru_pin.kinematics._closure import factorize as _factorize

    rng = np.random.default_rng(5)
    for _ in range(20):
        M = rng.normal(size=(6, 6))
        inverse, rank, sign = _factorize(M)
        # an LU inverse: rounding level times the condition number (<1e4 for these draws)
        np.testing.assert_allclose(inverse @ M, np.eye(6), rtol=0, atol=1e-10)
        assert rank == 6 and sign == np.sign(np.linalg.det(M))


@pytest.mark.parametrize(
    "shape,rank",
    [((6, 3), 3), ((6, 3), 2), ((18, 6), 6)],
    ids=["tall", "tall-deficient", "three-loops"],
)
def test_newton_matrix_of_a_tall_matrix_is_the_pseudo_inverse(shape, rank):
    """Least squares with the rank decided at 1e-9 relative: the minimum-norm step (numpy's
    pinv with the same cut), sign 0 (no determinant), rows of rounding-level noise ignored."""
    from prru_pin.kinematics._closure import factorize as _factorize

    rng = np.random.default_rng(6)
    M = rng.normal(size=(shape[0], rank)) @ rng.normal(size=(rank, shape[1]))
    M += 1e-15 * rng.normal(size=shape)  # dependent rows to rounding, as a planar closure's
    inverse, found, sign = _factorize(M)
    assert found == rank and sign == 0.0
    np.testing.assert_allclose(inverse, np.linalg.pinv(M, rcond=1e-9), rtol=0, atol=1e-9)
    b = M @ rng.normal(size=shape[1])  # a consistent right-hand side: solved exactly
    np.testing.assert_allclose(M @ (inverse @ b), b, rtol=0, atol=1e-10 * np.abs(b).max())


def test_newton_matrix_of_an_exactly_singular_square_matrix_is_the_pseudo_inverse():
    """A zero pivot (here a zero column): the minimum-norm step instead of a division by zero;
    a nearly singular one keeps its LU inverse (its long steps leave the singularity)."""
    from prru_pin.kinematics._closure import factorize as _factorize

    rng = np.random.default_rng(7)
    M = rng.normal(size=(6, 6))
    M[:, 2] = 0.0
    inverse, rank, sign = _factorize(M)
    assert (rank, sign) == (5, 0.0)
    np.testing.assert_allclose(inverse, np.linalg.pinv(M, rcond=1e-9), rtol=0, atol=1e-9)
    M[:, 2] = 1e-13 * rng.normal(size=6)  # singular to 1e-13 relative, not exactly
    inverse, rank, sign = _factorize(M)
    assert rank == 6 and sign == np.sign(np.linalg.det(M))
    np.testing.assert_allclose(inverse @ M, np.eye(6), rtol=0, atol=1e-2)  # cond ~1e13


@pytest.mark.parametrize(
    "singular_values,rank",
    [
        ([2.0, 1.0, 0.5], 3),
        ([2.0, 1.0, 2e-9], 2),  # exactly rtol * s[0] does not count: strictly above it
        ([2.0, 1.0, 2.1e-9], 3),
        ([0.0, 0.0], 0),
        ([], 0),
    ],
    ids=["full", "at-threshold", "above-threshold", "zero-matrix", "empty"],
)
def test_numeric_rank_counts_singular_values_above_rtol_of_the_largest(singular_values, rank):
    from prru_pin._linalg import numeric_rank

    assert numeric_rank(np.array(singular_values), 1e-9) == rank


def test_newton_policy_is_what_both_solvers_read(clm):
    """One policy: its defaults are the documented limits, CLOSURE_TOL is its tolerance, and the
    compiled solver of a model carries its step limits, rank threshold and halvings."""
    import prru_pin.kinematics as kin
    from prru_pin.kinematics import _kernel

    policy = kin.NEWTON_POLICY
    assert (policy.max_iter, policy.closure_max_iter, policy.max_halvings) == (30, 50, 30)
    assert (policy.max_step, policy.max_predictor_step, policy.rank_rtol) == (0.2, 0.5, 1e-9)
    assert kin.CLOSURE_TOL == policy.tol == 1e-12
    np.testing.assert_array_equal(_kernel._limits(policy), [0.2, 0.5, 1e-9, 30.0])
    kernel = kin.workspace(clm).kernel
    if kernel is not None:  # None under PRRU_PIN_COMPILED=0
        np.testing.assert_array_equal(kernel._solver[6], _kernel._limits(policy))
    with pytest.raises(dataclasses.FrozenInstanceError):
        policy.max_step = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("max_step", 0.0, r"max_step = 0.0 is invalid; expected a finite number > 0"),
        ("rank_rtol", math.nan, r"rank_rtol = nan is invalid"),
        ("max_halvings", 2.5, r"max_halvings = 2.5 is invalid; expected an integer >= 1"),
        ("max_iter", 0, r"max_iter = 0 is invalid"),
    ],
    ids=["zero-step", "nan-rtol", "float-count", "no-iterations"],
)
def test_newton_policy_refuses_bad_values(field, value, match):
    with pytest.raises(pp.InvalidValueError, match=match):
        pp.kinematics.NewtonPolicy(**{field: value})


def test_conditioning_without_a_task_uses_the_whole_pose():
    """7 actuators, no <ik_task>: no default task, yet the closure and pose measures exist (the
    Panda's 6 x 7 pose Jacobian at its ready pose is well conditioned)."""
    panda = pp.load_mechanism("Panda")
    assert not panda.task and len(panda.actuated_joints) == 7
    cond = pp.conditioning(panda, panda.q_home)
    assert cond.closure_condition == 1.0
    assert 1.0 <= cond.task_condition < 1e3
    with pytest.raises(pp.InvalidValueError, match=r"task"):
        pp.conditioning(panda, panda.q_home, task=("x", "y"))


@pytest.mark.parametrize("warm", [False, True], ids=["trajectory", "warm-starts"])
def test_serial_batch_rows_are_single_solves(warm):
    """A robot without closures: each batch row is what its own solve returns (the actuators,
    one FK pass), along a trajectory or with WarmStarts; a row outside the limits raises as its
    own solve does."""
    from prru_pin.library import load_mechanism

    ur5 = load_mechanism("UR5")
    rows = ur5.q_home[ur5.actuated_idx] + np.outer(np.arange(4), np.full(6, 0.05))
    starts = WarmStarts() if warm else None
    out = pp.solve_forward_kinematics_batch(ur5, rows, warm=starts)
    for fk, a in zip(out, rows, strict=True):
        single = pp.solve_forward_kinematics(ur5, a)
        np.testing.assert_array_equal(fk.q, single.q)
        assert fk.oMplatform == single.oMplatform
        assert (fk.closure_residual, fk.iterations) == (0.0, 0)
    assert len(starts or [None] * 4) == 4
    bad = rows.copy()
    bad[2, 0] = 1e3
    with pytest.raises(pp.ActuatorLimitError):
        pp.solve_forward_kinematics_batch(ur5, bad)


# --------------------------------------------------------------------------------------------
# Batches in any row order: every row on home's assembly mode
# --------------------------------------------------------------------------------------------
DATA = Path(__file__).parent / "data"
#: Rows drawn per mechanism (those that solve alone from home, away from singularities, kept).
ORDER_ROWS = 16
#: Closure condition number above which a drawn row is dropped: near a parallel singularity
#: two paths may close on the two sides of it (a knife edge, not an ordering defect).
ORDER_CONDITION = 1e4
#: The library's actuator ranges widened about their middle by this factor: rows far apart
#: enough that a warm start from another row lands on other solutions (the old batch raised
#: AssemblyModeError or returned them on the 3-PRRU, 3-PRS, 3-RUU, Delta, 3-RRR and 5-bars).
WIDEN = 2.5


def _widened(clm: pp.ClosedLoopModel, factor: float) -> pp.ClosedLoopModel:
    """The model with its actuator ranges scaled by ``factor`` about their middle."""
    model = pin.Model(clm.model)
    lower, upper = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    idx = list(clm.actuated_idx)
    middle, half = (lower[idx] + upper[idx]) / 2, (upper[idx] - lower[idx]) / 2
    lower[idx], upper[idx] = middle - factor * half, middle + factor * half
    model.lowerPositionLimit, model.upperPositionLimit = lower, upper
    return dataclasses.replace(clm, model=model)


def _closed_library() -> list[str]:
    from conftest import LIBRARY_MODELS

    from prru_pin.library import mechanism_names

    return [n for n in mechanism_names() if LIBRARY_MODELS[n].closures]


def _sdf(name: str, measured: str, **kwargs):
    return lambda: pp.load_model(
        DATA / "sdf" / f"{name}.sdf", actuated=["crank_joint"], measured_frame=measured, **kwargs
    )


def _cassie_leg() -> pp.ClosedLoopModel:
    """Cassie's left leg (example-robot-data), springs rigid, as tests/test_sdf.py loads it."""
    from prru_pin.model import locate_example_robot

    springs = ("knee-shin-joint", "knee-spring-joint", "shin-spring-joint", "tarsus-spring-joint")
    motors = ("roll-op", "yaw-op", "pitch-op", "knee-op", "foot-op")
    return pp.load_model(
        locate_example_robot("cassie_description/robots/cassie.sdf"),
        actuated=[f"left-{m}" for m in motors],
        locked=[f"left-{j}" for j in springs] + ["right-*"],
        measured_frame="left-foot",
        closures={"left-achilles-spring-joint": "3d"},
    )


def _order_models() -> dict[str, object]:
    """Name -> loader of every closed mechanism the order tests run on: the library (ranges
    widened), the test data (onshape, SDF, Cassie's leg, spherical, MJCF files)."""
    from prru_pin.library import load_mechanism

    models: dict[str, object] = {
        name: (lambda n=name: _widened(load_mechanism(n), WIDEN)) for name in _closed_library()
    }
    for path in sorted((DATA / "onshape").glob("*.urdf")):
        models[f"onshape/{path.stem}"] = lambda p=path: pp.load_model(p, mjcf=p.with_suffix(".xml"))
    models["sdf/fourbar"] = _sdf("fourbar", "rocker")
    models["sdf/welded_fourbar"] = _sdf("welded_fourbar", "coupler_end")
    models["sdf/rssr"] = _sdf("rssr", "rocker")
    models["sdf/cassie_leg"] = _cassie_leg
    for path in sorted((DATA / "spherical").glob("*.urdf")):
        models[f"spherical/{path.stem}"] = lambda p=path: pp.load_model(p)
    # MJCF files, loaded as tests/test_mjcf.py does (a Menagerie gripper, a six-bar)
    mjcf = DATA / "mjcf"
    models["mjcf/robotiq_2f85"] = lambda: pp.load_model(
        mjcf / "robotiq_2f85.xml", measured_frame="right_pad", locked=["right_follower_joint"]
    )
    models["mjcf/sixbar"] = lambda: pp.load_model(mjcf / "sixbar.xml", measured_frame="tool")
    # descriptions published by others that ship with the package (the zoo's third-party rows)
    from prru_pin.zoo import load_thirdparty, thirdparty_names

    for name in thirdparty_names():
        models[name] = lambda n=name: load_thirdparty(n)
    return models


ORDER_MODELS = _order_models()


def _rows_that_solve_alone(clm, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """ORDER_ROWS actuator rows drawn in the limits (seeded; at most 10 ORDER_ROWS draws) that
    solve alone from home away from singularities, and their solutions."""
    rng = np.random.default_rng(seed)
    lower, upper = clm.actuator_limits.T
    rows, solutions = [], []
    for a in rng.uniform(lower, upper, size=(10 * ORDER_ROWS, len(lower))):
        if len(rows) == ORDER_ROWS:
            break
        try:
            fk = pp.solve_forward_kinematics(clm, a)
        except (pp.ConvergenceError, pp.AssemblyModeError):
            continue
        if pp.conditioning(clm, fk.q).closure_condition < ORDER_CONDITION:
            rows.append(a)
            solutions.append(fk.q)
    return np.array(rows), np.array(solutions)


def _solver_for_test(solver: str, monkeypatch) -> None:
    import prru_pin.kinematics as kin

    if solver == "python":
        monkeypatch.setenv(kin.COMPILED_ENV, "0")
    elif os.environ.get(kin.COMPILED_ENV) == "0":
        pytest.skip(reason="the compiled solver is switched off (the Python solver's run)")


#: Agreement of two solutions of one row reached along different paths: both closed to 1e-12,
#: closure conditions below ORDER_CONDITION (measured: 5e-11 at most).
SAME_ROW = 1e-9


def _assert_solutions(clm, out, rows, expected) -> None:
    for fk, a, q in zip(out, rows, expected, strict=True):
        np.testing.assert_array_equal(fk.q[clm.actuated_idx], a)
        assert np.abs(pp.closure_residual(clm, fk.q)).max() <= CLOSURE_TOL
        np.testing.assert_allclose(fk.q, q, rtol=0, atol=SAME_ROW)


@pytest.mark.parametrize("solver", ["compiled", "python"])
@pytest.mark.parametrize("name", list(ORDER_MODELS), ids=list(ORDER_MODELS))
def test_batch_rows_in_any_order_are_the_rows_solved_alone(name, solver, monkeypatch):
    """Rows drawn in the limits (kept if they solve alone from home), solved in sorted and in
    shuffled order (seeded), along the batch's chain and with WarmStarts (first from home,
    then from other rows' previous solutions): every result closes the loops and is the row's
    own solution from home, whatever the order; an explicit ``q_guess=q_home`` gives it too."""
    _solver_for_test(solver, monkeypatch)
    clm = ORDER_MODELS[name]()
    rows, alone = _rows_that_solve_alone(clm, seed=71)
    assert len(rows) >= ORDER_ROWS // 2, f"{len(rows)} rows kept"  # the test has rows to order
    ordered = np.lexsort(rows.T[::-1])
    shuffled = np.random.default_rng(72).permutation(len(rows))
    for order in (ordered, shuffled):
        out = pp.solve_forward_kinematics_batch(clm, rows[order])
        _assert_solutions(clm, out, rows[order], alone[order])
    warm = WarmStarts()
    out = pp.solve_forward_kinematics_batch(clm, rows[shuffled], warm=warm)
    _assert_solutions(clm, out, rows[shuffled], alone[shuffled])
    # the same WarmStarts on the sorted rows: each row starts from another row's solution
    out = pp.solve_forward_kinematics_batch(clm, rows[ordered], warm=warm)
    _assert_solutions(clm, out, rows[ordered], alone[ordered])
    for a, q in zip(rows, alone, strict=True):
        explicit = pp.solve_forward_kinematics(clm, a, clm.q_home)
        np.testing.assert_allclose(explicit.q, q, rtol=0, atol=SAME_ROW)


@pytest.mark.parametrize("solver", ["compiled", "python"])
def test_batch_names_the_row_that_no_path_closes(solver, monkeypatch):
    """The widened 5-bar's arms do not reach (0.57, -0.65) rad (its own solve from home stops
    at a residual of 6e-4): in a batch, the error names its index; the other rows alone solve."""
    from prru_pin.library import load_mechanism

    _solver_for_test(solver, monkeypatch)
    clm = _widened(load_mechanism("5-bar"), WIDEN)
    bad = np.array([0.5694767600023831, -0.6536783440317135])
    with pytest.raises(pp.ConvergenceError):
        pp.solve_forward_kinematics(clm, bad)
    rows = np.array([[0.1, 0.0], [0.2, -0.1], bad, [0.3, -0.2]])
    with pytest.raises(pp.ConvergenceError, match=r"batch row 2 \(actuators \[0\.569"):
        pp.solve_forward_kinematics_batch(clm, rows)
    with pytest.raises(pp.ConvergenceError, match=r"batch row 0 "):
        pp.solve_forward_kinematics_batch(clm, rows[2:], warm=WarmStarts())
    assert len(pp.solve_forward_kinematics_batch(clm, np.delete(rows, 2, axis=0))) == 3


def test_batch_names_the_row_that_changes_assembly_mode(clm, monkeypatch):
    """A row whose every path ends on another assembly mode (here the solves are made to
    report it) raises AssemblyModeError with the row's index and both signs."""
    import prru_pin.kinematics as kin

    def other_branch(*args, **kwargs):
        raise pp.AssemblyModeError(1.0, -1.0)

    rows = clm.q_home[clm.actuated_idx] + np.array([[0.0, 0.0, 0.0], [0.09, -0.09, 0.09]])
    monkeypatch.setattr(_batch, "solve_forward_kinematics", other_branch)
    monkeypatch.setattr(_batch, "continuation", other_branch)
    # the first pass leaves the row only when its Newton fails: make it fail (in Python)
    monkeypatch.setattr(kin.workspace(clm), "kernel", None)
    real = _batch.newton_closure
    monkeypatch.setattr(
        _batch,
        "newton_closure",
        lambda ws, g, a, *rest: (g, 1.0, 0, 1.0, 1.0) if a[0] > 0.05 else real(ws, g, a, *rest),
    )
    with pytest.raises(pp.AssemblyModeError, match=r"^batch row 1: .* \+1 -> -1") as exc:
        pp.solve_forward_kinematics_batch(clm, rows)
    assert (exc.value.row, exc.value.det_guess, exc.value.det_solution) == (1, 1.0, -1.0)


@pytest.mark.parametrize("solver", ["compiled", "python"])
def test_delta_assembly_mode_follows_the_range_that_the_pose_turns(solver, monkeypatch):
    """An overconstrained system whose range turns with the pose: the Delta's actuator ranges
    widened 6 times (+-2.4 rad). Along a walk of 200 warm steps from home to the target, numpy
    sees no branch change (det(J_k^T J_k+1) > 0 at every step, J_p's smallest singular value
    above 5e-3 of its largest), yet at the target det(W^T J_p V) with home's bases is negative:
    the range turned by nearly 90 degrees from home's. FK from home (and the batch) solves
    it and ends where the walk does (the home-basis sign raised AssemblyModeError here)."""
    from prru_pin.library import load_mechanism

    _solver_for_test(solver, monkeypatch)
    clm = _widened(load_mechanism("Delta"), 6.0)
    target = np.array([0.6392851165157589, 2.243692571969648, 0.8787111470862015])
    passive = list(clm.passive_idx)

    def jac_p(q):
        return pp.closure_jacobian(clm, q)[:, passive]

    U, _, Vt = np.linalg.svd(jac_p(clm.q_home), full_matrices=False)
    q, J = clm.q_home, jac_p(clm.q_home)
    for t in np.linspace(0.0, 1.0, 201)[1:]:
        a = clm.q_home[clm.actuated_idx] + t * (target - clm.q_home[clm.actuated_idx])
        q = pp.solve_forward_kinematics(clm, a, q, check_assembly_mode=False).q
        J_next = jac_p(q)
        assert np.linalg.det(J.T @ J_next) > 0.0
        sv = np.linalg.svd(J_next, compute_uv=False)
        assert sv[-1] > 5e-3 * sv[0]
        J = J_next
    assert np.linalg.det(U.T @ J @ Vt.T) < 0.0  # home's bases: the sign flipped on the way
    fk = pp.solve_forward_kinematics(clm, target)
    np.testing.assert_allclose(fk.q, q, rtol=0, atol=SAME_ROW)
    batch = pp.solve_forward_kinematics_batch(clm, np.array([target * 0.5, target]))
    np.testing.assert_allclose(batch[1].q, q, rtol=0, atol=SAME_ROW)


@pytest.mark.parametrize("rank", [18, 12], ids=["full", "deficient"])
def test_relative_sign_orients_the_last_factors_by_the_start(rank):
    """The Python solver's branch test of an overconstrained system: +1 for the start itself
    and a small change of it, -1 with one direction of its range reversed, 0 when rank is lost
    (the rank its factorisation found)."""
    from prru_pin.kinematics._closure import factorize as _factorize
    from prru_pin.kinematics._closure import relative_sign as _relative_sign
    from prru_pin.kinematics._state import Linearization as _Linearization

    rng = np.random.default_rng(22)
    U = np.linalg.qr(rng.normal(size=(30, rank)))[0]
    Vt = np.linalg.qr(rng.normal(size=(18, rank)))[0].T
    s = np.linspace(1.0, 2.0, rank)

    def lin(J):
        return _Linearization(b"", None, 0.0, None, None, 1.0, True, J, _factorize(J)[1])

    start = lin((U * s) @ Vt)
    assert _relative_sign(start, start) == 1.0
    assert _relative_sign(start, lin(start.jac_pas + 1e-3 * rng.normal(size=(30, rank)) @ Vt)) == 1
    s[0] = -s[0]
    assert _relative_sign(start, lin((U * s) @ Vt)) == -1.0
    s[0] = 0.0
    assert _relative_sign(start, lin((U * s) @ Vt)) == 0.0


# --------------------------------------------------------------------------------------------
# The kinematic state as a value: the tiers above never read the solvers' workspace
# --------------------------------------------------------------------------------------------
#: The per-model workspace's names: the kinematics solvers' own state (kinematics/_state.py).
_WORKSPACE_NAMES = frozenset({"workspace", "share_workspace", "Workspace"})
PACKAGE = Path(pp.__file__).resolve().parent


def _workspace_readers(source: str, where: str) -> list[str]:
    """Uses of the kinematics' workspace in a module's source: an import of one of
    :data:`_WORKSPACE_NAMES`, a call of one by name, or any attribute of that name
    (``kin.workspace(clm)``, ``pp.kinematics.Workspace``)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            names = sorted({a.name for a in node.names} & _WORKSPACE_NAMES)
            if names:
                out.append(f"{where}:{node.lineno}: imports {', '.join(names)}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            if node.func.id in _WORKSPACE_NAMES:
                out.append(f"{where}:{node.lineno}: calls {node.func.id}()")
        elif isinstance(node, ast.Attribute) and node.attr in _WORKSPACE_NAMES:
            out.append(f"{where}:{node.lineno}: reads .{node.attr}")
    return out


def test_no_module_outside_kinematics_reads_the_workspace():
    """The solvers' Pinocchio data is overwritten by every kinematics call: the error model and
    the tiers above take a configuration's frames as values (kinematic_state, closure_state,
    measured_pose), never what kinematics last left in the workspace."""
    kinematics = PACKAGE / "kinematics"
    found = [
        hit
        for path in sorted(PACKAGE.rglob("*.py"))
        if kinematics not in path.parents
        for hit in _workspace_readers(path.read_text(encoding="utf-8"), str(path))
    ]
    assert found == []


@pytest.mark.parametrize(
    "source",
    [
        "from ..kinematics import workspace\n",
        "from prru_pin.kinematics._state import Workspace\n",
        "ws = workspace(clm)\n",
        "data = kin.workspace(clm).data\n",
        "oMm = pp.kinematics.workspace(clm).measured\n",
        "share_workspace(a, b)\n",
    ],
    ids=["import", "import-class", "call", "attribute-call", "package-path", "share"],
)
def test_selfcheck_workspace_readers_are_found(source):
    assert len(_workspace_readers(source, "synthetic.py")) == 1


def test_selfcheck_sampling_the_workspace_is_not_reading_it():
    source = "from ..kinematics import sample_workspace\nws = sample_workspace(clm, 3)\n"
    assert _workspace_readers(source, "synthetic.py") == []


def _fresh_data_at(clm, q) -> pin.Data:
    """A new Pinocchio data with joint Jacobians and frame placements at q."""
    data = clm.model.createData()
    pin.computeJointJacobians(clm.model, data, q)
    pin.updateFramePlacements(clm.model, data)
    return data


@pytest.mark.parametrize("robot", ["clm", "ur5"], ids=["3-PRRU", "UR5-serial"])
def test_kinematic_state_is_pinocchio_at_q(request, robot):
    """Each field of the state is what Pinocchio computes at q on its own data (the closure
    residual and Jacobian as closure_residual and closure_jacobian), with the documented
    shapes; a configuration 0.05 rad or m (normal, seeded) from home: no closure closed."""
    model = request.getfixturevalue(robot)
    q = model.q_home + 0.05 * np.random.default_rng(8).standard_normal(model.nq)
    state = pp.kinematics.kinematic_state(model, q)
    data = _fresh_data_at(model, q)
    local = pin.ReferenceFrame.LOCAL
    fid = model.measured_frame_id
    # one double-precision pass each, in other orders of operations: rounding only
    np.testing.assert_allclose(state.closure.residual, pp.closure_residual(model, q), atol=TIGHT)
    np.testing.assert_allclose(state.closure.jacobian, pp.closure_jacobian(model, q), atol=TIGHT)
    assert state.closure.residual.shape == (model.n_constraints,)
    assert state.closure.jacobian.shape == (model.n_constraints, model.model.nv)
    assert len(state.closure.frames) == len(model.closures)
    for frames, c in zip(state.closure.frames, model.closures, strict=True):
        aMb = data.oMf[c.frame_a_id].actInv(data.oMf[c.frame_b_id])
        np.testing.assert_allclose(frames.aMb.homogeneous, aMb.homogeneous, atol=TIGHT)
        for got, fid_c in ((frames.regressor_a, c.frame_a_id), (frames.regressor_b, c.frame_b_id)):
            want = pin.computeFrameKinematicRegressor(model.model, data, fid_c, local)
            np.testing.assert_allclose(got, want, atol=TIGHT)
    np.testing.assert_allclose(
        state.oMmeasured.homogeneous, data.oMf[fid].homogeneous, rtol=0, atol=TIGHT
    )
    want = pin.computeFrameKinematicRegressor(model.model, data, fid, local)
    np.testing.assert_allclose(state.measured_regressor, want, rtol=0, atol=TIGHT)
    want = pin.getFrameJacobian(model.model, data, fid, local)[:, model.passive_idx]
    assert state.measured_passive_jacobian.shape == (6, len(model.passive_idx))
    np.testing.assert_allclose(state.measured_passive_jacobian, want, rtol=0, atol=TIGHT)


def test_kinematic_state_is_a_value(clm, workspace100):
    """Solves, and states at other configurations, leave a state already returned unchanged
    (bit for bit: nothing of it is a reference into the solvers' data)."""
    q = workspace100.q[0]
    state = pp.kinematics.kinematic_state(clm, q)
    closure = pp.kinematics.closure_state(clm, q)
    before = [
        state.oMmeasured.homogeneous.copy(),
        state.measured_regressor.copy(),
        state.measured_passive_jacobian.copy(),
        state.closure.residual.copy(),
        state.closure.jacobian.copy(),
        *(f.aMb.homogeneous.copy() for f in closure.frames),
    ]
    pp.solve_forward_kinematics(clm, workspace100.actuators[1])
    pp.solve_forward_kinematics_batch(clm, workspace100.actuators[2:5])
    pp.kinematics.kinematic_state(clm, workspace100.q[5])
    pp.kinematics.closure_state(clm, workspace100.q[6])
    pp.conditioning(clm, workspace100.q[7])
    after = [
        state.oMmeasured.homogeneous,
        state.measured_regressor,
        state.measured_passive_jacobian,
        state.closure.residual,
        state.closure.jacobian,
        *(f.aMb.homogeneous for f in closure.frames),
    ]
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
    moved = pp.kinematics.measured_pose(clm, workspace100.q[5])
    assert not np.array_equal(before[0], moved.homogeneous)


@pytest.mark.parametrize("robot", ["clm", "ur5"], ids=["3-PRRU", "UR5-serial"])
def test_kinematic_states_are_each_rows_state(request, robot):
    """The batch is each row's own state (the same operations: bit for bit)."""
    model = request.getfixturevalue(robot)
    Q = model.q_home + 0.05 * np.random.default_rng(9).standard_normal((3, model.nq))
    for state, q in zip(pp.kinematics.kinematic_states(model, Q), Q, strict=True):
        one = pp.kinematics.kinematic_state(model, q)
        np.testing.assert_array_equal(state.oMmeasured.homogeneous, one.oMmeasured.homogeneous)
        np.testing.assert_array_equal(state.measured_regressor, one.measured_regressor)
        np.testing.assert_array_equal(
            state.measured_passive_jacobian, one.measured_passive_jacobian
        )
        np.testing.assert_array_equal(state.closure.jacobian, one.closure.jacobian)


@pytest.mark.parametrize(
    "bad",
    [np.zeros(15), np.zeros((2, 14)), np.full((2, 15), np.nan)],
    ids=["one-row-1d", "wrong-width", "nan"],
)
def test_kinematic_states_refuse_what_is_not_rows_of_configurations(clm, bad):
    with pytest.raises(
        pp.InvalidValueError, match=r"configurations = .* expected \(m, 15\) finite"
    ):
        pp.kinematics.kinematic_states(clm, bad)


def test_compiled_local_twist_jacobians_declines_what_it_does_not_cover(clm, ur5):
    """None for a robot without closures (no compiled solver) and for no rows."""
    em = pp.build_error_model(ur5)
    compiled = pp.kinematics.compiled_local_twist_jacobians
    assert compiled(ur5, ur5.q_home[None, :], em.n_local, em.closure_columns) is None
    em = pp.build_error_model(clm)
    assert compiled(clm, np.zeros((0, clm.nq)), em.n_local, em.closure_columns) is None


def test_compiled_solver_model_is_a_named_tuple_of_consistent_arrays(clm):
    """The kernel's model (KernelModel): nj joints, 2K + 1 frames (each closure's two, then the
    measured frame), K closures, each array's shape and integer type as documented."""
    from prru_pin.kinematics import _kernel

    kernel = workspace(clm).kernel
    if kernel is None:
        pytest.skip(reason="the compiled solver is off (PRRU_PIN_COMPILED=0) or numba is missing")
    arrays = kernel._arrays
    assert isinstance(arrays, _kernel.KernelModel)
    nj, K, nv = clm.model.njoints - 1, len(clm.closures), clm.model.nv
    shapes = {
        "parents": (nj,),
        "placements": (nj, 3, 4),
        "kinds": (nj,),
        "axes": (nj, 3),
        "idx_q": (nj,),
        "frame_joints": (2 * K + 1,),
        "frame_placements": (2 * K + 1, 3, 4),
        "codes": (K,),
        "rows": (K,),
        "support": (K, nv),
    }
    assert {name: getattr(arrays, name).shape for name in arrays._fields} == shapes
    for name in ("parents", "kinds", "idx_q", "frame_joints", "codes", "rows"):
        assert getattr(arrays, name).dtype == np.int64, name
    np.testing.assert_array_equal(arrays.rows, [rows.start for rows in clm.constraint_rows])
    assert arrays.frame_joints[-1] == clm.model.frames[clm.measured_frame_id].parentJoint - 1
