"""A serial arm calibrated from a laser tracker's reflector positions: the UR10.

Run: ``.venv/bin/python examples/serial_arm.py``. The UR10 is example-robot-data's URDF (a
dependency, located by the package). A true arm differs from the nominal one by about 1 mm /
1 mrad at every joint placement; a tracker reads the position of one reflector on the tool (the
error of the measured frame's placement, identified with the rest, absorbs any error of that
point). A serial arm needs no loop solver; the same calibration code
identifies its minimal set.
"""

from __future__ import annotations

import prru_pin as pp

TRAIN, HELD_OUT = 60, 30


def main() -> None:
    """Simulate reflector readings, calibrate, and score on held-out noise-free readings."""
    clm = pp.load_mechanism("UR10")
    reflector = (0.02, -0.01, 0.05)  # [m] the true reflector point in the measured frame
    sim = pp.simulate(clm, TRAIN + HELD_OUT, seed=2, measure="position", reflector=reflector)
    train = sim.measurements.subset(slice(0, TRAIN))
    held_out = sim.truth_measurements.subset(slice(TRAIN, TRAIN + HELD_OUT))
    result = pp.calibrate(clm, train)
    before, _ = pp.validate(clm, held_out, reflector=reflector)
    after, _ = pp.validate(
        result.model, held_out, device_M_base=result.device_M_base, reflector=reflector
    )
    print(f"UR10: {result.unknowns.n} unknowns")
    print(f"held-out mean error: nominal {before.summary().mean_position * 1e3:.3f} mm,")
    print(f"                     calibrated {after.summary().mean_position * 1e6:.1f} um")


if __name__ == "__main__":
    main()
