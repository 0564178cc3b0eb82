"""Plain unit mistakes of a file of readings, told from the readings and the predictions alone.

Frame-free: the checks run before any registration (the device frame is not known yet). A file
in millimetres reads points 1000 times farther apart than the model predicts; a quaternion written
scalar-first reads relative rotations that fit the predicted ones only when read so.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

#: Readings that spread this many times more than the predictions are in other units (mm: 1000).
SCALE_HINT = 30.0
#: Predicted points closer together than this [m] (mean distance to their centre) cannot tell.
MIN_SPREAD = 1e-3
#: A quaternion order that fits the predicted relative rotations this many times better than the
#: declared one is the file's order.
ORDER_HINT = 10.0


def spread_problem(predicted: np.ndarray, measured: np.ndarray) -> str | None:
    """What the spread of measured points against the predicted ones says of their unit.

    Args:
        predicted: (m, 3) [m] predicted points.
        measured: (m, 3) the measured points, in the file's unit.

    Returns:
        A sentence naming the likely unit and the option that reads it, or None.
    """
    d_pred = np.linalg.norm(predicted - predicted.mean(axis=0), axis=1).mean()
    d_meas = np.linalg.norm(measured - measured.mean(axis=0), axis=1).mean()
    # poses that barely move the point (a repeated pose) say nothing about units
    if d_pred > MIN_SPREAD and d_meas > SCALE_HINT * d_pred:
        return (
            f"the measured points spread {d_meas / d_pred:.0f} times more than the model "
            'predicts: the positions look like millimetres; pass units="mm" (--units mm)'
        )
    if d_pred > MIN_SPREAD and d_meas * SCALE_HINT < d_pred:
        return (
            f"the measured points spread {d_pred / max(d_meas, 1e-300):.0f} times less than "
            "the model predicts: the positions look like metres read in other units; read "
            'them as metres (units="m", no --units mm)'
        )
    return None


def quaternion_order_problem(
    predicted: Sequence[np.ndarray], quaternions: np.ndarray
) -> str | None:
    """Whether quaternions declared ``x, y, z, w`` fit the predicted rotations far better read
    ``w, x, y, z``.

    The rotation from one pose to another, in the first pose's own axes, is the same whatever
    the device frame: the measured ones are compared with the predicted ones, the quaternion read
    scalar-last (as declared) and scalar-first (angles alone cannot tell: a permutation of a
    quaternion's components keeps every relative angle).

    Args:
        predicted: m (3, 3) predicted rotations of the measured frame (m >= 3).
        quaternions: (m, 4) the measured ones, as declared (qx, qy, qz, qw).

    Returns:
        A sentence with both median mismatches [rad], or None.
    """

    def mismatch(quats: np.ndarray) -> float:
        R = [pin.Quaternion(q[3], q[0], q[1], q[2]).normalized().matrix() for q in quats]
        gaps = [
            np.linalg.norm(pin.log3(R[0].T @ R[k]) - pin.log3(predicted[0].T @ predicted[k]))
            for k in range(1, len(R))
        ]
        return float(np.median(gaps))

    declared = mismatch(quaternions)
    swapped = mismatch(np.roll(quaternions, -1, axis=1))  # read (w, x, y, z)
    if declared > ORDER_HINT * max(swapped, 1e-9) and declared > 1e-3:
        return (
            "the measured orientations fit the model far better with the quaternion read "
            f"scalar-first (w, x, y, z) than as declared (x, y, z, w): {swapped:.2g} rad "
            f"against {declared:.2g} rad (median); write the columns as qx, qy, qz, qw"
        )
    return None


__all__ = ["quaternion_order_problem", "spread_problem"]
