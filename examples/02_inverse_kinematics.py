"""Inverse kinematics: position, pose and pointing targets within every actuator limit.

Run from the repo root:  python examples/02_inverse_kinematics.py
"""

import numpy as np

import ccik

robot = ccik.load_robot("octarm")
model = ccik.make_model(robot, "allen")
psi = 6894.757293168361  # Pa per psi

# A reachable pose: the tip of the seed paper's CFG 8.
q_true = robot.lengths_from_pressures(np.array([22, 0, 78, 0, 78, 78, 22, 78, 0]) * psi)
T_goal = model.fk(q_true)

ccik.solve_ik(model, T_goal[:3, 3])  # the first call loads the compiled solver
r = ccik.solve_ik(model, T_goal[:3, 3])  # position only: redundancy resolved towards the rest posture
print(f"position target: success={r.success}, error {r.position_error:.1e} m, {r.iterations} iterations, "
      f"{r.time_s * 1e6:.0f} us")
print("  pressures [psi]:", np.round(r.pressures / psi, 1))

r = ccik.solve_ik(model, T_goal)  # full pose
print(f"pose target: success={r.success}, errors {r.position_error:.1e} m / {r.orientation_error:.1e} rad")

r = ccik.solve_ik(model, ccik.PointingTarget(T_goal[:3, 3], T_goal[:3, 2]))  # 5-DoF: point the tip axis
print(f"pointing target: success={r.success}, errors {r.position_error:.1e} m / {r.orientation_error:.1e} rad")

# Unreachable: not an exception, the closest reachable point within the limits and a status.
r = ccik.solve_ik(model, np.array([0.0, 0.0, 2.0]))
print(f"unreachable target: success={r.success}; {r.status}")
assert np.all(r.q >= robot.feasible_length_bounds[:, 0]) and np.all(r.q <= robot.feasible_length_bounds[:, 1])

# The IPOPT reference solver (CasADi nlpsol) gives the same answer, much slower.
r_ref = ccik.solve_ik(model, T_goal[:3, 3], solver="ipopt")
print(f"ipopt reference: success={r_ref.success}, {r_ref.time_s * 1e3:.1f} ms")
