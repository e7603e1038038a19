"""What the sysid test files share: their cases discovered two at a time."""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor


def discover_all(case, names) -> dict:
    """``{name: case(name)}``, the cases run in two processes (one per core): ``case`` is
    a module-level function of the test file, returning discover's report."""
    names = list(names)
    with ProcessPoolExecutor(2, mp_context=mp.get_context("forkserver")) as pool:
        return dict(zip(names, pool.map(case, names), strict=True))
