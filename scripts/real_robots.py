"""Real calibration data sets, as published: the defaults against two baselines, held out.

For each set of ``tests/data/figaroh`` (FIGAROH examples, Apache-2.0; see its README) the data
rows are split deterministically: even rows (0, 2, 4, ... counted from the first data row) train,
odd rows are held out. Three calibrations of the training half are scored on the held-out half:

(a) ``registration``: the nominal model (example-robot-data's URDF, as published) with a fitted
    registration: the device frame (6) and the marker points in the measured frame (3 each), or
    the tool frame (6) of a 6-D pose reading; no placement error.
(b) ``offsets``: (a) plus one offset per joint column of the file.
(c) ``default``: ``prru-pin calibrate TRAIN.csv --urdf URDF --measured-frame LINK --out ...
    --report ...`` exactly (no other option), scored by ``prru-pin validate TEST.csv --urdf OUT
    --device REPORT --json`` (OUT names its measured frame).

(a) and (b) are plain least squares (scipy's Levenberg-Marquardt, to its minimum) on Pinocchio's
forward kinematics of the chain the file moves (every other joint locked at its neutral value),
written here so that they do not depend on the package they measure. The error of a point is
its distance from its prediction (each distinct marker of a pose; the tool frame's origin of a
6-D reading); the table gives the mean and the max over the held-out poses' points, as
``prru-pin validate`` does.

Run: ``.venv/bin/python scripts/real_robots.py`` (``--keep DIR`` keeps the CLI's files).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from prru_pin.model import locate_example_robot

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "figaroh"
CLI = Path(sys.executable).with_name("prru-pin")

#: A 6-D reading's orientation residual [rad] counts as this length [m] per radian: 1 mrad weighs
#: as 1 mm (the order of mocap and chessboard-camera noise).
ORIENTATION_LENGTH = 1.0


#: (c) passes when its held-out mean is at most this factor times (b)'s. Both are scored on the
#: same held-out poses; 5 % is a small part of what a half of 11-31 poses resolves (TIAGo: the
#: standard error of (b)'s mean is 17 %, leaving out one held-out pose moves it by up to 15 %).
OFFSETS_TOLERANCE = 1.05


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
    ``note``: what the calibration report says of the model size and the noise."""

    mean: float = float("nan")
    max: float = float("nan")
    error: str | None = None
    note: str = ""

    def text(self) -> str:
        if self.error is not None:
            return f"failed: {self.error}"
        return f"{self.mean * 1e3:7.3f} / {self.max * 1e3:7.3f}"


@dataclass(frozen=True)
class Row:
    """One data set's result: poses in each half and the three scores."""

    data: DataSet
    n_train: int
    n_test: int
    registration: Scores
    offsets: Scores
    default: Scores

    @property
    def passed(self) -> bool:
        """The issue's criterion: (c) below (a) and within :data:`OFFSETS_TOLERANCE` of (b)."""
        c = self.default.mean
        return c < self.registration.mean and c <= OFFSETS_TOLERANCE * self.offsets.mean


def split_file(path: Path, folder: Path) -> tuple[Path, Path]:
    """Write the even data rows to ``train.csv`` and the odd ones to ``test.csv`` (lines copied
    byte for byte, header first)."""
    header, *rows = path.read_text(encoding="utf-8").splitlines(keepends=True)
    rows = [r for r in rows if r.strip()]
    train, test = folder / "train.csv", folder / "test.csv"
    train.write_text(header + "".join(rows[0::2]), encoding="utf-8")
    test.write_text(header + "".join(rows[1::2]), encoding="utf-8")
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
    return Scores(float(err.mean()), float(err.max()))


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


def evaluate(data: DataSet, folder: Path) -> Row:
    """The three held-out scores of one data set (the CLI's files written under ``folder``)."""
    urdf = locate_example_robot(data.urdf)
    train_csv, test_csv = split_file(data.csv, folder)
    train = read(train_csv, pin.buildModelFromUrdf(str(urdf)))
    model = chain_model(urdf, train.names)
    test = read(test_csv, model)
    return Row(
        data,
        train.n,
        test.n,
        score_baseline(model, data, train, test, offsets=False),
        score_baseline(model, data, train, test, offsets=True),
        score_default(data, folder),
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="folder to keep the split files and outputs in")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        rows = []
        for data in SETS:
            folder = root / data.csv.parent.name
            folder.mkdir(parents=True, exist_ok=True)
            rows.append(evaluate(data, folder))
    print("held-out error [mm], mean / max over points; even rows train, odd rows held out")
    width = max(len(r.data.name) for r in rows)
    head = f"{'data set':<{width}}  train/test  {'(a) registration':>17}  {'(b) offsets':>17}"
    print(f"{head}  {'(c) default':>17}  (c) < (a), <= {OFFSETS_TOLERANCE} (b)")
    for r in rows:
        cells = [r.registration.text(), r.offsets.text()]
        verdict = "yes" if r.passed else "no"
        if r.default.error is None:
            cells.append(r.default.text())
        else:
            verdict = r.default.text()
        cells_text = "  ".join(f"{c:>17}" for c in cells)
        print(f"{r.data.name:<{width}}  {r.n_train:5d}/{r.n_test:<4d}  {cells_text}  {verdict}")
    print("(c), in a folder holding the split as train.csv and test.csv (ERD: example-robot-data's")
    print("robots folder, prru_pin.model.locate_example_robot):")
    for data in SETS:
        for command in commands(data, f"ERD/{data.urdf}"):
            print("  " + " ".join(command))
    for r in rows:
        if r.default.note:
            print(f"(c) {r.data.name}: {r.default.note}")


if __name__ == "__main__":
    main()
