"""Layers in parallel: a map over worker processes, in order.

After sectioning, the layers are independent where the slicer's work is
heaviest (walls and gap fill: GEOS offsets and differences, and Python
around them), so they go to a pool of forked processes, one per core.
Shapely geometries travel as WKB (they pickle so); results come back in
the layers' order.  Fork, not spawn: the children start with the parent's
modules loaded, in milliseconds, not seconds of imports.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterator, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")

MIN_ITEMS = 8           # fewer than this: not worth starting processes


_JOBS: int | None = None     # set_jobs: a process that is itself one of many workers


def set_jobs(n: int | None) -> None:
    """Cap the processes a map uses (1: serial), or None for one per core.
    A batch's workers slice serially: the batch already runs one per core."""
    global _JOBS
    _JOBS = None if n is None else max(1, int(n))


def workers() -> int:
    """The cores this process may run on (what the OS allows it, not the
    machine's count), or what set_jobs capped it to."""
    if _JOBS is not None:
        return _JOBS
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:       # not Linux
        return os.cpu_count() or 1


_TASK: tuple = ()        # (fn, shared) of the running map: the forked workers inherit it


def _run(item):
    fn, shared = _TASK
    return fn(item) if shared is None else fn(shared, item)


def costliest_first(cost: Sequence[float]) -> list[int]:
    """The items' indices by falling cost (ties in their order).  Handed
    out one at a time in this order, the long items start first and the
    short ones fill the workers' ends (longest-processing-time first): no
    worker is left alone with a long item while the others idle."""
    return sorted(range(len(cost)), key=lambda i: -cost[i])


def map_in_order(fn: Callable[..., R], items: Sequence[T], *, shared=None,
                 jobs: int | None = None, min_items: int = MIN_ITEMS,
                 cost: Sequence[float] | None = None) -> list[R]:
    """[fn(x) for x in items] -- or [fn(shared, x) ...] -- over `jobs`
    processes (default: workers()), serial where there is one core, few
    items, or no fork.  `shared` reaches the workers by the fork itself,
    never pickled (a slicer with its grids); fn and the items are pickled.
    ``cost``: an estimate per item; the items then go out one by one,
    costliest first (uneven items: a layer of QR grooves costs ten plain
    ones), else in a few even chunks per worker."""
    items = list(items)
    order = None if cost is None else costliest_first(list(cost))
    out: list = [None] * len(items)
    for i, r in as_done(fn, items, shared=shared, jobs=jobs, min_items=min_items, order=order,
                        chunked=cost is None):
        out[i] = r
    return out


def as_done(fn: Callable[..., R], items: Sequence[T], *, shared=None, jobs: int | None = None,
            min_items: int = MIN_ITEMS, order: Sequence[int] | None = None,
            chunked: bool = False) -> Iterator[tuple[int, R]]:
    """(i, fn(items[i])) -- or fn(shared, ...) -- as the workers finish them
    (``map_in_order``'s pool), so the caller can use each result while the
    pool works on (serial: in ``order``).  ``order``: the indices in the
    order they are handed out (default: as given), one at a time, or in a
    few even chunks per worker with ``chunked``."""
    global _TASK
    jobs = workers() if jobs is None else int(jobs)
    items = list(items)
    order = list(range(len(items))) if order is None else list(order)
    if jobs <= 1 or len(items) < min_items or "fork" not in multiprocessing.get_all_start_methods():
        for i in order:
            yield i, (fn(items[i]) if shared is None else fn(shared, items[i]))
        return
    jobs = min(jobs, len(items))
    _TASK = (fn, shared)
    try:   # the workers fork at the first submit, all of them (fork), after _TASK is set
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork")) as ex:
            if chunked:   # in order: a chunk's results come back together
                chunk = max(1, len(items) // (4 * jobs))
                done = ex.map(_run, [items[i] for i in order], chunksize=chunk)
                _TASK = ()
                yield from zip(order, done)
                return
            futures = {ex.submit(_run, items[i]): i for i in order}
            _TASK = ()
            try:
                for f in as_completed(futures):
                    yield futures[f], f.result()
            finally:   # the caller stopped (or failed): drop what has not started
                for f in futures:
                    f.cancel()
    finally:
        _TASK = ()


def one_blas_thread(fn: Callable[..., R]) -> Callable[..., R]:
    """Run ``fn`` with BLAS (numpy's OpenBLAS) on one thread.  OpenBLAS
    splits its sums by its thread count, so its results -- and through the
    sections' chords a printed coordinate now and then -- depend on the
    machine's cores; a part must slice to the same G-code everywhere, and in
    a batch's Dask workers (which start with one BLAS thread).  qr3d's own
    parallelism is processes and numba, not BLAS."""
    import functools

    @functools.wraps(fn)
    def run(*args, **kwargs):
        from threadpoolctl import threadpool_limits
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return run

