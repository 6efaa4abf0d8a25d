"""One BLAS thread for the small dense algebra of the Bode and balancing code.

Their matrices are 2x2 to 116x116: a multi-threaded BLAS gains nothing on them and, on a shared
machine, its spinning threads made one fit seven times slower (17 s instead of 2.4 s measured for
``fit_influence("extended")``). ``single_blas_thread`` is a decorator limiting BLAS to one thread
for the duration of the call (threadpoolctl)."""
from __future__ import annotations

import functools

from threadpoolctl import threadpool_limits

__all__ = ["single_blas_thread"]


def single_blas_thread(fn):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper
