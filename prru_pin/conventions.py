"""Names and labels shared by every layer: one name per quantity, defined once.

Frames follow Pinocchio's ``aMb`` convention (pose of ``b`` in ``a``): ``oMplatform`` is the
measured frame in ``base`` (Pinocchio's world ``o``), ``device_M_base`` the robot's base in the
measuring device's frame. Twists are ``(linear, angular)``: ``vx, vy, vz`` [m] then ``wx, wy, wz``
[rad].
"""

from __future__ import annotations

#: Components of a twist (a placement error, a frame perturbation), linear first [m], then [rad].
TWIST_LABELS = ("vx", "vy", "vz", "wx", "wy", "wz")
#: Units of the twist components.
TWIST_UNITS = ("m", "m", "m", "rad", "rad", "rad")
#: Components of a point (a reflector offset) [m].
POINT_LABELS = ("x", "y", "z")
#: Pose components that an inverse-kinematics task may prescribe: position of the measured frame
#: in ``base`` [m] and the rotation vector ``log3(oRplatform)`` [rad].
POSE_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
#: Name of the parameter block of the device registration ``device_M_base`` (``device.vx`` ...).
DEVICE_BLOCK = "device"
#: Names of the 6 device-registration unknowns ``xi``:
#: ``device_M_base = device_M_base_initial * exp6(xi)``.
DEVICE_PARAMETERS = tuple(f"{DEVICE_BLOCK}.{c}" for c in TWIST_LABELS)

__all__ = [
    "DEVICE_BLOCK",
    "DEVICE_PARAMETERS",
    "POINT_LABELS",
    "POSE_COMPONENTS",
    "TWIST_LABELS",
    "TWIST_UNITS",
]
