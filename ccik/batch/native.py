"""ctypes binding of csrc/ccik_batch.c: the restart loop of solve_ik over a chunk of targets in C.

The library holds only the loop; each run is a call through a pointer to the very ccik_ik_solve
that single solve_ik calls use (ccik/ik/compiled.py), so a batch is bit for bit the same.
"""

from __future__ import annotations

import ctypes
import hashlib

from ..compiled import CSRC, load_c_library

vp = ctypes.c_void_p


class CBatchTargets(ctypes.Structure):
    _fields_ = [("n_targets", ctypes.c_long), ("kind", ctypes.c_int), ("p", vp), ("R", vp), ("z", vp),
                ("q0", vp), ("q0_stride", ctypes.c_long), ("q_rest", vp), ("q_rest_stride", ctypes.c_long),
                ("n_starts", ctypes.c_int), ("starts", vp), ("weights", vp), ("nominal_weight", ctypes.c_double),
                ("time_limit", ctypes.c_double)]


class CBatchResults(ctypes.Structure):
    _fields_ = [("q", vp), ("status", vp), ("iterations", vp), ("attempts", vp), ("singular", vp),
                ("time_limited", vp), ("position_error", vp), ("orientation_error", vp)]


def _source() -> tuple[str, tuple[str, ...]]:
    headers = "".join((CSRC / h).read_text() for h in ("ccik_qp.h", "ccik_ik.h", "ccik_batch.h"))
    tag = hashlib.sha256(headers.encode()).hexdigest()[:16]
    return f"/* headers {tag} */\n" + (CSRC / "ccik_batch.c").read_text(), ("-I", str(CSRC))


def _declare(lib) -> None:
    fn = lib.ccik_batch_ik_solve
    fn.restype = ctypes.c_long
    fn.argtypes = [vp, vp, vp, vp, ctypes.c_long, ctypes.c_long, vp, vp, vp, vp]


def load_library():
    """The compiled batch loop, or None without a C compiler (or with CCIK_NO_COMPILE set)."""
    return load_c_library("ccik_batch", _source, _declare)
