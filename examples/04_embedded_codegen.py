"""Generate self-contained C for an embedded controller and check it against Python.

Run from the repo root:  python examples/04_embedded_codegen.py
Writes the C folder to $CCIK_EXAMPLE_OUT (default: out/examples)/octarm_allen_c.
"""

import os
import shlex
from pathlib import Path

import numpy as np

import ccik
from ccik import codegen
from ccik.compiled import compiler

robot = ccik.load_robot("octarm")
model = ccik.make_model(robot, "allen")
out = Path(os.environ.get("CCIK_EXAMPLE_OUT", "out/examples")) / "octarm_allen_c"

generated = codegen.generate(model, out, what=("fk", "jacobian", "ik", "controller"))
print("generated:", ", ".join(sorted(generated.files)))

if compiler() is None:
    print("no C compiler found: the folder is written, but it cannot be built and compared here")
    raise SystemExit(0)

lib = codegen.load(out)  # builds with the folder's own sources, binds them with ctypes
rng = np.random.default_rng(0)
b = robot.feasible_length_bounds
worst = 0.0
for _ in range(100):
    q = b[:, 0] + rng.random(9) * (b[:, 1] - b[:, 0])
    T_c, J_c = lib.fk_jacobian(q)
    T_py, J_py = model.fk_jacobian(q)
    worst = max(worst, np.abs(T_c - T_py).max(), np.abs(J_c - J_py).max())
print(f"C vs Python FK + Jacobian on 100 configurations: max difference {worst:.1e}")

ctrl = ccik.ResolvedRateController(model, dt=0.01, solver="daqp")
c_ctrl = lib.controller_like(ctrl)
q = robot.rest_lengths + 0.02
p = model.fk(q)[:3, 3] + np.array([2e-3, -1e-3, 0.0])
step_py = ctrl.step(q, p)
step_c = c_ctrl.step(q, p, np.zeros(3))
print(f"controller step, C vs Python: max |dq| difference {np.abs(step_c.q_next - step_py.q_next).max():.1e} m")
# The folder's Makefile builds ./example (and `make -C DIR run` runs it).
print(f"build it yourself: make -C {shlex.quote(str(out))} && {shlex.quote(str(out / 'example'))}")
