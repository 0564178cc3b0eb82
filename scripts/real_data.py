"""Real-looking data, end to end: the figures of the README's "Real data" section.

Each row simulates a calibration experiment the way tracker data really come (a small actuator
range, an unknown reflector, gross errors, a wrong noise, a reflector nest, a height gauge),
calibrates it with the defaults of :func:`prru_pin.calibration.calibrate` and prints the held-out
mean position error against the noise-free truth (100 training and 100 held-out rows unless
stated; noise 10 um / 20 urad).

Run: ``.venv/bin/python scripts/real_data.py`` (about a minute on 2 cores).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.kinematics import sample_workspace
from prru_pin.measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements

REFLECTOR = (0.12, 0.05, 0.03)
NEST = ((0.12, 0.05, 0.03), (-0.10, 0.08, 0.02), (0.0, -0.12, 0.04))


def held_out(result, truth: Measurements) -> float:
    """Held-out mean position error [m] of a calibration (the truth read with the fit's kind)."""
    truth = Measurements(truth.actuators, truth.values, result.unknowns.em.kind, truth.source)
    return cal.pose_errors(result.model, truth, result.device_M_base).summary().mean_position


def split(sim, n_train: int = 100):
    return sim.measurements.subset(slice(0, n_train)), sim.truth_measurements.subset(
        slice(n_train, None)
    )


def small_range(clm):
    ws = sample_workspace(clm, 200, seed=5, half_range=0.04)
    sim = cal.simulate(clm, seed=5, measure="position", reflector=REFLECTOR, actuators=ws.actuators)
    train, truth = split(sim)
    full_train, full_truth = split(
        cal.simulate(clm, 200, seed=5, measure="position", reflector=REFLECTOR)
    )
    try:
        cal.calibrate(clm, train, prior=None)
        refused = "accepted"
    except pp.IdentifiabilityError as exc:
        refused = f"refused ({exc.rank} of {exc.required})"
    res = cal.calibrate(clm, train)
    full = cal.calibrate(clm, full_train)
    yield "position only, +-40 mm of travel, no prior", refused
    yield "position only, +-40 mm of travel", f"{held_out(res, truth) * 1e6:.2f} um"
    yield "position only, whole range (reference)", f"{held_out(full, full_truth) * 1e6:.2f} um"


def unknown_reflector():
    ur5 = pp.load_model(
        pp.locate_example_robot("ur_description/urdf/ur5_joint_limited_robot.urdf"),
        measured_frame="tool0",
    )
    rng = np.random.default_rng(0)
    lim = ur5.actuator_limits
    acts = rng.uniform(np.maximum(lim[:, 0], -2.5), np.minimum(lim[:, 1], 2.5), (200, 6))
    sim = cal.simulate(
        ur5, actuators=acts, seed=1, measure="position", reflector=(0.03, -0.02, 0.05)
    )
    train, truth = split(sim)
    guess = Measurements(train.actuators, train.values, pp.PointMeasurement())  # at the origin
    res = cal.calibrate(ur5, guess)
    found = np.round(res.params[res.unknowns.em.measured_block.slice] * 1e3, 1).tolist()
    yield (
        "UR5, reflector unknown (guess 62 mm off, on the last axis)",
        f"{held_out(res, truth) * 1e6:.2f} um; point found at {found} mm",
    )


def outliers(clm):
    sim = cal.simulate(clm, 200, seed=9)
    train, truth = split(sim)
    values = np.array(train.values)
    rng = np.random.default_rng(1)
    for k in rng.choice(100, 5, replace=False):
        d = rng.normal(size=3)
        values[k, :3] += 1e-3 * d / np.linalg.norm(d)
    dirty = Measurements(train.actuators, values, train.kind)
    yield (
        "5 % of rows 1 mm off: clean data (reference)",
        (f"{held_out(cal.calibrate(clm, train), truth) * 1e6:.2f} um"),
    )
    for loss in ("linear", "soft_l1", "huber", "cauchy"):
        res = cal.calibrate(clm, dirty, loss=loss)
        rows = sorted(o.row for o in res.outliers)
        yield (
            f"5 % of rows 1 mm off, loss {loss}",
            (f"{held_out(res, truth) * 1e6:.2f} um; outlier rows {rows}"),
        )


def wrong_noise(clm):
    sim = cal.simulate(clm, 100, seed=2, noise_position=1e-4, noise_orientation=2e-4)
    given = cal.calibrate(
        clm, sim.measurements, noise_position=NOISE_POSITION, noise_orientation=NOISE_ORIENTATION
    )
    est = given.noise_check.estimated
    yield (
        "noise 100 um, 200 urad; the tracker's 10 um, 20 urad given",
        (
            f"reduced chi-square {given.noise_check.reduced_chi_square:.0f}; the residuals "
            f"suggest {est['m'] * 1e6:.1f} um, {est['rad'] * 1e6:.0f} urad"
        ),
    )
    default = cal.calibrate(clm, sim.measurements).noise_estimate
    yield (
        "the same data, the noise estimated (the default)",
        f"{default['m'] * 1e6:.1f} um, {default['rad'] * 1e6:.0f} urad",
    )


def nest_and_gauge(clm):
    sim = cal.simulate(clm, 200, seed=4, measure=pp.ReflectorsMeasurement(NEST))
    train, truth = split(sim)
    yield "nest of 3 reflectors", f"{held_out(cal.calibrate(clm, train), truth) * 1e6:.2f} um"
    gauge_M_base = pin.SE3(pin.rpy.rpyToMatrix(0.01, -0.02, 0.0), np.array([0.0, 0.0, -0.8]))
    sim = cal.simulate(
        clm, 200, seed=3, measure="height", reflector=REFLECTOR, device_M_base=gauge_M_base
    )
    train, truth = split(sim, 150)
    yield (
        "height gauge (150 training rows)",
        (f"{held_out(cal.calibrate(clm, train), truth) * 1e6:.2f} um"),
    )


def spherical_cluster(tmp: Path):
    """A 3-PRS: the shipped xacro with link 2 of length 0 (R2, R3, R4 meet at one point)."""
    params = yaml.safe_load(pp.locate_urdf("prru_params.yaml").read_text())
    params["link2_length"] = 0.0
    (tmp / "prs.yaml").write_text(yaml.safe_dump(params))
    prs = pp.load_model(
        pp.locate_urdf("prru.urdf.xacro"), xacro_args={"params": str(tmp / "prs.yaml")}
    )
    train, truth = split(cal.simulate(prs, 200, seed=2))
    res = cal.calibrate(prs, train)
    yield (
        "3-PRS (spherical cluster: 42 of 60 identifiable)",
        (f"{held_out(res, truth) * 1e6:.2f} um; {len(res.weak)} weak directions"),
    )


def main() -> None:
    clm = pp.load_model()
    rows = [
        *small_range(clm),
        *unknown_reflector(),
        *outliers(clm),
        *wrong_noise(clm),
        *nest_and_gauge(clm),
    ]
    with tempfile.TemporaryDirectory() as folder:
        rows += list(spherical_cluster(Path(folder)))
    width = max(len(name) for name, _ in rows)
    print(f"{'case':<{width}}  held-out mean position error (or what happened)")
    for name, value in rows:
        print(f"{name:<{width}}  {value}")


if __name__ == "__main__":
    main()
