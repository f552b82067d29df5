"""Forward kinematics of the bundled OctArm-like robot with all four models.

Run from the repo root:  python examples/01_forward_kinematics.py
"""

import numpy as np

import ccik

robot = ccik.load_robot("octarm")
psi = 6894.757293168361  # Pa per psi
# Seed paper CFG 8: Base 22/0/78, Mid 0/78/78, Tip 22/78/0 psi.
pressures = np.array([22, 0, 78, 0, 78, 78, 22, 78, 0]) * psi
q = robot.lengths_from_pressures(pressures)
print("actuator lengths [m]:", np.round(q, 4))

for name in ccik.MODEL_NAMES:
    model = ccik.make_model(robot, name)
    T = model.fk(q)
    print(f"{name:>16s}: tip position [m] = {np.round(T[:3, 3], 5)}")

allen = ccik.make_model(robot, "allen")
T, J = allen.fk_jacobian(q)  # exact Jacobian by automatic differentiation, one compiled call
print("Jacobian (6x9): rows 0-2 dp/dq [m/m], rows 3-5 angular velocity [rad/m], base frame")
print(np.round(J, 3))
backbone = allen.backbone(q, points_per_section=10)
print("backbone:", backbone.shape[0], "points from", backbone[0], "to", np.round(backbone[-1], 5))

# Jones's published formula is singular at straight sections; it says so instead of returning NaN.
try:
    ccik.make_model(robot, "jones").jacobian(robot.rest_lengths)
except ccik.SingularConfigurationError as exc:
    print("jones at rest:", exc)
