"""The batch's blocks over threads: Python threads calling a compiled block that releases the GIL.

A numba ``prange`` over the blocks did the same, but its parallel wrapper re-optimised the whole linked
block a second time (about 8 s of LLVM per loop module on this machine, 20-40 % of the module's batch
compile).  The block is compiled with ``nogil=True``; the threads here are as many as numba's thread
setting (``numba.set_num_threads``, ``NUMBA_NUM_THREADS``; the executor's workers use one), so the knob
is unchanged.  Each block writes its own rows of the output arrays: the result does not depend on which
thread ran which block, or on their order.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor


def threads() -> int:
    """How many threads a batch may use: numba's current thread setting (1 without numba)."""
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency
        return 1
    return int(numba.get_num_threads())


def over_blocks(n_blocks: int, run_block: Callable[[int], None], spread: bool = True) -> None:
    """``run_block(b)`` for ``b`` in ``0 .. n_blocks - 1``, spread over :func:`threads` threads.

    ``spread=False`` runs them in order in the caller's thread: the Python loops hold the GIL (nothing to
    gain), and numpy's error state, which the caller sets, is per thread.  A Ctrl-C while waiting cancels
    the blocks not yet started; the running ones (compiled code cannot be interrupted) finish first, as
    they did under ``prange``.
    """
    k = min(threads(), n_blocks) if spread else 1
    if k <= 1:
        for b in range(n_blocks):
            run_block(b)
        return
    pool = ThreadPoolExecutor(max_workers=k, thread_name_prefix="smric-batch")
    try:
        for f in [pool.submit(run_block, b) for b in range(n_blocks)]:
            f.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
