"""The conventional (ideal-joint IK) model: consistency with Pinocchio, identification, floor."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin.calibration.conventional import (
    LIMB_PARAMETERS,
    build_conventional_model,
    conventional_constraints,
    conventional_ik,
    conventional_to_model,
    identify_conventional,
)
from prru_pin.conventions import DEVICE_PARAMETERS

#: Device frame of the simulated measurements: 2 m away, turned 30 deg about z and tilted.
DEVICE_M_BASE = pin.SE3(
    pin.exp3(np.array([0.0, 0.0, np.radians(30.0)])) @ pin.exp3(np.array([0.1, -0.05, 0.0])),
    np.array([2.0, 0.5, -0.3]),
)


@pytest.fixture(scope="module")
def cm(clm):
    return build_conventional_model(clm)


@pytest.fixture(scope="module")
def calib_set(clm):
    """40 calibration configurations over the whole actuator range (seeded)."""
    return pp.sample_workspace(clm, 40, seed=11)


@pytest.fixture(scope="module")
def holdout_set(clm):
    """15 held-out configurations (another seed)."""
    return pp.sample_workspace(clm, 15, seed=12)


def _perturbed(cm, rng, *, skip=()):
    """values0 + N(0, 1e-3): 1 mm on lengths, 1 mrad on angles; names containing skip kept."""
    delta = rng.normal(0.0, 1e-3, cm.n)
    for k, name in enumerate(cm.names):
        if any(s in name for s in skip):
            delta[k] = 0.0
    return cm.values0 + delta


def _device_poses(model, ws):
    """FK poses of ``model`` at the samples' actuators, expressed in the device frame."""
    out = []
    for a, q in zip(ws.actuators, ws.q, strict=True):
        out.append(DEVICE_M_BASE * pp.solve_forward_kinematics(model, a, q_guess=q).oMplatform)
    return out


def _rough_guess(rng):
    """The true registration off by ~3 mm / 3 mrad per axis."""
    return DEVICE_M_BASE * pin.exp6(rng.normal(0.0, 3e-3, 6))


# --------------------------------------------------------------------------------------------
# The model and its inverse kinematics
# --------------------------------------------------------------------------------------------
def test_parameter_layout(cm, clm):
    n_act = len(clm.actuated_joints)
    assert cm.n == len(LIMB_PARAMETERS) * n_act == 39
    assert len(set(cm.names)) == cm.n
    assert cm.names[:2] == ("limb1.b_x", "limb1.b_y")
    assert set(cm.units) == {"m", "rad"} and len(cm.units) == cm.n
    assert np.isfinite(cm.values0).all()
    assert cm.index("limb2.L1") == len(LIMB_PARAMETERS) + LIMB_PARAMETERS.index("L1")
    with pytest.raises(pp.UnknownNameError):
        cm.index("limb9.L1")


def test_nominal_values_rebuild_the_nominal_model(cm, clm):
    built = conventional_to_model(cm, cm.values0)
    for a, b in zip(clm.model.jointPlacements, built.model.jointPlacements, strict=True):
        # placements recomputed from lengths and directions: rounding level
        assert np.abs(pin.log6(a.inverse() * b).vector).max() <= 1e-12
    for fa, fb in zip(clm.model.frames, built.model.frames, strict=True):
        assert np.abs(pin.log6(fa.placement.inverse() * fb.placement).vector).max() <= 1e-12


def test_nominal_consistency(cm, clm):
    ws = pp.sample_workspace(clm, 24, seed=3)
    for a, q in zip(ws.actuators, ws.q, strict=True):
        fk = pp.solve_forward_kinematics(clm, a, q_guess=q)
        # closed form vs loops closed to 1e-12: agreement at rounding level
        assert np.abs(conventional_ik(cm, cm.values0, fk.oMplatform) - a).max() <= 1e-9
        # every U centre in its limb plane (ideal joints)
        assert np.abs(conventional_constraints(cm, cm.values0, fk.oMplatform)).max() <= 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2], ids=lambda s: f"seed{s}")
def test_built_model_consistency(cm, clm, seed):
    rng = np.random.default_rng(seed)
    theta = _perturbed(cm, rng)
    built = conventional_to_model(cm, theta)
    ws = pp.sample_workspace(clm, 10, seed=100 + seed)
    for a in ws.actuators:
        fk = pp.solve_forward_kinematics(built, a)  # continuation from the built model's home
        # closure residual 1e-12 and an O(1) actuator/pose sensitivity: far below 1e-9
        assert np.abs(conventional_ik(cm, theta, fk.oMplatform) - a).max() <= 1e-9
        # the built model keeps its (tilted, moved) limb planes: constraints vanish too
        assert np.abs(conventional_constraints(cm, theta, fk.oMplatform)).max() <= 1e-9


def test_rail_slide_along_r1_axis_is_invisible_to_ik(cm, clm, calib_set):
    """b along w: the IK does not change, the limb plane (hence the FK pose) does; only the
    constraint equation sees it."""
    lb = cm.limbs[1]
    theta = cm.values0.copy()
    k = cm.index("limb2.b_x")
    theta[k : k + 3] += 1e-3 * lb.t0  # 1 mm along the (nominal) R1 axis
    built = conventional_to_model(cm, theta)
    for a, q in zip(calib_set.actuators[:5], calib_set.q[:5], strict=True):
        oMp = pp.solve_forward_kinematics(clm, a, q_guess=q).oMplatform
        # exact invariance of the projected distance: rounding level
        assert np.abs(conventional_ik(cm, theta, oMp) - a).max() <= 1e-12
        # the nominal pose's U centre is now 1 mm off limb 2's plane (u unchanged, so w = t0)
        g = conventional_constraints(cm, theta, oMp)
        np.testing.assert_allclose(g, [0.0, -1e-3, 0.0], rtol=0, atol=1e-12)
        moved = pp.solve_forward_kinematics(built, a, q_guess=q).oMplatform
        # the 1 mm shift of a limb plane moves the platform by a comparable amount
        assert np.linalg.norm(moved.translation - oMp.translation) > 1e-4


def test_unreachable_pose_raises(cm, clm):
    home = pp.solve_forward_kinematics(clm, clm.q_home[clm.actuated_idx]).oMplatform
    far = pin.SE3(np.eye(3), np.array([5.0, 0.0, 0.0])) * home  # 5 m sideways
    with pytest.raises(pp.UnreachablePoseError, match="L1"):
        conventional_ik(cm, cm.values0, far)


# --------------------------------------------------------------------------------------------
# Identification
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1], ids=lambda s: f"seed{s}")
def test_self_identification(cm, calib_set, holdout_set, seed):
    """Truth in the model's gauge: every parameter perturbed except the rail base points and the
    actuator offsets (they carry the redundancies; see test_self_identification_all_perturbed)."""
    rng = np.random.default_rng(seed)
    theta_true = _perturbed(cm, rng, skip=(".b_", ".q0"))
    truth = conventional_to_model(cm, theta_true)
    poses = _device_poses(truth, calib_set)
    guess = _rough_guess(rng)
    res = identify_conventional(cm, calib_set.actuators, poses, device_M_base_initial=guess)

    # 8 redundancies (3 q0 / b along u, 3 translations, 2 horizontal rotations), carried by the
    # offsets and rail base points thanks to the pivoting groups: the 3 q0, the 3 rail heights
    # (vertical rails: z translation and the horizontal rotations) and 2 horizontal b components
    assert res.rank == cm.n + 6 - 8 == len(res.identified)
    assert len(res.fixed) == 8
    assert all(".b_" in f or ".q0" in f for f in res.fixed)
    assert {f"limb{i}.{c}" for i in (1, 2, 3) for c in ("q0", "b_z")} <= set(res.fixed)
    # the limb-plane offsets (b along w) are identified: with vertical rails every limb keeps at
    # least one horizontal b component (b_x, b_y span the horizontal plane, w is horizontal)
    for i in (1, 2, 3):
        assert f"limb{i}.b_x" in res.identified or f"limb{i}.b_y" in res.identified, res.fixed
    assert all(r in res.identified for r in DEVICE_PARAMETERS)
    assert res.fit.converged and res.constraint_residuals
    assert 0.0 < res.fit.seconds < 60.0
    assert 1 <= res.fit.iterations <= res.fit.nfev <= 200
    # the start and the shared result vocabulary (unknown_names, x, std)
    assert res.device_M_base_initial is guess
    assert res.device_M_base.isApprox(guess * pin.exp6(res.xi), 1e-14)
    assert res.unknown_names == res.identified
    values = dict(zip(cm.names + DEVICE_PARAMETERS, [*res.theta, *res.xi], strict=True))
    np.testing.assert_array_equal(res.x, [values[n] for n in res.identified])
    assert res.std.shape == (len(res.identified),)
    # noise-free data in the model's gauge: exact fit up to rounding (measured ~1e-13 m)
    assert res.rms_residual <= 1e-9
    assert res.rms_constraint <= 1e-9
    assert res.fit.cost_initial > 1e6 * res.fit.cost_final
    for a, q in zip(holdout_set.actuators, holdout_set.q, strict=True):
        P_true = DEVICE_M_BASE * pp.solve_forward_kinematics(truth, a, q_guess=q).oMplatform
        P_fit = res.device_M_base * pp.solve_forward_kinematics(res.model, a, q_guess=q).oMplatform
        # the truth is in the model's gauge: rounding level (measured <= 3e-13 m / 8e-13 rad)
        assert np.linalg.norm(P_fit.translation - P_true.translation) <= 1e-8
        assert np.abs(pin.log3(P_fit.rotation.T @ P_true.rotation)).max() <= 1e-8


def test_self_identification_all_perturbed(cm, calib_set, holdout_set):
    """Every parameter perturbed (limb-plane offsets included): the residual still vanishes to
    second order and the held-out poses are reproduced."""
    rng = np.random.default_rng(7)
    truth = conventional_to_model(cm, _perturbed(cm, rng))
    poses = _device_poses(truth, calib_set)
    res = identify_conventional(cm, calib_set.actuators, poses, _rough_guess(rng))
    # the horizontal base rotations are redundant only to first order: with 1 mm / 1 mrad errors
    # the fixed gauge leaves ~(1e-3)^2 * 1e-3 m (measured 1.5e-10 m actuators, 1.6e-9 m planes)
    assert res.rms_residual <= 1e-8
    assert res.rms_constraint <= 1e-8
    for a, q in zip(holdout_set.actuators, holdout_set.q, strict=True):
        P_true = DEVICE_M_BASE * pp.solve_forward_kinematics(truth, a, q_guess=q).oMplatform
        P_fit = res.device_M_base * pp.solve_forward_kinematics(res.model, a, q_guess=q).oMplatform
        # the same second-order gauge mismatch (measured <= 7e-9 m, 1.3e-8 rad)
        assert np.linalg.norm(P_fit.translation - P_true.translation) <= 1e-7
        assert np.abs(pin.log3(P_fit.rotation.T @ P_true.rotation)).max() <= 1e-7


def test_standard_deviations_scale_with_the_residual(cm, calib_set):
    """``std`` from ``s2 inv(J^T J)``: proportional to the residual, and it describes the spread.

    Truth in the model's gauge and noise-free poses; the actuators get the same standard-normal
    draw scaled by 0 (exact fit), 1 um and 10 um."""
    rng = np.random.default_rng(5)
    theta_true = _perturbed(cm, rng, skip=(".b_", ".q0"))
    poses = _device_poses(conventional_to_model(cm, theta_true), calib_set)
    guess = _rough_guess(rng)
    draw = rng.standard_normal(calib_set.actuators.shape)
    fits = {
        sigma: identify_conventional(cm, calib_set.actuators + sigma * draw, poses, guess)
        for sigma in (0.0, 1e-6, 1e-5)
    }
    for res in fits.values():
        assert res.fit.converged
        assert res.std.shape == (len(res.identified),) == (cm.n + 6 - 8,)
        assert np.isfinite(res.std).all() and (res.std >= 0).all()
    exact, small, large = fits[0.0], fits[1e-6], fits[1e-5]
    assert (small.std > 0).all() and (large.std > 0).all()
    assert small.identified == large.identified == exact.identified
    # exact fit: residual at rounding, std with it (measured <= 8e-12 m / rad)
    assert exact.std.max() <= 1e-9
    # the residual is linear in the noise and J barely moves: std x10 (measured 9.93 .. 10.05)
    np.testing.assert_allclose(large.std / small.std, 10.0, rtol=0.05)
    assert (exact.std < 1e-3 * small.std).all()
    # ... and it is the spread of the estimates: errors in units of std have rms ~1 (measured
    # 0.96, largest 2.4 of 37)
    names = cm.names + DEVICE_PARAMETERS
    x_true = np.concatenate([theta_true, pin.log6(guess.inverse() * DEVICE_M_BASE).vector])
    x_true = x_true[[names.index(n) for n in large.identified]]
    for res in (small, large):
        z = (res.x - x_true) / res.std
        assert 0.5 < np.sqrt(np.mean(z**2)) < 2.0, z
        assert np.abs(z).max() < 5.0, z


def test_evaluation_limit_is_not_convergence(cm, calib_set):
    rng = np.random.default_rng(3)
    truth = conventional_to_model(cm, _perturbed(cm, rng, skip=(".b_", ".q0")))
    poses = _device_poses(truth, calib_set)
    res = identify_conventional(cm, calib_set.actuators, poses, _rough_guess(rng), max_nfev=1)
    # stopped by the limit (MINPACK's LM may count one evaluation past it), not converged
    assert not res.fit.converged
    assert "maximum number of function evaluations" in res.fit.message
    assert 1 <= res.fit.iterations <= res.fit.nfev <= 2


def test_pose_formats_agree(cm, calib_set):
    rng = np.random.default_rng(3)
    truth = conventional_to_model(cm, _perturbed(cm, rng, skip=(".b_", ".q0")))
    poses = _device_poses(truth, calib_set)
    guess = _rough_guess(rng)
    ref = identify_conventional(cm, calib_set.actuators, poses, guess)
    xyzquat = np.array([pin.SE3ToXYZQUAT(P) for P in poses])
    homogeneous = np.array([P.homogeneous for P in poses])
    for data in (xyzquat, homogeneous):
        other = identify_conventional(cm, calib_set.actuators, data, guess)
        assert other.fixed == ref.fixed
        # the same data through a quaternion / matrix round trip: both fits converge to the
        # same exact solution (rounding amplified by the conditioning, ~1e-5)
        assert np.abs(other.theta - ref.theta).max() <= 1e-9
        assert other.rms_residual <= 1e-9


@pytest.fixture(scope="module")
def general_truth(clm, calib_set):
    """A robot with every placement perturbed (axis tilts, U offsets, ...): the paper's point.

    Returns (true model, device poses of ``calib_set``, rough registration guess)."""
    rng = np.random.default_rng(2021)
    em = pp.build_error_model(clm)
    true = em.apply(rng.normal(0.0, 1e-3, em.n))  # 1 mm / 1 mrad on every placement component
    return true, _device_poses(true, calib_set), _rough_guess(rng)


def _holdout_errors(model, device_M_base, true, holdout_set):
    """(rms position [m], mean orientation [rad]) of a model on the held-out set."""
    pos, ori = [], []
    for a, q in zip(holdout_set.actuators, holdout_set.q, strict=True):
        P_true = DEVICE_M_BASE * pp.solve_forward_kinematics(true, a, q_guess=q).oMplatform
        P_fit = device_M_base * pp.solve_forward_kinematics(model, a, q_guess=q).oMplatform
        pos.append(np.linalg.norm(P_fit.translation - P_true.translation))
        ori.append(np.linalg.norm(pin.log3(P_fit.rotation.T @ P_true.rotation)))
    return float(np.sqrt(np.mean(np.square(pos)))), float(np.mean(ori))


def _kabsch(points_base, points_device):
    """device_M_base minimising the point distances (rigid least squares)."""
    ca, cb = points_base.mean(axis=0), points_device.mean(axis=0)
    U, _, Vt = np.linalg.svd((points_base - ca).T @ (points_device - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return pin.SE3(R, cb - R @ ca)


def test_general_errors_leave_a_floor(cm, clm, calib_set, holdout_set, general_truth):
    """The conventional model (actuation + constraint rows) on a robot with general errors:
    clearly better than the nominal model, but with an ideal-joint floor."""
    true, poses, guess = general_truth
    res = identify_conventional(cm, calib_set.actuators, poses, guess)
    assert res.constraint_residuals and res.rank == cm.n + 6 - 8
    # the ideal-joint model absorbs most of the errors (stacked rms 3.8e-3 m -> 1.4e-5 m: actuator
    # rows 1.4e-6 m, constraint rows 2.0e-5 m), but not all: its self-identification floor is
    # <= 1.6e-9 m (test_self_identification_all_perturbed), so 1e-7 m is well above what the
    # model can explain
    assert res.rms_constraint > 1e-7, res.rms_constraint
    assert res.fit.cost_final < 1e-4 * res.fit.cost_initial, res.fit

    conv_pos, conv_ori = _holdout_errors(res.model, res.device_M_base, true, holdout_set)
    nominal_pos, nominal_ori = _holdout_errors(clm, DEVICE_M_BASE, true, holdout_set)
    # nominal model, registration alone fitted (Kabsch of its FK points on the measured points)
    points = np.array(
        [
            pp.solve_forward_kinematics(clm, a, q_guess=q).oMplatform.translation
            for a, q in zip(calib_set.actuators, calib_set.q, strict=True)
        ]
    )
    dMb = _kabsch(points, np.array([P.translation for P in poses]))
    registered_pos, _ = _holdout_errors(clm, dMb, true, holdout_set)
    figures = (
        f"held-out rms position: conventional {conv_pos * 1e6:.1f} um, nominal (true device "
        f"frame) {nominal_pos * 1e6:.1f} um, nominal (registration fitted) "
        f"{registered_pos * 1e6:.1f} um; mean orientation: conventional {conv_ori * 1e6:.1f} urad, "
        f"nominal {nominal_ori * 1e6:.1f} urad"
    )
    # measured 23.8 um / 56 urad vs 3221 um / 7.8 mrad (nominal) and 554 um (registered nominal)
    assert conv_pos < nominal_pos, figures
    assert conv_pos < registered_pos, figures
    assert conv_ori < nominal_ori, figures
    # ... but the ideal joints leave a floor far above the complete model's (~5 um with noise)
    assert conv_pos > 1e-5, figures


def test_actuator_only_fit_cannot_see_the_limb_planes(cm, calib_set, holdout_set, general_truth):
    """``constraint_residuals=False``: the actuator residual alone (the old behaviour)."""
    true, poses, guess = general_truth
    res = identify_conventional(cm, calib_set.actuators, poses, guess, constraint_residuals=False)
    # 3 more exact redundancies than with the constraint rows: b along w (the limb planes)
    assert not res.constraint_residuals
    assert res.rank == cm.n + 6 - 11 == len(res.identified)
    assert len(res.fixed) == 11
    assert sum(".b_" in f for f in res.fixed) == 8 and sum(".q0" in f for f in res.fixed) == 3
    assert 0.0 < res.fit.seconds < 60.0
    # an actuator fit far tighter than with the constraint rows (measured 4.9e-8 m, from 2.2e-3 m;
    # 5e-8 .. 2.5e-7 m over seeds) but above the 1.5e-10 m self-identification floor ...
    initial_rms = np.sqrt(2.0 * res.fit.cost_initial / res.residuals.size)
    assert 1e-8 < res.rms_residual < 1e-3 * initial_rms, (res.rms_residual, initial_rms)
    # ... while the measured poses stay far off the model's limb planes (measured 8.6e-4 m rms)
    assert res.rms_constraint > 1e-4, res.rms_constraint
    # and the held-out poses ~mm off in the constrained directions (measured 1.2e-3 m rms)
    pos, _ = _holdout_errors(res.model, res.device_M_base, true, holdout_set)
    assert pos > 1e-4, pos


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------
def _good_inputs(cm, clm, calib_set):
    acts = calib_set.actuators[:8]
    poses = [
        pp.solve_forward_kinematics(clm, a, q_guess=q).oMplatform
        for a, q in zip(acts, calib_set.q[:8], strict=True)
    ]
    return acts, poses


@pytest.mark.parametrize(
    ("case", "match"),
    [
        pytest.param("theta_short", r"^theta = ", id="theta_short"),
        pytest.param("theta_nan", r"^theta = ", id="theta_nan"),
        pytest.param("constraints_theta_nan", r"^theta = ", id="constraints_theta_nan"),
        pytest.param("constraints_pose_not_se3", "oMplatform", id="constraints_pose_not_se3"),
        pytest.param("theta_negative_length", r"theta \(L1, L2\)", id="theta_negative_length"),
        pytest.param("pose_not_se3", "oMplatform", id="pose_not_se3"),
        pytest.param("actuators_1d", "actuators", id="actuators_1d"),
        pytest.param("actuators_wrong_columns", "actuators", id="actuators_wrong_columns"),
        pytest.param("poses_count", "poses_device", id="poses_count"),
        pytest.param("poses_bad_array", "poses_device", id="poses_bad_array"),
        pytest.param("registration_not_se3", "device_M_base_initial", id="registration_not_se3"),
        pytest.param("method", "method", id="method"),
    ],
)
def test_bad_input_raises_invalid_value(cm, clm, calib_set, case, match):
    acts, poses = _good_inputs(cm, clm, calib_set)
    theta = cm.values0.copy()
    M0 = pin.SE3.Identity()
    with pytest.raises(pp.InvalidValueError, match=match):
        if case == "theta_short":
            conventional_ik(cm, theta[:-1], poses[0])
        elif case == "theta_nan":
            theta[3] = np.nan
            conventional_ik(cm, theta, poses[0])
        elif case == "constraints_theta_nan":
            theta[3] = np.nan
            conventional_constraints(cm, theta, poses[0])
        elif case == "constraints_pose_not_se3":
            conventional_constraints(cm, theta, poses[0].homogeneous)
        elif case == "theta_negative_length":
            theta[cm.index("limb1.L1")] = -0.25
            conventional_to_model(cm, theta)
        elif case == "pose_not_se3":
            conventional_ik(cm, theta, poses[0].homogeneous)
        elif case == "actuators_1d":
            identify_conventional(cm, acts[0], poses[:1], M0)
        elif case == "actuators_wrong_columns":
            identify_conventional(cm, acts[:, :2], poses, M0)
        elif case == "poses_count":
            identify_conventional(cm, acts, poses[:-1], M0)
        elif case == "poses_bad_array":
            identify_conventional(cm, acts, np.zeros((len(acts), 6)), M0)
        elif case == "registration_not_se3":
            identify_conventional(cm, acts, poses, np.eye(4))
        elif case == "method":
            identify_conventional(cm, acts, poses, M0, method="dogbox")


@pytest.mark.parametrize("form", ["array", "list"])
def test_position_only_data_is_refused(cm, clm, calib_set, form):
    acts, poses = _good_inputs(cm, clm, calib_set)
    points = [P.translation.copy() for P in poses]
    data = np.array(points) if form == "array" else points
    with pytest.raises(pp.MeasurementError, match="position-only") as info:
        identify_conventional(cm, acts, data, pin.SE3.Identity())
    assert isinstance(info.value, pp.PrruError)
    assert "orientation" in str(info.value)


def test_non_ideal_nominal_is_refused(clm):
    em = pp.build_error_model(clm)
    perturbed = em.apply(np.random.default_rng(0).normal(0.0, 1e-3, em.n))
    with pytest.raises(pp.InvalidValueError, match="ideal PRRU design"):
        build_conventional_model(perturbed)
