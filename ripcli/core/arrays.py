"""Array conventions every module shares: the float64 alias and read-only copies.

Core module: numpy only.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def frozen_array(values: Any, *, ndim: int, name: str) -> FloatArray:
    """A read-only float64 copy of ``values`` with ``ndim`` dimensions (ValueError names ``name``)."""
    array = np.array(values, dtype=np.float64, copy=True)
    if array.ndim != ndim:
        raise ValueError(f"`{name}` must have {ndim} dimension(s), got shape {array.shape}.")
    array.setflags(write=False)
    return array
