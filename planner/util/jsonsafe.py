"""JSON that never holds NaN or infinity (strict parsers reject them): those become null."""

from __future__ import annotations

import math

import numpy as np


def json_safe(value):
    """``value`` with every non-finite float replaced by ``None`` and numpy scalars made plain.

    Parameters
    ----------
    value : dict, list, tuple, float, numpy scalar or anything else
        Containers are walked recursively; other values pass through unchanged.
    """
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value
