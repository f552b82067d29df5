"""Float against double for the generated controller step, over 1000 random steps of octarm per
kind: position steps, pose steps whose orientation is the current one, and pose steps whose
orientation is that of a configuration about 2 mm away (a real rotation error). Prints the
measured maxima (run with -s) and checks them against the bounds the generated README states."""

from __future__ import annotations

import numpy as np
import pytest

import ccik
from ccik import codegen
from ccik.compiled import compiler
from conftest import random_lengths

N_STEPS = 1000
# The generated README's tested bounds (ccik/codegen/templates/README.md.in, Accuracy).
BOUNDS = {"position": (1e-5, 1e-5), "pose": (2e-3, 1e-4)}


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
@pytest.mark.slow
def test_float_controller_steps_over_1000_random_steps_stay_within_the_stated_bounds(tmp_path):
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    codegen.generate(model, tmp_path, what="fk,jacobian,controller")
    cd = codegen.load(tmp_path, real="double").controller(0.01)
    cf = codegen.load(tmp_path, real="float").controller(0.01)
    rng = np.random.default_rng(7)
    lo, hi = robot.feasible_length_bounds.T
    worst = {k: [0.0, 0.0, 0.0] for k in ("position", "pose (own orientation)", "pose (rotated target)")}
    for q in random_lengths(robot, N_STEPS, rng, margin=0.003):
        q = q.astype(np.float32).astype(float)  # the float build's input, exactly
        T = model.fk(q)
        d = rng.normal(size=3)
        p = T[:3, 3] + 2e-3 * d / np.linalg.norm(d)
        R_near = model.fk(np.clip(q + rng.normal(0, 2e-3, q.size), lo, hi))[:3, :3]
        for kind, kw in (("position", {}), ("pose (own orientation)", {"orientation": T[:3, :3]}),
                         ("pose (rotated target)", {"orientation": R_near})):
            sd, sf = cd.step(q, p, **kw), cf.step(q, p, **kw)
            assert sd.status == sf.status == "solved", (kind, sd.status, sf.status)
            qd, qf = np.asarray(sd.q_next, float), np.asarray(sf.q_next, float)
            Td, Tf = model.fk(qd, allow_outside_limits=True), model.fk(qf, allow_outside_limits=True)
            w = worst[kind]
            w[0] = max(w[0], np.abs(qd - qf).max())
            w[1] = max(w[1], np.linalg.norm(Td[:3, 3] - Tf[:3, 3]))
            w[2] = max(w[2], np.abs(Td[:3, :3] - Tf[:3, :3]).max())
    for kind, (dq, tip, rot) in worst.items():
        print(f"{kind}: {N_STEPS} steps, max |q_next float - double| {dq:.2e} m, tip {tip:.2e} m, "
              f"rotation entries {rot:.2e}")
    for kind, (dq, tip, _) in worst.items():
        b = BOUNDS["position" if kind == "position" else "pose"]
        assert dq <= b[0] and tip <= b[1], (kind, dq, tip)
