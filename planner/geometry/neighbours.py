"""The 26-neighbourhood of a cubic grid: its offsets and their lengths.

Shared by the global layer's lattice (`planner.global_planner.sparse_grid`) and the local
detour's voxel graph (`planner.local.detour`), which may not import each other.
"""

from __future__ import annotations

import numpy as np


def neighbour_offsets() -> np.ndarray:
    """The 26 neighbour offsets (di, dj, dk), int64 (26, 3), in lexicographic order.

    That is the order of their C-order index jumps, hence of the neighbours' node ids: the
    first 13 lead to smaller ids, the last 13 to larger ones.
    """
    span = (-1, 0, 1)
    return np.array([(a, b, c) for a in span for b in span for c in span
                     if (a, b, c) != (0, 0, 0)], dtype=np.int64)


def offset_lengths(offsets: np.ndarray, spacing: float) -> np.ndarray:
    """Edge length of each offset, float64: h, h√2 or h√3, a."""
    return spacing * np.sqrt((offsets**2).sum(axis=1))
