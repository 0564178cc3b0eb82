"""Tests of :mod:`prru_pin.zoo`: each mechanism of the library is a row, checked against figures
that do not come from the code under test.

- The numerical rank of each spatial mechanism is confirmed by an independent finite-difference
  study (:func:`_fd_rank`): another parametrisation (the ``xyz`` and ``rpy`` numbers of every
  URDF joint origin, movable and fixed, perturbed in the URDF text), another path (the text is
  parsed again and the loops closed again by forward kinematics, no error model, no regressor).
- Serial arms: ``4R + 2P + 6`` (Everett; Chen et al. 2014). The 3-PRRU: 60 (Kong et al. 2021).
- ``4r + 2p + 6``, the closure rows and their redundancy, and the literature's formulas are
  counted by hand from the xacro files (see ``tests/test_library.py``).

The calibration protocol of the rows (:data:`POSES` training poses, :data:`TRIALS` true robots)
is the same for the reference: the accuracy target compares like with like.
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
from _figures import GENERATED, assert_whole_zoo_agrees, body

import prru_pin as pp
from prru_pin.cli import main
from prru_pin.library import load_mechanism, mechanism_names
from prru_pin.measures import NOISE_ORIENTATION, NOISE_POSITION
from prru_pin.zoo import (
    MAX_REDRAWS,
    REDRAW_SEED_STRIDE,
    REFERENCE,
    REFERENCE_SIZE,
    TARGET_RATIO,
    FormulaCount,
    Zoo,
    ZooRow,
    build_zoo,
    error_draw,
    literature_counts,
    mechanism_size,
    zoo_row,
    zoo_text,
)

#: Calibration protocol of the rows: training poses (also the rank study's), held-out poses,
#: true robots per mechanism. The README table's training poses (the zoo's default), fewer
#: held-out poses and trials for the suite's time. With 60 training poses the 3-RUU (3T: its
#: orientation readings barely vary) sits at 1.5-1.6x the 3-PRRU's error: it needs more poses.
POSES, TEST_POSES, TRIALS = 100, 30, 2

#: name -> (4r + 2p + 6, closure rows, redundant rows), counted from the files.
COUNTS = {
    "3-PRRU": (60, 12, 0),
    "3-PRS": (60, 12, 0),
    "3-PRS-ball": (36, 6, 0),
    "6-UPS": (138, 30, 0),
    "6-UPS-ball": (78, 15, 0),
    "3-RUU": (66, 12, 0),
    "Delta": (90, 30, 12),
    "3-RRR": (42, 12, 6),
    "5-bar": (26, 6, 3),
    "5-bar-hinge": (22, 5, 3),
    "UR5": (30, 0, 0),
    "UR10": (30, 0, 0),
    "Panda": (34, 0, 0),
}
#: The identifiable count each row must report, from outside the code under test: serial arms
#: 4R + 2P + 6, the 3-PRRU 60 (the paper), the spatial parallel mechanisms their
#: finite-difference rank (test_fd_rank_confirms_the_numeric_rank, another parametrisation).
NUMERIC = {
    "3-PRRU": 60,
    "3-PRS": 42,
    "3-PRS-ball": 36,
    "6-UPS": 66,
    "6-UPS-ball": 51,
    "3-RUU": 48,
    "3-RRR": 24,
    "5-bar": 16,
    "5-bar-hinge": 16,
    "UR5": 30,
    "UR10": 30,
    "Panda": 34,
}
#: Mechanisms whose rank the finite-difference study checks, with its poses (6 rows each: enough
#: rows for the rank, few enough for the suite's time).
FD_POSES = {"3-PRS": 20, "3-PRS-ball": 20, "3-RUU": 20, "6-UPS": 15, "6-UPS-ball": 15}
FD_PLANAR = {"3-RRR": 20, "5-bar": 20, "5-bar-hinge": 20}


@pytest.fixture(scope="module")
def rows() -> dict[str, ZooRow]:
    """The rows, computed once per name on first use."""
    return {}


def _row(rows: dict[str, ZooRow], name: str) -> ZooRow:
    if name not in rows:
        rows[name] = zoo_row(name, poses=POSES, test_poses=TEST_POSES, trials=TRIALS, seed=0)
    return rows[name]


NAMES = mechanism_names()


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_row_is_computed(rows, name):
    row = _row(rows, name)
    assert row.error is None, row.error
    assert row.trials == len(row.held_out_trials) == TRIALS
    assert row.held_out_position == pytest.approx(np.mean(row.held_out_trials), rel=1e-12)


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_row_counts(rows, name):
    row = _row(rows, name)
    assert (row.formula, row.closure_rows, row.redundant_rows) == COUNTS[name]


#: The error model the default (auto) picks for the redundant rows: the Delta's cheap test
#: finds 3 directions its subspace then does not see, so it keeps its components too.
ERROR_MODELS = {"Delta": "components", "3-RRR": "components", "5-bar": "components"}


@pytest.mark.parametrize("name", sorted(ERROR_MODELS), ids=sorted(ERROR_MODELS))
def test_row_says_which_error_model(rows, name):
    row = _row(rows, name)
    assert (row.error_model, row.coupled) == (ERROR_MODELS[name], 0)
    assert row.to_dict()["error_model"] == ERROR_MODELS[name]


def test_the_admissible_mode_is_checked():
    with pytest.raises(
        pp.InvalidValueError, match=r"admissible.*'pairs'.*auto.*components.*subspace"
    ):
        zoo_row("5-bar", admissible="pairs")


def test_cli_zoo_admissible(capsys):
    args = ["--robots", "5-bar", "--poses", "40", "--test-poses", "10", "--trials", "1"]
    main(["zoo", *args, "--admissible", "subspace", "--json"])
    out = json.loads(capsys.readouterr().out)
    five_bar = out["rows"][1]
    # the planar five-bar's subspace (5 coupled parameters, measured) sees what its components
    # see: the rank is the finite-difference one either way
    assert (five_bar["error_model"], five_bar["numeric"]) == ("subspace", NUMERIC["5-bar"])


@pytest.mark.parametrize("name", sorted(NUMERIC), ids=sorted(NUMERIC))
def test_row_numeric_rank_is_the_truth(rows, name):
    row = _row(rows, name)
    assert row.numeric == NUMERIC[name]
    assert row.gap_decades > 6  # a clear drop: the rank is no threshold artefact


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_row_analytic_count_equals_the_numeric_rank(rows, name):
    """The issue's target: the derivation explains every shipped mechanism."""
    row = _row(rows, name)
    assert row.analytic == row.numeric, f"analytic {row.analytic}, numeric {row.numeric}"


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_row_reaches_the_noise_floor_like_the_reference(rows, name):
    """The issue's target: held-out error within 1.5x the 3-PRRU's at the same noise."""
    row, ref = _row(rows, name), _row(rows, REFERENCE)
    ratio = row.held_out_position / ref.held_out_position
    assert ratio <= TARGET_RATIO, f"{row.held_out_position * 1e6:.2f} um, {ratio:.2f}x"
    # and calibration did something: the nominal model is off by far more than the noise
    assert row.nominal_position > 20 * row.held_out_position


# ---------------------------------------------------------------------------- the true robots
#: A two-link arm with known joint origins [m]: the universe at 0, joint a at (0, 0, 0.1),
#: joint b 0.2 further along x: the largest distance between two of them is |(0.2, 0, 0.1)|.
ARM = """<robot name="arm">
  <link name="base"/><link name="l1"/><link name="l2"/>
  <joint name="a" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="b" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>"""


def test_the_draw_scales_with_the_size_below_a_metre():
    arm = pp.load_model_from_string(ARM, measured_frame="l2")
    size = math.hypot(0.2, 0.1)  # from the origins written above
    assert mechanism_size(arm) == pytest.approx(size, rel=1e-12)  # 1e-12: rounding of FK
    position, orientation = error_draw(arm)
    assert position == pytest.approx(1e-3 * size, rel=1e-12)  # 1 mm per metre
    assert orientation == 1e-3  # an angle is not scaled: exactly the default


def test_a_robot_of_a_metre_or_more_draws_the_defaults():
    """UR10: 0.612 + 0.572 m of arm stretched at home, over REFERENCE_SIZE: 1 mm / 1 mrad."""
    ur10 = load_mechanism("UR10")
    assert mechanism_size(ur10) > REFERENCE_SIZE
    assert error_draw(ur10) == (pp.calibration.ERROR_POSITION, pp.calibration.ERROR_ORIENTATION)


def _failing_first_draws(monkeypatch, fails: int):
    """cal.simulate raising the closure solver's error on the first ``fails`` draws of trial 1
    (seed 1: its seeds are 1 + k * REDRAW_SEED_STRIDE)."""
    import prru_pin.zoo as zoo_module

    simulate, seeds = zoo_module.cal.simulate, []

    def failing(clm, n, *, seed, **kw):
        seeds.append(seed)
        if seed % REDRAW_SEED_STRIDE == 1 and seed // REDRAW_SEED_STRIDE < fails:
            raise pp.ConvergenceError("forward kinematics (loop closure)", 1e-3, 100, 1e-12)
        return simulate(clm, n, seed=seed, **kw)

    monkeypatch.setattr(zoo_module.cal, "simulate", failing)
    return seeds


def test_a_true_robot_that_does_not_assemble_is_drawn_again_loudly(monkeypatch):
    seeds = _failing_first_draws(monkeypatch, 2)
    row = zoo_row("UR5", poses=40, test_poses=10, trials=2)
    assert row.error is None, row.error
    assert row.redraws == (0, 2)
    assert seeds == [0, 1, 1 + REDRAW_SEED_STRIDE, 1 + 2 * REDRAW_SEED_STRIDE]
    ref = ZooRow(REFERENCE, "ref", analytic=60, numeric=60, held_out_position=row.held_out_position)
    warning = Zoo((ref, row), 40, 10, 2, 0, 1e-5, 2e-5).warnings[0]
    assert re.fullmatch(
        r"UR5: the true robots of trials \[1\] drawn at 0\.716 mm / 1 mrad did not assemble over "
        r"the workspace: drawn again \[2\] times \(seeds \+ k \* 100000\)",
        warning,
    ), warning


def test_a_row_whose_true_robots_never_assemble_fails_with_the_seeds(monkeypatch):
    _failing_first_draws(monkeypatch, MAX_REDRAWS + 1)
    row = zoo_row("UR5", poses=40, test_poses=10, trials=2)
    assert row.numeric == 30  # the counts before the calibration are kept
    assert row.error is not None
    assert re.match(
        r"no true robot drawn at 0\.716 mm / 1 mrad assembles over the workspace \(seeds 1 \+ k "
        r"\* 100000, k = 0\.\.6\): forward kinematics \(loop closure\) did not converge",
        row.error,
    ), row.error


# ---------------------------------------------------------------------------- the formulas
def _values(clm) -> dict[str, int | None]:
    return {f.name: f.value for f in literature_counts(clm)}


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        # R = 12, P = 3, E = 3, F = 2: 36+3+3+12+6 = 60; Yin 3 limbs of 4*4+2+6-4 = 20
        ("3-PRRU", {"Lin 1989": None, "Vischer": 60, "Legnani 2007": 60, "Yin": 60}),
        # R = 30, P = 6, E = 6, F = 5: 90+6+6+12+24; Yin 6 legs of 4*5+2+6-5 = 23
        ("6-UPS", {"Lin 1989": None, "Vischer": 138, "Legnani 2007": 138, "Yin": 138}),
        # one loop: R = 5, E = 2: Lin 15+2+12 = 29; Yin (12+6-2) + (8+6-1)
        ("5-bar", {"Lin 1989": 29, "Vischer": 29, "Legnani 2007": 29, "Yin": 29}),
        # the parallelograms are loops inside a limb: Yin's limbs are no chains
        ("Delta", {"Lin 1989": None, "Vischer": 102, "Legnani 2007": 102, "Yin": None}),
        # serial: F = 0, Vischer's 18+6+12-6 = 30 = Everett's 4R+6
        ("UR5", {"Lin 1989": None, "Vischer": 30, "Legnani 2007": 30, "Yin": 30}),
    ],
    ids=["3-PRRU", "6-UPS", "5-bar", "Delta", "UR5"],
)
def test_literature_counts_by_hand(name, expected):
    assert _values(load_mechanism(name)) == expected


def test_formula_terms_are_shown():
    lin, vischer, legnani, yin = literature_counts(load_mechanism("5-bar"))
    assert (lin.expression, lin.terms) == ("3R+P+SS+E+6+6", "3*5+0+0+2+6+6")
    assert vischer.terms == "3*5+0+0+2+6*2+6*(1-1)"
    assert legnani.terms == "3*5+0+2*0+0+2+6*2+6*(1-1)"
    assert yin.terms == "(4*3+2*0+6-2-0)+(4*2+2*0+6-1-0)"
    assert literature_counts(load_mechanism("6-UPS"))[3].terms == "6*(4*5+2*1+6-5-0)"


def test_a_formula_that_does_not_apply_says_why():
    lin = literature_counts(load_mechanism("3-PRRU"))[0]
    assert (lin.value, lin.note) == (None, "a single loop only (2 loops)")
    assert lin.holds(60) is None
    assert FormulaCount("x", "e", "t", 60).holds(60) is True
    assert FormulaCount("x", "e", "t", 60).holds(42) is False


# ---------------------------------------------------------------------------- the table
def _synthetic(gap: int, held_out: float, error: str | None = None) -> Zoo:
    ref = ZooRow(REFERENCE, "ref", analytic=60, numeric=60, held_out_position=4e-6)
    other = ZooRow(
        "3-PRS", "x", analytic=42 + gap, numeric=42, held_out_position=held_out, error=error
    )
    return Zoo((ref, other), 60, 30, 1, 0, 1e-5, 2e-5)


@pytest.mark.parametrize(
    ("gap", "held_out", "error", "expected"),
    [
        (0, 5e-6, None, []),
        (
            18,
            5e-6,
            None,
            [r"3-PRS: the analytic count \(60\) differs from the numerical rank \(42\)"],
        ),
        (
            0,
            7e-6,
            None,
            [r"3-PRS: held-out error 7.00 um is 1.75x the 3-PRRU's \(target <= 1.5x\)"],
        ),
        (0, math.nan, "boom", ["3-PRS: failed: boom"]),
    ],
    ids=["clean", "gap", "accuracy", "failed"],
)
def test_warnings_are_loud(gap, held_out, error, expected):
    z = _synthetic(gap, held_out, error)
    assert len(z.warnings) == len(expected)
    for line, pattern in zip(z.warnings, expected, strict=True):
        assert re.match(pattern, line), line
    text = zoo_text(z)
    assert all(f"warning: {w}" in text for w in z.warnings)
    assert "warning" not in zoo_text(z, warnings=False)


def test_gap_is_marked_in_the_table():
    text = zoo_text(_synthetic(18, 5e-6))
    counts, _ = [ln for ln in text.splitlines() if ln.startswith("3-PRS ")]  # the two tables
    assert "18 (!)" in counts


def test_the_reference_comes_first_and_only_once():
    z = build_zoo(("ur5", "3-prru"), poses=40, test_poses=10, trials=1)
    assert [r.name for r in z.rows] == ["3-PRRU", "UR5"]
    assert z.ratio(z.reference) == 1.0
    payload = json.loads(json.dumps(z.to_dict()))  # plain data
    assert payload["rows"][1]["literature"][1]["name"] == "Vischer"
    assert payload["rows"][1]["meets_target"] in (True, False)


def test_unknown_robot_is_refused():
    with pytest.raises(pp.UnknownNameError, match="unknown mechanism 'hexapod'"):
        build_zoo(("hexapod",))


def test_cli_zoo_json(capsys):
    args = ["--robots", "UR5", "--poses", "40", "--test-poses", "10", "--trials", "1", "--json"]
    code = main(["zoo", *args])
    out = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in out["rows"]] == ["3-PRRU", "UR5"]
    assert out["rows"][1]["numeric"] == 30
    assert code == (3 if out["warnings"] else 0)


def test_cli_zoo_exit_status_and_warnings(capsys, monkeypatch):
    import prru_pin.zoo as zoo_module

    monkeypatch.setattr(zoo_module, "build_zoo", lambda *a, **k: _synthetic(18, 5e-6))
    assert main(["zoo"]) == 3
    captured = capsys.readouterr()
    assert "prru-pin: warning: 3-PRS: the analytic count (60) differs" in captured.err
    assert "warning" not in captured.out  # the table on stdout, the warnings on stderr
    monkeypatch.setattr(zoo_module, "build_zoo", lambda *a, **k: _synthetic(0, 5e-6))
    assert main(["zoo"]) == 0


# ---------------------------------------------------------------------------- independent rank
#: Every component of a joint origin: (attribute, index) of its xyz [m] and rpy [rad].
ALL_COMPONENTS = tuple((attr, k) for attr in ("xyz", "rpy") for k in range(3))
#: The in-plane components of a planar mechanism in the plane z = 0 (x, y and the yaw): out-of-plane
#: errors would leave its 6-D closures unassemblable (no revolute about z can absorb them).
IN_PLANE = (("xyz", 0), ("xyz", 1), ("rpy", 2))


def _measured_poses(xml: str, actuators: np.ndarray, guesses: np.ndarray) -> list[pin.SE3]:
    """The measured frame at each actuator row, the URDF text parsed and its loops closed anew
    (closure residual 1e-14: rounding level, so that the differences below see only the step)."""
    clm = pp.load_model_from_string(xml)
    return [
        pp.solve_forward_kinematics(clm, a, q, tol=1e-14).oMplatform
        for a, q in zip(actuators, guesses, strict=True)
    ]


def _fd_jacobian(root: ET.Element, components, actuators, guesses, base, h: float) -> np.ndarray:
    """(6m, k) central differences of the measured poses (translation [m] and rotation vector
    [rad], relative to ``base``) with respect to joint origin numbers: ``components(name)`` gives
    the (attribute, index) pairs of joint ``name``'s xyz [m] and rpy [rad] that are perturbed."""
    cols = []
    for joint in root.findall("joint"):
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
        for attr, k in components(joint.get("name")):
            v0 = [float(x) for x in (origin.get(attr) or "0 0 0").split()]
            sides = []
            for sign in (1.0, -1.0):
                v = list(v0)
                v[k] += sign * h
                origin.set(attr, " ".join(repr(x) for x in v))
                poses = _measured_poses(ET.tostring(root, encoding="unicode"), actuators, guesses)
                sides.append(
                    np.concatenate(
                        [
                            np.r_[
                                p.translation - b.translation, pin.log3(b.rotation.T @ p.rotation)
                            ]
                            for p, b in zip(poses, base, strict=True)
                        ]
                    )
                )
            origin.set(attr, " ".join(repr(x) for x in v0))
            cols.append((sides[0] - sides[1]) / (2 * h))
    return np.column_stack(cols)


def _fd_rank(name: str, n_poses: int, components) -> tuple[int, np.ndarray, float]:
    """Rank of the finite-difference identification Jacobian of a mechanism.

    The tolerance comes from the FD noise itself: the Jacobians at steps h and 2h differ by about
    their own error (truncation grows as h^2, the closure solve's rounding as 1e-14 / h), so a
    singular value below ``E = ||J_h - J_2h||_2`` cannot be told from zero; the rank counts
    singular values above 10 E.
    """
    clm = load_mechanism(name)
    ws = pp.sample_workspace(clm, n_poses, seed=5)
    root = ET.fromstring(clm.urdf_xml)
    base = _measured_poses(clm.urdf_xml, ws.actuators, ws.q)
    h = 1e-5  # [m, rad]: truncation ~1e-10, rounding 1e-14 / 1e-5 = 1e-9
    J = _fd_jacobian(root, components, ws.actuators, ws.q, base, h)
    J2 = _fd_jacobian(root, components, ws.actuators, ws.q, base, 2 * h)
    noise = float(np.linalg.norm(J - J2, 2))
    sv = np.linalg.svd(J, compute_uv=False)
    return int(np.sum(sv > 10 * noise)), sv, noise


@pytest.mark.parametrize("name", sorted(FD_POSES), ids=sorted(FD_POSES))
def test_fd_rank_confirms_the_numeric_rank(name):
    """Every component of every joint origin (movable and fixed) perturbed."""
    rank, sv, noise = _fd_rank(name, FD_POSES[name], lambda joint: ALL_COMPONENTS)
    assert rank == NUMERIC[name]
    # no threshold artefact: the same rank for any threshold between E and 100 E
    assert sv[rank - 1] > 100 * noise
    assert sv[rank] < noise


@pytest.mark.parametrize("name", sorted(FD_PLANAR), ids=sorted(FD_PLANAR))
def test_fd_rank_of_in_plane_errors_confirms_the_numeric_rank(name):
    """Planar mechanisms: the in-plane components of every joint origin. The package decides which
    errors keep the loops assemblable from the closure Jacobian's range; this choice is made by
    hand from the geometry (the plane z = 0). The measured frame's out-of-plane offset and two
    tilts are 3 more identifiable constants of a pose measurement that cannot be perturbed here
    (on the 3-RRR the platform's URDF origin also carries the closure anchors): the in-plane rank
    is the numeric one minus 3, the planar count of THEORY.md (3-RRR 21, five-bar 13)."""
    rank, sv, noise = _fd_rank(name, FD_PLANAR[name], lambda joint: IN_PLANE)
    assert rank == NUMERIC[name] - 3
    assert sv[rank - 1] > 100 * noise
    assert sv[rank] < noise


# ---------------------------------------------------------------------------- the docs' table
def test_the_docs_zoo_is_this_module_s_rows(rows):
    """docs/_generated/zoo.txt (``scripts/docs_figures.py zoo``: ``prru-pin zoo`` at this
    module's protocol) is the table of this module's rows, computed once for the tests above:
    every row in order, counts and formulas equal, the fitted figures within the tolerance of
    tests/_figures.py."""
    zoo = Zoo(
        tuple(_row(rows, name) for name in NAMES),
        POSES,
        TEST_POSES,
        TRIALS,
        0,
        NOISE_POSITION,
        NOISE_ORIENTATION,
    )
    assert_whole_zoo_agrees(body(GENERATED / "zoo.txt"), zoo_text(zoo, warnings=False))
