"""The zoo: one table of identifiability and calibration figures for every mechanism of the library.

Per robot (:func:`zoo_row`), everything computed by the package's own functions, with no code
specific to a mechanism:

- joints (``r`` revolute, ``p`` prismatic, as written: an S is three revolutes, a U two), the
  closures (count per type, rows, and redundant rows: rows minus the rank of the closure Jacobian
  at a generic assembled pose);
- the counts of identifiable parameters under pose measurement: the formula ``4r + 2p + 6``, the
  analytic count of the derivation (:func:`prru_pin.identifiability.minimal_parameters`) and the
  numerical rank over workspace poses (:func:`prru_pin.identifiability.rank_study`), their gap
  (never hidden: :attr:`ZooRow.gap`, :attr:`Zoo.warnings`);
- the held-out accuracy of a simulated calibration (simulate, calibrate with
  ``unknowns="identifiable"``, validate against the noise-free readings of poses the fit never
  saw), averaged over several random true robots, and its ratio to the 3-PRRU's under the same
  protocol and noise (:data:`TARGET_RATIO`);
- the true robots' errors (:func:`error_draw`): every admissible component ~N(0, s) with
  s = 1 mrad for a rotation and 1 mm per metre of the mechanism's size for a translation
  (:func:`~prru_pin.kinematics.mechanism_size`; 1 mm at :data:`REFERENCE_SIZE` and above:
  1 mm / 1 mrad are a 1 m robot's errors, and a 6 cm part made 1 mm off is another design); a
  true robot that does not assemble over the workspace (the nominal's workspace samples) is
  drawn again with another seed (:data:`REDRAW_SEED_STRIDE`), up to :data:`MAX_REDRAWS` times,
  and the row says so (:attr:`ZooRow.redraws`, :attr:`Zoo.warnings`);
- the other counting formulas of the literature
  (:func:`~prru_pin.identifiability.literature_counts`), with their terms.

Beside the library, closed-loop descriptions published by others (:data:`THIRDPARTY`, names
``thirdparty:<source>/<robot>``) are rows too, loaded with their loop sidecar
(:mod:`prru_pin.formats.sidecar`) from the package's ``urdf/thirdparty`` folder, whose README gives
for each source its URL, commit, licence and what was changed (actuator limits; two legs exported
open re-zeroed at an assembled pose). They record today's gaps (rows that fail or disagree), so they
are not in the default table: name them, or ask for all (:func:`build_zoo`'s ``thirdparty``).

The literature's formulas, and how their terms are read from a model written with one-axis
joints: :func:`prru_pin.identifiability.literature_counts`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import calibration as cal
from .error_model import ADMISSIBLE_MODES, DEFAULT_ADMISSIBLE, build_error_model
from .exceptions import (
    AssemblyModeError,
    ConvergenceError,
    InvalidValueError,
    PrruError,
    UnknownNameError,
)
from .identifiability import (
    RANK_RTOL,
    FormulaCount,
    formula_count,
    literature_counts,
    minimal_parameters,
    rank_study,
)
from .kinematics import closure_jacobian, mechanism_size, sample_workspace
from .library import load_mechanism, mechanism, mechanism_names
from .measures import NOISE_ORIENTATION, NOISE_POSITION
from .model import ClosedLoopModel
from .thirdparty import (
    THIRDPARTY,
    THIRDPARTY_FOLDER,
    THIRDPARTY_PREFIX,
    ThirdParty,
    load_thirdparty,
    thirdparty,
    thirdparty_names,
)

#: The reference mechanism of the accuracy target.
REFERENCE = "3-PRRU"
#: Every mechanism's held-out error must be within this factor of the reference's (issue 9).
TARGET_RATIO = 1.5
#: [m] The size (:func:`~prru_pin.kinematics.mechanism_size`) whose true robots draw
#: translation errors of :data:`prru_pin.calibration.ERROR_POSITION` (1 mm); a smaller
#: mechanism draws them in proportion to its size (the library's: 0.35 m to 0.76 m, UR10
#: 1.02 m; Gepetto's robot_delta 0.108 m: 0.108 mm).
REFERENCE_SIZE = 1.0
#: Times a true robot that does not assemble over the workspace is drawn again (another seed).
MAX_REDRAWS = 6
#: Redraw r of trial seed s uses the seed s + r * REDRAW_SEED_STRIDE (no other trial's seed).
REDRAW_SEED_STRIDE = 100_000


def error_draw(clm: ClosedLoopModel) -> tuple[float, float]:
    """The std of the zoo's true-robot errors: ``(position [m], orientation [rad])``,
    :data:`prru_pin.calibration.ERROR_POSITION` (1 mm) times ``min(1, size / REFERENCE_SIZE)``
    (size: :func:`~prru_pin.kinematics.mechanism_size`), and
    :data:`prru_pin.calibration.ERROR_ORIENTATION` (1 mrad: an angle is already relative to the
    size)."""
    scale = min(1.0, mechanism_size(clm) / REFERENCE_SIZE)
    return cal.ERROR_POSITION * scale, cal.ERROR_ORIENTATION


@dataclass(frozen=True)
class ZooRow:
    """The zoo's figures of one robot (see the module doc).

    Attributes:
        name, description: the library entry.
        revolute, prismatic, actuated: joint counts (as written).
        closures: closure type -> count.
        closure_rows: scalar closure equations; redundant_rows: rows - rank of the closure
            Jacobian at a generic pose.
        parameters: complete-model parameters (pose measurement).
        formula: ``4r + 2p + 6``; analytic: the derivation's count; numeric: the numerical rank.
        gap_decades: log10 of the singular-value drop at the numerical rank.
        literature: the other formulas, with their terms.
        unknowns: identified unknowns of the first calibration (placement + device); held: the
            minimal parameters the data did not identify (held at nominal).
        held_out_position: [m] mean over trials of the held-out mean position error;
            held_out_orientation: [rad] the same for orientation; held_out_trials: (trials,) [m]
            the held-out mean position error of each trial (the spread of the mean).
        nominal_position: [m] the nominal model's held-out mean position error (device frame
            fitted by rigid registration), mean over trials.
        trials: random true robots calibrated.
        error_position, error_orientation: [m], [rad] the std of the true robots' errors
            (:func:`error_draw`); redraws: (trials,) how many times each trial's true robot was
            drawn again (another seed) before one assembled over the workspace.
        error_model: how the error model keeps a redundant closure system's errors,
            ``"components"`` or ``"subspace"`` (:attr:`prru_pin.error_model.ErrorModel.admissible`);
            coupled: its coupled parameters (0 but for a subspace that has some).
        error: the message of a failure of this row (figures not computed are NaN or -1).
    """

    name: str
    description: str
    revolute: int = -1
    prismatic: int = -1
    actuated: int = -1
    closures: dict[str, int] = field(default_factory=dict)
    closure_rows: int = -1
    redundant_rows: int = -1
    parameters: int = -1
    formula: int = -1
    analytic: int = -1
    numeric: int = -1
    gap_decades: float = math.nan
    literature: tuple[FormulaCount, ...] = ()
    unknowns: int = -1
    held: int = -1
    held_out_position: float = math.nan
    held_out_orientation: float = math.nan
    held_out_trials: tuple[float, ...] = ()
    nominal_position: float = math.nan
    trials: int = 0
    error_position: float = math.nan
    error_orientation: float = math.nan
    redraws: tuple[int, ...] = ()
    error_model: str = ""
    coupled: int = -1
    error: str | None = None

    @property
    def gap(self) -> int:
        """Analytic count minus numerical rank (0: the derivation explains the data)."""
        return self.analytic - self.numeric

    def to_dict(self) -> dict:
        """Plain data (for JSON)."""
        out = dict(self.__dict__)
        out["gap"] = self.gap
        out["literature"] = [dict(f.__dict__, holds=f.holds(self.numeric)) for f in self.literature]
        return out


@dataclass(frozen=True)
class Zoo:
    """The zoo table.

    Attributes:
        rows: one per robot, the reference first.
        poses: workspace poses of the rank study and training poses of each calibration;
        test_poses: held-out poses per trial; trials: true robots per mechanism; seed: the first
            trial's seed (trial k uses seed + k).
        noise_position, noise_orientation: measurement noise std [m], [rad].
    """

    rows: tuple[ZooRow, ...]
    poses: int
    test_poses: int
    trials: int
    seed: int
    noise_position: float
    noise_orientation: float

    @property
    def reference(self) -> ZooRow:
        """The reference row (the 3-PRRU)."""
        return next(r for r in self.rows if r.name == REFERENCE)

    def ratio(self, row: ZooRow) -> float:
        """A row's held-out position error over the reference's (NaN when either failed)."""
        return row.held_out_position / self.reference.held_out_position

    @property
    def warnings(self) -> tuple[str, ...]:
        """One line per failed row, analytic/numeric gap, and missed accuracy target."""
        out = []
        for r in self.rows:
            if r.error is not None:
                out.append(f"{r.name}: failed: {r.error}")
                continue
            if any(r.redraws):
                out.append(_redraw_warning(r))
            if r.gap:
                out.append(
                    f"{r.name}: the analytic count ({r.analytic}) differs from the numerical rank "
                    f"({r.numeric}) by {r.gap}: the derivation does not explain this mechanism"
                )
            ratio = self.ratio(r)
            if not ratio <= TARGET_RATIO:
                out.append(
                    f"{r.name}: held-out error {r.held_out_position * 1e6:.2f} um is {ratio:.2f}x "
                    f"the {REFERENCE}'s (target <= {TARGET_RATIO}x)"
                )
        return tuple(out)

    def to_dict(self) -> dict:
        """Plain data (for JSON)."""
        rows = []
        for r in self.rows:
            d = r.to_dict()
            d["ratio_to_reference"] = self.ratio(r)
            d["meets_target"] = bool(self.ratio(r) <= TARGET_RATIO)
            rows.append(d)
        return {
            "reference": REFERENCE,
            "target_ratio": TARGET_RATIO,
            "poses": self.poses,
            "test_poses": self.test_poses,
            "trials": self.trials,
            "seed": self.seed,
            "noise_position": self.noise_position,
            "noise_orientation": self.noise_orientation,
            "measure": "pose",
            "rows": rows,
            "warnings": list(self.warnings),
        }


def _redundant_rows(clm: ClosedLoopModel, q: np.ndarray) -> int:
    """Closure rows minus the rank of the closure Jacobian at ``q`` (the package's rank rule)."""
    if not clm.closures:
        return 0
    J = closure_jacobian(clm, q)
    sv = np.linalg.svd(J, compute_uv=False)
    return clm.n_constraints - int(np.count_nonzero(sv > RANK_RTOL * sv[0]))


@dataclass(frozen=True)
class _Accuracy:
    unknowns: int
    held: int
    positions: tuple[float, ...]
    position: float
    orientation: float
    nominal: float
    redraws: tuple[int, ...]


def _true_robot(
    clm: ClosedLoopModel, n_poses: int, seed: int, admissible: str
) -> tuple[cal.Simulation, int]:
    """``simulate`` at the zoo's draw (:func:`error_draw`), drawn again with another seed while
    the true robot does not assemble over the workspace (its home or a row's forward kinematics
    does not close, or closes on another assembly mode): (the simulation, the redraws).

    Raises:
        PrruError: none assembled in :data:`MAX_REDRAWS` redraws (the seeds tried, the last
            failure's message).
    """
    position, orientation = error_draw(clm)
    redraws = 0
    while True:
        try:
            sim = cal.simulate(
                clm,
                n_poses,
                seed=seed + redraws * REDRAW_SEED_STRIDE,
                admissible=admissible,
                error_position=position,
                error_orientation=orientation,
            )
        except (ConvergenceError, AssemblyModeError) as exc:
            if redraws == MAX_REDRAWS:
                raise PrruError(
                    f"no true robot drawn at {position * 1e3:.3g} mm / {orientation * 1e3:.3g} "
                    f"mrad assembles over the workspace (seeds {seed} + k * "
                    f"{REDRAW_SEED_STRIDE}, k = 0..{MAX_REDRAWS}): {exc}"
                ) from exc
            redraws += 1
            continue
        return sim, redraws


def _redraw_warning(row: ZooRow) -> str:
    trials = [k for k, r in enumerate(row.redraws) if r]
    return (
        f"{row.name}: the true robots of trials {trials} drawn at {row.error_position * 1e3:.3g} "
        f"mm / {row.error_orientation * 1e3:.3g} mrad did not assemble over the workspace: drawn "
        f"again {[row.redraws[k] for k in trials]} times (seeds + k * {REDRAW_SEED_STRIDE})"
    )


def _calibration(
    clm: ClosedLoopModel, poses: int, test_poses: int, trials: int, seed: int, admissible: str
) -> _Accuracy:
    """Simulate -> calibrate -> validate on held-out noise-free readings, ``trials`` times, in
    the error model ``admissible`` names."""
    pos, ori, nom, redrawn = [], [], [], []
    unknowns = held = -1
    for k in range(trials):
        sim, redraws = _true_robot(clm, poses + test_poses, seed + k, admissible)
        redrawn.append(redraws)
        train = sim.measurements.subset(slice(0, poses))
        truth = sim.truth_measurements.subset(slice(poses, poses + test_poses))
        result = cal.calibrate(clm, train, unknowns="identifiable", admissible=admissible)
        errors = cal.pose_errors(result.model, truth, result.device_M_base).summary()
        pos.append(float(errors.mean_position))
        ori.append(errors.mean_orientation)
        nom.append(cal.validate(clm, truth)[0].summary().mean_position)
        if k == 0:
            unknowns, held = result.unknowns.n, len(result.unknowns.held)
    return _Accuracy(
        unknowns,
        held,
        tuple(pos),
        float(np.mean(pos)),
        float(np.mean(ori)),
        float(np.mean(nom)),
        tuple(redrawn),
    )


def zoo_row(
    name: str,
    *,
    poses: int = 100,
    test_poses: int = 50,
    trials: int = 5,
    seed: int = 0,
    admissible: str = DEFAULT_ADMISSIBLE,
) -> ZooRow:
    """The zoo's figures of one mechanism of the library (see the module doc).

    Args:
        name: a name of :func:`prru_pin.library.mechanism_names` or of
            :func:`thirdparty_names`.
        poses: workspace poses of the rank study, and training poses of each calibration.
        test_poses: held-out poses per trial.
        trials: random true robots (trial k: ``simulate(..., seed=seed + k)``).
        seed: seed of the rank study's poses and of the first trial.
        admissible: the error model of a redundant closure system (``"auto"``,
            ``"components"``, ``"subspace"``: :func:`prru_pin.error_model.build_error_model`),
            for the counts and the calibrations.

    Returns:
        The row; a failure (a solver that does not converge, a model the package refuses, or a
        numerical failure its checks did not foresee: ``ValueError``) is recorded in ``error``
        with the figures computed before it, so one robot cannot hide the others.

    Raises:
        UnknownNameError: no such mechanism.
        InvalidValueError: ``admissible`` not one of the three.
    """
    if admissible not in ADMISSIBLE_MODES:  # before the row: not a failure of the robot
        raise InvalidValueError("admissible", admissible, f"one of {list(ADMISSIBLE_MODES)}")
    entry_name, description, load = _entry(name)
    fig: dict = {}  # filled step by step: a failure keeps what was computed before it
    try:
        clm = load(entry_name)
        kinds = [clm.joint_kind(n) for n in list(clm.model.names)[1:]]
        fig.update(
            revolute=kinds.count("revolute"),
            prismatic=kinds.count("prismatic"),
            actuated=len(clm.actuated_joints),
            closures=dict(Counter(c.type for c in clm.closures)),
            closure_rows=clm.n_constraints,
            literature=literature_counts(clm),
        )
        ws = sample_workspace(clm, poses, seed=seed)
        fig["redundant_rows"] = _redundant_rows(clm, ws.q[0])
        em = build_error_model(clm, admissible=admissible)
        fig.update(error_model=em.admissible, coupled=em.n_coupled)
        fig.update(parameters=em.n, formula=formula_count(em)[0])
        minimal = minimal_parameters(em)
        fig["analytic"] = minimal.n
        study = rank_study(em, ws.q, minimal)
        fig.update(numeric=study.numeric_rank, gap_decades=study.gap_decades)
        fig.update(zip(("error_position", "error_orientation"), error_draw(clm), strict=True))
        acc = _calibration(clm, poses, test_poses, trials, seed, admissible)
        fig.update(
            unknowns=acc.unknowns,
            held=acc.held,
            held_out_position=acc.position,
            held_out_orientation=acc.orientation,
            held_out_trials=acc.positions,
            nominal_position=acc.nominal,
            trials=trials,
            redraws=acc.redraws,
        )
    except PrruError as exc:
        fig["error"] = " ".join(str(exc).split())
    except ValueError as exc:  # a failure the package's checks did not foresee (LinAlgError, ...)
        fig["error"] = f"{type(exc).__name__}: {exc}"
    return ZooRow(entry_name, description, **fig)


def _entry(name: str) -> tuple[str, str, Callable[[str], ClosedLoopModel]]:
    """(name, description, loader) of a library mechanism or a third-party description."""
    if name.lower().startswith(THIRDPARTY_PREFIX):
        t = thirdparty(name)
        return t.name, t.description, load_thirdparty
    try:
        m = mechanism(name)
    except UnknownNameError:
        raise UnknownNameError("mechanism", name, mechanism_names() + thirdparty_names()) from None
    return m.name, m.description, load_mechanism


def build_zoo(
    names: tuple[str, ...] | None = None,
    *,
    poses: int = 100,
    test_poses: int = 50,
    trials: int = 5,
    seed: int = 0,
    thirdparty: bool = False,
    admissible: str = DEFAULT_ADMISSIBLE,
) -> Zoo:
    """The zoo table of some (default: all) mechanisms of the library.

    The reference (the 3-PRRU) is always computed, first: every ratio is to it.

    Args:
        names: mechanism names (case ignored; third-party names too), or None for
            :func:`mechanism_names`.
        poses, test_poses, trials, seed, admissible: see :func:`zoo_row`.
        thirdparty: add every third-party row (:func:`thirdparty_names`) after ``names``.

    Raises:
        UnknownNameError: a name that is neither in the library nor a third-party row.
    """
    wanted = mechanism_names() if names is None else tuple(_entry(n)[0] for n in names)
    wanted += thirdparty_names() if thirdparty else ()
    ordered = (REFERENCE, *[n for n in dict.fromkeys(wanted) if n != REFERENCE])
    rows = tuple(
        zoo_row(
            n, poses=poses, test_poses=test_poses, trials=trials, seed=seed, admissible=admissible
        )
        for n in ordered
    )
    return Zoo(rows, poses, test_poses, trials, seed, NOISE_POSITION, NOISE_ORIENTATION)


def _counts_row(zoo: Zoo, r: ZooRow) -> list[str]:
    closures = " ".join(f"{k}x{t}" for t, k in r.closures.items()) or "-"
    gap = "?" if r.numeric < 0 or r.analytic < 0 else f"{r.gap}" + (" (!)" if r.gap else "")
    ratio = zoo.ratio(r)
    mark = "" if ratio <= TARGET_RATIO or math.isnan(ratio) else " (!)"
    return [
        r.name,
        *(str(v) if v >= 0 else "?" for v in (r.revolute, r.prismatic)),
        closures,
        *(str(v) if v >= 0 else "?" for v in (r.closure_rows, r.redundant_rows, r.parameters)),
        *(str(v) if v >= 0 else "?" for v in (r.formula, r.analytic, r.numeric)),
        gap,
        _number(r.held_out_position * 1e6, ".2f"),
        _number(ratio, ".2f") + mark,
        _number(r.nominal_position * 1e3, ".3f"),
        f"{r.unknowns} ({r.held})" if r.unknowns >= 0 else "?",
    ]


def _number(value: float, spec: str) -> str:
    return "?" if math.isnan(value) else format(value, spec)


def _formula_cell(f: FormulaCount, numeric: int) -> str:
    if f.value is None:
        return f"- ({f.note})"
    verdict = "?" if numeric < 0 else ("holds" if f.holds(numeric) else "fails")
    return f"{f.terms} = {f.value} {verdict}"


def _table(rows: list[list[str]], header: list[str]) -> str:
    cells = [header, *rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def zoo_text(zoo: Zoo, *, warnings: bool = True) -> str:
    """The zoo as two text tables (counts and accuracy; the literature's formulas), then the
    warnings (one line each, :attr:`Zoo.warnings`) unless ``warnings`` is False."""
    header = [
        "robot", "r", "p", "closures", "rows", "redundant", "params", "4r+2p+6", "analytic",
        "numeric", "gap", "held-out [um]", f"x {REFERENCE}", "nominal [mm]", "unknowns (held)",
    ]  # fmt: skip
    counts = _table([_counts_row(zoo, r) for r in zoo.rows], header)
    names = [f.name for f in zoo.reference.literature]
    formulas = _table(
        [
            [r.name, str(r.numeric) if r.numeric >= 0 else "?"]
            + ([_formula_cell(f, r.numeric) for f in r.literature] or ["?"] * len(names))
            for r in zoo.rows
        ],
        ["robot", "numeric", *names],
    )
    legend = "; ".join(f"{f.name}: {f.expression}" for f in zoo.reference.literature)
    lines = [
        f"measure: pose; rank study over {zoo.poses} workspace poses; calibration: {zoo.poses} "
        f"training poses, {zoo.test_poses} held-out, {zoo.trials} true robots (seeds "
        f"{zoo.seed}..{zoo.seed + zoo.trials - 1}), noise {zoo.noise_position * 1e6:g} um / "
        f"{zoo.noise_orientation * 1e6:g} urad, unknowns='identifiable'; true robots' errors "
        f"{cal.ERROR_ORIENTATION * 1e3:g} mrad, {cal.ERROR_POSITION * 1e3:g} mm per "
        f"{REFERENCE_SIZE:g} m of the mechanism's size (at most {cal.ERROR_POSITION * 1e3:g} mm)",
        "",
        counts,
        "",
        f"formulas ({legend}); terms as written: R, P every revolute and prismatic joint, "
        "SS = C = SI = 0, E actuated, L = 2 frames, F closures, N0 = 0",
        "",
        formulas,
    ]
    if warnings:
        lines += [f"warning: {w}" for w in zoo.warnings]
    return "\n".join(lines)


__all__ = [
    "MAX_REDRAWS",
    "REDRAW_SEED_STRIDE",
    "REFERENCE",
    "REFERENCE_SIZE",
    "TARGET_RATIO",
    "THIRDPARTY",
    "THIRDPARTY_FOLDER",
    "THIRDPARTY_PREFIX",
    "ThirdParty",
    "Zoo",
    "ZooRow",
    "build_zoo",
    "error_draw",
    "load_thirdparty",
    "mechanism_size",
    "thirdparty",
    "thirdparty_names",
    "zoo_row",
    "zoo_text",
]
