"""Real calibration data sets, as published: the defaults against two baselines, held out.

For each set of ``tests/data/figaroh`` (FIGAROH examples, Apache-2.0; see its README) the data
rows are split deterministically in two halves (:data:`SPLITS`, ``--split``): ``even`` (rows 0,
2, 4, ... counted from the first data row train, the odd ones are held out; the default),
``odd`` (the other way round), ``blocks`` (rows in pairs: 0-1, 4-5, ... train, 2-3, 6-7, ... held
out: neighbouring rows, often near poses, fall in the same half) and ``random`` (a seeded random
half, seed 0). Four calibrations of the training half are scored on the held-out half:

(a) ``registration``: the nominal model (example-robot-data's URDF, as published) with a fitted
    registration: the device frame (6) and the marker points in the measured frame (3 each), or
    the tool frame (6) of a 6-D pose reading; no placement error.
(b) ``offsets``: (a) plus one offset per joint column of the file.
(c) ``full``: the package's full level with the default prior (``calibrate(..., level="full")``,
    the Python API), the fit the default chooses against;
(d) ``default``: ``prru-pin calibrate TRAIN.csv --urdf URDF --measured-frame LINK --out ...
    --report ...`` exactly (no other option), scored by ``prru-pin validate TEST.csv --urdf OUT
    --device REPORT --json`` (OUT names its measured frame); the table names the candidate it
    kept.

**The criterion** (the issue's): (d) no worse than (a) and than (b) on every set and split. The
held-out half resolves the difference of two calibrations only to the standard error of the
per-pose difference of their errors (the same held-out poses; TIAGo's 17: 0.2-0.7 mm, the size of
the differences themselves): a loss counts when it exceeds :data:`LOSS_STANDARD_ERRORS` of them.

(a) and (b) are plain least squares (scipy's Levenberg-Marquardt, to its minimum) on Pinocchio's
forward kinematics of the chain the file moves (every other joint locked at its neutral value),
written here so that they do not depend on the package they measure. The error of a point is
its distance from its prediction (each distinct marker of a pose; the tool frame's origin of a
6-D reading); the table gives the mean and the max over the held-out poses' points, as
``prru-pin validate`` does.

**Predicted against held-out accuracy.** (d)'s fit is also run through the Python API
(:func:`prru_pin.calibration.select_model` with its defaults: the CLI's fit, the same held-out
mean). Its covariance, at the noise the training residuals estimate, is propagated to each
held-out reading (:func:`prru_pin.calibration.accuracy.pose_jacobian`, the reading's own Jacobian
and, for a marker set, the identified points' columns): the per-axis variance of the model's
prediction at that pose. A held-out residual is that prediction's error plus the reading's own
noise, so the predicted held-out RMS per axis is ``sqrt(mean model variance + noise^2)``; it is
compared with the measured RMS per axis of the held-out residuals (each marker's x, y, z; the
rotation vector's components of a pose). The measured RMS's standard error comes from the
spread of the per-pose mean squares (poses are the independent units), and the robust std
``1.4826 MAD`` of the held-out components shows how much of the RMS a few poses carry; the kept
level's cross-validated RMS on the training rows (the model-size table's) is the data's own
estimate, model errors included, beside the covariance's (which counts the spread of the fitted
unknowns only, :mod:`prru_pin.calibration.accuracy`). The same
comparison on the simulated 3-PRRU (100 training poses, 100 held out) is the sanity check:
against the noise-free truth the predicted RMS is the model std alone.

Run: ``.venv/bin/python scripts/real_robots.py`` (``--keep DIR`` keeps the CLI's files;
``--split even|odd|blocks|random``, ``--swap`` for ``--split odd``, ``--split all`` for the four;
``--markdown`` prints the table as markdown, with the command that made it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.calibration.accuracy import pose_jacobian
from prru_pin.kinematics import solve_forward_kinematics_batch
from prru_pin.measures import Measurements
from prru_pin.model import locate_example_robot

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "figaroh"
CLI = Path(sys.executable).with_name("prru-pin")

#: A 6-D reading's orientation residual [rad] counts as this length [m] per radian: 1 mrad weighs
#: as 1 mm (the order of mocap and chessboard-camera noise).
ORIENTATION_LENGTH = 1.0


#: (d) loses to a baseline when its held-out mean exceeds the baseline's by more than this many
#: standard errors of the per-pose difference (the same held-out poses): a one-sided test at
#: about 2 % for a Gaussian mean; a smaller excess is not a measured loss (module doc).
LOSS_STANDARD_ERRORS = 2.0


def _split_rows(name: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(training, held-out) data-row indices of split ``name`` of ``n`` rows (:data:`SPLITS`)."""
    rows = np.arange(n)
    if name == "random":
        order = np.random.default_rng(0).permutation(n)
        half = (n + 1) // 2
        return np.sort(order[:half]), np.sort(order[half:])
    train = {"even": rows % 2 == 0, "odd": rows % 2 == 1, "blocks": (rows // 2) % 2 == 0}[name]
    return rows[train], rows[~train]


#: The splits of the data rows into a training and a held-out half, and what they are.
SPLITS = {
    "even": "even rows train, odd held out",
    "odd": "odd rows train, even held out",
    "blocks": "rows in pairs: 0-1, 4-5, ... train, 2-3, 6-7, ... held out",
    "random": "a seeded random half trains (seed 0), the rest held out",
}


@dataclass(frozen=True)
class DataSet:
    """A published data set and how it is calibrated.

    Attributes:
        name: short label of the table.
        csv: the file as published.
        urdf: the robot's description, relative to example-robot-data's ``robots`` folder.
        measured_frame: the link the readings see (the example's ``tool_frame``).
    """

    name: str
    csv: Path
    urdf: str
    measured_frame: str


SETS = (
    DataSet(
        "TIAGo arm, Qualisys, 4 markers",
        DATA / "tiago" / "qualysis_base_hand_calibration.csv",
        "tiago_description/robots/tiago.urdf",
        "wrist_ft_tool_link",
    ),
    DataSet(
        "UR10, 6-D pose (xyz + rpy)",
        DATA / "ur10" / "calibration.csv",
        "ur_description/urdf/ur10_robot.urdf",
        "wrist_3_link",
    ),
    DataSet(
        "TALOS left arm, 1 point",
        DATA / "talos" / "talos_left_arm_02_10_contact.csv",
        "talos_data/robots/talos_full_v2.urdf",
        "gripper_left_base_link",
    ),
)


@dataclass(frozen=True)
class Readings:
    """The rows of a file as the baselines read them.

    Attributes:
        joints: (m, nj) [m or rad] the joint columns, in ``names`` order.
        names: the joint columns (URDF joint names).
        points: (m, k, 3) [m] the distinct markers (a column set repeating another in every
            row counted once); for 6-D readings (k = 1) the measured frame's origin.
        rotations: (m, 3, 3) the measured frame's orientation of 6-D readings, or None.
    """

    joints: np.ndarray
    names: tuple[str, ...]
    points: np.ndarray
    rotations: np.ndarray | None

    @property
    def n(self) -> int:
        return len(self.joints)


@dataclass(frozen=True)
class Scores:
    """Held-out error of one calibration: mean and max over points [m], or why there is none;
    ``note``: what the calibration report says of the model size and the noise; ``per_pose``:
    (m,) [m] the mean point error of each held-out pose (None: not computed)."""

    mean: float = float("nan")
    max: float = float("nan")
    error: str | None = None
    note: str = ""
    per_pose: np.ndarray | None = None

    def text(self) -> str:
        if self.error is not None:
            return f"failed: {self.error}"
        return f"{self.mean * 1e3:7.3f} / {self.max * 1e3:7.3f}"


@dataclass(frozen=True)
class Row:
    """One data set's result on one split: poses in each half and the four scores.

    Attributes:
        data, split: the set and the split's name (:data:`SPLITS`).
        n_train, n_test: the poses of each half.
        registration, offsets, full, default: (a), (b), (c), (d) of the module doc; (d)'s
            ``per_pose`` from its Python API fit (``selection``: the CLI's same fit).
        kept: the candidate (d) kept (``selection.label``).
        selection: (d)'s fit through the Python API (:func:`default_fit`).
    """

    data: DataSet
    split: str
    n_train: int
    n_test: int
    registration: Scores
    offsets: Scores
    full: Scores
    default: Scores
    kept: str
    selection: cal.ModelSelection | None = None

    def loss(self, baseline: Scores) -> tuple[float, float]:
        """(d)'s held-out mean minus ``baseline``'s [m] and the standard error of that
        difference over the held-out poses (per-pose differences)."""
        if self.default.per_pose is None or baseline.per_pose is None:
            raise ValueError("no per-pose held-out errors to compare")
        d = self.default.per_pose - baseline.per_pose
        return float(self.default.mean - baseline.mean), float(d.std(ddof=1) / np.sqrt(len(d)))

    @property
    def passed(self) -> bool:
        """The issue's criterion: (d) loses neither to (a) nor to (b) by more than
        :data:`LOSS_STANDARD_ERRORS` standard errors of the paired difference."""
        if self.default.error is not None:
            return False
        losses = [self.loss(b) for b in (self.registration, self.offsets)]
        return all(gap <= LOSS_STANDARD_ERRORS * se for gap, se in losses)


def split_file(path: Path, folder: Path, split: str = "even") -> tuple[Path, Path]:
    """Write the training rows of ``split`` (:data:`SPLITS`) to ``train.csv`` and the held-out
    ones to ``test.csv`` (lines copied byte for byte, in file order, header first)."""
    header, *rows = path.read_text(encoding="utf-8").splitlines(keepends=True)
    rows = [r for r in rows if r.strip()]
    train_rows, test_rows = _split_rows(split, len(rows))
    train, test = folder / "train.csv", folder / "test.csv"
    train.write_text(header + "".join(rows[i] for i in train_rows), encoding="utf-8")
    test.write_text(header + "".join(rows[i] for i in test_rows), encoding="utf-8")
    return train, test


def read(path: Path, model: pin.Model) -> Readings:
    """The joint columns (the model's joint names) and the readings of a file."""
    header = path.read_text(encoding="utf-8").splitlines()[0].split(",")
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    col = {name: k for k, name in enumerate(header)}
    names = tuple(h for h in header if model.existJointName(h))
    joints = table[:, [col[n] for n in names]]
    k = 0
    while f"x{k + 1}" in col:
        k += 1
    xyz = np.stack([table[:, [col[f"{c}{i}"] for c in "xyz"]] for i in range(1, k + 1)], axis=1)
    if "phix1" in col:  # roll-pitch-yaw, pinocchio.rpy, as FIGAROH reads them
        rpy = table[:, [col[f"phi{c}1"] for c in "xyz"]]
        rotations = np.array([pin.rpy.rpyToMatrix(*a) for a in rpy])
        return Readings(joints, names, xyz[:, :1], rotations)
    distinct = [
        i for i in range(k) if not any(np.array_equal(xyz[:, i], xyz[:, j]) for j in range(i))
    ]
    return Readings(joints, names, xyz[:, distinct], None)


def chain_model(urdf: Path, names: tuple[str, ...]) -> pin.Model:
    """The URDF's model with every joint but ``names`` locked at its neutral value."""
    full = pin.buildModelFromUrdf(str(urdf))
    lock = [j for j in range(1, full.njoints) if full.names[j] not in names]
    return pin.buildReducedModel(full, lock, pin.neutral(full))


def _apply(M: pin.SE3, points: np.ndarray) -> np.ndarray:
    """(k, 3) points moved by M."""
    return points @ M.rotation.T + M.translation


def _kabsch(a: np.ndarray, b: np.ndarray) -> pin.SE3:
    """The rigid motion taking points a (m, 3) closest to points b (m, 3)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return pin.SE3(R, cb - R @ ca)


class Baseline:
    """Registration (and optionally joint offsets) fitted on a chain model's kinematics."""

    def __init__(self, model: pin.Model, frame: str, names: tuple[str, ...], offsets: bool):
        self.model, self.data = model, model.createData()
        self.frame = model.getFrameId(frame)
        self.idx_q = [model.joints[model.getJointId(n)].idx_q for n in names]
        self.offsets = offsets

    def _base_M_frame(self, joints: np.ndarray) -> list[pin.SE3]:
        out = []
        for row in joints:
            q = pin.neutral(self.model)
            q[self.idx_q] = row
            pin.framesForwardKinematics(self.model, self.data, q)
            out.append(self.data.oMf[self.frame].copy())
        return out

    def errors(self, x: np.ndarray, r: Readings) -> tuple[np.ndarray, np.ndarray]:
        """Residual vector of the fit and (m, k) point errors [m] of readings ``r``; ``x``: the
        device frame's twist (6), the tool frame's twist (6) or the points' offsets (3 k), then
        the joint offsets (nj) [m or rad] with ``offsets``."""
        device_M_base = pin.exp6(x[:6]) * self.device0
        tool = x[6 : 6 + self.n_tool]
        dq = x[6 + self.n_tool :] if self.offsets else np.zeros(len(self.idx_q))
        frames = self._base_M_frame(r.joints + dq)
        if r.rotations is not None:
            frame_M_tool = pin.exp6(tool) * self.tool0
            res, err = [], []
            for M, p, R in zip(frames, r.points[:, 0], r.rotations, strict=True):
                pred = device_M_base * M * frame_M_tool
                gap = p - pred.translation
                res.append(np.r_[gap, ORIENTATION_LENGTH * pin.log3(pred.rotation.T @ R)])
                err.append(np.linalg.norm(gap))
            return np.concatenate(res), np.array(err)[:, None]
        pts = self.points0 + tool.reshape(-1, 3)
        pred = np.stack([_apply(device_M_base * M, pts) for M in frames])
        gap = r.points - pred
        return gap.ravel(), np.linalg.norm(gap, axis=2)

    def fit(self, r: Readings) -> np.ndarray:
        """Fit on readings ``r``; start: the device frame registering the frame origins on the
        readings (Kabsch), the tool from the first row."""
        frames = self._base_M_frame(r.joints)
        origins = np.array([M.translation for M in frames])
        self.device0 = _kabsch(origins, r.points.mean(axis=1))
        if r.rotations is not None:
            first = pin.SE3(r.rotations[0], r.points[0, 0])
            self.tool0 = frames[0].inverse() * self.device0.inverse() * first
            self.n_tool = 6
        else:
            local = [
                _apply((self.device0 * M).inverse(), p)
                for M, p in zip(frames, r.points, strict=True)
            ]
            self.points0 = np.mean(local, axis=0)
            self.n_tool = self.points0.size
        x0 = np.zeros(6 + self.n_tool + (len(self.idx_q) if self.offsets else 0))
        sol = least_squares(lambda x: self.errors(x, r)[0], x0, method="lm", x_scale="jac")
        return sol.x


def score_baseline(model, data: DataSet, train: Readings, test: Readings, offsets: bool) -> Scores:
    fit = Baseline(model, data.measured_frame, train.names, offsets)
    err = fit.errors(fit.fit(train), test)[1]
    return Scores(float(err.mean()), float(err.max()), per_pose=err.mean(axis=1))


def _last_line(proc: subprocess.CompletedProcess) -> str:
    lines = (proc.stderr or proc.stdout).strip().splitlines()
    return f"exit {proc.returncode}: {lines[-1] if lines else '(no output)'}"


def commands(data: DataSet, urdf: str) -> tuple[list[str], list[str]]:
    """The two CLI calls of (c), run in the folder of ``train.csv`` and ``test.csv``."""
    link = ["--measured-frame", data.measured_frame]
    files = ["--out", "calibrated.urdf", "--report", "report.json"]
    calibrate = ["prru-pin", "calibrate", "train.csv", "--urdf", urdf, *link, *files]
    # the calibrated URDF names its measured frame (<measured_frame>: LINK, or a link the export
    # adds for the measured frame's own placement)
    validate = ["prru-pin", "validate", "test.csv", "--urdf", "calibrated.urdf"]
    return calibrate, [*validate, "--device", "report.json", "--json"]


def score_default(data: DataSet, folder: Path) -> Scores:
    """``prru-pin calibrate`` with its defaults on ``train.csv``, validated on ``test.csv``."""
    for name in ("calibrated.urdf", "report.json"):  # a kept folder's previous run
        (folder / name).unlink(missing_ok=True)
    for command in commands(data, str(locate_example_robot(data.urdf))):
        proc = subprocess.run([str(CLI), *command[1:]], capture_output=True, text=True, cwd=folder)
        if proc.returncode != 0:
            return Scores(error=f"{command[1]} {_last_line(proc)}")
    doc = json.loads(proc.stdout)
    return Scores(doc["mean_position"], doc["max_position"], note=_report_note(folder))


def _report_note(folder: Path) -> str:
    """The level kept and the noise estimate of ``report.json``, when it gives them."""
    details = json.loads((folder / "report.json").read_text(encoding="utf-8"))["details"]
    keys = ("level", "noise_estimate", "effective_unknowns")
    return "; ".join(f"{k} {details[k]}" for k in keys if details.get(k) is not None)


def _api_scores(clm: pp.ClosedLoopModel, result: cal.CalibrationResult, test_csv: Path) -> Scores:
    """Held-out scores of an API fit at ``test_csv`` (as ``prru-pin validate``'s)."""
    kind = result.unknowns.em.measure(result.params)
    test = pp.read_measurements(test_csv, clm)
    errors = cal.pose_errors(
        result.model, Measurements(test.actuators, test.values, kind), result.device_M_base
    )
    summary = errors.summary()
    return Scores(summary.mean_position, summary.max_position, per_pose=np.asarray(errors.position))


def evaluate(data: DataSet, folder: Path, split: str = "even") -> Row:
    """The four held-out scores of one data set on one split (the CLI's files written under
    ``folder``; :func:`split_file`)."""
    urdf = locate_example_robot(data.urdf)
    train_csv, test_csv = split_file(data.csv, folder, split)
    train = read(train_csv, pin.buildModelFromUrdf(str(urdf)))
    model = chain_model(urdf, train.names)
    test = read(test_csv, model)
    clm, selection = default_fit(data, train_csv)
    full = cal.calibrate(clm, pp.read_measurements(train_csv, clm), level="full")
    default = score_default(data, folder)
    api = _api_scores(clm, selection.result, test_csv)
    return Row(
        data,
        split,
        train.n,
        test.n,
        score_baseline(model, data, train, test, offsets=False),
        score_baseline(model, data, train, test, offsets=True),
        _api_scores(clm, full, test_csv),
        dataclasses.replace(default, per_pose=api.per_pose),
        selection.label,
        selection,
    )


#: Normal-consistent scale of the median absolute deviation (a Gaussian's std / its MAD).
MAD_SCALE = 1.4826


@dataclass(frozen=True)
class Accuracy:
    """Predicted and measured held-out RMS per axis of one residual unit (``"m"``, ``"rad"``).

    Attributes:
        unit: the unit [m] or [rad] of every figure.
        noise: the fit's noise estimate per axis (reduced chi-square 1 on the training rows).
        model_std: root of the mean over the held-out components of the model's predicted
            variance (the fit's covariance propagated to each reading).
        measured: RMS of the held-out residual components.
        measured_se: its standard error, from the spread of the per-pose mean squares.
        robust: ``MAD_SCALE * median(|residual component|)``.
        cross_validated: the kept level's cross-validated RMS per axis on the training rows
            (:class:`cal.LevelScore`), the data's own estimate of the held-out RMS.
        shared_se: the standard error of the measured RMS that the fit's own error, one draw
            shared by every held-out reading, adds (predicted from the covariance; the per-pose
            spread of ``measured_se`` cannot show it).
        noise_relative_se: the noise estimate's relative standard error, ``1 / sqrt(2 dof)``
            with ``dof`` the unit's training rows less their share of the effective unknowns.
        with_noise: False when the held-out readings are noise-free (a simulation's truth): the
            predicted RMS is then ``model_std`` alone.
    """

    unit: str
    noise: float
    model_std: float
    measured: float
    measured_se: float
    robust: float
    cross_validated: float
    shared_se: float
    noise_relative_se: float
    with_noise: bool = True

    @property
    def predicted(self) -> float:
        """Predicted held-out RMS per axis: ``sqrt(model_std^2 + noise^2)`` (model std alone
        against noise-free readings)."""
        return float(np.hypot(self.model_std, self.noise)) if self.with_noise else self.model_std

    @property
    def ratio(self) -> float:
        """Measured over predicted held-out RMS."""
        return self.measured / self.predicted

    @property
    def ratio_se(self) -> float:
        """Standard error of :attr:`ratio`: the measured RMS's (per pose and shared) and the
        prediction's through the noise estimate, in quadrature (relative)."""
        measured = np.hypot(self.measured_se, self.shared_se) / self.measured
        noise = (
            (self.noise / self.predicted) ** 2 * self.noise_relative_se if self.with_noise else 0
        )
        return float(self.ratio * np.hypot(measured, noise))

    def cells(self) -> list[str]:
        # a real robot's mm and mrad, a simulated tracker's um and urad
        scale = 1e3 if self.noise >= 1e-4 else 1e6
        shown = {"m": "um", "rad": "urad"}[self.unit] if scale > 1e3 else f"m{self.unit}"
        values = (self.noise, self.model_std, self.predicted)
        figures = [f"{v * scale:.3f}" for v in (*values, self.cross_validated)]
        figures.append(f"{self.measured * scale:.3f} +- {self.measured_se * scale:.3f}")
        figures.append(f"{self.robust * scale:.3f}")
        ratio = f"{self.ratio:.2f} +- {self.ratio_se:.2f}"
        return [shown, *figures, ratio]


def default_fit(data: DataSet, train_csv: Path) -> tuple[pp.ClosedLoopModel, cal.ModelSelection]:
    """(c)'s fit through the Python API: the model as the CLI loads it (``--urdf``,
    ``--measured-frame`` only), the file as it reads it, :func:`cal.select_model`'s defaults."""
    clm = pp.load_model(locate_example_robot(data.urdf), measured_frame=data.measured_frame)
    return clm, cal.select_model(clm, pp.read_measurements(train_csv, clm))


def reading_jacobians(result: cal.CalibrationResult, actuators: np.ndarray) -> np.ndarray:
    """(m, dim, k) d(predicted reading, as its residual components [m, rad]) / d x (the fit's
    unknowns) at actuators (m, n_act) [m or rad]: :func:`pose_jacobian`, then the kind's reading
    Jacobian, plus the identified marker points' columns."""
    cp = result.unknowns
    kind = cp.em.measure(result.params)
    out = []
    for fk in solve_forward_kinematics_batch(result.model, actuators):
        dMm = result.device_M_base * fk.oMplatform
        J = kind.reading_jacobian(dMm) @ pose_jacobian(result, fk.q, fk.oMplatform)
        # the points' columns: d residual / d point is minus d reading / d point
        J[:, : len(cp.indices)] -= cp.em.points_jacobian(kind, dMm, kind.predict(dMm))[
            :, cp.indices
        ]
        out.append(J)
    return np.array(out)


def reading_variance(result: cal.CalibrationResult, actuators: np.ndarray) -> np.ndarray:
    """(m, dim) [m^2, rad^2] variance of each component of the predicted reading at
    actuators (m, n_act) [m or rad]: the fit's covariance through :func:`reading_jacobians`.
    For one point or a pose, the position rows sum to ``predict_accuracy``'s ``point`` squared
    and the rotation rows to its ``orientation`` squared; for a marker set they are each
    marker's, where ``predict_accuracy`` gives their centroid's."""
    J = reading_jacobians(result, actuators)
    return np.einsum("mij,jk,mik->mi", J, result.covariance, J)


def held_out_residuals(result: cal.CalibrationResult, test: Measurements) -> np.ndarray:
    """(m, dim) [m, rad] measured minus predicted at held-out readings (the fitted points)."""
    kind = result.unknowns.em.measure(result.params)
    fks = solve_forward_kinematics_batch(result.model, test.actuators)
    return np.array(
        [
            kind.residual(result.device_M_base * fk.oMplatform, value)
            for fk, value in zip(fks, test.values, strict=True)
        ]
    )


def cross_validated(selection: cal.ModelSelection) -> dict[str, float]:
    """The kept level's cross-validated RMS per axis [m], [rad], per residual unit."""
    (kept,) = [row for row in selection.table if row.chosen]
    return {"m": kept.cv_rms_position, "rad": kept.cv_rms_orientation}


def compare_accuracy(
    result: cal.CalibrationResult,
    test: Measurements,
    with_noise: bool = True,
    cv: dict[str, float] | None = None,
) -> tuple[Accuracy, ...]:
    """Predicted and measured held-out RMS per axis of a fit, one per residual unit of the
    kind; ``cv``: the cross-validated RMS per unit (:func:`cross_validated`), NaN without."""
    cv = cv or {}
    units = np.array(result.unknowns.em.kind.residual_units)
    residuals = held_out_residuals(result, test)
    jacobians = reading_jacobians(result, test.actuators)
    C = result.covariance
    out = []
    # the training rows the effective unknowns use, as a fraction of them all
    dof_lost = result.effective_unknowns / (len(result.q) * units.size)
    for unit in dict.fromkeys(units):
        share = float(np.mean(units == unit))
        res = residuals[:, units == unit]
        J = jacobians[:, units == unit].reshape(res.size, -1)
        per_pose = np.mean(res**2, axis=1)
        rms = float(np.sqrt(per_pose.mean()))
        se = float(per_pose.std(ddof=1) / np.sqrt(len(per_pose)) / (2 * rms))
        # the fit's own error dx ~ N(0, C) is one draw shared by every held-out reading: the
        # mean square (dx^T M dx) / N, M = J^T J, has the variance 2 tr((M C)^2) / N^2
        MC = J.T @ J @ C
        model_var = float(np.trace(MC)) / res.size
        noise = result.noise_estimate[unit]
        predicted_ms = model_var + noise**2 if with_noise else model_var
        out.append(
            Accuracy(
                unit,
                noise,
                float(np.sqrt(model_var)),
                rms,
                se,
                float(MAD_SCALE * np.median(np.abs(res))),
                cv.get(unit, float("nan")),
                float(np.sqrt(2 * np.trace(MC @ MC)) / res.size / (2 * np.sqrt(predicted_ms))),
                float(1 / np.sqrt(2 * len(result.q) * units.size * share * (1 - dof_lost))),
                with_noise,
            )
        )
    return tuple(out)


@dataclass(frozen=True)
class AccuracyRow:
    """One data set's predicted and measured held-out accuracy of the default fit.

    Attributes:
        name: the set.
        level: the level the default fit kept.
        mean: held-out mean point error [m] of the API fit (as ``prru-pin validate``'s).
        figures: per residual unit, the comparison.
    """

    name: str
    level: str
    mean: float
    figures: tuple[Accuracy, ...]


def evaluate_accuracy(
    data: DataSet, folder: Path, selection: cal.ModelSelection | None = None
) -> AccuracyRow:
    """The API's default fit on ``folder/train.csv`` against ``folder/test.csv`` (the split of
    :func:`evaluate`; ``selection``: that fit, :attr:`Row.selection`, else fitted again)."""
    if selection is None:
        clm, selection = default_fit(data, folder / "train.csv")
    else:
        clm = pp.load_model(locate_example_robot(data.urdf), measured_frame=data.measured_frame)
    result = selection.result
    kind = result.unknowns.em.measure(result.params)
    test = pp.read_measurements(folder / "test.csv", clm)
    test = Measurements(test.actuators, test.values, kind)
    mean = cal.pose_errors(result.model, test, result.device_M_base).summary().mean_position
    figures = compare_accuracy(result, test, cv=cross_validated(selection))
    return AccuracyRow(data.name, selection.level, mean, figures)


def simulated_accuracy(n_train: int = 100, seed: int = 5) -> tuple[AccuracyRow, AccuracyRow]:
    """The sanity check: the shipped 3-PRRU, ``2 n_train`` simulated pose readings (the default
    errors and noise), the default fit on the first half, held out on the second against the
    noise-free truth and against the noisy readings."""
    clm = pp.load_model()
    sim = cal.simulate(clm, 2 * n_train, seed=seed)
    train, test = np.arange(n_train), np.arange(n_train, 2 * n_train)
    selection = cal.select_model(clm, sim.measurements.subset(train))
    result = selection.result
    rows = []
    for label, readings, noisy in (
        ("3-PRRU sim, truth", sim.truth_measurements, False),
        ("3-PRRU sim, noisy", sim.measurements, True),
    ):
        held = readings.subset(test)
        mean = cal.pose_errors(result.model, held, result.device_M_base).summary().mean_position
        figures = compare_accuracy(result, held, noisy, cross_validated(selection))
        rows.append(AccuracyRow(label, selection.level, mean, figures))
    return rows[0], rows[1]


def print_accuracy(rows: list[AccuracyRow]) -> None:
    """The table of predicted against measured held-out RMS per axis."""
    print()
    print("default fit, held-out RMS per axis: predicted sqrt(model std^2 + noise^2) against")
    print("measured (+- its standard error over poses); CV: the kept level's cross-validated")
    print("RMS on the training rows; robust: 1.4826 MAD of the held-out components; the ratio's")
    print("+-: the measured RMS's (per pose and the fit's own error's, shared by every pose) and")
    print("the noise estimate's")
    header = ["set", "level", "unit", "noise est.", "model std", "predicted", "CV", "measured"]
    header += ["robust", "measured/predicted"]
    table = [header]
    for row in rows:
        for k, fig in enumerate(row.figures):
            first = [row.name, row.level] if k == 0 else ["", ""]
            table.append([*first, *fig.cells()])
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    for r in table:
        print(
            "  ".join(
                f"{c:<{w}}" if i < 3 else f"{c:>{w}}"
                for i, (c, w) in enumerate(zip(r, widths, strict=True))
            )
        )
    print("(truth: noise-free held-out readings, predicted = model std alone; CV is against")
    print("the noisy training readings)")


def _cells(r: Row) -> list[str]:
    """The table's cells of one row: set, split, poses, the four means [mm], the kept candidate,
    and the verdict with (d)'s excess over each baseline in its paired standard errors."""
    means = [f"{x.mean * 1e3:.3f}" for x in (r.registration, r.offsets, r.full)]
    if r.default.error is not None:
        return [r.data.name, r.split, f"{r.n_train}/{r.n_test}", *means, "-", "-", r.default.text()]
    gaps = [r.loss(b) for b in (r.registration, r.offsets)]
    sigmas = "; ".join(
        f"{gap * 1e3:+.3f} = {gap / se:+.1f} SE vs {name}"
        for (gap, se), name in zip(gaps, ("(a)", "(b)"), strict=True)
    )
    verdict = f"{'yes' if r.passed else 'no'} ({sigmas})"
    default = f"{r.default.mean * 1e3:.3f}"
    return [r.data.name, r.split, f"{r.n_train}/{r.n_test}", *means, default, r.kept, verdict]


HEADER = [
    "data set",
    "split",
    "train/test",
    "(a) registration",
    "(b) offsets",
    "(c) full",
    "(d) default",
    "kept",
    f"(d) no worse than (a), (b) (within {LOSS_STANDARD_ERRORS:g} paired SE)",
]


def print_table(rows: list[Row], markdown: bool, command: str) -> None:
    """The held-out means [mm] of every set and split, plain or as markdown."""
    table = [HEADER, *(_cells(r) for r in rows)]
    print(f"held-out mean point error [mm] (made by: {command})")
    if markdown:
        print("| " + " | ".join(HEADER) + " |")
        print("|" + "|".join(" --- " for _ in HEADER) + "|")
        for cells in table[1:]:
            print("| " + " | ".join(cells) + " |")
        return
    widths = [max(len(t[i]) for t in table) for i in range(len(HEADER))]
    for cells in table:
        print("  ".join(f"{c:<{w}}" for c, w in zip(cells, widths, strict=True)).rstrip())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="folder to keep the split files and outputs in")
    parser.add_argument(
        "--split", choices=[*SPLITS, "all"], default="even", help="the split (module doc)"
    )
    parser.add_argument("--swap", action="store_true", help="--split odd")
    parser.add_argument("--markdown", action="store_true", help="the table as markdown")
    args = parser.parse_args(argv)
    splits = list(SPLITS) if args.split == "all" else ["odd" if args.swap else args.split]
    command = "python scripts/real_robots.py " + " ".join(sys.argv[1:] if argv is None else argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        rows, accuracy = [], []
        for split in splits:
            for data in SETS:
                folder = root / split / data.csv.parent.name
                folder.mkdir(parents=True, exist_ok=True)
                rows.append(evaluate(data, folder, split))
                accuracy.append(evaluate_accuracy(data, folder, rows[-1].selection))
    for split in splits:
        print(f"split {split}: {SPLITS[split]}")
    print_table(rows, args.markdown, command.strip())
    print("(d), in a folder holding the split as train.csv and test.csv (ERD: example-robot-data's")
    print("robots folder, prru_pin.model.locate_example_robot):")
    for data in SETS:
        for cli_command in commands(data, f"ERD/{data.urdf}"):
            print("  " + " ".join(cli_command))
    for r in rows:
        if r.default.note:
            print(f"(d) {r.data.name}, {r.split}: {r.default.note}")
    for r, a in zip(rows, accuracy, strict=True):
        print(
            f"(d) {r.data.name}, {r.split}: held-out mean {a.mean * 1e3:.3f} mm by the Python API"
        )
    print_accuracy([*accuracy, *simulated_accuracy()])


if __name__ == "__main__":
    main()
