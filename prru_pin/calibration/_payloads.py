"""Plain JSON values of a transform and of a kind's measured points (the reports' vocabulary)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def pose_payload(aMb: pin.SE3) -> dict[str, list[float]]:
    """Position, quaternion xyzw, roll-pitch-yaw and rotation vector of a transform."""
    xyzq = pin.SE3ToXYZQUAT(aMb)
    return {
        "position": xyzq[:3].tolist(),
        "quaternion_xyzw": xyzq[3:].tolist(),
        "rpy": pin.rpy.matrixToRpy(aMb.rotation).tolist(),
        "rotation_vector": pin.log3(aMb.rotation).tolist(),
    }


def reflector_payload(kind) -> list | None:
    """The reflector point of a kind that measures one ([x, y, z] [m]), the points of a nest
    ([[x, y, z], ...]), else None."""
    point = getattr(kind, "reflector", getattr(kind, "reflectors", None))
    return None if point is None else np.asarray(point, dtype=float).tolist()


__all__ = ["pose_payload", "reflector_payload"]
