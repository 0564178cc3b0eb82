"""The whole calibration on a simulated robot: the main job behind ``prru-pin demo``.

1. A true robot: the nominal 3-PRRU with every joint placement perturbed (1 mm, 1 mrad per
   component), a laser tracker standing somewhere (unknown device frame), 10 um / 20 urad noise.
2. Calibration poses chosen from a workspace pool by D-optimality; held-out poses drawn at random.
3. CMC calibration (pose measurements, and position-only with a reflector), conventional
   calibration (IK-based, ideal joints), validation on the held-out poses against the noise-free
   truth in the device frame, compensation of task targets on the true robot.
4. Plots, calibrated URDF, report (JSON, and the HTML report of the CMC calibration with its
   predicted accuracy at the held-out poses); then a Monte Carlo over random true robots.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import calibration as cal
from .calibration.report import run_record
from .error_model import build_error_model, stacked_jacobian
from .exceptions import OutputExistsError
from .formats.measurements import write_json, write_measurements
from .formats.urdf import write_urdf
from .html_report import check_html_dependencies, report_html
from .identifiability import minimal_parameters
from .kinematics import (
    WorkspaceSamples,
    pose_components,
    sample_workspace,
    solve_forward_kinematics_batch,
)
from .loading import load_model
from .measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements
from .model import ClosedLoopModel
from .outputs import write_outputs
from .provenance import provenance

#: Reflector of the position-only run, in the platform frame [m]: off-centre so that platform
#: tilts move it sideways (a reflector at the centre moves almost on a vertical line).
DEMO_REFLECTOR = (0.12, 0.05, 0.03)
_OUTPUTS = (
    "measurements.csv",
    "truth.json",
    "calibrated_cmc.urdf",
    "calibrated_conventional.urdf",
    "report.json",
    "report.html",
    "errors_per_pose.png",
    "singular_values.png",
    "monte_carlo.png",
)


def _progress(enabled: bool, total: int, desc: str):
    from tqdm import tqdm  # type: ignore[import-untyped]  # the [demo] extra, on demand

    return tqdm(total=total, desc=desc, disable=not enabled, file=sys.stderr, leave=False)


def _row(name: str, errors: cal.PoseErrors) -> dict:
    return {"model": name, **errors.summary().to_dict()}


def _check_outputs(out: Path, force: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    if not force:
        existing = [str(out / f) for f in _OUTPUTS if (out / f).exists()]
        if existing:
            raise OutputExistsError(existing[0])


@dataclass(frozen=True)
class _Experiment:
    """The simulated experiment: pools, truth, training and held-out rows."""

    ws: WorkspaceSamples
    sim: cal.Simulation
    train_idx: np.ndarray
    test_idx: np.ndarray

    @property
    def train(self) -> Measurements:
        return self.sim.measurements.subset(self.train_idx)

    @property
    def test_truth(self) -> Measurements:
        """The held-out rows without noise (the validation reference)."""
        return self.sim.truth_measurements.subset(self.test_idx)


def _experiment(clm: ClosedLoopModel, seed: int, n_train: int, n_test: int, pool: int):
    ws = sample_workspace(clm, pool + n_test, seed=seed)
    sim = cal.simulate(clm, seed=seed, actuators=ws.actuators)
    train_idx = cal.select_poses(clm, ws.q[:pool], n_train)
    return _Experiment(ws, sim, train_idx, np.arange(pool, pool + n_test))


def _position_only(clm: ClosedLoopModel, ex: _Experiment, seed: int):
    """CMC calibration from one reflector's positions on the same robot and poses."""
    sim_pos = cal.simulate(
        clm,
        seed=seed + 1000,
        actuators=ex.ws.actuators,
        measure="position",
        reflector=DEMO_REFLECTOR,
        truth=ex.sim.truth,
        device_M_base=ex.sim.device_M_base,
    )
    result = cal.calibrate(clm, sim_pos.measurements.subset(ex.train_idx))
    return result, sim_pos.truth_measurements.subset(ex.test_idx)


def _compensation(clm, ex: _Experiment, models) -> tuple[int, dict]:
    """Task targets reachable by the nominal model, commanded by each model on the truth.

    The held-out actuators are pulled 20 % towards home first: a target reached by the nominal
    model at an actuator limit can need a command beyond it on the true or a calibrated robot.
    """
    home = clm.q_home[clm.actuated_idx]
    comp_act = home + 0.8 * (ex.test_truth.actuators[:30] - home)
    targets = np.array(
        [
            pose_components(f.oMplatform)[[2, 3, 4]]
            for f in solve_forward_kinematics_batch(clm, comp_act)
        ]
    )
    comp = {}
    for name, model, dMb in models:
        c = cal.compensate(
            model, ex.sim.truth, targets, device_M_model=dMb, device_M_truth=ex.sim.device_M_base
        )
        tilt = np.linalg.norm(c.task_errors[:, 1:], axis=1)
        comp[name] = {
            "mean_abs_z": float(np.mean(np.abs(c.task_errors[:, 0]))),
            "max_abs_z": float(np.max(np.abs(c.task_errors[:, 0]))),
            "mean_abs_tilt": float(np.mean(tilt)),
            "max_abs_tilt": float(np.max(tilt)),
        }
    return len(targets), comp


def _write_outputs(out: Path, clm, ex: _Experiment, cmc, conv, errors) -> list[str]:
    """The demo's files but the report and the Monte Carlo plot; returns their names."""
    write_measurements(out / "measurements.csv", ex.sim.measurements, force=True)
    write_json(out / "truth.json", cal.TruthReport.of(ex.sim).to_dict(), force=True)
    write_urdf(cmc.model, out / "calibrated_cmc.urdf", force=True)
    write_urdf(conv.model, out / "calibrated_conventional.urdf", force=True)
    em = build_error_model(clm)
    sv = np.linalg.svd(stacked_jacobian(em, ex.ws.q[ex.train_idx]), compute_uv=False)
    _plot_errors(out / "errors_per_pose.png", *errors)
    _plot_singular_values(out / "singular_values.png", sv, em.n, minimal_parameters(em).n)
    return [f for f in _OUTPUTS if f not in ("monte_carlo.png", "report.json", "report.html")]


def _write_html(
    out: Path,
    clm: ClosedLoopModel,
    ex: _Experiment,
    cmc: cal.CalibrationResult,
    argv: Sequence[str] | None,
) -> None:
    """The HTML report of the demo's CMC calibration, as ``calibrate --html`` writes it: the
    training rows, the predicted accuracy at the held-out poses."""
    accuracy = cal.predict_accuracy(cmc, ex.test_truth.actuators)
    urdf = Path(clm.source)
    payload = {
        **cal.cmc_report(cmc, ex.train, accuracy).to_dict(),
        "urdf_out": str(out / "calibrated_cmc.urdf"),
        **run_record(clm, cmc, ex.train, accuracy=accuracy),
        "provenance": provenance(
            sys.argv if argv is None else argv, {"urdf": urdf if urdf.is_file() else None}
        ),
    }
    write_outputs({out / "report.html": report_html(payload)}, force=True)


def _report_without_parameters(report: cal.CalibrationReport) -> dict:
    return {k: v for k, v in report.to_dict().items() if k != "parameters"}


def run_demo(
    out: Path | str = "demo_out",
    *,
    urdf: Path | str | None = None,
    seed: int = 1,
    n_train: int = 100,
    n_test: int = 100,
    pool: int = 400,
    trials: int = 20,
    force: bool = False,
    progress: bool = True,
    argv: Sequence[str] | None = None,
) -> tuple[dict, str]:
    """Run the demo; returns (report payload, printed text). See the module doc.

    ``urdf`` is the robot (None: the shipped 3-PRRU); the payload's ``outputs`` lists the files
    this run wrote (``report.json`` and ``report.html`` included). ``argv``: the command line
    the HTML report's provenance records (None: ``sys.argv``).

    Raises:
        InvalidValueError: plotly (the ``[report]`` extra, in ``[demo]``) is missing; checked
            before any work.
        OutputExistsError: an output exists and ``force`` is false.
    """
    out = Path(out)
    check_html_dependencies()
    _check_outputs(out, force)
    t_start = time.perf_counter()
    clm = load_model(urdf)
    steps = _progress(progress, 5, "demo")
    ex = _experiment(clm, seed, n_train, n_test, pool)
    steps.update()
    cmc = cal.calibrate(clm, ex.train)
    conv = cal.calibrate_conventional(clm, ex.train)
    cmc_pos, truth_pos = _position_only(clm, ex, seed)
    steps.update()
    # validation on held-out poses against the noise-free truth (device frame)
    truth = ex.test_truth
    nominal_known = cal.pose_errors(clm, truth, ex.sim.device_M_base)
    nominal_fitted = cal.pose_errors(clm, truth, cal.initial_registration(clm, ex.train))
    conv_err = cal.pose_errors(conv.model, truth, conv.device_M_base)
    cmc_err = cal.pose_errors(cmc.model, truth, cmc.device_M_base)
    rows = [
        _row("nominal (true device frame)", nominal_known),
        _row("nominal (registration fitted)", nominal_fitted),
        _row("conventional", conv_err),
        _row("CMC", cmc_err),
        _row(
            "CMC, position only", cal.pose_errors(cmc_pos.model, truth_pos, cmc_pos.device_M_base)
        ),
    ]
    held_out = ex.sim.measurements.subset(ex.test_idx)
    cmc_vs_meas = cal.pose_errors(cmc.model, held_out, cmc.device_M_base)
    steps.update()
    n_targets, comp = _compensation(
        clm,
        ex,
        (
            ("nominal", clm, cmc.device_M_base),
            ("conventional", conv.model, conv.device_M_base),
            ("CMC", cmc.model, cmc.device_M_base),
        ),
    )
    steps.update()
    written = _write_outputs(out, clm, ex, cmc, conv, (nominal_known, conv_err, cmc_err))
    _write_html(out, clm, ex, cmc, argv)
    written.append("report.html")
    steps.update()
    steps.close()

    mc = monte_carlo(clm, trials, seed=seed + 1, progress=progress) if trials > 0 else []
    if mc:
        _plot_monte_carlo(out / "monte_carlo.png", mc)
        written.append("monte_carlo.png")
    payload = {
        "seed": seed,
        "train_poses": n_train,
        "test_poses": n_test,
        "noise": {"position": NOISE_POSITION, "orientation": NOISE_ORIENTATION},
        "errors": {"position": cal.ERROR_POSITION, "orientation": cal.ERROR_ORIENTATION},
        "held_out_vs_truth": rows,
        "cmc_vs_measured": cmc_vs_meas.summary().to_dict(),
        "cmc": _report_without_parameters(cal.cmc_report(cmc, ex.train)),
        "conventional": _report_without_parameters(cal.conventional_report(conv, ex.train)),
        "compensation_targets": n_targets,
        "compensation_task_errors": comp,
        "monte_carlo": _summarise_monte_carlo(mc),
        "paper": {
            "uncalibrated_mean_position": 4.60e-3,
            "calibrated_mean_position": 1.93e-5,
            "uncalibrated_mean_orientation": 1.18e-2,
        },
        "seconds": time.perf_counter() - t_start,
        # this run's files only: a monte_carlo.png left by an earlier run (force) is not listed
        "outputs": [str(out / f) for f in [*written, "report.json"]],
    }
    write_json(out / "report.json", payload, force=True)
    return payload, format_report(payload)


def _md_table(header: tuple[str, ...], rows: list[list[str]]) -> list[str]:
    """Markdown table lines whose columns line up in plain text too (first column left-aligned)."""
    widths = [max(len(c) for c in col) for col in zip(header, *rows, strict=True)]

    def line(cells):
        padded = [
            c.ljust(w) if k == 0 else c.rjust(w)
            for k, (c, w) in enumerate(zip(cells, widths, strict=True))
        ]
        return "| " + " | ".join(padded) + " |"

    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return [line(header), rule] + [line(r) for r in rows]


def _ori_cells(r: dict) -> list[str]:
    o, om = r["mean_orientation"], r["max_orientation"]
    if o is None or not math.isfinite(o):  # position-only data (NaN, or null after JSON)
        return ["-", "-"]
    return [f"{o * 1e3:.4f}", f"{om * 1e3:.4f}"]


_COMPENSATION_KEYS = ("mean_abs_z", "max_abs_z", "mean_abs_tilt", "max_abs_tilt")


def format_report(p: dict) -> str:
    """The demo's printed text (Markdown tables)."""
    lines = [
        f"Held-out poses ({p['test_poses']}), errors against the noise-free truth in the device frame "
        f"(training: {p['train_poses']} D-optimal poses, noise {p['noise']['position'] * 1e6:.0f} um / "
        f"{p['noise']['orientation'] * 1e6:.0f} urad):",
        "",
    ]
    lines += _md_table(
        ("model", "mean pos [mm]", "max pos [mm]", "mean ori [mrad]", "max ori [mrad]"),
        [
            [
                r["model"],
                f"{r['mean_position'] * 1e3:.4f}",
                f"{r['max_position'] * 1e3:.4f}",
                *_ori_cells(r),
            ]
            for r in p["held_out_vs_truth"]
        ],
    )
    lines += [
        "",
        "Paper (Kong et al. 2021, experiment): mean position 4.60 mm -> 0.0193 mm, "
        "mean orientation 11.8 mrad -> (not in our copy).",
        f"CMC: {p['cmc']['n_unknowns']} unknowns, {p['cmc']['fit']['iterations']} LM iterations, "
        f"{p['cmc']['fit']['seconds']:.2f} s; conventional: {p['conventional']['n_unknowns']} "
        f"unknowns, actuator residual rms "
        f"{p['conventional']['details']['rms_actuator_residual'] * 1e6:.2f} um.",
        "",
        f"Compensation on the true robot ({p['compensation_targets']} task targets z, rx, ry): "
        "achieved minus target",
        "",
    ]
    lines += _md_table(
        (
            "commands from",
            "mean abs z [um]",
            "max abs z [um]",
            "mean tilt [urad]",
            "max tilt [urad]",
        ),
        [
            [name] + [f"{c[k] * 1e6:.2f}" for k in _COMPENSATION_KEYS]
            for name, c in p["compensation_task_errors"].items()
        ],
    )
    mc = p["monte_carlo"]
    if mc:
        lines += [
            "",
            f"Monte Carlo over {mc['trials']} random true robots (median [min, max] of the held-out "
            "mean position error, mm):",
            "",
        ]
        for name, s in mc["mean_position"].items():
            lines.append(
                f"- {name}: {s['median'] * 1e3:.4f} [{s['min'] * 1e3:.4f}, {s['max'] * 1e3:.4f}]"
            )
        lines.append(
            f"- CMC better than conventional in {mc['cmc_better_than_conventional']} of {mc['trials']} trials"
        )
    lines += ["", f"outputs: {', '.join(p['outputs'])}", f"total {p['seconds']:.1f} s"]
    return "\n".join(lines)


def monte_carlo(
    clm, trials: int, *, seed: int = 0, n_train: int = 100, n_test: int = 50, progress: bool = True
) -> list[dict]:
    """Calibrate ``trials`` random true robots with both models; held-out errors vs truth."""
    results = []
    bar = _progress(progress, trials, "Monte Carlo")
    for t in range(trials):
        s = seed * 1000 + t
        ws = sample_workspace(clm, n_train + n_test, seed=s)
        sim = cal.simulate(clm, seed=s, actuators=ws.actuators)
        train = sim.measurements.subset(np.arange(n_train))
        truth = sim.truth_measurements.subset(np.arange(n_train, n_train + n_test))
        cmc = cal.calibrate(clm, train)
        conv = cal.calibrate_conventional(clm, train)
        results.append(
            {
                "seed": s,
                "nominal": cal.pose_errors(clm, truth, sim.device_M_base).summary().to_dict(),
                "conventional": cal.pose_errors(conv.model, truth, conv.device_M_base)
                .summary()
                .to_dict(),
                "CMC": cal.pose_errors(cmc.model, truth, cmc.device_M_base).summary().to_dict(),
                "cmc_seconds": cmc.fit.seconds,
            }
        )
        bar.update()
    bar.close()
    return results


def _summarise_monte_carlo(mc: list[dict]) -> dict:
    if not mc:
        return {}
    out: dict = {"trials": len(mc), "mean_position": {}, "mean_orientation": {}}
    for name in ("nominal", "conventional", "CMC"):
        for key in ("mean_position", "mean_orientation"):
            v = np.array([r[name][key] for r in mc])
            out[key][name] = {
                "median": float(np.median(v)),
                "min": float(v.min()),
                "max": float(v.max()),
            }
    out["cmc_better_than_conventional"] = int(
        sum(r["CMC"]["mean_position"] < r["conventional"]["mean_position"] for r in mc)
    )
    out["cmc_seconds_median"] = float(np.median([r["cmc_seconds"] for r in mc]))
    return out


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plot_errors(path: Path, nominal, conventional, cmc) -> None:
    plt = _figure()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    k = np.arange(len(cmc.position))
    for name, e, style in (
        ("nominal", nominal, "o-"),
        ("conventional", conventional, "s-"),
        ("CMC", cmc, "^-"),
    ):
        axes[0].semilogy(k, e.position * 1e3, style, ms=3, lw=0.8, label=name)
        axes[1].semilogy(k, e.orientation * 1e3, style, ms=3, lw=0.8, label=name)
    axes[0].set_ylabel("position error [mm]")
    axes[1].set_ylabel("orientation error [mrad]")
    axes[1].set_xlabel("held-out pose")
    axes[0].legend()
    axes[0].set_title("Per-pose error against the noise-free truth")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_singular_values(
    path: Path, sv: np.ndarray, n_parameters: int, n_identifiable: int
) -> None:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.semilogy(np.arange(1, len(sv) + 1), sv, ".-")
    ax.axvline(n_identifiable + 0.5, color="gray", ls="--", lw=0.8)
    ax.set_xlabel("index")
    ax.set_ylabel("singular value (SI units)")
    ax.set_title(
        f"Identification Jacobian of all {n_parameters} parameters over the calibration poses "
        f"({n_identifiable} identifiable)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_monte_carlo(path: Path, mc: list[dict]) -> None:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7, 4))
    names = ("nominal", "conventional", "CMC")
    data = [[r[n]["mean_position"] * 1e3 for r in mc] for n in names]
    ax.boxplot(data, tick_labels=names)
    ax.set_yscale("log")
    ax.set_ylabel("held-out mean position error [mm]")
    ax.set_title(f"Monte Carlo over {len(mc)} random true robots")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["DEMO_REFLECTOR", "format_report", "monte_carlo", "run_demo"]
