"""Shared helpers of the benchmark scripts: median-of-repeats timing.

The machine is small and shared, so every figure is a median over repeats, and
candidates and baselines are timed interleaved (one repeat of each in turn) so
that a burst of load from other processes hits both sides alike.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def interleaved(
    fns: dict[str, Callable[[], object]], repeat: int = 5, number: int = 1
) -> dict[str, list[float]]:
    """Seconds per call of each function, one value per repeat.

    Each repeat runs every function ``number`` times, in turn; a warm-up call of
    each comes first (caches, lazy imports, first-touch allocations).
    """
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            start = time.perf_counter()
            for _ in range(number):
                fn()
            times[name].append((time.perf_counter() - start) / number)
    return times


def median(values: list[float]) -> float:
    return statistics.median(values)


def spread(values: list[float], scale: float = 1e3, unit: str = "ms") -> str:
    """``median [min-max] unit`` of a list of seconds, scaled to ``unit``."""
    return (
        f"{median(values) * scale:.3g} {unit} "
        f"[{min(values) * scale:.3g}-{max(values) * scale:.3g}]"
    )


def blas_line() -> str:
    """One line naming the BLAS that numpy runs (threadpoolctl) and its threads."""
    import numpy  # noqa: F401  (loads the BLAS so that threadpoolctl sees it)
    from threadpoolctl import threadpool_info

    parts = [
        f"{i['internal_api']} {i.get('version')} {i.get('architecture')} "
        f"threads={i['num_threads']}"
        for i in threadpool_info()
        if i["user_api"] == "blas"
    ]
    return "BLAS (threadpoolctl): " + ("; ".join(parts) or "none found")


def load_before(src: str, name: str = "skpbd_before"):
    """The skpbd package under ``src`` (another checkout) imported as ``name``.

    For same-run comparisons of the current tree against a previous version:
    both live in one process under different names. A second tree needs a
    second name: its submodules would otherwise be the first tree's, already
    imported under ``name`` (refused here).
    """
    import importlib
    import importlib.util
    import os
    import sys

    root = os.path.realpath(f"{src}/skpbd")
    loaded = sys.modules.get(name)
    if loaded is not None:
        if os.path.dirname(os.path.realpath(loaded.__file__)) == root:
            return loaded
        raise ValueError(
            f"{name} is already the tree at {os.path.dirname(loaded.__file__)}; "
            f"load {src} under another name."
        )
    spec = importlib.util.spec_from_file_location(
        name, f"{root}/__init__.py", submodule_search_locations=[root]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    importlib.import_module(f"{name}.control")
    return module
