"""A height gauge: one measurement kind in one module (the README's "Extending" example).

A dial gauge or a laser displacement sensor reads one number: the height ``z`` of a point of the
measured frame along the gauge's axis, the z axis of the device frame. It is a point measurement
reduced to one component, so it subclasses :class:`prru_pin.measures.PointMeasurement` and
overrides what the reading is:

.. math:: r = z_{measured} - e_z^T \\, {}^dM_m \\, p, \\quad
          \\frac{\\partial r}{\\partial \\nu} = -e_z^T R_{dm} \\, [I \\; -[p]_\\times]

One height does not fix the device frame: only its height and its two tilts (``device.vz``,
``device.wx``, ``device.wy``) are identified, so the gauge's axes must be those of ``base`` up to
a height offset and small tilts (the registration starts from the identity). The analytic minimal
set assumes a 3-D point, so calibrate with ``unknowns="identifiable"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin

from .measures import PointMeasurement, register_measurement


@register_measurement
@dataclass(frozen=True, eq=False)
class HeightMeasurement(PointMeasurement):
    """The height ``z`` [m] of a point of the measured frame along the device's z axis.

    Attributes:
        reflector: (3,) [m] the probed point in the measured frame.
    """

    name: ClassVar[str] = "height"
    columns: ClassVar[tuple[str, ...]] = ("z",)
    residual_units: ClassVar[tuple[str, ...]] = ("m",)
    device_components: ClassVar[tuple[int, ...]] = (2, 3, 4)

    def predict(self, dMm: pin.SE3) -> np.ndarray:
        return dMm.act(self.reflector)[2:]

    def residual(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        return measured - self.predict(dMm)

    def twist_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        return super().twist_jacobian(dMm, measured)[2:]

    def measured_point(self, measured: np.ndarray) -> None:
        return None  # one height is no 3-D point: the registration starts from the identity


__all__ = ["HeightMeasurement"]
