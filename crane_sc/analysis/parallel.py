"""Independent offline runs on worker processes: the pool the comparison, robustness and accuracy studies share."""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed

__all__ = ["run_all", "default_jobs"]


def default_jobs(limit: int | None = None) -> int:
    """One worker per core (at most ``limit``)."""
    n = os.cpu_count() or 1
    return n if limit is None else min(limit, n)


def run_all(fn, arguments, jobs: int, report=None) -> list:
    """``fn(*args)`` for every tuple of ``arguments`` on ``jobs`` worker processes (1: in this process); the
    results in the order of ``arguments``. ``report(i, done, result)`` runs here after each run finishes (``done``
    runs so far, in the order they finish)."""
    arguments = list(arguments)
    out = [None] * len(arguments)
    if jobs <= 1:
        for i, args in enumerate(arguments):
            out[i] = fn(*args)
            if report is not None:
                report(i, i + 1, out[i])
        return out
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(fn, *args): i for i, args in enumerate(arguments)}
        for done, fut in enumerate(as_completed(futures), 1):
            i = futures[fut]
            out[i] = fut.result()
            if report is not None:
                report(i, done, out[i])
    return out
