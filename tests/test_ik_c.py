"""The C IK loop builds with strict C99 flags and references no allocator (for embedded use)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

CSRC = Path(__file__).resolve().parents[1] / "ccik" / "csrc"
CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc/gcc) on PATH")


@pytest.mark.parametrize("real", ["double"])
@pytest.mark.slow
def test_strict_build_without_malloc(tmp_path, real):
    obj = tmp_path / "ccik_ik.o"
    r = subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c",
                        str(CSRC / "ccik_ik.c"), "-I", str(CSRC), "-o", str(obj)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not available")
    undefined = subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True).stdout.split()
    for sym in ("malloc", "calloc", "realloc", "free"):
        assert sym not in undefined, undefined


HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include "ccik_ik.h"
int ccik_fk_jacobian(const double *q, const double *geometry, double *T, double *J);
static int rd(double *x, int n) { int i; for (i = 0; i < n; ++i) if (scanf("%lf", &x[i]) != 1) return 0; return 1; }
int main(void) {
    int n, meq, ng, count, k, i;
    double *lb, *ub, *A, *b, *qr, *geo, *q0, *q, *work; int *iwork;
    ccik_ik_problem pb; ccik_ik_target t; ccik_ik_options o; ccik_ik_info info;
    if (scanf("%d %d %d %d", &n, &meq, &ng, &count) != 4) return 2;
    lb = malloc(sizeof(double) * n); ub = malloc(sizeof(double) * n); A = malloc(sizeof(double) * (meq * n + 1));
    b = malloc(sizeof(double) * (meq + 1)); qr = malloc(sizeof(double) * n); geo = malloc(sizeof(double) * ng);
    q0 = malloc(sizeof(double) * n); q = malloc(sizeof(double) * n);
    /* exactly the documented sizes, so that AddressSanitizer catches any overrun */
    work = malloc(sizeof(double) * ccik_ik_work_size(n, meq)); iwork = malloc(sizeof(int) * ccik_ik_iwork_size(n, meq));
    if (ccik_ik_work_size(n, meq) != CCIK_IK_WORK_SIZE(n, meq)) return 3;
    rd(lb, n); rd(ub, n); rd(A, meq * n); rd(b, meq); rd(qr, n); rd(geo, ng);
    pb.n = n; pb.m_eq = meq; pb.lb = lb; pb.ub = ub; pb.A_eq = meq ? A : NULL; pb.b_eq = meq ? b : NULL;
    pb.q_rest = qr; pb.geometry = geo; pb.fkj = ccik_fk_jacobian;
    for (k = 0; k < count; ++k) {
        double h[8];
        rd(h, 8);
        o.max_iter = (int)h[0]; o.tol_position = h[1]; o.tol_orientation = h[2]; o.posture_weight = h[3];
        o.step_tol = h[4]; o.posture_tol = h[5]; o.polish_tol = h[6]; o.lambda0 = h[7];
        rd(h, 1); o.posture_max_iter = (int)h[0];
        rd(h, 1); t.kind = (int)h[0];
        rd(t.p, 3); rd(t.R, 9); rd(t.z, 3); rd(&t.weight, 1); rd(q0, n);
        ccik_ik_solve(&pb, &t, &o, q0, q, &info, work, iwork);
        printf("%d %d", info.status, info.iterations);
        for (i = 0; i < n; ++i) printf(" %.17g", q[i]);
        printf("\n");
    }
    free(lb); free(ub); free(A); free(b); free(qr); free(geo); free(q0); free(q); free(work); free(iwork);
    return 0;
}
"""


@pytest.mark.parametrize("robot_name", ["octarm", "tdcr2"])
@pytest.mark.slow
def test_sanitized_c_loop_agrees_with_python(tmp_path, robot_name):
    """The C loop built standalone (CasADi kernel + ccik_qp.c + ccik_ik.c, ASan + UBSan) gives
    the same q as the Python entry point, on exactly the documented workspace sizes."""
    import numpy as np

    import ccik
    from ccik.compiled import kernel_source
    from ccik.ik import lm
    from ccik.ik.context import context
    from ccik.ik.qp import project

    robot = ccik.load_robot(robot_name)
    model = ccik.make_model(robot, "allen")
    ctx = context(model)
    (tmp_path / "kernel.c").write_text(kernel_source(model.symbolic))
    (tmp_path / "main.c").write_text(HARNESS)
    exe = tmp_path / "ik"
    r = subprocess.run([CC, "-std=c99", "-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                        "-I", str(CSRC), str(tmp_path / "kernel.c"), str(CSRC / "ccik_qp.c"), str(CSRC / "ccik_ik.c"),
                        str(tmp_path / "main.c"), "-o", str(exe), "-lm"], capture_output=True, text=True)
    if r.returncode != 0 and "sanitize" in r.stderr:
        pytest.skip("compiler without ASan/UBSan runtime")
    assert r.returncode == 0, r.stderr
    rng = np.random.default_rng(2)
    n = robot.n_actuators
    opt = lm.LMOptions()
    lines, expected = [], []
    for k in range(12):
        q_t = project(ctx.lb + rng.random(n) * (ctx.ub - ctx.lb), ctx.lb, ctx.ub, ctx.A, ctx.b)
        T = model.fk(q_t)
        kind = k % 3
        w = 0.0 if kind == 0 else ctx.weight
        tgt = [T[:3, 3], T, ccik.PointingTarget(T[:3, 3], T[:3, 2])][kind]
        q0 = robot.rest_lengths
        res = ccik.solve_ik(model, tgt, q0=q0, restarts=0, backend="c")
        expected.append(res.q)
        vals = [opt.max_iter, opt.tol_position, opt.tol_orientation, opt.posture_weight, opt.step_tol,
                opt.posture_tol, opt.polish_tol, opt.lambda0, opt.posture_max_iter, kind, *T[:3, 3],
                *T[:3, :3].ravel(), *T[:3, 2], w, *q0]
        lines.append(" ".join(repr(float(v)) for v in vals))
    head = [f"{n} {ctx.A.shape[0]} {model.geometry.size} {len(lines)}",
            " ".join(map(repr, ctx.lb.tolist())), " ".join(map(repr, ctx.ub.tolist())),
            " ".join(map(repr, ctx.A.ravel().tolist())), " ".join(map(repr, ctx.b.tolist())),
            " ".join(map(repr, robot.rest_lengths.tolist())), " ".join(map(repr, model.geometry.tolist()))]
    run = subprocess.run([str(exe)], input="\n".join(head + lines) + "\n", capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr[-3000:]
    out = [list(map(float, line.split())) for line in run.stdout.strip().splitlines()]
    assert len(out) == len(expected)
    for row, q in zip(out, expected):
        assert row[0] == 0  # converged
        np.testing.assert_allclose(np.array(row[2:]), q, rtol=0, atol=1e-8)
