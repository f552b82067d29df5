"""A task defined in your own script: keep the middle section's end at a given height while the
tip tracks a circle, and avoid a sphere with the whole backbone.

A task is one class: its error e(q; p) as a CasADi expression of the model's symbolic chain
(tip pose, backbone points), its size and its parameters. The controller differentiates it,
stacks it into its lexicographic stage (priority 1: after the tip) and solves every stage
exactly. Run from the repo root:  python examples/06_custom_task.py
"""

import numpy as np

import ccik
from ccik.control import ObstacleAvoidance, ResolvedRateController, Task, load_trajectory


class PointHeight(Task):
    """e = z_target − z of the backbone point at `fraction` of `section` (1 row) [m]."""

    size, n_parameters, name = 1, 1, "point height"

    def __init__(self, section, fraction, height, **kw):
        super().__init__(**kw)
        self.section, self.fraction = section, fraction
        self.set_target(height)

    def set_target(self, height):
        self.target = np.array([float(height)])

    def error(self, chain, p):
        return p - chain.point(self.section, self.fraction)[2]


robot = ccik.load_robot("octarm")
model = ccik.make_model(robot, "allen")
trajectory = load_trajectory("circle")
height = PointHeight(section=1, fraction=1.0, height=0.575, priority=1, gain=2.0)
sphere = ObstacleAvoidance(spheres=[((0.06, 0.043, 0.451), 0.03)], min_distance=0.02)
ctrl = ResolvedRateController(model, trajectory.dt, tasks=[ccik.control.TipPosition(), height],
                              constraints=[sphere])



def run(controller):
    q = robot.rest_lengths.copy()
    tip, z, margin = [], [], []
    for t in trajectory.times():
        step = controller.step(q, trajectory.reference(t))
        tip.append(step.position_error)
        margin.append(step.margin)
        q = step.q_next
        z.append(model.backbone(q, 1)[2][2])  # end of the middle section
    return np.array(tip[int(1.0 / trajectory.dt):]), np.array(z), min(margin)


tip, z, margin = run(ctrl)
_, z_free, _ = run(ResolvedRateController(model, trajectory.dt, tasks=[ccik.control.TipPosition()], constraints=[sphere]))
print(f"tip RMS error after the ramp: {np.sqrt(np.mean(tip ** 2)) * 1e6:.2f} um; "
      f"smallest certified clearance beyond min_distance: {margin * 1e3:.3f} mm")
print(f"middle section's end, mean |z - {height.target[0]} m|: {np.mean(np.abs(z - height.target[0])) * 1e3:.2f} mm "
      f"with the task, {np.mean(np.abs(z_free - height.target[0])) * 1e3:.2f} mm without it")
