"""Tests of the calibration prior and its identification rule (``prru_pin.calibration.prior``).

Weak directions are checked on synthetic Jacobians whose information is known in closed form: a
diagonal ``J`` in prior units has eigenvalues ``lam_i = (sigma_i J_ii)^2`` and posterior stds
``1 / sqrt(1 + lam_i)`` of the prior.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.calibration.prior import (
    IDENTIFIED_FRACTION,
    Prior,
    check_device,
    identified_summary,
    weak_directions,
)
from prru_pin.exceptions import IdentifiabilityError, InvalidValueError

#: Two placement unknowns (a rotation, a translation) and two device directions.
NAMES = ("limb1_p.wx", "limb1_r1.vx", "device.vx", "device.vy")
UNITS = ("rad", "m")
#: A prior with different stds per unit, so that a wrong unit lookup shows.
PRIOR = Prior(position=2e-3, orientation=5e-4, reflector=0.05)


def _lam(relative_std: float) -> float:
    """The information eigenvalue (prior units) whose posterior std is ``relative_std``."""
    return 1.0 / relative_std**2 - 1.0


def _diagonal_jacobian(relative_stds, sigma, device=()) -> np.ndarray:
    """Diagonal weighted Jacobian whose placement directions have the given posterior stds
    (fractions of the prior), followed by independent device columns of the given norms."""
    placement = [math.sqrt(_lam(r)) / s for r, s in zip(relative_stds, sigma, strict=True)]
    return np.diag(placement + list(device))


# --------------------------------------------------------------------------- Prior


def test_prior_defaults():
    prior = Prior()
    assert (prior.position, prior.orientation, prior.reflector) == (1e-3, 1e-3, 0.1)
    assert prior.frame_orientation == 1.0
    assert cal.DEFAULT_PRIOR == prior


BAD_VALUES = [
    (0, "zero"),
    (0.0, "zero-float"),
    (-1e-3, "negative"),
    (float("nan"), "nan"),
    (float("inf"), "inf"),
    (float("-inf"), "minus-inf"),
    ("1e-3", "string"),
    (None, "none"),
]


@pytest.mark.parametrize("field", ["position", "orientation", "reflector", "frame_orientation"])
@pytest.mark.parametrize("value", [v for v, _ in BAD_VALUES], ids=[i for _, i in BAD_VALUES])
def test_prior_refuses_bad_std(field, value):
    # the message starts with the field's own name: "prior position = 0 is invalid; ..."
    with pytest.raises(InvalidValueError, match=rf"^prior {field} = .* is invalid; expected a"):
        Prior(**{field: value})


@pytest.mark.parametrize("value", [1, 1e-9, 0.5], ids=["int", "tiny", "large"])
def test_prior_accepts_positive_finite(value):
    prior = Prior(position=value, orientation=value, reflector=value)
    assert prior.position == prior.orientation == prior.reflector == value


def test_scaled_widens_the_placement_stds_only():
    wide = PRIOR.scaled(3)
    assert (wide.position, wide.orientation) == pytest.approx((6e-3, 1.5e-3), rel=1e-12)
    # the measured frame's and the joint offsets' stds never bind: unchanged
    assert (wide.reflector, wide.frame_orientation) == (PRIOR.reflector, PRIOR.frame_orientation)
    assert PRIOR.scaled(1.0) == PRIOR


@pytest.mark.parametrize(
    "factor",
    [0.0, -1.0, float("nan"), float("inf"), True, "3"],
    ids=["zero", "negative", "nan", "inf", "bool", "string"],
)
def test_scaled_refuses_a_bad_factor(factor):
    with pytest.raises(InvalidValueError, match=r"^prior scale = .* is invalid; expected a finite"):
        PRIOR.scaled(factor)


def test_sigma_by_unit():
    sigma = PRIOR.sigma(("m", "rad", "m", "rad"))
    np.testing.assert_array_equal(sigma, [2e-3, 5e-4, 2e-3, 5e-4])


def test_sigma_reflector_flags():
    # only the flagged translations (the measured frame's block) get the reflector's std
    sigma = PRIOR.sigma(("m", "rad", "m", "m"), (False, False, True, False))
    np.testing.assert_array_equal(sigma, [2e-3, 5e-4, 0.05, 2e-3])


def test_sigma_measured_frame_flags():
    # the measured frame's block registers the data: its rotations get the wide frame prior
    sigma = Prior(frame_orientation=0.7).sigma(("m", "rad", "m", "rad"), (False, False, True, True))
    np.testing.assert_array_equal(sigma, [1e-3, 1e-3, 0.1, 0.7])


def test_the_measured_frame_prior_never_binds(clm):
    # a frame rotated 50 mrad from its drawing (a wrist camera): one pose reading at 1 mrad
    # sees its rotation with information ~ 1 / (1e-3)^2 = 1e6 per pose against the prior's
    # 1 / 1^2: the frame's rotation is identified from 2 poses (its translation needs the
    # platform to turn, as the device's does: not asserted)
    em = pp.build_error_model(clm, "pose")
    cp = cal.calibration_parameters(em)
    block = em.measured_block
    own = tuple(block.start <= i < block.start + block.size for i in cp.indices)
    sigma = cal.DEFAULT_PRIOR.sigma(cp.units[: len(cp.indices)], own)
    assert set(sigma[np.array(own)]) == {0.1, 1.0}
    meas = cal.simulate(clm, 2, seed=1, noise_position=1e-3, noise_orientation=1e-3).measurements
    problem = cal.CalibrationProblem(
        cp, meas, pin.SE3.Identity(), noise_position=1e-3, noise_orientation=1e-3
    )
    weak = weak_directions(problem.jacobian(np.zeros(cp.n)), cp.names, sigma, len(cp.indices))
    rotation = np.array(
        [o and u == "rad" for o, u in zip(own, cp.units[: len(cp.indices)], strict=True)]
    )
    assert rotation.any()  # (one platform rotation commutes with a joint: not in the set)
    assert weak  # 2 poses: many placement directions are weak ...
    for w in weak:  # ... but none of the frame's rotation
        assert np.linalg.norm(w.vector[rotation]) < 0.1, w.description


def test_sigma_empty():
    assert PRIOR.sigma(()).shape == (0,)


# --------------------------------------------------------------------------- the rule


def test_threshold_constant():
    assert IDENTIFIED_FRACTION == 0.1
    assert cal.IDENTIFIED_FRACTION is IDENTIFIED_FRACTION


@pytest.mark.parametrize(
    "device", [(), (7.0, 3.0)], ids=["no-device", "independent-device-columns"]
)
def test_weak_direction_of_a_diagonal_jacobian(device):
    # posterior stds 5 % and 50 % of the prior: only the second is weak; device columns that are
    # orthogonal to the placement columns change nothing when marginalised
    sigma = PRIOR.sigma(UNITS)
    J = _diagonal_jacobian([0.05, 0.5], sigma, device)
    names = NAMES[: J.shape[1]]
    weak = weak_directions(J, names, sigma, 2)
    assert len(weak) == 1
    (w,) = weak
    # 1 / sqrt(1 + 3) = 0.5; the eigen-decomposition of a 2x2 diagonal matrix is exact to
    # rounding, so 1e-12 is ample
    assert w.relative_std == pytest.approx(1.0 / math.sqrt(1.0 + _lam(0.5)), abs=1e-12)
    assert w.relative_std == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(np.abs(w.vector), [0.0, 1.0], atol=1e-12)
    assert "limb1_r1.vx" in w.description
    assert "limb1_p.wx" not in w.description
    assert "device" not in w.description


def test_weak_directions_weakest_first():
    sigma = PRIOR.sigma(("m", "rad", "m"))
    J = _diagonal_jacobian([0.3, 0.9, 0.02], sigma)
    weak = weak_directions(J, ("a.vx", "b.wx", "c.vz"), sigma, 3)
    # diagonal: relative stds exactly as built (to rounding), weakest (largest std) first
    np.testing.assert_allclose([w.relative_std for w in weak], [0.9, 0.3], atol=1e-12)
    assert "b.wx" in weak[0].description
    assert "a.vx" in weak[1].description


@pytest.mark.parametrize(
    ("relative_std", "is_weak"),
    [(0.1 * 1.001, True), (0.1 / 1.001, False), (1.0, True), (1e-4, False)],
    ids=["just-above-10pc", "just-below-10pc", "unseen", "well-identified"],
)
def test_weak_threshold(relative_std, is_weak):
    # a direction is identified when its posterior std is at most 10 % of the prior; 0.1 %
    # from the threshold is far beyond the eigenvalues' rounding (1e-14 relative)
    sigma = PRIOR.sigma(("m",))
    J = np.array([[math.sqrt(_lam(relative_std)) / sigma[0]]])
    weak = weak_directions(J, ("a.vx",), sigma, 1)
    assert bool(weak) is is_weak
    if is_weak:
        assert weak[0].relative_std == pytest.approx(relative_std, rel=1e-12)


def test_no_information_is_the_prior():
    # a zero column: posterior = prior (relative std 1, not above: negative rounding clipped)
    sigma = PRIOR.sigma(UNITS)
    J = np.zeros((5, 2))
    weak = weak_directions(J, NAMES[:2], sigma, 2)
    assert len(weak) == 2
    assert all(w.relative_std == 1.0 for w in weak)


# --------------------------------------------------------------------------- marginalisation


@pytest.fixture(scope="module")
def device_columns() -> np.ndarray:
    """(20, 2) two independent device columns of a noise-weighted Jacobian (1/noise ~ 1e5)."""
    return np.random.default_rng(3).normal(size=(20, 2)) * 1e5


def test_copy_of_a_device_column_is_weak(device_columns):
    rng = np.random.default_rng(4)
    sigma = PRIOR.sigma(UNITS)
    strong = rng.normal(size=20) * 1e5
    J_place = np.column_stack([device_columns[:, 0], strong])
    # alone, both placement columns are well seen (lam ~ (5e-4 * 4.5e5)^2 ~ 5e4)
    assert weak_directions(J_place, NAMES[:2], sigma, 2) == ()
    # with the device directions free (no prior), the device absorbs the copied column
    J = np.hstack([J_place, device_columns])
    weak = weak_directions(J, NAMES, sigma, 2)
    assert len(weak) == 1
    # the Schur complement cancels ~1e10-sized entries: the remaining information is rounding,
    # so the posterior std is the prior's (measured 1 - 4e-12; 1e-6 leaves a wide margin)
    assert weak[0].relative_std == pytest.approx(1.0, abs=1e-6)
    assert "limb1_p.wx" in weak[0].description
    assert "limb1_r1.vx" not in weak[0].description


def test_partial_copy_keeps_its_orthogonal_part(device_columns):
    # a placement column = (device combination) + e with e orthogonal to the device columns: the
    # marginal information is sigma^2 |e|^2; |e| is chosen for a posterior std of 50 %
    rng = np.random.default_rng(5)
    sigma = PRIOR.sigma(UNITS)
    # Q[:, 2] and Q[:, 3] are orthogonal to the device columns and to each other: the two
    # placement directions stay the eigen-directions of the marginal information
    Q, _ = np.linalg.qr(np.column_stack([device_columns, rng.normal(size=(20, 2))]))
    e = Q[:, 2] * math.sqrt(_lam(0.5)) / sigma[0]
    partial = device_columns @ np.array([0.7, -1.3]) + e
    strong = Q[:, 3] * 1e5
    J = np.column_stack([partial, strong, device_columns])
    weak = weak_directions(J, NAMES, sigma, 2)
    assert len(weak) == 1
    # cancellation of the device part (entries ~1e5 against |e| ~ 3.5e3) costs digits:
    # measured 0.5 + 4e-12; 1e-6 relative leaves a wide margin
    assert weak[0].relative_std == pytest.approx(0.5, rel=1e-6)
    assert "limb1_p.wx" in weak[0].description


def test_check_device_accepts_independent_columns(device_columns):
    # rank-deficient placement columns (zeros) are not the device's business
    J = np.hstack([np.zeros((20, 2)), device_columns])
    assert check_device(J, NAMES, [2, 3]) is None


def test_check_device_refuses_rank_deficient_columns(device_columns):
    J = np.hstack([np.eye(20)[:, :2], device_columns[:, :1], 2.0 * device_columns[:, :1]])
    with pytest.raises(IdentifiabilityError, match=r"only 1 of 2 .*device\.v[xy]") as info:
        check_device(J, NAMES, [2, 3])
    assert (info.value.rank, info.value.required) == (1, 2)


# --------------------------------------------------------------------------- summary


def test_identified_summary_text():
    sigma = PRIOR.sigma(UNITS)
    weak = weak_directions(_diagonal_jacobian([0.05, 0.5], sigma), NAMES[:2], sigma, 2)
    assert identified_summary(weak, 2) == (
        "1 of 2 placement directions identified (posterior std <= 10% of the prior); "
        "1 weak, held near the prior"
    )
    assert identified_summary((), 57) == (
        "57 of 57 placement directions identified (posterior std <= 10% of the prior); "
        "0 weak, held near the prior"
    )


@pytest.mark.parametrize(
    "value", [np.float32(1e-3), np.float64(2e-3), np.int64(1)], ids=["float32", "float64", "int64"]
)
def test_prior_accepts_numpy_numbers(value):
    assert Prior(position=value).position == value


def test_prior_refuses_a_bool():
    # True is an int in Python, but no std
    with pytest.raises(InvalidValueError, match=r"^prior position = True is invalid"):
        Prior(position=True)
