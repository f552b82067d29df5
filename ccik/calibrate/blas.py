"""One BLAS thread around calibration's small dense algebra.

The matrices of a calibration are small (a few thousand rows, tens of columns): a multi-threaded
BLAS spends more time waking and synchronising its threads than computing, and on a loaded
machine it waits for cores. threadpoolctl (optional, `pip install threadpoolctl`) limits the
BLAS to one thread for the duration of a block; without it the block runs unchanged.
"""

from __future__ import annotations

import contextlib
import threading

_controller = None
_lock = threading.Lock()
_depth = threading.local()
_lifted = False  # set by `lifted()`, for benchmarks that measure the unlimited BLAS


def _get_controller():
    global _controller
    with _lock:
        if _controller is None:
            try:
                from threadpoolctl import ThreadpoolController
            except ImportError:
                _controller = False
            else:
                _controller = ThreadpoolController()
    return _controller


def available() -> bool:
    """True when threadpoolctl is installed (the limit takes effect)."""
    return bool(_get_controller())


@contextlib.contextmanager
def single_blas_thread():
    """Limit the BLAS to one thread inside the block (re-entrant; a no-op without threadpoolctl)."""
    depth = getattr(_depth, "n", 0)
    controller = _get_controller() if depth == 0 and not _lifted else None
    _depth.n = depth + 1
    try:
        if controller:
            with controller.limit(limits=1, user_api="blas"):
                yield
        else:
            yield
    finally:
        _depth.n = depth


def blas_threads() -> int | None:
    """The BLAS thread count in effect here (None without threadpoolctl)."""
    controller = _get_controller()
    if not controller:
        return None
    counts = [m.num_threads for m in controller.select(user_api="blas").lib_controllers]
    return max(counts) if counts else None


@contextlib.contextmanager
def lifted():
    """Inside the block, single_blas_thread does nothing (the BLAS's own thread count): for
    benchmarks comparing the two."""
    global _lifted
    before, _lifted = _lifted, True
    try:
        yield
    finally:
        _lifted = before
