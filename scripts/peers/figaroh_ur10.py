"""Serial calibration of a UR10: prru_pin against FIGAROH on the same data (our environment).

Imported by ``scripts/benchmark.py``; FIGAROH comes with the ``[bench]`` extra (``figaroh==1.0.2``,
which installs with our ``pin`` 4, no downgrade).

The robot is example-robot-data's ``ur_description/urdf/ur10_robot.urdf``, measured at ``tool0``
(position and orientation) by a device placed at random. One trial (seeded): ``simulate`` draws a
true robot (every joint placement off by ~1 mm / 1 mrad), a device placement and 100 noisy poses
(10 um, 20 urad), and 100 held-out poses of the same robot and device, noise-free. Both tools get
the same 100 readings:

- prru_pin: ``calibrate(clm, measurements)`` (its minimal parameters and the device registration).
- FIGAROH: the readings as its CSV (``x1 .. phiz1`` of the device-frame pose, XYZ then roll, pitch,
  yaw, and the joint columns) and a unified configuration (``full_params``, ``base_frame``
  ``universe``, ``tool_frame`` ``tool0``, all six components measured, base and tip frames
  unknown), a ``BaseCalibration`` whose ``cost_function`` is its SE3 log-map residual weighted by
  1 / noise (figaroh-examples' ``UR10Calibration`` overrides it the same way with weights of its
  own; these are prru_pin's, so both fit the same weighted least squares), then ``initialize()``
  and ``solve(enable_logging=False)`` as its examples do. Timed: the object's
  construction (configuration), ``initialize`` (CSV, base parameters by QR on random
  configurations) and ``solve`` (SciPy LM on finite differences, outlier check, report); its
  printed report goes to a buffer.

Reported: identified parameter count, held-out position error against the true robot, the largest
difference between the two calibrated models' held-out predictions [m], and the times.
"""

from __future__ import annotations

import contextlib
import io
import time
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np
import pinocchio as pin
from shared import RAW_CALLS, RAW_SAMPLES, row, time_batches

import prru_pin as pp
from prru_pin.calibration import calibrate, simulate
from prru_pin.measures import NOISE_ORIENTATION, NOISE_POSITION

URDF = "ur_description/urdf/ur10_robot.urdf"
TOOL = "tool0"
N_POSES = 100
SEED = 20240711

_CONFIG = """\
robot:
  name: ur10
tasks:
  calibration:
    enabled: true
    parameters:
      calibration_level: full_params
      include_non_geometric: false
      regularization_coefficient: 0.0
      outlier_threshold: 0.05
    kinematics:
      base_frame: universe
      tool_frame: {tool}
    measurements:
      markers:
        - name: tool
          reference_joint: {last_joint}
          measurable_dof: [true, true, true, true, true, true]
      poses:
        base_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        tool_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    data:
      source_file: {csv}
      number_of_samples: {n}
"""


def unavailable() -> str | None:
    """None when FIGAROH imports, else why not."""
    try:
        with warnings.catch_warnings():
            # ndcurves (a FIGAROH dependency) registers a converter that eigenpy already has
            warnings.simplefilter("ignore", RuntimeWarning)
            import figaroh.calibration.base_calibration  # noqa: F401
    except ImportError as exc:
        return f"not installed ({exc}): pip install -e '.[bench]' (make benchmark does)"
    return None


def _calibration_class():
    """FIGAROH's ``BaseCalibration`` with the cost its robot examples write (log-map residual,
    weights 1 / noise)."""
    from figaroh.calibration.base_calibration import BaseCalibration
    from figaroh.calibration.calibration_tools import calc_updated_fkm

    class Calibration(BaseCalibration):
        evaluations = 0  # of the cost, the LM's finite-difference Jacobians included

        def cost_function(self, var):
            self.evaluations += 1
            estimated = calc_updated_fkm(
                self.model, self.data, var, self.q_measured, self.calib_config
            )
            r = self._compute_logmap_residuals(self.PEE_measured, estimated)
            return self.apply_measurement_weighting(
                r, pos_weight=1 / NOISE_POSITION, orient_weight=1 / NOISE_ORIENTATION
            )

    return Calibration


def _write_csv(path: Path, meas, joints) -> None:
    """FIGAROH's CSV of the readings: ``x1 y1 z1 phix1 phiy1 phiz1`` (roll-pitch-yaw) + joints."""
    lines = [",".join(["x1", "y1", "z1", "phix1", "phiy1", "phiz1", *joints])]
    for a, v in zip(meas.actuators, meas.values, strict=True):
        dMm = pin.XYZQUATToSE3(v)
        cells = [*dMm.translation, *pin.rpy.matrixToRpy(dMm.rotation), *a]
        lines.append(",".join(repr(float(c)) for c in cells))
    path.write_text("\n".join(lines) + "\n")


def _figaroh_fit(cls, robot, config: Path):
    """FIGAROH's calibration as its examples run it; returns (calibration, result, seconds of
    construction + initialize, seconds of solve)."""
    with contextlib.redirect_stdout(io.StringIO()):
        t0 = time.perf_counter()
        calib = cls(robot, str(config))
        calib.calib_config["known_baseframe"] = False  # the device placement is unknown
        calib.calib_config["known_tipframe"] = False  # so is the measured frame on the flange
        calib.initialize()
        t1 = time.perf_counter()
        result = calib.solve(enable_logging=False)
        t2 = time.perf_counter()
    if not result.success:
        raise RuntimeError(f"FIGAROH did not converge: {result.message}")
    return calib, result, t1 - t0, t2 - t1


def _figaroh_positions(calib, x, actuators, joints) -> np.ndarray:
    """(m, 3) [m] positions FIGAROH's calibrated model predicts in the device frame."""
    from figaroh.calibration.calibration_tools import calc_updated_fkm

    cfg = dict(calib.calib_config, NbSample=len(actuators))
    order = [joints.index(calib.model.names[j]) for j in cfg["actJoint_idx"]]
    q = np.tile(cfg["q0"], (len(actuators), 1))
    q[:, cfg["config_idx"]] = np.asarray(actuators)[:, order]
    flat = calc_updated_fkm(calib.model, calib.data, x, q, cfg)
    return flat.reshape(cfg["calibration_index"], -1).T[:, :3]


def _trial(k, clm, robot, cls, workdir: Path) -> dict:
    """One seeded trial: both calibrations on the same readings, checked on held-out poses."""
    sim = simulate(clm, N_POSES, seed=SEED + k)
    held = simulate(
        clm,
        N_POSES,
        seed=SEED + 1000 + k,
        params_true=sim.params_true,
        device_M_base=sim.device_M_base,
    )
    joints = list(clm.actuated_joints)
    csv, config = workdir / f"ur10_{k}.csv", workdir / f"ur10_{k}.yaml"
    _write_csv(csv, sim.measurements, joints)
    config.write_text(
        _CONFIG.format(tool=TOOL, last_joint=joints[-1], csv=csv.resolve(), n=N_POSES)
    )
    t0 = time.perf_counter()
    # the simulation's noise given, as FIGAROH is given its weights
    ours = calibrate(
        clm, sim.measurements, noise_position=NOISE_POSITION, noise_orientation=NOISE_ORIENTATION
    )
    t_ours = time.perf_counter() - t0
    calib, result, t_init, t_solve = _figaroh_fit(cls, robot, config)

    truth = np.array([v[:3] for v in held.truth_measurements.values])
    fks = pp.solve_forward_kinematics_batch(ours.model, held.measurements.actuators)
    p_ours = np.array([(ours.device_M_base * fk.oMplatform).translation for fk in fks])
    p_fig = _figaroh_positions(calib, result.x, held.measurements.actuators, joints)
    return {
        "ours": t_ours,
        "figaroh": t_init + t_solve,
        "figaroh_init": t_init,
        "figaroh_solve": t_solve,
        "it_ours": int(ours.fit.iterations),
        "evaluations_figaroh": calib.evaluations,
        "n_ours": int(ours.x.size),
        "n_figaroh": int(result.x.size),
        "err_ours": np.linalg.norm(p_ours - truth, axis=1),
        "err_figaroh": np.linalg.norm(p_fig - truth, axis=1),
        "difference": float(np.linalg.norm(p_ours - p_fig, axis=1).max()),
    }


def _span(values) -> str:
    v = list(values)
    return f"{min(v)}-{max(v)}" if min(v) != max(v) else str(v[0])


def compare(repeat: int, workdir: Path) -> list[dict]:
    """The UR10 rows, each a median over ``repeat + 2`` seeded trials (after an untimed one):
    raw FK of the UR10 model (the ratio's unit), prru_pin's calibration and FIGAROH's."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        from figaroh.tools.robot import Robot
    path = pp.locate_example_robot(URDF)
    clm = pp.load_model(path, measured_frame=TOOL)
    # FIGAROH's Robot loads the meshes too: their package directory is share/
    robot = Robot(str(path), package_dirs=str(path.parents[4]))
    cls = _calibration_class()
    workdir.mkdir(parents=True, exist_ok=True)
    _trial(-1, clm, robot, cls, workdir)  # warm-up of both (imports, caches), untimed
    trials = [_trial(k, clm, robot, cls, workdir) for k in range(repeat + 2)]

    data, q0 = clm.model.createData(), clm.q_home.copy()
    raw = row(
        "ur10 raw_fk",
        time_batches(
            lambda: pin.forwardKinematics(clm.model, data, q0), RAW_SAMPLES * repeat, RAW_CALLS
        ),
        None,
        "pin.forwardKinematics of the UR10 (the unit of the two rows below)",
    )
    diff = max(t["difference"] for t in trials)

    def errors(key):
        e = np.concatenate([t[key] for t in trials])
        return f"held-out |dp| mean {e.mean() * 1e6:.2f} um, max {e.max() * 1e6:.2f} um"

    ours = row(
        "ur10 prru_pin",
        [t["ours"] for t in trials],
        raw["median"],
        f"calibrate: {trials[0]['n_ours']} parameters, {N_POSES} poses, LM jac evals "
        f"{_span(t['it_ours'] for t in trials)}; {errors('err_ours')}",
        identified=trials[0]["n_ours"],
    )
    figaroh = row(
        "ur10 FIGAROH",
        [t["figaroh"] for t in trials],
        raw["median"],
        f"{metadata.version('figaroh')}, {trials[0]['n_figaroh']} parameters, "
        f"{_span(t['evaluations_figaroh'] for t in trials)} cost evaluations; "
        f"{errors('err_figaroh')}; "
        f"init {np.median([t['figaroh_init'] for t in trials]) * 1e3:.0f} ms + solve "
        f"{np.median([t['figaroh_solve'] for t in trials]) * 1e3:.0f} ms; "
        f"{np.median([t['figaroh'] for t in trials]) / ours['median']:.1f}x prru_pin; "
        f"predictions differ by <= {diff:.1e} m",
        identified=trials[0]["n_figaroh"],
        prediction_difference=diff,
    )
    return [raw, ours, figaroh]
