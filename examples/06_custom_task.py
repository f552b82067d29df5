"""A task defined in your own script: keep the middle section's end at a given height while the
tip tracks a circle, and avoid a sphere with the whole backbone.

A task is one class: its error e(q; p) as a CasADi expression of the model's symbolic chain
(tip pose, backbone points), its size and its parameters. The controller differentiates it,
stacks it into its lexicographic stage (priority 1: after the tip) and solves every stage
exactly. The same controller is then generated as C (ccik.codegen.generate(..., controller=ctrl)),
compiled, and run for 1,000 steps beside the Python one: the user writes no C.
Run from the repo root:  python examples/06_custom_task.py [OUT_DIR]
"""

import os
import sys
import tempfile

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

# --- the same controller in generated C --------------------------------------------------------
from ccik.codegen.tasks import TaskControllerC, build_task_controller  # noqa: E402

if len(sys.argv) > 1:
    out_dir = sys.argv[1]
elif os.environ.get("CCIK_EXAMPLE_OUT"):
    out_dir = os.path.join(os.environ["CCIK_EXAMPLE_OUT"], "task_controller")
else:
    out_dir = tempfile.mkdtemp(prefix="ccik_tasks_")
ccik.codegen.generate(model, out_dir, controller=ctrl, force=len(sys.argv) > 1)
build_task_controller(out_dir)
stages = ctrl._stages
c_ctrl = TaskControllerC(out_dir, ctrl.n, stages.assembly.n_task_params, stages.assembly.n_limit_params)
c_ctrl.p_lim[:] = stages.limit_parameters()  # the sphere's position and radius (runtime inputs)
q_py = q_c = robot.rest_lengths.copy()
worst = 0.0
for t in trajectory.times()[:1000]:
    step = ctrl.step(q_py, trajectory.reference(t))  # sets the tip task's target
    dq, status = c_ctrl.step(q_c, stages.task_parameters())
    q_py, q_c = step.q_next, q_c + dq
    worst = max(worst, float(np.linalg.norm(model.fk(q_py)[:3, 3] - model.fk(q_c)[:3, 3])))
print(f"generated C in {out_dir}: 1000 steps, largest tip difference from the Python controller {worst:.2e} m")
assert worst <= 1e-9, worst
