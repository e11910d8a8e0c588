"""What the benchmarks measure beyond the CLI: storage variants of the global layer's lattice
and this process's own memory.

``microbot shortest-path --benchmark`` compares the two shipped backends
(:func:`planner.global_planner.backend_comparison.compare_backends`); the benchmarks add
``'scipy-full'`` — both edge directions stored, searched directed — to show what the planner's
upper-triangle storage saves. Memory in MiB.
"""

from __future__ import annotations

import math
from typing import Optional

from planner.global_planner.backend_comparison import measure_backend
from planner.util.peak_memory import reset_peak, status_kib

FULL_STORAGE = "scipy-full"


def measure_variant(npz_path: str, backend: str, memory_budget: Optional[int]) -> dict:
    """:func:`measure_backend`, plus ``'scipy-full'``: scipy on the full symmetric storage."""
    if backend != FULL_STORAGE:
        return measure_backend(npz_path, backend, memory_budget)
    result = measure_backend(npz_path, "scipy", memory_budget, full_storage=True)
    result["backend"] = FULL_STORAGE
    return result


def status_mib(key: str) -> float:
    """A ``/proc/self/status`` field (``VmRSS``, ``VmHWM``) in MiB; NaN where unreadable."""
    kib = status_kib(key)
    return math.nan if kib is None else kib / 1024.0


def reset_peak_or_fail() -> None:
    """Reset ``VmHWM``; the benchmarks' peak figures mean nothing without it."""
    if not reset_peak():
        raise SystemExit("cannot reset the peak-RSS counter (/proc/self/clear_refs)")
