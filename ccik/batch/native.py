"""ctypes binding of csrc/ccik_batch.c: the restart loop of solve_ik over a chunk of targets in C.

The library holds only the loop; each run is a call through a pointer to the very ccik_ik_solve
that single solve_ik calls use (ccik/ik/compiled.py), so a batch is bit for bit the same.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import threading

from ..compiled import build_shared_library, compiler
from ..ik.compiled import CSRC

_lock = threading.Lock()
_lib = None
vp = ctypes.c_void_p


class CBatchTargets(ctypes.Structure):
    _fields_ = [("n_targets", ctypes.c_long), ("kind", ctypes.c_int), ("p", vp), ("R", vp), ("z", vp),
                ("q0", vp), ("q0_stride", ctypes.c_long), ("q_rest", vp), ("q_rest_stride", ctypes.c_long),
                ("n_starts", ctypes.c_int), ("starts", vp), ("weights", vp), ("nominal_weight", ctypes.c_double),
                ("time_limit", ctypes.c_double)]


class CBatchResults(ctypes.Structure):
    _fields_ = [("q", vp), ("status", vp), ("iterations", vp), ("attempts", vp), ("singular", vp),
                ("time_limited", vp), ("position_error", vp), ("orientation_error", vp)]


def load_library():
    """The compiled batch loop, or None without a C compiler (or with CCIK_NO_COMPILE set)."""
    global _lib
    with _lock:
        if _lib is not None:
            return _lib
        if compiler() is None or os.environ.get("CCIK_NO_COMPILE"):
            return None
        headers = "".join((CSRC / h).read_text() for h in ("ccik_qp.h", "ccik_ik.h"))
        tag = hashlib.sha256(headers.encode()).hexdigest()[:16]
        source = f"/* headers {tag} */\n" + (CSRC / "ccik_batch.c").read_text()
        lib = ctypes.CDLL(str(build_shared_library(source, "ccik_batch", ("-I", str(CSRC)))))
        fn = lib.ccik_batch_ik_solve
        fn.restype = ctypes.c_long
        fn.argtypes = [vp, vp, vp, vp, ctypes.c_long, ctypes.c_long, vp, vp, vp, vp]
        _lib = lib
        return lib
