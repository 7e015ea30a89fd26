"""Plain data for JSON output (shared by the reports that the CLI writes as JSON)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["json_ready"]


def json_ready(x: Any) -> Any:
    """`x` with numpy scalars and arrays as Python numbers and lists, tuples as lists, keys as
    strings, and every non-finite float as None (JSON has no inf or NaN: an undefined value,
    e.g. the standard error of a parameter the data cannot see, is written as null)."""
    if isinstance(x, dict):
        return {str(k): json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, (np.floating, float)):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return json_ready(x.tolist())
    return x
