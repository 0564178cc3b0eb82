"""A whole calibration of the 3-PRRU on simulated tracker data, scored on held-out poses.

Run: ``.venv/bin/python examples/calibrate_simulated.py [OUT_DIR]`` (default: the working
folder). A true robot differs from the nominal one by about 1 mm / 1 mrad at every joint
placement; a tracker in an unknown frame measures 150 poses with 10 um / 20 urad noise. The first
100 train the minimal model, the last 50 (noise-free) score it; the calibrated URDF is written
to ``OUT_DIR/calibrated.urdf``, with its loops and transmissions.
"""

from __future__ import annotations

import sys
from pathlib import Path

import prru_pin as pp

TRAIN, HELD_OUT = 100, 50


def main(out: Path) -> None:
    """Simulate, calibrate, validate on held-out poses and write the calibrated URDF."""
    clm = pp.load_model()
    sim = pp.simulate(clm, TRAIN + HELD_OUT, seed=0)
    train = sim.measurements.subset(slice(0, TRAIN))
    held_out = sim.truth_measurements.subset(slice(TRAIN, TRAIN + HELD_OUT))
    result = pp.calibrate(clm, train)
    before, _ = pp.validate(clm, held_out)  # the nominal model with a fitted registration
    after, _ = pp.validate(result.model, held_out, device_M_base=result.device_M_base)
    print(f"{result.unknowns.n} unknowns, fit converged: {result.fit.converged}")
    print(f"held-out mean position error: nominal {before.summary().mean_position * 1e3:.3f} mm,")
    print(f"                              calibrated {after.summary().mean_position * 1e6:.1f} um")
    path = out / "calibrated.urdf"
    pp.write_urdf(result.model, path, force=True)
    print(f"wrote {path}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path())
