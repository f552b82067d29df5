"""Track a circle with the QP resolved-rate controller while the pressure limits are active.

Run from the repo root:  python examples/03_resolved_rate_tracking.py
Writes the plot to $CCIK_EXAMPLE_OUT (default: out/examples).
"""

import os
from pathlib import Path

import numpy as np

import ccik
from ccik.control import Reference

robot = ccik.load_robot("octarm")
model = ccik.make_model(robot, "allen")
ctrl = ccik.ResolvedRateController(model, dt=0.01)  # one OSQP workspace, warm-started every step

# One step by hand: move the tip 1 mm along +x from the rest pose.
q = robot.rest_lengths + 0.01
p = model.fk(q)[:3, 3]
step = ctrl.step(q, Reference(p + np.array([1e-3, 0, 0])))
print(f"one step: status {step.status}, |dq|max {np.abs(step.dq).max() * 1e3:.2f} mm, "
      f"{step.iterations} QP iterations, {step.solve_time * 1e6:.0f} us")

# A whole trajectory (problems/trajectories/circle.toml): 5 cm radius at 5 cm/s.
result = ccik.track(model, ccik.load_trajectory("circle"), ctrl)
s = result.summary()
print(f"circle: RMS error {s['rms_error_m'] * 1e6:.1f} um after {s['transient_s']} s, "
      f"pressure limits active on {s['pressure_limit_active_fraction'] * 100:.0f} % of steps, "
      f"{s['violation_count']} limit violations")

# Robustness: the same controller driving a different plant (radius 5 % off).
plant = ccik.control.make_plant(robot, "allen", radius_scale=1.05)
robust = ccik.track(model, ccik.load_trajectory("circle"), ctrl, plant=plant).summary()
print(f"perturbed plant: RMS error {robust['rms_error_m'] * 1e6:.1f} um")

out = Path(os.environ.get("CCIK_EXAMPLE_OUT", "out/examples"))
out.mkdir(parents=True, exist_ok=True)
print("plot:", result.plot(out / "circle.png", overwrite=True))  # the example's own figure, rerun
