"""Forward and inverse kinematics of the shipped 3-PRRU, with the loop closure checked.

Run from anywhere: ``.venv/bin/python examples/forward_kinematics.py``. It loads the 3-PRRU, solves
the loops for an actuator command, gives the platform pose and the closure residual, then asks the
inverse kinematics for the task (z, rx, ry) that pose has and gets the command back.
"""

from __future__ import annotations

import numpy as np

import prru_pin as pp


def main() -> None:
    """Print the FK of one command, its closure residual and the IK round trip."""
    clm = pp.load_model()  # the shipped 3-PRRU
    q_act = np.array([0.02, -0.01, 0.03])  # (3,) [m] the three rails
    fk = pp.solve_forward_kinematics(clm, q_act)
    oMplatform = fk.oMplatform  # platform in the base frame
    print(f"platform position [m]: {np.array2string(oMplatform.translation, precision=6)}")
    print(f"closure residual: {fk.closure_residual:.1e}")
    task = np.array([oMplatform.translation[2], *pp.pose_components(oMplatform)[3:5]])
    ik = pp.solve_inverse_kinematics(clm, task)  # the model's <ik_task>: z [m], rx, ry [rad]
    back = np.abs(ik.actuators - q_act).max()
    print(f"IK of that pose's task gives the command back to {back:.1e} m")


if __name__ == "__main__":
    main()
