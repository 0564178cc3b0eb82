"""Tests of the identifiable parameter set: the two-step POE derivation, its numerical check, and
identification with the minimal parameters only (completeness, continuity, generality).

Measured figures quoted in comments come from these seeded fixtures (workspace: 60 poses over the
full +-100 mm actuator range, seed 7).
"""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pinocchio as pin
import pytest
import yaml

import prru_pin as pp
from prru_pin.error_model import twist_jacobian
from prru_pin.exceptions import IdentifiabilityError
from prru_pin.identifiability import (
    RANK_RTOL,
    STEP_CLUSTER,
    STEP_COMMUTING,
    STEP_DEVICE,
    STEP_OFFSET,
    Cause,
    base_frame_directions,
    explain_disagreement,
    formula_count,
    identifiability_table,
)
from prru_pin.library import load_mechanism, mechanism_names

#: Reflector point in the measured frame [m] for the position measure (non-zero on purpose).
REFLECTOR = np.array([0.05, 0.02, 0.03])
MEASURES = [("pose", None), ("position", REFLECTOR)]
MEASURE_IDS = ["pose", "position"]
#: Step-1 components per joint type/axis (the shipped joints have coordinate axes: r1 and r2
#: about y, r3 about x, r4 about z, p along z).
AXIS_COMPONENTS = {"r1": {"vy", "wy"}, "r2": {"vy", "wy"}, "r3": {"vx", "wx"}, "r4": {"vz", "wz"}}
PRISMATIC_COMPONENTS = {"vx", "vy", "vz", "wz"}
JOINTS = [f"limb{i}_{j}" for i in (1, 2, 3) for j in ("p", "r1", "r2", "r3", "r4")]
#: Central gap required between the last identifiable and the first null singular value: the
#: null ones sit at rounding (~3e-16 relative), the identifiable ones above ~2e-8 (measured gap:
#: 10.0 decades pose, 8.0 position).
MIN_GAP_DECADES = 6.0
#: Largest principal angle between analytic and numerical null spaces [rad] (measured: 1.6e-11
#: pose, 1.5e-9 position; the numerical basis is only as good as ~eps / (sigma_min / sigma_1)).
MAX_NULL_ANGLE = 1e-6


def _em(clm, measure, reflector=None) -> pp.ErrorModel:
    return pp.build_error_model(clm, measure, reflector=reflector)


@pytest.fixture(scope="module", params=MEASURES, ids=MEASURE_IDS)
def em(request, clm) -> pp.ErrorModel:
    return _em(clm, *request.param)


@pytest.fixture(scope="module")
def minimal(em) -> pp.MinimalParameters:
    return pp.minimal_parameters(em)


@pytest.fixture(scope="module")
def held_out(clm) -> pp.WorkspaceSamples:
    """20 poses not used for training (another seed), over the full range."""
    return pp.sample_workspace(clm, 20, seed=2024, half_range=0.1)


# --------------------------------------------------------------------------- the derivation


def _removed(minimal, step):
    return [r for r in minimal.removed if r.step == step]


@pytest.mark.parametrize("joint", JOINTS, ids=JOINTS)
def test_step1_removes_the_components_commuting_with_the_joint(clm, joint):
    minimal = pp.minimal_parameters(_em(clm, "pose"))
    got = {r.name.split(".")[1] for r in _removed(minimal, 1) if r.joint == joint}
    kind = joint.split("_")[1]
    if kind == "p":
        # a pure translation commutes with every translation and with the rotation about itself
        assert got == PRISMATIC_COMPONENTS
    else:
        # a rotation commutes with the translation along and the rotation about its axis
        assert got == AXIS_COMPONENTS[kind]
    # the removed parameters are the joint's own
    assert all(r.name.startswith(joint + ".") for r in _removed(minimal, 1) if r.joint == joint)


def test_step2_removes_one_parameter_per_passive_joint(em, minimal):
    clm = em.clm
    step2 = _removed(minimal, 2)
    assert len(step2) == 12
    assert sorted(r.joint for r in step2) == sorted(clm.passive_joints)
    assert not set(clm.actuated_joints) & {r.joint for r in step2}, "actuators are measured"
    names = [r.name for r in minimal.removed]
    assert len(names) == len(set(names)) == em.n - minimal.n
    assert all("zero offset of passive joint" in r.reason for r in step2)
    # analytic directions: 36 from step 1 (3 * (4 + 2 * 4)), 12 from step 2, independent
    steps = [d.step for d in minimal.null_directions]
    assert (steps.count(1), steps.count(2)) == (36, 12)
    assert minimal.null_space.shape == (em.n, 48)
    assert np.linalg.matrix_rank(minimal.null_space) == 48


@pytest.mark.parametrize(
    ("measure", "reflector", "expected"),
    [("pose", None, (60, 12, 3)), ("position", REFLECTOR, (57, 12, 3))],
    ids=["pose-60", "position-57"],
)
def test_minimal_count_is_the_formula(clm, measure, reflector, expected):
    em = _em(clm, measure, reflector)
    minimal = pp.minimal_parameters(em)
    # 4r + 2p + 6 (pose) or + 3 (position), r = 12 revolute (U = 2), p = 3 prismatic
    assert formula_count(em) == expected
    assert minimal.n == expected[0]
    assert minimal.names == tuple(em.names[i] for i in minimal.indices)
    assert minimal.units == tuple(em.units[i] for i in minimal.indices)
    assert set(minimal.names).isdisjoint(r.name for r in minimal.removed)
    assert np.all(np.diff(minimal.indices) > 0), "kept parameters stay in full-vector order"


def test_expand_and_project_are_consistent(em, minimal, rng):
    x = rng.normal(0.0, 1e-3, minimal.n)
    full = minimal.expand(x, em.n)
    assert full.shape == (em.n,)
    np.testing.assert_array_equal(full[minimal.indices], x)
    assert not np.any(np.delete(full, minimal.indices))
    # a linear solve with an O(1)-conditioned basis: rounding level
    np.testing.assert_allclose(minimal.project(full), x, rtol=0, atol=1e-15)
    # adding any null direction does not change the minimal equivalent
    shifted = full + minimal.null_space @ rng.normal(0.0, 1e-3, minimal.null_space.shape[1])
    np.testing.assert_allclose(minimal.project(shifted), x, rtol=0, atol=1e-14)


def test_analytic_null_directions_are_exactly_null(em, minimal, workspace):
    J = pp.stacked_jacobian(em, workspace.q)
    N = minimal.null_space / np.linalg.norm(minimal.null_space, axis=0)
    # exact symmetries of the measurement map: J N is rounding (measured ~4e-15 |J|)
    assert np.abs(J @ N).max() <= 1e-10 * np.abs(J).max()
    # ... while no kept parameter is null on its own (each column clearly non-zero)
    Jm = J[:, minimal.indices]
    assert np.linalg.norm(Jm, axis=0).min() > 1e-6 * np.linalg.norm(Jm, axis=0).max()


def test_analytic_null_directions_are_not_trivially_null(em, minimal, workspace):
    """The same directions with the compensation in the carried placements dropped are NOT null:
    the previous test can fail (a direction that forgets to move its children is seen)."""
    J = pp.stacked_jacobian(em, workspace.q)
    worst = 0.0
    for d in minimal.null_directions:
        if d.step != 1:
            continue
        own = np.zeros(em.n)
        sl = em.block(d.joint).slice
        own[sl] = d.vector[sl]
        if np.allclose(own, d.vector):
            continue  # nothing carried (cannot happen here: every joint carries something)
        worst = max(worst, np.abs(J @ own).max() / np.linalg.norm(own))
    assert worst > 1e-3 * np.abs(J).max()


# --------------------------------------------------------------------------- rank study


def test_rank_study_pose(clm, workspace):
    em = _em(clm, "pose")
    study = pp.rank_study(em, workspace.q)
    assert (study.n_full, study.n_analytic, study.formula) == (108, 60, 60)
    assert (study.revolute, study.prismatic) == (12, 3)
    assert study.numeric_rank == 60
    sv = study.singular_values
    assert study.gap_decades == pytest.approx(np.log10(sv[59] / sv[60]), rel=1e-12)
    assert study.gap_decades >= MIN_GAP_DECADES  # measured 10.0
    assert sv[60] <= 1e-13 * sv[0]  # the 48 null ones are rounding (measured 3e-16 relative)
    assert study.null_space_angle <= MAX_NULL_ANGLE  # measured 1.6e-11 rad
    assert study.minimal_rank == 60
    # column-scaled minimal Jacobian: measured 1.7e5; rank 60 at RANK_RTOL already means < 1e9
    assert study.minimal_condition < 1e8


def test_rank_study_position_full_range(clm, workspace):
    em = _em(clm, "position", REFLECTOR)
    study = pp.rank_study(em, workspace.q)
    assert (study.n_full, study.n_analytic, study.formula) == (105, 57, 57)
    assert study.numeric_rank == 57
    assert study.gap_decades >= MIN_GAP_DECADES  # measured 7.97
    assert study.null_space_angle <= MAX_NULL_ANGLE  # measured 1.5e-9 rad
    assert study.minimal_rank == 57
    assert study.minimal_condition < 1 / RANK_RTOL  # measured 1.4e7


@pytest.fixture(scope="module")
def box50(clm) -> pp.WorkspaceSamples:
    """60 poses in a +-50 mm actuator box around home (same seed as the full-range workspace)."""
    return pp.sample_workspace(clm, 60, seed=7, half_range=0.05)


def _u_or_platform_rotation(name: str) -> bool:
    block, comp = name.split(".")
    return comp.startswith("w") and (block.endswith(("_r3", "_r4")) or block.startswith("platform"))


def test_rank_study_position_small_box_is_ill_conditioned_not_deficient(clm, box50):
    """Measured fact (seed 7, 60 poses, +-50 mm box, one point measured): the 3 weakest of the
    57 minimal directions sit right at the library threshold RANK_RTOL = 1e-9 (sigma/sigma_1 =
    1.1e-9, 7.7e-10, 6.2e-10 with the U cross tilted by u_tilt_deg; 4.9e-10..1.6e-10 with the
    earlier untilted U), so the numerical rank at RANK_RTOL drops below 57 (55 here, 54 before)
    with no real gap there. The analytic null singular values (58th on) stay at rounding
    (~2.5e-16), so the structural rank is still 57 (gap at 57: 6.4 decades): the data observe
    those 3 directions very weakly, they are not lost. They are ~90 % rotation components of the
    U joints and the platform anchors (limb*_r4.wy, limb*_r3.wz): errors that only show through
    small platform rotations, which one point sees at lever-arm scale. Over the full +-100 mm
    range the same three are ~30x stronger (2.2e-8..3.4e-8 relative), hence rank 57 there; pose
    measurement keeps rank 60 (gap 9.1 decades) even in the small box. Re-measure the quoted
    numbers if the default geometry changes.
    """
    em = _em(clm, "position", REFLECTOR)
    study = pp.rank_study(em, box50.q)
    sv = study.singular_values / study.singular_values[0]
    assert study.n_analytic == 57
    assert study.numeric_rank < 57  # at RANK_RTOL = 1e-9 (measured 55)
    assert study.null_space_angle == np.inf  # dimensions differ at that rank
    # the three weakest identifiable directions: within a decade of the threshold, far above
    # rounding
    assert np.all((sv[54:57] > 1e-11) & (sv[54:57] < 10 * RANK_RTOL))
    assert sv[57] <= 1e-14  # analytic nulls: rounding level (measured 2.5e-16)
    assert np.log10(sv[56] / sv[57]) >= 4.0  # structural rank 57 (measured 6.4 decades)
    # composition of the three weakest identifiable directions
    J = pp.stacked_jacobian(em, box50.q)
    Vt = np.linalg.svd(J)[2]
    weak = Vt[54:57]
    mask = np.array([_u_or_platform_rotation(n) for n in em.names])
    share = np.sum(weak[:, mask] ** 2) / np.sum(weak**2)
    assert share >= 0.8  # measured 0.90 (0.97 with the untilted U)
    # same samples, pose measurement: full rank with a clear gap
    pose = pp.rank_study(_em(clm, "pose"), box50.q)
    assert pose.numeric_rank == 60
    assert pose.gap_decades >= MIN_GAP_DECADES


# --------------------------------------------------------------------------- check_identifiable


@pytest.mark.parametrize("case", ["3-poses", "60-copies-of-one-pose"], ids=str)
def test_check_identifiable_rejects_poor_pose_sets(em, minimal, workspace, case):
    q = workspace.q[:3] if case == "3-poses" else np.repeat(workspace.q[:1], 60, axis=0)
    J = pp.stacked_jacobian(em, q)[:, minimal.indices]
    # 3 poses give at most 3 * kind.dim rows; one pose repeated has the rank of one pose
    expected_rank = em.kind.dim * (3 if case == "3-poses" else 1)
    name = r"(limb[123]_(p|r[1-4])|platform\w*)\.(v|w)?[xyz]"
    msg = (
        rf"identify only {expected_rank} of {minimal.n} parameter directions; "
        rf"unseen directions: [+-]\d\.\d\d {name}"
    )
    with pytest.raises(IdentifiabilityError, match=msg) as info:
        pp.check_identifiable(J, minimal.names)
    err = info.value
    assert (err.rank, err.required) == (expected_rank, minimal.n)
    assert len(err.directions) == minimal.n - expected_rank
    assert all(re.search(name, d) for d in err.directions)


def test_check_identifiable_accepts_the_workspace(em, minimal, workspace):
    J = pp.stacked_jacobian(em, workspace.q)[:, minimal.indices]
    assert pp.check_identifiable(J, minimal.names) is None


def test_check_identifiable_treats_rounding_level_columns_as_zero(em, minimal, workspace):
    """A passive revolute's rotation about its own axis is a pure zero offset: its column is
    rounding noise (~1e-15); column scaling must not promote it to an identifiable direction."""
    J = pp.stacked_jacobian(em, workspace.q)
    extra = em.index("limb1_r1.wy")
    assert np.linalg.norm(J[:, extra]) <= 1e-12 * np.linalg.norm(J, axis=0).max()
    cols = [*minimal.indices, extra]
    with pytest.raises(
        IdentifiabilityError, match=r"unseen directions: [+-]1\.00 limb1_r1\.wy"
    ) as info:
        pp.check_identifiable(J[:, cols], tuple(em.names[i] for i in cols))
    assert (info.value.rank, info.value.required) == (minimal.n, minimal.n + 1)


def test_check_identifiable_rejects_the_full_parameter_set(em, workspace):
    J = pp.stacked_jacobian(em, workspace.q)
    n_min = formula_count(em)[0]
    with pytest.raises(IdentifiabilityError, match=rf"only {n_min} of {em.n} ") as info:
        pp.check_identifiable(J, em.names)
    assert (info.value.rank, info.value.required) == (n_min, em.n)


# --------------------------------------------------------------------------- identification

#: Training residual at which Gauss-Newton stops [m, rad]: the forward kinematics closes the
#: loops to CLOSURE_TOL = 1e-12, so the predictions are only that exact. A step criterion alone
#: (|dx| < 1e-13) is not reachable: the step floor is that residual noise (~1e-13) divided by
#: the smallest singular value of the unscaled minimal Jacobian (measured 8.6e-5 pose, 2.1e-7
#: position at 40 poses), i.e. 1e-9..1e-6 on the weakest directions, which do not change any
#: prediction above 1e-12. (Measured: pose converges in 4 evaluations, position in 6.)
GN_RESIDUAL_TOL = 1e-12
GN_STEP_TOL = 1e-13
#: Held-out acceptance [m and rad]: three orders above GN_RESIDUAL_TOL for the FK of 20 new poses.
HELD_OUT_TOL = 1e-9
N_TRAIN = 40


def _true_params(em, rng):
    """Every placement perturbed: linear N(0, 1 mm), angular N(0, 1 mrad); point N(0, 1 mm)."""
    return rng.normal(0.0, 1e-3, em.n)


def _measurements(em, params, actuators, q_guess):
    true = em.apply(params)
    out = []
    for a, q in zip(actuators, q_guess, strict=True):
        m, _ = pp.simulate_measurement(em, params, a, clm=true, q_guess=q)
        out.append(pin.XYZQUATToSE3(m) if em.kind.name == "pose" else m)
    return out


def _residual_and_rows(em, fk, measured, J):
    """Residual r (measured vs predicted) and dr/dx."""
    if em.kind.name == "pose":
        E = fk.oMplatform.actInv(measured)
        # r = log6(E), E = oM_pred^-1 oM_meas; oM_pred -> oM_pred exp(J dx) gives
        # dr = -Jlog6(E) Ad(E^-1) J dx
        return pin.log6(E).vector, -pin.Jlog6(E) @ E.inverse().action @ J
    return measured - em.kind.predict(fk.oMplatform), -J


def _gauss_newton(em, minimal, actuators, measured, q_guess, max_iter=12):
    """Identify the minimal parameters from the nominal: (x, converged, residual history)."""
    x = np.zeros(minimal.n)
    qs = [q.copy() for q in q_guess]
    history = []
    for _ in range(max_iter):
        full = minimal.expand(x, em.n)
        cal = em.apply(full)
        res, rows = [], []
        for k, (a, m) in enumerate(zip(actuators, measured, strict=True)):
            fk = pp.solve_forward_kinematics(cal, a, qs[k])  # warm start: previous iterate
            qs[k] = fk.q
            J = pp.identification_jacobian(em, cal, fk.q, full)[:, minimal.indices]
            r, A = _residual_and_rows(em, fk, m, J)
            res.append(r)
            rows.append(A)
        r, A = np.concatenate(res), np.vstack(rows)
        history.append(np.abs(r).max())
        if history[-1] <= GN_RESIDUAL_TOL:
            return x, True, history
        step = np.linalg.lstsq(A, -r, rcond=None)[0]
        x = x + step
        if np.abs(step).max() < GN_STEP_TOL:
            return x, True, history
    return x, False, history


def _held_out_errors(em, true_params, minimal, x, samples):
    """Max (linear [m], angular [rad]) prediction error of the calibrated model on new poses."""
    true, cal = em.apply(true_params), em.apply(minimal.expand(x, em.n))
    lin = ang = 0.0
    for a, q in zip(samples.actuators, samples.q, strict=True):
        ft = pp.solve_forward_kinematics(true, a, q)
        fc = pp.solve_forward_kinematics(cal, a, q)
        if em.kind.name == "pose":
            e = pin.log6(fc.oMplatform.actInv(ft.oMplatform)).vector
            lin, ang = max(lin, np.abs(e[:3]).max()), max(ang, np.abs(e[3:]).max())
        else:
            lin = max(
                lin, np.abs(em.kind.predict(ft.oMplatform) - em.kind.predict(fc.oMplatform)).max()
            )
    return lin, ang


def _identify_and_check(em, true_params, train, held_out, minimal=None):
    minimal = pp.minimal_parameters(em) if minimal is None else minimal
    acts, qs = train.actuators[:N_TRAIN], train.q[:N_TRAIN]
    measured = _measurements(em, true_params, acts, qs)
    x, converged, history = _gauss_newton(em, minimal, acts, measured, qs)
    return minimal, x, converged, history, _held_out_errors(em, true_params, minimal, x, held_out)


def test_identification_with_minimal_parameters_is_complete(em, workspace, held_out):
    """Any perturbation of every placement is reproduced exactly by the 60 (57) minimal ones."""
    true_params = _true_params(em, np.random.default_rng(2021))
    nominal = pp.minimal_parameters(em)
    before = _held_out_errors(em, true_params, nominal, np.zeros(nominal.n), held_out)
    minimal, x, converged, history, (lin, ang) = _identify_and_check(
        em, true_params, workspace, held_out
    )
    assert before[0] > 1e-3  # the uncalibrated model is off by millimetres: a real test
    assert converged, f"Gauss-Newton residual history {history}"
    assert history[0] > 1e-4 and history[-1] <= GN_RESIDUAL_TOL
    assert lin <= HELD_OUT_TOL and ang <= HELD_OUT_TOL, (lin, ang)
    # the identified full vector is NOT the true one (removed entries are 0): only equivalent
    assert np.abs(minimal.expand(x, em.n) - true_params).max() > 1e-4


def test_identification_without_one_minimal_parameter_fails(clm, workspace, held_out):
    """Negative control: drop one identifiable parameter and the residual stays at its effect."""
    em = _em(clm, "pose")
    minimal = pp.minimal_parameters(em)
    keep = np.array([i for i in minimal.indices if em.names[i] != "limb1_p.wx"])
    assert len(keep) == 59
    reduced = dataclasses.replace(minimal, indices=keep, names=tuple(em.names[i] for i in keep))
    true_params = _true_params(em, np.random.default_rng(2021))
    _, _, converged, history, (lin, ang) = _identify_and_check(
        em, true_params, workspace, held_out, minimal=reduced
    )
    assert not converged
    # a 1 mrad rail tilt is largely but not fully absorbed by the other 59 (measured: training
    # residual 2.6e-5, held-out 4.5e-5 m / 4.6e-5 rad), thousands of times HELD_OUT_TOL
    assert history[-1] > 1e-6
    assert max(lin, ang) > 1e-6


# --------------------------------------------------------------------------- continuity

#: Tilt of every R2 axis away from R1 in the near-parallel variant [rad].
TILT = 1e-6


def _world_axis(clm, q, joint):
    clm_data = clm.model.createData()
    pin.forwardKinematics(clm.model, clm_data, q)
    jid = clm.model.getJointId(joint)
    return clm_data.oMi[jid].rotation @ clm.joint_axis(joint)


def _r1_r2_angles(clm, q):
    out = []
    for i in (1, 2, 3):
        a1, a2 = _world_axis(clm, q, f"limb{i}_r1"), _world_axis(clm, q, f"limb{i}_r2")
        out.append(np.arctan2(np.linalg.norm(np.cross(a1, a2)), abs(a1 @ a2)))
    return np.array(out)


@pytest.fixture(scope="module")
def tilted(clm) -> pp.ClosedLoopModel:
    """The shipped URDF with each limb{i}_r2 origin rotated by TILT about x: R2 no longer
    parallel to R1 (a DH model's parameters would jump here). The loader re-closes home."""
    xml = pp.locate_urdf().read_text()
    pattern = r'(<joint name="limb\d_r2" type="revolute">.*?<origin rpy=")0 0 0(")'
    new, n = re.subn(pattern, rf"\g<1>{TILT!r} 0 0\g<2>", xml, flags=re.S)
    assert n == 3
    return pp.load_model_from_string(new)


@pytest.fixture(scope="module")
def tilted_workspace(tilted) -> pp.WorkspaceSamples:
    return pp.sample_workspace(tilted, 60, seed=7, half_range=0.1)


@pytest.fixture(scope="module")
def tilted_held_out(tilted) -> pp.WorkspaceSamples:
    return pp.sample_workspace(tilted, 20, seed=2024, half_range=0.1)


def test_default_design_has_exactly_parallel_r1_r2(clm, workspace, tilted):
    # the default design: parallel to rounding at home and over the workspace
    for q in (clm.q_home, *workspace.q[:5]):
        assert _r1_r2_angles(clm, q).max() <= 1e-15
    # the variant: tilted by TILT (to rounding of the composed rotations)
    np.testing.assert_allclose(_r1_r2_angles(tilted, tilted.q_home), TILT, rtol=1e-9)
    # the tilt changes the home closure: the loader had to re-close it
    assert np.abs(pp.closure_residual(tilted, clm.q_home)).max() > 1e-8
    assert np.abs(pp.closure_residual(tilted, tilted.q_home)).max() <= 1e-12


def test_rank_study_near_parallel(clm, tilted, tilted_workspace):
    em = _em(tilted, "pose")
    study = pp.rank_study(em, tilted_workspace.q)
    minimal = pp.minimal_parameters(em)
    assert study.numeric_rank == 60 == minimal.n
    assert study.gap_decades >= MIN_GAP_DECADES  # measured 10.0, as for the parallel design
    assert study.null_space_angle <= MAX_NULL_ANGLE  # measured 1.5e-11 rad
    assert study.minimal_rank == 60
    # continuity: the same parameters are kept as for the exactly parallel design
    assert minimal.names == pp.minimal_parameters(_em(clm, "pose")).names


def test_identification_near_parallel(tilted, tilted_workspace, tilted_held_out):
    em = _em(tilted, "pose")
    true_params = _true_params(em, np.random.default_rng(7))
    _, _, converged, history, (lin, ang) = _identify_and_check(
        em, true_params, tilted_workspace, tilted_held_out
    )
    assert converged, f"Gauss-Newton residual history {history}"
    assert lin <= HELD_OUT_TOL and ang <= HELD_OUT_TOL, (lin, ang)


def test_identification_near_parallel_nominal_exactly_parallel_truth(
    tilted, tilted_workspace, tilted_held_out
):
    """Nominal near-parallel, true robot exactly parallel: the parameters cross the DH
    singularity, the POE model does not notice."""
    em = _em(tilted, "pose")
    true_params = _true_params(em, np.random.default_rng(8))
    for i in (1, 2, 3):
        sl = em.block(f"limb{i}_r2").slice
        # R_x(TILT) exp(-TILT x) = I: R2 rotation about y only, i.e. parallel to R1 again
        true_params[sl][3:] = [-TILT, 0.0, 0.0]
    true = em.apply(true_params)
    assert _r1_r2_angles(true, true.q_home).max() <= 1e-15
    _, _, converged, history, (lin, ang) = _identify_and_check(
        em, true_params, tilted_workspace, tilted_held_out
    )
    assert converged, f"Gauss-Newton residual history {history}"
    assert lin <= HELD_OUT_TOL and ang <= HELD_OUT_TOL, (lin, ang)


# --------------------------------------------------------------------------- generality


def _joint(name, kind, parent, child, xyz, rpy, axis, limit):
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
        f'<limit lower="{-limit}" upper="{limit}" effort="1" velocity="1"/></joint>'
        f'<transmission name="{name}_transmission"><joint name="{name}"/></transmission>'
    )


#: A 3-PRRU-like limb alone, as a serial P-R-R-R-R chain ending in a `platform` link; every
#: joint has a transmission, so there are no passive joints and no closures.
SERIAL_URDF = (
    '<robot name="prrrr">'
    + "".join(
        f'<link name="{n}"/>'
        for n in ("base", "carriage", "link1", "link2", "cross", "link4", "end", "platform")
    )
    + _joint(
        "p", "prismatic", "base", "carriage", "0 0.3 0", "0 0 1.5707963267948966", "0 0 1", 0.1
    )
    + _joint("r1", "revolute", "carriage", "link1", "0 0 0", "0 0 0", "0 1 0", 3)
    + _joint("r2", "revolute", "link1", "link2", "0.125 0 0.2165", "0 0 0", "0 1 0", 3)
    + _joint("r3", "revolute", "link2", "cross", "-0.1768 0 0.1768", "0 0 0", "1 0 0", 3)
    + _joint("r4", "revolute", "cross", "link4", "0 0 0", "0 0 0", "0 0 1", 3)
    + '<joint name="end_joint" type="fixed"><parent link="link4"/><child link="end"/>'
    '<origin xyz="0 0 0" rpy="0 0 0"/></joint>'
    + '<joint name="platform_joint" type="fixed"><parent link="end"/><child link="platform"/>'
    '<origin xyz="-0.248 0 0" rpy="0 0 -1.5707963267948966"/></joint>' + "</robot>"
)


def test_minimal_parameters_of_a_serial_chain():
    serial = pp.load_model_from_string(SERIAL_URDF)
    assert serial.passive_joints == () and serial.closures == ()
    em = _em(serial, "pose")
    minimal = pp.minimal_parameters(em)
    assert em.n == 5 * 6 + 6
    # 4R + 2P + 6 = 4 * 4 + 2 * 1 + 6 = 24 for a serial chain with a 6-D end frame
    assert formula_count(em) == (24, 4, 1)
    assert minimal.n == 24
    assert {r.step for r in minimal.removed} == {1}  # no passive joints: no step 2
    # any configuration is assembled (no loops): 30 random ones over the joint ranges
    rng = np.random.default_rng(3)
    q = rng.uniform(-1.0, 1.0, (30, serial.nq))
    q[:, 0] *= 0.1  # prismatic within +-0.1 m
    study = pp.rank_study(em, q, minimal)
    assert study.numeric_rank == 24
    assert study.gap_decades >= MIN_GAP_DECADES  # measured 13.9
    assert study.null_space_angle <= MAX_NULL_ANGLE  # measured 5e-15 rad
    # three such limbs, minus the 12 passive joints of the 3-PRRU: 3 * 24 - 12 = 60
    assert 3 * minimal.n - 12 == pp.minimal_parameters(_em(pp.load_model(), "pose")).n


def test_serial_chain_jacobian_is_the_frame_regressor():
    """No closures: the identification Jacobian is Pinocchio's kinematic regressor of the measured
    frame plus the identity on its own block."""
    serial = pp.load_model_from_string(SERIAL_URDF)
    em = _em(serial, "pose")
    q = np.array([0.05, 0.3, -0.7, 0.4, 1.1])
    J = pp.identification_jacobian(em, serial, q)
    model, data = serial.model, serial.model.createData()
    pin.framesForwardKinematics(model, data, q)
    R = pin.computeFrameKinematicRegressor(model, data, serial.measured_frame_id, pin.LOCAL)
    np.testing.assert_allclose(J[:, :30], R, rtol=0, atol=1e-14)  # same computation
    np.testing.assert_array_equal(J[:, 30:], np.eye(6))


def test_serial_chain_twist_jacobian_is_the_frame_regressor():
    """The same for the local-twist Jacobian of the measured frame (any measurement kind)."""
    serial = pp.load_model_from_string(SERIAL_URDF)
    q = np.array([0.05, 0.3, -0.7, 0.4, 1.1])
    model, data = serial.model, serial.model.createData()
    pin.framesForwardKinematics(model, data, q)
    R = pin.computeFrameKinematicRegressor(model, data, serial.measured_frame_id, pin.LOCAL)
    for measure, reflector in MEASURES:
        em = _em(serial, measure, reflector)
        J = twist_jacobian(em, serial, q)
        assert J.shape == (6, em.n)
        np.testing.assert_allclose(J[:, :30], R, rtol=0, atol=1e-14)  # same computation
        # the measured frame's own block: the twist components it holds
        np.testing.assert_array_equal(J[:, 30:], np.eye(6)[:, list(em.measured_block.components)])


# --------------------------------------------------------------------------------------------
# A serial arm from example-robot-data: the same code gives the serial result 4R + 2P + 6
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ur5():
    path = pp.locate_example_robot("ur_description/urdf/ur5_joint_limited_robot.urdf")
    return pp.load_model(path, measured_frame="tool0")


def test_serial_ur5_has_4r_plus_6_identifiable_parameters(ur5):
    em = pp.build_error_model(ur5)
    minimal = pp.minimal_parameters(em)
    rng = np.random.default_rng(5)
    lim = ur5.actuator_limits
    qs = rng.uniform(np.maximum(lim[:, 0], -3.0), np.minimum(lim[:, 1], 3.0), (40, ur5.nq))
    study = pp.rank_study(em, qs, minimal)
    assert (ur5.passive_joints, ur5.closures) == ((), ())
    assert minimal.n == 4 * 6 + 6 == study.formula
    assert study.numeric_rank == 30
    # no closure solve between parameters and the tool frame: null singular values at rounding
    assert study.gap_decades >= 10
    assert study.null_space_angle <= 1e-9


def test_rank_study_names_the_directions_too_few_poses_cannot_see(clm, workspace):
    """5 poses give 30 rows for 60 minimal parameters: at least 30 combinations stay unseen."""
    em = pp.build_error_model(clm)
    study = pp.rank_study(em, workspace.q[:5])
    assert study.numeric_rank <= 30 and study.minimal_rank <= 30
    assert len(study.lost_directions) == 60 - study.minimal_rank
    # each is written as its dominant minimal parameters, e.g. "+0.71 limb1_r1.vx -0.70 ..."
    assert all(re.match(r"[+-]\d\.\d\d \w+\.\w+", d) for d in study.lost_directions)
    full = pp.rank_study(em, workspace.q)
    assert full.lost_directions == ()


# --------------------------------------------------------------------------------------------
# When the derivation and the numbers disagree, say why (never blame the poses by default)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def prs(tmp_path_factory) -> pp.ClosedLoopModel:
    """A 3-PRS written as the shipped xacro with link 2 of length 0: R2, R3 and R4 then meet at
    one point, a passive spherical joint made of three revolutes (THEORY.md: 42, not 60)."""
    params = yaml.safe_load(pp.locate_urdf("prru_params.yaml").read_text())
    params["link2_length"] = 0.0
    path = tmp_path_factory.mktemp("prs") / "prs.yaml"
    path.write_text(yaml.safe_dump(params))
    return pp.load_model(pp.locate_urdf("prru.urdf.xacro"), xacro_args={"params": str(path)})


def test_spherical_cluster_is_derived(prs):
    """Step 3: R2, R3 and R4 of each limb meet at one point, a passive spherical cluster; the
    derivation now finds its 18 directions (THEORY.md: 42, not 60)."""
    em = pp.build_error_model(prs)
    study = pp.rank_study(em, pp.sample_workspace(prs, 60, seed=0).q)
    # measured: analytic 42 = numeric 42, a gap of 10.6 decades
    assert (study.n_analytic, study.numeric_rank, study.formula) == (42, 42, 60) and study.agree
    assert study.gap_decades > 8 and study.minimal_rank == 42
    assert study.null_space_angle <= MAX_NULL_ANGLE
    minimal = pp.minimal_parameters(em)
    step3 = [d for d in minimal.null_directions if d.step == STEP_CLUSTER]
    # 4 placements x 3 rotations about the centre, less the 3 + 3 of steps 1 and 2, per limb
    assert len(step3) == 18
    for i in (1, 2, 3):
        name = f"spherical cluster limb{i}_r2+limb{i}_r3+limb{i}_r4"
        assert sum(name in d.component for d in step3) == 6
    assert explain_disagreement(em, study, pp.sample_workspace(prs, 120, seed=1).q) is None


def test_a_near_spherical_cluster_is_no_cluster(tmp_path):
    """Axes that miss a common point by 1 mm are no cluster: their errors are identifiable (weakly)
    and the derivation keeps them, as the numerical rank does."""
    params = yaml.safe_load(pp.locate_urdf("prru_params.yaml").read_text())
    params["link2_length"] = 1e-3
    path = tmp_path / "near.yaml"
    path.write_text(yaml.safe_dump(params))
    near = pp.load_model(pp.locate_urdf("prru.urdf.xacro"), xacro_args={"params": str(path)})
    em = pp.build_error_model(near)
    study = pp.rank_study(em, pp.sample_workspace(near, 60, seed=0).q)
    minimal = pp.minimal_parameters(em)
    assert not [d for d in minimal.null_directions if d.step == STEP_CLUSTER]
    # measured: both 60; the weakest identifiable direction at 7.6e-8 relative (76 x RANK_RTOL),
    # then a gap of 8.2 decades
    assert (study.n_analytic, study.numeric_rank) == (60, 60) and study.agree
    assert study.singular_values[59] / study.singular_values[0] > 10 * RANK_RTOL


def test_few_poses_disagreement_is_the_poses(clm):
    em = pp.build_error_model(clm)
    study = pp.rank_study(em, pp.sample_workspace(clm, 6, seed=0).q)
    assert not study.agree  # 6 poses, 36 rows: at most 36 of 60
    why = explain_disagreement(em, study, pp.sample_workspace(clm, 60, seed=1).q)
    assert why is not None and why.cause is Cause.POSES and why.richer_rank == 60
    assert "the poses are the limit, not the mechanism" in why.message()


def test_agreement_needs_no_explanation(clm, workspace):
    em = pp.build_error_model(clm)
    study = pp.rank_study(em, workspace.q)
    assert study.agree and explain_disagreement(em, study, workspace.q) is None


# --------------------------------------------------------------------------------------------
# Step 3 on the mechanism library: the analytic count is the numerical rank, the directions are
# exactly null, and a mechanism the derivation does not cover is reported, never hidden
# --------------------------------------------------------------------------------------------
#: (formula 4r + 2p + 6, identifiable) with pose measurement, measured by rank_study on 40 poses
#: (THEORY.md and issue 9 for 3-PRS 42, 6-UPS 66, 3-RUU 48, 3-PRRU 60, UR5 30).
POSE_COUNTS = {
    "3-PRRU": (60, 60),
    "3-PRS": (60, 42),
    "3-PRS-ball": (36, 36),
    "6-UPS": (138, 66),
    "6-UPS-ball": (78, 51),
    "3-RUU": (66, 48),
    "Delta": (90, 21),
    "3-RRR": (42, 24),
    "5-bar": (26, 16),
    "5-bar-hinge": (22, 16),
    "UR5": (30, 30),
    "UR10": (30, 30),
    "Panda": (34, 34),
}
#: Largest |J n| / max|J| of a unit analytic direction n at poses the derivation never saw:
#: rounding of the closure solve and of the derivation's products (measured <= 2.8e-13, Delta).
MAX_NULL_RESIDUAL = 1e-12
LIBRARY = [n for n in mechanism_names() if n in POSE_COUNTS]


@pytest.fixture(scope="module")
def library_models(library) -> dict[str, pp.ClosedLoopModel]:
    return {name: library[name] for name in LIBRARY}


def _poses(clm: pp.ClosedLoopModel, n: int, seed: int) -> np.ndarray:
    """(n, nq) assembled poses: the workspace sampler for closed loops, joint draws for arms."""
    if clm.closures:
        return pp.sample_workspace(clm, n, seed=seed).q
    lim = clm.actuator_limits
    return np.random.default_rng(seed).uniform(
        np.maximum(lim[:, 0], -3.0), np.minimum(lim[:, 1], 3.0), (n, clm.nq)
    )


def test_the_library_is_covered():
    # every shipped mechanism has its expected counts here (a new one must be added, measured)
    assert set(mechanism_names()) == set(POSE_COUNTS)


@pytest.mark.parametrize("name", LIBRARY, ids=LIBRARY)
def test_analytic_count_is_the_numerical_rank(library_models, library_ems, name):
    clm, em = library_models[name], library_ems[name]
    study = pp.rank_study(em, _poses(clm, 40, seed=7))
    assert (study.formula, study.numeric_rank) == POSE_COUNTS[name]
    assert study.n_analytic == study.numeric_rank and study.agree
    assert study.gap_decades >= MIN_GAP_DECADES  # measured >= 9.6 (3-PRS-ball)
    assert study.null_space_angle <= MAX_NULL_ANGLE
    assert study.minimal_rank == study.n_analytic  # the minimal model is identifiable


@pytest.mark.parametrize("name", LIBRARY, ids=LIBRARY)
def test_analytic_directions_are_exactly_null_everywhere(library_models, library_ems, name):
    """At 40 poses of another seed than the derivation's: every analytic direction, each step."""
    clm, em = library_models[name], library_ems[name]
    J = pp.stacked_jacobian(em, _poses(clm, 40, seed=11))
    minimal = pp.minimal_parameters(em)
    N = minimal.null_space / np.linalg.norm(minimal.null_space, axis=0)
    assert np.abs(J @ N).max() <= MAX_NULL_RESIDUAL * np.abs(J).max()
    assert N.shape[1] == em.n - minimal.n == np.linalg.matrix_rank(N)


#: Gepetto's spatial five-bars (``zoo.THIRDPARTY``): a ball loop, and the ball as three revolutes
#: closed by a 6-D loop. Both hold their out-of-plane joint ``freeortho`` at zero at every pose.
SPATIAL_FIVEBARS = [f"thirdparty:gepetto/5bar_linkage_{v}" for v in ("iso3d", "iso6d")]


@pytest.mark.parametrize("name", SPATIAL_FIVEBARS, ids=["ball-loop", "three-revolutes"])
def test_a_joint_held_by_the_loops_is_swept_only_where_it_is(name):
    """At zero, the errors before and after ``freeortho`` coincide, and a sweep across it decided
    at generic values only does not hold (before: two such directions on the ball loop, seen by
    the Jacobian, analytic 22 against a rank of 24, the FD count of tests/test_thirdparty.py).
    The joint held at one value passes every twist across it instead; every analytic direction
    is null at 40 poses of another seed, and the count is the rank."""
    from prru_pin.zoo import load_thirdparty

    clm = load_thirdparty(name)
    em = pp.build_error_model(clm)
    minimal = pp.minimal_parameters(em)
    Q = _poses(clm, 40, seed=11)
    J = pp.stacked_jacobian(em, Q)
    N = minimal.null_space / np.linalg.norm(minimal.null_space, axis=0)
    assert np.abs(J @ N).max() <= MAX_NULL_RESIDUAL * np.abs(J).max()
    assert pp.rank_study(em, Q, minimal).numeric_rank == minimal.n == 24
    assert np.abs(Q[:, clm.model.idx_qs[clm.model.getJointId("freeortho")]]).max() < 1e-12


def test_step3_directions_are_not_trivially_null(library_models):
    """The test above can fail: a rotation about the S centre of a 6-UPS leg is absorbed, the same
    rotation about a point 1 cm away is seen by the poses."""
    clm = library_models["6-UPS"]
    em = pp.build_error_model(clm)
    J = pp.stacked_jacobian(em, _poses(clm, 20, seed=11))
    minimal = pp.minimal_parameters(em)
    tried = 0
    for d in minimal.null_directions:
        if d.step != STEP_CLUSTER or "cluster leg2_s_1+leg2_s_2+leg2_s_3" not in d.component:
            continue
        assert (
            np.abs(J @ d.vector).max()
            <= MAX_NULL_RESIDUAL * np.abs(J).max() * np.abs(d.vector).max()
        )
        for j in ("leg2_s_2", "leg2_s_3"):
            sl = em.block(j).slice
            if not np.any(d.vector[sl]) or np.any(np.delete(d.vector, range(sl.start, sl.stop))):
                continue  # not a direction on this placement alone
            moved = d.vector.copy()  # rotation w about a point c: linear part c x w more
            moved[sl][:3] += np.cross([0.01, 0.007, 0.004], d.vector[sl][3:])
            assert np.abs(J @ moved).max() > 1e-4 * np.abs(J).max() * np.abs(moved).max()
            tried += 1
    assert tried >= 2


def test_the_clusters_of_a_u_p_s_leg(library_ems):
    """Per leg: the S (6 directions beyond steps 1 and 2), the U acting as a spherical joint
    about its centre because the S absorbs its missing spin (4), and the sweep across the P: the
    translations perpendicular to the leg (2). 138 - 6 x 12 = 66."""
    em = library_ems["6-UPS"]
    step3 = [d.component for d in pp.minimal_parameters(em).null_directions if d.step == 3]
    for i in range(1, 7):
        counts = (
            sum(f"spherical cluster leg{i}_s_1+leg{i}_s_2+leg{i}_s_3" in c for c in step3),
            sum(f"spherical cluster leg{i}_u_1+leg{i}_u_2" in c for c in step3),
            sum(f"sweep across leg{i}_p " in c for c in step3),
        )
        assert counts == (6, 4, 2), (i, counts)


#: Position measurement of a reflector point: (formula 4r + 2p + 3, identifiable), measured.
POSITION_COUNTS = {"3-PRS": (57, 39), "6-UPS": (135, 63), "Delta": (87, 18), "3-RRR": (39, 21)}


@pytest.mark.parametrize("name", list(POSITION_COUNTS), ids=list(POSITION_COUNTS))
def test_position_measurement_counts(library_models, name):
    clm = library_models[name]
    em = pp.build_error_model(clm, "position", reflector=REFLECTOR)
    study = pp.rank_study(em, _poses(clm, 40, seed=7))
    assert (study.formula, study.numeric_rank) == POSITION_COUNTS[name]
    assert study.n_analytic == study.numeric_rank


def test_an_uncovered_symmetry_is_reported_not_hidden(library_models):
    """The 3-RUU measured at one point: its platform never turns, and one global direction more
    goes unseen than the derivation explains (analytic 45, numeric 44). The study says so, and a
    richer pose set does not restore the rank: the architecture, not the poses."""
    clm = library_models["3-RUU"]
    em = pp.build_error_model(clm, "position", reflector=REFLECTOR)
    study = pp.rank_study(em, _poses(clm, 40, seed=7))
    assert (study.n_analytic, study.numeric_rank) == (45, 44) and not study.agree
    why = explain_disagreement(em, study, _poses(clm, 120, seed=8))
    assert why is not None and why.cause is Cause.ARCHITECTURE
    assert (why.richer_rank, len(why.lost_directions)) == (44, 1)


# ---------------------------------------------------------------- scratch mechanisms (URDF text)
def _vec(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def _scratch_urdf(legs, platform_center, extra="") -> str:
    """A parallel mechanism from legs of (type, origin in base, axis in base, actuated) joints,
    every joint frame parallel to base at home (joints 0): leg 0 carries the platform, the
    others are closed on it by 6-D closures at their last joint's origin."""
    parts, closures = ['<robot name="scratch"><link name="base"/><link name="platform"/>'], []
    center = np.asarray(platform_center, dtype=float)
    for i, leg in enumerate(legs):
        parent, prev = "base", np.zeros(3)
        for j, (kind, origin, axis, actuated) in enumerate(leg):
            name, child, origin = f"leg{i}_j{j}", f"leg{i}_l{j}", np.asarray(origin, dtype=float)
            limit = 0.1 if kind == "prismatic" else 3.0
            parts.append(
                f'<link name="{child}"/><joint name="{name}" type="{kind}">'
                f'<parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{_vec(origin - prev)}" rpy="0 0 0"/><axis xyz="{_vec(axis)}"/>'
                f'<limit lower="{-limit}" upper="{limit}" effort="1" velocity="1"/></joint>'
            )
            if actuated:
                parts.append(f'<transmission name="{name}_t"><joint name="{name}"/></transmission>')
            parent, prev = child, origin
        if i == 0:
            parts.append(
                f'<joint name="platform_joint" type="fixed"><parent link="{parent}"/>'
                f'<child link="platform"/><origin xyz="{_vec(center - prev)}" rpy="0 0 0"/></joint>'
            )
            continue
        parts.append(
            f'<link name="leg{i}_end"/><joint name="leg{i}_end_joint" type="fixed"><parent '
            f'link="{parent}"/><child link="leg{i}_end"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>'
            f'<link name="anchor{i}"/><joint name="anchor{i}_joint" type="fixed"><parent '
            f'link="platform"/><child link="anchor{i}"/><origin xyz="{_vec(prev - center)}" '
            'rpy="0 0 0"/></joint>'
        )
        closures.append(
            f'<loop_closure name="leg{i}" type="6d" frame_a="leg{i}_end" frame_b="anchor{i}"/>'
        )
    return "".join(parts + closures) + f'<measured_frame link="platform"/>{extra}</robot>'


def _upu_urdf() -> str:
    """Tsai's translational 3-UPU: per leg a U at the base (tangent, then n), an actuated P along
    the leg, a U at the platform (n, then tangent)."""
    legs = []
    for k in range(3):
        a = np.radians(90 + 120 * k)
        radial, tangent = np.array([np.cos(a), np.sin(a), 0]), np.array([-np.sin(a), np.cos(a), 0])
        b, p = 0.3 * radial, 0.12 * radial + np.array([0, 0, 0.4])
        d = (p - b) / np.linalg.norm(p - b)
        n = np.cross(d, tangent) / np.linalg.norm(np.cross(d, tangent))
        legs.append(
            [
                ("revolute", b, tangent, False),
                ("revolute", b, n, False),
                ("prismatic", (b + p) / 2, d, True),
                ("revolute", p, n, False),
                ("revolute", p, tangent, False),
            ]
        )
    return _scratch_urdf(legs, [0, 0, 0.4])


def test_uncovered_mechanism_disagreement_is_the_architecture():
    """Tsai's 3-UPU is not covered: the derivation explains 36, the poses see 30, and 3 times
    more poses still 30. Every analytic direction stays exactly null (the count is too high, never
    too low): the machinery says the architecture, loudly, and names the lost directions."""
    upu = pp.load_model_from_string(_upu_urdf())
    em = pp.build_error_model(upu)
    study = pp.rank_study(em, pp.sample_workspace(upu, 60, seed=0).q)
    assert (study.formula, study.n_analytic, study.numeric_rank) == (60, 36, 30)
    assert not study.agree and study.minimal_condition == np.inf
    why = explain_disagreement(em, study, pp.sample_workspace(upu, 180, seed=1).q)
    assert why is not None and why.cause is Cause.ARCHITECTURE
    assert (why.richer_rank, why.richer_poses, len(why.lost_directions)) == (30, 180, 6)
    assert "the derivation over-counts this mechanism" in why.message()
    J = pp.stacked_jacobian(em, pp.sample_workspace(upu, 20, seed=2).q)
    N = pp.minimal_parameters(em).null_space
    assert np.abs(J @ (N / np.linalg.norm(N, axis=0))).max() <= MAX_NULL_RESIDUAL * np.abs(J).max()


def _fourbar_urdf() -> str:
    """A planar four-bar: an actuated crank at A, then three passive revolutes (B, C, D, all
    about z) whose last link closes on the base at D; the measured frame on the rocker."""
    A, B, D = np.zeros(3), 0.1 * np.array([np.cos(1.0), np.sin(1.0), 0]), np.array([0.3, 0, 0])
    dist = np.linalg.norm(D - B)
    along = (0.3**2 - 0.2**2 + dist**2) / (2 * dist)  # |BC| = 0.3, |CD| = 0.2
    u = (D - B) / dist
    C = B + along * u + np.sqrt(0.3**2 - along**2) * np.array([-u[1], u[0], 0])
    leg = [
        ("revolute", A, [0, 0, 1], True),
        ("revolute", B, [0, 0, 1], False),
        ("revolute", C, [0, 0, 1], False),
        ("revolute", D, [0, 0, 1], False),
    ]
    xml = _scratch_urdf([leg], D + np.array([-0.05, 0.1, 0]), '<ik_task components="rz"/>')
    ground = (
        '<link name="ground"/><joint name="ground_joint" type="fixed"><parent link="base"/>'
        f'<child link="ground"/><origin xyz="{_vec(D)}" rpy="0 0 0"/></joint>'
        '<link name="leg0_end"/><joint name="leg0_end_joint" type="fixed"><parent link="leg0_l3"/>'
        '<child link="leg0_end"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>'
        '<loop_closure name="ground" type="6d" frame_a="leg0_end" frame_b="ground"/>'
    )
    return xml.replace("</robot>", ground + "</robot>")


def test_planar_cluster_of_a_four_bar():
    """Three consecutive passive parallel revolutes generate the planar group: its in-plane
    errors at their placements and after them are absorbed (the closure is redundant: the error
    model keeps the in-plane components)."""
    fourbar = pp.load_model_from_string(_fourbar_urdf())
    em = pp.build_error_model(fourbar)
    study = pp.rank_study(em, pp.sample_workspace(fourbar, 30, seed=0).q)
    assert (study.n_analytic, study.numeric_rank) == (6, 6) and study.agree  # measured
    assert study.gap_decades >= MIN_GAP_DECADES
    labels = [d.component for d in pp.minimal_parameters(em).null_directions]
    assert any("planar cluster leg0_j1+leg0_j2+leg0_j3" in c for c in labels)


# ---------------------------------------------------------------- the per-joint table
def test_table_says_which_step_removed_each_parameter(library_ems):
    em = library_ems["6-UPS"]
    minimal = pp.minimal_parameters(em)
    table = identifiability_table(em, minimal)
    assert [r.block for r in table.rows] == [b.name for b in em.blocks]
    for row, b in zip(table.rows, em.blocks, strict=True):
        # every component once: kept or removed, and the kept ones are the minimal set's
        assert sorted(row.kept + tuple(r.label for r in row.removed)) == sorted(b.labels)
        assert [f"{b.name}.{k}" for k in row.kept] == [
            n for n in minimal.names if n.split(".")[0] == b.name
        ]
    assert table.counts() == {STEP_COMMUTING: 84, STEP_OFFSET: 30, STEP_CLUSTER: 72, STEP_DEVICE: 0}
    assert sum(table.counts().values()) == em.n - minimal.n
    # a cluster's removals name it
    s = next(r for r in table.rows if r.block == "leg3_s_2")
    assert {r.by for r in s.removed_by(STEP_CLUSTER)} <= {
        "leg3_s_1+leg3_s_2+leg3_s_3",
        "leg3_u_1+leg3_u_2",
        "leg3_p",
    }
    cells = table.columns()
    assert len(cells) == len(table.rows) and {len(c) for c in cells} == {len(table.HEADER)}
    data = json.loads(table.to_json())
    assert data == table.to_dict() and data[0]["block"] == em.blocks[0].name


def test_table_with_the_device_frame(library_ems):
    """The calibration hands the base frame to the device: step 4 of the table."""
    from prru_pin.calibration.identify import calibration_parameters

    em = library_ems["3-PRS"]
    cp = calibration_parameters(em)
    table = identifiability_table(em, cp.minimal, cp.removed_base)
    assert table.counts()[STEP_DEVICE] == 6
    kept = [f"{r.block}.{k}" for r in table.rows for k in r.kept]
    assert kept == [em.names[i] for i in cp.indices]


def test_base_frame_of_a_planar_mechanism(library_ems):
    """A redundant (planar) closure system: the in-plane base-frame changes, and the shift along
    the normal taken by the measured frame; the tilts out of the plane stay the device's."""
    em = library_ems["3-RRR"]
    base = base_frame_directions(em)
    assert [d.component for d in base[:3]] == ["base-frame vx", "base-frame vy", "base-frame wz"]
    assert len(base) == 4 and "base-frame vz" in base[3].component
    assert {d.step for d in base} == {STEP_DEVICE}


# ---------------------------------------------------------------- steps 1 and 2 alone
TWO_STEP = ("3-PRRU", "3-PRS", "6-UPS", "3-RUU", "UR5")


@pytest.mark.parametrize("name", TWO_STEP, ids=TWO_STEP)
def test_two_steps_give_the_formula(library_ems, name):
    """Steps 1 and 2 hold for any geometry: 4r + 2p + 6 for these non-overconstrained robots."""
    em = library_ems[name]
    two = pp.minimal_parameters(em, steps=(STEP_COMMUTING, STEP_OFFSET))
    assert two.n == formula_count(em)[0] == POSE_COUNTS[name][0]
    assert {d.step for d in two.null_directions} <= {STEP_COMMUTING, STEP_OFFSET}
    # the full derivation removes those and more (or the same)
    full = pp.minimal_parameters(em)
    assert set(full.names) <= set(two.names) and full.n == POSE_COUNTS[name][1]


def test_two_step_set_of_a_prs_disagrees_with_the_data(library_models, library_ems):
    """Without step 3 the derivation over-counts the 3-PRS, and the study says it is the
    architecture: the machinery that keeps uncovered mechanisms loud, on a shipped one."""
    clm, em = library_models["3-PRS"], library_ems["3-PRS"]
    two = pp.minimal_parameters(em, steps=(STEP_COMMUTING, STEP_OFFSET))
    study = pp.rank_study(em, _poses(clm, 40, seed=7), two)
    assert (study.n_analytic, study.numeric_rank, study.minimal_rank) == (60, 42, 42)
    why = explain_disagreement(em, study, _poses(clm, 120, seed=8), two)
    assert why is not None and why.cause is Cause.ARCHITECTURE
    assert (why.richer_rank, len(why.lost_directions)) == (42, 18)


@pytest.mark.parametrize("steps", [(), (1, 5), (0,)], ids=["empty", "five", "zero"])
def test_unknown_steps_are_refused(library_ems, steps):
    with pytest.raises(pp.InvalidValueError, match=r"steps = .* expected a non-empty subset"):
        pp.minimal_parameters(library_ems["3-PRS"], steps=steps)


def test_an_analytic_under_count_is_named_a_defect(library_models, library_ems):
    """An analytic null space holding a direction the data identify (here: the measured frame's
    vx added to the 5-bar's) is an under-count: the message says the analytic count is the lower
    one and names the direction, as a combination of full parameters."""
    from prru_pin.identifiability import MinimalParameters

    clm, em = library_models["5-bar"], library_ems["5-bar"]
    true = pp.minimal_parameters(em)
    extra = np.zeros(em.n)
    extra[em.index("platform.vx")] = 1.0
    keep = [i for i in true.indices if i != em.index("platform.vx")]
    wrong = MinimalParameters(
        indices=np.array(keep),
        names=tuple(em.names[i] for i in keep),
        units=tuple(em.units[i] for i in keep),
        removed=true.removed,
        null_space=np.column_stack([true.null_space, extra]),
        null_directions=true.null_directions,
    )
    Q = pp.sample_workspace(clm, 20, seed=3).q
    study = pp.rank_study(em, Q, wrong)
    assert study.n_analytic == study.numeric_rank - 1
    why = explain_disagreement(em, study, pp.sample_workspace(clm, 40, seed=4).q, wrong)
    assert why is not None and why.cause is Cause.UNDER_COUNT
    assert "the analytic count is the lower one" in why.message()
    assert "platform.vx" in why.message()


# --------------------------------------------------------------------------------------------
# The typed report: what `prru-pin identifiability --json` prints, built by the library
# --------------------------------------------------------------------------------------------
#: (robot, further command-line arguments, report arguments, agree) per case: a parallel robot and
#: a serial arm that agree, and a disagreement (the 3-RUU measured at one point: 45 analytic, 44
#: numeric, test_cli.py) so that the explanation is compared too.
REPORT_CASES = {
    "3-PRRU": ("3-PRRU", (), {}, True),
    "UR5": ("UR5", (), {}, True),
    "3-RUU-position": (
        "3-RUU",
        ("--measure", "position", "--reflector", *map(str, REFLECTOR)),
        {"measure": "position", "reflector": REFLECTOR},
        False,
    ),
}
#: The rank study's poses and seed of those cases (the report's poses=30, seed=2).
POSES_SEED = ("--poses", "30", "--seed", "2")
#: The keys of schema version 1 of IdentifiabilityReport.to_dict, in order.
SCHEMA_V1_KEYS = (
    "urdf",
    "measure",
    "poses",
    "parameters_full",
    "error_model_admissible",
    "error_model_coupled",
    "identifiable_formula",
    "identifiable_analytic",
    "identifiable_numeric",
    "singular_value_gap_decades",
    "null_space_angle_rad",
    "minimal_rank",
    "lost_directions",
    "minimal_condition_number",
    "minimal_condition_scaling",
    "measured_block_size",
    "revolute",
    "prismatic",
    "singular_values",
    "blocks",
    "removed_by_step",
    "minimal_parameters",
    "agree",
    "disagreement",
)


@pytest.mark.parametrize(
    ("robot", "argv", "kwargs", "agree"), list(REPORT_CASES.values()), ids=list(REPORT_CASES)
)
def test_report_matches_cli_payload(capsys, robot, argv, kwargs, agree):
    """The report's JSON is, byte for byte, what the command line prints for the same robot,
    poses and seed (the CLI's payload), and its exit status follows the report's verdict."""
    from prru_pin._json import to_json
    from prru_pin.cli import main

    code = main(["identifiability", "--robot", robot, *argv, *POSES_SEED, "--json"])
    printed = capsys.readouterr().out
    rep = pp.identifiability.report(load_mechanism(robot), poses=30, seed=2, **kwargs)
    assert to_json(rep.to_dict()) + "\n" == printed
    assert rep.agree is agree
    assert code == (0 if agree else 3)  # 3: the CLI's exit status of a disagreement


def test_report_is_typed_and_versioned(clm):
    rep = pp.identifiability.report(clm, poses=20, seed=1)
    assert rep.schema_version == pp.identifiability.SCHEMA_VERSION == 1
    assert tuple(rep.to_dict()) == SCHEMA_V1_KEYS
    # the readings of the text output are typed attributes (60 = 4r + 2p + 6 on the 3-PRRU)
    assert (rep.study.formula, rep.study.n_analytic, rep.study.numeric_rank) == (60, 60, 60)
    assert rep.minimal.n == 60 and rep.measured_block_size == 6
    assert rep.disagreement is None and rep.measure == "pose" and rep.poses == 20
    blocks = pp.build_error_model(clm).blocks
    assert [row[0] for row in rep.table.columns()] == [b.name for b in blocks]
    with pytest.raises(dataclasses.FrozenInstanceError):
        rep.poses = 3  # type: ignore[misc]


@pytest.mark.parametrize("poses", [0, -1, 2.5, True], ids=["zero", "negative", "float", "bool"])
def test_report_refuses_a_bad_pose_count(clm, poses):
    with pytest.raises(pp.InvalidValueError, match=r"poses = .* expected an integer >= 1"):
        pp.identifiability.report(clm, poses=poses)


# ----------------------------------------------- the figures docs/theory.md quotes from these runs
def _theory_page() -> str:
    """docs/theory.md with its line breaks as spaces (a quoted figure may wrap)."""
    from pathlib import Path

    page = Path(__file__).resolve().parents[1] / "docs" / "theory.md"
    return " ".join(page.read_text().split())


def test_the_theory_page_quotes_the_3upu_counts():
    """ "Tsai's 3-UPU (analytic 36, numeric 30, ...)": the counts
    test_uncovered_mechanism_disagreement_is_the_architecture asserts (its study takes about a
    minute on a busy 2-core machine: it is not run twice)."""
    import inspect

    quoted = re.search(r"Tsai's 3-UPU \(analytic (\d+), numeric (\d+),", _theory_page())
    source = inspect.getsource(test_uncovered_mechanism_disagreement_is_the_architecture)
    asserted = re.search(
        r"assert \(study\.formula, study\.n_analytic, study\.numeric_rank\) == \(\d+, (\d+), "
        r"(\d+)\)",
        source,
    )
    assert quoted and asserted and quoted.groups() == asserted.groups()


def test_the_theory_page_quotes_the_small_box_rank(clm, box50):
    """ "over a +-50 mm box the weakest directions ... fall to about 1e-9 of the largest singular
    value, so a rank decision at 1e-9 there reads 55": the small-box study of
    test_rank_study_position_small_box_is_ill_conditioned_not_deficient."""
    pattern = (
        r"over a \+-50 mm box the weakest directions .*? fall to about (\S+) of the largest "
        r"singular value, so a rank decision at (\S+) there reads (\d+)"
    )
    quoted = re.search(pattern, _theory_page())
    assert quoted
    study = pp.rank_study(_em(clm, "position", REFLECTOR), box50.q)
    weakest = study.singular_values[study.n_analytic - 1] / study.singular_values[0]
    # "about 1e-9": within a decade of it, as the small-box test bounds them (measured 6.2e-10)
    assert float(quoted[1]) / 10 < weakest < 10 * float(quoted[1]), weakest
    assert float(quoted[2]) == RANK_RTOL
    assert int(quoted[3]) == study.numeric_rank


def test_the_theory_page_quotes_the_null_residual_bound():
    """ "`tests/test_identifiability.py` checks |J n| <= 1e-12 |J| for every analytic direction":
    MAX_NULL_RESIDUAL, the bound those checks use."""
    quoted = re.search(
        r"checks \|J n\| <= (\S+) \|J\| for every analytic direction", _theory_page()
    )
    assert quoted and float(quoted[1]) == MAX_NULL_RESIDUAL
